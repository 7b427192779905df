"""Fake perception: a detector and a tracker that read the fake world instead of pixels.

They see what the fake camera would see from where it is (projection of the
objects' boxes through the frame's K and pose, clipped to the image), with
pixel noise. Only the fake backend can serve them.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, StrictFloat

from pickfsm.params import Params
from pickfsm.types import Box, Detection, Frame, TrackResult

from .world import FakeWorld, WorldObject


class FakeTrackerParams(Params):
    noise_px: StrictFloat = Field(0.5, ge=0, le=100)
    min_visible: StrictFloat = Field(0.3, gt=0, le=1, description="visible fraction below which it is lost")


def project_box(
    obj: WorldObject, T_base_cam: np.ndarray, K: np.ndarray, size: tuple[int, int]
) -> tuple[Box | None, float]:
    """The object's image box, clipped, and the fraction of it inside the image."""
    T_cam_base = np.linalg.inv(T_base_cam)
    pts = obj.corners() @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    if np.any(pts[:, 2] <= 1e-3):
        return None, 0.0
    uv = (pts @ np.asarray(K).T)[:, :2] / pts[:, 2:3]
    x0, y0 = uv.min(axis=0)
    x1, y1 = uv.max(axis=0)
    w, h = size
    full = max((x1 - x0) * (y1 - y0), 1e-9)
    cx0, cy0, cx1, cy1 = max(x0, 0.0), max(y0, 0.0), min(x1, w), min(y1, h)
    if cx1 <= cx0 or cy1 <= cy0:
        return None, 0.0
    inside = (cx1 - cx0) * (cy1 - cy0) / full
    return (float(cx0), float(cy0), float(cx1 - cx0), float(cy1 - cy0)), float(inside)


class FakeDetector:
    def __init__(self, world: FakeWorld, rng: np.random.Generator, min_visible: float = 0.6) -> None:
        self._w = world
        self._rng = rng
        self._min_visible = min_visible

    def detect(self, frame: Frame) -> list[Detection]:
        out = []
        for obj in self._w.on_table():
            box, visible = project_box(obj, frame.T_base_cam, frame.K, (frame.width, frame.height))
            if box is None or visible < self._min_visible:
                continue
            n = self._rng.normal(0.0, self._w.detection_noise_px, 2)
            box = (box[0] + n[0], box[1] + n[1], box[2], box[3])
            out.append(Detection(obj.spec.category, obj.spec.score, box))
        return out


class FakeTracker:
    """Locks on the object under the initial box and follows its projection."""

    def __init__(self, world: FakeWorld, K: np.ndarray, params: FakeTrackerParams, rng: np.random.Generator) -> None:
        self._w = world
        self._K = np.asarray(K, dtype=float)
        self._p = params
        self._rng = rng
        self._obj: WorldObject | None = None

    def _view(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Where the camera is now (the fake's stand-in for reading the pixels)."""
        return self._w.camera_pose(), self._K, (rgb.shape[1], rgb.shape[0])

    def init(self, rgb: np.ndarray, box: Box) -> None:
        T, K, size = self._view(rgb)
        centre = np.array([box[0] + box[2] / 2, box[1] + box[3] / 2])
        best, best_d = None, 60.0
        for obj in self._w.on_table():
            b, _ = project_box(obj, T, K, size)
            if b is None:
                continue
            d = float(np.linalg.norm(np.array([b[0] + b[2] / 2, b[1] + b[3] / 2]) - centre))
            if d < best_d:
                best, best_d = obj, d
        self._obj = best

    def update(self, rgb: np.ndarray) -> TrackResult:
        obj = self._obj
        if obj is None or obj.state.startswith("bin:"):
            return TrackResult(None, 1.0, occluded=False, lost=True)
        T, K, size = self._view(rgb)
        box, visible = project_box(obj, T, K, size)
        if box is None or visible < self._p.min_visible:
            return TrackResult(None, 2.0, occluded=False, lost=True)
        n = self._rng.normal(0.0, self._p.noise_px, 2)
        tool = self._w.q
        covered = bool(float(np.linalg.norm(obj.xy - tool[:2])) < 0.03 and tool[2] < 0.12)
        return TrackResult(
            (box[0] + n[0], box[1] + n[1], box[2], box[3]), 5.0 if covered else 12.0, occluded=covered, lost=False
        )
