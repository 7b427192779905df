"""Parameters of the URDF-arm motion planner (pydantic only: cheap to import for a registry)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, Strict, StrictFloat, StrictInt, model_validator

from pickfsm.params import CELL_M, MAX_ANGLE_RAD, Params

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
# Survey pose: the tool 0.35 m above (0.50, 0.00), pointing down, hand axes along the base axes
# (the flange, and a camera on it, ~0.46 m above the table). IK of that pose from PANDA_READY.
PANDA_CAMERA_Q = (0.0, -0.1598, 0.0, -2.1894, 0.0, 2.0296, 0.7854)
# Franka Panda datasheet limits (rad/s, rad/s², rad/s³), before speed_scale.
PANDA_V_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_A_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_J_MAX = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)


# Per-joint limits (before speed_scale): generous for any arm (the Panda's are at most 2.61 rad/s,
# 20 rad/s², 10000 rad/s³), finite for the trajectory generators.
# (The bounds are annotated-types constraints, which pydantic applies as it does Field's.)
JointSpeed = Annotated[float, Strict(), Field(gt=0, le=20.0)]  # rad/s
JointAcceleration = Annotated[float, Strict(), Field(gt=0, le=1000.0)]  # rad/s²
JointJerk = Annotated[float, Strict(), Field(gt=0, le=1e6)]  # rad/s³
# A joint position: rad, or m for a prismatic joint (the fingers); pickfsm.params.Angle's bounds.
JointPosition = Annotated[float, Strict(), Field(ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)]
Radius = Annotated[float, Strict(), Field(ge=0, le=CELL_M)]  # m, from the base axis
MAX_JOINTS = 32
MAX_NAMES = 64  # package folders, contact links


def _height(default: float, description: str) -> Any:
    return Field(default, gt=0, le=CELL_M, description=description)


class ArmPlannerParams(Params):
    urdf: str | None = Field(
        None,
        description="arm URDF (relative to the cell file); None: the cell's robot.urdf, "
        "else the Franka Panda of pybullet_data",
    )
    package_dirs: tuple[str, ...] = Field(
        (), max_length=MAX_NAMES, description="extra folders to resolve package:// meshes"
    )
    tool_frame: str = Field("panda_grasptarget", description="fingertip centre, z along the approach")
    flange_frame: str = "panda_link8"
    joint_names: tuple[str, ...] = Field(PANDA_JOINTS, min_length=1, max_length=MAX_JOINTS)
    locked_joints: dict[str, JointPosition] = Field(
        default_factory=lambda: {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04},
        max_length=MAX_NAMES,
        description="joints that are not planned and their fixed values (rad, or m for the fingers: open)",
    )
    seed_q: tuple[JointPosition, ...] = Field(
        PANDA_READY, max_length=MAX_JOINTS, description="posture the IK redundancy is pulled toward"
    )
    camera_q: tuple[JointPosition, ...] = Field(
        PANDA_CAMERA_Q, max_length=MAX_JOINTS, description="survey pose (cell robot.camera_q overrides)"
    )

    pregrasp_height_m: StrictFloat = _height(0.10, "pre-grasp pose above the grasp point")
    lift_height_m: StrictFloat = _height(0.12, "lift pose above the grasp point")
    bin_height_m: StrictFloat = _height(0.25, "transfer pose above the bin floor")
    release_height_m: StrictFloat = _height(0.06, "release pose above the bin floor")

    v_max_rad_s: tuple[JointSpeed, ...] = Field(PANDA_V_MAX, max_length=MAX_JOINTS)
    a_max_rad_s2: tuple[JointAcceleration, ...] = Field(PANDA_A_MAX, max_length=MAX_JOINTS)
    j_max_rad_s3: tuple[JointJerk, ...] = Field(PANDA_J_MAX, max_length=MAX_JOINTS)
    speed_scale: StrictFloat = Field(0.3, gt=0, le=1, description="fraction of the joint limits planned for")
    cartesian_speed_m_s: StrictFloat = Field(0.15, gt=0, le=10.0, description="tool speed on straight lines")
    cartesian_acc_m_s2: StrictFloat = Field(0.5, gt=0, le=100.0)
    profile: Literal["quintic", "ruckig"] = Field(
        "quintic",
        description="time law of every segment: the paper's quintic, or ruckig's time-optimal jerk-limited one "
        "on the same paths",
    )
    dt_s: StrictFloat = Field(0.01, ge=1e-4, le=1.0, description="trajectory sample period (as the mission's tick_s)")

    line_step_m: StrictFloat = Field(
        0.005, ge=1e-4, le=1.0, description="IK sample spacing along Cartesian segments (one IK solve each)"
    )
    max_joint_step_rad: StrictFloat = Field(0.1, gt=0, le=math.pi, description="continuity bound between line samples")
    ik_tol_pos_m: StrictFloat = Field(1e-4, gt=0, le=0.05)
    ik_tol_rot_deg: StrictFloat = Field(0.05, gt=0, le=10.0)
    ik_max_iters: StrictInt = Field(40, ge=1, le=1000, description="placo solves per key pose")
    ik_line_iters: StrictInt = Field(10, ge=1, le=1000, description="placo solves per warm-started line sample")
    posture_weight: StrictFloat = Field(1e-4, ge=0, le=100.0, description="IK posture task weight (the pose's is 1)")
    joint_limit_margin_rad: StrictFloat = Field(
        0.0, ge=0, le=math.pi, description="keep IK this far inside the joint limits"
    )

    table_z_m: StrictFloat = Field(0.0, ge=-CELL_M, le=CELL_M, description="table surface in the base frame")
    workspace_radius_m: tuple[Radius, Radius] = Field(
        (0.12, 0.85), description="grasp points this far from the base axis (horizontally) may be reachable"
    )
    workspace_z_max_m: StrictFloat = Field(0.60, gt=0, le=CELL_M, description="highest grasp point above the table")
    d_min_m: StrictFloat = Field(0.01, ge=0, le=1.0, description="clearance to the table, bins and other objects")
    check_step_rad: StrictFloat = Field(
        0.02, ge=1e-4, le=math.pi, description="joint-space spacing of clearance checks"
    )
    object_radius_m: StrictFloat = Field(
        0.015, gt=0, le=CELL_M, description="other objects of unknown size: cylinder radius"
    )
    object_height_m: StrictFloat = Field(
        0.02, gt=0, le=CELL_M, description="other objects of unknown size: cylinder height"
    )
    contact_links: tuple[str, ...] = Field(
        ("panda_leftfinger", "panda_rightfinger"),
        max_length=MAX_NAMES,
        description="bodies that may touch the table at the grasp",
    )
    grasp_zone_m: StrictFloat = Field(0.03, ge=0, le=CELL_M, description="tool height above the grasp where they may")

    @model_validator(mode="after")
    def _consistent(self) -> ArmPlannerParams:
        n = len(self.joint_names)
        for name in ("seed_q", "camera_q", "v_max_rad_s", "a_max_rad_s2", "j_max_rad_s3"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} needs {n} values (one per joint), got {len(getattr(self, name))}")
        for name in ("v_max_rad_s", "a_max_rad_s2", "j_max_rad_s3"):
            if min(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be > 0")
        if self.release_height_m >= self.bin_height_m:
            raise ValueError("release_height_m must be below bin_height_m")
        lo, hi = self.workspace_radius_m
        if not 0 <= lo < hi:
            raise ValueError("workspace_radius_m must be (min, max) with 0 <= min < max")
        return self
