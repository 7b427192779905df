"""Joint-space segments (quintic, ruckig) and Cartesian line timing (src/pickfsm/planning/segments.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pickfsm.planning.params import PANDA_A_MAX, PANDA_J_MAX, PANDA_JOINTS, PANDA_V_MAX
from pickfsm.planning.segments import (
    CubicSpline,
    JointLimits,
    JointSegmentPlanner,
    line_poses,
    quintic_time,
    time_line,
)
from pickfsm.types import Trajectory

LIMITS = JointLimits(np.array(PANDA_V_MAX) * 0.3, np.array(PANDA_A_MAX) * 0.3, np.array(PANDA_J_MAX) * 0.3)
DT = 0.01


@pytest.fixture(scope="module")
def planner() -> JointSegmentPlanner:
    return JointSegmentPlanner(PANDA_JOINTS, LIMITS, DT)


def moves(n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q0 = rng.uniform(-1.5, 1.5, 7)
        scale = rng.choice([0.01, 0.2, 1.0, 2.5])  # tiny (acceleration/jerk bound) to long (velocity bound)
        out.append((q0, q0 + rng.uniform(-1.0, 1.0, 7) * scale))
    return out


def assert_within(traj: Trajectory, limits: JointLimits, *, jerk: bool) -> None:
    eps = 1e-6
    assert np.all(np.abs(traj.qd) <= limits.velocity * (1 + eps) + eps)
    assert np.all(np.abs(traj.qdd) <= limits.acceleration * (1 + eps) + eps)
    if jerk and len(traj.t) > 2:
        # The mean jerk over a sample period cannot exceed the peak.
        j = np.diff(traj.qdd, axis=0) / np.diff(traj.t)[:, None]
        assert np.all(np.abs(j) <= limits.jerk * (1 + 1e-3))


def assert_rest_to_rest(traj: Trajectory, q0: np.ndarray, q1: np.ndarray) -> None:
    assert np.allclose(traj.q[0], q0, atol=1e-9) and np.allclose(traj.q[-1], q1, atol=1e-9)
    for end in (0, -1):
        assert np.allclose(traj.qd[end], 0.0, atol=1e-9) and np.allclose(traj.qdd[end], 0.0, atol=1e-6)


def assert_continuous(traj: Trajectory, limits: JointLimits) -> None:
    """Consecutive samples are no further apart than the limits allow over one period."""
    dt = np.diff(traj.t)[:, None]
    assert np.all(np.abs(np.diff(traj.q, axis=0)) <= limits.velocity * dt * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(np.diff(traj.qd, axis=0)) <= limits.acceleration * dt * (1 + 1e-6) + 1e-12)


def test_quintic_segments_are_rest_to_rest_within_the_limits(planner: JointSegmentPlanner) -> None:
    for q0, q1 in moves(30):
        traj = planner.plan(q0, q1, "quintic", "m")
        assert_rest_to_rest(traj, q0, q1)
        assert_within(traj, LIMITS, jerk=True)
        assert_continuous(traj, LIMITS)
        # The synchronised quintic is as short as its most constrained joint allows.
        assert traj.duration == pytest.approx(quintic_time(q1 - q0, LIMITS), abs=1e-12)
        peak_v = np.abs(traj.qd).max(axis=0) / LIMITS.velocity
        peak_a = np.abs(traj.qdd).max(axis=0) / LIMITS.acceleration
        assert max(peak_v.max(), peak_a.max()) > 0.95 or traj.duration == pytest.approx(
            np.cbrt(60 * np.abs(q1 - q0) / LIMITS.jerk).max()
        )


def test_quintic_duration_honours_the_jerk_limit_too() -> None:
    tight = JointLimits(np.full(1, 10.0), np.full(1, 100.0), np.full(1, 1.0))
    T = quintic_time(np.array([0.1]), tight)
    assert T == pytest.approx(np.cbrt(60 * 0.1 / 1.0))


def test_ruckig_is_never_slower_than_the_quintic_and_honours_the_limits(planner: JointSegmentPlanner) -> None:
    for q0, q1 in moves(30, seed=1):
        quintic = planner.plan(q0, q1, "quintic", "m")
        fast = planner.plan(q0, q1, "ruckig", "m")
        # Bang-bang acceleration beats the quintic's 10/√3 peak (ratio 2/√(10/√3) ≈ 0.83, a little
        # more under the jerk limit) and cruising at full speed its 15/8 peak velocity (→ 8/15).
        ratio = fast.duration / quintic.duration
        assert ratio < 0.9
        if np.abs(q1 - q0).max() > 1.0:
            assert ratio < 0.7
        assert_rest_to_rest(fast, q0, q1)
        assert_within(fast, LIMITS, jerk=True)
        assert_continuous(fast, LIMITS)


def test_ruckig_follows_the_same_joint_space_line(planner: JointSegmentPlanner) -> None:
    q0, q1 = np.zeros(7), np.array([1.2, -0.4, 0.3, -0.9, 0.2, 0.6, -1.0])
    traj = planner.plan(q0, q1, "ruckig", "m")
    lam = (traj.q - q0) @ (q1 - q0) / ((q1 - q0) @ (q1 - q0))
    assert np.allclose(traj.q, q0 + lam[:, None] * (q1 - q0), atol=1e-6)
    assert np.all(np.diff(lam) >= -1e-9)


def test_no_motion_is_a_single_sample(planner: JointSegmentPlanner) -> None:
    q = np.full(7, 0.3)
    for profile in ("quintic", "ruckig"):
        traj = planner.plan(q, q, profile, "hold")
        assert traj.duration == 0.0 and np.allclose(traj.q, q) and traj.label == "hold"


def test_spline_interpolates_and_differentiates() -> None:
    s_knots = np.linspace(0.0, 0.2, 21)
    Y = np.stack([np.sin(5 * s_knots), s_knots**2, 3 * s_knots], axis=1)
    spline = CubicSpline(Y, 0.2)
    y, dy, _ = spline(s_knots)
    assert np.allclose(y, Y, atol=1e-12)
    s = np.linspace(0.0, 0.2, 301)
    y, dy, ddy = spline(s)
    assert np.allclose(y[:, 0], np.sin(5 * s), atol=1e-5)
    assert np.allclose(dy[:, 2], 3.0, atol=1e-9) and np.allclose(ddy[:, 2], 0.0, atol=1e-7)
    assert np.allclose(dy[:, 0], 5 * np.cos(5 * s), atol=1e-3)
    assert np.allclose(ddy[:, 1], 2.0, atol=1e-6)  # a parabola is reproduced exactly


def test_line_poses_sample_a_straight_line_at_fixed_orientation() -> None:
    T0 = np.eye(4)
    T0[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T0[:3, 3] = [0.5, 0.1, 0.106]
    poses = line_poses(T0, np.array([0.5, 0.1, 0.006]), 0.005)
    assert len(poses) == 21
    assert np.allclose(poses[:, :3, :3], T0[:3, :3])
    assert np.allclose(np.diff(poses[:, 2, 3]), -0.005) and np.allclose(poses[:, :2, 3], [0.5, 0.1])


def test_time_line_respects_cartesian_and_joint_limits() -> None:
    # A line whose joint path is q(s) = q0 + s·k: speed bound by v_cart or by the joints.
    k = np.array([4.0, 0.0, -2.0, 0.0, 0.0, 1.0, 0.0])  # rad per metre
    length = 0.12
    Q = np.linspace(0.0, length, 25)[:, None] * k
    for v_cart in (0.05, 0.5):
        traj = time_line(
            Q, length, LIMITS, cartesian_speed=v_cart, cartesian_acc=0.5, dt=DT, joint_names=PANDA_JOINTS, label="line"
        )
        assert_rest_to_rest(traj, Q[0], Q[-1])
        assert_within(traj, LIMITS, jerk=False)
        assert_continuous(traj, LIMITS)
        s_dot = traj.qd[:, 0] / k[0]
        assert np.abs(s_dot).max() <= v_cart * (1 + 1e-9)
        assert np.allclose(traj.q, (traj.q[:, :1] / k[0]) * k, atol=1e-9)  # stays on the path


@pytest.mark.parametrize("bend", [0.0, 60.0])
def test_ruckig_line_timing_is_shorter_within_the_same_limits(bend: float) -> None:
    # q(s) = s·k + s²·c: a straight joint path, or one whose curvature loads the accelerations.
    k = np.array([4.0, 0.0, -2.0, 0.0, 0.0, 1.0, 0.0])  # rad per metre
    c = bend * np.array([1.0, 0.5, 0.0, -1.0, 0.0, 0.0, 0.0])  # rad per metre²
    length = 0.19
    s = np.linspace(0.0, length, 39)[:, None]
    Q = s * k + s**2 * c
    for v_cart, a_cart in ((0.15, 0.5), (0.5, 0.5), (0.05, 5.0)):
        timed = {
            profile: time_line(
                Q,
                length,
                LIMITS,
                cartesian_speed=v_cart,
                cartesian_acc=a_cart,
                dt=DT,
                joint_names=PANDA_JOINTS,
                label="line",
                profile=profile,
            )
            for profile in ("quintic", "ruckig")
        }
        fast = timed["ruckig"]
        assert_rest_to_rest(fast, Q[0], Q[-1])
        assert_within(fast, LIMITS, jerk=False)
        assert_continuous(fast, LIMITS)
        assert fast.duration < 0.9 * timed["quintic"].duration
        # On the path: the path parameter found from joint 6 (linear in s) gives the other joints.
        s_of_t = fast.q[:, 5] / k[5]
        assert np.allclose(fast.q, s_of_t[:, None] * k + s_of_t[:, None] ** 2 * c, atol=1e-6)
        tool_speed = np.abs(fast.qd[:, 5] / k[5])
        assert tool_speed.max() <= v_cart * (1 + 1e-6)
        tool_acc = np.abs(np.diff(fast.qd[:, 5] / k[5])) / DT
        assert tool_acc.max() <= a_cart * (1 + 1e-3)
