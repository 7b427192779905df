"""The contact calibration as a workflow: a mission or a cell in, σ = μ_max + ε_safe out.

    from pickfsm.proprioception.workflow import ContactRequest, run_contact_calibration

    run = run_contact_calibration(ContactRequest(Path("configs/fake_cell.yaml")), registry)
    run.calibration.sigma_n

It loads the mission (or makes one around a cell given alone), picks the
estimator, records free open/close motions in the cell (or reads them from a
saved log) and calibrates. It prints nothing: progress goes to `progress`,
problems are raised as a CalibrationError (one line each, in the wording
`pickfsm calibrate contact` shows), and writing σ into the cell is left to
the caller (`write_contact_params`; `write=True` only checks, before the
motions are recorded, that it can be done).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import ConfigError, LoadedMission, mission_from_data, read_yaml
from pickfsm.proprioception.calibrate import (
    ESTIMATORS,
    CalibrationError,
    ContactCalibration,
    calibrate_contact,
    estimator_params,
    record_free_motions,
)
from pickfsm.proprioception.contact import ContactThresholds
from pickfsm.proprioception.proprio_log import ProprioLog, ProprioLogError, load_proprio_log
from pickfsm.registry import Registry
from pickfsm.safeio import FileProblem, check_output

# An object the scenario needs, far from the gripper, for a cell file given alone.
PLACEHOLDER_SCENARIOS: dict[str, dict[str, Any]] = {
    "pybullet": {"parts": [{"shape": "cuboid", "category": "calibration", "position_m": [0.45, -0.3]}]},
    "fake": {"objects": [{"category": "calibration", "position_m": [0.45, -0.3]}]},
}
PLACEHOLDER_BIN = {"position_m": [0.35, 0.42, 0.0], "categories": ["calibration"]}
DEFAULT_FORCES_N = (4.0, 8.0)


@dataclass(frozen=True)
class ContactRequest:
    """What to calibrate, and how (the options of `pickfsm calibrate contact`)."""

    target: Path  # a mission, or a cell config
    cycles: int = 5
    forces_n: tuple[float, ...] = ()  # commanded closing forces, cycled through; empty: DEFAULT_FORCES_N
    margin_n: float = 0.15  # ε_safe
    estimator: str | None = None  # default: the one the cell configures
    fit_damping: bool = True
    from_log: Path | None = None  # free motions saved before, instead of recording them
    save_log: Path | None = None  # where to save the recorded free motions
    seed: int = 0
    write: bool = False  # check that σ can be written into the cell (the caller writes it)


@dataclass(frozen=True)
class Target:
    """The mission to calibrate in, the cell file behind it, and the mission's own components."""

    loaded: LoadedMission
    cell_path: Path | None  # None: the mission holds its cell inline
    own: dict[str, Any]


@dataclass(frozen=True)
class ContactRun:
    """The calibration, and what writing it into the cell needs."""

    calibration: ContactCalibration
    estimator: str
    configured_name: str  # the cell's estimator: the name of a contact entry added on writing
    configured_sigma_n: float  # σ the estimator was configured with
    cell_path: Path | None
    mission_contact: dict[str, Any] | None  # the mission's own components.contact (overrides the cell's)

    @property
    def updates(self) -> dict[str, Any]:
        """The values to write into the cell's components.contact."""
        values: dict[str, Any] = {"sigma_n": self.calibration.sigma_n}
        if self.calibration.damping_n_s_per_m is not None:
            values["damping_n_s_per_m"] = self.calibration.damping_n_s_per_m
        return values

    def as_dict(self) -> dict[str, Any]:
        return {**self.calibration.as_dict(), "current_sigma_n": self.configured_sigma_n}


def run_contact_calibration(
    request: ContactRequest, registry: Registry, progress: Callable[[str], None] = lambda line: None
) -> ContactRun:
    """Load the target, pick the estimator, get the free motions and calibrate it on them."""
    target = load_target(request.target, registry)
    configured = target.loaded.components.get("contact")
    configured_name = configured.info.name if configured is not None else "quasistatic"
    name = request.estimator or configured_name
    if name not in ESTIMATORS:
        raise CalibrationError(
            f"components.contact.name is {name!r}; calibration knows quasistatic and momentum_observer "
            "(pick one with --estimator)"
        )
    if request.write:
        _check_write_target(request.target, target.cell_path, name, configured_name)
    values = configured.params.model_dump() if configured is not None and configured.info.name == name else {}
    model = target.loaded.config.cell.gripper
    try:
        params = estimator_params(name, values)
        log = _free_motions(request, target, params, progress)
        cal = calibrate_contact(log, model, name, params, margin_n=request.margin_n, fit_damping=request.fit_damping)
    except ProprioLogError as exc:
        raise CalibrationError(getattr(exc, "problems", None) or [str(exc)]) from None
    mission_contact = target.own.get("contact")
    return ContactRun(
        cal,
        name,
        configured_name,
        params.sigma_n,
        target.cell_path,
        mission_contact if isinstance(mission_contact, dict) else None,
    )


def _check_write_target(path: Path, cell_path: Path | None, name: str, configured_name: str) -> None:
    """Refuse, before any work, a σ that could not be written into the cell."""
    if cell_path is None:
        raise CalibrationError(f"{path}: the mission holds its cell inline; --write needs a cell file")
    if name != configured_name:
        raise CalibrationError(
            f"--write: the cell uses the {configured_name!r} contact estimator; calibrate that one, or set "
            f"components.contact.name: {name} in {cell_path} first"
        )
    try:
        check_output(cell_path, "--write")
    except FileProblem as exc:
        raise CalibrationError(str(exc)) from None


def _free_motions(
    request: ContactRequest, target: Target, params: ContactThresholds, progress: Callable[[str], None]
) -> ProprioLog:
    """The saved log, or motions recorded now in the cell (saved when asked, with the thresholds
    they were recorded under, for the plot)."""
    if request.from_log is not None:
        return load_proprio_log(request.from_log)
    progress(f"closing and opening the gripper {request.cycles} times with nothing between the fingers ...")
    loaded = target.loaded
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), request.seed)
    try:
        backend = loaded.backend.info.factory(loaded.backend.params, build)
    except (ValueError, OSError) as exc:
        raise CalibrationError(f"{request.target}: cannot set up the cell: {exc}") from None
    try:
        forces = request.forces_n or DEFAULT_FORCES_N
        log = record_free_motions(backend, loaded.config.cell.gripper, cycles=request.cycles, forces_n=forces)
    finally:
        backend.close()
    if request.save_log is not None:
        log.meta.update({"sigma_n": params.sigma_n, "delta_n": params.delta_n, "k": params.k})
        log.save(request.save_log)
    return log


# ----------------------------------------------------------------------- the mission to calibrate in


def load_target(path: Path, registry: Registry) -> Target:
    """The mission in `path`, or for a cell config a mission around it (a placeholder
    object and bin, which the calibration never touches)."""
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise CalibrationError(exc.problems) from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: the top level must be a mapping")
    mission, cell_path, own = _as_mission(path, data)
    try:
        loaded = mission_from_data(mission, registry, path=path)
    except ConfigError as exc:
        lines = exc.problems if exc.located else [f"{path}: {p}" for p in exc.problems]
        if "cell" not in data:
            lines.append(f"{path}: a cell given alone needs a scenario for its backend; give a mission file instead")
        raise CalibrationError(lines) from None
    return Target(loaded, cell_path, own if isinstance(own, dict) else {})


def _as_mission(path: Path, data: dict[str, Any]) -> tuple[dict[str, Any], Path | None, Any]:
    """(the mission's data, the cell file behind it, the mission's own components)."""
    if "cell" in data:  # a mission
        cell = data["cell"]
        cell_path = (path.parent / cell).resolve() if isinstance(cell, str) else None
        return data, cell_path, data.get("components") or {}
    if "backend" in data:  # a cell
        cell_path = path.resolve()
        backend = data["backend"].get("name") if isinstance(data["backend"], dict) else None
        mission = {
            "version": 1,
            "name": "calibrate-contact",
            "cell": str(cell_path),
            "scenario": PLACEHOLDER_SCENARIOS.get(str(backend), {}),
            "bins": {"calibration": PLACEHOLDER_BIN},
        }
        return mission, cell_path, {}
    raise CalibrationError(f"{path}: neither a mission (no `cell:`) nor a cell config (no `backend:`)")


__all__ = [
    "PLACEHOLDER_BIN",
    "PLACEHOLDER_SCENARIOS",
    "ContactRequest",
    "ContactRun",
    "Target",
    "load_target",
    "run_contact_calibration",
]
