"""Helpers for our translations of the W3C SCXML 1.0 IRP tests (test_scxml_*.py).

An `Irp` holds one log and the machine, so that hooks and transition actions
can raise events the way SCXML's `<raise>` does: `machine.send()` called from
inside a hook goes to the internal queue and is processed after the current
microstep. `<send>` without a target (the external queue) is `machine.post()`.

The log gets ("entry" | "exit", state) from every `Script` state and
("raise" | "post", event) for every event raised or posted, so a test asserts
one exact sequence of what ran.

SCXML's `event="*"` has no counterpart in pickfsm (transitions are keyed by
event name): `otherwise(events, {...})` maps every other event of the test to
the failure state, which is what `*` does in a test that raises only those.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from pickfsm.engine import Action, Guard, Machine, ManualClock, State, Transition, keys

Step = str | Action | Callable[[Any], Any]

TRUE = Guard(lambda ctx: True, name="true")
NEVER = Guard(lambda ctx: False, name="never")
UNREACHED = "unreached"  # the event of `reach(...)`: declared, never sent


def go(target: str | tuple[str, ...], cond: Any = None, action: Any = None, local: bool = False) -> Transition:
    """An SCXML <transition target cond>. pickfsm's eventless transitions need a
    guard: an unconditional eventless one is `go(target, TRUE)`."""
    return Transition(target, guard=cond, action=action, local=local)


def eq(key: str, value: Any) -> Guard:
    """cond="key==value" over the context."""
    return Guard(lambda ctx: getattr(ctx, key) == value, keys(key), f"{key}=={value!r}")


def inc(key: str) -> Action:
    """<assign location="key" expr="key+1"/>: a transition action, or a Script step."""

    def bump(ctx: Any) -> None:
        setattr(ctx, key, getattr(ctx, key) + 1)

    return Action(bump, keys(key), keys(key), f"{key}+=1")


def setv(key: str, value: Any) -> Action:
    """<assign location="key" expr="value"/>."""
    return Action(lambda ctx: setattr(ctx, key, value), keys(), keys(key), f"{key}={value!r}")


def otherwise(events: Iterable[str], handled: Mapping[str, Any], default: str = "Fail") -> dict[str, Any]:
    """`handled`, plus every other event of `events` to `default` (SCXML's event="*")."""
    out: dict[str, Any] = {e: default for e in events if e not in handled}
    out.update(handled)
    return out


def reach(*names: str) -> dict[str, Any]:
    """Root transitions that never fire but make `names` reachable.

    pickfsm refuses a chart with a state no transition can enter; the IRP
    tests keep such decoy states to catch a wrong entry. Add UNREACHED to the
    chart's events."""
    return {UNREACHED: [Transition(n, guard=NEVER) for n in names]}


def chain(scope: Any, irp: Irp, ev: tuple[str, ...], takes: tuple[str, ...], names: list[str]) -> None:
    """States names[i] taking takes[i] to names[i+1] (the last to "Pass"), any other of `ev` to "Fail"."""
    for i, name in enumerate(names):
        nxt = names[i + 1] if i + 1 < len(names) else "Pass"
        scope.state(name, irp.state(name), on=otherwise(ev, {takes[i]: nxt}))


def finals(scope: Any, irp: Irp) -> None:
    """The IRP tests' <final id="pass"/> and <final id="fail"/>, logging their entry."""
    scope.final("Pass", irp.state("Pass"))
    scope.final("Fail", irp.state("Fail"))


class Script(State):
    """A state whose on_entry / on_exit log themselves, then run their steps in order:
    a string raises that event, an Action runs its function, a callable is called."""

    def __init__(self, irp: Irp, name: str, entry: Iterable[Step] = (), exit: Iterable[Step] = ()) -> None:
        self.irp = irp
        self.name = name
        self._entry = tuple(entry)
        self._exit = tuple(exit)
        written = [k for s in (*self._entry, *self._exit) if isinstance(s, Action) for k in (*s.reads, *s.writes)]
        self.writes = keys(*dict.fromkeys(written))

    def _run(self, hook: str, ctx: Any, steps: tuple[Step, ...]) -> None:
        self.irp.log.append((hook, self.name))
        for step in steps:
            if isinstance(step, str):
                self.irp.raise_event(step)
            elif isinstance(step, Action):
                step.fn(ctx)
            else:
                step(ctx)

    def on_entry(self, ctx: Any) -> None:
        self._run("entry", ctx, self._entry)

    def on_exit(self, ctx: Any) -> None:
        self._run("exit", ctx, self._exit)

    def describe(self) -> str:
        return f"Script({self.name})"


class Irp:
    """One translated test: its log, its clock and (once started) its machine."""

    def __init__(self) -> None:
        self.log: list[tuple[str, Any]] = []
        self.clock = ManualClock()
        self.machine: Machine | None = None

    def state(self, name: str, entry: Iterable[Step] = (), exit: Iterable[Step] = ()) -> Script:
        return Script(self, name, entry, exit)

    def raise_event(self, event: str) -> None:
        assert self.machine is not None, "raise before the machine exists"
        self.log.append(("raise", event))
        self.machine.send(event)

    def raises(self, *events: str) -> Callable[[Any], None]:
        """Transition content <raise event=.../>... (a transition or initial action)."""

        def act(ctx: Any) -> None:
            for e in events:
                self.raise_event(e)

        return act

    def post(self, event: str) -> Callable[[Any], None]:
        """<send event=.../> to the external queue: taken at the next tick."""

        def step(ctx: Any) -> None:
            assert self.machine is not None
            self.log.append(("post", event))
            self.machine.post(event)

        return step

    def active(self, name: str) -> Guard:
        """cond="In('name')"."""
        return Guard(lambda ctx: self.machine is not None and self.machine.is_active(name), name=f"In({name})")

    def start(self, chart: Any, initial: Mapping[str, Any] | None = None) -> Machine:
        self.machine = Machine(chart, clock=self.clock, initial=initial)
        return self.machine.start()

    def take(self) -> list[tuple[str, Any]]:
        out = list(self.log)
        self.log.clear()
        return out


def trace(m: Machine) -> list[tuple[str, str, str]]:
    """(event, via, target) of every transition taken, in order."""
    return [(r.event, r.via, r.target) for r in m.trace]


def drops(m: Machine) -> list[str]:
    return [d.event for d in m.drops]
