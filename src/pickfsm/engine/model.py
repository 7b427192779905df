"""What a compiled chart is: its nodes, transitions and the Chart itself, and the declarations
a ChartBuilder (chart.py) collects for compile.py to check and compile.

Everything the machine needs on its hot path is computed when a chart is built, once:
for each state and event its candidate transitions in order, for each
transition its domain (the state whose inside is exited) and the exact list of
states to enter (unless it enters a history state). A compiled chart is immutable and holds no
run-time data, so any number of machines can run one chart.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pickfsm.engine.context import ContextSchema, ContextView
from pickfsm.engine.state import Kind, State, Transition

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


InitialSpec = str | tuple[str, ...] | Transition | None


@dataclass
class Decl:
    """One state as a ChartBuilder declared it, before compile.py checks it."""

    name: str
    kind: Kind
    behaviour: State
    parent: Decl | None
    on: dict[str, Any] = field(default_factory=dict)
    children: list[Decl] = field(default_factory=list)
    initial: InitialSpec = None
    timeout: float | None = None
    timeout_event: str = TIMEOUT
    join: str = "all"
    is_region: bool = False
    deep: bool = False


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
