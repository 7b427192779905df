"""Scale: deep nesting (a ChartError at the depth limit, never a RecursionError), wide
charts, and the trace's ring buffer. No timing here: benchmarks/engine_overhead.py times."""

from __future__ import annotations

from contextlib import ExitStack
from typing import Any

import pytest

from pickfsm.engine import ChartBuilder, ChartError, Event, Machine, ManualClock, TransitionRecord
from pickfsm.engine.chart import MAX_DEPTH

from enginekit import Recorder, check_configuration


def deep_chart(depth: int, rec: Recorder | None = None):
    """Root > C1 > C2 > ... > C<depth-1> > Leaf (Leaf is `depth` levels below the root),
    and Top next to C1; `go` goes from Leaf to Top."""
    b = ChartBuilder("Root", events=("go", "back"))
    beh = (lambda name: rec(name)) if rec is not None else (lambda name: None)
    with ExitStack() as stack:
        scope: Any = b
        for i in range(1, depth):
            scope = stack.enter_context(scope.composite(f"C{i}", beh(f"C{i}")))
        scope.state("Leaf", beh("Leaf"), on={"go": "Top"})
    b.state("Top", beh("Top"), on={"back": "Leaf"})
    return b


def test_chart_deeper_than_the_limit_is_a_chart_error_not_a_recursion_error():
    assert MAX_DEPTH < 1_500
    b = deep_chart(1_500)
    with pytest.raises(ChartError) as info:
        b.build()
    assert len(info.value.problems) == 1
    problem = info.value.problems[0]
    assert f"nested {MAX_DEPTH + 1} levels deep" in problem
    assert f"at most {MAX_DEPTH} are supported" in problem
    assert f"'C{MAX_DEPTH + 1}'" in problem


def test_chart_900_levels_deep_builds_and_runs():
    depth = 900
    rec = Recorder()
    chart = deep_chart(depth, rec).build()
    assert chart.by_name["Leaf"].depth == depth
    m = Machine(chart, clock=ManualClock()).start()
    chain = [f"C{i}" for i in range(1, depth)]
    assert m.configuration == ("Root", *chain, "Leaf")
    assert m.active_leaves == ("Leaf",)
    log = rec.take()
    assert log == [("entry", n) for n in (*chain, "Leaf")]  # outermost first
    check_configuration(m)

    m.send("go")
    log = rec.take()
    assert len(log) == 2 * depth + 1
    assert log[:4] == [("halt", "Leaf"), ("exit", "Leaf"), ("halt", f"C{depth - 1}"), ("exit", f"C{depth - 1}")]
    assert log[2 * 450 : 2 * 450 + 2] == [("halt", f"C{depth - 450}"), ("exit", f"C{depth - 450}")]
    assert log[-3:] == [("halt", "C1"), ("exit", "C1"), ("entry", "Top")]
    exits = [name for hook, name in log if hook == "exit"]
    assert exits == ["Leaf", *reversed(chain)]  # innermost first
    assert m.configuration == ("Root", "Top")
    assert [(r.source, r.target, r.event) for r in m.trace] == [("Leaf", "Top", "go")]

    m.send("back")  # and down again: every level entered, outermost first
    log = rec.take()
    assert log == [("halt", "Top"), ("exit", "Top"), *(("entry", n) for n in (*chain, "Leaf"))]
    assert m.configuration == ("Root", *chain, "Leaf")
    check_configuration(m)
    assert m.dropped_events == 0 and m.faults == []


N_WIDE = 10_000


def wide_chart():
    """s0 .. s9999 at the root; `back` goes from s<i> to s<i-1> (a target declared
    before its source) and from s0 round to the last; `first` from the last to s0."""
    b = ChartBuilder("Root", events=("back", "first"))
    last = f"s{N_WIDE - 1}"
    b.state("s0", on={"back": last})
    for i in range(1, N_WIDE - 1):
        b.state(f"s{i}", on={"back": f"s{i - 1}"})
    b.state(last, on={"back": f"s{N_WIDE - 2}", "first": "s0"})
    return b.build()


def test_ten_thousand_state_chart_with_backward_transitions_builds_and_runs():
    chart = wide_chart()
    assert len(chart.state_names()) == N_WIDE + 1
    last = f"s{N_WIDE - 1}"
    m = Machine(chart, clock=ManualClock()).start()
    assert m.active_leaves == ("s0",)
    m.send("back")
    assert m.active_leaves == (last,)
    for _ in range(3):
        m.send("back")
    assert m.active_leaves == (f"s{N_WIDE - 4}",)
    m.send("first")  # only the last state handles it: dropped here
    assert m.active_leaves == (f"s{N_WIDE - 4}",) and m.dropped_events == 1
    assert "no transition of" in m.drops[0].why
    m2 = Machine(chart, clock=ManualClock()).start()  # a second run of the same chart
    for event in ("back", "first", "back", "back"):
        m2.send(event)
    assert m2.configuration == ("Root", f"s{N_WIDE - 2}")
    assert [(r.source, r.target, r.event) for r in m2.trace] == [
        ("s0", last, "back"),
        (last, "s0", "first"),
        ("s0", last, "back"),
        (last, f"s{N_WIDE - 2}", "back"),
    ]
    assert m.transitions_taken == 4 and m2.transitions_taken == 4
    assert m.active_leaves == (f"s{N_WIDE - 4}",)  # the runs share nothing


def composites_chart(composites: int, leaves: int):
    """`composites` composites of `leaves` leaves; `next` walks every leaf in order and
    from the last leaf of each composite into the next composite (round to the first)."""
    b = ChartBuilder("Root", events=("next",))
    for c in range(composites):
        with b.composite(f"C{c}") as comp:
            for j in range(leaves):
                nxt = f"L{c}_{j + 1}" if j + 1 < leaves else f"L{(c + 1) % composites}_0"
                comp.state(f"L{c}_{j}", on={"next": nxt})
    return b.build()


def test_hundred_composites_of_hundred_leaves_builds_and_runs():
    chart = composites_chart(100, 100)
    assert len(chart.state_names()) == 1 + 100 + 100 * 100
    m = Machine(chart, clock=ManualClock(), trace_limit=None).start()
    assert m.configuration == ("Root", "C0", "L0_0")
    for _ in range(250):  # through C0 and C1, half-way through C2
        m.send("next")
    assert m.configuration == ("Root", "C2", "L2_50")
    assert m.transitions_taken == 250
    assert (m.trace[99].source, m.trace[99].target, m.trace[99].via) == ("L0_99", "L1_0", "L0_99")
    check_configuration(m)


def ping_pong(trace_limit: int | None, listeners: tuple[Any, ...] = ()):
    b = ChartBuilder("Root", events=("go",))
    b.state("A", on={"go": "B"})
    b.state("B", on={"go": "A"})
    return Machine(b.build(), clock=ManualClock(), trace_limit=trace_limit, listeners=listeners).start()


def test_trace_is_a_ring_buffer_while_listeners_get_every_record():
    heard: list[TransitionRecord] = []
    m = ping_pong(100, (heard.append,))
    for i in range(1_000):
        m.send(Event("go", str(i)))
    assert m.transitions_taken == 1_000
    assert len(heard) == 1_000
    assert [r.reason for r in heard] == [str(i) for i in range(1_000)]
    trace = m.trace
    assert len(trace) == 100
    assert [r.reason for r in trace] == [str(i) for i in range(900, 1_000)]
    assert trace == heard[-100:]
    assert (trace[-1].source, trace[-1].target) == ("B", "A")  # 1000 transitions: back in A
    assert m.configuration == ("Root", "A")


def test_trace_limit_none_keeps_every_record():
    m = ping_pong(None)
    for i in range(1_000):
        m.send(Event("go", str(i)))
    assert m.transitions_taken == 1_000
    assert [r.reason for r in m.trace] == [str(i) for i in range(1_000)]
