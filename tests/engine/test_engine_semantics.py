"""Core run-to-completion semantics on small charts of their own."""

from __future__ import annotations

import time
from dataclasses import dataclass

import pytest

from pickfsm.engine import (
    Action,
    ChartBuilder,
    Event,
    LivelockError,
    Machine,
    ManualClock,
    Transition,
    UnknownEventError,
    action,
    guard,
)

from enginekit import Recorder, check_configuration


def nested_chart(rec: Recorder):
    """Root -> C1 -> C1a -> {L1, L1b};  Root -> C2 -> C2a -> L2;  L1 raises go/step."""
    b = ChartBuilder("Root", events=("go", "step"))
    with b.composite("C1", rec("C1")) as c1:
        with c1.composite("C1a", rec("C1a")) as c1a:
            c1a.state("L1", rec("L1"), on={"go": "L2", "step": "L1b"})
            c1a.state("L1b", rec("L1b"))
    with b.composite("C2", rec("C2")) as c2:
        with c2.composite("C2a", rec("C2a")) as c2a:
            c2a.state("L2", rec("L2"))
    return b.build()


def test_start_enters_outermost_first():
    rec = Recorder()
    m = Machine(nested_chart(rec), clock=ManualClock()).start()
    assert rec.take() == [("entry", "C1"), ("entry", "C1a"), ("entry", "L1")]
    assert m.configuration == ("Root", "C1", "C1a", "L1")
    assert m.active_leaves == ("L1",)


def test_exit_innermost_first_up_to_lca_then_entry_outermost_first():
    rec = Recorder()
    m = Machine(nested_chart(rec), clock=ManualClock()).start()
    rec.take()
    m.send("go")
    # An external event comes from no state: every state it leaves is halted.
    assert rec.take() == [
        ("halt", "L1"),
        ("exit", "L1"),
        ("halt", "C1a"),
        ("exit", "C1a"),
        ("halt", "C1"),
        ("exit", "C1"),
        ("entry", "C2"),
        ("entry", "C2a"),
        ("entry", "L2"),
    ]
    assert m.configuration == ("Root", "C2", "C2a", "L2")
    check_configuration(m)


def test_raiser_and_its_ancestors_are_not_halted_but_an_external_event_halts_all():
    rec = Recorder()
    pending: list[str] = []
    b = ChartBuilder("Root", events=("estop",), on={"estop": "Stopped"})
    with b.composite("Motion", rec("Motion"), on={"arrived": "Idle"}) as mo:
        with mo.composite("Segment", rec("Segment")) as seg:
            seg.state("Move", rec("Move", outcomes=("arrived",), tick=lambda ctx: pending.pop() if pending else None))
    b.state("Idle", rec("Idle"), on={"estop": "Motion"})
    b.final("Stopped")
    chart = b.build()
    m = Machine(chart, clock=ManualClock()).start()
    rec.take()
    pending.append("arrived")
    m.tick()  # Move finished its own work: nothing is halted
    assert rec.take() == [
        ("exit", "Move"),
        ("exit", "Segment"),
        ("exit", "Motion"),
        ("entry", "Idle"),
    ]
    m.send("estop")  # Idle's own handler for it; still, no state raised it
    assert rec.take() == [
        ("halt", "Idle"),
        ("exit", "Idle"),
        ("entry", "Motion"),
        ("entry", "Segment"),
        ("entry", "Move"),
    ]
    m.send("estop")  # the root's transition: the arm must be stopped
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("halt", "Segment"),
        ("exit", "Segment"),
        ("halt", "Motion"),
        ("exit", "Motion"),
    ]
    assert m.final_state == "Stopped"


def test_transition_between_siblings_leaves_the_common_ancestors_alone():
    rec = Recorder()
    m = Machine(nested_chart(rec), clock=ManualClock()).start()
    rec.take()
    m.send("step")
    assert rec.take() == [("halt", "L1"), ("exit", "L1"), ("entry", "L1b")]
    assert m.configuration == ("Root", "C1", "C1a", "L1b")


def test_inner_handler_wins_over_composite_handler():
    rec = Recorder()
    b = ChartBuilder("Root")
    with b.composite("C", on={"ev": "Outer"}) as c:
        c.state("Inner", rec("Inner", outcomes=("ev",), tick="ev"), on={"ev": "Mine"})
        c.state("Mine")
    b.state("Outer")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.tick()
    assert m.active_leaves == ("Mine",)
    assert [(r.source, r.target, r.via) for r in m.trace] == [("Inner", "Mine", "Inner")]


def test_event_bubbles_to_composite_when_inner_guard_fails():
    b = ChartBuilder("Root")
    with b.composite("C", on={"ev": "Outer"}) as c:
        c.state(
            "Inner",
            Recorder()("Inner", outcomes=("ev",), tick="ev"),
            on={"ev": Transition("Mine", guard=lambda ctx: False)},
        )
        c.state("Mine")
    b.state("Outer")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.tick()
    assert m.active_leaves == ("Outer",)
    assert m.trace[-1].via == "C"
    assert m.dropped_events == 0


def test_composite_transition_applies_to_every_child():
    rec = Recorder()
    b = ChartBuilder("Root", events=("next", "abandon", "back"))
    with b.composite("Work", on={"abandon": "Safe"}) as w:
        w.state("A", on={"next": "B"})
        w.state("B", rec("B"))
    b.state("Safe", on={"back": "Work"})
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("abandon")  # from A
    assert m.active_leaves == ("Safe",)
    m.send("back")
    m.send("next")
    assert m.active_leaves == ("B",)
    m.send("abandon")  # from B
    assert m.active_leaves == ("Safe",)
    assert [r.via for r in m.trace] == ["Work", "Safe", "A", "Work"]


def test_self_transition_exits_and_reenters():
    rec = Recorder()
    b = ChartBuilder("Root", events=("again", "restart", "next"))
    with b.composite("C", rec("C"), on={"restart": "C"}) as c:
        c.state("A", rec("A"), on={"again": "A", "next": "B"})
        c.state("B", rec("B"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.send("again")
    assert rec.take() == [("halt", "A"), ("exit", "A"), ("entry", "A")]
    m.send("next")
    rec.take()
    # A composite's self-transition leaves it and enters its *initial* child again.
    m.send("restart")
    assert rec.take() == [
        ("halt", "B"),
        ("exit", "B"),
        ("halt", "C"),
        ("exit", "C"),
        ("entry", "C"),
        ("entry", "A"),
    ]
    assert m.active_leaves == ("A",)


@dataclass
class Counts:
    n: int = 0


def test_first_passing_guard_fires_and_no_passing_guard_drops_the_event():
    @guard("n")
    def small(ctx):
        return ctx.n < 2

    @guard("n")
    def medium(ctx):
        return ctx.n < 4

    @action(reads=["n"], writes=["n"])
    def bump(ctx):
        ctx.n = ctx.n + 1

    b = ChartBuilder("Root", context=Counts, events=("ev", "bump", "back"))
    b.state(
        "Start",
        on={
            "ev": [Transition("Small", guard=small), Transition("Medium", guard=medium)],
            "bump": Transition.internal(action=bump),
        },
    )
    b.state("Small", on={"back": "Start"})
    b.state("Medium", on={"back": "Start"})
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("ev")
    assert m.active_leaves == ("Small",)
    m.send("back")
    m.send("bump")
    m.send("bump")
    m.send("ev")
    assert m.active_leaves == ("Medium",)
    m.send("back")
    m.send("bump")
    m.send("bump")
    assert m.context["n"] == 4
    before = len(m.trace)
    m.send("ev")
    assert m.active_leaves == ("Start",)
    assert m.dropped_events == 1
    assert len(m.trace) == before
    assert [d.event for d in m.drops] == ["ev"]
    assert "no transition of Start or an enclosing state is enabled" in m.drops[0].why
    with pytest.raises(UnknownEventError, match="handles event 'nobody-handles-this'"):
        m.send("nobody-handles-this")
    assert m.dropped_events == 1


def test_transition_action_runs_between_exit_and_entry_with_declared_keys():
    rec = Recorder()

    @dataclass
    class Ctx:
        n: int = 0
        note: str = ""

    def act(ctx):
        rec.log.append(("action", f"n={ctx.n}"))
        ctx.note = "moved"
        ctx.n = ctx.n + 10

    b = ChartBuilder("Root", context=Ctx, events=("go",))
    act_keyed = Action(act, reads={"n": None}, writes={"n": int, "note": str})
    b.state("A", rec("A"), on={"go": Transition("B", action=act_keyed)})
    b.state("B", rec("B"))
    m = Machine(b.build(), clock=ManualClock(), initial={"n": 5}).start()
    rec.take()
    m.send("go")
    assert rec.take() == [("halt", "A"), ("exit", "A"), ("action", "n=5"), ("entry", "B")]
    assert dict(m.context) == {"n": 15, "note": "moved", "retries": {}}


def test_internal_transition_runs_action_without_exit_or_entry():
    rec = Recorder()

    @action(reads=["n"], writes=["n"])
    def count(ctx):
        ctx.n = ctx.n + 1

    b = ChartBuilder("Root", context=Counts, events=("ping",))
    with b.composite("C", rec("C"), on={"ping": Transition.internal(action=count)}) as c:
        c.state("A", rec("A"), timeout=1.0, on={"timeout": "B"})
        c.state("B", rec("B"))
    clock = ManualClock()
    m = Machine(b.build(), clock=clock).start()
    rec.take()
    clock.advance(0.7)
    m.send("ping")
    m.send(Event("ping", "because"))
    assert rec.take() == []
    assert m.context["n"] == 2
    assert m.active_leaves == ("A",)
    assert m.trace[-1] == (0.7, "A", "A", "ping", "because", "C")
    # An internal transition does not restart the timer of the state it happened in.
    clock.advance(0.3)
    m.tick()
    assert m.active_leaves == ("B",)


def test_entry_events_chain_within_one_step():
    rec = Recorder()
    b = ChartBuilder("Root", events=("kick",))
    b.state("Idle", on={"kick": "A"})
    b.state("A", rec("A", outcomes=("next",), entry="next"), on={"next": "B"})
    b.state("B", rec("B", outcomes=("next",), entry=Event("next", "B is quick")), on={"next": "C"})
    b.state("C", rec("C"))
    clock = ManualClock(3.0)
    m = Machine(b.build(), clock=clock).start()
    m.send("kick")
    assert m.active_leaves == ("C",)
    assert [(r.t, r.source, r.target, r.reason) for r in m.trace] == [
        (3.0, "Idle", "A", ""),
        (3.0, "A", "B", ""),
        (3.0, "B", "C", "B is quick"),
    ]


def test_start_runs_to_completion():
    rec = Recorder()
    b = ChartBuilder("Root")
    never = rec("A", outcomes=("next",), entry="next", tick=lambda ctx: 1 / 0)
    b.state("A", never, on={"next": "B"})
    b.state("B")
    m = Machine(b.build(), clock=ManualClock()).start()
    # The entry event of A is processed by start() itself: A's tick never runs.
    assert m.active_leaves == ("B",)
    m.tick()
    assert m.faults == [] and not m.finished


def test_event_from_a_state_left_earlier_in_the_tick_is_stale():
    rec = Recorder()
    b = ChartBuilder("Root")
    # Monitor (the composite) and its child both raise in the same tick; the
    # composite ticks first (outermost first), so the child's event is stale.
    with b.composite("Approach", rec("Approach", outcomes=("moved",), tick="moved"), on={"moved": "Relocate"}) as a:
        a.state("Descend", rec("Descend", outcomes=("arrived",), tick="arrived"), on={"arrived": "Grasp"})
    b.state("Relocate")
    b.state("Grasp")
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.tick()
    assert m.active_leaves == ("Relocate",)
    assert [(r.source, r.target) for r in m.trace] == [("Approach", "Relocate")]
    assert rec.take() == [("halt", "Descend"), ("exit", "Descend"), ("exit", "Approach")]


def test_an_external_event_reaches_every_region():
    rec = Recorder()
    b = ChartBuilder("Root", events=("poke", "other", "stop"))
    with b.parallel("P", on={"stop": "Stopped"}) as p:
        with p.region("R1") as r:
            r.state("A", rec("A"), on={"other": "A2"})
            r.state("A2")
        with p.region("R2") as r:
            r.state("B", rec("B"), on={"poke": "B2", "other": "B3"})
            r.state("B2")
            r.state("B3")
    b.state("Stopped")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("poke")  # only B handles it
    assert m.active_leaves == ("A", "B2")
    m2 = Machine(m.chart, clock=ManualClock()).start()
    rec.take()
    m2.send("other")  # both regions take it, in one microstep: exits, then entries
    assert m2.active_leaves == ("A2", "B3")
    assert rec.take() == [("halt", "B"), ("exit", "B"), ("halt", "A"), ("exit", "A")]
    assert [(r.source, r.target) for r in m2.trace] == [("A", "A2"), ("B", "B3")]
    # The parallel state's own transition is taken once, whichever region reached it.
    m2.send("stop")
    assert m2.active_leaves == ("Stopped",)
    assert [(r.source, r.via) for r in m2.trace[2:]] == [("A2", "P")]


def test_root_final_state_ends_the_machine():
    ticks = []
    rec = Recorder()
    b = ChartBuilder("Root", events=("finish",))
    b.state("Work", rec("Work", tick=lambda ctx: ticks.append(ctx.now)), on={"finish": "Done"})
    b.final("Done", rec("Done"))
    clock = ManualClock()
    m = Machine(b.build(), clock=clock).start()
    m.tick()
    m.send("finish")
    assert m.finished and m.final_state == "Done"
    assert m.configuration == ("Root", "Done")
    clock.advance(1.0)
    m.tick()
    m.send("finish")
    assert ticks == [0.0]
    assert len(m.trace) == 1


def test_final_child_completes_its_composite():
    b = ChartBuilder("Root", events=("fin",))
    with b.composite("Job", on={"done": "After"}) as j:
        j.state("Run", on={"fin": "End"})
        j.final("End")
    b.state("After")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("fin")
    assert m.active_leaves == ("After",)
    assert [(r.event, r.source, r.via) for r in m.trace] == [
        ("fin", "Run", "Run"),
        ("done.Job", "Job", "Job"),
    ]
    assert not m.finished


def test_livelock_is_detected():
    b = ChartBuilder("Root", events=("kick",))
    b.state("Idle", on={"kick": "Ping"})
    b.state("Ping", Recorder()("Ping", outcomes=("next",), entry="next"), on={"next": "Pong"})
    b.state("Pong", Recorder()("Pong", outcomes=("next",), entry="next"), on={"next": "Ping"})
    m = Machine(b.build(), clock=ManualClock(), max_microsteps=50).start()
    with pytest.raises(LivelockError, match="livelock: more than 50 transitions for one event"):
        m.send("kick")


def test_transition_on_the_root_applies_everywhere():
    b = ChartBuilder("Root", events=("estop", "go"), on={"estop": "Stopped"})
    with b.composite("Work") as w:
        w.state("A", on={"go": "B"})
        w.state("B")
    b.final("Stopped")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("go")
    m.send("estop")
    assert m.final_state == "Stopped"
    assert m.trace[-1].via == "Root"


def test_two_machines_on_one_chart_do_not_interfere():
    @action(reads=["n"], writes=["n"])
    def bump(ctx):
        ctx.n = ctx.n + 1

    b = ChartBuilder("Root", context=Counts, events=("go", "back"))
    b.state("A", on={"go": Transition("B", action=bump), "timeout": "B"}, timeout=2.0)
    b.state("B", on={"back": "A", "timeout": "A"}, timeout=1.0)
    chart = b.build()
    c1, c2 = ManualClock(), ManualClock()
    m1 = Machine(chart, clock=c1).start()
    m2 = Machine(chart, clock=c2).start()
    m1.send("go")
    m1.send("back")
    m1.send("go")
    c2.advance(2.0)
    m2.tick()  # only m2's own clock moved it
    assert m1.active_leaves == ("B",) and m1.context["n"] == 2 and len(m1.trace) == 3
    assert m2.active_leaves == ("B",) and m2.context["n"] == 0
    assert [r.event for r in m2.trace] == ["timeout"]
    m1.tick()  # m1's clock has not moved: B's timer (1 s) is not up
    assert m1.active_leaves == ("B",)
    c1.advance(1.0)
    m1.tick()
    assert m1.active_leaves == ("A",) and m1.retries == {} and m1.context is not m2.context
    assert m2.active_leaves == ("B",) and len(m2.trace) == 1


def test_engine_never_reads_wall_time(monkeypatch):
    rec = Recorder()
    b = ChartBuilder("Root", events=("go",))
    b.state("A", rec("A"), timeout=1.0, on={"timeout": "B"})
    b.state("B", rec("B"), on={"go": "A"})
    chart = b.build()
    clock = ManualClock()

    def forbidden(*a, **k):
        raise AssertionError("the engine read wall time")

    for name in ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns", "perf_counter_ns"):
        monkeypatch.setattr(time, name, forbidden)
    m = Machine(chart, clock=clock).start()
    clock.advance(1.0)
    m.tick()
    m.send("go")
    snap = m.snapshot_json()
    m2 = Machine.restore(chart, snap, clock=clock, reenter=False)
    m2.tick()
    monkeypatch.undo()
    assert m.active_leaves == ("A",)
    assert [r.event for r in m.trace] == ["timeout", "go"]
    assert m2.active_leaves == ("A",)
    assert m.faults == []


def test_clock_may_be_a_plain_callable():
    now = [0.0]
    b = ChartBuilder("Root")
    b.state("A", timeout=0.5, on={"timeout": "B"})
    b.state("B")
    m = Machine(b.build(), clock=lambda: now[0]).start()
    now[0] = 0.5
    m.tick()
    assert m.active_leaves == ("B",) and m.now == 0.5
    assert m.time_in_state("B") == 0.0


def test_listeners_see_every_transition():
    seen = []
    b = ChartBuilder("Root", events=("go",))
    b.state("A", on={"go": Transition("B", reason="because")})
    b.state("B")
    m = Machine(b.build(), clock=ManualClock(), listeners=[seen.append]).start()
    m.send("go")
    assert [r.to_json() for r in seen] == [
        {"t": 0.0, "from": "A", "to": "B", "event": "go", "reason": "because", "via": "A"}
    ]
    m2 = Machine(m.chart, clock=ManualClock(), trace=False).start()
    m2.send("go")
    assert m2.active_leaves == ("B",) and m2.trace == []


def test_check_configuration_helper_catches_a_bad_configuration():
    m = Machine(nested_chart(Recorder()), clock=ManualClock()).start()
    check_configuration(m)
    m._active[m.chart.by_name["L1b"].id] = True  # two active children of C1a
    with pytest.raises(AssertionError, match="C1a"):
        check_configuration(m)
