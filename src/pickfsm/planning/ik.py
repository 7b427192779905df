"""Inverse kinematics with placo: a frame task on the tool, joint limits, posture regularisation.

placo solves one QP per call (≈ 10–20 µs for the Panda), a Gauss–Newton step
on the weighted tasks under the joint limits; `solve` iterates it until the
residual is inside tolerance or the iteration budget is spent, then reports
the status and residual. A result outside tolerance is a failure with its
reason, never a configuration to use. The posture task (a small weight
toward a seed configuration) picks the redundant elbow; its weight is
dropped for the last iterations so that it cannot bias the residual.

With `free_yaw` the tool orientation is constrained only by its z axis
(position task plus axis alignment): the transfer pose above a bin may take
whichever rotation about the vertical is closest to the seed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import placo

from .kinematics import ArmModel


@dataclass(frozen=True)
class IKResult:
    """What IK found. `ok` only when the residual is inside tolerance and q inside the limits."""

    q: np.ndarray
    ok: bool
    pos_err_m: float
    rot_err_rad: float
    iterations: int
    reason: str = ""  # why not ok ("" when ok)
    limit_violations: tuple[str, ...] = field(default=())

    def describe(self) -> str:
        return f"residual {self.pos_err_m * 1e3:.2f} mm / {np.degrees(self.rot_err_rad):.2f} deg"


def rotation_error(R: np.ndarray, R_target: np.ndarray) -> float:
    """Angle (rad) of the rotation between two orientations."""
    c = (float(np.vdot(R_target, R)) - 1.0) / 2.0  # vdot: trace(R_targetᵀ R)
    return math.acos(min(1.0, max(-1.0, c)))


def axis_error(z: np.ndarray, z_target: np.ndarray) -> float:
    c = float(np.dot(z, z_target)) / math.sqrt(float(np.dot(z_target, z_target)))
    return math.acos(min(1.0, max(-1.0, c)))


class PlacoIK:
    """Tool-pose IK over the planned joints of `arm`; the other joints stay locked."""

    def __init__(
        self,
        arm: ArmModel,
        *,
        tol_pos_m: float = 1e-4,
        tol_rot_rad: float = np.radians(0.05),
        max_iters: int = 40,
        posture_weight: float = 1e-4,
        limit_margin_rad: float = 0.0,
    ) -> None:
        self.arm = arm
        self.tol_pos, self.tol_rot = tol_pos_m, tol_rot_rad
        self.max_iters = max_iters
        self.posture_weight = posture_weight
        # placo loads its own model; it needs no meshes for kinematics.
        self.robot = placo.RobotWrapper(os.fspath(arm.urdf), placo.Flags.ignore_collisions)
        self._idx = np.array([self.robot.get_joint_offset(n) for n in arm.joint_names])
        for name, value in arm.locked_values.items():
            self.robot.set_joint(name, value)
        for name, lo, hi in zip(arm.joint_names, arm.lower, arm.upper, strict=True):
            self.robot.set_joint_limits(name, lo + limit_margin_rad, hi - limit_margin_rad)
        self.robot.update_kinematics()
        tool = arm.tool_frame

        def make_solver() -> placo.KinematicsSolver:
            s = placo.KinematicsSolver(self.robot)
            s.mask_fbase(True)
            for name in arm.locked_values:
                s.mask_dof(name)
            s.enable_joint_limits(True)
            return s

        self._full = make_solver()
        self._frame_task = self._full.add_frame_task(tool, np.eye(4))
        self._frame_task.configure("tool", "soft", 1.0, 1.0)
        self._full_posture = self._full.add_joints_task()

        self._axis = make_solver()
        self._pos_task = self._axis.add_position_task(tool, np.zeros(3))
        self._pos_task.configure("tool_position", "soft", 1.0)
        self._align_task = self._axis.add_axisalign_task(tool, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]))
        self._align_task.configure("tool_axis", "soft", 1.0)
        self._axis_posture = self._axis.add_joints_task()
        self._limits_on = True

    # ------------------------------------------------------------------ internals

    def _set_q(self, q: np.ndarray) -> None:
        self.robot.state.q[self._idx] = q
        self.robot.update_kinematics()

    def _get_q(self) -> np.ndarray:
        return np.array(self.robot.state.q[self._idx], dtype=float)

    def _set_limits(self, on: bool) -> None:
        if on != self._limits_on:
            self._full.enable_joint_limits(on)
            self._axis.enable_joint_limits(on)
            self._limits_on = on

    # ------------------------------------------------------------------ API

    def solve(
        self,
        T_target: np.ndarray,
        seed: np.ndarray,
        *,
        posture: np.ndarray | None = None,
        free_yaw: bool = False,
        max_iters: int | None = None,
        limits: bool = True,
    ) -> IKResult:
        """IK of the tool pose T_target (4x4, base frame) starting from `seed`.

        `posture`: the configuration the redundancy is pulled toward (default: seed).
        `free_yaw`: only the tool z axis is constrained, not the rotation about it.
        `limits=False` solves without joint limits (to tell "needs a joint beyond its
        limit" from "out of reach"); its result is never ok."""
        T_target = np.asarray(T_target, dtype=float)
        seed = np.asarray(seed, dtype=float)
        posture = seed if posture is None else np.asarray(posture, dtype=float)
        self._set_limits(limits)
        self._set_q(np.minimum(np.maximum(seed, self.arm.lower), self.arm.upper) if limits else seed)
        solver, posture_task = self._set_targets(T_target, posture, free_yaw)
        ep, er, k = self._iterate(
            solver, posture_task, T_target, free_yaw, self.max_iters if max_iters is None else max_iters
        )
        q = self._get_q()
        self._set_limits(True)
        return self._result(q, ep, er, k, limits)

    def _set_targets(self, T_target: np.ndarray, posture: np.ndarray, free_yaw: bool) -> tuple[Any, Any]:
        """The solver for the task (full pose, or tool axis only) with its targets and posture set."""
        if free_yaw:
            solver, posture_task = self._axis, self._axis_posture
            self._pos_task.target_world = T_target[:3, 3]
            self._align_task.targetAxis_world = T_target[:3, 2]
        else:
            solver, posture_task = self._full, self._full_posture
            self._frame_task.T_world_frame = T_target
        posture_task.set_joints(dict(zip(self.arm.joint_names, posture.tolist(), strict=True)))
        posture_task.configure("posture", "soft", self.posture_weight)
        return solver, posture_task

    def _iterate(
        self, solver: Any, posture_task: Any, T_target: np.ndarray, free_yaw: bool, iters: int
    ) -> tuple[float, float, int]:
        """Solver steps until the tool is within tolerance or the budget is spent: (e_pos, e_rot, steps)."""
        robot, tool = self.robot, self.arm.tool_frame
        p_target = T_target[:3, 3]
        weighted = True
        ep = er = np.inf
        k = 0
        for k in range(1, iters + 1):
            solver.solve(True)
            robot.update_kinematics()
            T = robot.get_T_world_frame(tool)
            d = T[:3, 3] - p_target
            ep = math.sqrt(float(np.dot(d, d)))
            if free_yaw:
                er = axis_error(T[:3, 2], T_target[:3, 2])
            else:
                er = rotation_error(T[:3, :3], T_target[:3, :3])
            if ep <= self.tol_pos and er <= self.tol_rot:
                break
            # Close to the target (or half the budget spent): let the tool task finish
            # without the posture's pull, which would otherwise bias the residual.
            if weighted and ((ep < 20 * self.tol_pos and er < 20 * self.tol_rot) or 2 * k >= iters):
                posture_task.configure("posture", "soft", 0.0)
                weighted = False
        return ep, er, k

    def _result(self, q: np.ndarray, ep: float, er: float, k: int, limits: bool) -> IKResult:
        inside = ep <= self.tol_pos and er <= self.tol_rot
        arm = self.arm
        outside = bool(np.any(q < arm.lower - 1e-6) or np.any(q > arm.upper + 1e-6))
        violations = tuple(arm.limit_violations(q, tol=1e-6)) if outside else ()
        if not limits:
            return IKResult(q, False, ep, er, k, "solved without joint limits", violations)
        if inside and violations:
            return IKResult(q, False, ep, er, k, "joint limit: " + "; ".join(violations), violations)
        if not inside:
            return IKResult(q, False, ep, er, k, f"IK did not converge ({k} iterations)")
        return IKResult(q, True, ep, er, k)

    def diagnose(self, T_target: np.ndarray, seed: np.ndarray, *, free_yaw: bool = False) -> str:
        """Why a pose has no IK solution inside the limits: a joint limit, or out of reach."""
        free = self.solve(T_target, seed, free_yaw=free_yaw, limits=False, max_iters=2 * self.max_iters)
        converged = free.pos_err_m <= self.tol_pos and free.rot_err_rad <= self.tol_rot
        if converged and free.limit_violations:
            return "joint limit: needs " + "; ".join(free.limit_violations)
        bounded = self.solve(T_target, seed, free_yaw=free_yaw)
        if bounded.ok:  # a second try from the same seed cannot differ, but say so if it does
            return "IK converged only on a retry"
        return f"unreachable: IK {bounded.describe()} above tolerance"
