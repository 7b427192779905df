"""W3C SCXML IRP tests on the event queues, translated onto pickfsm:
144 (raise order), 415 (a top-level final halts at once), 419 (eventless
before event-driven), 421 (internal before external), 423 (external events in
order, unmatched ones skipped).

`<raise>` in a hook is `machine.send()` from inside it (the internal queue);
`<send>` to the external queue is `machine.post()`, taken at the next tick.
"""

from __future__ import annotations

from pickfsm.engine import ALWAYS, ChartBuilder, Transition

from scxmlkit import TRUE, Irp, drops, finals, go, otherwise, trace


def test_irp_144_raised_events_are_queued_in_the_order_raised():
    """IRP 144: s0's onentry raises foo then bar. s0 takes foo to s1 and s1 takes
    bar to pass; any other event in either state goes to fail (event="*").
    Maps directly: two `send`s from s0's on_entry, queued in that order and
    taken only after the entry microstep is done."""
    irp = Irp()
    ev = ("foo", "bar")
    b = ChartBuilder("Root", events=ev)
    b.state("s0", irp.state("s0", entry=["foo", "bar"]), on=otherwise(ev, {"foo": "s1"}))
    b.state("s1", irp.state("s1"), on=otherwise(ev, {"bar": "Pass"}))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s0"),
        ("raise", "foo"),
        ("raise", "bar"),
        ("exit", "s0"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
    assert trace(m) == [("foo", "s0", "s1"), ("bar", "s1", "Pass")]
    assert drops(m) == []


def test_irp_415_top_level_final_halts_before_its_raised_event():
    """IRP 415: the initial state is a top-level final whose onentry raises
    event1; the machine must halt without processing it (a manual test in the
    suite). Its `initial="pass s1"` (two root children at once) is no
    configuration outside a parallel state, in SCXML or pickfsm, so the watcher
    for event1 is the root itself: a targetless transition that logs if event1
    is ever taken. pickfsm drops the event (counted, with the reason) and stays
    finished: later sends and ticks do nothing."""
    irp = Irp()
    taken = Transition.internal(action=lambda ctx: irp.log.append(("taken", "event1")))
    b = ChartBuilder("Root", events=("event1",), initial="Pass", on={"event1": taken})
    b.final("Pass", irp.state("Pass", entry=["event1"]))
    m = irp.start(b.build())
    assert m.finished and m.final_state == "Pass"
    assert irp.take() == [("entry", "Pass"), ("raise", "event1")]
    assert drops(m) == ["event1"]
    assert "finished" in m.drops[0].why
    m.send("event1")
    m.post("event1")
    m.tick()
    assert irp.take() == []
    assert m.trace == [] and m.transitions_taken == 0
    assert drops(m) == ["event1", "event1", "event1"]
    assert m.configuration == ("Root", "Pass")


def test_irp_419_eventless_transitions_before_event_driven_ones():
    """IRP 419: s1's onentry raises internalEvent and sends externalEvent; s1
    has event="*" -> fail and an eventless transition -> pass, which must win.
    pickfsm: the eventless transition (key ALWAYS, guard always true) is taken
    before the queued internal event, which is then dropped because the machine
    has finished; the posted external event is dropped at the next tick."""
    irp = Irp()
    ev = ("internalEvent", "externalEvent")
    b = ChartBuilder("Root", events=ev)
    s1 = irp.state("s1", entry=["internalEvent", irp.post("externalEvent")])
    b.state("s1", s1, on=otherwise(ev, {ALWAYS: go("Pass", TRUE)}))
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s1"),
        ("raise", "internalEvent"),
        ("post", "externalEvent"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
    assert trace(m) == [("", "s1", "Pass")]
    assert drops(m) == ["internalEvent"]
    m.tick()
    assert drops(m) == ["internalEvent", "externalEvent"]
    assert m.final_state == "Pass"


def test_irp_421_internal_events_before_external_and_unmatched_ones_skipped():
    """IRP 421: s1's onentry sends externalEvent (s1: externalEvent -> fail),
    then raises internalEvent1..4. s11 takes only internalEvent3 (to s12), s12
    only internalEvent4 (to pass): the processor must take the internal events
    first, and keep pulling them past the unmatched ones. pickfsm drops the
    unmatched internalEvent1/2 (listed in `drops`) and reaches Pass within
    start(); the posted externalEvent is only looked at by the next tick."""
    irp = Irp()
    ev = ("externalEvent", "internalEvent1", "internalEvent2", "internalEvent3", "internalEvent4")
    b = ChartBuilder("Root", events=ev)
    entry = [irp.post("externalEvent"), *ev[1:]]
    with b.composite("s1", irp.state("s1", entry=entry), on={"externalEvent": "Fail"}) as s1:
        s1.state("s11", irp.state("s11"), on={"internalEvent3": "s12"})
        s1.state("s12", irp.state("s12"), on={"internalEvent4": "Pass"})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.final_state == "Pass"
    assert irp.take() == [
        ("entry", "s1"),
        ("post", "externalEvent"),
        ("raise", "internalEvent1"),
        ("raise", "internalEvent2"),
        ("raise", "internalEvent3"),
        ("raise", "internalEvent4"),
        ("entry", "s11"),
        ("exit", "s11"),
        ("entry", "s12"),
        ("exit", "s12"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
    assert trace(m) == [("internalEvent3", "s11", "s12"), ("internalEvent4", "s12", "Pass")]
    assert drops(m) == ["internalEvent1", "internalEvent2"]
    m.tick()
    assert drops(m) == ["internalEvent1", "internalEvent2", "externalEvent"]


def test_irp_421_internal_events_of_one_external_event_come_before_the_next():
    """IRP 421 (the same rule across macrosteps, our addition): two external
    events are posted; taking ext1 raises int1, which must be processed before
    ext2 is taken (b: int1 -> c, ext2 -> fail; c: ext2 -> pass)."""
    irp = Irp()
    b = ChartBuilder("Root", events=("ext1", "ext2", "int1"))
    b.state("a", irp.state("a"), on={"ext1": go("b", action=irp.raises("int1")), "ext2": "Fail"})
    b.state("b", irp.state("b"), on={"int1": "c", "ext2": "Fail"})
    b.state("c", irp.state("c"), on={"ext2": "Pass"})
    finals(b, irp)
    m = irp.start(b.build())
    m.post("ext1")
    m.post("ext2")
    assert m.configuration == ("Root", "a")  # posted events wait for the tick
    m.tick()
    assert m.final_state == "Pass"
    assert trace(m) == [("ext1", "a", "b"), ("int1", "b", "c"), ("ext2", "c", "Pass")]
    assert irp.take() == [
        ("entry", "a"),
        ("exit", "a"),
        ("raise", "int1"),
        ("entry", "b"),
        ("exit", "b"),
        ("entry", "c"),
        ("exit", "c"),
        ("entry", "Pass"),
    ]


def test_irp_423_external_events_taken_in_order_skipping_unmatched_ones():
    """IRP 423: s0's onentry sends externalEvent1, externalEvent2 (delayed) and
    raises internalEvent; s0 must take only internalEvent (to s1; "*" -> fail).
    s1 ignores externalEvent1 and takes externalEvent2 to pass. pickfsm: both
    are posted from the hook (posting in order stands for the delay); one tick
    takes them in arrival order, dropping the unmatched externalEvent1."""
    irp = Irp()
    ev = ("externalEvent1", "externalEvent2", "internalEvent")
    b = ChartBuilder("Root", events=ev)
    s0 = irp.state("s0", entry=[irp.post("externalEvent1"), irp.post("externalEvent2"), "internalEvent"])
    b.state("s0", s0, on=otherwise(ev, {"internalEvent": "s1"}))
    b.state("s1", irp.state("s1"), on={"externalEvent2": "Pass", "internalEvent": "Fail"})
    finals(b, irp)
    m = irp.start(b.build())
    assert m.configuration == ("Root", "s1")
    assert drops(m) == []
    m.tick()
    assert m.final_state == "Pass"
    assert trace(m) == [("internalEvent", "s0", "s1"), ("externalEvent2", "s1", "Pass")]
    assert drops(m) == ["externalEvent1"]
    assert irp.take() == [
        ("entry", "s0"),
        ("post", "externalEvent1"),
        ("post", "externalEvent2"),
        ("raise", "internalEvent"),
        ("exit", "s0"),
        ("entry", "s1"),
        ("exit", "s1"),
        ("entry", "Pass"),
    ]
