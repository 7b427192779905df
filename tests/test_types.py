"""The data types that cross module boundaries (src/pickfsm/types.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter

from pickfsm.types import (
    KEY_POSES,
    SEGMENTS,
    CameraIntrinsics,
    Candidate,
    Detection,
    Frame,
    PickPlacePlan,
    ProprioBatch,
    Trajectory,
    box_center,
)

# t = [0, 1, 3]; q = [0, 2, 6]; qd = [1, 3, 5] (one joint)
TRAJ = Trajectory(
    ("j1",),
    np.array([0.0, 1.0, 3.0]),
    np.array([[0.0], [2.0], [6.0]]),
    np.array([[1.0], [3.0], [5.0]]),
    np.zeros((3, 1)),
)


@pytest.mark.parametrize(
    ("t", "q", "qd"),
    [
        (0.5, 1.0, 2.0),  # a = 0.5 on [0, 1]: q = 0.5·0 + 0.5·2, qd = 0.5·1 + 0.5·3
        (2.0, 4.0, 4.0),  # a = (2 − 1)/(3 − 1) = 0.5 on [1, 3]: q = 0.5·2 + 0.5·6, qd = 0.5·3 + 0.5·5
        (1.0, 2.0, 3.0),  # on a knot: the knot itself
        (2.5, 5.0, 4.5),  # a = 0.75: q = 0.25·2 + 0.75·6 = 5, qd = 0.25·3 + 0.75·5 = 4.5
        (0.25, 0.5, 1.5),  # a = 0.25: q = 0.75·0 + 0.25·2, qd = 0.75·1 + 0.25·3
    ],
)
def test_trajectory_sample_interpolates(t, q, qd):
    got_q, got_qd = TRAJ.sample(t)
    assert got_q.tolist() == pytest.approx([q])
    assert got_qd.tolist() == pytest.approx([qd])


def test_trajectory_sample_clamps_to_the_ends():
    q, qd = TRAJ.sample(-1.0)
    assert (q.tolist(), qd.tolist()) == ([0.0], [1.0])  # start: first sample as is
    q, qd = TRAJ.sample(0.0)
    assert (q.tolist(), qd.tolist()) == ([0.0], [1.0])
    q, qd = TRAJ.sample(3.0)
    assert (q.tolist(), qd.tolist()) == ([6.0], [0.0])  # at and after the end: at rest
    q, qd = TRAJ.sample(99.0)
    assert (q.tolist(), qd.tolist()) == ([6.0], [0.0])


def test_trajectory_sample_returns_copies():
    q, qd = TRAJ.sample(-1.0)
    q[0] = 42.0
    qd[0] = 42.0
    assert TRAJ.q[0, 0] == 0.0 and TRAJ.qd[0, 0] == 1.0


def test_trajectory_duration():
    assert TRAJ.duration == 3.0
    empty = Trajectory((), np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0)))
    assert empty.duration == 0.0


@settings(max_examples=60, deadline=None)
@given(t=st.floats(-10.0, 10.0))
def test_trajectory_sample_stays_within_the_knots(t):
    q, _ = TRAJ.sample(t)
    assert 0.0 <= q[0] <= 6.0


def down_looking_frame() -> Frame:
    # Camera 1 m above the base origin looking straight down: R = diag(1, −1, −1)
    # (a half turn about x), so x_cam = x_base, y_cam = −y_base, z_cam = 1 − z_base.
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.0, 1.0]
    K = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0).K
    return Frame(np.zeros((480, 640, 3), np.uint8), None, K, T, stamp=0.0)


def test_frame_project_a_known_point():
    f = down_looking_frame()
    # p_base = (0.1, 0.2, 0): p_cam = (0.1, −0.2, 1);
    # u = 500·0.1/1 + 320 = 370, v = 500·(−0.2)/1 + 240 = 140.
    assert f.project(np.array([0.1, 0.2, 0.0])).tolist() == pytest.approx([370.0, 140.0])
    # p_base = (−0.05, 0, 0.5): p_cam = (−0.05, 0, 0.5): u = 500·(−0.1) + 320 = 270, v = 240.
    assert f.project(np.array([-0.05, 0.0, 0.5])).tolist() == pytest.approx([270.0, 240.0])
    assert (f.width, f.height) == (640, 480)


def test_frame_project_behind_the_camera_is_none():
    f = down_looking_frame()
    assert f.project(np.array([0.0, 0.0, 2.0])) is None  # z_cam = −1
    assert f.project(np.array([0.0, 0.0, 1.0])) is None  # z_cam = 0: in the camera's plane


def test_camera_intrinsics_matrix():
    K = CameraIntrinsics(640, 480, 615.0, 616.0, 321.0, 239.0).K
    assert K.tolist() == [[615.0, 0.0, 321.0], [0.0, 616.0, 239.0], [0.0, 0.0, 1.0]]


def segment(duration: float) -> Trajectory:
    return Trajectory(("x",), np.array([0.0, duration]), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)))


def test_pick_place_plan_length_and_duration():
    # cam (0,0,0) -> pre (3,4,0): 5 -> grasp (3,4,12): 12 -> lift (3,4,0): 12
    # -> bin (0,0,0): 5 -> release (0,0,0): 0; D = 5 + 12 + 12 + 5 + 0 = 34.
    keys = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 12], [3, 4, 0], [0, 0, 0], [0, 0, 0]], dtype=float)
    durations = (1.25, 0.5, 0.75, 2.0, 0.5)  # T = 5.0
    plan = PickPlacePlan(7, "bin_a", tuple(segment(d) for d in durations), keys)
    assert plan.path_length == 34.0
    assert plan.duration == 5.0
    assert plan.segment("grasp_to_lift").duration == 0.75
    assert plan.segment("bin_to_release").duration == 0.5
    assert len(SEGMENTS) == 5 and len(KEY_POSES) == 6


def test_box_center_and_detection_center():
    assert box_center((10.0, 20.0, 30.0, 40.0)).tolist() == [25.0, 40.0]
    assert Detection("M8", 0.7, (0.0, 0.0, 8.0, 6.0)).center.tolist() == [4.0, 3.0]


def test_proprio_batch_empty():
    b = ProprioBatch.empty()
    assert len(b) == 0
    assert len(ProprioBatch(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))) == 3


def test_candidate_json_round_trip():
    T = np.eye(4)
    T[:3, 3] = [0.4, -0.1, 0.006]
    c = Candidate(
        id=3,
        detection=Detection("M6", 0.87, (101.5, 220.25, 40.0, 12.0), class_id=2),
        position_base=np.array([0.4, -0.1, 0.006]),
        psi_rad=0.6,
        T_base_grasp=T,
        category="M6",
        upright=True,
        size_m=(0.04, 0.012),
    )
    adapter = TypeAdapter(Candidate)
    text = adapter.dump_json(c)
    data = json.loads(text)
    assert data["position_base"] == [0.4, -0.1, 0.006]
    assert data["T_base_grasp"][0] == [1.0, 0.0, 0.0, 0.4]
    assert data["detection"]["box"] == [101.5, 220.25, 40.0, 12.0]
    back = adapter.validate_json(text)
    assert isinstance(back.position_base, np.ndarray) and back.position_base.dtype == np.float64
    assert np.array_equal(back.position_base, c.position_base)
    assert np.array_equal(back.T_base_grasp, c.T_base_grasp)
    assert back.detection == c.detection
    assert (back.id, back.psi_rad, back.category, back.upright, back.size_m) == (3, 0.6, "M6", True, (0.04, 0.012))
    assert back.score == 0.87
    assert adapter.dump_json(back) == text  # and it is stable
