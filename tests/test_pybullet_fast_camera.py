"""The pybullet camera's shortcuts give the frames it would give without them: the table top
drawn by arithmetic (backends/pybullet/table_render.py), the depth stream decoded without its
PNG; the true grip force is logged only where asked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from backends.pybullet.camera import render
from pickfsm.config import mission_from_data
from pickfsm.depthpng import decode_depth_png
from pickfsm.mission import MissionRun

from conftest import ROOT

pytestmark = pytest.mark.slow

MISSION = {
    "version": 1,
    "name": "camera-shortcuts",
    "cell": str(ROOT / "configs" / "pybullet_cell.yaml"),
    "scenario": {
        "bolts": [
            {"category": "M8x40", "position_m": [0.46, 0.06], "yaw_rad": 0.4},
            {"category": "M10x50", "position_m": [0.52, -0.05], "upright": True},
        ]
    },
    "bins": {"all": {"position_m": [0.40, 0.45, 0.0], "categories": ["M8x40", "M10x50"]}},
}


@pytest.fixture(scope="module")
def mission(registry):  # type: ignore[no-untyped-def]
    run = MissionRun(mission_from_data(MISSION, registry, path=ROOT / "tests" / "mission.yaml"), seed=0)
    yield run
    run.backend.close()


def looking_down(x: float, y: float, height: float, tilt_deg: float = 0.0) -> np.ndarray:
    """A camera `height` above (x, y), optical axis down, tilted about its x axis."""
    a = math.radians(tilt_deg)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ tilt
    T[:3, 3] = (x, y, height)
    return T


@pytest.mark.parametrize(
    "pose",
    [(0.49, 0.0, 0.45, 0.0), (0.47, 0.05, 0.12, 10.0), (0.52, -0.05, 0.06, -20.0), (0.30, 0.30, 0.35, 25.0)],
)
def test_the_drawn_table_gives_the_frame_the_renderer_gives(mission, pose) -> None:  # type: ignore[no-untyped-def]
    world = mission.backend.world
    T = looking_down(*pose)
    fast = world.table_renderer
    assert fast is not None and fast.sees_only_top(T)
    full = render(world.cid, world.K, world.size, T, world._renderer, False)
    drawn = fast.render(T)
    assert (full.seg == world.table).mean() > 0.3  # the table is most of the view
    np.testing.assert_array_equal(drawn.seg, full.seg)
    differ = np.abs(drawn.rgb.astype(int) - full.rgb.astype(int)).max(axis=2)
    assert differ.max() <= 1 and (differ > 0).mean() < 1e-4  # a pixel at most, by a level (rasterisation ties)
    assert np.max(np.abs(drawn.depth_true - full.depth_true)) < 2e-5  # m; the z16 step is 1e-4


def test_a_view_past_the_table_edge_is_rendered_whole(mission) -> None:  # type: ignore[no-untyped-def]
    world = mission.backend.world
    assert not world.table_renderer.sees_only_top(looking_down(0.85, 0.0, 0.5))  # sees past x = 0.95
    assert not world.table_renderer.sees_only_top(looking_down(0.5, 0.0, 0.3, tilt_deg=80.0))  # the horizon
    T = looking_down(0.85, 0.0, 0.5)
    world.last_view = None
    world.camera_pose = lambda: T  # type: ignore[method-assign]
    try:
        view = world.render()
    finally:
        del world.camera_pose
    assert (view.seg < 0).any() and (view.seg == world.table).any()  # beyond the edge: nothing; the sides drawn


def test_the_camera_depth_is_its_depth_stream_decoded(mission) -> None:  # type: ignore[no-untyped-def]
    camera = mission.backend.camera
    frame = camera.capture()
    encoded = camera.last_encoded
    decoded = decode_depth_png(encoded.depth_png, encoded.depth_unit_m)
    np.testing.assert_array_equal(np.isnan(frame.depth), np.isnan(decoded))
    np.testing.assert_array_equal(np.nan_to_num(frame.depth), np.nan_to_num(decoded))


def test_the_true_force_log_is_kept_only_when_asked(mission, registry) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(RuntimeError, match="true_force_log"):
        mission.backend.oracle().true_force_log()
    loaded = mission_from_data(
        MISSION, registry, path=ROOT / "tests" / "mission.yaml", overrides={"cell.backend.true_force_log": True}
    )
    logged = MissionRun(loaded, seed=0)
    try:
        logged.backend.gripper.close(4.0)
        for _ in range(20):
            logged.backend.step(0.01)
        log = logged.backend.oracle().true_force_log()
    finally:
        logged.backend.close()
    assert len(log) == 200 and np.all(np.diff(log[:, 0]) > 0)  # every 1 kHz step while closing
