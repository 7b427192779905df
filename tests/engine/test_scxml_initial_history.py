"""W3C SCXML IRP tests on initial states and history, translated onto pickfsm:
355 (default initial = first child), 364 (initial attribute, <initial>
element, default; multiple deep targets), 387 (history defaults), 388 (history
restore, shallow and deep), 576 (the root's deep multi-target initial), 579
(history default content), 580 (a history state is never active).

pickfsm refuses a chart with a state no transition can enter, and the IRP
tests keep decoy states that a correct run never enters; `reach(...)` gives
those a root transition on UNREACHED, an event that is declared and never sent.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pickfsm.engine import ALWAYS, ChartBuilder, ChartError, Transition

from scxmlkit import TRUE, UNREACHED, Irp, eq, finals, go, inc, otherwise, reach, trace


@dataclass
class Vars:
    var1: int = 0


def entries(log):
    return [name for hook, name in log if hook == "entry"]


def test_irp_355_default_initial_state_is_the_first_child():
    """IRP 355: with no initial attribute the first child in document order, s0
    (eventless -> pass), is entered, not s1 (eventless -> fail). s1 is made
    reachable by a transition on an event that is never sent."""
    irp = Irp()
    b = ChartBuilder("Root", events=("other",))
    b.state("s0", irp.state("s0"), on={ALWAYS: go("Pass", TRUE), "other": "s1"})
    b.state("s1", irp.state("s1"), on={ALWAYS: go("Fail", TRUE)})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [("entry", "s0"), ("exit", "s0"), ("entry", "Pass")]


def nested_parallel(scope, irp: Irp, k: str, on_target: str) -> None:
    """IRP 364/576's s<k>1 > {s<k>11, parallel s<k>1p1 > {s<k>1p11 > {..1, ..2}, s<k>1p12 > {..1, ..2}}}:
    s<k>1p112 raises In_s<k>1p112 on entry, s<k>1p122 takes it to `on_target`."""
    p = f"s{k}1p1"
    with scope.composite(f"s{k}1", irp.state(f"s{k}1"), initial=f"s{k}11") as c:
        c.state(f"s{k}11", irp.state(f"s{k}11"))
        with c.parallel(p, irp.state(p)) as par:
            with par.region(f"{p}1", irp.state(f"{p}1"), initial=f"{p}11") as r:
                r.state(f"{p}11", irp.state(f"{p}11"))
                r.state(f"{p}12", irp.state(f"{p}12", entry=[f"In_{p}12"]))
            with par.region(f"{p}2", irp.state(f"{p}2"), initial=f"{p}21") as r:
                r.state(f"{p}21", irp.state(f"{p}21"))
                r.state(f"{p}22", irp.state(f"{p}22"), on={f"In_{p}12": on_target})


def test_irp_364_initial_attribute_initial_element_and_first_child():
    """IRP 364: s1's initial attribute names two deep states in the regions of a
    parallel state (s11p112 s11p122); s2's <initial> element does the same
    (s21p112 s21p122); s3 has neither, so its first child is entered, and the
    first child of that, down to s3111, whose eventless transition to pass
    preempts s3's eventless one to fail. pickfsm: `initial=(a, b)` and
    `initial=Transition((a, b))`."""
    irp = Irp()
    b = ChartBuilder(
        "Root",
        events=("In_s11p112", "In_s21p112", UNREACHED),
        on=reach("s111", "s11p1", "s211", "s21p1", "s3112", "s312", "s32"),
    )
    with b.composite("s1", irp.state("s1"), initial=("s11p112", "s11p122")) as s1:
        nested_parallel(s1, irp, "1", "s2")
    with b.composite("s2", irp.state("s2"), initial=Transition(("s21p112", "s21p122"))) as s2:
        nested_parallel(s2, irp, "2", "s3")
    with b.composite("s3", irp.state("s3"), on={ALWAYS: go("Fail", TRUE)}) as s3:
        with s3.composite("s31", irp.state("s31")) as s31:
            with s31.composite("s311", irp.state("s311")) as s311:
                s311.state("s3111", irp.state("s3111"), on={ALWAYS: go("Pass", TRUE)})
                s311.state("s3112", irp.state("s3112"))
            s31.state("s312", irp.state("s312"))
        s3.state("s32", irp.state("s32"))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert entries(irp.take()) == [
        "s1",
        "s11",
        "s11p1",
        "s11p11",
        "s11p112",
        "s11p12",
        "s11p122",
        "s2",
        "s21",
        "s21p1",
        "s21p11",
        "s21p112",
        "s21p12",
        "s21p122",
        "s3",
        "s31",
        "s311",
        "s3111",
        "Pass",
    ]
    assert trace(m) == [("In_s11p112", "s11p122", "s2"), ("In_s21p112", "s21p122", "s3"), ("", "s3111", "Pass")]


def test_irp_576_root_initial_names_two_deep_parallel_states():
    """IRP 576: the root's initial attribute names s11p112 and s11p122, deep in
    the regions of a parallel state inside s1 > s11: both are entered (with
    their ancestors), not the default children; s11p112 raises In_s11p112 and
    s11p122 takes it to pass. s0 (eventless -> fail), the document's first
    child, must not be entered. pickfsm: `ChartBuilder(initial=(a, b))`."""
    irp = Irp()
    b = ChartBuilder(
        "Root", initial=("s11p112", "s11p122"), events=("In_s11p112", UNREACHED), on=reach("s0", "s111", "s11p1")
    )
    b.state("s0", irp.state("s0"), on={ALWAYS: go("Fail", TRUE)})
    with b.composite("s1", irp.state("s1")) as s1:
        nested_parallel(s1, irp, "1", "Pass")
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s1"),
        ("entry", "s11"),
        ("entry", "s11p1"),
        ("entry", "s11p11"),
        ("entry", "s11p112"),
        ("raise", "In_s11p112"),
        ("entry", "s11p12"),
        ("entry", "s11p122"),
        ("exit", "s11p122"),
        ("exit", "s11p12"),
        ("exit", "s11p112"),
        ("exit", "s11p11"),
        ("exit", "s11p1"),
        ("exit", "s11"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]


def history_pair(scope, irp: Irp, k: str, shallow_default: str, deep_default: str, event_of) -> None:
    """IRP 387/388's s<k> content: histories, s<k>1 > {s<k>11, s<k>12}, s<k>2 > {s<k>21, s<k>22};
    each leaf raises event_of(its name) on entry."""
    scope.history(f"s{k}HistShallow", default=shallow_default)
    scope.history(f"s{k}HistDeep", deep=True, default=deep_default)
    for mid in ("1", "2"):
        with scope.composite(f"s{k}{mid}", irp.state(f"s{k}{mid}")) as c:
            for leaf in ("1", "2"):
                name = f"s{k}{mid}{leaf}"
                c.state(name, irp.state(name, entry=[event_of(name)]))


def test_irp_387_history_defaults_shallow_and_deep():
    """IRP 387: from s3 an eventless transition goes to s0's shallow history
    with nothing stored: its default s01 is entered with s01's initial s011,
    raising enteringS011 (s0: -> s4, "*" -> fail). s4 goes to s1's deep history,
    whose default s122 is entered, raising enteringS122 (s1: -> pass)."""
    irp = Irp()
    ev = tuple(f"enteringS{k}{a}{b}" for k in "01" for a in "12" for b in "12")
    b = ChartBuilder(
        "Root", initial="s3", events=(*ev, UNREACHED), on=reach("s012", "s02", "s022", "s11", "s112", "s121")
    )
    with b.composite("s0", irp.state("s0"), on=otherwise(ev, {"enteringS011": "s4"})) as s0:
        history_pair(s0, irp, "0", "s01", "s022", lambda name: f"enteringS{name[1:]}")
    with b.composite("s1", irp.state("s1"), on=otherwise(ev, {"enteringS122": "Pass"})) as s1:
        history_pair(s1, irp, "1", "s11", "s122", lambda name: f"enteringS{name[1:]}")
    b.state("s3", irp.state("s3"), on={ALWAYS: go("s0HistShallow", TRUE)})
    b.state("s4", irp.state("s4"), on={ALWAYS: go("s1HistDeep", TRUE)})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s3"),
        ("exit", "s3"),
        ("entry", "s0"),
        ("entry", "s01"),
        ("entry", "s011"),
        ("raise", "enteringS011"),
        ("exit", "s011"),
        ("exit", "s01"),
        ("exit", "s0"),
        ("entry", "s4"),
        ("exit", "s4"),
        ("entry", "s1"),
        ("entry", "s12"),
        ("entry", "s122"),
        ("raise", "enteringS122"),
        ("exit", "s122"),
        ("exit", "s12"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
    assert (m.history("s0HistShallow"), m.history("s1HistShallow")) == (("s01",), ("s12",))
    assert (m.history("s0HistDeep"), m.history("s1HistDeep")) == (("s011",), ("s122",))


def test_irp_388_history_restores_deep_and_shallow():
    """IRP 388: var1 counts entries of s0. The run starts in s012 (var1=1,
    entering.s012 -> s1); s1 goes to s0's deep history, which restores s012
    (var1=2, entering.s012 -> s2); s2 goes to s0's shallow history, which
    restores s01 and so s01's initial s011 (var1=3, entering.s011 -> pass).
    SCXML's event="entering" (a prefix match) becomes one transition per
    entering.* event."""
    irp = Irp()
    ev = ("entering.s011", "entering.s012", "entering.s021", "entering.s022")
    on = {
        "entering.s012": [go("s1", eq("var1", 1)), go("s2", eq("var1", 2)), go("Fail", eq("var1", 3))],
        "entering.s011": [go("Fail", eq("var1", 2)), go("Pass", eq("var1", 3))],
        "entering.s021": [go("Fail", eq("var1", 2)), go("Fail", eq("var1", 3))],
        "entering.s022": [go("Fail", eq("var1", 2)), go("Fail", eq("var1", 3))],
    }
    b = ChartBuilder("Root", context=Vars, initial="s012", events=(*ev, UNREACHED), on=reach("s011"))
    with b.composite("s0", irp.state("s0", entry=[inc("var1")]), on=on) as s0:
        history_pair(s0, irp, "0", "s02", "s022", lambda name: f"entering.{name}")
    b.state("s1", irp.state("s1"), on={ALWAYS: go("s0HistDeep", TRUE)})
    b.state("s2", irp.state("s2"), on={ALWAYS: go("s0HistShallow", TRUE)})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert m.context["var1"] == 3

    def visit(leaf: str, then: str) -> list:
        return [
            ("entry", "s0"),
            ("entry", "s01"),
            ("entry", leaf),
            ("raise", f"entering.{leaf}"),
            ("exit", leaf),
            ("exit", "s01"),
            ("exit", "s0"),
            ("entry", then),
        ]

    assert irp.take() == [
        *visit("s012", "s1"),
        ("exit", "s1"),
        *visit("s012", "s2"),
        ("exit", "s2"),
        *visit("s011", "Pass"),
    ]
    assert trace(m) == [
        ("entering.s012", "s0", "s1"),
        ("", "s1", "s0HistDeep"),
        ("entering.s012", "s0", "s2"),
        ("", "s2", "s0HistShallow"),
        ("entering.s011", "s0", "Pass"),
    ]


def test_irp_579_history_default_content_after_parent_entry_and_only_without_history():
    """IRP 579: the default transition of history sh1 raises event3; it must run
    after s0's onentry (event1) and before s0's child is entered, and only
    while sh1 has nothing stored. The original enters s0 by its <initial>
    transition to sh1 (content: event2); pickfsm's `initial=` cannot name a
    history state (see the next test), so s0 is entered from outside, by a
    transition to sh1 whose own content raises event2 (before the entry). The
    events come as event2, event1, event3 and walk s01 -> s02 -> s03; s03 then
    leaves s0 (var1=1) through s1 and back to sh1, which now restores s03:
    only event1 comes (-> s3); an event3 there would fail. s3's timeout -> pass."""
    irp = Irp()
    ev = ("event1", "event2", "event3")
    b = ChartBuilder("Root", context=Vars, events=ev)
    b.state("start", irp.state("start"), on={ALWAYS: go("sh1", TRUE, action=irp.raises("event2"))})
    with b.composite("s0", irp.state("s0", entry=["event1"], exit=[inc("var1")])) as s0:
        s0.history("sh1", default=Transition("s01", action=irp.raises("event3")))
        s0.state("s01", irp.state("s01"), on=otherwise(ev, {"event2": "s02"}))
        s0.state("s02", irp.state("s02"), on=otherwise(ev, {"event1": "s03"}))
        s0.state(
            "s03",
            irp.state("s03"),
            on={
                "event3": [go("s1", eq("var1", 0)), go("Fail")],
                "event1": [go("s3", eq("var1", 1)), go("Fail")],
                "event2": "Fail",
            },
        )
    b.state("s1", irp.state("s1"), on={ALWAYS: go("sh1", TRUE)})
    b.state("s3", irp.state("s3"), on={"event3": "Fail", "timeout": "Pass"}, timeout=1.0)
    finals(b, irp)
    m = irp.start(b.build())
    assert m.configuration == ("Root", "s3")
    irp.clock.advance(1.0)
    m.tick()
    assert m.final_state == "Pass"
    assert m.context["var1"] == 2
    assert irp.take() == [
        ("entry", "start"),
        ("exit", "start"),
        ("raise", "event2"),
        ("entry", "s0"),
        ("raise", "event1"),
        ("raise", "event3"),
        ("entry", "s01"),
        ("exit", "s01"),
        ("entry", "s02"),
        ("exit", "s02"),
        ("entry", "s03"),
        ("exit", "s03"),
        ("exit", "s0"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "s0"),
        ("raise", "event1"),
        ("entry", "s03"),
        ("exit", "s03"),
        ("exit", "s0"),
        ("entry", "s3"),
        ("exit", "s3"),
        ("entry", "Pass"),
    ]


def test_irp_579_an_initial_transition_to_a_history_state_is_refused():
    """IRP 579/580 use `<initial><transition target="sh1"/></initial>`. pickfsm
    deliberately accepts only states as initial targets (a history state's
    default is its own `default=`): the chart is refused, naming the problem."""
    b = ChartBuilder("Root")
    with b.composite("s0", initial="sh1") as s0:
        s0.history("sh1", default="s01")
        s0.state("s01")
    with pytest.raises(ChartError) as err:
        b.build()
    assert [p for p in err.value.problems if "sh1" in p and "initial" in p]


def test_irp_580_a_history_state_is_never_in_the_configuration():
    """IRP 580: in parallel p1, region s1 is entered through its history sh1
    (default s11); s11 goes on to s12, then s1 (var1==0) goes to sh1, leaving
    and re-entering p1 (s1's onexit: var1=1) with s12 restored, and then
    (var1==1) to pass. Eventless transitions to fail guarded by In('sh1') in
    both regions must never fire. pickfsm: s1's first entry is its default
    child s11 (initial= cannot name sh1), the same state sh1's default gives;
    every configuration seen at an entry is checked too."""
    irp = Irp()
    configs = []

    def seen(ctx):
        configs.append(irp.machine.configuration)

    b = ChartBuilder("Root", context=Vars)
    in_sh1 = irp.active("sh1")
    with b.parallel("p1", irp.state("p1")) as p1:
        with p1.region("s0", irp.state("s0")) as r:
            r.state("s0a", irp.state("s0a", entry=[seen]), on={ALWAYS: go("Fail", in_sh1)})
        s1_on = {ALWAYS: [go("Fail", in_sh1), go("sh1", eq("var1", 0)), go("Pass", eq("var1", 1))]}
        with p1.region("s1", irp.state("s1", exit=[inc("var1")]), on=s1_on) as r:
            r.history("sh1", default="s11")
            r.state("s11", irp.state("s11", entry=[seen]), on={ALWAYS: [go("Fail", in_sh1), go("s12", TRUE)]})
            r.state("s12", irp.state("s12", entry=[seen]))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert m.context["var1"] == 2
    p1_in = [("entry", "p1"), ("entry", "s0"), ("entry", "s0a"), ("entry", "s1")]
    p1_out = [("exit", "s12"), ("exit", "s1"), ("exit", "s0a"), ("exit", "s0"), ("exit", "p1")]
    assert irp.take() == [
        *p1_in,
        ("entry", "s11"),
        ("exit", "s11"),
        ("entry", "s12"),
        *p1_out,
        *p1_in,
        ("entry", "s12"),
        *p1_out,
        ("entry", "Pass"),
    ]
    assert trace(m) == [("", "s11", "s12"), ("", "s1", "sh1"), ("", "s1", "Pass")]
    assert len(configs) == 5 and not any("sh1" in c for c in configs)
    assert configs[-1] == ("Root", "p1", "s0", "s0a", "s1", "s12")
    assert m.history("sh1") == ("s12",)
