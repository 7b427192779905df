"""Shared helpers for the engine tests: a recording state and a configuration checker."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from pickfsm.engine import Kind, Machine, State, keys

Script = str | Callable[[Any], Any] | None


class Rec(State):
    """Appends ("entry" | "halt" | "exit", name) to a shared log.

    `entry`/`tick` give the event to raise (a name, or a callable of the view);
    hooks named in `fail` raise RuntimeError after logging.
    """

    def __init__(
        self,
        name: str,
        log: list[tuple[str, str]],
        *,
        outcomes: Iterable[str] = (),
        entry: Script = None,
        tick: Script = None,
        fail: Iterable[str] = (),
        reads: Iterable[str] = (),
        writes: Iterable[str] = (),
    ) -> None:
        self.name = name
        self.log = log
        self.outcomes = tuple(outcomes)
        self.reads = keys(*reads)
        self.writes = keys(*writes)
        self._entry = entry
        self._tick = tick
        self._fail = frozenset(fail)

    def _run(self, hook: str, ctx: Any, script: Script, logged: bool = True) -> Any:
        if logged:
            self.log.append((hook, self.name))
        if hook in self._fail:
            raise RuntimeError(f"{self.name} {hook} failed")
        return script(ctx) if callable(script) else script

    def on_entry(self, ctx: Any) -> Any:
        return self._run("entry", ctx, self._entry)

    def on_tick(self, ctx: Any) -> Any:
        return self._run("tick", ctx, self._tick, logged=False)

    def on_halt(self, ctx: Any) -> None:
        self._run("halt", ctx, None)

    def on_exit(self, ctx: Any) -> None:
        self._run("exit", ctx, None)


class Recorder:
    """Makes Rec states that share one log."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str]] = []

    def __call__(self, name: str, **kw: Any) -> Rec:
        return Rec(name, self.log, **kw)

    def take(self) -> list[tuple[str, str]]:
        out = list(self.log)
        self.log.clear()
        return out


def check_configuration(m: Machine) -> None:
    """Exactly one active child per active composite, all regions of an active
    parallel, no active state under an inactive one, leaves consistent."""
    chart = m.chart
    active = set(m.configuration)
    assert chart.root.name in active
    for node in chart.nodes:
        on = node.name in active
        kids = [c.name for c in node.children if c.name in active]
        if not on:
            assert not kids, f"{kids} active under inactive {node.name}"
            continue
        if node.kind is Kind.COMPOSITE:
            assert len(kids) == 1, f"composite {node.name} has active children {kids}"
        elif node.kind is Kind.PARALLEL:
            assert len(kids) == len(node.children), f"parallel {node.name}: {kids}"
    leaves = {n.name for n in chart.nodes if n.is_leaf and n.name in active}
    assert set(m.active_leaves) == leaves
