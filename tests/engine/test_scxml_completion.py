"""W3C SCXML IRP tests on completion events, translated onto pickfsm: 372
(done.state after the final state's onentry), 416 (compound), 417 (parallel),
570 (the regions' done events, then the parallel's).

SCXML's `done.state.<id>` is pickfsm's `done.<Name>` (`done_event(name)`); in
a state's own `on`, the key DONE means that state's completion event.
"""

from __future__ import annotations

from dataclasses import dataclass

from pickfsm.engine import ALWAYS, DONE, ChartBuilder, Guard, Transition, done_event, keys

from scxmlkit import TRUE, Irp, drops, eq, finals, go, otherwise, setv, trace


@dataclass
class Vars:
    Var1: int = 1


def test_irp_372_done_event_comes_after_the_final_states_onentry():
    """IRP 372: s0's only child is final s0final, whose onentry sets Var1=2 and
    onexit Var1=3; s0 takes done.state.s0 to pass only if Var1==2 when the
    event is processed, i.e. after the onentry and before the onexit."""
    irp = Irp()
    seen = []
    b = ChartBuilder("Root", context=Vars)
    cond = Guard(lambda ctx: seen.append(ctx.Var1) or ctx.Var1 == 2, keys("Var1"), "Var1==2")
    with b.composite("s0", irp.state("s0"), on={DONE: [go("Pass", cond), go("Fail")]}) as s0:
        s0.final("s0final", irp.state("s0final", entry=[setv("Var1", 2)], exit=[setv("Var1", 3)]))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert seen == [2]
    assert m.context["Var1"] == 3
    assert trace(m) == [("done.s0", "s0", "Pass")]
    assert irp.take() == [
        ("entry", "s0"),
        ("entry", "s0final"),
        ("exit", "s0final"),
        ("exit", "s0"),
        ("entry", "Pass"),
    ]


def test_irp_416_done_event_of_a_compound_state():
    """IRP 416: s111's eventless transition enters s11's final child s11final,
    which raises done.state.s11; s11 takes it to pass."""
    irp = Irp()
    b = ChartBuilder("Root")
    with b.composite("s1", irp.state("s1")) as s1:
        with s1.composite("s11", irp.state("s11"), on={done_event("s11"): "Pass"}) as s11:
            s11.state("s111", irp.state("s111"), on={ALWAYS: go("s11final", TRUE)})
            s11.final("s11final", irp.state("s11final"))
    b.final("Pass", irp.state("Pass"))  # no "fail": pickfsm refuses a state nothing enters
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert trace(m) == [("", "s111", "s11final"), ("done.s11", "s11", "Pass")]
    assert irp.take() == [
        ("entry", "s1"),
        ("entry", "s11"),
        ("entry", "s111"),
        ("exit", "s111"),
        ("entry", "s11final"),
        ("exit", "s11final"),
        ("exit", "s11"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
    assert drops(m) == []


def test_irp_417_done_event_of_a_parallel_state_when_all_regions_are_final():
    """IRP 417: both regions of s1p1 reach their final states (by eventless
    transitions, in one microstep); then done.state.s1p1 is raised and s1p1
    takes it to pass. Each region's own done.state event comes first; nothing
    handles them here, so pickfsm drops them (counted in `drops`)."""
    irp = Irp()
    b = ChartBuilder("Root")
    with b.composite("s1") as s1:
        with s1.parallel("s1p1", irp.state("s1p1"), on={DONE: "Pass"}) as p:
            for r in ("s1p11", "s1p12"):
                with p.region(r) as reg:
                    reg.state(f"{r}1", irp.state(f"{r}1"), on={ALWAYS: go(f"{r}final", TRUE)})
                    reg.final(f"{r}final", irp.state(f"{r}final"))
    b.final("Pass", irp.state("Pass"))
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert trace(m) == [("", "s1p111", "s1p11final"), ("", "s1p121", "s1p12final"), ("done.s1p1", "s1p1", "Pass")]
    assert drops(m) == ["done.s1p11", "done.s1p12"]
    assert irp.take() == [
        ("entry", "s1p1"),
        ("entry", "s1p111"),
        ("entry", "s1p121"),
        ("exit", "s1p121"),
        ("exit", "s1p111"),
        ("entry", "s1p11final"),
        ("entry", "s1p12final"),
        ("exit", "s1p12final"),
        ("exit", "s1p11final"),
        ("exit", "s1p1"),
        ("entry", "Pass"),
    ]


def test_irp_417_no_done_event_while_one_region_is_not_final():
    """IRP 417 (the converse, our addition): with only one region final,
    done.state.s1p1 is not raised; it comes when the second region gets there."""
    irp = Irp()
    b = ChartBuilder("Root", events=("finish",))
    with b.parallel("s1p1", on={DONE: "Pass"}) as p:
        with p.region("s1p11") as reg:
            reg.state("s1p111", on={ALWAYS: go("s1p11final", TRUE)})
            reg.final("s1p11final")
        with p.region("s1p12") as reg:
            reg.state("s1p121", on={"finish": "s1p12final"})
            reg.final("s1p12final")
    b.final("Pass", irp.state("Pass"))
    m = irp.start(b.build())
    assert m.active_leaves == ("s1p11final", "s1p121")
    assert drops(m) == ["done.s1p11"] and not m.finished
    m.send("finish")
    assert m.final_state == "Pass"
    assert drops(m) == ["done.s1p11", "done.s1p12"]


def test_irp_570_region_done_events_come_before_the_parallels():
    """IRP 570: p0 raises e1 and e2 on entry; e1 sends region p0s1 to its final
    state, e2 region p0s2. p0 records done.state.p0s1 (Var1=1, targetless) and
    takes done.state.p0s2 to s1; done.state.p0 (raised when both regions are
    final, after theirs) must still be processed, in s1: pass if Var1==1.
    Every other event in s1 -> fail ("*")."""
    irp = Irp()
    ev = ("e1", "e2")
    b = ChartBuilder("Root", context=Vars, events=ev)
    on = {done_event("p0s1"): Transition.internal(action=setv("Var1", 1)), done_event("p0s2"): "s1"}
    with b.parallel("p0", irp.state("p0", entry=["e1", "e2"]), on=on) as p0:
        for r, e in (("p0s1", "e1"), ("p0s2", "e2")):
            with p0.region(r) as reg:
                reg.state(f"{r}1", on={e: f"{r}final"})
                reg.final(f"{r}final")
    s1_on = otherwise((*ev, "done.p0s1", "done.p0s2"), {done_event("p0"): [go("Pass", eq("Var1", 1)), go("Fail")]})
    b.state("s1", irp.state("s1"), on=s1_on)
    finals(b, irp)
    m = irp.start(b.build(), initial={"Var1": 0})
    assert [(e, via) for e, via, _ in trace(m)] == [
        ("e1", "p0s11"),
        ("e2", "p0s21"),
        ("done.p0s1", "p0"),
        ("done.p0s2", "p0"),
        ("done.p0", "s1"),
    ]
    assert m.final_state == "Pass"
    assert m.context["Var1"] == 1
    assert drops(m) == []
