"""Building a chart, checking it, and compiling it for the machine.

    b = ChartBuilder("Cell", context=CellContext)
    b.state("Survey", Survey(camera), on={"surveyed": "Select"})
    with b.composite("Grasp", on={"failed": "Relocate"}) as g:
        g.state("Close", Close(gripper), on={"contact": "Verify"})
        ...
    b.final("Done")
    chart = b.build()          # raises ChartError listing every problem

Everything the machine needs on its hot path is computed here, once: for each
state and event the ordered list of candidate transitions (innermost first),
for each transition its domain (the state whose inside is exited) and the
exact list of states to enter. A compiled chart is immutable and holds no
run-time data, so any number of machines can run one chart.
"""

from __future__ import annotations

import difflib
import enum
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from pickfsm.engine.context import (
    ContextSchema,
    ContextView,
    KeyInfo,
    _runtime_types,
    is_compatible,
    make_view_class,
    type_name,
)
from pickfsm.engine.state import (
    NO_KEYS,
    Action,
    Guard,
    KeySpec,
    Passive,
    State,
    Transition,
    TransitionSpec,
    overrides,
)

DONE = "done"  # completion event raised by a composite whose final child is reached
TIMEOUT = "timeout"


class ChartError(Exception):
    """The chart is inconsistent. `problems` holds one readable line per problem."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("invalid chart:\n  " + "\n  ".join(problems))


class Kind(enum.Enum):
    LEAF = "leaf"
    COMPOSITE = "composite"
    PARALLEL = "parallel"
    FINAL = "final"


@dataclass
class _Decl:
    name: str
    kind: Kind
    behaviour: State
    parent: _Decl | None
    on: dict[str, list[Transition]] = field(default_factory=dict)
    children: list[_Decl] = field(default_factory=list)
    initial: str | None = None
    timeout: float | None = None
    timeout_event: str = TIMEOUT
    join: str = "all"
    is_region: bool = False


def _normalise(spec: TransitionSpec) -> list[Transition]:
    if spec is None:
        return [Transition(None)]
    if isinstance(spec, str):
        return [Transition(spec)]
    if isinstance(spec, Transition):
        return [spec]
    return list(spec)


class Scope:
    """Adds states inside one composite (or the root, or a parallel region)."""

    def __init__(self, builder: ChartBuilder, decl: _Decl) -> None:
        self._b = builder
        self._decl = decl

    def _add(self, decl: _Decl) -> _Decl:
        self._decl.children.append(decl)
        self._b._all.append(decl)
        return decl

    def _new(
        self,
        name: str,
        kind: Kind,
        behaviour: State | None,
        on: Mapping[str, TransitionSpec] | None,
        timeout: float | None,
        timeout_event: str,
    ) -> _Decl:
        if self._decl.kind is Kind.PARALLEL:
            raise TypeError(f"{self._decl.name} is parallel: add states inside .region(...)")
        return self._add(
            _Decl(
                name,
                kind,
                behaviour if behaviour is not None else Passive(),
                self._decl,
                {ev: _normalise(t) for ev, t in (on or {}).items()},
                timeout=timeout,
                timeout_event=timeout_event,
            )
        )

    def state(
        self,
        name: str,
        behaviour: State | None = None,
        *,
        on: Mapping[str, TransitionSpec] | None = None,
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
    ) -> Scope:
        """A leaf state. `on` maps events to targets (or Transition objects)."""
        self._new(name, Kind.LEAF, behaviour, on, timeout, timeout_event)
        return self

    def final(self, name: str, behaviour: State | None = None) -> Scope:
        """A final state: reaching it completes the enclosing composite."""
        self._new(name, Kind.FINAL, behaviour, None, None, TIMEOUT)
        return self

    @contextmanager
    def composite(
        self,
        name: str,
        behaviour: State | None = None,
        *,
        on: Mapping[str, TransitionSpec] | None = None,
        initial: str | None = None,
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
    ) -> Iterator[Scope]:
        """A composite (OR) state; its transitions apply to all of its children."""
        decl = self._new(name, Kind.COMPOSITE, behaviour, on, timeout, timeout_event)
        decl.initial = initial
        yield Scope(self._b, decl)

    @contextmanager
    def parallel(
        self,
        name: str,
        behaviour: State | None = None,
        *,
        on: Mapping[str, TransitionSpec] | None = None,
        join: str = "all",
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
    ) -> Iterator[ParallelScope]:
        """Orthogonal regions active together; `join` is when it raises `done`:
        "all" regions final, or "any" one region final (the others are then cancelled)."""
        decl = self._new(name, Kind.PARALLEL, behaviour, on, timeout, timeout_event)
        decl.join = join
        yield ParallelScope(self._b, decl)


class ParallelScope:
    def __init__(self, builder: ChartBuilder, decl: _Decl) -> None:
        self._b = builder
        self._decl = decl

    @contextmanager
    def region(self, name: str, *, initial: str | None = None) -> Iterator[Scope]:
        decl = _Decl(name, Kind.COMPOSITE, Passive(), self._decl, initial=initial, is_region=True)
        self._decl.children.append(decl)
        self._b._all.append(decl)
        yield Scope(self._b, decl)


class ChartBuilder(Scope):
    """The root of a chart. `events` lists events sent from outside (`machine.send`)."""

    def __init__(
        self,
        name: str,
        *,
        context: type | None = None,
        events: tuple[str, ...] = (),
        behaviour: State | None = None,
        on: Mapping[str, TransitionSpec] | None = None,
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
        initial: str | None = None,
    ) -> None:
        root = _Decl(
            name,
            Kind.COMPOSITE,
            behaviour if behaviour is not None else Passive(),
            None,
            {ev: _normalise(t) for ev, t in (on or {}).items()},
            initial=initial,
            timeout=timeout,
            timeout_event=timeout_event,
        )
        self._all: list[_Decl] = [root]
        super().__init__(self, root)
        self._context = context
        self._events = tuple(events)
        self._budgets: dict[str, int] = {}
        self._abort: str | None = None

    def budget(self, name: str, limit: int) -> ChartBuilder:
        """A retry budget: transitions that `consumes=name` may fire `limit` times."""
        self._budgets[name] = limit
        return self

    def abort(self, name: str, behaviour: State | None = None) -> ChartBuilder:
        """The safe-stop state: where a spent budget or a raising action ends up."""
        self.final(name, behaviour)
        self._abort = name
        return self

    def build(self) -> Chart:
        return _compile(self)


# --------------------------------------------------------------------------- compiled


class Node:
    """A compiled state. Immutable once the chart is built."""

    __slots__ = (
        "id", "name", "kind", "parent", "children", "initial", "depth", "path",
        "behaviour", "is_region", "join", "timeout", "timeout_event", "resolve",
        "default_entry", "descendant_ids", "view_cls", "has_entry", "has_tick",
        "has_halt", "has_exit", "is_final", "is_leaf", "tag_entry", "tag_tick", "tag_halt",
        "tag_exit",
    )  # fmt: skip

    id: int
    name: str
    kind: Kind
    parent: Node | None
    children: tuple[Node, ...]
    initial: Node | None
    depth: int
    path: str
    behaviour: State
    is_region: bool
    join: str
    timeout: float | None
    timeout_event: str
    resolve: dict[str, tuple[CompiledTransition, ...]]
    default_entry: tuple[Node, ...]
    descendant_ids: frozenset[int]
    view_cls: type[ContextView]
    has_entry: bool
    has_tick: bool
    has_halt: bool
    has_exit: bool
    is_final: bool
    is_leaf: bool
    # (state, hook) pairs the machine names in fault reasons, made once here.
    tag_entry: tuple[str, str]
    tag_tick: tuple[str, str]
    tag_halt: tuple[str, str]
    tag_exit: tuple[str, str]

    def __repr__(self) -> str:
        return f"<Node {self.path}>"


class CompiledTransition:
    __slots__ = (
        "source", "event", "target", "guard", "guard_view", "action", "action_view",
        "reason", "consumes", "resets", "domain", "entries", "label", "tag_guard",
        "tag_action",
    )  # fmt: skip

    source: Node
    event: str
    target: Node | None
    guard: Callable[[Any], bool] | None
    guard_view: type[ContextView] | None
    action: Callable[[Any], None] | None
    action_view: type[ContextView] | None
    reason: str
    consumes: str | None
    resets: tuple[str, ...]
    domain: Node | None
    entries: tuple[Node, ...]
    label: str
    tag_guard: tuple[str, str]
    tag_action: tuple[str, str]


class Chart:
    """A checked, compiled chart. Build it with ChartBuilder."""

    def __init__(
        self,
        nodes: tuple[Node, ...],
        schema: ContextSchema,
        external_events: tuple[str, ...],
        budgets: Mapping[str, int],
        abort: Node | None,
        transitions: tuple[CompiledTransition, ...],
    ) -> None:
        self.nodes = nodes
        self.root = nodes[0]
        self.by_name = {n.name: n for n in nodes}
        self.schema = schema
        self.external_events = external_events
        self.budgets = dict(budgets)
        self.abort_node = abort
        self.transitions = transitions

    @property
    def name(self) -> str:
        return self.root.name

    def state_names(self) -> list[str]:
        return [n.name for n in self.nodes]

    def to_mermaid(self, active: Any = ()) -> str:
        from pickfsm.engine.export import to_mermaid

        return to_mermaid(self, set(active))

    def to_dot(self, active: Any = ()) -> str:
        from pickfsm.engine.export import to_dot

        return to_dot(self, set(active))


def _compile(b: ChartBuilder) -> Chart:
    problems: list[str] = []
    decls = b._all
    names: dict[str, _Decl] = {}
    for d in decls:
        if d.name in names:
            problems.append(
                f"state {d.name!r}: name used twice (under {_parent_name(names[d.name])!r} "
                f"and {_parent_name(d)!r}); state names must be unique"
            )
        else:
            names[d.name] = d
        if "." in d.name or not d.name:
            problems.append(f"state {d.name!r}: names must be non-empty and contain no '.'")
    if problems:
        raise ChartError(problems)

    try:
        schema = ContextSchema(b._context)
    except TypeError as exc:
        raise ChartError([f"context: {exc}"]) from exc

    # -- nodes, in pre-order (ids give document order)
    nodes: list[Node] = []

    def make(d: _Decl, parent: Node | None) -> Node:
        n = Node()
        n.id = len(nodes)
        n.name = d.name
        n.kind = d.kind
        n.parent = parent
        n.depth = 0 if parent is None else parent.depth + 1
        n.path = d.name if parent is None else f"{parent.path}.{d.name}"
        n.behaviour = d.behaviour
        n.is_region = d.is_region
        n.join = d.join
        n.timeout = d.timeout
        n.timeout_event = d.timeout_event
        n.is_final = d.kind is Kind.FINAL
        n.is_leaf = d.kind in (Kind.LEAF, Kind.FINAL)
        n.tag_entry, n.tag_tick = (d.name, "on_entry"), (d.name, "on_tick")
        n.tag_halt, n.tag_exit = (d.name, "on_halt"), (d.name, "on_exit")
        n.has_entry = overrides(d.behaviour, "on_entry")
        n.has_tick = overrides(d.behaviour, "on_tick")
        n.has_halt = overrides(d.behaviour, "on_halt")
        n.has_exit = overrides(d.behaviour, "on_exit")
        nodes.append(n)
        n.children = tuple(make(c, n) for c in d.children)
        n.initial = None
        if d.kind is Kind.COMPOSITE:
            if not n.children:
                problems.append(f"state {d.name!r}: composite with no children")
            elif d.initial is None:
                n.initial = n.children[0]
            else:
                match = [c for c in n.children if c.name == d.initial]
                if match:
                    n.initial = match[0]
                else:
                    problems.append(
                        f"state {d.name!r}: initial {d.initial!r} is not one of its children "
                        f"({', '.join(c.name for c in n.children)})"
                    )
        if d.kind is Kind.PARALLEL and not n.children:
            problems.append(f"state {d.name!r}: parallel state with no regions")
        if d.kind is Kind.PARALLEL and d.join not in ("all", "any"):
            problems.append(f"state {d.name!r}: join must be 'all' or 'any', not {d.join!r}")
        if d.timeout is not None and not d.timeout > 0:
            problems.append(f"state {d.name!r}: timeout must be > 0 s, got {d.timeout}")
        return n

    make(decls[0], None)
    by_name = {n.name: n for n in nodes}
    decl_of = {d.name: d for d in decls}
    for n in reversed(nodes):
        ids = {n.id}
        for c in n.children:
            ids |= c.descendant_ids
        n.descendant_ids = frozenset(ids)
    for n in nodes:
        n.default_entry = tuple(_default_entry(n))

    abort = by_name.get(b._abort) if b._abort else None

    # -- transitions
    compiled: list[CompiledTransition] = []
    declared: dict[int, dict[str, tuple[CompiledTransition, ...]]] = {}
    for n in nodes:
        d = decl_of[n.name]
        own: dict[str, tuple[CompiledTransition, ...]] = {}
        if n.is_final and d.on:
            problems.append(f"state {n.name!r}: a final state cannot have transitions")
        for event, alternatives in d.on.items():
            ts = []
            for spec in alternatives:
                t = _compile_transition(n, event, spec, by_name, schema, b._budgets, problems)
                if t is not None:
                    ts.append(t)
                    compiled.append(t)
            own[event] = tuple(ts)
        declared[n.id] = own
    for n in nodes:
        merged = dict(n.parent.resolve) if n.parent is not None else {}
        for event, ts in declared[n.id].items():
            merged[event] = ts + merged.get(event, ())
        n.resolve = merged

    # -- keys of every state behaviour
    for n in nodes:
        beh = n.behaviour
        _check_keys(f"state {n.name!r}", beh.reads, beh.writes, schema, problems)
        reads = {k: v for k, v in beh.reads.items() if k in schema.keys}
        writes = {k: v for k, v in beh.writes.items() if k in schema.keys}
        n.view_cls = make_view_class(n.name, schema, reads, writes)

    _check_events(nodes, declared, b._events, problems)
    _check_reachable(nodes, compiled, abort, problems)
    if problems:
        raise ChartError(problems)
    return Chart(tuple(nodes), schema, b._events, b._budgets, abort, tuple(compiled))


def _parent_name(d: _Decl) -> str:
    return d.parent.name if d.parent is not None else "<root>"


def _default_entry(n: Node) -> Iterator[Node]:
    """States entered below `n` when `n` is entered by default, outermost first."""
    if n.kind is Kind.COMPOSITE and n.initial is not None:
        yield n.initial
        yield from _default_entry(n.initial)
    elif n.kind is Kind.PARALLEL:
        for region in n.children:
            yield region
            yield from _default_entry(region)


def _proper_ancestors(n: Node) -> list[Node]:
    out = []
    p = n.parent
    while p is not None:
        out.append(p)
        p = p.parent
    return out


def _entries(domain: Node, target: Node) -> list[Node]:
    """States entered by a transition into `target` whose domain is `domain`."""
    path: list[Node] = []
    p: Node | None = target
    while p is not None and p is not domain:
        path.append(p)
        p = p.parent
    path.reverse()
    out: list[Node] = []

    def enter(node: Node, rest: list[Node]) -> None:
        out.append(node)
        if not rest:
            out.extend(node.default_entry)
            return
        nxt = rest[0]
        if node.kind is Kind.PARALLEL:
            for region in node.children:
                if region is nxt:
                    enter(region, rest[1:])
                else:
                    out.append(region)
                    out.extend(region.default_entry)
        else:
            enter(nxt, rest[1:])

    enter(path[0], path[1:])
    return out


def _domain(source: Node, target: Node) -> Node:
    """The innermost non-parallel state properly containing both ends (UML's LCA)."""
    if source.parent is None:
        return source  # a transition of the root: the root itself is never left
    target_ancestors = {a.id for a in _proper_ancestors(target)}
    for a in _proper_ancestors(source):
        if a.id in target_ancestors and a.kind is not Kind.PARALLEL:
            return a
    raise AssertionError("root contains every state")


def _compile_transition(
    source: Node,
    event: str,
    spec: Transition,
    by_name: dict[str, Node],
    schema: ContextSchema,
    budgets: Mapping[str, int],
    problems: list[str],
) -> CompiledTransition | None:
    where = f"state {source.name!r}: event {event!r}"
    target = None
    if spec.target is not None:
        target = by_name.get(spec.target)
        if target is None:
            close = difflib.get_close_matches(spec.target, by_name, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            problems.append(f"{where} -> {spec.target!r}: no such state{hint}")
            return None
        if target.parent is None:
            problems.append(f"{where} -> {spec.target!r}: the root cannot be a target")
            return None
    t = CompiledTransition()
    t.source = source
    t.event = event
    t.target = target
    t.reason = spec.reason
    t.consumes = spec.consumes
    t.resets = tuple(spec.resets)
    for b in (*t.resets, *([t.consumes] if t.consumes else [])):
        if b not in budgets:
            problems.append(f"{where}: retry budget {b!r} is not declared (ChartBuilder.budget)")
    t.label = f"{source.name} --{event}--> {spec.target or '(internal)'}"
    t.tag_guard = (source.name, f"guard of {event!r}")
    t.tag_action = (source.name, f"action of {event!r}")
    t.guard, t.guard_view = None, None
    if spec.guard is not None:
        g = spec.guard if isinstance(spec.guard, Guard) else Guard(spec.guard, _all_keys(schema))
        _check_keys(f"{t.label} guard {g.label()!r}", g.reads, NO_KEYS, schema, problems)
        t.guard = g.fn
        t.guard_view = make_view_class(
            f"{source.name}[{event}].guard",
            schema,
            {k: v for k, v in g.reads.items() if k in schema.keys},
            {},
        )
    t.action, t.action_view = None, None
    if spec.action is not None:
        a = spec.action if isinstance(spec.action, Action) else Action(spec.action)
        _check_keys(f"{t.label} action {a.label()!r}", a.reads, a.writes, schema, problems)
        t.action = a.fn
        t.action_view = make_view_class(
            f"{source.name}[{event}].action",
            schema,
            {k: v for k, v in a.reads.items() if k in schema.keys},
            {k: v for k, v in a.writes.items() if k in schema.keys},
        )
    if target is None:
        t.domain, t.entries = None, ()
    else:
        t.domain = _domain(source, target)
        t.entries = tuple(_entries(t.domain, target))
    return t


def _all_keys(schema: ContextSchema) -> KeySpec:
    return {k: None for k in schema.keys}


def _check_keys(
    who: str, reads: KeySpec, writes: KeySpec, schema: ContextSchema, problems: list[str]
) -> None:
    for mode, spec in (("reads", reads), ("writes", writes)):
        for key, declared in spec.items():
            info: KeyInfo | None = schema.keys.get(key)
            if info is None:
                close = difflib.get_close_matches(key, schema.keys, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(f"{who} {mode} undeclared key {key!r}{hint}")
                continue
            if declared is None:
                continue
            want = _runtime_types(declared)
            ok = (
                is_compatible(info.runtime_types, want)
                if mode == "reads"
                else is_compatible(want, info.runtime_types)
            )
            if not ok:
                problems.append(
                    f"{who} {mode} key {key!r} as {type_name(declared)}, "
                    f"but the context declares it as {type_name(info.annotation)}"
                )


def _raisable(n: Node) -> set[str]:
    """Events that `n` itself may raise."""
    ev = set(n.behaviour.outcomes)
    if n.timeout is not None:
        ev.add(n.timeout_event)
    if completes(n):
        ev.add(DONE)
    return ev


def _has_final(n: Node) -> bool:
    return any(c.is_final for c in n.children)


def completes(n: Node) -> bool:
    """Whether `n` can raise its completion event `done`.

    A composite completes when its final child is entered; a parallel state
    joins when all (join="all") or one (join="any") of its regions completes.
    Regions report to their parallel state, and the root ends the machine.
    """
    if n.parent is None or n.is_region:
        return False
    if n.kind is Kind.COMPOSITE:
        return _has_final(n)
    if n.kind is Kind.PARALLEL:
        finals = [_has_final(r) for r in n.children]
        return all(finals) if n.join == "all" else any(finals)
    return False


def _check_events(
    nodes: list[Node],
    declared: dict[int, dict[str, tuple[CompiledTransition, ...]]],
    external: tuple[str, ...],
    problems: list[str],
) -> None:
    raised_inside: dict[int, set[str]] = {}
    for n in reversed(nodes):
        ev = _raisable(n)
        for c in n.children:
            ev |= raised_inside[c.id]
        raised_inside[n.id] = ev
    for n in nodes:
        for event in sorted(_raisable(n)):
            if event not in n.resolve:
                problems.append(
                    f"state {n.name!r} raises {event!r} but neither it nor an enclosing "
                    f"state handles it"
                )
        for event in declared[n.id]:
            if event not in raised_inside[n.id] and event not in external:
                problems.append(
                    f"state {n.name!r}: transition on {event!r} can never fire: no state "
                    f"inside it raises {event!r} and it is not an external event"
                )


def _check_reachable(
    nodes: list[Node],
    transitions: list[CompiledTransition],
    abort: Node | None,
    problems: list[str],
) -> None:
    root = nodes[0]
    reached = {root.id, *(n.id for n in root.default_entry)}
    if abort is not None:
        reached.add(abort.id)
    by_source: dict[int, list[CompiledTransition]] = {}
    for t in transitions:
        by_source.setdefault(t.source.id, []).append(t)
    changed = True
    while changed:
        changed = False
        for n in nodes:
            if n.id not in reached:
                continue
            for t in by_source.get(n.id, ()):
                for e in t.entries:
                    if e.id not in reached:
                        reached.add(e.id)
                        changed = True
            # Children of a reached composite that are reached are handled by entries.
    for n in nodes:
        if n.id not in reached:
            problems.append(
                f"state {n.name!r} is unreachable: no transition from a reachable state "
                f"enters it and it is not an initial state"
            )
