"""Engine overhead: microseconds per transition, pickfsm against its peers, in one process.

The chart is the same everywhere: two composites of four leaves each (10 states),
driven round the cycle a1 -> a2 -> a3 -> a4 -> b1 -> ... -> b4 -> a1 by one external
event, `next`. Every transition has a guard; every state (composites too) has an
entry and an exit action. Two transitions of the eight leave one composite for the
other, so they exit and enter two states each.

    (a) pickfsm, the nested chart, trace on
    (b) pickfsm, a flat chart with the same eight leaves (nesting cost = a / b)
    (c) transitions' HierarchicalMachine
    (d) python-statemachine's StateChart (compound states, 3.x)

Each peer runs one machine through N transitions (default 100 000) in R equal chunks
timed with time.perf_counter, round-robin with the other peer; the best chunk is
reported. pickfsm (nested and flat) and a plain dict loop are cheap, so they run
4 R chunks of the same size, interleaved, for a steadier best. The counters kept by
the guards and actions, and the end states, are checked afterwards, so every library
did the work that is timed. Then the ratio against `transitions`, each against its goal.

A second section times `ChartBuilder(...)...build()` for two 10,000-state charts
(declaring the states and compiling them; best of min(R, 3) builds each):

    (e) flat: s0 .. s9999 at the root, `back` from s<i> to s<i-1> (targets declared
        before their source) and from s0 round to the last
    (f) nested: 100 composites of 100 leaves, `next` walking every leaf in order
        and from each composite's last leaf into the next composite

and, for each, microseconds per transition over 1 000 transitions of one machine
(best of the same number of chunks), which shows any cost growing with chart size.

Goals (printed with each figure, "met" or "MISSED"): pickfsm nested <= 3 us per
transition, >= 15x faster than `transitions`, each 10,000-state build < 1 s.
A missed goal does not change the exit status: the figures depend on the machine.

    python benchmarks/engine_overhead.py [--transitions N] [--repeats R] [--no-build]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pickfsm.engine import ChartBuilder, Guard, Machine, ManualClock, State, Transition, keys

FAST_FACTOR = 4  # pickfsm is cheap: give it more chunks to find a quiet one

# Goals: what the engine is meant to reach on an ordinary machine.
GOAL_NESTED_US = 3.0  # pickfsm nested, us per transition, at most
GOAL_VS_TRANSITIONS = 15.0  # transitions' time / pickfsm nested, at least
GOAL_BUILD_S = 1.0  # building a 10,000-state chart, seconds, under
BIG_STATES = 10_000
TRACE_LIMIT = 10_000  # the machine's default: a full ring buffer, as in a long run
BIG_TRANSITIONS = 1_000

COMPOSITES = {"A": ("a1", "a2", "a3", "a4"), "B": ("b1", "b2", "b3", "b4")}
LEAVES = [leaf for leaves in COMPOSITES.values() for leaf in leaves]
PARENT = {leaf: comp for comp, leaves in COMPOSITES.items() for leaf in leaves}


def successor(leaf: str) -> str:
    return LEAVES[(LEAVES.index(leaf) + 1) % len(LEAVES)]


class Counters:
    """What the guards and actions did; checked against what the cycle implies."""

    __slots__ = ("entries", "exits", "guards")

    def __init__(self) -> None:
        self.entries = self.exits = self.guards = 0

    def snapshot(self) -> tuple[int, int, int]:
        return (self.entries, self.exits, self.guards)


def check(ok: bool, message: str) -> None:
    if not ok:  # not `assert`: the checks must survive python -O
        raise RuntimeError(message)


def expected_work(n: int, nested: bool) -> tuple[int, int, int]:
    """(entries, exits, guards) for n transitions from a1."""
    k = len(LEAVES)
    crossing = [PARENT[LEAVES[i]] != PARENT[LEAVES[(i + 1) % k]] for i in range(k)]
    cross = (n // k) * sum(crossing) + sum(crossing[: n % k]) if nested else 0
    return (n + cross, n + cross, n)


@dataclass
class Bench:
    """One library's machine, ready to step: `step()` fires one transition."""

    name: str
    step: Callable[[], Any]
    leaf: Callable[[], str]
    counters: Counters
    nested: bool
    done: int = 0
    best_s: float = float("inf")
    before: tuple[int, int, int] = (0, 0, 0)

    @property
    def us_per_transition(self) -> float:
        return self.best_s * 1e6


def drive(benches: list[Bench], chunk: int, rounds: int) -> None:
    """Time `rounds` chunks of `chunk` transitions per bench, round-robin (so every
    bench sees the same machine load), keep the best chunk, then check each bench's
    work and end state."""
    for b in benches:
        b.before = b.counters.snapshot()
    for _ in range(rounds):
        for b in benches:
            step = b.step
            t0 = time.perf_counter()
            for _ in range(chunk):
                step()
            b.best_s = min(b.best_s, (time.perf_counter() - t0) / chunk)
            b.done += chunk
    for b in benches:
        work = tuple(a - c for a, c in zip(b.counters.snapshot(), b.before, strict=True))
        want = expected_work(b.done, b.nested)
        check(work == want, f"{b.name}: did {work} (entries, exits, guards), expected {want}")
        final, want_leaf = b.leaf(), LEAVES[b.done % len(LEAVES)]
        check(final == want_leaf, f"{b.name}: ended in {final}, not {want_leaf}")


# --------------------------------------------------------------------------- pickfsm


@dataclass
class BenchContext:
    enabled: bool = True


class Counted(State):
    """Entry and exit actions that count."""

    def __init__(self, counters: Counters) -> None:
        self.c = counters

    def on_entry(self, ctx: Any) -> None:
        self.c.entries += 1

    def on_exit(self, ctx: Any) -> None:
        self.c.exits += 1


def pickfsm_machine(counters: Counters, nested: bool) -> Machine:
    def enabled(ctx: Any) -> bool:
        counters.guards += 1
        return ctx.enabled

    g = Guard(enabled, keys("enabled"), "enabled")

    def leaf_state(scope: Any, leaf: str) -> None:
        scope.state(leaf, Counted(counters), on={"next": Transition(successor(leaf), guard=g)})

    b = ChartBuilder("Bench", context=BenchContext, events=("next",))
    if nested:
        for comp, leaves in COMPOSITES.items():
            with b.composite(comp, Counted(counters)) as c:
                for leaf in leaves:
                    leaf_state(c, leaf)
    else:
        for leaf in LEAVES:
            leaf_state(b, leaf)
    return Machine(b.build(), clock=ManualClock(), trace=True, trace_limit=TRACE_LIMIT).start()


def bench_pickfsm(nested: bool) -> Bench:
    counters = Counters()
    m = pickfsm_machine(counters, nested)
    send = m.send

    def leaf() -> str:
        check(m.transitions_taken == bench.done, "pickfsm: transitions counted")
        # The trace is a ring buffer: it keeps the last `trace_limit` records.
        check(len(m.trace) == min(bench.done, TRACE_LIMIT), "pickfsm: one trace record per transition")
        return m.active_leaves[0]

    bench = Bench(f"pickfsm ({'nested' if nested else 'flat'}, trace on)", lambda: send("next"), leaf, counters, nested)
    return bench


# --------------------------------------------------------------------------- transitions


def bench_transitions() -> Bench:
    from transitions.extensions import HierarchicalMachine

    counters = Counters()

    class Model:
        def is_enabled(self) -> bool:
            counters.guards += 1
            return True

        def entered(self) -> None:
            counters.entries += 1

        def exited(self) -> None:
            counters.exits += 1

    states = [
        {
            "name": comp,
            "initial": leaves[0],
            "on_enter": "entered",
            "on_exit": "exited",
            "children": [{"name": leaf, "on_enter": "entered", "on_exit": "exited"} for leaf in leaves],
        }
        for comp, leaves in COMPOSITES.items()
    ]
    sep = "_"
    transitions = [
        {
            "trigger": "next",
            "source": f"{PARENT[leaf]}{sep}{leaf}",
            "dest": f"{PARENT[successor(leaf)]}{sep}{successor(leaf)}",
            "conditions": "is_enabled",
        }
        for leaf in LEAVES
    ]
    model = Model()
    HierarchicalMachine(model=model, states=states, transitions=transitions, initial="A", auto_transitions=False)
    check(model.state == "A_a1", f"transitions starts in {model.state}")
    step = model.next  # type: ignore[attr-defined]
    return Bench("transitions HierarchicalMachine", step, lambda: model.state.split(sep)[-1], counters, nested=True)


# --------------------------------------------------------------------------- python-statemachine


def bench_python_statemachine() -> Bench | str:
    try:
        import statemachine
        from statemachine import State as PState
        from statemachine import StateChart
    except ImportError as exc:  # pragma: no cover - listed in the dev extras
        return f"not installed ({exc})"
    if not hasattr(PState, "Compound"):
        return f"version {statemachine.__version__} has no compound states (needs 3.x)"

    counters = Counters()
    cb = {"enter": "entered", "exit": "exited"}

    class CycleChart(StateChart):
        class A(PState.Compound, **cb):
            a1 = PState(initial=True, **cb)
            a2 = PState(**cb)
            a3 = PState(**cb)
            a4 = PState(**cb)

        class B(PState.Compound, **cb):
            b1 = PState(initial=True, **cb)
            b2 = PState(**cb)
            b3 = PState(**cb)
            b4 = PState(**cb)

        next = (
            A.a1.to(A.a2, cond="is_enabled")
            | A.a2.to(A.a3, cond="is_enabled")
            | A.a3.to(A.a4, cond="is_enabled")
            | A.a4.to(B.b1, cond="is_enabled")
            | B.b1.to(B.b2, cond="is_enabled")
            | B.b2.to(B.b3, cond="is_enabled")
            | B.b3.to(B.b4, cond="is_enabled")
            | B.b4.to(A.a1, cond="is_enabled")
        )

        def is_enabled(self) -> bool:
            counters.guards += 1
            return True

        def entered(self) -> None:
            counters.entries += 1

        def exited(self) -> None:
            counters.exits += 1

    sm = CycleChart()
    check([s.id for s in sm.configuration] == ["A", "a1"], f"starts in {sm.configuration}")

    def leaf() -> str:
        ids = [s.id for s in sm.configuration]
        check(len(ids) == 2 and ids[0] == PARENT[ids[1]], f"configuration {ids}")
        return ids[1]

    return Bench(f"python-statemachine {statemachine.__version__} StateChart", sm.next, leaf, counters, nested=True)


# --------------------------------------------------------------------------- reference


def bench_dict_loop() -> Bench:
    """The floor: a dict of successors, a guard call and two action calls per step."""
    counters = Counters()
    table = {leaf: successor(leaf) for leaf in LEAVES}
    state = ["a1"]

    def guard() -> bool:
        counters.guards += 1
        return True

    def entered() -> None:
        counters.entries += 1

    def exited() -> None:
        counters.exits += 1

    def step() -> None:
        if guard():
            exited()
            state[0] = table[state[0]]
            entered()

    return Bench("plain dict loop (flat, reference)", step, lambda: state[0], counters, nested=False)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--transitions", type=int, default=100_000, help="transitions per peer library (default 100000)")
    p.add_argument("--repeats", type=int, default=5, help="timed chunks; the best is kept")
    p.add_argument("--no-build", action="store_true", help="skip the 10,000-state chart section")
    args = p.parse_args(argv)
    n, repeats = args.transitions, args.repeats
    if repeats < 1 or n < repeats:
        p.error("--transitions must be at least --repeats, and --repeats at least 1")
    chunk = n // repeats
    fast_rounds = FAST_FACTOR * repeats

    print(
        f"2-level chart, {len(COMPOSITES) + len(LEAVES)} states, guards and entry/exit actions "
        f"on all; Python {sys.version.split()[0]}"
    )
    print(
        f"peers: {chunk * repeats} transitions each, best of {repeats} chunks; "
        f"pickfsm and the dict loop: {chunk * fast_rounds} each, "
        f"best of {fast_rounds} (interleaved)"
    )
    nested, flat = bench_pickfsm(nested=True), bench_pickfsm(nested=False)
    floor = bench_dict_loop()
    drive([nested, flat, floor], chunk, fast_rounds)
    peer = bench_transitions()
    psm = bench_python_statemachine()
    drive([peer, *([psm] if isinstance(psm, Bench) else [])], chunk, repeats)

    width = 48
    for b in (nested, flat, peer, psm, floor):
        if isinstance(b, Bench):
            print(f"  {b.name:<{width}} {b.us_per_transition:9.2f} us/transition")
        else:
            print(f"  {'python-statemachine':<{width}} skipped: {b}")
    print(f"nesting ratio pickfsm nested/flat: {nested.best_s / flat.best_s:.2f}")
    print(f"ratio pickfsm nested/plain dict loop: {nested.best_s / floor.best_s:.1f}")
    if isinstance(psm, Bench):
        print(f"ratio python-statemachine/pickfsm: {psm.best_s / nested.best_s:.1f}")
    vs = peer.best_s / nested.best_s
    print(f"ratio transitions/pickfsm: {vs:.1f}")
    print(
        f"goal: pickfsm nested <= {GOAL_NESTED_US:g} us/transition: "
        f"{nested.us_per_transition:.2f} us, {verdict(nested.us_per_transition <= GOAL_NESTED_US)}"
    )
    print(
        f"goal: pickfsm nested >= {GOAL_VS_TRANSITIONS:g}x faster than transitions: "
        f"{vs:.1f}x, {verdict(vs >= GOAL_VS_TRANSITIONS)}"
    )
    if not args.no_build:
        big_charts(min(repeats, 3))
    return 0


def verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


# --------------------------------------------------------------------------- big charts


def flat_chart_builder() -> ChartBuilder:
    """(e): BIG_STATES leaves at the root, `back` from each to the one declared before it."""
    b = ChartBuilder("Flat", events=("back",))
    last = f"s{BIG_STATES - 1}"
    b.state("s0", on={"back": last})
    for i in range(1, BIG_STATES):
        b.state(f"s{i}", on={"back": f"s{i - 1}"})
    return b


def composites_chart_builder(composites: int = 100, leaves: int = 100) -> ChartBuilder:
    """(f): `composites` composites of `leaves` leaves, `next` walking every leaf."""
    b = ChartBuilder("Nested", events=("next",))
    for c in range(composites):
        with b.composite(f"C{c}") as comp:
            for j in range(leaves):
                nxt = f"L{c}_{j + 1}" if j + 1 < leaves else f"L{(c + 1) % composites}_0"
                comp.state(f"L{c}_{j}", on={"next": nxt})
    return b


def time_build(make: Callable[[], ChartBuilder], rounds: int) -> tuple[float, Any]:
    """Best wall time of declaring and compiling the chart, and the last chart built."""
    best, chart = float("inf"), None
    for _ in range(rounds):
        gc.collect()
        t0 = time.perf_counter()
        chart = make().build()
        best = min(best, time.perf_counter() - t0)
    return best, chart


def time_big_run(chart: Any, event: str, rounds: int, leaf_after: Callable[[int], str]) -> float:
    """Best us per transition over `rounds` chunks of BIG_TRANSITIONS transitions."""
    m = Machine(chart, clock=ManualClock()).start()
    send, best, done = m.send, float("inf"), 0
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(BIG_TRANSITIONS):
            send(event)
        best = min(best, (time.perf_counter() - t0) / BIG_TRANSITIONS)
        done += BIG_TRANSITIONS
    check(m.transitions_taken == done, f"{chart.name}: {m.transitions_taken} transitions, not {done}")
    check(m.active_leaves == (leaf_after(done),), f"{chart.name}: ended in {m.active_leaves}")
    return best * 1e6


def big_charts(rounds: int) -> None:
    print(
        f"chart build, {BIG_STATES} states (declare + compile), best of {rounds}; "
        f"then {BIG_TRANSITIONS} transitions per chunk, best of {rounds}"
    )

    def flat_leaf(n: int) -> str:
        return f"s{(-n) % BIG_STATES}"

    def nested_leaf(n: int) -> str:
        k = n % BIG_STATES
        return f"L{k // 100}_{k % 100}"

    width = 48
    for label, make, event, leaf_after in (
        ("flat, backward transitions", flat_chart_builder, "back", flat_leaf),
        ("100 composites x 100 leaves", composites_chart_builder, "next", nested_leaf),
    ):
        build_s, chart = time_build(make, rounds)
        states = len(chart.state_names()) - 1  # without the root
        check(states >= BIG_STATES, f"{label}: {states} states")
        us = time_big_run(chart, event, rounds, leaf_after)
        print(
            f"  {label + ' build':<{width}} {build_s:9.3f} s   (goal < {GOAL_BUILD_S:g} s: "
            f"{verdict(build_s < GOAL_BUILD_S)})"
        )
        print(f"  {label + ' run':<{width}} {us:9.2f} us/transition")


if __name__ == "__main__":
    raise SystemExit(main())
