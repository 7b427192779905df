"""The pybullet cell: a Panda arm with the proprioceptive soft gripper (or a rigid parallel
gripper: `gripper: rigid`), an eye-in-hand RGB-D camera, bins, bolts and parts, with
physically injected failures. Headless by default."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pickfsm.registry import Registry

from .scenario import PybulletBackendParams, PybulletScenario

if TYPE_CHECKING:
    from pickfsm.build import BuildContext

__all__ = ["PybulletBackendParams", "PybulletScenario", "make_backend", "register"]


def make_backend(params: PybulletBackendParams, build: BuildContext) -> Any:
    from .devices import PybulletBackend
    from .world import PybulletWorld

    cell = build.mission.cell
    world = PybulletWorld(params, build.scenario, cell, build.bins, build.rng("pybullet-world"), build.cell_dir)
    return PybulletBackend(world, cell.camera.rate_hz, build.rng("pybullet-camera"))


# Contact estimators that need only the finger position (a gripper without proprioception).
POSITION_ONLY_CONTACT = ("finger_position",)


def preflight(params: PybulletBackendParams, build: BuildContext, planner: Any) -> list[str]:
    """What the world would refuse when built, checked on the planner's robot model; and a
    contact estimator that needs pressures the gripper does not have."""
    problems = _gripper_problems(params, build)
    return problems + _camera_problems(params, build, planner)


def _gripper_problems(params: PybulletBackendParams, build: BuildContext) -> list[str]:
    from pickfsm.config import DEFAULT_COMPONENTS

    spec = build.mission.components.get("contact")
    name = spec.name if spec is not None else DEFAULT_COMPONENTS["contact"]
    if params.gripper == "rigid" and name not in POSITION_ONLY_CONTACT:
        return [
            f"components.contact: {name!r} needs the soft gripper's pressures; the rigid gripper "
            f"(backend.gripper) gives the finger position only: use {' or '.join(POSITION_ONLY_CONTACT)}"
        ]
    return []


def _camera_problems(params: PybulletBackendParams, build: BuildContext, planner: Any) -> list[str]:
    from .world import DEFAULT_FLANGE, camera_view_problem

    arm = getattr(planner, "arm", None)
    if arm is None or not hasattr(planner, "camera_configuration"):
        return []  # another planner: the world checks when it is built
    try:
        T_base_flange = arm.forward(planner.camera_configuration(), DEFAULT_FLANGE)
    except Exception:  # noqa: BLE001 - a robot model without that link: the world says so
        return []
    T_base_cam = T_base_flange @ np.array(build.mission.cell.camera.T_flange_cam, dtype=float)
    problem = camera_view_problem(T_base_cam, params.depth_noise.max_range_m)
    return [problem] if problem else []


def register(registry: Registry) -> None:
    registry.add(
        "backend",
        "pybullet",
        make_backend,
        PybulletBackendParams,
        "simulated Panda cell with soft (or rigid) gripper, RGB-D camera, bolts (headless)",
        scenario=PybulletScenario,
        preflight=preflight,
    )
