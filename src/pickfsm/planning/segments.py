"""The two kinds of motion segment of seed 001 §3.2.3, sampled as Trajectories.

Joint-space segments run rest to rest between two configurations, either as
the paper's quintic (zero boundary velocity and acceleration, all joints
synchronised, the shortest duration under the velocity, acceleration and
jerk limits) or time-optimal and jerk-limited with ruckig. Ruckig is asked
for phase synchronisation, so its path is the same straight line in joint
space as the quintic's; only the timing differs.

Cartesian segments are straight lines of the tool at a fixed orientation:
the line is sampled every `step` metres, each sample is solved by IK
warm-started from the previous one, and consecutive solutions may not
differ by more than a bound (a jump would mean a branch switch, and the
straight line would not be followed in between). The joint samples are
joined by a cubic spline in the path parameter s ∈ [0, L], and s(t)
is the rest-to-rest quintic whose duration respects the Cartesian speed and
acceleration and, through dq/ds and d²q/ds², the joint limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ruckig

from pickfsm.protocols import PlanningError
from pickfsm.types import Trajectory

from .ik import PlacoIK
from .quintic import QUINTIC_PEAK_ACC, QUINTIC_PEAK_VEL, quintic_duration, quintic_scaling, quintic_trajectory

QUINTIC_PEAK_JERK = 60.0  # d³s/dτ³ of the rest-to-rest quintic peaks at τ = 0 and 1


@dataclass(frozen=True)
class JointLimits:
    """Per-joint kinematic limits (rad/s, rad/s², rad/s³)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray


def stationary(q: np.ndarray, joint_names: tuple[str, ...], label: str) -> Trajectory:
    """A zero-duration segment holding q."""
    z = np.zeros((1, len(q)))
    return Trajectory(joint_names, np.zeros(1), np.asarray(q, dtype=float)[None, :].copy(), z, z.copy(), label)


def quintic_time(dq: np.ndarray, limits: JointLimits) -> float:
    """Shortest synchronised quintic under the velocity, acceleration and jerk limits."""
    t = quintic_duration(dq, limits.velocity, limits.acceleration)
    d = np.abs(np.asarray(dq, dtype=float))
    if np.any(d > 0):
        t = max(t, float(np.max(np.cbrt(QUINTIC_PEAK_JERK * d / limits.jerk))))
    return t


class JointSegmentPlanner:
    """Rest-to-rest joint-space segments with the quintic or the ruckig profile."""

    def __init__(self, joint_names: tuple[str, ...], limits: JointLimits, dt: float) -> None:
        self.joint_names = joint_names
        self.limits = limits
        self.dt = dt
        dof = len(joint_names)
        self._otg = ruckig.Ruckig(dof)
        self._inp = ruckig.InputParameter(dof)
        self._inp.max_velocity = limits.velocity.tolist()
        self._inp.max_acceleration = limits.acceleration.tolist()
        self._inp.max_jerk = limits.jerk.tolist()
        self._inp.synchronization = ruckig.Synchronization.Phase
        self._traj = ruckig.Trajectory(dof)

    def quintic(self, q0: np.ndarray, q1: np.ndarray, label: str) -> Trajectory:
        T = quintic_time(q1 - q0, self.limits)
        return quintic_trajectory(q0, q1, T, self.joint_names, dt=self.dt, label=label)

    def ruckig(self, q0: np.ndarray, q1: np.ndarray, label: str) -> Trajectory:
        if not np.any(np.abs(q1 - q0) > 1e-12):
            return stationary(q1, self.joint_names, label)
        inp = self._inp
        inp.current_position = q0.tolist()
        inp.target_position = q1.tolist()
        result = self._otg.calculate(inp, self._traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise PlanningError(f"{label}: ruckig found no trajectory ({result.name})")
        T = float(self._traj.duration)
        n = max(2, int(math.ceil(T / self.dt)) + 1)
        t = np.linspace(0.0, T, n)
        at = self._traj.at_time
        samples = np.array([at(float(ti)) for ti in t])  # (n, 3, dof): position, velocity, acceleration
        q, qd, qdd = samples[:, 0], samples[:, 1], samples[:, 2]
        q[-1], qd[-1], qdd[-1] = q1, 0.0, 0.0
        qd[0], qdd[0] = 0.0, 0.0
        return Trajectory(self.joint_names, t, q, qd, qdd, label)

    def plan(self, q0: np.ndarray, q1: np.ndarray, profile: str, label: str) -> Trajectory:
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        return self.ruckig(q0, q1, label) if profile == "ruckig" else self.quintic(q0, q1, label)


# ----------------------------------------------------------------------- Cartesian lines


def line_poses(T_start: np.ndarray, p_end: np.ndarray, step: float) -> np.ndarray:
    """Tool poses (n, 4, 4) along the straight line from T_start to p_end, orientation fixed."""
    p0 = T_start[:3, 3]
    length = float(np.linalg.norm(p_end - p0))
    n = max(2, int(math.ceil(length / step - 1e-9)) + 1)
    lam = np.linspace(0.0, 1.0, n)
    poses = np.repeat(T_start[None, :, :], n, axis=0)
    poses[:, :3, 3] = p0 + lam[:, None] * (p_end - p0)
    return poses


def solve_line(
    ik: PlacoIK,
    poses: np.ndarray,
    q_start: np.ndarray,
    *,
    max_joint_step: float,
    max_iters: int,
    label: str,
) -> np.ndarray:
    """Joint samples (n, dof) along `poses`, poses[0] being reached at q_start.

    Each sample is warm-started from the previous one; raises PlanningError
    (saying where and why) when a sample has no IK solution or the joints jump."""
    Q = np.empty((len(poses), len(q_start)))
    Q[0] = q_start
    for k in range(1, len(poses)):
        r = ik.solve(poses[k], Q[k - 1], max_iters=max_iters)
        where = f"{label}: sample {k}/{len(poses) - 1} at z = {poses[k][2, 3]:.3f} m"
        if not r.ok:
            raise PlanningError(f"{where}: {ik.diagnose(poses[k], Q[k - 1])}")
        jump = np.abs(r.q - Q[k - 1])
        j = int(np.argmax(jump))
        if jump[j] > max_joint_step:
            raise PlanningError(
                f"{where}: joint jump of {jump[j]:.3f} rad on {ik.arm.joint_names[j]} "
                f"(continuity bound {max_joint_step} rad)"
            )
        Q[k] = r.q
    return Q


class CubicSpline:
    """y(s) through uniformly spaced knots, C², "not-a-knot" ends (the first and last two
    intervals share one cubic, so the ends carry the path's real curvature); vector valued."""

    def __init__(self, Y: np.ndarray, length: float) -> None:
        self.Y = np.asarray(Y, dtype=float)
        n = len(self.Y)
        self.h = h = length / (n - 1)
        M = np.zeros_like(self.Y)  # second derivatives at the knots
        if n == 3:  # one parabola
            M[:] = (self.Y[2] - 2.0 * self.Y[1] + self.Y[0]) / h**2
        elif n > 3:
            A = np.zeros((n, n))
            rhs = np.zeros_like(self.Y)
            i = np.arange(1, n - 1)
            A[i, i - 1], A[i, i], A[i, i + 1] = 1.0, 4.0, 1.0
            rhs[1:-1] = 6.0 / h**2 * (self.Y[2:] - 2.0 * self.Y[1:-1] + self.Y[:-2])
            A[0, :3] = (1.0, -2.0, 1.0)  # third derivative continuous at knot 1
            A[-1, -3:] = (1.0, -2.0, 1.0)  # and at knot n-2
            M = np.linalg.solve(A, rhs)
        self.M = M

    def __call__(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y, dy/ds, d²y/ds² at path parameters s (m,)."""
        h, Y, M = self.h, self.Y, self.M
        i = np.clip((np.asarray(s) / h).astype(int), 0, len(Y) - 2)
        a = (i + 1) * h - s  # distance to the right knot
        b = s - i * h  # distance to the left knot
        a2, b2 = a[:, None], b[:, None]
        Mi, Mj, Yi, Yj = M[i], M[i + 1], Y[i], Y[i + 1]
        y = (Mi * a2**3 + Mj * b2**3) / (6 * h) + (Yi / h - Mi * h / 6) * a2 + (Yj / h - Mj * h / 6) * b2
        dy = (-Mi * a2**2 + Mj * b2**2) / (2 * h) + (Yj - Yi) / h - (Mj - Mi) * h / 6
        ddy = (Mi * a2 + Mj * b2) / h
        return y, dy, ddy


def time_line(
    Q: np.ndarray,
    length: float,
    limits: JointLimits,
    *,
    cartesian_speed: float,
    cartesian_acc: float,
    dt: float,
    joint_names: tuple[str, ...],
    label: str,
    profile: str = "quintic",
) -> Trajectory:
    """Time-parameterise the joint samples Q of a straight line of `length` metres: s(t) the
    rest-to-rest quintic, or (profile "ruckig") ruckig's time-optimal jerk-limited profile, both
    under the Cartesian speed and acceleration and, through dq/ds and d²q/ds², the joint limits."""
    if length <= 1e-9:
        return stationary(Q[-1], joint_names, label)
    spline = CubicSpline(Q, length)
    # |dq/ds| and |d²q/ds²| over the path (d²q/ds² is piecewise linear: its extremes are at knots).
    s_fine = np.linspace(0.0, length, 8 * (len(Q) - 1) + 1)
    _, d1, d2 = spline(s_fine)
    d1, d2 = np.abs(d1).max(axis=0), np.abs(d2).max(axis=0)
    timing = _ruckig_path if profile == "ruckig" else _quintic_path
    t, s, sd, sdd = timing(length, d1, d2, limits, cartesian_speed, cartesian_acc, dt, label)
    q, dq, ddq = spline(s)
    q[0], q[-1] = Q[0], Q[-1]
    qd = dq * sd[:, None]
    qdd = ddq * sd[:, None] ** 2 + dq * sdd[:, None]
    return Trajectory(joint_names, t, q, qd, qdd, label)


PathTiming = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # t, s, ds/dt, d²s/dt²
LINE_MARGIN = 1.02  # the fine grid only samples dq/ds: 2 % in hand


def _quintic_path(
    L: float, d1: np.ndarray, d2: np.ndarray, limits: JointLimits, v_cart: float, a_cart: float, dt: float, label: str
) -> PathTiming:
    t_vel = QUINTIC_PEAK_VEL * L * max(1.0 / v_cart, float(np.max(d1 / limits.velocity)))
    t_acc_cart = math.sqrt(QUINTIC_PEAK_ACC * L / a_cart)
    # q̈ = q''·ṡ² + q'·s̈ with |ṡ| ≤ 15/8·L/T and |s̈| ≤ 10/√3·L/T².
    need = (d2 * (QUINTIC_PEAK_VEL * L) ** 2 + d1 * QUINTIC_PEAK_ACC * L) / limits.acceleration
    t_acc_joint = float(np.sqrt(np.max(need)))
    T = LINE_MARGIN * max(t_vel, t_acc_cart, t_acc_joint)
    t = np.linspace(0.0, T, max(2, int(math.ceil(T / dt)) + 1))
    sig, dsig, ddsig = quintic_scaling(t / T)
    return t, L * sig, L * dsig / T, L * ddsig / T**2


def _ruckig_path(
    L: float, d1: np.ndarray, d2: np.ndarray, limits: JointLimits, v_cart: float, a_cart: float, dt: float, label: str
) -> PathTiming:
    """s(t) by ruckig under path limits that keep every joint within its own (q̈ = q''·ṡ² + q'·s̈):
    ṡ by the speeds and by half of each joint's acceleration for the curvature term, s̈ by what
    is left, the jerk through q' only (the quintic's timing leaves the joint jerk out altogether)."""
    moving, curved = d1 > 1e-12, d2 > 1e-12
    v = min(v_cart, float(np.min(limits.velocity[moving] / d1[moving]))) if moving.any() else v_cart
    if curved.any():
        v = min(v, float(np.min(np.sqrt(0.5 * limits.acceleration[curved] / d2[curved]))))
    room = limits.acceleration - d2 * v * v
    a = min(a_cart, float(np.min(room[moving] / d1[moving]))) if moving.any() else a_cart
    jerk = float(np.min(limits.jerk[moving] / d1[moving])) if moving.any() else 1e6
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.target_position = [0.0], [L]
    inp.max_velocity, inp.max_acceleration = [v / LINE_MARGIN], [a / LINE_MARGIN**2]
    inp.max_jerk = [jerk / LINE_MARGIN**3]
    if otg.calculate(inp, traj) not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise PlanningError(f"{label}: ruckig found no timing for the {L:.3f} m line")
    T = float(traj.duration)
    t = np.linspace(0.0, T, max(2, int(math.ceil(T / dt)) + 1))
    samples = np.array([[x[0] for x in traj.at_time(float(ti))] for ti in t])  # position, velocity, acceleration
    samples[0], samples[-1] = (0.0, 0.0, 0.0), (L, 0.0, 0.0)
    return t, np.clip(samples[:, 0], 0.0, L), samples[:, 1], samples[:, 2]
