"""The typed context (blackboard) shared by the states of one machine.

The schema is a dataclass: each field is a key with its type and default. The
machine owns the values (a plain dict, one per machine). Each state, guard and
action gets a *view* class generated when the chart is built, with one
property per key it declared: reading an undeclared key is an AttributeError
naming the state, and writing a key checks its type. Nothing is looked up by
string on the hot path beyond one dict access.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from pydantic import TypeAdapter

RETRIES_KEY = "retries"


class ContextError(Exception):
    """A state used the context against its declaration."""


@dataclasses.dataclass(frozen=True, slots=True)
class KeyInfo:
    name: str
    annotation: Any
    runtime_types: tuple[type, ...]
    default_factory: Callable[[], Any]
    transient: bool


def _runtime_types(annotation: Any) -> tuple[type, ...]:
    """The isinstance() tuple for an annotation (Optional, unions, generics, Annotated)."""
    origin = typing.get_origin(annotation)
    if annotation is Any or annotation is object:
        return (object,)
    if annotation is None or annotation is type(None):
        return (type(None),)
    if origin is typing.Annotated:
        return _runtime_types(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        out: list[type] = []
        for arg in typing.get_args(annotation):
            out.extend(_runtime_types(arg))
        return tuple(dict.fromkeys(out))
    if origin is typing.Literal:
        return tuple(dict.fromkeys(type(a) for a in typing.get_args(annotation)))
    if origin is not None:
        return _runtime_types(origin)
    if annotation is float:
        return (float, int, np.floating, np.integer)
    if annotation is int:
        return (int, np.integer)
    if isinstance(annotation, type):
        return (annotation,)
    raise TypeError(f"unsupported context annotation {annotation!r}")


def type_name(annotation: Any) -> str:
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def is_compatible(provided: tuple[type, ...], expected: tuple[type, ...]) -> bool:
    """Every type in `provided` is acceptable where `expected` is asked for."""
    return all(any(issubclass(p, e) for e in expected) for p in provided)


class ContextSchema:
    """The keys of a context, read from a dataclass (plus the engine's retry counters)."""

    def __init__(self, cls: type | None) -> None:
        self.cls = cls
        infos: dict[str, KeyInfo] = {}
        if cls is not None:
            if not dataclasses.is_dataclass(cls):
                raise TypeError(f"context schema {cls!r} must be a dataclass")
            hints = typing.get_type_hints(cls, include_extras=True)
            for f in dataclasses.fields(cls):
                if f.default is not dataclasses.MISSING:
                    factory: Callable[[], Any] = _constant(f.default)
                elif f.default_factory is not dataclasses.MISSING:
                    factory = f.default_factory
                else:
                    factory = _missing_default(cls.__name__, f.name)
                ann = hints[f.name]
                infos[f.name] = KeyInfo(f.name, ann, _runtime_types(ann), factory, bool(f.metadata.get("transient")))
        if RETRIES_KEY in infos:
            raise TypeError(f"context key {RETRIES_KEY!r} is reserved for the retry counters")
        infos[RETRIES_KEY] = KeyInfo(RETRIES_KEY, dict[str, int], (dict,), dict, False)
        self.keys: Mapping[str, KeyInfo] = types.MappingProxyType(infos)

    def defaults(self) -> dict[str, Any]:
        return {name: info.default_factory() for name, info in self.keys.items()}

    def adapter(self, name: str) -> TypeAdapter[Any]:
        return TypeAdapter(self.keys[name].annotation)


def _constant(value: Any) -> Callable[[], Any]:
    def get() -> Any:
        return value

    return get


def _missing_default(cls_name: str, key: str) -> Callable[[], Any]:
    def fail() -> Any:
        raise ContextError(f"context key {cls_name}.{key} has no default: pass it to Machine(initial=...)")

    return fail


def transient(default: Any = None, *, default_factory: Callable[[], Any] | None = None) -> Any:
    """A context field left out of snapshots (large or live data such as images)."""
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata={"transient": True})
    return dataclasses.field(default=default, metadata={"transient": True})


class ContextView:
    """Base of the per-state views: the machine's values, its clock, and (for a
    state's own view) the state's time since entry and its scratch data."""

    __slots__ = ("_values", "_clock", "_machine", "_nid", "_owner")
    _values: dict[str, Any]
    _clock: Callable[[], float]
    _machine: Any  # the Machine (for a state's own view), or None
    _nid: int
    _owner: str

    def __init__(
        self,
        values: dict[str, Any],
        clock_now: Callable[[], float],
        owner: str = "?",
        machine: Any = None,
        nid: int = -1,
    ) -> None:
        object.__setattr__(self, "_values", values)
        object.__setattr__(self, "_clock", clock_now)
        object.__setattr__(self, "_owner", owner)
        object.__setattr__(self, "_machine", machine)
        object.__setattr__(self, "_nid", nid)

    @property
    def now(self) -> float:
        return self._clock()

    @property
    def elapsed(self) -> float:
        """Seconds since this state was (last) entered."""
        if self._machine is None:
            raise ContextError(f"{self._owner}: only a state's own view has `elapsed`")
        return float(self._machine.now - self._machine._entered_at[self._nid])

    @property
    def local(self) -> Any:
        """This state's scratch data (an instance of its `scratch` dataclass, made at entry)."""
        data = self._machine._scratch[self._nid] if self._machine is not None else None
        if data is None:
            raise ContextError(f"{self._owner}: declares no scratch dataclass (State.scratch)")
        return data

    def __getattr__(self, name: str) -> Any:
        raise ContextError(
            f"{self._owner}: context key {name!r} is not declared (add it to the reads/writes of {self._owner})"
        )

    def __setattr__(self, name: str, value: Any) -> None:
        prop = getattr(type(self), name, None)
        if isinstance(prop, property) and name not in ("now", "elapsed", "local"):
            prop.__set__(self, value)
            return
        raise ContextError(
            f"{self._owner}: context key {name!r} is not declared writable (add it to the writes of {self._owner})"
        )


def make_view_class(schema: ContextSchema, reads: Mapping[str, Any], writes: Mapping[str, Any]) -> type[ContextView]:
    """A view class exposing exactly `reads` (read-only) and `writes` (read/write).
    It names its owner (the state, guard or action) from the instance, so one
    class serves every owner with the same declaration."""
    names = list(dict.fromkeys([*reads, *writes]))
    ns: dict[str, Any] = {"__slots__": ()}
    for name in names:
        ns[name] = _key_property(name, schema.keys[name], name in writes)
    label = "_".join(names) or "nothing"
    return type(f"ContextView_{label}"[:80], (ContextView,), ns)


def _key_property(name: str, info: KeyInfo, writable: bool) -> property:
    def get(self: ContextView) -> Any:
        return self._values[name]

    allowed = info.runtime_types

    def set_checked(self: ContextView, value: Any) -> None:
        if not isinstance(value, allowed):
            raise ContextError(
                f"{self._owner}: context key {name!r} expects {type_name(info.annotation)}, got {type(value).__name__}"
            )
        self._values[name] = value

    def set_refused(self: ContextView, value: Any) -> None:
        raise ContextError(f"{self._owner}: context key {name!r} is declared read-only")

    return property(get, set_checked if writable else set_refused)
