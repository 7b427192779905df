"""Building a chart, and what a compiled chart is (compile.py checks and compiles it).

    b = ChartBuilder("Cell", context=CellContext)
    b.state("Survey", Survey(camera), on={"surveyed": "Select"})
    with b.composite("Grasp", on={"failed": "Relocate"}) as g:
        g.state("Close", Close(gripper), on={"contact": "Verify"})
        ...
    b.final("Done")
    chart = b.build()          # raises ChartError listing every problem

Everything the machine needs on its hot path is computed when it is built, once:
for each state and event its candidate transitions in order, for each
transition its domain (the state whose inside is exited) and the exact list of
states to enter (unless it enters a history state). A compiled chart is immutable and holds no
run-time data, so any number of machines can run one chart.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from pickfsm.engine.context import ContextSchema, ContextView
from pickfsm.engine.state import Passive, State, Transition, TransitionSpec

DONE = "done"  # in a state's own `on`: its completion event, `done.<State>`
TIMEOUT = "timeout"
ALWAYS = ""  # the event of an eventless transition (taken whenever its guard holds)
MAX_DEPTH = 1000
MAX_STATES = 200_000


def done_event(state: str) -> str:
    """The completion event of a composite, region or parallel state."""
    return f"{DONE}.{state}"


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
    HISTORY = "history"


InitialSpec = str | tuple[str, ...] | Transition | None


@dataclass
class _Decl:
    name: str
    kind: Kind
    behaviour: State
    parent: _Decl | None
    on: dict[str, Any] = field(default_factory=dict)
    children: list[_Decl] = field(default_factory=list)
    initial: InitialSpec = None
    timeout: float | None = None
    timeout_event: str = TIMEOUT
    join: str = "all"
    is_region: bool = False
    deep: bool = False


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
                dict(on or {}),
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

    def history(
        self, name: str, *, deep: bool = False, default: str | tuple[str, ...] | Transition | None = None
    ) -> Scope:
        """A history pseudo-state of this composite: a transition to it re-enters
        the children that were active when the composite was last left (shallow),
        or every state inside it that was (deep). Before that, it goes to
        `default` (a target, or a Transition with an action), else to the
        composite's initial state."""
        decl = self._new(name, Kind.HISTORY, None, None, None, TIMEOUT)
        decl.deep = deep
        decl.initial = default
        return self

    @contextmanager
    def composite(
        self,
        name: str,
        behaviour: State | None = None,
        *,
        on: Mapping[str, TransitionSpec] | None = None,
        initial: InitialSpec = None,
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
    ) -> Iterator[Scope]:
        """A composite (OR) state; its transitions apply to all of its children.

        `initial` is a child, a state deeper inside (a deep initial state), a
        tuple of states in different regions of a parallel state inside, or a
        Transition whose action runs after this state's entry; by default the
        first child."""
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
        """Orthogonal regions active together; `join` is when it raises `done.<name>`:
        "all" regions final, or "any" one region final (the others are then cancelled)."""
        decl = self._new(name, Kind.PARALLEL, behaviour, on, timeout, timeout_event)
        decl.join = join
        yield ParallelScope(self._b, decl)


class ParallelScope:
    def __init__(self, builder: ChartBuilder, decl: _Decl) -> None:
        self._b = builder
        self._decl = decl

    @contextmanager
    def region(
        self,
        name: str,
        behaviour: State | None = None,
        *,
        on: Mapping[str, TransitionSpec] | None = None,
        initial: InitialSpec = None,
        timeout: float | None = None,
        timeout_event: str = TIMEOUT,
    ) -> Iterator[Scope]:
        """One region: a composite that is always active while its parallel state is.
        It may have a behaviour and transitions; its final child raises `done.<name>`."""
        decl = _Decl(
            name,
            Kind.COMPOSITE,
            behaviour if behaviour is not None else Passive(),
            self._decl,
            dict(on or {}),
            initial=initial,
            is_region=True,
            timeout=timeout,
            timeout_event=timeout_event,
        )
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
        initial: InitialSpec = None,
    ) -> None:
        root = _Decl(
            name,
            Kind.COMPOSITE,
            behaviour if behaviour is not None else Passive(),
            None,
            dict(on or {}),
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
        """The safe-stop state: where a spent budget or any fault ends up."""
        self.final(name, behaviour)
        self._abort = name
        return self

    def build(self) -> Chart:
        from pickfsm.engine.compile import compile_chart

        return compile_chart(self)


# --------------------------------------------------------------------------- compiled


class Node:
    """A compiled state (or history pseudo-state). Immutable once the chart is built.

    Ids are in document order (pre-order), so a node's descendants are exactly
    the ids in (id, last]: ancestry is two comparisons, with no per-node sets.
    """

    __slots__ = (
        "id",
        "last",
        "name",
        "kind",
        "parent",
        "children",
        "histories",
        "initial_targets",
        "initial_action",
        "depth",
        "behaviour",
        "is_region",
        "join",
        "timeout",
        "timeout_event",
        "own",
        "eventless",
        "view_cls",
        "has_entry",
        "has_tick",
        "has_halt",
        "has_exit",
        "is_final",
        "is_leaf",
        "is_history",
        "deep",
        "history_default",
        "outcomes",
        "scratch_cls",
        "done",
        "tag_entry",
        "tag_tick",
        "tag_halt",
        "tag_exit",
        "tag_initial",
        "has_extras",
    )

    id: int
    last: int
    name: str
    kind: Kind
    parent: Node | None
    children: tuple[Node, ...]  # states; history pseudo-states are in `histories`
    histories: tuple[Node, ...]
    initial_targets: tuple[Node, ...]
    initial_action: CompiledTransition | None  # the action of an `initial=Transition(...)`
    depth: int
    behaviour: State
    is_region: bool
    join: str
    timeout: float | None
    timeout_event: str
    own: dict[str, tuple[CompiledTransition, ...]]  # declared here, in order of preference
    eventless: tuple[CompiledTransition, ...]
    view_cls: type[ContextView]
    has_entry: bool
    has_tick: bool
    has_halt: bool
    has_exit: bool
    is_final: bool
    is_leaf: bool
    is_history: bool
    deep: bool
    history_default: CompiledTransition | None
    outcomes: frozenset[str]
    scratch_cls: type | None
    done: str
    # (state, hook) pairs the machine names in fault reasons, made once here.
    tag_entry: tuple[str, str]
    tag_tick: tuple[str, str]
    tag_halt: tuple[str, str]
    tag_exit: tuple[str, str]
    tag_initial: tuple[str, str]
    has_extras: bool  # a timeout, scratch data, an initial action or final: the slower entry path

    def contains(self, other: Node) -> bool:
        """`other` is this node or inside it."""
        return self.id <= other.id <= self.last

    @property
    def path(self) -> str:
        names = []
        n: Node | None = self
        while n is not None:
            names.append(n.name)
            n = n.parent
        return ".".join(reversed(names))

    def __repr__(self) -> str:
        return f"<Node {self.name}>"


class CompiledTransition:
    __slots__ = (
        "source",
        "event",
        "targets",
        "target",
        "guard",
        "guard_view",
        "action",
        "action_view",
        "reason",
        "consumes",
        "resets",
        "domain",
        "entries",
        "default_entered",
        "history_actions",
        "dynamic",
        "label",
        "tag_guard",
        "tag_action",
        "stays",
        "index",
        "target_label",
    )

    source: Node
    event: str
    targets: tuple[Node, ...]
    target: Node | None  # the first target (None: an internal transition)
    guard: Callable[[Any], bool] | None
    guard_view: type[ContextView] | None
    action: Callable[[Any], None] | None
    action_view: type[ContextView] | None
    reason: str
    consumes: str | None
    resets: tuple[str, ...]
    domain: Node | None  # the state whose inside is exited (None: nothing is)
    entries: tuple[Node, ...]  # when not `dynamic`: every state entered, in entry order
    default_entered: frozenset[int]
    history_actions: tuple[CompiledTransition, ...]
    dynamic: bool  # it enters a history state: the entries are worked out when it fires
    label: str
    tag_guard: tuple[str, str]
    tag_action: tuple[str, str]
    stays: bool
    index: int  # its slot in the machine's per-transition views
    target_label: str  # the targets' names for the trace ("" for an internal transition)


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
        initial_entry: tuple[tuple[Node, ...], frozenset[int]],
    ) -> None:
        self.nodes = nodes
        # What start() enters (root first), and the composites it enters by default.
        self.initial_entry, self.initial_defaults = initial_entry
        self.root = nodes[0]
        self.by_name = {n.name: n for n in nodes}
        self.schema = schema
        self.external_events = external_events
        self.budgets = dict(budgets)
        self.abort_node = abort
        self.transitions = transitions
        # Initial and history-default transitions have actions (and views) too.
        self.initial_transitions = tuple(
            t for n in nodes for t in (n.initial_action, n.history_default) if t is not None
        )
        for i, t in enumerate((*transitions, *self.initial_transitions)):
            t.index = i
        self.handled_events = frozenset(t.event for t in transitions)
        self.sendable_events = self.handled_events | frozenset(external_events)
        self.has_eventless = any(n.eventless for n in nodes)

    @property
    def name(self) -> str:
        return self.root.name

    def state_names(self) -> list[str]:
        return [n.name for n in self.nodes if not n.is_history]

    def to_mermaid(self, active: Any = ()) -> str:
        from pickfsm.engine.export import to_mermaid

        return to_mermaid(self, set(active))

    def to_dot(self, active: Any = ()) -> str:
        from pickfsm.engine.export import to_dot

        return to_dot(self, set(active))
