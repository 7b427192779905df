"""Running a compiled chart: ticks, events, transitions, timeouts, faults, snapshots.

Semantics (UML statecharts, run-to-completion):

- `tick()` reads the clock once, raises the timeout events of states whose
  time is up, runs the tick actions of the active states outermost first
  (regions in declaration order), then processes every queued event before it
  returns, including events raised by entry actions on the way.
- An event raised by a state is offered to that state first and bubbles out
  through its ancestors; the first transition whose guard holds fires. An
  external event (`send`) is offered to the active leaves in document order.
  An event whose raiser was left by an earlier transition of the same tick is
  stale and dropped. An event no guard admits is dropped.
- A transition exits every active state inside its domain innermost first
  (`on_halt` for states the event did not come from, which for an external
  event is all of them, then `on_exit`), runs
  its action, then enters the target path outermost first and the target's
  default children. The exit and entry lists are computed when the chart is
  built; the machine keeps only flags and the active child of each composite.
- A final child completes its composite (`done`); a parallel state joins when
  all or any of its regions complete. A final state of the root ends the run.
- An exception from any action, or a spent retry budget, exits everything
  (every `on_halt`/`on_exit` runs, errors there are recorded and skipped) and
  enters the abort state. With no abort state declared the error propagates.

The machine never reads wall time: `clock` is any zero-argument callable or an
object with `now()`. All run-time data lives in the machine instance.
"""

from __future__ import annotations

import hashlib
import json
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple

from pickfsm.engine.chart import DONE, Chart, CompiledTransition, Kind, Node, _entries
from pickfsm.engine.context import RETRIES_KEY, ContextError, ContextView, _runtime_types
from pickfsm.engine.state import Event, EventLike

SNAPSHOT_FORMAT = "pickfsm.snapshot/1"


class TransitionRecord(NamedTuple):
    t: float
    source: str  # the state the event came from ("from" in the JSON trace)
    target: str  # the state the transition went to ("to")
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


class MachineFault(RuntimeError):
    """An action raised and the chart has no abort state to go to."""


class LivelockError(RuntimeError):
    """A tick did not come to rest: events kept raising events."""


class SnapshotError(ValueError):
    """A snapshot does not fit this chart."""


def chart_signature(chart: Chart) -> str:
    text = ";".join(f"{n.path}:{n.kind.value}" for n in chart.nodes)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Machine:
    """One run of a chart: its active configuration, context, timers and trace."""

    def __init__(
        self,
        chart: Chart,
        *,
        clock: Callable[[], float] | Any,
        initial: Mapping[str, Any] | None = None,
        trace: bool = True,
        listeners: Iterable[Callable[[TransitionRecord], None]] = (),
        max_microsteps: int = 10_000,
    ) -> None:
        self.chart = chart
        self._clock: Callable[[], float] = clock.now if hasattr(clock, "now") else clock
        self._values: dict[str, Any] = {}
        for name, info in chart.schema.keys.items():
            if initial is not None and name in initial:
                value = initial[name]
                if not isinstance(value, info.runtime_types):
                    raise ContextError(
                        f"initial context: key {name!r} expects {info.annotation}, "
                        f"got {type(value).__name__}"
                    )
                self._values[name] = value
            else:
                self._values[name] = info.default_factory()
        if initial is not None:
            unknown = set(initial) - set(chart.schema.keys)
            if unknown:
                raise ContextError(f"initial context: unknown keys {sorted(unknown)}")
        n = len(chart.nodes)
        self._active = [False] * n
        self._active_child: list[Node | None] = [None] * n
        self._entered_at = [0.0] * n
        self._deadlines: dict[int, float] = {}
        self._leaves: list[Node] = []
        now_fn = self._get_now
        self._views = [node.view_cls(self._values, now_fn) for node in chart.nodes]
        self._guard_views: dict[int, ContextView] = {}
        self._action_views: dict[int, ContextView] = {}
        for t in chart.transitions:
            if t.guard_view is not None:
                self._guard_views[id(t)] = t.guard_view(self._values, now_fn)
            if t.action_view is not None:
                self._action_views[id(t)] = t.action_view(self._values, now_fn)
        self._tick_nodes = tuple(nd for nd in chart.nodes if nd.has_tick)
        # Each queued event carries its raiser's exit count when it was raised: a
        # raiser left since (even if re-entered in the same tick) makes it stale.
        self._exits = [0] * n
        self._queue: deque[tuple[EventLike, Node | None, int]] = deque()
        self._trace_on = trace
        self._trace: list[tuple[float, str, str, str, str, str]] = []
        self._listeners = tuple(listeners)
        self._max_microsteps = max_microsteps
        self._now = 0.0
        self._started = False
        self._finished: str | None = None
        self._current: tuple[str, str] = ("", "")
        self.faults: list[str] = []
        self.listener_errors: list[str] = []
        self.dropped_events = 0

    # ------------------------------------------------------------------ public

    def start(self) -> Machine:
        """Enter the initial configuration (running entry actions)."""
        if self._started:
            raise RuntimeError("machine already started")
        self._started = True
        self._now = self._clock()
        root = self.chart.root
        self._guarded(lambda: (self._enter_all((root, *root.default_entry)), self._process()))
        return self

    def tick(self) -> None:
        """One run-to-completion step at the clock's current time."""
        if self._finished is not None:
            return
        if not self._started:
            raise RuntimeError("call start() before tick()")
        self._now = self._clock()
        self._guarded(self._tick_body)

    def send(self, event: str | Event, reason: str = "") -> None:
        """Deliver an external event now (processed to completion before returning).

        It is offered to the active leaves in document order, each bubbling out.
        It comes from outside every state, so every state it leaves is halted.
        """
        if self._finished is not None:
            return
        if not self._started:
            raise RuntimeError("call start() before send()")
        self._now = self._clock()
        if event.__class__ is not str:
            event, reason = event.name, event.reason or reason  # type: ignore[union-attr]
        try:
            leaves = self._leaves
            if len(leaves) == 1:
                leaf = leaves[0]
                t = self._select(leaf.resolve.get(event))  # type: ignore[arg-type]
            else:
                t, leaf = self._offer_to_leaves(event)  # type: ignore[arg-type,assignment]
            if t is None:
                self.dropped_events += 1
                return
            # No state raised it: every state it leaves is halted.
            self._fire(t, leaf, event, reason, external=True)  # type: ignore[arg-type]
            if self._queue and self._finished is None:
                self._process()
        except Exception as exc:
            self._on_exception(exc)

    def add_listener(self, fn: Callable[[TransitionRecord], None]) -> None:
        """Call fn with every transition record from now on (needs trace=True)."""
        self._listeners = (*self._listeners, fn)

    def abort(self, reason: str, event: str = "abort") -> None:
        """Stop the run from outside (a backend fault, Ctrl-C): every exit action runs,
        then the abort state is entered. Without an abort state it raises MachineFault."""
        if self._finished is not None:
            return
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

    @property
    def trace(self) -> list[TransitionRecord]:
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

    # ------------------------------------------------------------------ the hot path

    def _get_now(self) -> float:
        return self._now

    def _tick_body(self) -> None:
        now = self._now
        q = self._queue
        if self._deadlines:
            nodes = self.chart.nodes
            for nid, deadline in list(self._deadlines.items()):
                if now >= deadline:
                    del self._deadlines[nid]
                    node = nodes[nid]
                    q.append(
                        (Event(node.timeout_event, f"{node.name} timed out after {node.timeout} s"),
                         node, self._exits[nid])
                    )  # fmt: skip
        active = self._active
        views = self._views
        exits = self._exits
        for node in self._tick_nodes:
            if active[node.id]:
                self._current = node.tag_tick
                ev = node.behaviour.on_tick(views[node.id])
                if ev is not None:
                    q.append((ev, node, exits[node.id]))
        self._process()

    def _process(self) -> None:
        q = self._queue
        active = self._active
        exits = self._exits
        steps = 0
        while q:
            ev, raiser, stamp = q.popleft()
            if raiser is not None and (not active[raiser.id] or exits[raiser.id] != stamp):
                continue  # stale: its raiser was left earlier in this step
            if ev.__class__ is str:
                name, reason = ev, ""
            else:
                name, reason = ev.name, ev.reason  # type: ignore[union-attr]
            external = raiser is None
            if external:
                t, raiser = self._offer_to_leaves(name)
            else:
                t = self._select(raiser.resolve.get(name))
            if t is None:
                self.dropped_events += 1
                continue
            self._fire(t, raiser, name, reason, external)  # type: ignore[arg-type]
            if self._finished is not None:
                q.clear()
                return
            steps += 1
            if steps > self._max_microsteps:
                q.clear()
                raise LivelockError(
                    f"more than {self._max_microsteps} transitions in one step (last: {t.label})"
                )

    def _offer_to_leaves(self, name: str) -> tuple[CompiledTransition | None, Node | None]:
        leaves = self._leaves if len(self._leaves) == 1 else sorted(self._leaves, key=_node_id)
        for leaf in leaves:
            t = self._select(leaf.resolve.get(name))
            if t is not None:
                return t, leaf
        return None, None

    def _select(self, candidates: tuple[CompiledTransition, ...] | None) -> CompiledTransition | None:
        if not candidates:
            return None
        for t in candidates:
            g = t.guard
            if g is None:
                return t
            self._current = t.tag_guard
            if g(self._guard_views[id(t)]):
                return t
        return None

    def _fire(
        self, t: CompiledTransition, raiser: Node, event: str, reason: str, external: bool = False
    ) -> None:
        if t.consumes is not None or t.resets:
            counts = self._values[RETRIES_KEY]
            if t.consumes is not None:
                used = counts.get(t.consumes, 0) + 1
                limit = self.chart.budgets[t.consumes]
                if used > limit:
                    self._go_abort(
                        event,
                        f"retry budget {t.consumes!r} spent ({limit} retries); "
                        f"last: {reason or t.reason or event}",
                        raiser.name,
                    )
                    return
                counts[t.consumes] = used
            for b in t.resets:
                counts[b] = 0
        target = t.target
        if self._trace_on:
            rec = (
                self._now,
                raiser.name,
                target.name if target is not None else raiser.name,
                event,
                reason or t.reason,
                t.source.name,
            )
            self._trace.append(rec)
            if self._listeners:
                self._notify(rec)
        if target is None:
            if t.action is not None:
                self._current = t.tag_action
                t.action(self._action_views[id(t)])
            return
        child = self._active_child[t.domain.id]  # type: ignore[union-attr]
        if child is not None:
            self._exit_subtree(child, -1 if external else raiser.id, False)
        if t.action is not None:
            self._current = t.tag_action
            t.action(self._action_views[id(t)])
        self._enter_all(t.entries)

    def _notify(self, rec: tuple[float, str, str, str, str, str]) -> None:
        """Tell the listeners. A failing listener (a full disk, a broken log sink)
        must not stop the cell: its error is recorded and the run goes on."""
        r = TransitionRecord(*rec)
        for fn in self._listeners:
            try:
                fn(r)
            except Exception as exc:  # noqa: BLE001
                self.listener_errors.append(f"{type(exc).__name__} in listener {fn!r}: {exc}")

    def _enter_all(self, entries: Iterable[Node]) -> None:
        active = self._active
        now = self._now
        for n in entries:
            active[n.id] = True
            p = n.parent
            if p is not None:
                self._active_child[p.id] = n
            self._entered_at[n.id] = now
            if n.timeout is not None:
                self._deadlines[n.id] = now + n.timeout
            if n.is_leaf:
                self._leaves.append(n)
            if n.has_entry:
                self._current = n.tag_entry
                ev = n.behaviour.on_entry(self._views[n.id])
                if ev is not None:
                    self._queue.append((ev, n, self._exits[n.id]))
            if n.is_final:
                self._completed(n)

    def _completed(self, final: Node) -> None:
        parent = final.parent
        if parent is None or parent.parent is None:
            self._finished = final.name
            return
        if parent.is_region:
            par = parent.parent
            if par.join == "any" or all(
                (c := self._active_child[r.id]) is not None and c.is_final for r in par.children
            ):
                self._queue.append((DONE, par, self._exits[par.id]))
        else:
            self._queue.append((DONE, parent, self._exits[parent.id]))

    def _exit_subtree(self, node: Node, raiser_id: int, safe: bool) -> None:
        """Exit `node` and every active state inside it, innermost first."""
        active = self._active
        active_child = self._active_child
        chain = []
        n: Node | None = node
        while n is not None:
            chain.append(n)
            kind = n.kind
            if kind is Kind.COMPOSITE:
                n = active_child[n.id]
            else:
                if kind is Kind.PARALLEL:
                    for region in reversed(n.children):
                        if active[region.id]:
                            self._exit_subtree(region, raiser_id, safe)
                break
        for n in reversed(chain):
            if not active[n.id]:
                continue  # already left (its exit raised, or a transition action did)
            # Mark it left first, so a raising exit action is not retried by the abort.
            active[n.id] = False
            self._exits[n.id] += 1
            active_child[n.id] = None
            if n.timeout is not None:
                self._deadlines.pop(n.id, None)
            if n.is_leaf:
                self._leaves.remove(n)
            if n.has_halt and raiser_id not in n.descendant_ids:
                self._current = n.tag_halt
                if safe:
                    self._safe_call(n, n.behaviour.on_halt)
                else:
                    n.behaviour.on_halt(self._views[n.id])
            if n.has_exit:
                self._current = n.tag_exit
                if safe:
                    self._safe_call(n, n.behaviour.on_exit)
                else:
                    n.behaviour.on_exit(self._views[n.id])

    def _safe_call(self, node: Node, fn: Callable[[ContextView], None]) -> None:
        try:
            fn(self._views[node.id])
        except Exception as exc:  # noqa: BLE001 - the safe stop must go on
            self.faults.append(f"{type(exc).__name__} in {node.name}.{self._current[1]}: {exc}")

    # ------------------------------------------------------------------ faults

    def _guarded(self, body: Callable[[], None]) -> None:
        try:
            body()
        except Exception as exc:
            self._on_exception(exc)

    def _on_exception(self, exc: Exception) -> None:
        if isinstance(exc, LivelockError):
            raise exc
        if isinstance(exc, MachineFault) and self.chart.abort_node is None:
            raise exc  # a spent budget with nowhere to go: already says why
        state, phase = self._current
        reason = f"{type(exc).__name__} in {state}.{phase}: {exc}"
        if self.chart.abort_node is None:
            raise MachineFault(reason) from exc
        self.faults.append(reason)
        self._go_abort("fault", reason, state)

    def _go_abort(self, event: str, reason: str, source: str) -> None:
        abort = self.chart.abort_node
        if abort is None:
            raise MachineFault(reason)
        self._queue.clear()
        root = self.chart.root
        if self._trace_on:
            rec = (self._now, source, abort.name, event, reason, root.name)
            self._trace.append(rec)
            self._notify(rec)
        child = self._active_child[root.id]
        if child is not None:
            self._exit_subtree(child, -1, True)
        try:
            self._enter_all(_entries(root, abort))
        except Exception as exc:  # noqa: BLE001
            self.faults.append(f"{type(exc).__name__} in {abort.name}.on_entry: {exc}")
        self._queue.clear()
        self._finished = abort.name

    # ------------------------------------------------------------------ snapshots

    def snapshot(self) -> dict[str, Any]:
        """The active configuration, timers and context as JSON-compatible data."""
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
            "time_in_state": {
                n.name: self._now - self._entered_at[n.id] for n in nodes if self._active[n.id]
            },
            "timers_left": {nodes[i].name: d - self._now for i, d in sorted(self._deadlines.items())},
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
        With `reenter=False` only the flags, timers and context are restored.
        """
        snap = json.loads(snapshot) if isinstance(snapshot, str) else dict(snapshot)
        if snap.get("format") != SNAPSHOT_FORMAT:
            raise SnapshotError(f"not a pickfsm snapshot (format {snap.get('format')!r})")
        if snap.get("signature") != chart_signature(chart):
            raise SnapshotError(
                f"snapshot was taken from a different chart ({snap.get('chart')!r}, "
                f"signature {snap.get('signature')}) than {chart.name!r} ({chart_signature(chart)})"
            )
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
        m = cls(chart, clock=clock, initial=values, **kwargs)
        active = [chart.by_name.get(a) for a in snap.get("active", [])]
        if any(a is None for a in active):
            raise SnapshotError("snapshot names states this chart does not have")
        _check_configuration(chart, active)  # type: ignore[arg-type]
        m._started = True
        m._now = m._clock()
        ordered = sorted(active, key=_node_id)  # type: ignore[arg-type]
        if reenter:
            m._guarded(lambda: (m._enter_all(ordered), m._process()))
            return m
        time_in = snap.get("time_in_state", {})
        for n in ordered:
            m._active[n.id] = True
            if n.parent is not None:
                m._active_child[n.parent.id] = n
            m._entered_at[n.id] = m._now - float(time_in.get(n.name, 0.0))
            if n.is_leaf:
                m._leaves.append(n)
        for name, left in snap.get("timers_left", {}).items():
            m._deadlines[chart.by_name[name].id] = m._now + float(left)
        m._finished = snap.get("finished")
        return m


def _node_id(n: Node) -> int:
    return n.id


def _check_configuration(chart: Chart, active: list[Node]) -> None:
    ids = {n.id for n in active}
    if chart.root.id not in ids:
        raise SnapshotError("snapshot configuration does not contain the root")
    for n in active:
        if n.parent is not None and n.parent.id not in ids:
            raise SnapshotError(f"snapshot: {n.name!r} is active but its parent is not")
        if n.kind is Kind.COMPOSITE:
            on = [c for c in n.children if c.id in ids]
            if len(on) != 1:
                raise SnapshotError(f"snapshot: composite {n.name!r} needs one active child")
        if n.kind is Kind.PARALLEL and not all(r.id in ids for r in n.children):
            raise SnapshotError(f"snapshot: parallel {n.name!r} needs all regions active")
