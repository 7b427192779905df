"""What a chart is made of: state behaviours, events, transitions, guards, actions.

A state's whole contract is declared up front (as in SMACH): the events it may
raise (`outcomes`), the context keys it reads and writes, and optionally a
timeout. The chart builder checks these declarations against the chart and the
context schema, so a typo fails when the chart is built.

The behaviour follows BehaviorTree.CPP's StatefulActionNode: `on_entry` starts
the work, `on_tick` runs it, `on_halt` is called when the state is left because
something *outside* it fired (a monitor, a composite's transition, an abort),
and `on_exit` always runs last. A motion state starts the arm in `on_entry`
and stops it in `on_halt`.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pickfsm.engine.context import ContextView


class Kind(enum.Enum):
    """What a declared state is."""

    LEAF = "leaf"
    COMPOSITE = "composite"
    PARALLEL = "parallel"
    FINAL = "final"
    HISTORY = "history"


# A key declaration: name -> expected type, or None for "whatever the schema says".
KeySpec = Mapping[str, Any]


def keys(*names: str, **typed: Any) -> KeySpec:
    """Declare context keys: `keys("plan", target=Candidate)`.

    Untyped names take the schema's type; typed ones are checked against it
    when the chart is built. The result is read-only, so a class attribute
    holding it is not shared mutable state.
    """
    spec: dict[str, Any] = {n: None for n in names}
    spec.update(typed)
    return MappingProxyType(spec)


NO_KEYS: KeySpec = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class Event:
    """An event with an optional human-readable reason (it goes into the trace)."""

    name: str
    reason: str = ""


EventLike = str | Event | None


class State:
    """Base class of a state's behaviour. Override only what you need.

    `on_entry` and `on_tick` may return one of the state's declared `outcomes`
    (a name or an `Event`) to raise it: it is offered to this state first and
    bubbles outward through its ancestors; an undeclared one is a fault.
    `on_halt` and `on_exit` return nothing. `ctx` is this state's view of the
    context: the keys the state declared, `ctx.now` (the machine's clock),
    `ctx.elapsed` (time since this state was entered) and `ctx.local` (an
    instance of `scratch`).
    """

    outcomes: tuple[str, ...] = ()
    reads: KeySpec = NO_KEYS
    writes: KeySpec = NO_KEYS
    # A dataclass for this state's run-time data (`ctx.local`): a fresh one at
    # every entry, owned by the machine and kept in its snapshots, so two
    # machines on one chart never share it.
    scratch: type | None = None

    def on_entry(self, ctx: ContextView) -> EventLike:
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        return None

    def on_halt(self, ctx: ContextView) -> None:
        return None

    def on_exit(self, ctx: ContextView) -> None:
        return None

    def describe(self) -> str:
        """One line for graph exports and logs."""
        return type(self).__name__


class Passive(State):
    """A state with no behaviour (a plain node of the chart, or a final state)."""


def overrides(obj: object, method: str) -> bool:
    """True when `obj`'s class overrides `State.method` (the engine skips no-op hooks)."""
    return getattr(type(obj), method, None) is not getattr(State, method)


@dataclass(frozen=True, slots=True)
class Guard:
    """A pure predicate over the context, with the keys it reads declared."""

    fn: Callable[[Any], bool]
    reads: KeySpec = field(default_factory=lambda: NO_KEYS)
    name: str = ""

    def label(self) -> str:
        return self.name or getattr(self.fn, "__name__", "guard")


@dataclass(frozen=True, slots=True)
class Action:
    """A transition action, with the keys it reads and writes declared."""

    fn: Callable[[Any], None]
    reads: KeySpec = field(default_factory=lambda: NO_KEYS)
    writes: KeySpec = field(default_factory=lambda: NO_KEYS)
    name: str = ""

    def label(self) -> str:
        return self.name or getattr(self.fn, "__name__", "action")


def guard(*names: str, **typed: Any) -> Callable[[Callable[[Any], bool]], Guard]:
    """Decorator: `@guard("retries")` declares the keys a guard reads."""

    def wrap(fn: Callable[[Any], bool]) -> Guard:
        return Guard(fn, keys(*names, **typed), fn.__name__)

    return wrap


def action(reads: Iterable[str] = (), writes: Iterable[str] = ()) -> Callable[[Callable[[Any], None]], Action]:
    """Decorator: `@action(writes=["grasp_force_n"])` declares an action's keys."""

    def wrap(fn: Callable[[Any], None]) -> Action:
        return Action(fn, keys(*reads), keys(*writes), fn.__name__)

    return wrap


@dataclass(frozen=True)
class Transition:
    """What an event does in a state: go to `target`, exiting and entering states.

    `target` is a state name, or a tuple of names in different regions of one
    parallel state (all entered together). A transition leaves its source
    (UML/SCXML "external"); with `local=True` and targets inside a composite
    source, the source itself is not exited (SCXML `type="internal"`). A
    transition that stays where it is, running only its action, is
    `Transition.internal(...)`.

    `consumes` names a retry budget: each firing spends one unit, and when the
    budget is spent the machine goes to the chart's abort state instead.
    `resets` puts the named budgets back to zero (e.g. after an object is placed).
    Alternatives for one event are tried in order; the first whose guard holds fires.
    """

    target: str | tuple[str, ...] | None
    guard: Guard | Callable[[Any], bool] | None = None
    action: Action | Callable[[Any], None] | None = None
    reason: str = ""
    consumes: str | None = None
    resets: tuple[str, ...] = field(default=())
    local: bool = False
    stays: bool = False  # set by Transition.internal(): no exit, no entry

    @classmethod
    def internal(
        cls,
        *,
        guard: Guard | Callable[[Any], bool] | None = None,
        action: Action | Callable[[Any], None] | None = None,
        reason: str = "",
        consumes: str | None = None,
        resets: tuple[str, ...] = (),
    ) -> Transition:
        """An internal transition: its action runs, no state is exited or entered."""
        return cls(None, guard, action, reason, consumes, tuple(resets), stays=True)


TransitionSpec = str | Transition | list[Transition] | tuple[Transition, ...]
