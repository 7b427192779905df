"""W3C SCXML IRP tests on transition selection and transition types, translated
onto pickfsm: 403a-c (the optimal enabled transition set), 503 (targetless),
504 (external), 505 (internal = pickfsm `local=True`), 506 and 533 (an
internal transition that must behave as external).

pickfsm's parallel regions are composite states, so an SCXML atomic state
directly inside a <parallel> is a region holding one leaf (named `<region>a`);
the region carries the SCXML state's transitions and onexit.
"""

from __future__ import annotations

from dataclasses import dataclass

from pickfsm.engine import ALWAYS, ChartBuilder, Transition

from scxmlkit import TRUE, Irp, eq, finals, go, inc, otherwise, trace


@dataclass
class Vars:
    var1: int = 0
    var2: int = 0
    var3: int = 0
    var4: int = 0
    var5: int = 0


def checks(*steps: tuple[str, str, int]) -> list[tuple[str, dict]]:
    """The IRP tests' eventless chains: (state, key, value) -> next state if key==value, else fail."""
    out = []
    for i, (name, key, value) in enumerate(steps):
        nxt = steps[i + 1][0] if i + 1 < len(steps) else "Pass"
        out.append((name, {ALWAYS: [go(nxt, eq(key, value)), go("Fail", TRUE)]}))
    return out


def test_irp_403a_child_transition_preempts_parent_and_document_order_breaks_ties():
    """IRP 403a: s01 raises event1 and has two event1 transitions (to s02, then
    to fail): the first in document order wins, and s0's event1 -> fail is not
    considered. s02 raises event2; its own event2 transition has cond=false, so
    s0's event2 -> pass is taken. Maps directly (alternatives are a list)."""
    irp = Irp()
    ev = ("event1", "event2")
    b = ChartBuilder("Root", events=ev)
    with b.composite("s0", on={"event1": "Fail", "event2": "Pass"}) as s0:
        s0.state(
            "s01",
            irp.state("s01", entry=["event1"]),
            on=otherwise(ev, {"event1": [Transition("s02"), Transition("Fail")]}),
        )
        s0.state(
            "s02",
            irp.state("s02", entry=["event2"]),
            on={"event1": "Fail", "event2": Transition("Fail", guard=lambda ctx: False)},
        )
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert trace(m) == [("event1", "s01", "s02"), ("event2", "s0", "Pass")]
    assert irp.take() == [
        ("entry", "s01"),
        ("raise", "event1"),
        ("exit", "s01"),
        ("entry", "s02"),
        ("raise", "event2"),
        ("exit", "s02"),
        ("entry", "Pass"),
    ]


def test_irp_403b_a_transition_enabled_from_two_regions_is_taken_once():
    """IRP 403b: parallel p0 raises event1 and event2 on entry; p0's targetless
    event1 transition (var1+=1) is selected from both regions but must run once
    (s0's own event1 transition is never taken: p0's is nearer); region p0s1
    takes event2 to pass when var1==1, else to fail."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("event1", "event2"))
    with b.composite("s0", on={"event1": Transition.internal(action=inc("var2"))}) as s0:
        bump = {"event1": Transition.internal(action=inc("var1"))}
        with s0.parallel("p0", irp.state("p0", entry=["event1", "event2"]), on=bump) as p0:
            with p0.region("p0s1", on={"event2": [go("Pass", eq("var1", 1)), go("Fail")]}) as r:
                r.state("p0s1a")
            with p0.region("p0s2") as r:
                r.state("p0s2a")
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert (m.context["var1"], m.context["var2"]) == (1, 0)
    assert trace(m) == [("event1", "p0", "p0s1a"), ("event2", "p0s1", "Pass")]


def test_irp_403c_preemption_in_the_optimal_enabled_set():
    """IRP 403c: s0 raises event1. In parallel p0: p0s1 has targetless event1
    and event2 transitions; p0s2's event1 -> p0s1 (raising event2) blocks
    p0s3's event1 -> fail (same exit set, earlier in document order); p0s4's
    targetless "*" (var1+=1) conflicts with nothing and runs for both events.
    On event2, p0s3's own event2 -> s1 preempts the s0 event2 -> fail that p0s2
    inherits (its source is a descendant of s0). s1: var1==2 -> pass."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("event1", "event2"))
    stay = Transition.internal()
    count = Transition.internal(action=inc("var1"))
    with b.composite("s0", irp.state("s0", entry=["event1"]), on={"event2": "Fail"}) as s0:
        with s0.parallel("p0") as p0:
            with p0.region("p0s1", irp.state("p0s1"), on={"event1": stay, "event2": stay}) as r:
                r.state("p0s1a")
            with p0.region("p0s2", irp.state("p0s2"), on={"event1": go("p0s1", action=irp.raises("event2"))}) as r:
                r.state("p0s2a")
            with p0.region("p0s3", irp.state("p0s3"), on={"event1": "Fail", "event2": "s1"}) as r:
                r.state("p0s3a")
            with p0.region("p0s4", irp.state("p0s4"), on={"event1": count, "event2": count}) as r:
                r.state("p0s4a")
    b.state("s1", irp.state("s1"), on={ALWAYS: [go("Pass", eq("var1", 2)), go("Fail", TRUE)]})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert m.context["var1"] == 2
    assert trace(m) == [
        ("event1", "p0s1", "p0s1a"),
        ("event1", "p0s2", "p0s1"),
        ("event1", "p0s4", "p0s4a"),
        ("event2", "p0s1", "p0s1a"),
        ("event2", "p0s3", "s1"),
        ("event2", "p0s4", "p0s4a"),
        ("", "s1", "Pass"),
    ]
    regions = ["p0s1", "p0s2", "p0s3", "p0s4"]
    assert irp.take() == [
        ("entry", "s0"),
        ("raise", "event1"),
        *(("entry", r) for r in regions),
        *(("exit", r) for r in reversed(regions)),
        ("raise", "event2"),
        *(("entry", r) for r in regions),
        *(("exit", r) for r in reversed(regions)),
        ("exit", "s0"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]


def test_irp_503_targetless_transition_does_not_exit_its_source():
    """IRP 503: s2's targetless foo transition (var2+=1) must not exit s2 (var1
    counts s2's exits); bar goes to s3 when var2==1; s3 passes when var1==1.
    pickfsm: `Transition.internal(action=...)`."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("foo", "bar"))
    b.state("s1", irp.state("s1", entry=["foo", "bar"]), on={ALWAYS: go("s2", TRUE)})
    b.state(
        "s2",
        irp.state("s2", exit=[inc("var1")]),
        on={
            "foo": Transition.internal(action=inc("var2")),
            "bar": [go("s3", eq("var2", 1)), go("Fail")],
        },
    )
    for name, on in checks(("s3", "var1", 1)):
        b.state(name, irp.state(name), on=on)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert (m.context["var1"], m.context["var2"]) == (1, 1)
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("exit", "s1"),
        ("entry", "s2"),
        ("exit", "s2"),
        ("entry", "s3"),
        ("exit", "s3"),
        ("entry", "Pass"),
    ]


def test_irp_504_external_transition_exits_up_to_the_lcca():
    """IRP 504: parallel p (inside s2) takes foo to its own region ps1 (var4+=1):
    an external transition, so p and both regions are exited and re-entered, s2
    is not. bar -> s3 when var4==1; then p was exited twice (var1), ps1 twice
    (var2), ps2 twice (var3) and s2 once (var5)."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("foo", "bar"))
    b.state("s1", irp.state("s1", entry=["foo", "bar"]), on={ALWAYS: go("p", TRUE)})
    with b.composite("s2", irp.state("s2", exit=[inc("var5")])) as s2:
        on = {"foo": go("ps1", action=inc("var4")), "bar": [go("s3", eq("var4", 1)), go("Fail")]}
        with s2.parallel("p", irp.state("p", exit=[inc("var1")]), on=on) as p:
            with p.region("ps1", irp.state("ps1", exit=[inc("var2")])) as r:
                r.state("ps1a")
            with p.region("ps2", irp.state("ps2", exit=[inc("var3")])) as r:
                r.state("ps2a")
    for name, on in checks(("s3", "var1", 2), ("s4", "var2", 2), ("s5", "var3", 2), ("s6", "var5", 1)):
        b.state(name, on=on)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert [m.context[f"var{i}"] for i in range(1, 6)] == [2, 2, 2, 1, 1]
    p_in = [("entry", "p"), ("entry", "ps1"), ("entry", "ps2")]
    p_out = [("exit", "ps2"), ("exit", "ps1"), ("exit", "p")]
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("exit", "s1"),
        ("entry", "s2"),
        *p_in,
        *p_out,
        *p_in,
        *p_out,
        ("exit", "s2"),
        ("entry", "Pass"),
    ]


def test_irp_505_internal_transition_does_not_exit_its_source():
    """IRP 505: s1's type="internal" foo transition to its child s11 (var3+=1)
    exits and re-enters s11 (var2) but not s1 (var1). pickfsm:
    `Transition("s11", local=True)`. Then bar -> s2 (var3==1), s2 checks
    var1==1, s3 checks var2==2."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("foo", "bar"))
    on = {"foo": go("s11", action=inc("var3"), local=True), "bar": [go("s2", eq("var3", 1)), go("Fail")]}
    with b.composite("s1", irp.state("s1", entry=["foo", "bar"], exit=[inc("var1")]), on=on) as s1:
        s1.state("s11", irp.state("s11", exit=[inc("var2")]))
    for name, on in checks(("s2", "var1", 1), ("s3", "var2", 2)):
        b.state(name, on=on)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert [m.context[f"var{i}"] for i in (1, 2, 3)] == [1, 2, 1]
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("entry", "s11"),
        ("exit", "s11"),
        ("entry", "s11"),
        ("exit", "s11"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]


def test_irp_506_internal_transition_to_its_own_source_behaves_as_external():
    """IRP 506: s2's type="internal" foo transition targets s2 itself, not a
    proper descendant, so it is external: s2 and s21 are exited and re-entered.
    pickfsm: `local=True` is ignored when the target is not inside the source.
    bar -> s3 (var3==1); s2 was exited twice (var1), s21 twice (var2)."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("foo", "bar"))
    b.state("s1", irp.state("s1", entry=["foo", "bar"]), on={ALWAYS: go("s2", TRUE)})
    on = {"foo": go("s2", action=inc("var3"), local=True), "bar": [go("s3", eq("var3", 1)), go("Fail")]}
    with b.composite("s2", irp.state("s2", exit=[inc("var1")]), on=on) as s2:
        s2.state("s21", irp.state("s21", exit=[inc("var2")]))
    for name, on in checks(("s3", "var1", 2), ("s4", "var2", 2)):
        b.state(name, on=on)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert [m.context[f"var{i}"] for i in (1, 2, 3)] == [2, 2, 1]
    s2_in, s2_out = [("entry", "s2"), ("entry", "s21")], [("exit", "s21"), ("exit", "s2")]
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("exit", "s1"),
        *s2_in,
        *s2_out,
        *s2_in,
        *s2_out,
        ("entry", "Pass"),
    ]


def test_irp_533_internal_transition_from_a_parallel_state_is_external():
    """IRP 533: parallel p's type="internal" foo transition to its region ps1
    (var4+=1) has a source that is not compound, so it is external: p, ps1 and
    ps2 are all exited and re-entered. pickfsm: `local=True` on a parallel
    source is external. bar -> s2 (var4==1); then p, ps1, ps2 each exited twice."""
    irp = Irp()
    b = ChartBuilder("Root", context=Vars, events=("foo", "bar"))
    b.state("s1", irp.state("s1", entry=["foo", "bar"]), on={ALWAYS: go("p", TRUE)})
    on = {"foo": go("ps1", action=inc("var4"), local=True), "bar": [go("s2", eq("var4", 1)), go("Fail")]}
    with b.parallel("p", irp.state("p", exit=[inc("var1")]), on=on) as p:
        with p.region("ps1", irp.state("ps1", exit=[inc("var2")])) as r:
            r.state("ps1a")
        with p.region("ps2", irp.state("ps2", exit=[inc("var3")])) as r:
            r.state("ps2a")
    for name, on in checks(("s2", "var1", 2), ("s3", "var2", 2), ("s4", "var3", 2)):
        b.state(name, on=on)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert [m.context[f"var{i}"] for i in (1, 2, 3, 4)] == [2, 2, 2, 1]
    p_in = [("entry", "p"), ("entry", "ps1"), ("entry", "ps2")]
    p_out = [("exit", "ps2"), ("exit", "ps1"), ("exit", "p")]
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("exit", "s1"),
        *p_in,
        *p_out,
        *p_in,
        *p_out,
        ("entry", "Pass"),
    ]
