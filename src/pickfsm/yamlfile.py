"""YAML as pickfsm reads it: safe, strict and bounded.

- Safe: PyYAML's safe constructor only (no tags that build objects), with the
  C loader (libyaml) where it is installed: a large file loads tens of times faster.
- YAML 1.2 core scalars: only `true`/`false` are booleans (YAML 1.1 also reads
  `yes`, `no`, `on`, `off` and would turn `initial_force_n: yes` into 1 N);
  `017` is 17, not octal; `1e-3` is a number (YAML 1.1 wants `1.0e-3`);
  `1:30` is a string, not 90; dates stay strings.
- Duplicate keys are refused at any depth (YAML says keys are unique; PyYAML
  silently keeps the last, so a second `bins:` would drop the first).
- Bounded: at most `MAX_DEPTH` levels of nesting and `MAX_NODES` values,
  aliases counted as often as they are used (no alias bombs).

`YamlProblem` carries one line, with `line:column` where the parser knows it.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.constructor import ConstructorError

MAX_DEPTH = 32
MAX_NODES = 100_000

_BaseLoader: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class YamlProblem(ValueError):
    """The text is not YAML pickfsm accepts; the message is one line."""


class _Loader(_BaseLoader):
    """The safe loader with YAML 1.2 core scalars and unique keys."""

    yaml_implicit_resolvers: dict[str, list[tuple[str, re.Pattern[str]]]] = {}


_CORE = {
    "tag:yaml.org,2002:bool": (r"^(?:true|True|TRUE|false|False|FALSE)$", "tTfF"),
    "tag:yaml.org,2002:int": (r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$", "-+0123456789"),
    "tag:yaml.org,2002:float": (
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$",
        "-+0123456789.",
    ),
    "tag:yaml.org,2002:null": (r"^(?:~|null|Null|NULL|)$", ["~", "n", "N", ""]),
}
for _tag, (_pattern, _first) in _CORE.items():
    _Loader.add_implicit_resolver(_tag, re.compile(_pattern), list(_first))
# `<<` merge keys keep working (anchors shared between cell blocks).
_Loader.add_implicit_resolver("tag:yaml.org,2002:merge", re.compile(r"^(?:<<)$"), ["<"])


def _construct_int(loader: Any, node: yaml.ScalarNode) -> int:
    text = str(loader.construct_scalar(node))
    if text.startswith("0o"):
        return int(text[2:], 8)
    if text.startswith("0x"):
        return int(text[2:], 16)
    return int(text, 10)


def _construct_float(loader: Any, node: yaml.ScalarNode) -> float:
    text = str(loader.construct_scalar(node)).lower()
    if text.lstrip("+-") == ".inf":
        return float("-inf") if text.startswith("-") else float("inf")
    if text == ".nan":
        return float("nan")
    return float(text)


def _construct_mapping(loader: Any, node: yaml.MappingNode) -> Any:
    seen: dict[Any, yaml.Node] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.get(key)
        except TypeError:
            raise ConstructorError(None, None, "a mapping key must be a plain value", key_node.start_mark) from None
        if first is not None:
            line = first.start_mark.line + 1
            raise ConstructorError(
                None, None, f"duplicate key {key!r} (first given on line {line})", key_node.start_mark
            )
        seen[key] = key_node
    return loader.construct_yaml_map(node)


_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _construct_float)
_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)


def _check_size(text: str) -> None:
    """Refuse deep or huge documents from the parser's events, before anything is built:
    one pass in libyaml, stopped as soon as a limit is passed. An alias counts as many
    values as its anchor's node holds (no alias bombs)."""
    nodes = depth = 0
    open_nodes: list[tuple[str | None, int]] = []  # (anchor, values counted before it)
    sizes: dict[str, int] = {}
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.AliasEvent):
            nodes += sizes.get(event.anchor, 1)
        elif isinstance(event, (yaml.ScalarEvent, yaml.CollectionStartEvent)):
            nodes += 1
            if isinstance(event, yaml.ScalarEvent) and event.anchor:
                sizes[event.anchor] = 1
        if nodes > MAX_NODES:
            raise YamlProblem(f"more than {MAX_NODES} values (aliases count each time they are used)")
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise YamlProblem(f"nested more than {MAX_DEPTH} levels deep")
            open_nodes.append((event.anchor, nodes - 1))
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
            anchor, before = open_nodes.pop()
            if anchor:
                sizes[anchor] = nodes - before


def _where(exc: yaml.MarkedYAMLError) -> str:
    mark = exc.problem_mark or exc.context_mark
    return f"{mark.line + 1}:{mark.column + 1}: " if mark is not None else ""


def load_yaml(text: str) -> Any:
    """The document in `text` (None when empty); YamlProblem when it is not acceptable."""
    try:
        _check_size(text)
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a safe loader
    except yaml.MarkedYAMLError as exc:
        what = exc.problem or exc.context or "not valid YAML"
        if not isinstance(exc, ConstructorError):
            what = f"YAML syntax error: {what}"
        elif "could not determine a constructor" in what:
            what = f"tags are not allowed ({what.split('tag ')[-1].strip()})"
        raise YamlProblem(f"{_where(exc)}{what}") from None
    except yaml.YAMLError as exc:
        raise YamlProblem(f"YAML: {exc}") from None
    except RecursionError:
        raise YamlProblem(f"nested more than {MAX_DEPTH} levels deep") from None
    return data
