"""Motion planning for the fake gantry: the five segments of seed 001 §3.2.3.

The gantry's joints are the tool position and yaw, so inverse kinematics is
the identity and a straight line in joint space is a straight line in space.
Joint-space segments are rest-to-rest quintics under the joint limits;
Cartesian segments are straight lines with a quintic time scaling under the
Cartesian speed limit. The workspace box is the reachability check.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field, StrictFloat, model_validator

from pickfsm.params import CELL_M, Angle, Coordinate, Params, PositiveReal
from pickfsm.planning.quintic import quintic_duration, quintic_trajectory
from pickfsm.protocols import PlanningError
from pickfsm.types import BinSpec, Candidate, PickPlacePlan, Trajectory

from .world import GANTRY_JOINTS, tool_pose


class GantryPlannerParams(Params):
    pregrasp_height_m: StrictFloat = Field(0.10, gt=0, le=CELL_M, description="pre-grasp pose above the grasp point")
    lift_height_m: StrictFloat = Field(0.12, gt=0, le=CELL_M)
    bin_height_m: StrictFloat = Field(0.25, gt=0, le=CELL_M, description="transfer height above the bin")
    release_height_m: StrictFloat = Field(0.06, gt=0, le=CELL_M, description="release height above the bin")
    v_max: tuple[PositiveReal, PositiveReal, PositiveReal, PositiveReal] = Field(
        (0.5, 0.5, 0.4, 1.5), description="x, y, z (m/s), yaw (rad/s)"
    )
    a_max: tuple[PositiveReal, PositiveReal, PositiveReal, PositiveReal] = (1.0, 1.0, 1.0, 3.0)
    cartesian_speed_m_s: StrictFloat = Field(0.15, gt=0, le=10)
    cartesian_acc_m_s2: StrictFloat = Field(0.5, gt=0, le=100)
    workspace_min: tuple[Coordinate, Coordinate, Coordinate] = (0.05, -0.6, 0.0)
    workspace_max: tuple[Coordinate, Coordinate, Coordinate] = (0.85, 0.6, 0.6)
    camera_q: tuple[Coordinate, Coordinate, Coordinate, Angle] = (0.45, 0.0, 0.40, 0.0)
    dt_s: StrictFloat = Field(0.01, ge=1e-4, le=1, description="trajectory sample period")

    @model_validator(mode="after")
    def _workspace_is_a_box(self) -> GantryPlannerParams:
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max, strict=False)):
            raise ValueError("workspace_min must be below workspace_max on every axis")
        return self


class GantryPlanner:
    joint_names = GANTRY_JOINTS

    def __init__(self, params: GantryPlannerParams, camera_q: tuple[float, ...] | None = None) -> None:
        self.p = params
        self._camera_q = np.array(camera_q if camera_q is not None else params.camera_q, dtype=float)
        self._lo = np.array(params.workspace_min)
        self._hi = np.array(params.workspace_max)

    def camera_configuration(self) -> np.ndarray:
        return self._camera_q.copy()

    def forward(self, q: np.ndarray) -> np.ndarray:
        return tool_pose(q)

    def _check(self, name: str, q: np.ndarray) -> None:
        p = q[:3]
        if np.any(p < self._lo - 1e-9) or np.any(p > self._hi + 1e-9):
            raise PlanningError(
                f"{name} pose {np.round(p, 3).tolist()} is outside the workspace "
                f"{self.p.workspace_min}..{self.p.workspace_max}"
            )

    def _joint(self, q0: np.ndarray, q1: np.ndarray, label: str) -> Trajectory:
        T = quintic_duration(q1 - q0, np.array(self.p.v_max), np.array(self.p.a_max))
        return quintic_trajectory(q0, q1, T, GANTRY_JOINTS, dt=self.p.dt_s, label=label)

    def _line(self, q0: np.ndarray, q1: np.ndarray, label: str) -> Trajectory:
        d = float(np.linalg.norm(q1[:3] - q0[:3]))
        T = quintic_duration(
            np.array([d]), np.array([self.p.cartesian_speed_m_s]), np.array([self.p.cartesian_acc_m_s2])
        )
        return quintic_trajectory(q0, q1, T, GANTRY_JOINTS, dt=self.p.dt_s, label=label)

    def plan_pick_place(
        self, q_start: np.ndarray, candidate: Candidate, bin_spec: BinSpec, others: Sequence[Candidate] = ()
    ) -> PickPlacePlan:
        q_start = np.asarray(q_start, dtype=float)
        g = np.asarray(candidate.T_base_grasp, dtype=float)[:3, 3]
        if not np.all(np.isfinite(g)):
            raise PlanningError(f"grasp point {g.tolist()} is not finite")
        yaw = float(candidate.psi_rad)
        up = np.array([0.0, 0.0, 1.0])
        b = np.asarray(bin_spec.position_base, dtype=float)
        keys = {
            "cam": q_start[:3],
            "pre": g + up * self.p.pregrasp_height_m,
            "grasp": g,
            "lift": g + up * self.p.lift_height_m,
            "bin": b + up * self.p.bin_height_m,
            "release": b + up * self.p.release_height_m,
        }
        qs = {k: np.array([*v, yaw if k in ("pre", "grasp", "lift") else q_start[3]]) for k, v in keys.items()}
        qs["bin"][3] = qs["release"][3] = yaw
        for k in ("pre", "grasp", "lift", "bin", "release"):
            self._check(k, qs[k])
        segments = (
            self._joint(q_start, qs["pre"], "cam_to_pregrasp"),
            self._line(qs["pre"], qs["grasp"], "pregrasp_to_grasp"),
            self._line(qs["grasp"], qs["lift"], "grasp_to_lift"),
            self._joint(qs["lift"], qs["bin"], "lift_to_bin"),
            self._line(qs["bin"], qs["release"], "bin_to_release"),
        )
        return PickPlacePlan(candidate.id, bin_spec.name, segments, np.array([keys[k] for k in keys]))

    def check_bins(self, bins: Sequence[BinSpec]) -> list[str]:
        """One line per bin outside the gantry's workspace."""
        problems = []
        for b in bins:
            for label, h in (("above", self.p.bin_height_m), ("release", self.p.release_height_m)):
                q = np.array([*(np.asarray(b.position_base) + [0.0, 0.0, h]), 0.0])
                try:
                    self._check(f"{label} bin", q)
                except PlanningError as exc:
                    problems.append(f"bins.{b.name}: unreachable: {exc}")
                    break
        return problems

    def plan_joint_move(self, q_start: np.ndarray, q_goal: np.ndarray) -> Trajectory:
        q_goal = np.asarray(q_goal, dtype=float)
        self._check("goal", q_goal)
        return self._joint(np.asarray(q_start, dtype=float), q_goal, "joint_move")

    def plan_retreat(self, q_start: np.ndarray, height_m: float) -> Trajectory:
        q0 = np.asarray(q_start, dtype=float)
        q1 = q0.copy()
        q1[2] = max(q0[2], min(height_m, self._hi[2]))
        return self._line(q0, q1, "retreat")
