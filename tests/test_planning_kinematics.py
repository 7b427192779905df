"""The arm model (Pinocchio FK, Jacobians, batch FK) and placo IK (src/pickfsm/planning/)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pickfsm.perception.table_plane import grasp_pose
from pickfsm.planning.ik import PlacoIK, rotation_error
from pickfsm.planning.kinematics import PANDA_JOINTS, PANDA_READY, ArmModel

READY = np.array(PANDA_READY)


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel()


@pytest.fixture(scope="module")
def ik(arm: ArmModel) -> PlacoIK:
    return PlacoIK(arm)


def near_ready(arm: ArmModel, rng: np.random.Generator, spread: float = 0.4) -> np.ndarray:
    return np.clip(READY + rng.normal(0.0, spread, 7), arm.lower, arm.upper)


def test_panda_model_loads_with_its_collision_meshes(arm: ArmModel) -> None:
    assert arm.joint_names == PANDA_JOINTS and arm.dof == 7
    assert arm.locked_values == {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}
    links = {b.link for b in arm.bodies}
    assert {"panda_link0", "panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger"} <= links
    assert all(len(b.vertices) >= 8 and b.sphere_radius > 0 for b in arm.bodies)
    # The .obj hulls, not placeholders: the hand is about 0.2 m across its fingers' axis.
    hand = next(b for b in arm.bodies if b.link == "panda_hand")
    assert 0.18 < np.ptp(hand.vertices, axis=0).max() < 0.25


def test_ready_pose_points_the_tool_down(arm: ArmModel) -> None:
    T = arm.forward(READY)
    assert T[:3, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999
    assert np.allclose(T[:3, 3], [0.307, 0.0, 0.485], atol=2e-3)
    # Tool 0.105 m beyond the flange along its own z.
    F = arm.forward(READY, "panda_link8")
    assert np.allclose(np.linalg.inv(F) @ T[:, 3], [0, 0, 0.105, 1], atol=1e-9)


def test_batch_fk_matches_pinocchio(arm: ArmModel) -> None:
    rng = np.random.default_rng(3)
    Q = rng.uniform(arm.lower, arm.upper, size=(25, 7))
    tools = arm.tool_poses(Q)
    bodies = arm.body_poses(Q)
    import pinocchio as pin

    gdata = pin.GeometryData(arm.geom_model)
    for q, T, B in zip(Q, tools, bodies, strict=True):
        assert np.allclose(T, arm.forward(q), atol=1e-12)
        pin.updateGeometryPlacements(arm.model, arm.data, arm.geom_model, gdata, q)
        for k in range(len(arm.bodies)):
            assert np.allclose(B[k], gdata.oMg[k].homogeneous, atol=1e-12)


def test_jacobian_matches_finite_differences(arm: ArmModel) -> None:
    q = near_ready(arm, np.random.default_rng(5))
    J = arm.jacobian(q)
    T0 = arm.forward(q)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        T1 = arm.forward(q + dq)
        assert np.allclose((T1[:3, 3] - T0[:3, 3]) / h, J[:3, j], atol=1e-5)
        dR = (T1[:3, :3] - T0[:3, :3]) / h @ T0[:3, :3].T  # skew(ω)
        assert np.allclose([dR[2, 1], dR[0, 2], dR[1, 0]], J[3:, j], atol=1e-5)


def test_ik_round_trips_on_random_reachable_poses(arm: ArmModel, ik: PlacoIK) -> None:
    rng = np.random.default_rng(11)
    for _ in range(40):
        q_true = near_ready(arm, rng)
        T = arm.forward(q_true)
        r = ik.solve(T, READY)
        assert r.ok, r.reason
        assert r.pos_err_m <= ik.tol_pos and r.rot_err_rad <= ik.tol_rot
        T_back = arm.forward(r.q)
        assert np.linalg.norm(T_back[:3, 3] - T[:3, 3]) <= ik.tol_pos + 1e-9
        assert rotation_error(T_back[:3, :3], T[:3, :3]) <= ik.tol_rot + 1e-9
        assert arm.within_limits(r.q, tol=1e-6)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-0.9, 0.9), y=st.floats(-0.9, 0.9), z=st.floats(-0.1, 0.9), psi=st.floats(-np.pi, np.pi))
def test_ik_never_returns_a_wrong_answer(arm: ArmModel, ik: PlacoIK, x: float, y: float, z: float, psi: float) -> None:
    T = grasp_pose(np.array([x, y, z]), psi)
    r = ik.solve(T, READY)
    T_got = arm.forward(r.q)
    err_p = float(np.linalg.norm(T_got[:3, 3] - T[:3, 3]))
    err_r = rotation_error(T_got[:3, :3], T[:3, :3])
    assert np.isclose(r.pos_err_m, err_p, atol=1e-9) and np.isclose(r.rot_err_rad, err_r, atol=1e-7)
    if r.ok:
        assert err_p <= ik.tol_pos and err_r <= ik.tol_rot and arm.within_limits(r.q, tol=1e-6)
    else:
        assert r.reason and (err_p > ik.tol_pos or err_r > ik.tol_rot or r.limit_violations)


def test_ik_of_an_unreachable_pose_fails_with_its_residual(ik: PlacoIK) -> None:
    T = grasp_pose(np.array([1.2, 0.0, 0.3]), 0.0)
    r = ik.solve(T, READY)
    assert not r.ok
    assert r.pos_err_m > 0.1 and "did not converge" in r.reason
    assert "mm" in r.describe()
    why = ik.diagnose(T, READY)
    assert why.startswith("unreachable") and "mm" in why


def test_ik_tells_a_joint_limit_from_out_of_reach(ik: PlacoIK) -> None:
    # Right beside the base the elbow would have to fold past panda_joint4's limit.
    T = grasp_pose(np.array([0.15, 0.0, 0.006]), 0.0)
    assert not ik.solve(T, READY).ok
    why = ik.diagnose(T, READY)
    assert why.startswith("joint limit") and "panda_joint4" in why


def test_free_yaw_ik_constrains_only_the_tool_axis(arm: ArmModel, ik: PlacoIK) -> None:
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.4, 0.25]
    T[:3, 2] = [0.0, 0.0, -1.0]  # the other columns are ignored
    seed = READY.copy()
    seed[0] = np.arctan2(0.4, 0.3)
    r = ik.solve(T, seed, free_yaw=True)
    assert r.ok, r.reason
    got = arm.forward(r.q)
    assert np.linalg.norm(got[:3, 3] - T[:3, 3]) <= ik.tol_pos
    assert got[:3, 2] @ T[:3, 2] > np.cos(ik.tol_rot)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"urdf": "/no/such/arm.urdf"}, "does not exist"),
        ({"tool_frame": "no_such_frame"}, "unknown frame 'no_such_frame'"),
        ({"flange_frame": "flange"}, "unknown frame 'flange'"),
        ({"joint_names": ("panda_joint1", "elbow")}, "unknown joint"),
        ({"locked_joints": {"gripper": 0.0}}, "cannot lock unknown joint"),
    ],
)
def test_bad_model_arguments_are_clear_value_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ArmModel(**kwargs)
