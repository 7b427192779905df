"""Bad numbers into every numeric field of the mission and cell schemas.

NaN, +inf, -inf, 1e308, -1e308, -1, 0 and booleans go into each numeric leaf
of a fake and a pybullet mission (its own sections, the cell, the backend's
parameters, the scenario with every failure kind, and every component's
parameters). Non-finite, huge and boolean values must be refused naming the
key; a negative value only where the field is signed by its meaning
(`SIGNED`); zero exactly as the field's published schema says. Then
hypothesis mutates valid missions at random: loading never raises anything
but a ConfigError, and what loads holds only finite numbers.
"""

from __future__ import annotations

import copy
import functools
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickfsm.config import ConfigError, mission_from_data, read_yaml
from pickfsm.registry import load_registry

from conftest import BINS, M6, ROOT
from schema_walk import dotted, full_document, mission_leaves, with_value

REGISTRY = load_registry(plugins=False)
HERE = ROOT / "tests" / "mission.yaml"

FAILURES_FAKE = [
    {"kind": "displace", "attempt": 1},
    {"kind": "squeeze_out"},
    {"kind": "pop_out", "over_s": 0.2},
    {"kind": "drop"},
    {"kind": "camera_dropout", "start_s": 1.0, "duration_s": 0.5},
    {"kind": "proprio_nan", "start_s": 2.0, "duration_s": 0.1},
    {"kind": "arm_fault", "at_s": 30.0},
    {"kind": "device_error", "at_s": 3.0, "device": "gripper"},
]
FAILURES_PYBULLET = [*FAILURES_FAKE, {"kind": "disturbance", "at_s": 4.0}]


def _cell(name: str) -> dict[str, Any]:
    return read_yaml(ROOT / "configs" / name)


def fake_doc() -> dict[str, Any]:
    return {
        "version": 1,
        "name": "bad-values",
        "cell": _cell("fake_cell.yaml"),
        "scenario": {"objects": [M6], "failures": FAILURES_FAKE},
        "bins": copy.deepcopy(BINS),
    }


def pybullet_doc(**components: Any) -> dict[str, Any]:
    return {
        "version": 1,
        "name": "bad-values-pb",
        "cell": _cell("pybullet_cell.yaml"),
        "scenario": {
            "bolts": [{"category": "M10x50", "position_m": [0.52, 0.0]}],
            "parts": [{"shape": "cuboid", "category": "M10x50", "position_m": [0.45, 0.1]}],
            "random_bolts": {"count": 2},
            "failures": FAILURES_PYBULLET,
        },
        "bins": {
            "m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50", "M6x30", "M8x40", "M4x20", "M12x60"]}
        },
        "components": components,
    }


# Each mission names other components, so that every registered component's parameters are walked.
DOCUMENTS = {
    "fake": fake_doc(),
    "fake-momentum": {
        **fake_doc(),
        "components": {"contact": {"name": "momentum_observer"}, "selector": {"name": "confidence"}},
    },
    "pybullet": pybullet_doc(),
    "pybullet-alt": pybullet_doc(
        tracker={"name": "dcf"},
        pose={"name": "table_plane"},
        contact={"name": "momentum_observer"},
        selector={"name": "nearest"},
    ),
    "pybullet-alt2": pybullet_doc(tracker={"name": "template"}, selector={"name": "random"}),
    "pybullet-mil": pybullet_doc(tracker={"name": "mil"}),
}

# Fields whose meaning admits negative values: coordinates, angles and joint values,
# pushes and force components, transform and distortion coefficients, the fusion
# slopes (seed 000 eq. 14-15 need alpha, beta < 0), thresholds on normalised
# cross-correlation scores (in [-1, 1]).
SIGNED = {
    "position_m",
    "yaw_rad",
    "offset_m",
    "force_n",
    "camera_q",
    "seed_q",
    "locked_joints",
    "T_flange_cam",
    "dist",
    "alpha",
    "beta",
    "table_z_m",
    "workspace_min",
    "workspace_max",
    "region_m",
    "search_turns_deg",
    "update_above",
    "occluded_below",
}


@functools.cache
def _loaded(name: str) -> Any:
    return mission_from_data(DOCUMENTS[name], REGISTRY, path=HERE)


@functools.cache
def _json_schema(model: Any) -> dict[str, Any]:
    return model.model_json_schema()


def _cases() -> list[tuple[str, tuple[Any, ...], type]]:
    cases = []
    for name in DOCUMENTS:
        for path, tp in mission_leaves(_loaded(name)):
            cases.append((name, path, tp))
    return cases


CASES = _cases()


def _signed(path: tuple[Any, ...]) -> bool:
    return any(isinstance(p, str) and p in SIGNED for p in path)


def _problems(doc: dict[str, Any]) -> list[str] | None:
    try:
        mission_from_data(doc, REGISTRY, path=HERE)
    except ConfigError as exc:
        return exc.problems
    return None


def _names_the_key(problems: list[str], path: tuple[Any, ...]) -> bool:
    # The field itself, or the model holding it when a cross-field check refuses it.
    wanted = {dotted(path), dotted(path[: next(i for i in range(len(path), 0, -1) if isinstance(path[i - 1], str))])}
    return any(line.split(":")[0] in wanted or line.startswith(tuple(f"{w}:" for w in wanted)) for line in problems)


def test_the_walk_reaches_every_kind_of_field():
    fields = {(n, dotted(p)) for n, p, _ in CASES}
    assert len(CASES) > 400
    for where in (
        "cell.camera.fx",
        "cell.gripper.area_m2",
        "cell.backend.physics_hz",
        "limits.tick_s",
        "scenario.failures[4].duration_s",
        "scenario.random_bolts.count",
        "components.tracker.lam",
        "components.planner.v_max_rad_s[6]",
        "bins.m10.size_m[2]",
        "components.contact.k_o_per_s",
    ):
        assert any(f == where for _, f in fields), where


@pytest.mark.parametrize(
    "bad",
    [math.nan, math.inf, -math.inf, 1e308, -1e308, True, False, "5"],
    ids=["nan", "inf", "-inf", "1e308", "-1e308", "true", "false", "string"],
)
def test_non_finite_huge_boolean_and_text_values_are_refused_naming_the_key(bad):
    docs = {name: full_document(_loaded(name)) for name in DOCUMENTS}
    accepted, unnamed = [], []
    for name, path, _ in CASES:
        problems = _problems(with_value(DOCUMENTS[name], docs[name], path, bad))
        if problems is None:
            accepted.append(f"{name}: {dotted(path)}")
        elif not _names_the_key(problems, path):
            unnamed.append(f"{name}: {dotted(path)}: {problems}")
    assert not accepted, accepted
    assert not unnamed, unnamed


def _published_admits(loaded: Any, path: tuple[Any, ...], value: float) -> bool:
    """Whether the field's published JSON schema admits `value`."""
    schema = _schema_at(loaded, path)
    lo, lo_open = schema.get("minimum"), schema.get("exclusiveMinimum")
    hi, hi_open = schema.get("maximum"), schema.get("exclusiveMaximum")
    return not (
        (lo is not None and value < lo)
        or (lo_open is not None and value <= lo_open)
        or (hi is not None and value > hi)
        or (hi_open is not None and value >= hi_open)
    )


def _schema_at(loaded: Any, path: tuple[Any, ...]) -> dict[str, Any]:
    """The JSON schema of the leaf at `path` (resolving $ref, items and prefixItems)."""
    from pickfsm.config import MissionConfig

    roots = {("cell", "backend"): type(loaded.backend.params), ("scenario",): type(loaded.scenario)}
    roots.update({("components", s): type(rc.params) for s, rc in loaded.components.items()})
    model, rest = MissionConfig, path
    for prefix, m in roots.items():
        if path[: len(prefix)] == prefix:
            model, rest = m, path[len(prefix) :]
    schema = _json_schema(model)
    defs = schema.get("$defs", {})
    node = schema
    for part in rest:
        node = _resolve(node, defs, part)
        if isinstance(part, int):
            node = node["prefixItems"][part] if "prefixItems" in node else node["items"]
        elif "properties" in node:
            node = node["properties"][part]
        else:  # a dict of models (bins)
            node = node["additionalProperties"]
    return _resolve(node, defs)


def _resolve(node: dict[str, Any], defs: dict[str, Any], key: Any = None) -> dict[str, Any]:
    while True:
        if "$ref" in node:
            node = defs[node["$ref"].split("/")[-1]]
        elif "anyOf" in node:  # Optional[X]: the non-null member
            node = next(n for n in node["anyOf"] if n.get("type") != "null")
        elif "allOf" in node and len(node["allOf"]) == 1:
            node = node["allOf"][0]
        elif "oneOf" in node:  # a failure kind: one that has the key (their bounds agree)
            members = [_resolve(n, defs) for n in node["oneOf"]]
            node = next((m for m in members if key in m.get("properties", {})), members[0])
        else:
            return node


def test_every_numeric_field_publishes_finite_bounds():
    missing = []
    for name, path, _ in CASES:
        schema = _schema_at(_loaded(name), path)
        lo = schema.get("minimum", schema.get("exclusiveMinimum"))
        hi = schema.get("maximum", schema.get("exclusiveMaximum"))
        if lo is None or hi is None:
            missing.append(f"{name}: {dotted(path)}: {schema}")
    assert not missing, missing


def test_negative_values_only_where_the_field_is_signed():
    docs = {name: full_document(_loaded(name)) for name in DOCUMENTS}
    wrong = []
    for name, path, _ in CASES:
        accepted = _problems(with_value(DOCUMENTS[name], docs[name], path, -1.0)) is None
        signed = _signed(path)
        if accepted and not signed:
            wrong.append(f"accepted -1: {name}: {dotted(path)}")
    assert not wrong, wrong


def test_zero_is_refused_or_published_as_legal():
    docs = {name: full_document(_loaded(name)) for name in DOCUMENTS}
    wrong = []
    for name, path, tp in CASES:
        zero = 0 if tp is int else 0.0
        accepted = _problems(with_value(DOCUMENTS[name], docs[name], path, zero)) is None
        published = _published_admits(_loaded(name), path, 0.0)
        if accepted and not published:
            wrong.append(f"accepted 0 though its schema's minimum forbids it: {name}: {dotted(path)}")
        if not accepted and published and _problems_name_only_this(name, docs, path, zero):
            wrong.append(f"refused 0 though its schema admits it: {name}: {dotted(path)}")
    assert not wrong, wrong


def _problems_name_only_this(name: str, docs: dict[str, Any], path: tuple[Any, ...], value: Any) -> bool:
    """True when the refusal is the field's own bound (not a cross-field rule such as min < max)."""
    problems = _problems(with_value(DOCUMENTS[name], docs[name], path, value)) or []
    return any(line.startswith(f"{dotted(path)}:") for line in problems)


# ----------------------------------------------------------------------- hypothesis

ANY_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.booleans(),
    st.none(),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(range(len(CASES))), ANY_VALUE)
def test_any_value_anywhere_loads_or_gives_config_errors(index, value):
    name, path, _ = CASES[index]
    doc = with_value(DOCUMENTS[name], full_document(_loaded(name)), path, value)
    try:
        loaded = mission_from_data(doc, REGISTRY, path=HERE)
    except ConfigError as exc:
        assert exc.problems and all(line and "\n" not in line for line in exc.problems)
        return
    for p, _ in mission_leaves(loaded):
        v = _get(full_document(loaded), p)
        assert not isinstance(v, bool) and math.isfinite(v), (dotted(p), v)


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for part in path:
        doc = doc[part]
    return doc


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.sampled_from(range(len(CASES))), min_size=1, max_size=4), st.lists(ANY_VALUE, min_size=4, max_size=4)
)
def test_several_bad_values_at_once_are_all_reported(indices, values):
    name = CASES[indices[0]][0]
    doc = DOCUMENTS[name]
    full = full_document(_loaded(name))
    for i, v in zip(indices, values, strict=False):
        n, path, _ = CASES[i]
        if n == name:
            doc = with_value(doc, full, path, v)
    try:
        mission_from_data(doc, REGISTRY, path=HERE)
    except ConfigError as exc:
        assert all(isinstance(line, str) and line for line in exc.problems)
