"""Fault paths: livelocks, failures during the abort, Ctrl-C during the abort, and
nothing lost in silence (unknown events, undeclared outcomes, stale and unhandled events)."""

from __future__ import annotations

from collections import Counter
from typing import Any

import pytest

from pickfsm.engine import (
    ALWAYS,
    ChartBuilder,
    LivelockError,
    Machine,
    MachineFault,
    ManualClock,
    State,
    Transition,
    UnknownEventError,
)

from enginekit import Recorder, check_configuration

MAX_STEPS = 50


def every_entered_state_was_exited(log: list[tuple[str, str]], but: tuple[str, ...] = ()) -> None:
    entries = Counter(name for hook, name in log if hook == "entry" and name not in but)
    exits = Counter(name for hook, name in log if hook == "exit" and name not in but)
    assert entries == exits


# --------------------------------------------------------------------------- (a) livelock


def ping_pong_chart(rec: Recorder, *, eventless: bool, abort: bool = True):
    """Ping and Pong inside Loop send the machine back and forth forever: by their
    entry outcomes, or by eventless transitions whose guards always hold."""
    b = ChartBuilder("Root", events=("go",))
    b.state("Idle", rec("Idle"), on={"go": "Ping"})
    with b.composite("Loop", rec("Loop")) as lp:
        if eventless:
            lp.state("Ping", rec("Ping"), on={ALWAYS: Transition("Pong", guard=lambda ctx: True)})
            lp.state("Pong", rec("Pong"), on={ALWAYS: Transition("Ping", guard=lambda ctx: True)})
        else:
            lp.state("Ping", rec("Ping", outcomes=("pong",), entry="pong"), on={"pong": "Pong"})
            lp.state("Pong", rec("Pong", outcomes=("ping",), entry="ping"), on={"ping": "Ping"})
    if abort:
        b.abort("Aborted", rec("Aborted"))
    return b.build()


@pytest.mark.parametrize("eventless", [False, True], ids=["outcomes", "eventless"])
def test_livelock_ends_in_the_abort_state_with_every_exit_run(eventless: bool):
    rec = Recorder()
    m = Machine(ping_pong_chart(rec, eventless=eventless), clock=ManualClock(), max_microsteps=MAX_STEPS).start()
    assert rec.take() == [("entry", "Idle")]
    m.send("go")
    log = rec.take()
    assert m.finished and m.final_state == "Aborted"
    assert m.configuration == ("Root", "Aborted")
    check_configuration(m)
    assert m.faults == [f"livelock: more than {MAX_STEPS} transitions for one event"]
    # go, then Ping <-> Pong until the limit (its exact boundary: the test below).
    taken = m.transitions_taken - 1  # the last one is the abort
    assert MAX_STEPS < taken <= MAX_STEPS + 2
    assert log[:4] == [("halt", "Idle"), ("exit", "Idle"), ("entry", "Loop"), ("entry", "Ping")]
    assert log[-1] == ("entry", "Aborted")
    # Every transition but go entered Ping or Pong, alternately, after go's Ping.
    loop = [name for hook, name in log[3:-1] if hook == "entry"]
    assert loop == ["Ping", "Pong"] * (taken // 2) + ["Ping"] * (taken % 2)
    # The abort exits what was active, innermost first, halting each.
    last = loop[-1]
    assert log[-5:-1] == [("halt", last), ("exit", last), ("halt", "Loop"), ("exit", "Loop")]
    every_entered_state_was_exited([("entry", "Idle"), *log[:-1]])
    rec_last = m.trace[-1]
    assert (rec_last.target, rec_last.event) == ("Aborted", "livelock")
    assert "livelock" in rec_last.reason
    # Further ticks, sends and posts do nothing (the drops say so).
    trace, taken = m.trace, m.transitions_taken
    for _ in range(3):
        m.tick()
    m.send("go")
    m.post("go")
    m.tick()
    assert rec.take() == []
    assert m.trace == trace and m.transitions_taken == taken
    assert m.configuration == ("Root", "Aborted")
    assert [d.why for d in m.drops][-2:] == ["the machine has finished in Aborted"] * 2


@pytest.mark.parametrize("eventless", [False, True], ids=["outcomes", "eventless"])
def test_livelock_without_an_abort_state_raises_livelock_error(eventless: bool):
    rec = Recorder()
    chart = ping_pong_chart(rec, eventless=eventless, abort=False)
    m = Machine(chart, clock=ManualClock(), max_microsteps=MAX_STEPS).start()
    with pytest.raises(LivelockError, match=rf"livelock: more than {MAX_STEPS} transitions for one event"):
        m.send("go")
    assert issubclass(LivelockError, MachineFault)


@pytest.mark.parametrize("eventless", [False, True], ids=["outcomes", "eventless"])
def test_livelock_limit_counts_the_triggering_microstep(eventless: bool):
    """More than max_microsteps microsteps for one event: `go` is the first of them, so
    microstep MAX_STEPS + 1 (go and MAX_STEPS loop transitions) is the one that raises,
    as at start(), where MAX_STEPS + 1 loop transitions run (test below)."""
    m = Machine(ping_pong_chart(Recorder(), eventless=eventless), clock=ManualClock(), max_microsteps=MAX_STEPS)
    m.start().send("go")
    assert m.final_state == "Aborted"
    assert m.transitions_taken == MAX_STEPS + 1 + 1  # and the abort


def test_livelock_at_start_aborts_before_start_returns():
    rec = Recorder()
    b = ChartBuilder("Root")
    b.state("Ping", rec("Ping", outcomes=("pong",), entry="pong"), on={"pong": "Pong"})
    b.state("Pong", rec("Pong", outcomes=("ping",), entry="ping"), on={"ping": "Ping"})
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock(), max_microsteps=MAX_STEPS).start()
    assert m.final_state == "Aborted"
    assert m.faults == [f"livelock: more than {MAX_STEPS} transitions for one event"]
    assert m.transitions_taken == MAX_STEPS + 1 + 1  # the initial entry is none; the abort is one
    every_entered_state_was_exited([e for e in rec.take() if e != ("entry", "Aborted")])


# --------------------------------------------------------------------------- (b) exits failing in the abort


def cell_chart(rec: Recorder, fail: dict[str, tuple[str, ...]]):
    """Two regions of Cell: Arm (Move) and Watch (Look), next to Root's Idle."""
    b = ChartBuilder("Root", events=("go",))
    with b.parallel("Cell", rec("Cell", fail=fail.get("Cell", ()))) as cell:
        with cell.region("Arm", rec("Arm", fail=fail.get("Arm", ()))) as arm:
            arm.state("Move", rec("Move", fail=fail.get("Move", ())), on={"go": "Moved"})
            arm.state("Moved", rec("Moved"))
        with cell.region("Watch", rec("Watch", fail=fail.get("Watch", ()))) as w:
            w.state("Look", rec("Look", fail=fail.get("Look", ())))
    b.abort("Aborted", rec("Aborted"))
    return b.build()


ABORT_EXITS = [
    ("halt", "Look"),
    ("exit", "Look"),
    ("halt", "Watch"),
    ("exit", "Watch"),
    ("halt", "Move"),
    ("exit", "Move"),
    ("halt", "Arm"),
    ("exit", "Arm"),
    ("halt", "Cell"),
    ("exit", "Cell"),
    ("entry", "Aborted"),
]


def test_exit_raising_during_an_abort_from_a_raising_tick():
    rec = Recorder()
    m = Machine(cell_chart(rec, {"Look": ("tick",), "Move": ("exit",)}), clock=ManualClock()).start()
    rec.take()
    m.tick()
    assert m.final_state == "Aborted" and m.configuration == ("Root", "Aborted")
    assert m.faults == [
        "RuntimeError in Look.on_tick: Look tick failed",
        "RuntimeError in Move.on_exit: Move exit failed",
    ]
    assert rec.take() == ABORT_EXITS  # Move's failing exit did not stop the others
    assert (m.trace[-1].source, m.trace[-1].target, m.trace[-1].event) == ("Look", "Aborted", "fault")


def test_exit_raising_during_an_abort_from_outside():
    rec = Recorder()
    m = Machine(cell_chart(rec, {"Watch": ("exit",), "Arm": ("halt",)}), clock=ManualClock()).start()
    rec.take()
    m.abort("operator pressed stop")
    assert m.final_state == "Aborted" and m.configuration == ("Root", "Aborted")
    assert m.faults == [
        "operator pressed stop",
        "RuntimeError in Watch.on_exit: Watch exit failed",
        "RuntimeError in Arm.on_halt: Arm halt failed",
    ]
    assert rec.take() == ABORT_EXITS
    last = m.trace[-1]
    assert (last.target, last.event, last.reason) == ("Aborted", "abort", "operator pressed stop")
    m.abort("again")  # finished: nothing more
    assert m.faults[-1] == "RuntimeError in Arm.on_halt: Arm halt failed"
    assert rec.take() == []


class ExitReturnsEvent(State):
    outcomes = ("oops",)

    def on_exit(self, ctx: Any) -> str:
        return "oops"


def test_exit_returning_an_event_during_an_abort_is_recorded_and_ignored():
    rec = Recorder()
    b = ChartBuilder("Root")
    b.state("Work", ExitReturnsEvent(), on={"oops": "Other"})
    b.state("Other", rec("Other"))
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock()).start()
    m.abort("stop")
    assert m.final_state == "Aborted"
    assert m.faults == ["stop", "state 'Work': on_exit returned an event (ignored)"]
    assert rec.take() == [("entry", "Aborted")]
    assert m.dropped_events == 0 and m.transitions_taken == 1  # the abort


# --------------------------------------------------------------------------- (c) Ctrl-C in the abort


class Interrupting(State):
    """on_halt logs, then raises KeyboardInterrupt (as if Ctrl-C came in the safe stop)."""

    def __init__(self, name: str, log: list[tuple[str, str]]) -> None:
        self.name, self.log = name, log

    def on_halt(self, ctx: Any) -> None:
        self.log.append(("halt", self.name))
        raise KeyboardInterrupt

    def on_exit(self, ctx: Any) -> None:
        self.log.append(("exit", self.name))


def interrupt_chart(rec: Recorder):
    b = ChartBuilder("Root")
    with b.parallel("Cell", rec("Cell")) as cell:
        with cell.region("Arm", Interrupting("Arm", rec.log)) as arm:
            arm.state("Move", rec("Move"))
        with cell.region("Watch", rec("Watch")) as w:
            w.state("Look", rec("Look", fail=("tick",)))
    b.abort("Aborted", rec("Aborted"))
    return b.build()


@pytest.mark.parametrize("trigger", ["fault", "outside"])
def test_keyboard_interrupt_in_on_halt_is_held_until_the_abort_is_done(trigger: str):
    rec = Recorder()
    m = Machine(interrupt_chart(rec), clock=ManualClock()).start()
    rec.take()
    with pytest.raises(KeyboardInterrupt):
        if trigger == "fault":
            m.tick()  # Look's tick raises: abort
        else:
            m.abort("stop")
    assert rec.take() == ABORT_EXITS  # Arm's exit and everything after it still ran
    assert m.final_state == "Aborted" and m.configuration == ("Root", "Aborted")
    check_configuration(m)
    first = "RuntimeError in Look.on_tick: Look tick failed" if trigger == "fault" else "stop"
    assert m.faults == [first, "KeyboardInterrupt in Arm.on_halt (held until the abort was done)"]
    m.tick()  # the machine is usable (and finished) afterwards
    assert rec.take() == []


def test_keyboard_interrupt_in_a_listener_of_the_abort_is_held_until_the_abort_is_done():
    """A Ctrl-C while a listener records the abort transition must not skip the safe stop."""
    rec = Recorder()
    b = ChartBuilder("Root")
    b.state("Work", rec("Work"))
    b.abort("Aborted", rec("Aborted"))

    def listener(r: Any) -> None:
        if r.target == "Aborted":
            raise KeyboardInterrupt

    m = Machine(b.build(), clock=ManualClock(), listeners=[listener]).start()
    rec.take()
    with pytest.raises(KeyboardInterrupt):
        m.abort("stop")
    assert rec.take() == [("halt", "Work"), ("exit", "Work"), ("entry", "Aborted")]
    assert m.final_state == "Aborted"


# --------------------------------------------------------------------------- (d) nothing silent


def test_misspelt_event_raises_with_a_hint_on_send_and_post():
    b = ChartBuilder("Root", events=("grasp",))
    b.state("Idle", on={"grasp": "Hold"})
    b.state("Hold")
    m = Machine(b.build(), clock=ManualClock()).start()
    with pytest.raises(UnknownEventError, match=r"'grap'.*did you mean 'grasp'\?"):
        m.send("grap")
    with pytest.raises(UnknownEventError, match=r"did you mean 'grasp'\?"):
        m.post("grasq")
    with pytest.raises(UnknownEventError) as info:
        m.send("zzzzzz")
    assert "did you mean" not in str(info.value)
    m.tick()
    assert m.configuration == ("Root", "Idle") and m.dropped_events == 0 and m.transitions_taken == 0


class Close(State):
    outcomes = ("contact",)

    def on_tick(self, ctx: Any) -> str:
        return "contcat"


def test_undeclared_outcome_is_a_fault_naming_state_and_event():
    rec = Recorder()
    b = ChartBuilder("Root")
    with b.composite("Grasp", rec("Grasp")) as g:
        g.state("Close", Close(), on={"contact": "Verify"})
        g.state("Verify", rec("Verify"))
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.tick()
    assert m.final_state == "Aborted"
    assert len(m.faults) == 1
    fault = m.faults[0]
    assert "'Close'" in fault and "'contcat'" in fault and "contact" in fault
    assert rec.take() == [("halt", "Grasp"), ("exit", "Grasp"), ("entry", "Aborted")]
    assert m.trace[-1].event == "fault" and "contcat" in m.trace[-1].reason


def test_undeclared_outcome_without_an_abort_state_raises_machine_fault():
    b = ChartBuilder("Root")
    b.state("Close", Close(), on={"contact": "Verify"})
    b.state("Verify")
    m = Machine(b.build(), clock=ManualClock()).start()
    with pytest.raises(MachineFault, match=r"'Close'.*'contcat'"):
        m.tick()


class ExitReturns(State):
    def on_exit(self, ctx: Any) -> str:
        return "go"


def test_on_exit_returning_an_event_is_a_fault():
    rec = Recorder()
    b = ChartBuilder("Root", events=("go",))
    b.state("A", ExitReturns(), on={"go": "B"})
    b.state("B", rec("B"))
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.send("go")
    assert m.final_state == "Aborted"
    assert len(m.faults) == 1 and "'A'" in m.faults[0] and "on_exit returned an event" in m.faults[0]
    assert m.trace[-1].event == "fault"


class Raiser(State):
    def __init__(self, outcome: str, log: list[str], name: str) -> None:
        self.outcomes = (outcome,)
        self.outcome, self.log, self.name = outcome, log, name

    def on_tick(self, ctx: Any) -> str:
        self.log.append(self.name)
        return self.outcome


def test_event_of_a_child_whose_parent_was_left_earlier_in_the_tick_is_stale():
    """Ticks run outermost first: Job raises `cancel` (leaving Job), then its child
    Work raises `worked`; by the time `worked` comes up, Work has been left."""
    ticked: list[str] = []
    b = ChartBuilder("Root")
    with b.composite("Job", Raiser("cancel", ticked, "Job"), on={"cancel": "Idle"}) as job:
        job.state("Work", Raiser("worked", ticked, "Work"), on={"worked": "Check"})
        job.state("Check")
    b.state("Idle")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.tick()
    assert ticked == ["Job", "Work"]
    assert m.configuration == ("Root", "Idle")
    assert [(r.source, r.target, r.event) for r in m.trace] == [("Job", "Idle", "cancel")]
    assert m.dropped_events == 1
    (drop,) = m.drops
    assert drop.event == "worked"
    assert "stale" in drop.why and "Work" in drop.why
    assert m.faults == []


def test_event_with_no_enabled_transition_anywhere_is_counted_and_listed():
    b = ChartBuilder("Root", events=("go", "back"))
    with b.parallel("P") as p:
        with p.region("R1") as r1:
            r1.state("A", on={"go": Transition("B", guard=lambda ctx: False)})
            r1.state("B", on={"back": "A"})
        with p.region("R2") as r2:
            r2.state("C", on={"back": "D"})
            r2.state("D")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("go", "first try")  # A's guard is false, nothing else handles go
    m.send("back")  # C -> D (R1 in A does not handle it)
    m.send("back")  # now nobody: B is not active, D has no transition
    assert m.configuration == ("Root", "P", "R1", "A", "R2", "D")
    assert m.transitions_taken == 1
    assert m.dropped_events == 2
    assert [(d.event, d.reason) for d in m.drops] == [("go", "first try"), ("back", "")]
    for d in m.drops:
        assert "no transition enabled" in d.why and "A" in d.why
    single = ChartBuilder("Root", events=("go",))
    single.state("X", on={"go": Transition("Y", guard=lambda ctx: False)})
    single.state("Y")
    m1 = Machine(single.build(), clock=ManualClock()).start()
    m1.send("go")
    assert m1.dropped_events == 1 and "no transition of X" in m1.drops[0].why


# --------------------------------------------------------------------------- (e) the root's final state


class FinalRaises(State):
    outcomes = ("again",)

    def __init__(self, log: list[str]) -> None:
        self.log = log

    def on_entry(self, ctx: Any) -> str:
        self.log.append("entry Done")
        return "again"


def test_root_final_state_raising_an_event_ends_the_run_and_the_event_is_dropped():
    log: list[str] = []
    b = ChartBuilder("Root", events=("finish",), on={"again": "Work"})
    b.state("Work", on={"finish": "Done"})
    b.final("Done", FinalRaises(log))
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("finish")
    assert log == ["entry Done"]
    assert m.finished and m.final_state == "Done"
    assert m.configuration == ("Root", "Done")
    assert [(r.source, r.target, r.event) for r in m.trace] == [("Work", "Done", "finish")]
    assert m.transitions_taken == 1
    assert m.dropped_events == 1
    assert m.drops[0].event == "again" and "finished in Done" in m.drops[0].why
    assert m.faults == []
    m.tick()
    assert m.configuration == ("Root", "Done") and len(m.trace) == 1
