"""Parallel (orthogonal) regions: shared context, joins, cancellation."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pickfsm.engine import ChartBuilder, ChartError, Machine, ManualClock, Transition, action

from enginekit import Recorder, check_configuration


@dataclass
class Shared:
    produced: int = 0
    consumed_at: int = -1


def producer_consumer(join: str, rec: Recorder):
    """R1 counts up in the context; R2 finishes when it sees 3; R1 finishes on `stop`."""

    def produce(ctx):
        ctx.produced = ctx.produced + 1

    def consume(ctx):
        if ctx.produced >= 3:
            ctx.consumed_at = ctx.produced
            return "enough"
        return None

    b = ChartBuilder("Root", context=Shared, events=("stop",))
    with b.parallel("P", rec("P"), join=join, on={"done": "After"}) as p:
        with p.region("Producer") as r:
            producer = rec("Produce", tick=produce, writes=["produced"])
            r.state("Produce", producer, on={"stop": "PEnd"})
            r.final("PEnd", rec("PEnd"))
        with p.region("Consumer") as r:
            r.state(
                "Consume",
                rec("Consume", outcomes=("enough",), tick=consume, reads=["produced"], writes=["consumed_at"]),
                on={"enough": "CEnd"},
            )
            r.final("CEnd", rec("CEnd"))
    b.state("After", rec("After"))
    return b.build()


def test_regions_share_the_context_and_join_all_waits_for_every_region():
    rec = Recorder()
    m = Machine(producer_consumer("all", rec), clock=ManualClock()).start()
    assert m.configuration == ("Root", "P", "Producer", "Produce", "Consumer", "Consume")
    for _ in range(3):
        m.tick()
    # The consumer saw the producer's writes in the same tick (regions tick in order).
    assert m.context["consumed_at"] == 3
    assert m.active_leaves == ("Produce", "CEnd")
    for _ in range(5):
        m.tick()
    assert m.is_active("P"), "join=all: one region final is not enough"
    assert "done.P" not in [r.event for r in m.trace]
    m.send("stop")
    assert m.active_leaves == ("After",)
    assert [(r.event, r.source, r.target) for r in m.trace] == [
        ("enough", "Consume", "CEnd"),
        ("stop", "Produce", "PEnd"),
        ("done.P", "P", "After"),
    ]


def test_join_any_completes_on_the_first_final_region_and_cancels_the_others():
    rec = Recorder()
    m = Machine(producer_consumer("any", rec), clock=ManualClock()).start()
    m.tick()
    m.tick()
    rec.take()
    m.tick()
    assert m.active_leaves == ("After",)
    assert [r.event for r in m.trace] == ["enough", "done.P"]
    # The producer region was still working: it is halted, then exited.
    assert rec.take() == [
        ("exit", "Consume"),
        ("entry", "CEnd"),
        ("halt", "CEnd"),
        ("exit", "CEnd"),  # regions leave in reverse order
        ("halt", "Produce"),
        ("exit", "Produce"),
        ("exit", "P"),
        ("entry", "After"),
    ]


def monitored_chart(rec: Recorder):
    """A monitor region watches while a work region moves; `moved` leaves the parallel."""
    b = ChartBuilder("Root", events=("found",))
    with b.parallel("Approach", rec("Approach"), on={"moved": "Relocate"}) as p:
        with p.region("Monitor") as r:
            r.state("Watch", rec("Watch", outcomes=("moved",), tick="moved"))
        with p.region("Work") as r:
            with r.composite("Motion", rec("Motion")) as mo:
                with mo.composite("Segment", rec("Segment")) as s:
                    s.state("Step", rec("Step"))
    b.state("Relocate", rec("Relocate"), on={"found": "Approach"})
    return b.build()


def test_monitor_cancels_the_other_region_innermost_first_and_reentry_is_clean():
    rec = Recorder()
    m = Machine(monitored_chart(rec), clock=ManualClock()).start()
    entry = [
        ("entry", "Approach"),
        ("entry", "Watch"),
        ("entry", "Motion"),
        ("entry", "Segment"),
        ("entry", "Step"),
    ]
    assert rec.take() == entry
    cycles = []
    for _ in range(2):
        m.tick()
        assert m.active_leaves == ("Relocate",)
        check_configuration(m)
        cycles.append(rec.take())
        m.send("found")
        assert rec.take() == [("halt", "Relocate"), ("exit", "Relocate"), *entry]
        check_configuration(m)
    expected_exit = [
        ("halt", "Step"),
        ("exit", "Step"),
        ("halt", "Segment"),
        ("exit", "Segment"),
        ("halt", "Motion"),
        ("exit", "Motion"),
        ("exit", "Watch"),  # it raised the event: no halt
        ("exit", "Approach"),  # an ancestor of the raiser: no halt
        ("entry", "Relocate"),
    ]
    assert cycles == [expected_exit, expected_exit]
    assert [r.event for r in m.trace] == ["moved", "found", "moved", "found"]


def test_transition_from_one_region_into_another_reenters_the_parallel():
    rec = Recorder()
    b = ChartBuilder("Root", events=("cross", "inner"))
    with b.parallel("P", rec("P")) as p:
        with p.region("R1") as r:
            r.state("A", rec("A"), on={"cross": "B2", "inner": "A2"})
            r.state("A2", rec("A2"))
        with p.region("R2") as r:
            r.state("B1", rec("B1"))
            r.state("B2", rec("B2"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.send("cross")
    # The least common ancestor of two regions is outside the parallel state.
    assert rec.take() == [
        ("halt", "B1"),
        ("exit", "B1"),
        ("halt", "A"),
        ("exit", "A"),
        ("halt", "P"),
        ("exit", "P"),
        ("entry", "P"),
        ("entry", "A"),
        ("entry", "B2"),
    ]
    assert m.active_leaves == ("A", "B2")
    check_configuration(m)


def test_stale_event_of_a_state_reentered_in_the_same_tick_is_dropped():
    fired = []

    @action()
    def note_x(ctx):
        fired.append("x")

    @action()
    def note_y(ctx):
        fired.append("y")

    rec = Recorder()
    b = ChartBuilder("Root")
    with b.parallel("P", on={"x": Transition("P", action=note_x)}) as p:
        with p.region("R1") as r:
            r.state("a", rec("a", outcomes=("x",), tick="x"))
        with p.region("R2") as r:
            b_state = rec("b", outcomes=("y",), tick="y")
            r.state("b", b_state, on={"y": Transition.internal(action=note_y)})
    m = Machine(b.build(), clock=ManualClock()).start()
    m.tick()
    # "x" re-entered P (and b); b's "y" was raised by the b that was left.
    assert fired == ["x"]
    assert [(r.source, r.event) for r in m.trace] == [("a", "x")]
    m.tick()
    assert fired == ["x", "x"]


def test_parallel_with_a_bad_join_is_refused():
    b = ChartBuilder("Root")
    with b.parallel("P", join="most") as p:
        with p.region("R") as r:
            r.state("A")
    with pytest.raises(ChartError) as ei:
        b.build()
    assert "state 'P': join must be 'all' or 'any', not 'most'" in ei.value.problems
