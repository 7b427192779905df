"""Checking a ChartBuilder's declarations and compiling them into a Chart.

Every problem found is one readable line of the ChartError; the checks run in
time about linear in the chart's size (ids in document order make ancestry two
comparisons; nothing here recurses, so depth is bounded only by MAX_DEPTH).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from pickfsm.engine.context import (
    ContextSchema,
    ContextView,
    KeyInfo,
    _runtime_types,
    is_compatible,
    make_view_class,
    type_name,
)
from pickfsm.engine.model import (
    ALWAYS,
    DONE,
    MAX_DEPTH,
    MAX_STATES,
    Chart,
    ChartError,
    CompiledTransition,
    Decl,
    Node,
    done_event,
)
from pickfsm.engine.state import NO_KEYS, Action, Guard, KeySpec, Kind, Transition, overrides

if TYPE_CHECKING:
    from pickfsm.engine.chart import ChartBuilder


def compile_chart(b: ChartBuilder) -> Chart:
    decls = b._all
    if len(decls) > MAX_STATES:
        raise ChartError([f"chart has {len(decls)} states; at most {MAX_STATES} are supported"])
    problems = _check_names(decls)
    if problems:
        raise ChartError(problems)
    try:
        schema = ContextSchema(b._context)
    except TypeError as exc:
        raise ChartError([f"context: {exc}"]) from exc
    nodes, decl_of = _make_nodes(decls[0], problems)
    if len(nodes) < len(decls):  # too deep: nothing more can be checked
        raise ChartError(problems)
    by_name = {n.name: n for n in nodes}
    views = _ViewClasses(schema)
    before = len(problems)
    for n in nodes:
        _resolve_initial(n, decl_of[n.id], by_name, schema, views, problems)
    initials_ok = len(problems) == before
    es = EntrySet()
    es.add([nodes[0]], None)
    initial_entry = (tuple(es.ordered()), frozenset(es.default_entered))
    abort = by_name.get(b._abort) if b._abort else None
    compiled: list[CompiledTransition] = []
    for n in nodes:
        _compile_node_transitions(n, decl_of[n.id], by_name, schema, views, b._budgets, compiled, problems)
    for n in nodes:
        beh = n.behaviour
        _check_keys(f"state {n.name!r}", beh.reads, beh.writes, schema, problems)
        n.view_cls = views.get(beh.reads, beh.writes)
        _check_scratch(n, problems)
    _check_events(nodes, b._events, problems)
    if initials_ok:  # else every state below a bad initial would be listed as well
        _check_reachable(nodes, initial_entry[0], compiled, abort, problems)
    if problems:
        raise ChartError(problems)
    return Chart(tuple(nodes), schema, b._events, b._budgets, abort, tuple(compiled), initial_entry)


def _check_names(decls: list[Decl]) -> list[str]:
    problems: list[str] = []
    names: dict[str, Decl] = {}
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
    return problems


def _parent_name(d: Decl) -> str:
    return d.parent.name if d.parent is not None else "<root>"


# --------------------------------------------------------------------------- nodes


def _make_nodes(root: Decl, problems: list[str]) -> tuple[list[Node], dict[int, Decl]]:
    """Nodes in pre-order (ids give document order), built without recursion."""
    nodes: list[Node] = []
    decl_of: dict[int, Decl] = {}
    stack: list[tuple[Decl, Node | None]] = [(root, None)]
    while stack:
        d, parent = stack.pop()
        n = _new_node(d, parent, len(nodes))
        if n.depth > MAX_DEPTH:
            problems.append(f"state {d.name!r}: nested {n.depth} levels deep; at most {MAX_DEPTH} are supported")
            return nodes, decl_of
        nodes.append(n)
        decl_of[n.id] = d
        stack.extend((c, n) for c in reversed(d.children))
    for n in nodes:
        n.has_extras = bool(n.timeout is not None or n.scratch_cls is not None or n.is_final)
    for n in reversed(nodes):  # children before parents: `last` and child lists
        kids = [nodes[i] for i in _child_ids(n, nodes)]
        n.children = tuple(c for c in kids if not c.is_history)
        n.histories = tuple(c for c in kids if c.is_history)
        n.last = max((c.last for c in kids), default=n.id)
        _check_node(n, decl_of[n.id], problems)
    return nodes, decl_of


def _child_ids(n: Node, nodes: list[Node]) -> Iterable[int]:
    i = n.id + 1
    while i < len(nodes) and nodes[i].parent is n:
        yield i
        i = nodes[i].last + 1


def _new_node(d: Decl, parent: Node | None, nid: int) -> Node:
    n = Node()
    n.id, n.last = nid, nid
    n.name, n.kind, n.parent, n.behaviour = d.name, d.kind, parent, d.behaviour
    n.depth = 0 if parent is None else parent.depth + 1
    n.is_region, n.join, n.deep = d.is_region, d.join, d.deep
    n.timeout, n.timeout_event = d.timeout, d.timeout_event
    n.is_final = d.kind is Kind.FINAL
    n.is_history = d.kind is Kind.HISTORY
    n.is_leaf = d.kind in (Kind.LEAF, Kind.FINAL)
    n.done = done_event(d.name)
    n.tag_entry, n.tag_tick = (d.name, "on_entry"), (d.name, "on_tick")
    n.tag_halt, n.tag_exit = (d.name, "on_halt"), (d.name, "on_exit")
    n.tag_initial = (d.name, "initial action")
    beh = d.behaviour
    n.has_entry, n.has_tick = overrides(beh, "on_entry"), overrides(beh, "on_tick")
    n.has_halt, n.has_exit = overrides(beh, "on_halt"), overrides(beh, "on_exit")
    n.outcomes = frozenset(beh.outcomes)
    n.scratch_cls = getattr(beh, "scratch", None)
    n.initial_targets, n.initial_action, n.history_default = (), None, None
    n.own, n.eventless = {}, ()
    n.children, n.histories = (), ()
    return n


def _check_node(n: Node, d: Decl, problems: list[str]) -> None:
    if n.kind is Kind.COMPOSITE and not n.children:
        problems.append(f"state {n.name!r}: composite with no children")
    if n.kind is Kind.PARALLEL:
        if not n.children:
            problems.append(f"state {n.name!r}: parallel state with no regions")
        if n.join not in ("all", "any"):
            problems.append(f"state {n.name!r}: join must be 'all' or 'any', not {n.join!r}")
    if n.is_history and n.parent is not None and n.parent.kind is not Kind.COMPOSITE:
        problems.append(f"state {n.name!r}: a history state belongs in a composite state")
    if d.timeout is not None and not d.timeout > 0:
        problems.append(f"state {n.name!r}: timeout must be > 0 s, got {d.timeout}")


def _lookup(name: str, by_name: Mapping[str, Node], where: str, problems: list[str]) -> Node | None:
    node = by_name.get(name) if isinstance(name, str) else None
    if node is None:
        close = difflib.get_close_matches(str(name), list(by_name), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        problems.append(f"{where} -> {name!r}: no such state{hint}")
    return node


def _targets_of(spec: Any) -> tuple[str, ...]:
    return (spec,) if isinstance(spec, str) else tuple(spec)


def _resolve_initial(
    n: Node,
    d: Decl,
    by_name: Mapping[str, Node],
    schema: ContextSchema,
    views: _ViewClasses,
    problems: list[str],
) -> None:
    """The initial targets of a composite, and the default of a history state."""
    if n.is_history and n.parent is not None:
        spec, where, owner = d.initial, f"history {n.name!r}: default", n.parent
        if spec is None:  # the composite's initial state (resolved before: it comes first)
            n.initial_targets = owner.initial_targets
            return
    elif n.kind is Kind.COMPOSITE and n.children:
        spec, where, owner = d.initial, f"state {n.name!r}: initial", n
        if spec is None:
            n.initial_targets = (n.children[0],)
            return
    else:
        return
    tr = spec if isinstance(spec, Transition) else Transition(spec)
    if tr.target is None:
        problems.append(f"{where}: needs a target state")
        return
    targets = _targets_inside(owner, _targets_of(tr.target), by_name, where, problems)
    n.initial_targets = tuple(targets)
    if tr.guard is not None:
        problems.append(f"{where}: an initial or default transition cannot have a guard")
    if tr.action is not None:
        n.has_extras = True
        ct = _bare_transition(n, "", targets, tr, schema, views, problems, where)
        if n.is_history:
            n.history_default = ct
        else:
            n.initial_action = ct


def _targets_inside(
    owner: Node, names: tuple[str, ...], by_name: Mapping[str, Node], where: str, problems: list[str]
) -> list[Node]:
    targets = []
    for name in names:
        t = _lookup(name, by_name, where, problems)
        if t is None:
            continue
        if t.is_history or not (owner.id < t.id <= owner.last):
            problems.append(f"{where} {name!r} is not a state inside {owner.name!r}")
            continue
        targets.append(t)
    _check_compatible(targets, where, problems)
    return targets


def _check_compatible(targets: list[Node], where: str, problems: list[str]) -> None:
    """Several targets must be in different regions of one parallel state."""
    for i, a in enumerate(targets):
        for b in targets[i + 1 :]:
            lca = _lca(a, b)
            if lca is None or lca.kind is not Kind.PARALLEL:
                problems.append(
                    f"{where}: {a.name!r} and {b.name!r} cannot be active together "
                    "(targets must lie in different regions of one parallel state)"
                )


def _lca(a: Node, b: Node) -> Node | None:
    p = a.parent
    while p is not None and not p.contains(b):
        p = p.parent
    if p is not None and (p is b or p is a):
        return None  # one contains the other
    return p


# --------------------------------------------------------------------------- entry sets


class EntrySet:
    """SCXML's computeEntrySet (addDescendantStatesToEnter / addAncestorStatesToEnter),
    without recursion. `history` gives a history state's stored states (or None)."""

    def __init__(self, history: Callable[[Node], tuple[Node, ...] | None] | None = None) -> None:
        self.states: dict[int, Node] = {}
        self.default_entered: set[int] = set()
        self.history_actions: list[CompiledTransition] = []
        self._history = history

    def add(self, targets: Iterable[Node], domain: Node | None) -> None:
        targets = tuple(targets)
        work: list[tuple[str, Node, Node | None]] = [("anc", t, domain) for t in reversed(targets)]
        work.extend(("desc", t, None) for t in reversed(targets))
        self._run(work)

    def ordered(self) -> list[Node]:
        return [self.states[i] for i in sorted(self.states)]

    def _has_inside(self, node: Node) -> bool:
        return any(node.id < i <= node.last for i in self.states)

    def _run(self, work: list[tuple[str, Node, Node | None]]) -> None:
        while work:
            op, s, anc = work.pop()
            later: list[tuple[str, Node, Node | None]] = []
            if op == "desc":
                later = self._descendants(s)
            elif op == "anc":
                later = self._ancestors(s, anc)
            elif op == "region" and not self._has_inside(s):
                later = [("desc", s, None)]
            work.extend(reversed(later))

    def _descendants(self, s: Node) -> list[tuple[str, Node, Node | None]]:
        if s.is_history:
            stored = self._history(s) if self._history is not None else None
            if stored is None:
                stored = s.initial_targets
                if s.history_default is not None:
                    self.history_actions.append(s.history_default)
            return [*(("desc", t, None) for t in stored), *(("anc", t, s.parent) for t in stored)]
        self.states[s.id] = s
        if s.kind is Kind.COMPOSITE:
            self.default_entered.add(s.id)
            ts = s.initial_targets
            return [*(("desc", t, None) for t in ts), *(("anc", t, s) for t in ts)]
        if s.kind is Kind.PARALLEL:
            return [("region", c, None) for c in s.children]
        return []

    def _ancestors(self, s: Node, ancestor: Node | None) -> list[tuple[str, Node, Node | None]]:
        chain = []
        p = s.parent
        while p is not None and p is not ancestor:
            chain.append(p)
            p = p.parent
        later: list[tuple[str, Node, Node | None]] = []
        for a in reversed(chain):
            self.states[a.id] = a
            if a.kind is Kind.PARALLEL:
                later.extend(("region", c, None) for c in a.children)
        return later


# --------------------------------------------------------------------------- transitions


def _normalise(spec: Any, where: str, problems: list[str]) -> list[Transition]:
    if spec is None:
        problems.append(
            f"{where}: None is not a transition; use Transition.internal(...) for one "
            "that stays in the state (no exit, no entry)"
        )
        return []
    if isinstance(spec, str | tuple) and not (isinstance(spec, tuple) and spec and isinstance(spec[0], Transition)):
        return [Transition(spec)]
    if isinstance(spec, Transition):
        return [spec]
    if isinstance(spec, list | tuple) and all(isinstance(t, Transition) for t in spec):
        return list(spec)
    problems.append(f"{where}: {spec!r} is not a target name, a Transition or a list of them")
    return []


def _compile_node_transitions(
    n: Node,
    d: Decl,
    by_name: Mapping[str, Node],
    schema: ContextSchema,
    views: _ViewClasses,
    budgets: Mapping[str, int],
    compiled: list[CompiledTransition],
    problems: list[str],
) -> None:
    if d.on and (n.is_final or n.is_history):
        problems.append(f"state {n.name!r}: a {n.kind.value} state cannot have transitions")
        return
    own: dict[str, tuple[CompiledTransition, ...]] = {}
    for key, spec in d.on.items():
        event = n.done if key == DONE else key
        where = f"state {n.name!r}: event {key!r}"
        ts = []
        for tr in _normalise(spec, where, problems):
            t = _compile_transition(n, event, key, tr, by_name, schema, views, budgets, problems)
            if t is not None:
                ts.append(t)
                compiled.append(t)
        own[event] = own.get(event, ()) + tuple(ts)
    n.eventless = own.pop(ALWAYS, ())
    n.own = own


def _compile_transition(
    source: Node,
    event: str,
    key: str,
    spec: Transition,
    by_name: Mapping[str, Node],
    schema: ContextSchema,
    views: _ViewClasses,
    budgets: Mapping[str, int],
    problems: list[str],
) -> CompiledTransition | None:
    where = f"state {source.name!r}: event {key!r}"
    if spec.target is None and not spec.stays:
        _normalise(None, where, problems)
        return None
    targets = []
    for name in _targets_of(spec.target) if spec.target is not None else ():
        node = _lookup(name, by_name, where, problems)
        if node is None:
            return None
        if node.parent is None:
            problems.append(f"{where} -> {name!r}: the root cannot be a target")
            return None
        targets.append(node)
    _check_compatible(targets, where, problems)
    names = ", ".join(x.name for x in targets)
    label = f"{source.name} --{key or '(always)'}--> {names or '(internal)'}"
    t = _bare_transition(source, event, targets, spec, schema, views, problems, label)
    t.consumes, t.resets, t.stays, t.label = spec.consumes, tuple(spec.resets), spec.stays, label
    for budget in (*t.resets, *([t.consumes] if t.consumes else [])):
        if budget not in budgets:
            problems.append(f"{where}: retry budget {budget!r} is not declared (ChartBuilder.budget)")
    t.tag_guard = (source.name, f"guard of {key!r}")
    t.tag_action = (source.name, f"action of {key!r}")
    if spec.guard is not None:
        g = spec.guard if isinstance(spec.guard, Guard) else Guard(spec.guard, _all_keys(schema))
        _check_keys(f"{t.label} guard {g.label()!r}", g.reads, NO_KEYS, schema, problems)
        t.guard, t.guard_view = g.fn, views.get(g.reads, NO_KEYS)
    elif key == ALWAYS:
        problems.append(f"{where}: an eventless transition needs a guard (it would fire at once, forever)")
    t.domain = _domain(source, targets, spec.local) if targets else None
    t.dynamic = any(x.is_history for x in targets)
    if targets and not t.dynamic:
        es = EntrySet()
        es.add(targets, t.domain)
        t.entries, t.default_entered = tuple(es.ordered()), frozenset(es.default_entered)
    return t


def _bare_transition(
    source: Node,
    event: str,
    targets: list[Node],
    spec: Transition,
    schema: ContextSchema,
    views: _ViewClasses,
    problems: list[str],
    who: str,
) -> CompiledTransition:
    t = CompiledTransition()
    t.source, t.event, t.targets = source, event, tuple(targets)
    t.target = targets[0] if targets else None
    t.reason, t.consumes, t.resets, t.stays = spec.reason, None, (), spec.stays
    t.guard = t.guard_view = t.action = t.action_view = None
    t.domain, t.entries, t.default_entered, t.history_actions = None, (), frozenset(), ()
    t.dynamic, t.label = False, f"{source.name} (initial)"
    t.target_label = ",".join(x.name for x in targets)
    t.tag_guard = t.tag_action = (source.name, "initial action")
    if spec.action is not None:
        a = spec.action if isinstance(spec.action, Action) else Action(spec.action)
        _check_keys(f"{who} action {a.label()!r}", a.reads, a.writes, schema, problems)
        t.action, t.action_view = a.fn, views.get(a.reads, a.writes)
    return t


def _domain(source: Node, targets: list[Node], local: bool) -> Node:
    """SCXML's transition domain: the source itself for a local transition of a
    composite into itself, else the innermost composite (never a parallel state)
    properly containing the source and every target. The root is never left."""
    if source.parent is None:
        return source
    inside = all(source.id < t.id <= source.last for t in targets)
    if local and source.kind is Kind.COMPOSITE and inside:
        return source
    p: Node | None = source.parent
    while p is not None:
        if p.kind is not Kind.PARALLEL and all(p.id < t.id <= p.last for t in targets):
            return p
        p = p.parent
    raise AssertionError("the root contains every state")


# --------------------------------------------------------------------------- keys


class _ViewClasses:
    """One view class per distinct (reads, writes) declaration: a 10,000-state
    chart of plain states makes one class, not 10,000."""

    def __init__(self, schema: ContextSchema) -> None:
        self.schema = schema
        self._cache: dict[tuple[Any, Any], type[ContextView]] = {}

    def get(self, reads: KeySpec, writes: KeySpec) -> type[ContextView]:
        keys = self.schema.keys
        r = {k: v for k, v in reads.items() if k in keys}
        w = {k: v for k, v in writes.items() if k in keys}
        sig = (tuple(r), tuple(w))
        cls = self._cache.get(sig)
        if cls is None:
            cls = self._cache[sig] = make_view_class(self.schema, r, w)
        return cls


def _all_keys(schema: ContextSchema) -> KeySpec:
    return {k: None for k in schema.keys}


def _check_keys(who: str, reads: KeySpec, writes: KeySpec, schema: ContextSchema, problems: list[str]) -> None:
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
            ok = is_compatible(info.runtime_types, want) if mode == "reads" else is_compatible(want, info.runtime_types)
            if not ok:
                problems.append(
                    f"{who} {mode} key {key!r} as {type_name(declared)}, "
                    f"but the context declares it as {type_name(info.annotation)}"
                )


def _check_scratch(n: Node, problems: list[str]) -> None:
    cls = n.scratch_cls
    if cls is None:
        return
    import dataclasses

    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        problems.append(f"state {n.name!r}: scratch must be a dataclass, not {cls!r}")
        return
    try:
        cls()
    except TypeError as exc:
        problems.append(f"state {n.name!r}: scratch {cls.__name__} needs a default for every field ({exc})")


# --------------------------------------------------------------------------- events


def raisable(n: Node) -> set[str]:
    """Events that `n` itself may raise (its outcomes, its timeout, its completion)."""
    ev = set(n.outcomes)
    if n.timeout is not None:
        ev.add(n.timeout_event)
    if completes(n):
        ev.add(n.done)
    return ev


def completes(n: Node) -> bool:
    """Whether `n` raises its completion event `done.<name>`: a composite or region
    with a final child; a parallel state whose regions all (join="all") or one
    (join="any") can complete. The root's final state ends the machine instead."""
    if n.parent is None:
        return False
    if n.kind is Kind.COMPOSITE:
        return any(c.is_final for c in n.children)
    if n.kind is Kind.PARALLEL:
        finals = [completes(r) for r in n.children]
        return all(finals) if n.join == "all" else any(finals)
    return False


def _handled_by_chain(n: Node, event: str) -> bool:
    p: Node | None = n
    while p is not None:
        if event in p.own:
            return True
        p = p.parent
    return False


def _check_events(nodes: list[Node], external: tuple[str, ...], problems: list[str]) -> None:
    raised_inside: dict[int, set[str]] = {}
    handled_anywhere = {e for n in nodes for e in n.own}
    for n in reversed(nodes):
        ev = raisable(n)
        for c in n.children:
            ev |= raised_inside[c.id]
        raised_inside[n.id] = ev
    everywhere = raised_inside[nodes[0].id] | set(external)
    for n in nodes:
        for event in sorted(raisable(n)):
            if event == n.done:
                # A region's completion may go unhandled (its parallel state joins);
                # any other composite would stay in its final state forever.
                if not n.is_region and event not in handled_anywhere:
                    problems.append(
                        f"state {n.name!r} raises {event!r} when it completes, but no state handles it "
                        f"(give {n.name!r} on={{{DONE!r}: ...}})"
                    )
            elif not _handled_by_chain(n, event):
                problems.append(f"state {n.name!r} raises {event!r} but neither it nor an enclosing state handles it")
        for event in n.own:
            if (
                event not in raised_inside[n.id]
                and event not in external
                and not (event.startswith(DONE + ".") and event in everywhere)
            ):
                problems.append(
                    f"state {n.name!r}: transition on {event!r} can never fire: no state "
                    f"inside it raises {event!r} and it is not an external event"
                )


def _check_reachable(
    nodes: list[Node],
    initial: tuple[Node, ...],
    transitions: list[CompiledTransition],
    abort: Node | None,
    problems: list[str],
) -> None:
    """Breadth-first over transitions: each state is visited once (linear in the chart)."""
    reached = {n.id for n in initial}
    if abort is not None:
        reached.add(abort.id)
    by_source: dict[int, list[CompiledTransition]] = {}
    for t in transitions:
        by_source.setdefault(t.source.id, []).append(t)
    frontier = list(reached)
    while frontier:
        nid = frontier.pop()
        for t in by_source.get(nid, ()):
            for e in _reach_of(t):
                if e.id not in reached:
                    reached.add(e.id)
                    frontier.append(e.id)
    for n in nodes:
        if n.id not in reached and not n.is_history:
            problems.append(
                f"state {n.name!r} is unreachable: no transition from a reachable state "
                f"enters it and it is not an initial state"
            )


def _reach_of(t: CompiledTransition) -> Iterable[Node]:
    if not t.dynamic:
        return t.entries
    # Through a history state: whatever it may restore lies inside its composite.
    es = EntrySet()  # with nothing stored, each history state enters its default
    es.add(t.targets, t.domain)
    return es.ordered()
