"""Kinematics and motion planning: Pinocchio/placo IK, the five-segment trajectory, feasibility.

Modules: `quintic` (time scaling shared by planners), `kinematics` (URDF model, FK, Jacobians, batch FK of the collision
bodies), `ik` (placo IK with status and residual), `segments` (quintic and
ruckig joint segments, IK-sampled Cartesian lines), `feasibility`
(clearance to the table, bins and other objects with coal), `planner`
(`ArmPlanner`, the MotionPlanner for a URDF arm) and `params`
(`ArmPlannerParams`). Importing this package loads none of the heavy
libraries; the registry factory does, when a mission asks for the planner.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .params import ArmPlannerParams

if TYPE_CHECKING:
    from pickfsm.build import BuildContext
    from pickfsm.registry import Registry

    from .planner import ArmPlanner

__all__ = ["ArmPlannerParams", "make_arm_planner", "register"]


def make_arm_planner(params: ArmPlannerParams, build: BuildContext) -> ArmPlanner:
    from .planner import make_arm_planner as make

    return make(params, build)


def register(registry: Registry) -> None:
    registry.add(
        "motion_planner",
        "placo",
        make_arm_planner,
        ArmPlannerParams,
        "URDF arm (Panda default): placo IK, five segments (quintic | ruckig), coal clearance",
    )
