"""The motion planner for a URDF arm: the five-segment pick-and-place of seed 001 §3.2.3.

Key poses (seed 001 §3.3): cam = FK(q_start); pre = grasp raised by the
pre-grasp height; grasp = G_i; lift = grasp raised by the lift height; bin =
above the bin floor at the transfer height, tool pointing down, its rotation
about the vertical left free (closest to the lift configuration carried
over); release = bin lowered to the release height. The gripper is
symmetric, so G_i and G_i turned by π about the tool axis are the same grasp:
the planner tries first the one whose wrist angle is nearer the current one
(and inside the limits), the other if that fails.

Segments: cam→pre and lift→bin in joint space (quintic or ruckig),
pre→grasp, grasp→lift and bin→release as Cartesian straight lines (IK every
`line_step_m`, continuity-checked). Every segment starts and ends at rest
at its key poses, so consecutive segments join in position and velocity.

Feasibility (seed 001 §3.3): the grasp point inside the workspace, IK of
every key pose and line sample inside the joint limits with its residual
inside tolerance, and clearance ≥ d_min between the arm and the table, every
bin's walls and the other detected objects at the key poses and along every
segment. The fingertips may touch the table near the grasp itself; the
target is not an obstacle. Any failure raises PlanningError saying which
pose or segment and why.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pickfsm.protocols import PlanningError
from pickfsm.types import SEGMENTS, BinSpec, Candidate, PickPlacePlan, Trajectory

from .feasibility import ClearanceChecker, Obstacle, Violation, bin_obstacles, object_obstacle
from .ik import PlacoIK
from .kinematics import ArmModel
from .params import ArmPlannerParams
from .segments import JointLimits, JointSegmentPlanner, line_poses, solve_line, stationary, time_line

if TYPE_CHECKING:
    from pickfsm.build import BuildContext

UP = np.array([0.0, 0.0, 1.0])
_FLIP = np.diag([-1.0, -1.0, 1.0])  # a half turn about the tool z axis


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    out = np.array(T, dtype=float)
    out[2, 3] += dz
    return out


def _subsample(q: np.ndarray, step: float) -> np.ndarray:
    """Indices of the rows of q that are about `step` apart (max joint change), ends included."""
    if len(q) < 2:
        return np.zeros(1, dtype=int)
    cum = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(q, axis=0)).max(axis=1))])
    marks = np.arange(0.0, cum[-1], step)
    idx = np.searchsorted(cum, marks)
    return np.unique(np.concatenate([idx, [len(q) - 1]]))


def _concatenate(a: Trajectory, b: Trajectory, label: str) -> Trajectory:
    """a then b (b starts where a ends, both at rest there)."""
    t = np.concatenate([a.t, a.t[-1] + b.t[1:]])
    return Trajectory(
        a.joint_names,
        t,
        np.concatenate([a.q, b.q[1:]]),
        np.concatenate([a.qd, b.qd[1:]]),
        np.concatenate([a.qdd, b.qdd[1:]]),
        label,
    )


class ArmPlanner:
    """MotionPlanner for a serial arm from its URDF (placo IK, Pinocchio kinematics, coal clearance)."""

    def __init__(
        self,
        params: ArmPlannerParams | None = None,
        *,
        urdf: str | Path | None = None,
        bins: Sequence[BinSpec] = (),
        camera_q: Sequence[float] | None = None,
    ) -> None:
        p = params or ArmPlannerParams()
        self.p = p
        self.arm = ArmModel(
            urdf if urdf is not None else p.urdf,
            joint_names=p.joint_names,
            tool_frame=p.tool_frame,
            flange_frame=p.flange_frame,
            locked_joints=p.locked_joints,
            package_dirs=p.package_dirs,
        )
        self.joint_names = self.arm.joint_names
        links = {b.link for b in self.arm.bodies}
        missing = [n for n in p.contact_links if n not in links]
        if missing:
            raise ValueError(f"contact_links {missing} have no collision body; bodies: {sorted(links)}")
        self._seed = np.array(p.seed_q, dtype=float)
        cam = np.array(camera_q if camera_q is not None else p.camera_q, dtype=float)
        for name, q in (("seed_q", self._seed), ("camera_q", cam)):
            if q.shape != (self.arm.dof,):
                raise ValueError(f"{name} needs {self.arm.dof} values, got {q.size}")
            if not self.arm.within_limits(q, tol=1e-6):
                raise ValueError(f"{name} is outside the joint limits: {'; '.join(self.arm.limit_violations(q))}")
        self._camera_q = cam
        self.ik = PlacoIK(
            self.arm,
            tol_pos_m=p.ik_tol_pos_m,
            tol_rot_rad=np.radians(p.ik_tol_rot_deg),
            max_iters=p.ik_max_iters,
            posture_weight=p.posture_weight,
            limit_margin_rad=p.joint_limit_margin_rad,
        )
        s = p.speed_scale
        self.limits = JointLimits(
            np.array(p.v_max_rad_s) * s, np.array(p.a_max_rad_s2) * s, np.array(p.j_max_rad_s3) * s
        )
        self.joint_segments = JointSegmentPlanner(self.joint_names, self.limits, p.dt_s)
        self.checker = ClearanceChecker(self.arm, p.table_z_m, p.contact_links)
        self._bins: dict[str, list[Obstacle]] = {}
        for b in bins:
            self._bins[b.name] = bin_obstacles(b, b.size_m, b.wall_m)

    # ------------------------------------------------------------------ MotionPlanner

    def camera_configuration(self) -> np.ndarray:
        return self._camera_q.copy()

    def forward(self, q: np.ndarray) -> np.ndarray:
        return self.arm.forward(self._q(q))

    def plan_pick_place(
        self,
        q_start: np.ndarray,
        candidate: Candidate,
        bin_spec: BinSpec,
        others: Sequence[Candidate] = (),
    ) -> PickPlacePlan:
        q_start = self._q(q_start)
        G = np.asarray(candidate.T_base_grasp, dtype=float)
        if G.shape != (4, 4) or not np.all(np.isfinite(G)):
            raise PlanningError(f"grasp pose of #{candidate.id} is not a finite 4x4 transform")
        self._check_workspace(G[:3, 3])
        obstacles = self._obstacles(bin_spec, others, candidate)

        errors: list[PlanningError] = []
        for G_v, seed in self._grasp_variants(G, q_start):
            try:
                return self._plan(q_start, G_v, seed, candidate, bin_spec, obstacles)
            except PlanningError as exc:
                errors.append(exc)
        raise errors[0]

    def plan_joint_move(self, q_start: np.ndarray, q_goal: np.ndarray) -> Trajectory:
        """Joint-space move clear of the table and the bins. When the direct move is blocked
        and the tool is below the transfer height (a release inside a bin, a grasp), the
        arm first rises straight up to it; the two parts make one trajectory."""
        q0, q1 = self._q(q_start), self._q(q_goal)
        bad = self.arm.limit_violations(q1, tol=1e-6)
        if bad:
            raise PlanningError(f"joint limit: goal has {'; '.join(bad)}")
        obstacles = self._static_obstacles()
        traj = self.joint_segments.plan(q0, q1, self.p.profile, "joint_move")
        blocked = self._joint_path_collision(traj, obstacles, "joint_move")
        if blocked is None:
            return traj
        z_safe = self.p.table_z_m + self.p.bin_height_m
        if self.arm.forward(q0)[2, 3] >= z_safe - 1e-6:
            raise PlanningError(blocked)
        up = self.plan_retreat(q0, self.p.bin_height_m)
        move = self.joint_segments.plan(up.q[-1], q1, self.p.profile, "joint_move")
        later = self._joint_path_collision(move, obstacles, "joint_move after rising")
        if later is not None:
            raise PlanningError(f"{blocked}; rising first does not help: {later}")
        return _concatenate(up, move, "joint_move")

    def plan_retreat(self, q_start: np.ndarray, height_m: float) -> Trajectory:
        """Straight up until the tool is `height_m` above the table; a no-op when already higher."""
        q0 = self._q(q_start)
        T0 = self.arm.forward(q0)
        z_goal = self.p.table_z_m + float(height_m)
        if T0[2, 3] >= z_goal - 1e-9:
            return stationary(q0, self.joint_names, "retreat")
        goal = T0[:3, 3].copy()
        goal[2] = z_goal
        Q = self._line(T0, goal, q0, "retreat")
        return self._time_line(Q, z_goal - T0[2, 3], "retreat")

    # ------------------------------------------------------------------ the five segments

    def _plan(
        self,
        q_start: np.ndarray,
        G: np.ndarray,
        seed: np.ndarray,
        candidate: Candidate,
        bin_spec: BinSpec,
        obstacles: list[Obstacle],
    ) -> PickPlacePlan:
        p = self.p
        g = G[:3, 3]
        T_pre = _raised(G, p.pregrasp_height_m)
        r = self.ik.solve(T_pre, seed)
        if not r.ok:
            raise PlanningError(f"pre-grasp pose: {self.ik.diagnose(T_pre, seed)}")
        q_pre = r.q
        Q_down = self._line(T_pre, g, q_pre, "pregrasp_to_grasp")
        q_grasp = Q_down[-1]
        p_lift = g + UP * p.lift_height_m
        Q_up = self._line(G, p_lift, q_grasp, "grasp_to_lift")
        q_lift = Q_up[-1]

        b = np.asarray(bin_spec.position_base, dtype=float)
        p_bin, p_rel = b + UP * p.bin_height_m, b + UP * p.release_height_m
        seed_bin = self._turned_toward(q_lift, g, p_bin)
        T_bin = np.eye(4)
        T_bin[:3, 3], T_bin[:3, 2] = p_bin, -UP
        r = self.ik.solve(T_bin, seed_bin, free_yaw=True)
        if not r.ok:
            raise PlanningError(f"bin pose above {bin_spec.name}: {self.ik.diagnose(T_bin, seed_bin, free_yaw=True)}")
        q_bin = r.q
        T_bin = self.arm.forward(q_bin)
        T_bin[:3, 3] = p_bin
        Q_rel = self._line(T_bin, p_rel, q_bin, "bin_to_release")

        prof = p.profile
        segments = (
            self.joint_segments.plan(q_start, q_pre, prof, SEGMENTS[0]),
            self._time_line(Q_down, p.pregrasp_height_m, SEGMENTS[1]),
            self._time_line(Q_up, p.lift_height_m, SEGMENTS[2]),
            self.joint_segments.plan(q_lift, q_bin, prof, SEGMENTS[3]),
            self._time_line(Q_rel, p.bin_height_m - p.release_height_m, SEGMENTS[4]),
        )
        self._check_clearance(segments, (Q_down, Q_up, Q_rel), g, obstacles)
        key = np.array([self.arm.forward(q_start)[:3, 3], T_pre[:3, 3], g, p_lift, p_bin, p_rel])
        return PickPlacePlan(candidate.id, bin_spec.name, segments, key)

    def check_bins(self, bins: Sequence[BinSpec]) -> list[str]:
        """One line per bin the arm cannot serve (above it, and down to the release height)."""
        p = self.p
        problems = []
        seed = self.camera_configuration()
        for b in bins:
            base = np.asarray(b.position_base, dtype=float)
            T_bin = np.eye(4)
            T_bin[:3, 3], T_bin[:3, 2] = base + UP * p.bin_height_m, -UP
            r = self.ik.solve(T_bin, seed, free_yaw=True)
            if not r.ok:
                problems.append(f"bins.{b.name}: {self.ik.diagnose(T_bin, seed, free_yaw=True)}")
                continue
            T_bin = self.arm.forward(r.q)
            T_bin[:3, 3] = base + UP * p.bin_height_m
            try:
                self._line(T_bin, base + UP * p.release_height_m, r.q, "bin_to_release")
            except PlanningError as exc:
                problems.append(f"bins.{b.name}: cannot lower into it: {exc}")
        return problems

    def _line(self, T0: np.ndarray, p1: np.ndarray, q0: np.ndarray, label: str) -> np.ndarray:
        poses = line_poses(T0, np.asarray(p1, dtype=float), self.p.line_step_m)
        return solve_line(
            self.ik, poses, q0, max_joint_step=self.p.max_joint_step_rad, max_iters=self.p.ik_line_iters, label=label
        )

    def _time_line(self, Q: np.ndarray, length: float, label: str) -> Trajectory:
        p = self.p
        return time_line(
            Q,
            length,
            self.limits,
            cartesian_speed=p.cartesian_speed_m_s,
            cartesian_acc=p.cartesian_acc_m_s2,
            dt=p.dt_s,
            joint_names=self.joint_names,
            label=label,
            profile=p.profile,
        )

    # ------------------------------------------------------------------ feasibility

    def _check_workspace(self, g: np.ndarray) -> None:
        p = self.p
        if g[2] < p.table_z_m:
            raise PlanningError(f"below the table: grasp point z = {g[2]:.3f} m < table {p.table_z_m:.3f} m")
        r = float(np.hypot(g[0], g[1]))
        lo, hi = p.workspace_radius_m
        if not lo <= r <= hi:
            raise PlanningError(
                f"out of reach: grasp point {r:.3f} m from the base axis (workspace {lo:.2f}..{hi:.2f} m)"
            )
        if g[2] > p.table_z_m + p.workspace_z_max_m:
            raise PlanningError(
                f"out of reach: grasp point {g[2] - p.table_z_m:.3f} m above the table "
                f"(workspace up to {p.workspace_z_max_m:.2f} m)"
            )

    def _static_obstacles(self) -> list[Obstacle]:
        return [o for walls in self._bins.values() for o in walls]

    def _obstacles(self, bin_spec: BinSpec, others: Sequence[Candidate], target: Candidate) -> list[Obstacle]:
        p = self.p
        obstacles = self._static_obstacles()
        if bin_spec.name not in self._bins:
            obstacles += bin_obstacles(bin_spec, bin_spec.size_m, bin_spec.wall_m)
        for c in others:
            if c is target or c.id == target.id:
                continue
            if not np.all(np.isfinite(np.asarray(c.position_base, dtype=float))):
                continue
            obstacles.append(object_obstacle(c, p.table_z_m, p.object_radius_m, p.object_height_m))
        return obstacles

    def _check_clearance(
        self,
        segments: tuple[Trajectory, ...],
        lines: tuple[np.ndarray, np.ndarray, np.ndarray],
        g: np.ndarray,
        obstacles: list[Obstacle],
    ) -> None:
        p = self.p
        # The first segment may leave a start pose that is already closer than d_min to something.
        first = segments[0].q[_subsample(segments[0].q, p.check_step_rad)]
        near_grasp = lambda Q: self.arm.tool_poses(Q)[:, 2, 3] - g[2] < p.grasp_zone_m  # noqa: E731
        parts = (
            (SEGMENTS[0], first, None),
            (SEGMENTS[1], lines[0], near_grasp(lines[0])),
            (SEGMENTS[2], lines[1], near_grasp(lines[1])),
            (SEGMENTS[3], segments[3].q[_subsample(segments[3].q, p.check_step_rad)], None),
            (SEGMENTS[4], lines[2], None),
        )
        labels = [(name, k / max(len(Q) - 1, 1)) for name, Q, _ in parts for k in range(len(Q))]
        exempt = np.concatenate([np.zeros(len(Q), dtype=bool) if ex is None else ex for _, Q, ex in parts])
        v = self.checker.first_violation(
            np.concatenate([Q for _, Q, _ in parts]), obstacles, p.d_min_m, table_exempt=exempt, leaving=len(first)
        )
        if v is not None:
            name, frac = labels[v.index]
            raise PlanningError(self._collision_message(v, name, frac))

    def _joint_path_collision(self, traj: Trajectory, obstacles: list[Obstacle], label: str) -> str | None:
        idx = _subsample(traj.q, self.p.check_step_rad)  # idx[0] == 0: the start itself
        v = self.checker.first_violation(traj.q[idx], obstacles, self.p.d_min_m, leaving=len(idx))
        if v is None:
            return None
        return self._collision_message(v, label, idx[v.index] / max(len(traj.q) - 1, 1))

    def _collision_message(self, v: Violation, segment: str, fraction: float) -> str:
        what = "penetrates" if v.clearance_m < 0 else f"is {v.clearance_m * 1e3:.1f} mm from"
        return (
            f"collision with {v.obstacle}: {v.link} {what} it on {segment} at {100 * fraction:.0f}% "
            f"(clearance required {v.threshold_m * 1e3:.1f} mm)"
        )

    # ------------------------------------------------------------------ seeds

    def _grasp_variants(self, G: np.ndarray, q_start: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """G and G turned by π about the tool axis with their IK seeds, the better first:
        wrist angle inside the limits (with margin), then nearest the current one."""
        flipped = G.copy()
        flipped[:3, :3] = G[:3, :3] @ _FLIP
        out = []
        for T in (G, flipped):
            seed = self._seed_for(T)
            margin = min(seed[-1] - self.arm.lower[-1], self.arm.upper[-1] - seed[-1])
            out.append(((margin < 0.3, abs(seed[-1] - q_start[-1])), T, seed))
        out.sort(key=lambda item: item[0])
        return [(T, seed) for _, T, seed in out]

    def _seed_for(self, T: np.ndarray) -> np.ndarray:
        """The seed configuration turned toward T's azimuth, the last joint turned toward its yaw."""
        seed = self._seed.copy()
        seed[0] = self._clip_angle(0, seed[0] + np.arctan2(T[1, 3], T[0, 3]))
        R = self.arm.forward(seed)[:3, :3]
        wz = self.arm.jacobian(seed)[5, -1]  # yaw rate of the tool per unit of the last joint
        if abs(wz) > 0.5 and abs(T[2, 2]) > 0.5:
            yaw_now = np.arctan2(R[1, 0], R[0, 0])
            yaw_goal = np.arctan2(T[1, 0], T[0, 0])
            seed[-1] = self._clip_angle(self.arm.dof - 1, seed[-1] + _wrap(yaw_goal - yaw_now) / wz)
        return seed

    def _turned_toward(self, q: np.ndarray, p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
        """q with its first joint turned by the azimuth from p_from to p_to (the bin-pose seed)."""
        out = q.copy()
        turn = _wrap(np.arctan2(p_to[1], p_to[0]) - np.arctan2(p_from[1], p_from[0]))
        out[0] = self._clip_angle(0, q[0] + turn)
        return out

    def _clip_angle(self, j: int, a: float) -> float:
        """a, or a ± 2π, inside joint j's limits; clipped when none is."""
        lo, hi = self.arm.lower[j], self.arm.upper[j]
        for cand in (a, a - 2 * np.pi, a + 2 * np.pi):
            if lo <= cand <= hi:
                return float(cand)
        return float(np.clip(a, lo, hi))

    def _q(self, q: Any) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.arm.dof,):
            raise ValueError(f"a configuration of this arm has {self.arm.dof} joints {self.joint_names}, got {q.size}")
        return q


def make_arm_planner(params: ArmPlannerParams, build: BuildContext) -> ArmPlanner:
    """Registry factory: the cell's robot section and bins complete the parameters.

    URDF: params.urdf, else the cell's robot.urdf, else the pybullet_data Panda (a
    relative path is relative to the cell file). camera_q: the cell's robot.camera_q
    when set. tool_frame: the cell's robot.tool_frame when params leave it unset."""
    robot = build.mission.cell.robot
    urdf = params.urdf or robot.urdf
    path = build.resolve_path(urdf) if urdf else None
    if robot.tool_frame and "tool_frame" not in params.model_fields_set:
        params = params.model_copy(update={"tool_frame": robot.tool_frame})
    return ArmPlanner(params, urdf=path, bins=build.bins, camera_q=robot.camera_q)
