"""The simulated camera follows its intrinsics K as a real calibrated camera does (OpenCV's
convention: pixel centres at integers), so back-projecting a pixel finds what is there."""

from __future__ import annotations

import numpy as np
import pytest

from backends.pybullet.camera import render
from backends.pybullet.quiet import pb


@pytest.mark.parametrize("point", [(0.5, 0.0, 0.05), (0.53, 0.03, 0.05), (0.47, -0.05, 0.02)])
def test_a_sphere_is_drawn_where_k_projects_its_centre(point: tuple[float, float, float]) -> None:
    client = pb.connect(pb.DIRECT)
    try:
        K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
        T_base_cam = np.eye(4)
        T_base_cam[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
        T_base_cam[:3, 3] = (0.51, 0.01, 0.5)
        shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.01, physicsClientId=client)
        body = pb.createMultiBody(0, -1, shape, basePosition=point, physicsClientId=client)
        view = render(client, K, (640, 480), T_base_cam, pb.ER_TINY_RENDERER, False)
        ys, xs = np.nonzero((view.seg & 0xFFFFFF) == body)
        p_cam = np.linalg.inv(T_base_cam) @ np.array([*point, 1.0])
        u, v, _ = K @ (p_cam[:3] / p_cam[2])
        assert len(xs) > 200  # a disc of ~12 px radius: its centroid is its centre to ~0.05 px
        assert xs.mean() == pytest.approx(u, abs=0.15) and ys.mean() == pytest.approx(v, abs=0.15)
    finally:
        pb.disconnect(client)
