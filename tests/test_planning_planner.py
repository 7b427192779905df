"""The URDF-arm planner: five segments, feasibility with reasons, retreat, registry (src/pickfsm/planning/)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from pickfsm.perception.table_plane import grasp_pose
from pickfsm.planning import ArmPlannerParams, register
from pickfsm.planning.ik import rotation_error
from pickfsm.planning.planner import ArmPlanner
from pickfsm.protocols import MotionPlanner, PlanningError
from pickfsm.registry import Registry
from pickfsm.selection import OptimizationParams, OptimizationSelector, interference_risk, localisation_uncertainty
from pickfsm.types import KEY_POSES, SEGMENTS, BinSpec, Candidate, Detection, PickPlacePlan

BINS = (
    BinSpec("small_bolts", np.array([0.15, 0.42, 0.0]), ("M6",)),
    BinSpec("large_bolts", np.array([0.15, -0.42, 0.0]), ("M8",)),
)
CARTESIAN = ("pregrasp_to_grasp", "grasp_to_lift", "bin_to_release")
JOINT = ("cam_to_pregrasp", "lift_to_bin")


def candidate(
    i: int,
    x: float,
    y: float,
    psi: float = 0.3,
    z: float = 0.006,
    size: tuple[float, float] = (0.04, 0.012),
    score: float = 0.9,
) -> Candidate:
    p = np.array([x, y, z])
    return Candidate(
        i, Detection("M6", score, (100.0, 100.0, 30.0, 12.0)), p, psi, grasp_pose(p, psi), "M6", size_m=size
    )


@pytest.fixture(scope="module")
def planners() -> dict[str, ArmPlanner]:
    quintic = ArmPlanner(bins=BINS)
    return {"quintic": quintic, "ruckig": ArmPlanner(ArmPlannerParams(profile="ruckig"), bins=BINS)}


@pytest.fixture(scope="module")
def planner(planners: dict[str, ArmPlanner]) -> ArmPlanner:
    return planners["quintic"]


@pytest.fixture(scope="module")
def plans(planners: dict[str, ArmPlanner]) -> dict[str, PickPlacePlan]:
    c, others = candidate(0, 0.5, 0.1), [candidate(1, 0.40, 0.04), candidate(2, 0.55, -0.06, psi=1.2)]
    return {k: p.plan_pick_place(p.camera_configuration(), c, BINS[0], others) for k, p in planners.items()}


def assert_same_grasp(T: np.ndarray, G: np.ndarray, tol_rad: float) -> None:
    """T equals G or G turned by π about the tool axis (the gripper is symmetric)."""
    flipped = G.copy()
    flipped[:3, :3] = G[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    assert min(rotation_error(T[:3, :3], G[:3, :3]), rotation_error(T[:3, :3], flipped[:3, :3])) <= tol_rad


def test_it_is_a_motion_planner(planner: ArmPlanner) -> None:
    members = [m for m in vars(MotionPlanner) if not m.startswith("_")] + ["joint_names"]
    assert all(callable(getattr(planner, m)) for m in members if m != "joint_names")
    assert planner.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    # The survey pose looks straight down from 0.35 m above the middle of the table area.
    T = planner.forward(planner.camera_configuration())
    assert np.allclose(T[:3, 3], [0.5, 0.0, 0.35], atol=1e-3) and T[2, 2] < -0.999


@pytest.mark.parametrize("profile", ["quintic", "ruckig"])
def test_a_typical_pick_and_place_plan(
    planners: dict[str, ArmPlanner], plans: dict[str, PickPlacePlan], profile: str
) -> None:
    planner, plan = planners[profile], plans[profile]
    assert plan.candidate_id == 0 and plan.bin_name == "small_bolts"
    assert tuple(s.label for s in plan.segments) == SEGMENTS
    assert plan.key_positions.shape == (len(KEY_POSES), 3)
    key = dict(zip(KEY_POSES, plan.key_positions, strict=True))
    g = np.array([0.5, 0.1, 0.006])
    assert np.allclose(key["cam"], [0.5, 0.0, 0.35], atol=1e-3)
    assert np.allclose(key["pre"], g + [0, 0, 0.10]) and np.allclose(key["grasp"], g)
    assert np.allclose(key["lift"], g + [0, 0, 0.12])
    assert np.allclose(key["bin"], [0.15, 0.42, 0.25]) and np.allclose(key["release"], [0.15, 0.42, 0.06])
    # The sampled motion reaches every key pose: FK of each segment's ends.
    ends = [plan.segments[0].q[0]] + [s.q[-1] for s in plan.segments]
    tol = planner.p.ik_tol_pos_m + 1e-9
    for name, q in zip(KEY_POSES, ends, strict=True):
        assert np.linalg.norm(planner.forward(q)[:3, 3] - key[name]) <= tol, name
    assert_same_grasp(planner.forward(ends[2]), grasp_pose(g, 0.3), np.radians(planner.p.ik_tol_rot_deg))
    assert plan.duration == pytest.approx(sum(s.duration for s in plan.segments))
    assert plan.path_length > 0.9


@pytest.mark.parametrize("profile", ["quintic", "ruckig"])
def test_segments_are_continuous_join_and_respect_the_limits(
    planners: dict[str, ArmPlanner], plans: dict[str, PickPlacePlan], profile: str
) -> None:
    planner, plan = planners[profile], plans[profile]
    lim, arm = planner.limits, planner.arm
    start = planner.camera_configuration()
    assert np.allclose(plan.segments[0].q[0], start)
    for a, b in zip(plan.segments, plan.segments[1:], strict=False):
        assert np.allclose(a.q[-1], b.q[0], atol=1e-12), (a.label, b.label)
        assert np.allclose(a.qd[-1], 0.0) and np.allclose(b.qd[0], 0.0)
    for s in plan.segments:
        dt = np.diff(s.t)[:, None]
        assert np.all(dt > 0) and np.all(dt <= planner.p.dt_s + 1e-12)
        # Position and velocity continuous: no step larger than the limits allow in one period.
        assert np.all(np.abs(np.diff(s.q, axis=0)) <= lim.velocity * dt * (1 + 1e-6)), s.label
        assert np.all(np.abs(np.diff(s.qd, axis=0)) <= lim.acceleration * dt * (1 + 1e-6)), s.label
        assert np.all(np.abs(s.qd) <= lim.velocity * (1 + 1e-6)), s.label
        assert np.all(np.abs(s.qdd) <= lim.acceleration * (1 + 1e-6)), s.label
        assert np.all(s.q >= arm.lower - 1e-9) and np.all(s.q <= arm.upper + 1e-9), s.label
        # qd is the derivative of q (trapezoid integration reproduces q).
        q_int = s.q[0] + np.concatenate([[np.zeros(7)], np.cumsum(0.5 * (s.qd[1:] + s.qd[:-1]) * dt, axis=0)])
        assert np.abs(q_int - s.q).max() < 2e-3, s.label


@pytest.mark.parametrize("profile", ["quintic", "ruckig"])
def test_cartesian_segments_are_straight_and_vertical(
    planners: dict[str, ArmPlanner], plans: dict[str, PickPlacePlan], profile: str
) -> None:
    planner, plan = planners[profile], plans[profile]
    for name in CARTESIAN:
        s = plan.segment(name)
        T = planner.arm.tool_poses(s.q)
        p = T[:, :3, 3]
        # Every sample (IK knots and the spline between them) within 1 mm of the vertical line.
        assert np.abs(p[:, :2] - p[0, :2]).max() < 1e-3, name
        z = p[:, 2]
        assert np.all(np.diff(z) <= 1e-6) or np.all(np.diff(z) >= -1e-6), name  # monotone
        # And at a fixed orientation.
        assert max(rotation_error(R, T[0, :3, :3]) for R in T[:, :3, :3]) < np.radians(0.2), name
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(s.t)
        assert speed.max() <= planner.p.cartesian_speed_m_s * 1.01, name


def test_ruckig_shortens_every_segment_on_the_same_paths(plans: dict[str, PickPlacePlan]) -> None:
    q, r = plans["quintic"], plans["ruckig"]
    for name in JOINT + CARTESIAN:
        assert r.segment(name).duration < 0.9 * q.segment(name).duration, name
        assert np.allclose(r.segment(name).q[-1], q.segment(name).q[-1], atol=1e-9)
    assert r.duration < 0.75 * q.duration and r.path_length == pytest.approx(q.path_length, rel=1e-3)


def test_symmetric_grasp_picks_the_wrist_angle_nearer_the_current_one(planner: ArmPlanner) -> None:
    start = planner.camera_configuration()
    for psi in (0.2, 0.2 + np.pi, -2.9):
        plan = planner.plan_pick_place(start, candidate(0, 0.5, -0.1, psi=psi), BINS[1])
        q_grasp = plan.segment("pregrasp_to_grasp").q[-1]
        assert abs(q_grasp[6] - start[6]) <= np.pi / 2 + 0.3  # never the far half-turn
        assert_same_grasp(planner.forward(q_grasp), grasp_pose(np.array([0.5, -0.1, 0.006]), psi), 1e-3)


@pytest.mark.parametrize(
    ("cand", "match"),
    [
        (candidate(0, 1.0, 0.0), r"^out of reach: grasp point 1\.000 m from the base axis"),
        (candidate(0, 0.0, 0.05), r"^out of reach"),
        (candidate(0, 0.5, 0.0, z=0.9), r"^out of reach: grasp point 0\.900 m above the table"),
        (candidate(0, 0.5, 0.0, z=-0.02), r"^below the table"),
        (candidate(0, 0.15, 0.0, psi=0.0), r"joint limit: needs panda_joint\d"),
        (candidate(0, 0.82, 0.0), r"unreachable: IK residual [\d.]+ mm"),
    ],
)
def test_unreachable_poses_say_why(planner: ArmPlanner, cand: Candidate, match: str) -> None:
    with pytest.raises(PlanningError, match=match):
        planner.plan_pick_place(planner.camera_configuration(), cand, BINS[0])


def test_a_grasp_against_a_bin_wall_collides_with_it(planner: ArmPlanner) -> None:
    wall_bin = BinSpec("parts", np.array([0.5, -0.25, 0.0]), ("M6",))
    # Inside the bin, 2 cm from its +y wall, fingers closing across it (tool y along base y).
    c = candidate(0, 0.5, -0.25 + 0.06, psi=0.0)
    with pytest.raises(PlanningError, match=r"collision with bin parts wall \+y: panda_\w+ .* on pregrasp_to_grasp"):
        planner.plan_pick_place(planner.camera_configuration(), c, wall_bin, ())
    # The same grasp in the open is fine.
    planner.plan_pick_place(planner.camera_configuration(), candidate(0, 0.5, 0.0, psi=0.0), wall_bin)


def test_bins_from_the_cell_are_obstacles_for_every_plan(planner: ArmPlanner) -> None:
    # A target 5 cm beside the small_bolts bin (x 0.07..0.23), fingers closing along x:
    # the hand (0.2 m across) comes down over the bin's wall.
    c = candidate(0, 0.28, 0.42, psi=np.pi / 2)
    with pytest.raises(PlanningError, match=r"collision with bin small_bolts wall \+x"):
        planner.plan_pick_place(planner.camera_configuration(), c, BINS[1])


def test_a_neighbour_in_the_fingers_path_makes_the_grasp_infeasible(planner: ArmPlanner) -> None:
    target = candidate(0, 0.5, 0.0, psi=0.0)  # fingers close along base y
    beside = candidate(7, 0.5, 0.05, psi=0.0)  # 5 cm along y: where a finger comes down
    with pytest.raises(PlanningError, match=r"collision with object #7 \(M6\): panda_(left|right)finger"):
        planner.plan_pick_place(planner.camera_configuration(), target, BINS[0], [beside])
    # Along the fingers' gap instead (x), 6 cm away, it is clear; so is an unknown-size object far off.
    ahead = candidate(8, 0.56, 0.0, psi=np.pi / 2)
    far = candidate(9, 0.35, -0.2, size=(0.0, 0.0))
    plan = planner.plan_pick_place(planner.camera_configuration(), target, BINS[0], [ahead, far])
    assert plan.candidate_id == 0


def test_the_target_is_not_its_own_obstacle(planner: ArmPlanner) -> None:
    target = candidate(0, 0.45, 0.05)
    plan = planner.plan_pick_place(planner.camera_configuration(), target, BINS[0], [target])
    assert plan.candidate_id == 0


def test_fingertips_may_touch_the_table_only_at_the_grasp(planner: ArmPlanner) -> None:
    # Grasp point on the table surface: the fingertips reach below d_min there, nothing else does.
    planner.plan_pick_place(planner.camera_configuration(), candidate(0, 0.5, 0.0, z=0.0), BINS[0])
    strict = ArmPlanner(ArmPlannerParams(grasp_zone_m=0.0), bins=BINS)
    with pytest.raises(PlanningError, match=r"collision with the table: panda_(left|right)finger"):
        strict.plan_pick_place(strict.camera_configuration(), candidate(0, 0.5, 0.0, z=0.0), BINS[0])


def test_retreat_goes_straight_up_and_is_a_no_op_when_higher(
    planner: ArmPlanner, plans: dict[str, PickPlacePlan]
) -> None:
    q_grasp = plans["quintic"].segment("pregrasp_to_grasp").q[-1]
    traj = planner.plan_retreat(q_grasp, 0.2)
    p = planner.arm.tool_poses(traj.q)[:, :3, 3]
    assert p[-1, 2] == pytest.approx(0.2, abs=1e-4)
    assert np.abs(p[:, :2] - p[0, :2]).max() < 1e-3
    assert np.allclose(traj.qd[[0, -1]], 0.0) and traj.label == "retreat"
    hold = planner.plan_retreat(planner.camera_configuration(), 0.2)
    assert hold.duration == 0.0 and np.allclose(hold.q[0], planner.camera_configuration())


def test_joint_move_back_to_the_camera_pose(planners: dict[str, ArmPlanner], plans: dict[str, PickPlacePlan]) -> None:
    for profile, planner in planners.items():
        q_release = plans[profile].segments[-1].q[-1]  # inside the bin, between its walls
        traj = planner.plan_joint_move(q_release, planner.camera_configuration())
        assert np.allclose(traj.q[0], q_release) and np.allclose(traj.q[-1], planner.camera_configuration())
        assert np.allclose(traj.qd[[0, -1]], 0.0) and traj.label == "joint_move"
        # A direct joint move would swing a finger into a wall: the arm rises out of the bin first.
        p = planner.arm.tool_poses(traj.q)[:, :3, 3]
        out = int(np.argmax(p[:, 2] >= 0.25 - 1e-4))
        assert out > 0 and np.abs(p[: out + 1, :2] - p[0, :2]).max() < 1e-3
        assert np.all(np.abs(np.diff(traj.q, axis=0)) <= planner.limits.velocity * planner.p.dt_s * (1 + 1e-6))
        # From the grasp, fingertips on the table (closer than d_min), the arm may leave.
        q_grasp = plans[profile].segment("pregrasp_to_grasp").q[-1]
        assert np.allclose(
            planner.plan_joint_move(q_grasp, planner.camera_configuration()).q[-1], planner.camera_configuration()
        )
        # From the camera pose the move is direct.
        direct = planner.plan_joint_move(planner.camera_configuration(), plans[profile].segments[0].q[-1])
        assert np.allclose(direct.q[-1], plans[profile].segments[0].q[-1])
    with pytest.raises(PlanningError, match="joint limit: goal has panda_joint4"):
        planner.plan_joint_move(planner.camera_configuration(), np.array([0, 0, 0, 0.5, 0, 1, 0]))


def test_a_joint_move_into_the_table_is_refused(planner: ArmPlanner) -> None:
    low = planner.camera_configuration().copy()
    low[1] += 0.9  # shoulder forward: the hand goes through the table
    with pytest.raises(PlanningError, match="collision with the table"):
        planner.plan_joint_move(planner.camera_configuration(), low)


def test_costs_from_real_plans_match_a_hand_computation(planner: ArmPlanner) -> None:
    """J_i = λd·D̂ + λt·T̂ + λu·Û + λr·R̂ − λs·ŝ with D_i, T_i from this planner's plans."""
    cands = [
        candidate(0, 0.45, 0.05, score=0.9),
        candidate(1, 0.6, -0.1, score=0.6),
        candidate(2, 0.35, 0.15, score=0.8),
    ]
    plans = [planner.plan_pick_place(planner.camera_configuration(), c, BINS[0]) for c in cands]
    params = OptimizationParams()
    selector = OptimizationSelector(params)
    J = selector.costs(cands, plans)

    def norm(v: np.ndarray) -> np.ndarray:
        return (v - v.min()) / (v.max() - v.min())

    D = np.array([np.linalg.norm(np.diff(p.key_positions, axis=0), axis=1).sum() for p in plans])
    T = np.array([sum(s.duration for s in p.segments) for p in plans])
    U = localisation_uncertainty(cands, params.kappa_px2, params.epsilon)
    R = interference_risk(np.array([c.position_base for c in cands]), params.sigma_r_m)
    s = np.array([c.score for c in cands])
    expected = (
        0.20 * norm(D) + 0.15 * norm(T) + 0.30 * (U - U.min()) / max(np.ptp(U), 1e-12) + 0.25 * norm(R) - 0.10 * norm(s)
    )
    assert np.allclose(J, expected)
    assert selector.select(cands, plans) == int(np.argmin(expected))


# ----------------------------------------------------------------------- params, factory, registry


def build_stub(**robot: object) -> SimpleNamespace:
    fields = {"urdf": None, "tool_frame": None, "camera_q": None} | robot
    return SimpleNamespace(
        mission=SimpleNamespace(cell=SimpleNamespace(robot=SimpleNamespace(**fields))),
        bins=BINS,
        resolve_path=lambda p: Path("/cells") / p if not Path(p).is_absolute() else Path(p),
    )


def test_registered_as_the_placo_motion_planner() -> None:
    registry = Registry()
    register(registry)
    info = registry.get("motion_planner", "placo")
    assert info.params is ArmPlannerParams
    cam = (0.1, -0.3, 0.0, -2.3, 0.0, 2.0, 0.8)
    planner = info.factory(ArmPlannerParams(), build_stub(camera_q=cam))
    assert np.allclose(planner.camera_configuration(), cam)
    assert set(planner._bins) == {b.name for b in BINS}


def test_factory_resolves_the_urdf_and_rejects_bad_names() -> None:
    registry = Registry()
    register(registry)
    make = registry.get("motion_planner", "placo").factory
    with pytest.raises(ValueError, match=r"'/cells/arms/ur5\.urdf' does not exist"):
        make(ArmPlannerParams(), build_stub(urdf="arms/ur5.urdf"))
    with pytest.raises(ValueError, match="unknown frame 'tool0'"):
        make(ArmPlannerParams(), build_stub(tool_frame="tool0"))
    with pytest.raises(ValueError, match="camera_q needs 7 values"):
        make(ArmPlannerParams(), build_stub(camera_q=(0.45, 0.0, 0.4, 0.0)))
    with pytest.raises(ValueError, match="camera_q is outside the joint limits"):
        make(ArmPlannerParams(), build_stub(camera_q=(0, 0, 0, 0.5, 0, 1, 0)))


def test_params_are_strict() -> None:
    with pytest.raises(ValidationError, match="extra"):
        ArmPlannerParams(speed=1.0)
    with pytest.raises(ValidationError, match="v_max_rad_s needs 7 values"):
        ArmPlannerParams(v_max_rad_s=(1.0, 1.0))
    with pytest.raises(ValidationError, match="profile"):
        ArmPlannerParams(profile="trapezoid")
    with pytest.raises(ValidationError, match="release_height_m must be below bin_height_m"):
        ArmPlannerParams(release_height_m=0.3)
