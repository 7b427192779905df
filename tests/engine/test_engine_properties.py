"""Properties over random event sequences on a small chart with every feature."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pickfsm.engine import ChartBuilder, Machine, ManualClock

from enginekit import Recorder, check_configuration

EVENTS = ("a", "b", "c", "d", "r", "x")
rec = Recorder()


def build():
    b = ChartBuilder("Root", events=EVENTS)
    b.state("Idle", rec("Idle"), on={"a": "Work", "b": "Par", "c": "Idle", "x": "Bounce", "d": "End"})
    # Bounce raises on entry: entered and left within one step.
    b.state("Bounce", rec("Bounce", outcomes=("hop",), entry="hop"), on={"hop": "Deep"})
    with b.composite("Work", rec("Work"), on={"r": "Idle", "x": "Par", "done": "Idle"}) as w:
        w.state("W1", rec("W1"), on={"a": "W2", "b": "Deep"})
        w.state("W2", rec("W2"), timeout=1.0, on={"a": "W1", "timeout": "W1"})
        with w.composite("Deep", rec("Deep"), on={"c": "Deep"}) as d:
            d.state("D1", rec("D1"), on={"a": "D2"})
            d.state("D2", rec("D2"), on={"a": "D1", "d": "W1", "b": "WEnd"})
        w.final("WEnd", rec("WEnd"))
    with b.parallel("Par", rec("Par"), timeout=3.0, on={"r": "Idle", "done": "Idle", "timeout": "Idle"}) as p:
        with p.region("R1") as r1:
            r1.state("P1", rec("P1"), on={"a": "P2"})
            r1.state("P2", rec("P2"), on={"a": "P1", "d": "PEnd"})
            r1.final("PEnd", rec("PEnd"))
        with p.region("R2") as r2:
            r2.state("Q1", rec("Q1"), on={"b": "Q2"})
            r2.state("Q2", rec("Q2"), on={"c": "QEnd", "x": "D2"})
            r2.final("QEnd", rec("QEnd"))
    b.final("End", rec("End"))
    return b.build()


CHART = build()
LOGGED = {n.name for n in CHART.nodes if n.parent is not None and not n.is_region}

ops = st.lists(
    st.one_of(
        st.tuples(st.just("send"), st.sampled_from(EVENTS)),
        st.tuples(st.just("tick"), st.sampled_from([0.0, 0.4, 1.0, 2.5])),
    ),
    max_size=40,
)


def apply(m: Machine, clock: ManualClock, op: tuple) -> None:
    kind, arg = op
    if kind == "send":
        m.send(arg)
    else:
        clock.advance(arg)
        m.tick()


def check_log(log: list[tuple[str, str]], open_: dict[str, bool]) -> None:
    """Replays the hook log: entered once before each exit, halted at most once while in."""
    for hook, name in log:
        if hook == "entry":
            assert name not in open_, f"{name} entered twice without an exit"
            open_[name] = False
        elif hook == "halt":
            assert open_.get(name) is False, f"{name} halted while not in it (or twice)"
            open_[name] = True
        else:
            assert name in open_, f"{name} exited without being entered"
            del open_[name]


@settings(max_examples=300, deadline=None)
@given(ops)
def test_random_events_keep_the_configuration_valid(sequence):
    rec.log.clear()
    clock = ManualClock()
    m = Machine(CHART, clock=clock).start()
    open_: dict[str, bool] = {}
    for op in sequence:
        check_configuration(m)
        check_log(rec.take(), open_)
        assert set(open_) == set(m.configuration) & LOGGED
        for name in m.configuration:
            assert m.time_in_state(name) >= 0.0
        if m.finished:
            assert m.final_state == "End" and m.active_leaves == ("End",)
            break
        apply(m, clock, op)
    check_configuration(m)
    check_log(rec.take(), open_)
    assert set(open_) == set(m.configuration) & LOGGED
    assert m.faults == []
    # Every transition recorded went somewhere that exists, via a state that declared it.
    for r in m.trace:
        assert r.target in CHART.by_name and r.via in CHART.by_name


@settings(max_examples=150, deadline=None)
@given(ops, ops)
def test_restored_machine_behaves_like_the_original(before, after):
    clock = ManualClock()
    m = Machine(CHART, clock=clock).start()
    for op in before:
        apply(m, clock, op)
    clock2 = ManualClock(clock.now())
    r = Machine.restore(CHART, m.snapshot_json(), clock=clock2, reenter=False)
    assert r.configuration == m.configuration and r.finished == m.finished
    n = len(m.trace)
    for op in after:
        apply(m, clock, op)
        apply(r, clock2, op)
        assert r.configuration == m.configuration
    assert [t.to_json() for t in r.trace] == [t.to_json() for t in m.trace[n:]]
    a, b = r.snapshot(), m.snapshot()
    if m.finished:  # a finished machine no longer reads its clock
        for key in ("time", "time_in_state"):
            a.pop(key), b.pop(key)
    for key in ("time_in_state", "timers_left"):  # restored as differences of floats
        if key in a:
            assert a.pop(key) == pytest.approx(b.pop(key), abs=1e-9)
    assert a == b
