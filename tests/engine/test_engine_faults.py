"""Exceptions from actions: safe stop into the abort state, or MachineFault without one."""

from __future__ import annotations

import pytest

from pickfsm.engine import ChartBuilder, Machine, MachineFault, ManualClock, Transition

from enginekit import Recorder


def faulty_chart(rec: Recorder, *, fail_in: dict[str, tuple[str, ...]], abort: bool = True):
    b = ChartBuilder("Root", events=("go",))
    with b.composite("Cell", rec("Cell", fail=fail_in.get("Cell", ()))) as c:
        with c.composite("Arm", rec("Arm", fail=fail_in.get("Arm", ()))) as a:
            a.state("Move", rec("Move", fail=fail_in.get("Move", ())), on={"go": "Next"})
            a.state("Next", rec("Next", fail=fail_in.get("Next", ())))
    if abort:
        b.abort("Aborted", rec("Aborted"))
    return b.build()


def test_raising_tick_action_aborts_and_exits_every_active_state():
    rec = Recorder()
    m = Machine(faulty_chart(rec, fail_in={"Move": ("tick",)}), clock=ManualClock()).start()
    rec.take()
    m.tick()
    assert m.final_state == "Aborted"
    assert m.faults == ["RuntimeError in Move.on_tick: Move tick failed"]
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("halt", "Arm"),
        ("exit", "Arm"),
        ("halt", "Cell"),
        ("exit", "Cell"),
        ("entry", "Aborted"),
    ]
    last = m.trace[-1]
    assert (last.source, last.target, last.event) == ("Move", "Aborted", "fault")
    assert "Move.on_tick" in last.reason
    assert m.configuration == ("Root", "Aborted")


def test_raising_entry_action_names_state_and_hook():
    rec = Recorder()
    m = Machine(faulty_chart(rec, fail_in={"Next": ("entry",)}), clock=ManualClock()).start()
    rec.take()
    m.send("go")
    assert m.final_state == "Aborted"
    assert m.faults == ["RuntimeError in Next.on_entry: Next entry failed"]
    # Next was entered (its entry ran), so its exit runs too.
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("entry", "Next"),
        ("halt", "Next"),
        ("exit", "Next"),
        ("halt", "Arm"),
        ("exit", "Arm"),
        ("halt", "Cell"),
        ("exit", "Cell"),
        ("entry", "Aborted"),
    ]


def test_raising_exit_action_during_abort_is_recorded_and_the_abort_completes():
    rec = Recorder()
    chart = faulty_chart(rec, fail_in={"Move": ("tick",), "Arm": ("exit",), "Cell": ("halt",)})
    m = Machine(chart, clock=ManualClock()).start()
    rec.take()
    m.tick()
    assert m.final_state == "Aborted"
    assert m.faults == [
        "RuntimeError in Move.on_tick: Move tick failed",
        "RuntimeError in Arm.on_exit: Arm exit failed",
        "RuntimeError in Cell.on_halt: Cell halt failed",
    ]
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("halt", "Arm"),
        ("exit", "Arm"),
        ("halt", "Cell"),
        ("exit", "Cell"),
        ("entry", "Aborted"),
    ]


def test_raising_exit_action_in_a_transition_is_not_run_twice_by_the_abort():
    rec = Recorder()
    m = Machine(faulty_chart(rec, fail_in={"Move": ("exit",)}), clock=ManualClock()).start()
    rec.take()
    m.send("go")
    assert m.final_state == "Aborted"
    assert m.faults == ["RuntimeError in Move.on_exit: Move exit failed"]
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("halt", "Arm"),
        ("exit", "Arm"),
        ("halt", "Cell"),
        ("exit", "Cell"),
        ("entry", "Aborted"),
    ]


def test_raising_transition_action_aborts_cleanly():
    rec = Recorder()

    def explode(ctx):
        raise ValueError("no plan")

    b = ChartBuilder("Root", events=("go",))
    b.state("A", rec("A"), on={"go": Transition("B", action=explode)})
    b.state("B", rec("B"))
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.send("go")
    assert m.final_state == "Aborted"
    assert m.faults == ["ValueError in A.action of 'go': no plan"]
    assert rec.take() == [("halt", "A"), ("exit", "A"), ("entry", "Aborted")]


def test_raising_guard_names_the_guard():
    def broken(ctx):
        raise KeyError("missing")

    b = ChartBuilder("Root", events=("go",))
    b.state("A", on={"go": Transition("B", guard=broken)})
    b.state("B")
    b.abort("Aborted")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("go")
    assert m.final_state == "Aborted"
    assert m.faults == ["KeyError in A.guard of 'go': 'missing'"]


def test_without_abort_state_the_fault_propagates():
    rec = Recorder()
    m = Machine(faulty_chart(rec, fail_in={"Arm": ("tick",)}, abort=False), clock=ManualClock())
    m.start()
    with pytest.raises(MachineFault, match=r"RuntimeError in Arm\.on_tick: Arm tick failed") as ei:
        m.tick()
    assert isinstance(ei.value.__cause__, RuntimeError)


def test_faulted_machine_is_finished_and_inert():
    rec = Recorder()
    m = Machine(faulty_chart(rec, fail_in={"Move": ("tick",)}), clock=ManualClock()).start()
    m.tick()
    rec.take()
    m.tick()
    m.send("go")
    assert rec.take() == [] and m.finished and len(m.trace) == 1


def test_abort_from_outside_stops_everything():
    rec = Recorder()
    seen = []
    m = Machine(faulty_chart(rec, fail_in={}), clock=ManualClock(4.0)).start()
    m.add_listener(seen.append)
    rec.take()
    m.abort("operator pressed stop")
    assert m.final_state == "Aborted"
    assert m.faults == ["operator pressed stop"]
    assert rec.take() == [
        ("halt", "Move"),
        ("exit", "Move"),
        ("halt", "Arm"),
        ("exit", "Arm"),
        ("halt", "Cell"),
        ("exit", "Cell"),
        ("entry", "Aborted"),
    ]
    assert [(r.t, r.target, r.event, r.reason) for r in seen] == [(4.0, "Aborted", "abort", "operator pressed stop")]
    m.abort("again")  # finished: nothing more happens
    assert m.faults == ["operator pressed stop"]


def test_abort_from_outside_without_abort_state_is_a_machine_fault():
    m = Machine(faulty_chart(Recorder(), fail_in={}, abort=False), clock=ManualClock()).start()
    with pytest.raises(MachineFault, match="^backend lost$"):
        m.abort("backend lost")
