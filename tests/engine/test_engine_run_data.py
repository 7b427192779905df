"""Run-time data of states lives in the machine: scratch data (`ctx.local`), time
since entry (`ctx.elapsed`) and history, each machine its own, kept in snapshots."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from pickfsm.engine import ChartBuilder, ChartError, ContextError, Machine, ManualClock, SnapshotError, State


@dataclass
class Counting:
    ticks: int = 0
    first_seen: float = -1.0


class Counter(State):
    """Counts its ticks in its scratch data; done after `n` of them."""

    outcomes = ("enough",)
    scratch = Counting

    def __init__(self, n: int) -> None:
        self.n = n
        self.elapsed: list[float] = []

    def on_entry(self, ctx):
        ctx.local.first_seen = ctx.now

    def on_tick(self, ctx):
        ctx.local.ticks += 1
        self.elapsed.append(ctx.elapsed)
        return "enough" if ctx.local.ticks >= self.n else None


def counter_chart(counter: Counter):
    b = ChartBuilder("Root", events=("again", "away", "back"))
    with b.composite("Job", on={"away": "Elsewhere"}) as job:
        job.history("JobH")
        job.state("Count", counter, on={"enough": "Rest", "again": "Count"})
        job.state("Rest")
    b.state("Elsewhere", on={"back": "JobH"})
    return b.build()


def test_two_machines_on_one_chart_keep_their_own_scratch_data():
    counter = Counter(3)
    chart = counter_chart(counter)
    c1, c2 = ManualClock(), ManualClock()
    m1 = Machine(chart, clock=c1).start()
    m2 = Machine(chart, clock=c2).start()
    m1.tick()
    m1.tick()
    m2.tick()
    assert m1.snapshot()["scratch"]["Count"] == {"ticks": 2, "first_seen": 0.0}
    assert m2.snapshot()["scratch"]["Count"] == {"ticks": 1, "first_seen": 0.0}
    m1.tick()
    assert m1.active_leaves == ("Rest",) and m2.active_leaves == ("Count",)
    assert "Count" not in m1.snapshot()["scratch"], "scratch data goes with the state"


def test_scratch_data_is_fresh_at_every_entry_and_elapsed_counts_from_it():
    counter = Counter(10)
    clock = ManualClock()
    m = Machine(counter_chart(counter), clock=clock).start()
    for _ in range(2):
        clock.advance(0.5)
        m.tick()
    assert counter.elapsed == [0.5, 1.0]
    m.send("again")  # a self-transition: exit, entry
    assert m.snapshot()["scratch"]["Count"] == {"ticks": 0, "first_seen": 1.0}
    clock.advance(0.25)
    m.tick()
    assert counter.elapsed[-1] == 0.25


def test_snapshot_keeps_scratch_data_and_history_and_restores_them():
    counter = Counter(5)
    chart = counter_chart(counter)
    clock = ManualClock()
    m = Machine(chart, clock=clock).start()
    m.tick()
    m.tick()
    snap = json.loads(m.snapshot_json())
    assert snap["scratch"] == {"Count": {"ticks": 2, "first_seen": 0.0}}
    back = Machine.restore(chart, snap, clock=ManualClock(), reenter=False)
    back.tick()
    assert back.snapshot()["scratch"]["Count"]["ticks"] == 3
    m.send("away")
    assert m.history("JobH") == ("Count",)
    snap = m.snapshot()
    assert snap["history"] == {"JobH": ["Count"]}
    back = Machine.restore(chart, snap, clock=ManualClock(), reenter=False)
    back.send("back")
    assert back.active_leaves == ("Count",)
    broken = dict(snap, scratch={"Count": {"ticks": "many"}}, active=["Root", "Job", "Count"])
    with pytest.raises(SnapshotError, match="scratch of 'Count'"):
        Machine.restore(chart, broken, clock=ManualClock(), reenter=False)
    with pytest.raises(SnapshotError, match="history names a state this chart does not have"):
        Machine.restore(chart, dict(snap, history={"JobH": ["Ghost"]}), clock=ManualClock(), reenter=False)


def test_local_and_elapsed_are_refused_where_they_mean_nothing():
    class NoScratch(State):
        outcomes = ("x",)

        def on_entry(self, ctx):
            ctx.local.anything = 1

    b = ChartBuilder("Root")
    b.state("A", NoScratch(), on={"x": "A"})
    b.abort("Aborted")
    m = Machine(b.build(), clock=ManualClock()).start()
    assert m.final_state == "Aborted"
    assert "declares no scratch dataclass" in m.faults[0]
    with pytest.raises(ContextError):
        _ = type(m._views[0])(m._values, m._get_now, "guard").elapsed


def test_a_scratch_that_is_not_a_dataclass_with_defaults_is_a_chart_error():
    @dataclass
    class NeedsValue:
        n: int

    class Bad(State):
        scratch = NeedsValue

    class Worse(State):
        scratch = dict

    b = ChartBuilder("Root")
    b.state("A", Bad())
    b.state("B", Worse())
    with pytest.raises(ChartError) as err:
        b.build()
    text = str(err.value)
    assert "state 'A': scratch NeedsValue needs a default for every field" in text
    assert "state 'B': scratch must be a dataclass" in text
