"""Mission and cell files: read safely and boundedly (`pickfsm.yamlfile`, `pickfsm.safeio`),
validated by pydantic models whose every number is strict, finite and bounded (`pickfsm.params`).

Nothing in a file is evaluated or imported: components are named, and the
names are looked up in the registry. Every problem becomes one line with its
dotted path (`components.contact.sigma_n: must be > 0`), collected in a
ConfigError; the CLI prints them and exits 2. Keys and values from a file are
shortened and their control characters escaped in those lines.

A mission names its cell (a path relative to the mission file, or the cell
inline). The cell's `components` are defaults that the mission's own
`components` override key by key (or replace, when the mission names another
component for the slot).
"""

from __future__ import annotations

import copy
import difflib
import os
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    ValidationError,
    model_validator,
)

from pickfsm.params import (
    CELL_M,
    MAX_DURATION_S,
    MAX_FORCE_N,
    MAX_PIXELS,
    Angle,
    Coordinate,
    Extent,
    Params,
    Real,
)
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.registry import ComponentInfo, Registry, UnknownComponent
from pickfsm.safeio import FileProblem, read_input
from pickfsm.types import CameraIntrinsics
from pickfsm.yamlfile import YamlProblem, load_yaml

# Mission slot -> registry kind, and the component used when nobody names one.
SLOTS: dict[str, str] = {
    "detector": "detector",
    "pose": "pose_estimator",
    "tracker": "tracker",
    "contact": "contact_estimator",
    "fusion": "failure_fusion",
    "selector": "target_selector",
    "planner": "motion_planner",
}
DEFAULT_COMPONENTS: dict[str, str] = {
    "contact": "quasistatic",
    "fusion": "paper",
    "selector": "optimization",
}


# A key, or a string value, longer than this is shortened in messages: a file
# named as `cell:` may be anything, and errors should not print it back.
MAX_SHOWN = 40


class ConfigError(Exception):
    """Problems with a file, one line each. `located`: the lines already name their file."""

    def __init__(self, problems: list[str], *, located: bool = False) -> None:
        # One problem, one line: keys and values from a file may hold control characters.
        self.problems = [printable(p) for p in problems]
        self.located = located
        super().__init__("\n".join(self.problems))


def printable(text: str) -> str:
    """`text` with every control character escaped: text from a file cannot move the
    cursor, clear the screen or start a new line on the user's terminal."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in str(text))


def shorten(text: str, limit: int = MAX_SHOWN) -> str:
    """A key or a value from a file as messages show it: at most `limit` characters."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


Strict = Params  # the models of this module: unknown keys, NaN and inf refused

MAX_OBJECTS = 200  # objects, bins or failures in one mission


class ComponentSpec(BaseModel):
    """`name:` picks a registered component; the other keys are its parameters."""

    model_config = ConfigDict(extra="allow", frozen=True)
    name: str = Field(max_length=100)

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


Row4 = tuple[Real, Real, Real, Real]
Matrix4 = tuple[Row4, Row4, Row4, Row4]
IDENTITY4: Matrix4 = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))


class RobotConfig(Strict):
    urdf: str | None = Field(None, description="arm URDF (relative to the cell file); None: backend default")
    tool_frame: str | None = None
    camera_q: tuple[Angle, ...] | None = Field(
        None, max_length=32, description="joint configuration of the survey (image-acquisition) pose"
    )


class CameraConfig(Strict):
    width: StrictInt = Field(640, ge=16, le=4096, description="pixels (rendering and every image buffer scale with it)")
    height: StrictInt = Field(480, ge=16, le=4096)
    fx: StrictFloat = Field(615.0, gt=0, le=MAX_PIXELS, description="focal length, px")
    fy: StrictFloat = Field(615.0, gt=0, le=MAX_PIXELS)
    cx: StrictFloat = Field(320.0, ge=0, le=4096, description="principal point, px: inside the image")
    cy: StrictFloat = Field(240.0, ge=0, le=4096)
    rate_hz: StrictFloat = Field(30.0, gt=0, le=1000)
    dist: tuple[Real, ...] = Field(
        (), max_length=14, description="OpenCV distortion coefficients (k1, k2, p1, p2[, k3]); empty: none"
    )
    T_flange_cam: Matrix4 = IDENTITY4

    @model_validator(mode="after")
    def _principal_point_inside(self) -> CameraConfig:
        if self.cx > self.width or self.cy > self.height:
            raise ValueError(f"the principal point (cx, cy) must lie inside the {self.width}x{self.height} image")
        if self.dist and len(self.dist) not in (4, 5, 8, 12, 14):
            raise ValueError("dist: OpenCV takes 4, 5, 8, 12 or 14 coefficients")
        problem = rigid_transform_problem(self.T_flange_cam)
        if problem:
            raise ValueError(f"T_flange_cam: {problem}")
        return self

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the conventional name
        return self.intrinsics.K


def rigid_transform_problem(T: Matrix4) -> str | None:
    """Why the 4x4 matrix `T` is not a rigid transform in a cell (None when it is)."""
    m = np.asarray(T, dtype=float)
    if not np.allclose(m[3], (0, 0, 0, 1)):
        return "the last row must be 0 0 0 1"
    R = m[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        return "the rotation part must be orthonormal with determinant +1"
    if np.abs(m[:3, 3]).max() > CELL_M:
        return f"the translation must be within {CELL_M:g} m"
    return None


class CellConfig(Strict):
    version: Literal[1] = 1
    name: str
    description: str = ""
    backend: ComponentSpec
    robot: RobotConfig = RobotConfig()
    camera: CameraConfig = CameraConfig()
    gripper: GripperModel = GripperModel()
    components: dict[str, ComponentSpec] = Field(default_factory=dict)


class BinConfig(Strict):
    position_m: tuple[Coordinate, Coordinate, Coordinate] = Field(description="centre of the bin's floor, on the table")
    categories: tuple[str, ...] = Field(min_length=1, max_length=MAX_OBJECTS)
    size_m: tuple[Extent, Extent, Extent] = Field((0.16, 0.16, 0.07), description="outer x, y, wall height")
    wall_m: StrictFloat = Field(0.004, gt=0, le=0.1)

    @model_validator(mode="after")
    def _walls_fit(self) -> BinConfig:
        if 2 * self.wall_m >= min(self.size_m[:2]):
            raise ValueError("size_m must be wider than two walls")
        return self


class RetryBudgets(Strict):
    """How many times each recovery edge may be taken for one object."""

    relocate: StrictInt = Field(5, ge=0, le=1000, description="phase 1: target moved while approaching")
    grasp: StrictInt = Field(3, ge=0, le=1000, description="phase 2: grasp failed")
    pick: StrictInt = Field(3, ge=0, le=1000, description="phase 3: contact lost while lifting or moving")
    reset: StrictInt = Field(3, ge=0, le=1000, description="target lost / not found again / camera gone")


class GraspPolicy(Strict):
    """Commanded grasp force: seed 000 §4.3.3 starts at 4 N and retries at 8 N."""

    initial_force_n: StrictFloat = Field(4.0, gt=0, le=MAX_FORCE_N)
    force_step_n: StrictFloat = Field(4.0, ge=0, le=MAX_FORCE_N)
    max_force_n: StrictFloat = Field(12.0, gt=0, le=MAX_FORCE_N)

    @model_validator(mode="after")
    def _ordered(self) -> GraspPolicy:
        if self.initial_force_n > self.max_force_n:
            raise ValueError("initial_force_n must be <= max_force_n")
        return self


def _seconds(default: float, description: str = "") -> Any:
    return Field(default, gt=0, le=MAX_DURATION_S, description=description)


class MonitorConfig(Strict):
    handling: StrictBool = Field(
        True,
        description="false: seed 000 §4.4's baseline without failure handling: the phase monitors are off, "
        "every pick-and-place is carried to the end, and the next survey finds what is still on the table",
    )
    moved_m: StrictFloat = Field(0.015, gt=0, le=1, description="phase 1: target displacement that counts as moved")
    lost_frames: StrictInt = Field(6, ge=1, le=10_000, description="phase 1: frames without the target before 'lost'")
    verify_s: StrictFloat = _seconds(0.3, "phase 2: shortest observation after contact")
    verify_max_s: StrictFloat = _seconds(3.0, "phase 2: longest wait for the grip to build up")
    force_settle_fraction: StrictFloat = Field(
        0.95, gt=0, le=1, description="phase 2: grip built up at this share of the command"
    )
    grasp_timeout_s: StrictFloat = _seconds(4.0, "close without contact or closure")
    release_timeout_s: StrictFloat = _seconds(2.0)
    motion_timeout_s: StrictFloat = _seconds(30.0, "no motion segment may take longer")
    survey_timeout_s: StrictFloat = _seconds(3.0, "no usable frame for this long: reset")
    relocate_radius_m: StrictFloat = Field(0.08, gt=0, le=CELL_M, description="re-detection search radius")
    relocate_view_height_m: StrictFloat = Field(
        0.2, gt=0, le=CELL_M, description="tool height from which to look again"
    )


MAX_TICKS = 10_000_000  # control periods in one mission: about an hour of wall time here at best


class MissionLimits(Strict):
    max_sim_time_s: StrictFloat = Field(
        900.0, gt=0, le=MAX_DURATION_S, description="watchdog: abort after this much sim time"
    )
    tick_s: StrictFloat = Field(0.01, ge=1e-4, le=1.0, description="control period")
    max_objects: StrictInt | None = Field(
        None, ge=1, le=MAX_OBJECTS, description="Done once this many objects are placed (seed 001 Table 6: 3 a scene)"
    )

    @model_validator(mode="after")
    def _runnable(self) -> MissionLimits:
        if self.max_sim_time_s / self.tick_s > MAX_TICKS:
            raise ValueError(
                f"max_sim_time_s / tick_s is {self.max_sim_time_s / self.tick_s:.3g} control periods; "
                f"at most {MAX_TICKS:.0e} (raise tick_s or lower max_sim_time_s)"
            )
        return self


class MissionConfig(Strict):
    version: Literal[1] = 1
    name: str = Field(max_length=200)
    description: str = ""
    cell: CellConfig
    scenario: dict[str, Any] = Field(default_factory=dict)
    components: dict[str, ComponentSpec] = Field(default_factory=dict)
    bins: dict[str, BinConfig] = Field(min_length=1, max_length=MAX_OBJECTS)
    retries: RetryBudgets = RetryBudgets()
    grasp: GraspPolicy = GraspPolicy()
    monitors: MonitorConfig = MonitorConfig()
    limits: MissionLimits = MissionLimits()


@dataclass(frozen=True)
class ResolvedComponent:
    info: ComponentInfo
    params: BaseModel


@dataclass(frozen=True)
class LoadedMission:
    path: Path | None
    config: MissionConfig
    backend: ResolvedComponent
    scenario: BaseModel | None
    components: dict[str, ResolvedComponent]
    cell_dir: Path
    cell_path: Path | None = None  # the cell file, when the mission names one


# ----------------------------------------------------------------------- loading


def parse_yaml_value(text: str, where: str) -> Any:
    """One value given on the command line (`--set KEY=VALUE`), read as a file's YAML is."""
    try:
        return load_yaml(text)
    except YamlProblem as exc:
        raise ConfigError([f"{where}: {exc}"]) from None


def read_yaml(path: Path) -> Any:
    """The YAML document of a regular file of bounded size (pickfsm.yamlfile, pickfsm.safeio)."""
    try:
        raw = read_input(path)
    except FileProblem as exc:
        raise ConfigError([str(exc)], located=True) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{path}: not UTF-8 text (byte {exc.start})"], located=True) from None
    try:
        return load_yaml(text)
    except YamlProblem as exc:
        where = f"{path}:" if str(exc)[:1].isdigit() else f"{path}: "
        raise ConfigError([f"{where}{exc}"], located=True) from None


def load_mission(path: str | Path, registry: Registry, overrides: dict[str, Any] | None = None) -> LoadedMission:
    """A mission file read, with `--set`-style `overrides` (dotted key: value), and resolved."""
    path = Path(path)
    return mission_from_data(read_yaml(path), registry, path=path, overrides=overrides)


def mission_from_data(
    data: Any, registry: Registry, *, path: Path | None = None, overrides: dict[str, Any] | None = None
) -> LoadedMission:
    """Validate a mission's data and resolve its backend, scenario and components; every problem
    found is reported at once (ConfigError)."""
    config, cell_dir, cell_path = _validated(data, path, overrides)
    problems: list[str] = []
    backend = _resolve(registry, "backend", "cell.backend", config.cell.backend, problems)
    scenario = _scenario(config, backend, problems)
    components = _components(config, registry, backend, problems)
    if scenario is not None and hasattr(scenario, "problems"):
        problems.extend(scenario.problems(config))
    urdf = config.cell.robot.urdf
    problem = None if urdf is None else _urdf_problem(urdf, cell_dir)
    if problem:
        problems.append(problem)
    if problems:
        raise ConfigError(problems)
    assert backend is not None
    return LoadedMission(path, config, backend, scenario, components, cell_dir, cell_path)


def _validated(
    data: Any, path: Path | None, overrides: dict[str, Any] | None
) -> tuple[MissionConfig, Path, Path | None]:
    """The mission model, with the cell file read in, the overrides set and the cell's components
    merged under the mission's; and the folder relative paths of the cell are taken from."""
    if not isinstance(data, dict):
        raise ConfigError([f"(top level): must be a mapping of keys, not {_kind(data)}"])
    data = copy.deepcopy(data)
    base = path.parent if path else Path.cwd()
    cell_dir, cell_path = base, None
    cell = data.get("cell")
    if isinstance(cell, str):
        data["cell"], cell_path = _read_cell_file(base, cell)
        cell_dir = cell_path.parent
    for dotted, value in (overrides or {}).items():
        _set_dotted(data, dotted, value)
    if isinstance(data.get("cell"), dict):
        data["components"] = _merge_components(data["cell"].get("components") or {}, data.get("components") or {})
    try:
        return MissionConfig.model_validate(data), cell_dir, cell_path
    except ValidationError as exc:
        raise ConfigError(format_errors(exc, MissionConfig)) from None


def _scenario(config: MissionConfig, backend: ResolvedComponent | None, problems: list[str]) -> Any:
    """The scenario section validated by the backend's own model (None if it has none)."""
    if backend is None:
        return None
    model = backend.info.scenario
    if model is None:
        if config.scenario:
            problems.append(f"scenario: backend {backend.info.name!r} takes no scenario")
        return None
    try:
        return model.model_validate(config.scenario)
    except ValidationError as exc:
        problems.extend(format_errors(exc, model, prefix="scenario"))
        return None


def _components(
    config: MissionConfig, registry: Registry, backend: ResolvedComponent | None, problems: list[str]
) -> dict[str, ResolvedComponent]:
    """Every slot's component (the default where the slot has one), each checked to run on the backend."""
    components: dict[str, ResolvedComponent] = {}
    for slot in config.components:
        if slot not in SLOTS:
            problems.append(_unknown_key(f"components.{slot}", slot, list(SLOTS)))
    for slot, kind in SLOTS.items():
        spec = config.components.get(slot)
        if spec is None:
            if slot not in DEFAULT_COMPONENTS:
                known = ", ".join(registry.names(kind))
                problems.append(f"components.{slot}: required (choose one of: {known})")
                continue
            spec = ComponentSpec(name=DEFAULT_COMPONENTS[slot])
        r = _resolve(registry, kind, f"components.{slot}", spec, problems)
        if r is None:
            continue
        if backend is not None and r.info.backends and backend.info.name not in r.info.backends:
            problems.append(
                f"components.{slot}: {r.info.name!r} runs on backend {' or '.join(r.info.backends)} "
                f"only, not {backend.info.name!r}"
            )
        else:
            components[slot] = r
    return components


def _read_cell_file(base: Path, cell: str) -> tuple[dict[str, Any], Path]:
    """The mapping of the cell file `cell` names, and its path. Anything that is not a
    cell config is refused without echoing what it holds."""
    cell_path = Path(os.path.abspath(base / cell))
    try:
        cell_data = read_yaml(cell_path)
    except ConfigError as exc:
        raise ConfigError([f"cell: {line}" for line in exc.problems]) from None
    if not isinstance(cell_data, dict):
        raise ConfigError([f"cell: {cell_path}: the top level must be a mapping, not {_kind(cell_data)}"])
    if "backend" not in cell_data:
        raise ConfigError([f"cell: {cell_path}: not a cell config (it has no `backend:` key)"])
    return cell_data, cell_path


def _urdf_problem(urdf: str, cell_dir: Path) -> str | None:
    """Only a regular .urdf file: the check cannot be used to probe the file system."""
    if Path(urdf).suffix.lower() != ".urdf":
        return "cell.robot.urdf: must name a .urdf file"
    path = Path(urdf) if Path(urdf).is_absolute() else cell_dir / urdf
    try:
        read_input(path, max_bytes=64 * 2**20)
    except FileProblem as exc:
        why = str(exc).removeprefix(f"{path}: ")
        return f"cell.robot.urdf: {why}: {urdf} (relative to {cell_dir})"
    return None


def _resolve(
    registry: Registry, kind: str, where: str, spec: ComponentSpec, problems: list[str]
) -> ResolvedComponent | None:
    try:
        info = registry.get(kind, spec.name)
    except UnknownComponent as exc:
        problems.append(f"{where}.name: {exc}")
        return None
    try:
        params = info.params.model_validate(spec.params)
    except ValidationError as exc:
        problems.extend(format_errors(exc, info.params, prefix=where))
        return None
    return ResolvedComponent(info, params)


def _merge_components(cell: dict[str, Any], mission: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(cell, dict) or not isinstance(mission, dict):
        return mission if mission else cell
    out = copy.deepcopy(cell)
    for slot, spec in mission.items():
        base = out.get(slot)
        if isinstance(spec, dict) and isinstance(base, dict) and spec.get("name", base.get("name")) == base.get("name"):
            out[slot] = {**base, **spec}
        else:
            out[slot] = spec
    return out


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """data["a"]["b"][0]["c"] = value for "a.b.0.c" (missing mappings are created)."""
    keys = dotted.split(".")
    node: Any = data
    for k in keys[:-1]:
        if isinstance(node, list):
            node = _list_item(node, k, dotted)
            continue
        nxt = node.get(k)
        if not isinstance(nxt, (dict, list)):
            nxt = {}
            node[k] = nxt
        node = nxt
    last = keys[-1]
    if isinstance(node, list):
        node[_list_index(node, last, dotted)] = value
    else:
        node[last] = value


def _list_index(node: list[Any], key: str, dotted: str) -> int:
    if not key.lstrip("-").isdigit() or not -len(node) <= int(key) < len(node):
        raise ConfigError([f"--set {dotted}: {key!r} is not an index of a list of {len(node)}"])
    return int(key)


def _list_item(node: list[Any], key: str, dotted: str) -> Any:
    item = node[_list_index(node, key, dotted)]
    if not isinstance(item, (dict, list)):
        raise ConfigError([f"--set {dotted}: item {key} is not a mapping or a list"])
    return item


# ----------------------------------------------------------------------- messages


def _kind(value: Any) -> str:
    return {list: "a list", str: "a string", type(None): "empty"}.get(type(value), type(value).__name__)


def _loc(prefix: str, loc: tuple[Any, ...]) -> str:
    parts = [prefix] if prefix else []
    for item in loc:
        if isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(shorten(str(item)))
    return ".".join(parts) or "(top level)"


def _member_by_tag(options: tuple[Any, ...], tag: str) -> type[BaseModel] | None:
    """The model of a discriminated union whose `kind` literal is `tag`."""
    for option in options:
        if isinstance(option, type) and issubclass(option, BaseModel):
            kind = option.model_fields.get("kind")
            if kind is not None and tag in typing.get_args(kind.annotation):
                return option
    return None


def _walk_loc(model: type[BaseModel], loc: tuple[Any, ...]) -> tuple[tuple[Any, ...], Any]:
    """pydantic's error location as the file writes it (a discriminated union's tag, which
    pydantic inserts, dropped), and the annotation found there (None when lost)."""
    current: Any = model
    out: list[Any] = []
    for item in loc:
        while typing.get_origin(current) is typing.Annotated:
            current = typing.get_args(current)[0]
        origin, args = typing.get_origin(current), typing.get_args(current)
        if origin in (typing.Union, types.UnionType) and isinstance(item, str):
            member = _member_by_tag(args, item)
            if member is not None:
                current = member
                continue  # the tag: not a key of the file
            models = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            current = models[0] if models else None
        out.append(item)
        if isinstance(current, type) and issubclass(current, BaseModel):
            field = current.model_fields.get(str(item))
            current = field.annotation if field is not None else None
        elif origin is dict and len(args) == 2:
            current = args[1]
        elif origin is list or (origin is tuple and args[-1:] == (Ellipsis,)):
            current = args[0]
        elif origin is tuple and isinstance(item, int) and item < len(args):
            current = args[item]
        else:
            current = None
    return tuple(out), current


def _fields_at(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """The field names a model allows at `loc` (for did-you-mean on unknown keys)."""
    _, current = _walk_loc(model, loc)
    while typing.get_origin(current) is typing.Annotated:
        current = typing.get_args(current)[0]
    if isinstance(current, type) and issubclass(current, BaseModel):
        return list(current.model_fields)
    return None


def _unknown_key(where: str, key: str, allowed: list[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"{where}: unknown key ({hint}allowed: {', '.join(allowed)})"


def format_errors(exc: ValidationError, model: type[BaseModel], prefix: str = "") -> list[str]:  # noqa: C901 - one branch per kind of pydantic error, each with its own readable wording
    lines = []
    for err in exc.errors():
        raw = tuple(err["loc"])
        loc, _ = _walk_loc(model, raw)
        where = _loc(prefix, loc)
        kind = err["type"]
        ctx = err.get("ctx", {})
        value = err.get("input")
        if kind == "extra_forbidden":
            allowed = _fields_at(model, raw[:-1]) or []
            lines.append(_unknown_key(where, str(loc[-1]), allowed) if allowed else f"{where}: unknown key")
            continue
        if kind == "missing":
            msg = "required key missing"
        elif kind == "greater_than":
            msg = f"must be > {_num(ctx.get('gt'))}"
        elif kind == "greater_than_equal":
            msg = f"must be >= {_num(ctx.get('ge'))}"
        elif kind == "less_than":
            msg = f"must be < {_num(ctx.get('lt'))}"
        elif kind == "less_than_equal":
            msg = f"must be <= {_num(ctx.get('le'))}"
        elif kind == "finite_number":
            msg = f"must be a finite number, got {_show(value)}"
        elif kind in ("float_parsing", "float_type"):
            msg = f"expected a number, got {_show(value)}"
        elif kind in ("int_parsing", "int_type", "int_from_float"):
            msg = f"expected an integer, got {_show(value)}"
        elif kind in ("string_type",):
            msg = f"expected a string, got {_show(value)}"
        elif kind in ("bool_parsing", "bool_type"):
            msg = f"expected true or false, got {_show(value)}"
        elif kind in ("dict_type", "model_type", "model_attributes_type"):
            msg = f"expected a mapping, got {_show(value)}"
        elif kind in ("list_type", "tuple_type"):
            msg = f"expected a list, got {_show(value)}"
        elif kind == "union_tag_invalid":
            key = str(ctx.get("discriminator", "kind")).strip("'")
            where = f"{where}.{key}"
            msg = f"unknown {key} {ctx.get('tag')!r} (one of: {ctx.get('expected_tags')})"
        elif kind == "union_tag_not_found":
            msg = f"needs a {ctx.get('discriminator', 'kind').strip(chr(39))} key"
        elif kind == "value_error":
            msg = str(ctx.get("error", err["msg"]))
        else:
            msg = err["msg"][0].lower() + err["msg"][1:]
        lines.append(f"{where}: {msg}")
    return lines


def _num(value: Any) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _show(value: Any) -> str:
    if isinstance(value, (dict, list)):
        return _kind(value)
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
