"""W3C SCXML IRP tests on the order of entry, exit and transition content,
translated onto pickfsm: 375/377 (onentry/onexit content in document order),
376 (each handler a separate block), 404 (exit order), 405 (transition
content order), 406 (entry order), 407 (onexit runs), 409/411 (the
configuration as states are exited/entered), 412 (initial transition content).

The SCXML tests raise an event per step and check the order the events come
in; here every step also goes into one log, and the exact log is asserted.
pickfsm has one on_entry and one on_exit per state, so several <onentry>
blocks become statements of one hook, in document order.
"""

from __future__ import annotations

from dataclasses import dataclass

from pickfsm.engine import ALWAYS, ChartBuilder, Machine, ManualClock

from enginekit import Recorder
from scxmlkit import TRUE, Irp, chain, drops, eq, finals, go, inc, otherwise, trace


@dataclass
class Vars:
    var1: int = 0


def test_irp_375_onentry_content_runs_in_document_order():
    """IRP 375: s0 has two onentry blocks raising event1 then event2; s0 takes
    event1 to s1, s1 takes event2 to pass ("*" -> fail). Here: one on_entry
    raising both, in that order."""
    irp = Irp()
    ev = ("event1", "event2")
    b = ChartBuilder("Root", events=ev)
    b.state("s0", irp.state("s0", entry=["event1", "event2"]), on=otherwise(ev, {"event1": "s1"}))
    b.state("s1", irp.state("s1"), on=otherwise(ev, {"event2": "Pass"}))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s0"),
        ("raise", "event1"),
        ("raise", "event2"),
        ("exit", "s0"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]


def illegal_send(ctx):
    raise RuntimeError("illegal send target")


def test_irp_376_error_in_on_entry_is_a_fault_that_ends_in_the_abort_state():
    """IRP 376: the first onentry block fails (an illegal <send>), the second
    must still increment var1, and var1==2 leads to pass. pickfsm differs by
    design: a hook is one Python function, so an exception ends it (the bump
    after it never runs), and an exception in a hook is a fault. Asserted: the
    machine exits every active state (on_halt, then on_exit, innermost first,
    the failing state included), enters the abort state, records the fault,
    and drops the event raised before the error."""
    irp = Irp()
    rec = Recorder()
    rec.log = irp.log  # one log for both kinds of state
    b = ChartBuilder("Root", context=Vars, events=("event1",))
    with b.composite("s0", rec("s0")) as s0:
        # the first <onentry> block raises event1, then fails; the second bumps var1
        s0.state("s01", irp.state("s01", entry=["event1", illegal_send, inc("var1")]), on={"event1": "s02"})
        s0.state("s02", rec("s02"), on={ALWAYS: [go("Pass", eq("var1", 1)), go("Fail", TRUE)]})
    finals(b, irp)
    b.abort("Aborted", rec("Aborted"))
    m = irp.start(b.build())
    assert m.final_state == "Aborted"
    assert m.configuration == ("Root", "Aborted")
    assert irp.take() == [
        ("entry", "s0"),
        ("entry", "s01"),
        ("raise", "event1"),
        ("exit", "s01"),
        ("halt", "s0"),
        ("exit", "s0"),
        ("entry", "Aborted"),
    ]
    assert m.context["var1"] == 0
    assert len(m.faults) == 1 and "RuntimeError" in m.faults[0] and "s01" in m.faults[0]
    assert drops(m) == ["event1"]


def test_irp_376_a_failing_exit_hook_does_not_stop_the_next_one():
    """IRP 376 (the separate-block rule where pickfsm has it): on the way to the
    abort state every hook runs on its own, so s01's failing on_exit is recorded
    and s0's on_halt/on_exit still run, then the abort state is entered."""
    rec = Recorder()
    b = ChartBuilder("Root")
    with b.composite("s0", rec("s0")) as s0:
        s0.state("s01", rec("s01", fail=("exit",)))
    b.abort("Aborted", rec("Aborted"))
    m = Machine(b.build(), clock=ManualClock()).start()
    rec.take()
    m.abort("operator stop")
    assert rec.take() == [
        ("halt", "s01"),
        ("exit", "s01"),
        ("halt", "s0"),
        ("exit", "s0"),
        ("entry", "Aborted"),
    ]
    assert m.final_state == "Aborted"
    assert m.faults[0] == "operator stop"
    assert len(m.faults) == 2 and "s01" in m.faults[1] and "on_exit" in m.faults[1]


def test_irp_377_onexit_content_runs_in_document_order():
    """IRP 377: s0 has two onexit blocks raising event1 then event2 and an
    eventless transition to s1; s1 takes event1 to s2, s2 takes event2 to pass
    ("*" -> fail). Here: one on_exit raising both, in that order."""
    irp = Irp()
    ev = ("event1", "event2")
    b = ChartBuilder("Root", events=ev)
    b.state("s0", irp.state("s0", exit=["event1", "event2"]), on={ALWAYS: go("s1", TRUE)})
    b.state("s1", irp.state("s1"), on=otherwise(ev, {"event1": "s2"}))
    b.state("s2", irp.state("s2"), on=otherwise(ev, {"event2": "Pass"}))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s0"),
        ("exit", "s0"),
        ("raise", "event1"),
        ("raise", "event2"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "s2"),
        ("exit", "s2"),
        ("entry", "Pass"),
    ]


def test_irp_404_exit_order_then_transition_content_then_entry():
    """IRP 404: leaving parallel s01p (regions s01p1, s01p2) by its eventless
    transition to s02 must raise event1 (s01p2's onexit), event2 (s01p1's),
    event3 (s01p's), then event4 (the transition's content): children before
    parents, reverse document order between siblings, content after all exits.
    pickfsm regions are composites, so each holds a leaf (exited first)."""
    irp = Irp()
    ev = ("event1", "event2", "event3", "event4")
    b = ChartBuilder("Root", events=ev)
    with b.composite("s0") as s0:
        p = irp.state("s01p", exit=["event3"])
        with s0.parallel("s01p", p, on={ALWAYS: go("s02", TRUE, action=irp.raises("event4"))}) as par:
            with par.region("s01p1", irp.state("s01p1", exit=["event2"])) as r:
                r.state("a1", irp.state("a1"))
            with par.region("s01p2", irp.state("s01p2", exit=["event1"])) as r:
                r.state("a2", irp.state("a2"))
        chain(s0, irp, ev, ev, ["s02", "s03", "s04", "s05"])
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    log = irp.take()
    assert log[:5] == [("entry", "s01p"), ("entry", "s01p1"), ("entry", "a1"), ("entry", "s01p2"), ("entry", "a2")]
    assert log[5:15] == [
        ("exit", "a2"),
        ("exit", "s01p2"),
        ("raise", "event1"),
        ("exit", "a1"),
        ("exit", "s01p1"),
        ("raise", "event2"),
        ("exit", "s01p"),
        ("raise", "event3"),
        ("raise", "event4"),
        ("entry", "s02"),
    ]
    assert [e for e, _, _ in trace(m)] == ["", *ev]


def test_irp_405_transition_content_in_document_order_after_all_exits():
    """IRP 405: in parallel s01p, s01p11 and s01p21 both leave by eventless
    transitions in one microstep. Exits first, in reverse document order
    (s01p21's onexit raises event1, s01p11's event2), then the transitions'
    content in document order (event3, event4); s01p's event1 -> s02, then
    s02..s04 take event2..event4 in turn to pass ("*" -> fail)."""
    irp = Irp()
    ev = ("event1", "event2", "event3", "event4")
    b = ChartBuilder("Root", events=ev)
    with b.composite("s0") as s0:
        with s0.parallel("s01p", on={"event1": "s02"}) as par:
            with par.region("s01p1") as r:
                t = go("s01p12", TRUE, action=irp.raises("event3"))
                r.state("s01p11", irp.state("s01p11", exit=["event2"]), on={ALWAYS: t})
                r.state("s01p12", irp.state("s01p12"))
            with par.region("s01p2") as r:
                t = go("s01p22", TRUE, action=irp.raises("event4"))
                r.state("s01p21", irp.state("s01p21", exit=["event1"]), on={ALWAYS: t})
                r.state("s01p22", irp.state("s01p22"))
        chain(s0, irp, ev, ev[1:], ["s02", "s03", "s04"])
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take()[:12] == [
        ("entry", "s01p11"),
        ("entry", "s01p21"),
        ("exit", "s01p21"),
        ("raise", "event1"),
        ("exit", "s01p11"),
        ("raise", "event2"),
        ("raise", "event3"),
        ("raise", "event4"),
        ("entry", "s01p12"),
        ("entry", "s01p22"),
        ("exit", "s01p22"),
        ("exit", "s01p12"),
    ]
    assert trace(m) == [
        ("", "s01p11", "s01p12"),
        ("", "s01p21", "s01p22"),
        ("event1", "s01p", "s02"),
        ("event2", "s02", "s03"),
        ("event3", "s03", "s04"),
        ("event4", "s04", "Pass"),
    ]


def test_irp_406_entry_order_after_transition_content():
    """IRP 406: s01's eventless transition to parallel s0p2 raises event1 (its
    content), then entry raises event2 (s0p2's onentry), event3 (region
    s01p21's), event4 (region s01p22's): content first, then parents before
    children, document order between siblings. pickfsm regions each hold a leaf."""
    irp = Irp()
    ev = ("event1", "event2", "event3", "event4")
    b = ChartBuilder("Root", events=ev)
    with b.composite("s0") as s0:
        s0.state("s01", irp.state("s01"), on={ALWAYS: go("s0p2", TRUE, action=irp.raises("event1"))})
        with s0.parallel("s0p2", irp.state("s0p2", entry=["event2"]), on={"event1": "s03"}) as par:
            with par.region("s01p21", irp.state("s01p21", entry=["event3"])) as r:
                r.state("b1", irp.state("b1"))
            with par.region("s01p22", irp.state("s01p22", entry=["event4"])) as r:
                r.state("b2", irp.state("b2"))
        chain(s0, irp, ev, ev[1:], ["s03", "s04", "s05"])
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take()[:10] == [
        ("entry", "s01"),
        ("exit", "s01"),
        ("raise", "event1"),
        ("entry", "s0p2"),
        ("raise", "event2"),
        ("entry", "s01p21"),
        ("raise", "event3"),
        ("entry", "b1"),
        ("entry", "s01p22"),
        ("raise", "event4"),
    ]
    assert [e for e, _, _ in trace(m)] == ["", *ev]


def test_irp_407_onexit_content_runs():
    """IRP 407: s0's onexit increments var1 as the eventless transition to s1
    leaves it; s1 goes to pass when var1==1, else to fail."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars)
    b.state("s0", irp.state("s0", exit=[inc("var1")]), on={ALWAYS: go("s1", TRUE)})
    b.state("s1", irp.state("s1"), on={ALWAYS: [go("Pass", eq("var1", 1)), go("Fail", TRUE)]})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert m.context["var1"] == 1
    assert irp.take() == [("entry", "s0"), ("exit", "s0"), ("entry", "s1"), ("exit", "s1"), ("entry", "Pass")]


def test_irp_409_states_leave_the_configuration_as_they_are_exited():
    """IRP 409: when s01's onexit runs, its child s011 has already been exited,
    so In('s011') is false and event1 (-> fail) is not raised; s0's timeout
    leads to pass. pickfsm: the timeout is s0's own `timeout=1.0`, fired by a
    tick once the clock has moved past it. pickfsm also takes a state out of
    the configuration before its own on_exit runs (documented; SCXML removes it
    after its onexit), so In('s01') is false there too."""
    irp = Irp()
    b = ChartBuilder("Root", events=("event1",))

    def check(ctx):
        inside = irp.machine.is_active("s011")
        irp.log.append(("In(s011)", inside))
        irp.log.append(("In(s01)", irp.machine.is_active("s01")))
        if inside:
            irp.raise_event("event1")

    with b.composite("s0", irp.state("s0"), on={"timeout": "Pass", "event1": "Fail"}, timeout=1.0) as s0:
        with s0.composite("s01", irp.state("s01", exit=[check])) as s01:
            s01.state("s011", irp.state("s011"), on={ALWAYS: go("s02", TRUE)})
        s0.state("s02", irp.state("s02"))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.configuration == ("Root", "s0", "s02")
    irp.clock.advance(1.0)
    m.tick()
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s0"),
        ("entry", "s01"),
        ("entry", "s011"),
        ("exit", "s011"),
        ("exit", "s01"),
        ("In(s011)", False),
        ("In(s01)", False),
        ("entry", "s02"),
        ("exit", "s02"),
        ("exit", "s0"),
        ("entry", "Pass"),
    ]
    assert trace(m)[-1] == ("timeout", "s0", "Pass")


def test_irp_411_states_join_the_configuration_before_their_onentry():
    """IRP 411: when s0's onentry runs, s01 is not active yet (In('s01') false:
    event1 -> fail is not raised); when s01's runs, s01 is active (event2 -> pass)."""
    irp = Irp()
    b = ChartBuilder("Root", events=("event1", "event2"))

    def raise_if_in_s01(event):
        def step(ctx):
            inside = irp.machine.is_active("s01")
            irp.log.append(("In(s01)", inside))
            if inside:
                irp.raise_event(event)

        return step

    s0 = irp.state("s0", entry=[raise_if_in_s01("event1")])
    with b.composite("s0", s0, on={"event1": "Fail", "event2": "Pass"}) as c:
        c.state("s01", irp.state("s01", entry=[raise_if_in_s01("event2")]))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s0"),
        ("In(s01)", False),
        ("entry", "s01"),
        ("In(s01)", True),
        ("raise", "event2"),
        ("exit", "s01"),
        ("exit", "s0"),
        ("entry", "Pass"),
    ]


def test_irp_412_initial_transition_content_after_parent_entry_before_child_entry():
    """IRP 412: s01's onentry raises event1, its <initial> transition's content
    event2, and its child s011's onentry event3; s011's eventless transition
    goes to s02, and s02..s04 take event1..event3 in turn to pass ("*" ->
    fail). pickfsm: `initial=Transition("s011", action=...)`."""
    irp = Irp()
    ev = ("event1", "event2", "event3")
    b = ChartBuilder("Root", events=ev)
    with b.composite("s0", irp.state("s0"), on={"event1": "Fail", "event2": "Pass"}) as s0:
        init = go("s011", action=irp.raises("event2"))
        with s0.composite("s01", irp.state("s01", entry=["event1"]), initial=init) as s01:
            s01.state("s011", irp.state("s011", entry=["event3"]), on={ALWAYS: go("s02", TRUE)})
        chain(s0, irp, ev, ev, ["s02", "s03", "s04"])
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take()[:9] == [
        ("entry", "s0"),
        ("entry", "s01"),
        ("raise", "event1"),
        ("raise", "event2"),
        ("entry", "s011"),
        ("raise", "event3"),
        ("exit", "s011"),
        ("exit", "s01"),
        ("entry", "s02"),
    ]
    assert [e for e, _, _ in trace(m)] == ["", *ev]
