"""Walking a loaded mission's schemas: every numeric value a file can set, with its dotted path.

Used by the bad-input tests: each leaf is a (path, annotation) that a mission
document can reach, found by walking the pydantic models alongside the values
they hold (defaults included), so list items and tuple members are covered.
"""

from __future__ import annotations

import copy
import types
import typing
from collections.abc import Iterator
from typing import Any, Union

from pydantic import BaseModel

from pickfsm.config import LoadedMission, MissionConfig

Path = tuple[str | int, ...]


def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _model_for(options: tuple[Any, ...], value: Any) -> Any:
    """The member of a union that holds `value` (discriminated by `kind`, else the first model)."""
    models = [o for o in map(_unwrap, options) if isinstance(o, type) and issubclass(o, BaseModel)]
    for m in models:
        kind = m.model_fields.get("kind")
        if kind is None or not isinstance(value, dict):
            continue
        if value.get("kind") in typing.get_args(kind.annotation):
            return m
    return models[0] if models else None


def numeric_leaves(tp: Any, value: Any, path: Path = ()) -> Iterator[tuple[Path, Any]]:
    tp = _unwrap(tp)
    if value is None:
        return
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        for name, field in tp.model_fields.items():
            yield from numeric_leaves(field.annotation, value.get(name), (*path, name))
    elif origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        model = _model_for(tuple(args), value)
        if model is not None and isinstance(value, dict):
            yield from numeric_leaves(model, value, path)
        elif args:
            yield from numeric_leaves(args[0], value, path)
    elif origin is dict:
        for key, item in value.items():
            yield from numeric_leaves(typing.get_args(tp)[1], item, (*path, key))
    elif origin in (list, tuple):
        args = typing.get_args(tp)
        for i, item in enumerate(value):
            member = args[0] if origin is list or (len(args) == 2 and args[1] is Ellipsis) else args[i]
            yield from numeric_leaves(member, item, (*path, i))
    elif tp in (int, float):
        yield path, tp


def mission_leaves(loaded: LoadedMission) -> list[tuple[Path, Any]]:
    """Every numeric leaf of a loaded mission: its own sections, the cell, the backend's
    parameters, the scenario and every component's parameters."""
    out = [
        (p, t)
        for p, t in numeric_leaves(MissionConfig, loaded.config.model_dump())
        if p[0] not in ("scenario", "components")
    ]
    out += numeric_leaves(type(loaded.backend.params), loaded.backend.params.model_dump(), ("cell", "backend"))
    if loaded.scenario is not None:
        out += numeric_leaves(type(loaded.scenario), loaded.scenario.model_dump(), ("scenario",))
    for slot, rc in loaded.components.items():
        out += numeric_leaves(type(rc.params), rc.params.model_dump(), ("components", slot))
    return out


def dotted(path: Path) -> str:
    """The path as the error lines write it: `scenario.objects[0].size_m[1]`."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def with_value(raw: dict[str, Any], full: dict[str, Any], path: Path, value: Any) -> dict[str, Any]:
    """A copy of the document `raw` with `value` at `path`; sections and tuples the document
    leaves to their defaults are filled in from `full` (the same document, defaults included)."""
    doc = copy.deepcopy(raw)
    node, ref = doc, full
    for part in path[:-1]:
        ref = ref[part]
        if isinstance(node, dict) and part not in node:
            node[part] = _plain(ref)
        elif isinstance(node, list) and isinstance(node[part], tuple):
            node[part] = list(node[part])
        node = node[part]
    node[path[-1]] = value
    return doc


def full_document(loaded: LoadedMission) -> dict[str, Any]:
    """The mission as a document with every default written out."""
    doc = _plain(loaded.config.model_dump())
    doc["cell"]["backend"] = {"name": loaded.backend.info.name, **_plain(loaded.backend.params.model_dump())}
    if loaded.scenario is not None:
        doc["scenario"] = _plain(loaded.scenario.model_dump())
    doc["components"] = {
        slot: {"name": rc.info.name, **_plain(rc.params.model_dump())} for slot, rc in loaded.components.items()
    }
    return doc
