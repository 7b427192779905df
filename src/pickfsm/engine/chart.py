"""Building a chart (compile.py checks and compiles it into a model.Chart).

b = ChartBuilder("Cell", context=CellContext)
b.state("Survey", Survey(camera), on={"surveyed": "Select"})
with b.composite("Grasp", on={"failed": "Relocate"}) as g:
    g.state("Close", Close(gripper), on={"contact": "Verify"})
    ...
b.final("Done")
chart = b.build()          # raises ChartError listing every problem
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from pickfsm.engine.model import (
    ALWAYS,
    DONE,
    MAX_DEPTH,
    MAX_STATES,
    TIMEOUT,
    Chart,
    ChartError,
    CompiledTransition,
    Decl,
    InitialSpec,
    Node,
    done_event,
)
from pickfsm.engine.state import Kind, Passive, State, Transition, TransitionSpec

__all__ = [
    "ALWAYS",
    "DONE",
    "MAX_DEPTH",
    "MAX_STATES",
    "TIMEOUT",
    "Chart",
    "ChartBuilder",
    "ChartError",
    "CompiledTransition",
    "Kind",
    "Node",
    "ParallelScope",
    "Scope",
    "done_event",
]


class Scope:
    """Adds states inside one composite (or the root, or a parallel region)."""

    def __init__(self, builder: ChartBuilder, decl: Decl) -> None:
        self._b = builder
        self._decl = decl

    def _add(self, decl: Decl) -> Decl:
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
    ) -> Decl:
        if self._decl.kind is Kind.PARALLEL:
            raise TypeError(f"{self._decl.name} is parallel: add states inside .region(...)")
        return self._add(
            Decl(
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
    def __init__(self, builder: ChartBuilder, decl: Decl) -> None:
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
        decl = Decl(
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
        root = Decl(
            name,
            Kind.COMPOSITE,
            behaviour if behaviour is not None else Passive(),
            None,
            dict(on or {}),
            initial=initial,
            timeout=timeout,
            timeout_event=timeout_event,
        )
        self._all: list[Decl] = [root]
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
