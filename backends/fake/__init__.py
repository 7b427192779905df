"""The fake backend: a scripted world for unit tests and examples, no simulator.

A scenario (mission `scenario:`) says where the objects are and what goes
wrong when; the fake devices serve the protocols in sim time, and the fake
detector and tracker read the world. `register` adds them to a registry.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pickfsm.registry import Registry

from .components import FakeDetector, FakeTracker, FakeTrackerParams
from .devices import FakeBackend
from .planner import GantryPlanner, GantryPlannerParams
from .scenario import FakeBackendParams, FakeScenario
from .world import FakeOracle, FakeWorld

if TYPE_CHECKING:
    from pickfsm.build import BuildContext

__all__ = ["FakeBackend", "FakeOracle", "FakeScenario", "FakeWorld", "make_backend", "register"]


def make_backend(params: FakeBackendParams, build: BuildContext) -> FakeBackend:
    cell = build.mission.cell
    cam = cell.camera
    K = cam.K
    start_q = cell.robot.camera_q or GantryPlannerParams().camera_q
    if len(start_q) != 4:
        raise ValueError(f"cell.robot.camera_q: the fake gantry has 4 joints (x, y, z, yaw), got {len(start_q)}")
    world = FakeWorld(
        build.scenario,
        params,
        cell.gripper,
        list(build.bins),
        np.array(cam.T_flange_cam, dtype=float),
        np.array(start_q, dtype=float),
        build.rng("fake-world"),
    )
    return FakeBackend(world, K, (cam.width, cam.height), cam.rate_hz)


def _world(build: BuildContext, what: str) -> FakeWorld:
    backend = build.backend
    if not isinstance(backend, FakeBackend):
        raise ValueError(f"the fake {what} reads the fake world: use it with backend 'fake' only")
    return backend.world


def _detector(params: Any, build: BuildContext) -> FakeDetector:
    return FakeDetector(_world(build, "detector"), build.rng("fake-detector"))


def _tracker(params: FakeTrackerParams, build: BuildContext) -> FakeTracker:
    K = build.mission.cell.camera.K
    return FakeTracker(_world(build, "tracker"), K, params, build.rng("fake-tracker"))


def _planner(params: GantryPlannerParams, build: BuildContext) -> GantryPlanner:
    return GantryPlanner(params, build.mission.cell.robot.camera_q)


def register(registry: Registry) -> None:
    registry.add(
        "backend",
        "fake",
        make_backend,
        FakeBackendParams,
        "scripted world for tests and examples, no simulator",
        scenario=FakeScenario,
    )
    registry.add("detector", "fake", _detector, summary="reads the fake world (fake backend only)", backends=("fake",))
    registry.add(
        "tracker",
        "fake",
        _tracker,
        FakeTrackerParams,
        "follows the fake world's object (fake backend only)",
        backends=("fake",),
    )
    registry.add(
        "motion_planner", "gantry", _planner, GantryPlannerParams, "five-segment planner for the fake Cartesian gantry"
    )
