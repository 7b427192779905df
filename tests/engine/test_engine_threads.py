"""Threads: post() from many threads while one thread ticks; send() only from the machine's
own thread; send() from inside a hook queues (run to completion, no re-entrancy)."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from pickfsm.engine import ChartBuilder, Event, Machine, ManualClock, State, Transition, UnknownEventError

from enginekit import Recorder, check_configuration

POSTERS = 3
TOTAL = 100_000
PER_POSTER = [TOTAL // POSTERS + (1 if k < TOTAL % POSTERS else 0) for k in range(POSTERS)]
JOIN_S = 60.0  # generous: 100 000 events take ~1-2 s even on a slow, busy machine


class Toggle(State):
    """Counts its entries and exits (every posted event moves its region A <-> B)."""

    def __init__(self, counts: dict[str, int], name: str) -> None:
        self.counts, self.name = counts, name

    def on_entry(self, ctx: Any) -> None:
        self.counts[f"entry {self.name}"] = self.counts.get(f"entry {self.name}", 0) + 1

    def on_exit(self, ctx: Any) -> None:
        self.counts[f"exit {self.name}"] = self.counts.get(f"exit {self.name}", 0) + 1


def posters_chart(counts: dict[str, int], acted: list[int]):
    """One parallel region per poster: `p<k>` toggles region k between A<k> and B<k>,
    with an action counting the events of poster k."""
    b = ChartBuilder("Root", events=tuple(f"p{k}" for k in range(POSTERS)))

    def bump(k: int) -> Any:
        def act(ctx: Any) -> None:
            acted[k] += 1

        return act

    with b.parallel("Posters") as p:
        for k in range(POSTERS):
            with p.region(f"R{k}") as r:
                r.state(f"A{k}", Toggle(counts, f"A{k}"), on={f"p{k}": Transition(f"B{k}", action=bump(k))})
                r.state(f"B{k}", Toggle(counts, f"B{k}"), on={f"p{k}": Transition(f"A{k}", action=bump(k))})
    return b.build()


def test_three_posting_threads_one_ticking_thread_deliver_every_event_once_in_order():
    counts: dict[str, int] = {}
    acted = [0] * POSTERS
    chart = posters_chart(counts, acted)
    delivered: list[tuple[int, int]] = []  # (poster, seq), in the order the machine took them
    holder: dict[str, Machine] = {}
    errors: list[BaseException] = []
    ready = threading.Event()
    go = threading.Barrier(POSTERS + 1, timeout=JOIN_S)
    ticks = [0]

    def listener(rec: Any) -> None:
        delivered.append((int(rec.event[1:]), int(rec.reason)))

    def ticker() -> None:
        try:
            clock = ManualClock()
            # Started here: the ticking thread is the machine's own thread.
            m = Machine(chart, clock=clock, trace_limit=1_000, listeners=[listener]).start()
            holder["m"] = m
            check_configuration(m)
            ready.set()
            go.wait()
            deadline = time.monotonic() + JOIN_S
            while True:
                # Everything posted before the posters finished is taken by the next tick.
                posters_done = not any(t.is_alive() for t in posters)
                clock.advance(0.001)
                m.tick()
                ticks[0] += 1
                check_configuration(m)
                if posters_done:
                    return
                if time.monotonic() > deadline:
                    raise AssertionError(f"ticking thread gave up after {JOIN_S} s")
                time.sleep(0)  # let the posters run
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            errors.append(exc)
            ready.set()
            go.abort()

    def poster(k: int) -> None:
        try:
            m = holder["m"]
            name = f"p{k}"
            go.wait()
            for i in range(PER_POSTER[k]):
                m.post(Event(name, str(i)))
                if i % 2000 == 0:
                    time.sleep(0)
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)
            go.abort()

    posters = [threading.Thread(target=poster, args=(k,), name=f"poster-{k}", daemon=True) for k in range(POSTERS)]
    tick_thread = threading.Thread(target=ticker, name="ticker", daemon=True)
    tick_thread.start()
    assert ready.wait(JOIN_S), "the ticking thread did not start the machine"
    assert not errors, errors
    for t in posters:
        t.start()
    for t in (*posters, tick_thread):
        t.join(JOIN_S)
        assert not t.is_alive(), f"thread {t.name} still running after {JOIN_S} s (hung?)"
    if errors:
        raise errors[0]

    m = holder["m"]
    assert sum(PER_POSTER) == TOTAL
    assert len(delivered) == TOTAL
    everything = {(k, i) for k in range(POSTERS) for i in range(PER_POSTER[k])}
    assert set(delivered) == everything  # with the length: each exactly once
    for k in range(POSTERS):
        seqs = [i for poster, i in delivered if poster == k]
        assert seqs == list(range(PER_POSTER[k])), f"poster {k}'s events out of order"
    assert acted == PER_POSTER
    for k in range(POSTERS):
        n = PER_POSTER[k]
        # A<k> was entered at start and once per two events; B<k> once per two events.
        assert counts[f"entry A{k}"] == 1 + n // 2
        assert counts[f"exit A{k}"] == (n + 1) // 2
        assert counts[f"entry B{k}"] == (n + 1) // 2
        assert counts.get(f"exit B{k}", 0) == n // 2
        assert m.is_active(f"B{k}" if n % 2 else f"A{k}")
    assert m.transitions_taken == TOTAL
    assert m.dropped_events == 0 and list(m.drops) == []
    assert m.faults == [] and m.listener_errors == []
    assert not m.finished
    assert len(m.trace) == 1_000  # the ring buffer kept only the last ones
    last = m.trace[-1]
    assert (int(last.event[1:]), int(last.reason)) == delivered[-1]
    assert ticks[0] >= 1


def two_state_chart(rec: Recorder):
    b = ChartBuilder("Root", events=("go",))
    b.state("A", rec("A"), on={"go": "B"})
    b.state("B", rec("B"), on={"go": "A"})
    return b.build()


def run_in_thread(fn: Any) -> BaseException | None:
    caught: list[BaseException | None] = [None]

    def body() -> None:
        try:
            fn()
        except BaseException as exc:  # noqa: BLE001
            caught[0] = exc

    t = threading.Thread(target=body, daemon=True)
    t.start()
    t.join(JOIN_S)
    assert not t.is_alive(), "thread hung"
    return caught[0]


def test_send_and_tick_from_another_thread_raise_and_name_post():
    rec = Recorder()
    m = Machine(two_state_chart(rec), clock=ManualClock()).start()
    rec.take()
    exc = run_in_thread(lambda: m.send("go"))
    assert isinstance(exc, RuntimeError)
    assert "send()" in str(exc) and "post()" in str(exc)
    exc = run_in_thread(m.tick)
    assert isinstance(exc, RuntimeError) and "post()" in str(exc)
    # Nothing happened, and post() from that thread works.
    assert m.configuration == ("Root", "A") and rec.log == [] and m.transitions_taken == 0
    assert run_in_thread(lambda: m.post("go")) is None
    assert m.configuration == ("Root", "A")  # posted: not taken before the next tick
    m.tick()
    assert m.configuration == ("Root", "B")
    assert rec.take() == [("halt", "A"), ("exit", "A"), ("entry", "B")]
    # post() checks the name at once, in the posting thread.
    exc = run_in_thread(lambda: m.post("goo"))
    assert isinstance(exc, UnknownEventError) and "'go'" in str(exc)
    m.tick()
    assert m.configuration == ("Root", "B") and m.dropped_events == 0


def test_posted_events_are_taken_in_arrival_order_one_macrostep_each():
    rec = Recorder()
    m = Machine(two_state_chart(rec), clock=ManualClock()).start()
    for i in range(5):
        m.post(Event("go", f"#{i}"))
    assert m.transitions_taken == 0
    m.tick()
    assert [(r.source, r.target, r.reason) for r in m.trace] == [
        ("A", "B", "#0"),
        ("B", "A", "#1"),
        ("A", "B", "#2"),
        ("B", "A", "#3"),
        ("A", "B", "#4"),
    ]
    assert m.configuration == ("Root", "B")


class Sender(State):
    """Sends an event to its own machine from inside on_entry, logging around the call."""

    def __init__(self, name: str, log: list[tuple[str, str]], holder: dict[str, Machine], event: str) -> None:
        self.name, self.log, self.holder, self.event = name, log, holder, event

    def on_entry(self, ctx: Any) -> None:
        self.log.append(("entry", self.name))
        self.holder["m"].send(self.event)  # queued: must not run the transition now
        self.log.append(("entry done", self.name))

    def on_exit(self, ctx: Any) -> None:
        self.log.append(("exit", self.name))


def reentrant_chart(rec: Recorder, holder: dict[str, Machine]):
    """Start in Idle; `go` enters Outer, whose on_entry sends `next`; `next` moves
    Outer's default child Inner1 to Inner2."""
    b = ChartBuilder("Root", events=("go", "next"))
    b.state("Idle", rec("Idle"), on={"go": "Outer"})
    with b.composite("Outer", Sender("Outer", rec.log, holder, "next")) as o:
        with o.composite("Mid", rec("Mid")) as mid:
            mid.state("Inner1", rec("Inner1"), on={"next": "Inner2"})
            mid.state("Inner2", rec("Inner2"))
    return b.build()


def test_send_from_inside_on_entry_is_queued_until_the_microstep_is_done():
    rec, holder = Recorder(), {}
    m = Machine(reentrant_chart(rec, holder), clock=ManualClock())
    holder["m"] = m
    m.start()
    assert rec.take() == [("entry", "Idle")]
    m.send("go")
    assert rec.take() == [
        ("halt", "Idle"),
        ("exit", "Idle"),
        ("entry", "Outer"),
        ("entry done", "Outer"),  # send() returned at once
        ("entry", "Mid"),
        ("entry", "Inner1"),  # the microstep finished entering
        ("halt", "Inner1"),
        ("exit", "Inner1"),
        ("entry", "Inner2"),  # then `next` ran
    ]
    assert [(r.source, r.target, r.event) for r in m.trace] == [
        ("Idle", "Outer", "go"),
        ("Inner1", "Inner2", "next"),
    ]
    assert m.configuration == ("Root", "Outer", "Mid", "Inner2")
    assert m.dropped_events == 0 and m.faults == []


def test_send_from_inside_on_entry_at_start_is_taken_before_start_returns():
    rec, holder = Recorder(), {}
    b = ChartBuilder("Root", events=("next",))
    with b.composite("Outer", Sender("Outer", rec.log, holder, "next")) as o:
        o.state("Inner1", rec("Inner1"), on={"next": "Inner2"})
        o.state("Inner2", rec("Inner2"))
    m = Machine(b.build(), clock=ManualClock())
    holder["m"] = m
    m.start()
    assert rec.take() == [
        ("entry", "Outer"),
        ("entry done", "Outer"),
        ("entry", "Inner1"),
        ("halt", "Inner1"),
        ("exit", "Inner1"),
        ("entry", "Inner2"),
    ]
    assert m.configuration == ("Root", "Outer", "Inner2")


@pytest.mark.parametrize("hook", ["tick", "action"])
def test_send_from_a_tick_or_an_action_is_queued_in_order(hook: str):
    log: list[str] = []
    holder: dict[str, Machine] = {}

    class Ticker(State):
        def on_tick(self, ctx: Any) -> None:
            if hook == "tick" and holder["m"].is_active("A"):
                log.append("tick: send b")
                holder["m"].send("b")
                holder["m"].send("c")
                log.append("tick: sent")

    def act(ctx: Any) -> None:
        log.append("action: send c")
        holder["m"].send("c")
        log.append("action: sent")

    b = ChartBuilder("Root", events=("a", "b", "c"))
    b.state("A", Ticker(), on={"a": Transition("A", action=act), "b": "B"})
    b.state("B", on={"c": Transition.internal(action=lambda ctx: log.append("c in B"))})
    m = Machine(b.build(), clock=ManualClock())
    holder["m"] = m
    m.start()
    if hook == "tick":
        m.tick()
        assert log == ["tick: send b", "tick: sent", "c in B"]
    else:
        # `c` is sent by A's self-transition action, queued, then dropped (A does not
        # handle it): visible in the drops, not lost in silence.
        m.send("a")
        assert log == ["action: send c", "action: sent"]
        assert m.dropped_events == 1 and m.drops[-1].event == "c"
        m.send("b")
        m.send("c")
        assert log[-1] == "c in B"
    assert m.configuration == ("Root", "B")
