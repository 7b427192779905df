"""The pybullet cell: a Panda arm with the proprioceptive soft gripper, an eye-in-hand RGB-D
camera, bins, bolts and parts, with physically injected failures. Headless by default."""

from __future__ import annotations

from typing import Any

from pickfsm.registry import Registry

from .scenario import PybulletBackendParams, PybulletScenario

__all__ = ["PybulletBackendParams", "PybulletScenario", "make_backend", "register"]


def make_backend(params: PybulletBackendParams, build: Any) -> Any:
    from .devices import PybulletBackend
    from .world import PybulletWorld

    cell = build.mission.cell
    world = PybulletWorld(params, build.scenario, cell, build.bins, build.rng("pybullet-world"), build.cell_dir)
    return PybulletBackend(world, cell.camera.rate_hz, build.rng("pybullet-camera"))


def register(registry: Registry) -> None:
    registry.add("backend", "pybullet", make_backend, PybulletBackendParams,
                 "simulated Panda cell with soft gripper, RGB-D camera, bolts (headless)",
                 scenario=PybulletScenario)  # fmt: skip
