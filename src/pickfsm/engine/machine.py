"""Running a compiled chart: ticks, events, transitions, timeouts, faults, snapshots.

Semantics (UML statecharts and SCXML's algorithm, run to completion):

- `tick()` reads the clock once, then processes, in arrival order, the events
  other threads `post()`ed since the last tick; then raises the timeout events
  of states whose time is up and runs the tick actions of the active states
  outermost first (regions in document order); then processes every queued
  event before it returns.
- Two kinds of event. An *outcome* (returned by `on_entry`/`on_tick`) or a
  timeout belongs to the state that raised it: it is offered to that state,
  then to its ancestors, and is stale (dropped, counted, traced) if that state
  was left before the event came up. Any other event (`send`, `post`, a
  completion `done.<State>`) is offered to every active region: each active
  leaf, in document order, looks for the first enabled transition from itself
  outward, and the optimal set is taken (a descendant's transition preempts its
  ancestors'; of two that exit the same states the first in document order
  wins; the others fire together in one microstep).
- A microstep exits every state inside each transition's domain, innermost and
  last-in-document-order first (`on_halt` for states the event did not come
  from, then `on_exit`), then runs the transitions' actions in order, then
  enters the targets outermost first with their default (or history) children.
- Events raised during a microstep, and `send()` called from inside a hook,
  go to the internal queue and are processed after it, in order; eventless
  transitions are taken before the next queued event. More than
  `max_microsteps` microsteps for one event is a livelock.
- A final child raises its parent's `done.<Parent>`; a parallel state raises
  `done.<Parallel>` when all (or any) of its regions are final. A final state
  of the root ends the run.
- Any fault (an exception in a hook, guard or action or in the engine, a
  livelock, an undeclared outcome, a spent retry budget) exits every active
  state (each `on_halt`/`on_exit` runs; their errors are recorded and skipped)
  and enters the abort state. With no abort state declared it raises MachineFault.
- Nothing is dropped in silence: `send`/`post` of an event no state handles
  raises UnknownEventError; every dropped event is counted and kept in `drops`.

The machine never reads wall time: `clock` is any zero-argument callable or an
object with `now()`. All run-time data lives in the machine instance.
"""

from __future__ import annotations

import difflib
import hashlib
import json
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from threading import get_ident
from typing import Any, NamedTuple

from pickfsm.engine.compile import EntrySet
from pickfsm.engine.context import RETRIES_KEY, ContextError, ContextView, _runtime_types
from pickfsm.engine.model import ALWAYS, Chart, CompiledTransition, Node
from pickfsm.engine.state import Event, EventLike, Kind

SNAPSHOT_FORMAT = "pickfsm.snapshot/2"
ONLY_ENTRY_AND_TICK = "only on_entry and on_tick raise events"
DEFAULT_TRACE_LIMIT = 10_000

# A queued event: name, reason, the state it came from (or None), that state's
# exit count when it was raised, and whether only that state and its ancestors
# may take it (an outcome or timeout) rather than every active region.
Queued = tuple[str, str, Node | None, int, bool]


class TransitionRecord(NamedTuple):
    t: float
    source: str  # the state the event came from ("from" in the JSON trace)
    target: str  # the state the transition went to ("to"; targets joined by ",")
    event: str
    reason: str
    via: str  # the state that declared the transition

    def to_json(self) -> dict[str, Any]:
        return {
            "t": round(self.t, 6),
            "from": self.source,
            "to": self.target,
            "event": self.event,
            "reason": self.reason,
            "via": self.via,
        }


class DroppedEvent(NamedTuple):
    t: float
    event: str
    reason: str  # the event's own reason
    why: str  # why nothing took it


class MachineFault(RuntimeError):
    """A fault, and the chart has no abort state to go to."""


class LivelockError(MachineFault):
    """An event did not come to rest: transitions kept raising events."""


class UnknownEventError(ValueError):
    """`send`/`post` of an event that no state of the chart handles."""


class SnapshotError(ValueError):
    """A snapshot does not fit this chart."""


class _HookError(RuntimeError):
    """A hook broke its contract (an undeclared outcome, an event from on_exit)."""


def chart_signature(chart: Chart) -> str:
    text = ";".join(f"{n.path}:{n.kind.value}" for n in chart.nodes)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Machine:
    """One run of a chart: its active configuration, context, timers, history and trace."""

    def __init__(
        self,
        chart: Chart,
        *,
        clock: Callable[[], float] | Any,
        initial: Mapping[str, Any] | None = None,
        trace: bool = True,
        trace_limit: int | None = DEFAULT_TRACE_LIMIT,
        listeners: Iterable[Callable[[TransitionRecord], None]] = (),
        max_microsteps: int = 10_000,
    ) -> None:
        self.chart = chart
        self._clock: Callable[[], float] = clock.now if hasattr(clock, "now") else clock
        self._values = _initial_values(chart, initial)
        n = len(chart.nodes)
        self._active = [False] * n
        self._active_child: list[Node | None] = [None] * n
        self._entered_at = [0.0] * n
        self._exits = [0] * n  # a state left since an event was raised makes it stale
        self._scratch: list[Any] = [None] * n
        self._history: dict[int, tuple[Node, ...]] = {}
        self._deadlines: dict[int, float] = {}
        self._leaves: list[Node] = []
        now_fn = self._get_now
        self._views = [nd.view_cls(self._values, now_fn, nd.name, self, nd.id) for nd in chart.nodes]
        every = (*chart.transitions, *chart.initial_transitions)
        self._guard_views: list[ContextView | None] = [None] * len(every)
        self._action_views: list[ContextView | None] = [None] * len(every)
        for t in every:
            if t.guard_view is not None:
                self._guard_views[t.index] = t.guard_view(self._values, now_fn, f"{t.source.name}[{t.event}].guard")
            if t.action_view is not None:
                self._action_views[t.index] = t.action_view(self._values, now_fn, f"{t.source.name}[{t.event}].action")
        self._tick_nodes = tuple(nd for nd in chart.nodes if nd.has_tick)
        self._eventless = chart.has_eventless
        self._sendable = chart.sendable_events
        self._abort_entries = _abort_entries(chart)
        self._internal: deque[Queued] = deque()
        self._posted: deque[tuple[str, str]] = deque()  # appended from any thread
        self._busy = False
        self._thread: int | None = None
        self._steps = 0
        self._trace_on = trace
        self._trace: deque[tuple[float, str, str, str, str, str]] = deque(maxlen=trace_limit)
        self._listeners = tuple(listeners)
        self._max_microsteps = max_microsteps
        self._now = 0.0
        self._started = False
        self._finished: str | None = None
        self._current: tuple[str, str] = ("", "")
        self.faults: list[str] = []
        self.listener_errors: list[str] = []
        self.dropped_events = 0
        self.drops: deque[DroppedEvent] = deque(maxlen=trace_limit)
        self.transitions_taken = 0

    # ------------------------------------------------------------------ public

    def start(self) -> Machine:
        """Enter the initial configuration (running entry actions) and run to completion."""
        if self._started:
            raise RuntimeError("machine already started")
        self._started = True
        self._thread = get_ident()
        self._now = self._clock()
        chart = self.chart
        self._steps = 0
        self._run(lambda: self._enter_and_drain(chart.initial_entry, chart.initial_defaults))
        return self

    def tick(self) -> None:
        """One run-to-completion step at the clock's current time."""
        if not self._started:
            raise RuntimeError("call start() before tick()")
        self._check_thread("tick")
        if self._busy:
            raise RuntimeError("tick() from inside a hook: the machine is in the middle of a step")
        if self._finished is not None:
            self._drop_posted()
            return
        self._now = self._clock()
        self._run(self._tick_body)

    def send(self, event: str | Event, reason: str = "") -> None:
        """Deliver an event to every active region.

        From outside the machine it is processed to completion before `send`
        returns; from inside a hook (SCXML's `<raise>`) it is queued and taken
        after the current microstep. Other threads must use `post`.
        """
        if type(event) is str and event in self._sendable:
            name = event
        else:
            name, reason = self._event_name(event, reason)
        if self._thread != get_ident():
            self._check_thread("send")
        if self._busy:
            self._internal.append((name, reason, None, 0, False))
            return
        if self._finished is not None:
            self._drop(name, reason, f"the machine has finished in {self._finished}")
            return
        self._now = self._clock()
        self._steps = 0
        self._busy = True
        try:
            self._take(name, reason, None, 0, False)
            if self._internal or self._eventless:
                self._drain()
        except Exception as exc:
            self._on_exception(exc)
        finally:
            self._busy = False

    def post(self, event: str | Event, reason: str = "") -> None:
        """Deliver an event from any thread: it is processed at the start of the
        next tick, after every event posted before it."""
        self._posted.append(self._event_name(event, reason))

    def add_listener(self, fn: Callable[[TransitionRecord], None]) -> None:
        """Call fn with every transition record from now on (needs trace=True)."""
        self._listeners = (*self._listeners, fn)

    def abort(self, reason: str, event: str = "abort") -> None:
        """Stop the run from outside (a backend fault, Ctrl-C): every exit action runs,
        then the abort state is entered. Without an abort state it raises MachineFault."""
        if self._finished is not None:
            return
        if self._started and get_ident() != self._thread:
            raise RuntimeError("abort() from another thread than the machine's: post() an event there")
        if self._busy:
            raise RuntimeError("abort() from inside a hook: raise an exception instead (it aborts)")
        self._now = self._clock()
        self.faults.append(reason)
        self._go_abort(event, reason, "(outside)")

    @property
    def finished(self) -> bool:
        return self._finished is not None

    @property
    def final_state(self) -> str | None:
        """Name of the final state the run ended in, or None while running."""
        return self._finished

    @property
    def now(self) -> float:
        return self._now

    @property
    def configuration(self) -> tuple[str, ...]:
        """Names of the active states, in document order (root first)."""
        return tuple(n.name for n in self.chart.nodes if self._active[n.id])

    @property
    def active_leaves(self) -> tuple[str, ...]:
        return tuple(n.name for n in sorted(self._leaves, key=_node_id))

    def is_active(self, name: str) -> bool:
        return self._active[self.chart.by_name[name].id]

    def time_in_state(self, name: str) -> float:
        node = self.chart.by_name[name]
        if not self._active[node.id]:
            raise ValueError(f"state {name!r} is not active")
        return self._now - self._entered_at[node.id]

    def history(self, name: str) -> tuple[str, ...] | None:
        """What history state `name` would restore (None: nothing stored yet)."""
        stored = self._history.get(self.chart.by_name[name].id)
        return None if stored is None else tuple(n.name for n in stored)

    @property
    def trace(self) -> list[TransitionRecord]:
        """The latest transitions (at most `trace_limit`; listeners get every one)."""
        return [TransitionRecord(*r) for r in self._trace]

    @property
    def context(self) -> Mapping[str, Any]:
        """Read-only access to every context value (for introspection and tests)."""
        from types import MappingProxyType

        return MappingProxyType(self._values)

    @property
    def retries(self) -> Mapping[str, int]:
        return dict(self._values[RETRIES_KEY])

    def to_mermaid(self) -> str:
        return self.chart.to_mermaid(active=self.configuration)

    def to_dot(self) -> str:
        return self.chart.to_dot(active=self.configuration)

    # ------------------------------------------------------------------ entry points

    def _get_now(self) -> float:
        return self._now

    def _event_name(self, event: str | Event, reason: str) -> tuple[str, str]:
        """The event's name and reason; an error if no state of the chart handles it."""
        if isinstance(event, Event):
            name, reason = event.name, event.reason or reason
        elif isinstance(event, str):
            name = event
        else:
            raise TypeError(f"an event is a name or an Event, not {type(event).__name__}")
        if name not in self._sendable:
            close = difflib.get_close_matches(name, sorted(self._sendable), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UnknownEventError(f"no state of chart {self.chart.name!r} handles event {name!r}{hint}")
        return name, reason

    def _check_thread(self, what: str) -> None:
        if not self._started:
            raise RuntimeError(f"call start() before {what}()")
        if get_ident() != self._thread:
            raise RuntimeError(f"{what}() from another thread than the machine's: use post() there")

    def _run(self, body: Callable[[], Any]) -> None:
        self._busy = True
        try:
            body()
        except Exception as exc:
            self._on_exception(exc)
        finally:
            self._busy = False

    def _enter_and_drain(self, entries: Iterable[Node], default_entered: frozenset[int]) -> None:
        self._enter(entries, default_entered, ())
        self._drain()

    def _tick_body(self) -> None:
        posted = self._posted
        while posted and self._finished is None:
            name, reason = posted.popleft()
            self._steps = 0
            self._take(name, reason, None, 0, False)
            self._drain()
        if self._finished is not None:
            self._drop_posted()
            return
        now = self._now
        q = self._internal
        self._steps = 0
        if self._deadlines:
            nodes = self.chart.nodes
            for nid, deadline in list(self._deadlines.items()):
                if now >= deadline:
                    del self._deadlines[nid]
                    node = nodes[nid]
                    why = f"{node.name} timed out after {node.timeout} s"
                    q.append((node.timeout_event, why, node, self._exits[nid], True))
        active, views = self._active, self._views
        for node in self._tick_nodes:
            if active[node.id]:
                self._current = node.tag_tick
                ev = node.behaviour.on_tick(views[node.id])
                if ev is not None:
                    self._raise_outcome(node, ev)
        self._drain()

    def _drop_posted(self) -> None:
        while self._posted:
            name, reason = self._posted.popleft()
            self._drop(name, reason, f"the machine has finished in {self._finished}")

    # ------------------------------------------------------------------ selection

    def _drain(self) -> None:
        """Take eventless transitions and queued events until nothing is left."""
        q = self._internal
        eventless = self.chart.has_eventless
        while self._finished is None:
            if eventless:
                enabled = self._select_everywhere(ALWAYS)
                if enabled:
                    self._microstep(enabled, ALWAYS, "", None)
                    self._count_step()
                    continue
            if not q:
                return
            self._take(*q.popleft())
        self._drop_queued(f"the machine has finished in {self._finished}")

    def _count_step(self) -> None:
        self._steps += 1
        if self._steps > self._max_microsteps:
            self._drop_queued("a livelock was detected")
            raise LivelockError(f"livelock: more than {self._max_microsteps} transitions for one event")

    def _take(self, name: str, reason: str, origin: Node | None, stamp: int, own: bool) -> None:
        """Offer one event and fire what it enables (one microstep)."""
        if stamp >= 0 and origin is not None and (not self._active[origin.id] or self._exits[origin.id] != stamp):
            self._drop(name, reason, f"stale: {origin.name} was left before its event was processed")
            return
        leaves = self._leaves
        if (own and origin is not None) or len(leaves) == 1:
            selector = origin if own and origin is not None else leaves[0]
            t = self._select_from(selector, name)
            if t is None:
                self._drop(name, reason, f"no transition of {selector.name} or an enclosing state is enabled")
                return
            self._microstep1(t, selector, name, reason, origin)
        else:
            enabled = self._select_everywhere(name)
            if not enabled:
                where = ", ".join(n.name for n in sorted(leaves, key=_node_id))
                self._drop(name, reason, f"no transition enabled in any active region ({where})")
                return
            if len(enabled) == 1:
                self._microstep1(enabled[0][0], enabled[0][1], name, reason, origin)
            else:
                self._microstep(enabled, name, reason, origin)
        self._steps += 1
        if self._steps > self._max_microsteps:
            self._count_step()

    def _select_from(self, node: Node, name: str) -> CompiledTransition | None:
        """The first enabled transition on `name` from `node` outward."""
        s: Node | None = node
        while s is not None:
            cands = s.eventless if name == ALWAYS else s.own.get(name)
            if cands:
                for t in cands:
                    g = t.guard
                    if g is None:
                        return t
                    self._current = t.tag_guard
                    if g(self._guard_views[t.index]):
                        return t
            s = s.parent
        return None

    def _select_everywhere(self, name: str) -> list[tuple[CompiledTransition, Node]]:
        """SCXML's selectTransitions and removeConflictingTransitions."""
        chosen: list[tuple[CompiledTransition, Node]] = []
        for leaf in sorted(self._leaves, key=_node_id):
            t = self._select_from(leaf, name)
            if t is not None and all(t is not c for c, _ in chosen):
                chosen.append((t, leaf))
        if len(chosen) < 2:
            return chosen
        kept: list[tuple[CompiledTransition, Node, set[int]]] = []
        for t1, leaf in chosen:
            x1 = self._exit_ids(t1)
            beaten, losers = False, []
            for entry in kept:
                if x1 & entry[2]:
                    if entry[0].source.id < t1.source.id <= entry[0].source.last:
                        losers.append(entry)  # t1 is inside t2's source: it preempts t2
                    else:
                        beaten = True
                        break
            if not beaten:
                kept = [e for e in kept if all(e is not x for x in losers)]
                kept.append((t1, leaf, x1))
        return [(t, leaf) for t, leaf, _ in kept]

    def _exit_ids(self, t: CompiledTransition) -> set[int]:
        if t.domain is None:
            return set()
        return {n.id for n in self._active_inside(t.domain)}

    def _active_inside(self, node: Node) -> list[Node]:
        """Active states properly inside `node`, in document order."""
        out: list[Node] = []
        active, active_child = self._active, self._active_child
        if node.kind is Kind.PARALLEL:
            stack = [c for c in reversed(node.children) if active[c.id]]
        else:
            c = active_child[node.id]
            stack = [] if c is None else [c]
        while stack:
            n = stack.pop()
            out.append(n)
            if n.kind is Kind.PARALLEL:
                stack.extend(c for c in reversed(n.children) if active[c.id])
            else:
                c = active_child[n.id]
                if c is not None:
                    stack.append(c)
        return out

    # ------------------------------------------------------------------ microsteps

    def _microstep1(self, t: CompiledTransition, selector: Node, event: str, reason: str, origin: Node | None) -> None:
        """One transition (the common case, kept short)."""
        if (t.consumes is not None or t.resets) and not self._spend([t], event, reason, selector):
            return
        self.transitions_taken += 1
        if self._trace_on:
            rec = (
                self._now,
                (origin or selector).name,
                t.target_label or selector.name,
                event,
                reason or t.reason,
                t.source.name,
            )
            self._trace.append(rec)
            if self._listeners:
                self._notify(rec)
        domain = t.domain
        if domain is None:  # internal: the action only
            if t.action is not None:
                self._current = t.tag_action
                t.action(self._action_views[t.index])
            return
        child = self._active_child[domain.id]
        if child is not None:
            self._exit_states([child] if child.is_leaf else self._active_inside(domain), origin)
        if t.action is not None:
            self._current = t.tag_action
            t.action(self._action_views[t.index])
        if t.dynamic:
            self._enter_dynamic([t])
        else:
            self._enter(t.entries, t.default_entered, ())

    def _microstep(
        self, enabled: list[tuple[CompiledTransition, Node]], event: str, reason: str, origin: Node | None
    ) -> None:
        """Several non-conflicting transitions together: all exits, all actions, all entries."""
        ts = [t for t, _ in enabled]
        if any(t.consumes is not None or t.resets for t in ts) and not self._spend(ts, event, reason, enabled[0][1]):
            return
        for t, selector in enabled:
            self._record(t, origin or selector, event, reason)
        exiting: dict[int, Node] = {}
        for t in ts:
            if t.domain is not None:
                exiting.update((n.id, n) for n in self._active_inside(t.domain))
        self._exit_states([exiting[i] for i in sorted(exiting)], origin)
        for t in ts:
            if t.action is not None:
                self._current = t.tag_action
                t.action(self._action_views[t.index])
        entering = [t for t in ts if t.domain is not None]
        if entering:
            self._enter_dynamic(entering)

    def _spend(self, ts: list[CompiledTransition], event: str, reason: str, selector: Node) -> bool:
        """Spend the retry budgets the transitions consume; False if one is spent (aborted)."""
        counts = self._values[RETRIES_KEY]
        for t in ts:
            if t.consumes is not None:
                limit = self.chart.budgets[t.consumes]
                if counts.get(t.consumes, 0) + 1 > limit:
                    why = f"retry budget {t.consumes!r} spent ({limit} retries); last: {reason or t.reason or event}"
                    self._go_abort(event, why, selector.name)
                    return False
        for t in ts:
            if t.consumes is not None:
                counts[t.consumes] = counts.get(t.consumes, 0) + 1
            for b in t.resets:
                counts[b] = 0
        return True

    def _record(self, t: CompiledTransition, selector: Node, event: str, reason: str) -> None:
        self.transitions_taken += 1
        if not self._trace_on:
            return
        rec = (self._now, selector.name, t.target_label or selector.name, event, reason or t.reason, t.source.name)
        self._trace.append(rec)
        if self._listeners:
            self._notify(rec)

    def _notify(self, rec: tuple[float, str, str, str, str, str]) -> None:
        """Tell the listeners. A failing listener (a full disk, a broken log sink)
        must not stop the cell: its error is recorded and the run goes on."""
        r = TransitionRecord(*rec)
        for fn in self._listeners:
            try:
                fn(r)
            except Exception as exc:  # noqa: BLE001
                self.listener_errors.append(f"{type(exc).__name__} in listener {fn!r}: {exc}")

    def _drop(self, name: str, reason: str, why: str) -> None:
        self.dropped_events += 1
        self.drops.append(DroppedEvent(self._now, name, reason, why))

    # ------------------------------------------------------------------ exit and entry

    def _exit_states(self, states: list[Node], origin: Node | None) -> None:
        """Exit `states` (given in document order) last first, recording history first."""
        for n in states:
            if n.histories:
                self._store_history(n)
        views, active = self._views, self._active
        for n in reversed(states):
            if not active[n.id]:
                continue  # already left (a transition action left it)
            self._leave(n)
            if n.has_halt and (origin is None or not (n.id <= origin.id <= n.last)):
                self._current = n.tag_halt
                if n.behaviour.on_halt(views[n.id]) is not None:  # type: ignore[func-returns-value]
                    raise _HookError(f"state {n.name!r}: on_halt returned an event; {ONLY_ENTRY_AND_TICK}")
            if n.has_exit:
                self._current = n.tag_exit
                if n.behaviour.on_exit(views[n.id]) is not None:  # type: ignore[func-returns-value]
                    raise _HookError(f"state {n.name!r}: on_exit returned an event; {ONLY_ENTRY_AND_TICK}")

    def _leave(self, n: Node) -> None:
        # Marked left before its hooks run: a raising exit action is not retried by the abort.
        nid = n.id
        self._active[nid] = False
        self._exits[nid] += 1
        self._active_child[nid] = None
        if n.is_leaf:
            self._leaves.remove(n)
        if n.has_extras:
            self._scratch[nid] = None
            self._deadlines.pop(nid, None)

    def _store_history(self, n: Node) -> None:
        for h in n.histories:
            if h.deep:
                stored = tuple(sorted((x for x in self._leaves if n.id < x.id <= n.last), key=_node_id))
            else:
                stored = tuple(c for c in n.children if self._active[c.id])
            self._history[h.id] = stored

    def _enter_dynamic(self, ts: list[CompiledTransition]) -> None:
        history = self._history
        es = EntrySet(lambda h: history.get(h.id))
        for t in ts:
            es.add(t.targets, t.domain)
        self._enter(es.ordered(), frozenset(es.default_entered), tuple(es.history_actions))

    def _enter(
        self, entries: Iterable[Node], default_entered: frozenset[int], history_actions: tuple[CompiledTransition, ...]
    ) -> None:
        active, active_child, entered_at, views, now = (
            self._active,
            self._active_child,
            self._entered_at,
            self._views,
            self._now,
        )
        for n in entries:
            nid = n.id
            active[nid] = True
            p = n.parent
            if p is not None:
                active_child[p.id] = n
            entered_at[nid] = now
            if n.is_leaf:
                self._leaves.append(n)
            if n.has_extras:  # a timeout, scratch data, an initial action, a final state
                self._enter_extras(n, default_entered, history_actions, before=True)
            if n.has_entry:
                self._current = n.tag_entry
                ev = n.behaviour.on_entry(views[nid])
                if ev is not None:
                    self._raise_outcome(n, ev)
            if n.has_extras or history_actions:
                self._enter_extras(n, default_entered, history_actions, before=False)

    def _enter_extras(
        self, n: Node, default_entered: frozenset[int], history_actions: tuple[CompiledTransition, ...], before: bool
    ) -> None:
        if before:
            if n.timeout is not None:
                self._deadlines[n.id] = self._now + n.timeout
            if n.scratch_cls is not None:
                self._scratch[n.id] = n.scratch_cls()
            return
        if n.initial_action is not None and n.id in default_entered:
            self._run_action(n.initial_action)
        for ha in history_actions:
            if ha.source.parent is n:
                self._run_action(ha)
        if n.is_final:
            self._completed(n)

    def _run_action(self, t: CompiledTransition) -> None:
        if t.action is not None:
            self._current = t.tag_action
            t.action(self._action_views[t.index])

    def _raise_outcome(self, n: Node, ev: EventLike) -> None:
        if type(ev) is str:
            name, reason = ev, ""
        elif isinstance(ev, Event):
            name, reason = ev.name, ev.reason
        else:
            raise _HookError(f"state {n.name!r} returned {ev!r}: an event is a name or an Event")
        if name not in n.outcomes:
            declared = ", ".join(sorted(n.outcomes)) or "none"
            raise _HookError(f"state {n.name!r} raised {name!r}, which is not one of its outcomes ({declared})")
        self._internal.append((name, reason, n, self._exits[n.id], True))

    def _completed(self, final: Node) -> None:
        parent = final.parent
        if parent is None or parent.parent is None:
            self._finished = final.name
            return
        q = self._internal
        # Completion events are never stale (as in SCXML): stamp -1. The origin only
        # spares the completed state and its ancestors their on_halt.
        q.append((parent.done, f"{final.name} reached", parent, -1, False))
        par = parent.parent
        if parent.is_region and par is not None:
            if par.join == "any" or all(
                (c := self._active_child[r.id]) is not None and c.is_final for r in par.children
            ):
                q.append((par.done, f"{parent.name} final", par, -1, False))

    # ------------------------------------------------------------------ faults

    def _on_exception(self, exc: Exception) -> None:
        abort = self.chart.abort_node
        if isinstance(exc, MachineFault) and abort is None:
            raise exc  # a spent budget or a livelock with nowhere to go: already says why
        state, phase = self._current
        if isinstance(exc, LivelockError | _HookError):
            reason, event = str(exc), "livelock" if isinstance(exc, LivelockError) else "fault"
        else:
            reason, event = f"{type(exc).__name__} in {state}.{phase}: {exc}", "fault"
        if abort is None:
            raise MachineFault(reason) from exc
        self.faults.append(reason)
        self._go_abort(event, reason, state or self.chart.root.name)

    def _go_abort(self, event: str, reason: str, source: str) -> None:
        """Exit every active state (each hook runs, its error recorded), enter the abort
        state. A KeyboardInterrupt (or SystemExit) on the way is held until it is done."""
        abort = self.chart.abort_node
        if abort is None:
            raise MachineFault(reason)
        self._drop_queued("the machine aborted")
        self.transitions_taken += 1
        held: BaseException | None = None
        if self._trace_on:
            rec = (self._now, source, abort.name, event, reason, self.chart.root.name)
            self._trace.append(rec)
            try:
                self._notify(rec)
            except BaseException as exc:  # Ctrl-C in a listener: the safe stop comes first
                held = exc
        held = self._exit_everything_safely() or held
        held = self._enter_abort_safely() or held
        self._finished = abort.name
        self._drop_queued("the machine aborted")  # raised by the hooks of the safe stop
        if held is not None:
            raise held

    def _drop_queued(self, why: str) -> None:
        while self._internal:
            name, reason = self._internal.popleft()[:2]
            self._drop(name, reason, why)

    def _exit_everything_safely(self) -> BaseException | None:
        held: BaseException | None = None
        for n in reversed(self._active_inside(self.chart.root)):
            if not self._active[n.id]:
                continue
            self._leave(n)
            beh = n.behaviour
            for has, hook, tag in ((n.has_halt, beh.on_halt, n.tag_halt), (n.has_exit, beh.on_exit, n.tag_exit)):
                if has:
                    held = self._safe_call(n, hook, tag) or held
        return held

    def _enter_abort_safely(self) -> BaseException | None:
        held: BaseException | None = None
        for n in self._abort_entries:
            self._active[n.id] = True
            if n.parent is not None:
                self._active_child[n.parent.id] = n
            self._entered_at[n.id] = self._now
            if n.is_leaf:
                self._leaves.append(n)
            if n.has_entry:
                held = self._safe_call(n, n.behaviour.on_entry, n.tag_entry) or held
        return held

    def _safe_call(self, n: Node, fn: Callable[[ContextView], Any], tag: tuple[str, str]) -> BaseException | None:
        self._current = tag
        try:
            if fn(self._views[n.id]) is not None and tag[1] != "on_entry":
                self.faults.append(f"state {n.name!r}: {tag[1]} returned an event (ignored)")
        except Exception as exc:  # noqa: BLE001 - the safe stop must go on
            self.faults.append(f"{type(exc).__name__} in {n.name}.{tag[1]}: {exc}")
        except BaseException as exc:  # Ctrl-C during the safe stop: finish it first
            self.faults.append(f"{type(exc).__name__} in {n.name}.{tag[1]} (held until the abort was done)")
            return exc
        return None

    # ------------------------------------------------------------------ snapshots

    def snapshot(self) -> dict[str, Any]:
        """The active configuration, timers, history, scratch data and context as JSON data."""
        schema = self.chart.schema
        context = {}
        for name, info in schema.keys.items():
            if info.transient:
                continue
            context[name] = schema.adapter(name).dump_python(self._values[name], mode="json")
        nodes = self.chart.nodes
        return {
            "format": SNAPSHOT_FORMAT,
            "chart": self.chart.name,
            "signature": chart_signature(self.chart),
            "time": self._now,
            "finished": self._finished,
            "active": [n.name for n in nodes if self._active[n.id]],
            "time_in_state": {n.name: self._now - self._entered_at[n.id] for n in nodes if self._active[n.id]},
            "timers_left": {nodes[i].name: d - self._now for i, d in sorted(self._deadlines.items())},
            "history": {nodes[h].name: [s.name for s in v] for h, v in sorted(self._history.items())},
            "scratch": {
                n.name: _adapter(type(self._scratch[n.id])).dump_python(self._scratch[n.id], mode="json")
                for n in nodes
                if self._scratch[n.id] is not None
            },
            "context": context,
        }

    def snapshot_json(self) -> str:
        return json.dumps(self.snapshot(), sort_keys=True)

    @classmethod
    def restore(
        cls,
        chart: Chart,
        snapshot: Mapping[str, Any] | str,
        *,
        clock: Callable[[], float] | Any,
        reenter: bool = True,
        **kwargs: Any,
    ) -> Machine:
        """A machine resumed from `snapshot`.

        With `reenter` (the default) the snapshotted states are entered again,
        outermost first, running their entry actions: after a stop the hardware
        is in an unknown state, so a motion state re-plans from where the arm is.
        With `reenter=False` only the flags, timers, scratch data and context are restored.
        """
        snap = json.loads(snapshot) if isinstance(snapshot, str) else dict(snapshot)
        if snap.get("format") not in (SNAPSHOT_FORMAT, "pickfsm.snapshot/1"):  # /1: no history, no scratch
            raise SnapshotError(f"not a pickfsm snapshot (format {snap.get('format')!r})")
        if snap.get("signature") != chart_signature(chart):
            raise SnapshotError(
                f"snapshot was taken from a different chart ({snap.get('chart')!r}, "
                f"signature {snap.get('signature')}) than {chart.name!r} ({chart_signature(chart)})"
            )
        m = cls(chart, clock=clock, initial=_snapshot_values(chart, snap), **kwargs)
        active = _snapshot_nodes(chart, snap.get("active", []), "active")
        _check_configuration(chart, active)
        for name, stored in snap.get("history", {}).items():
            (h,) = _snapshot_nodes(chart, [name], "history")
            m._history[h.id] = tuple(_snapshot_nodes(chart, stored, "history"))
        m._started = True
        m._thread = get_ident()
        m._now = m._clock()
        ordered = sorted(active, key=_node_id)
        if reenter:
            m._steps = 0
            m._run(lambda: m._enter_and_drain(ordered, frozenset()))
            return m
        m._restore_flags(snap, ordered)
        return m

    def _restore_flags(self, snap: Mapping[str, Any], ordered: list[Node]) -> None:
        time_in = snap.get("time_in_state", {})
        scratch = snap.get("scratch", {})
        for n in ordered:
            self._active[n.id] = True
            if n.parent is not None:
                self._active_child[n.parent.id] = n
            self._entered_at[n.id] = self._now - float(time_in.get(n.name, 0.0))
            if n.is_leaf:
                self._leaves.append(n)
            if n.scratch_cls is not None:
                raw = scratch.get(n.name)
                try:
                    cls = n.scratch_cls
                    self._scratch[n.id] = cls() if raw is None else _adapter(cls).validate_python(raw)
                except Exception as exc:
                    raise SnapshotError(f"snapshot scratch of {n.name!r}: {exc}") from exc
        for name, left in snap.get("timers_left", {}).items():
            self._deadlines[self.chart.by_name[name].id] = self._now + float(left)
        self._finished = snap.get("finished")


def _initial_values(chart: Chart, initial: Mapping[str, Any] | None) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for name, info in chart.schema.keys.items():
        if initial is not None and name in initial:
            value = initial[name]
            if not isinstance(value, info.runtime_types):
                raise ContextError(
                    f"initial context: key {name!r} expects {info.annotation}, got {type(value).__name__}"
                )
            values[name] = value
        else:
            values[name] = info.default_factory()
    if initial is not None:
        unknown = set(initial) - set(chart.schema.keys)
        if unknown:
            raise ContextError(f"initial context: unknown keys {sorted(unknown)}")
    return values


def _abort_entries(chart: Chart) -> tuple[Node, ...]:
    if chart.abort_node is None:
        return ()
    es = EntrySet()
    es.add([chart.abort_node], chart.root)
    return tuple(es.ordered())


_ADAPTERS: dict[type, Any] = {}


def _adapter(cls: type) -> Any:
    from pydantic import TypeAdapter

    if cls not in _ADAPTERS:
        _ADAPTERS[cls] = TypeAdapter(cls)
    return _ADAPTERS[cls]


def _snapshot_values(chart: Chart, snap: Mapping[str, Any]) -> dict[str, Any]:
    schema = chart.schema
    values: dict[str, Any] = {}
    for name, raw in snap.get("context", {}).items():
        if name not in schema.keys:
            raise SnapshotError(f"snapshot context key {name!r} is not in the schema")
        try:
            values[name] = schema.adapter(name).validate_python(raw)
        except Exception as exc:
            raise SnapshotError(f"snapshot context key {name!r}: {exc}") from exc
        if not isinstance(values[name], _runtime_types(schema.keys[name].annotation)):
            raise SnapshotError(f"snapshot context key {name!r}: wrong type after decoding")
    return values


def _snapshot_nodes(chart: Chart, names: Iterable[Any], what: str) -> list[Node]:
    out = []
    for name in names:
        node = chart.by_name.get(name) if isinstance(name, str) else None
        if node is None:
            raise SnapshotError(f"snapshot {what} names a state this chart does not have: {name!r}")
        out.append(node)
    return out


def _node_id(n: Node) -> int:
    return n.id


def _check_configuration(chart: Chart, active: list[Node]) -> None:
    ids = {n.id for n in active}
    if chart.root.id not in ids:
        raise SnapshotError("snapshot configuration does not contain the root")
    for n in active:
        if n.is_history:
            raise SnapshotError(f"snapshot: history state {n.name!r} cannot be active")
        if n.parent is not None and n.parent.id not in ids:
            raise SnapshotError(f"snapshot: {n.name!r} is active but its parent is not")
        if n.kind is Kind.COMPOSITE:
            on = [c for c in n.children if c.id in ids]
            if len(on) != 1:
                raise SnapshotError(f"snapshot: composite {n.name!r} needs one active child")
        if n.kind is Kind.PARALLEL and not all(r.id in ids for r in n.children):
            raise SnapshotError(f"snapshot: parallel {n.name!r} needs all regions active")
