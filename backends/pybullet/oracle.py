"""Ground truth of the simulated cell — for evaluators, dataset makers and tests only.

Nothing here may reach the controller: states, estimators and planners see
only what the devices return.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .world import PybulletWorld, SimObject


@dataclass(frozen=True)
class ObjectTruth:
    index: int
    category: str
    kind: str
    upright: bool
    T_base_object: np.ndarray
    grasp_point: np.ndarray
    bin_name: str | None


class PybulletOracle:
    def __init__(self, world: PybulletWorld) -> None:
        self._w = world

    def objects(self) -> list[ObjectTruth]:
        w = self._w
        out = []
        for i, o in enumerate(w.objects):
            b = w.bin_of(o)
            out.append(
                ObjectTruth(i, o.category, o.kind, o.upright, w.object_pose(o), w.grasp_point(o), b.name if b else None)
            )
        return out

    def correct_bin(self) -> int:
        """Objects lying in a bin that takes their category."""
        return sum(self.in_bin_by_category().values())

    def in_bin_by_category(self) -> dict[str, int]:
        """Per category, the objects lying in a bin that takes it."""
        out: dict[str, int] = {}
        for o in self._w.objects:
            b = self._w.bin_of(o)
            if b is not None and o.category in b.categories:
                out[o.category] = out.get(o.category, 0) + 1
        return out

    def contact_force(self) -> float:
        """The true grip force: contact forces along the fingers' opening axes (mean of the two), N."""
        return self._w.finger_contact_force()

    def true_force_log(self) -> np.ndarray:
        """(t, true force) at every physics step while the gripper was acting."""
        if not self._w.params.true_force_log:
            raise RuntimeError("the true grip force is logged only with backend.true_force_log: true")
        return np.array(self._w._truth).reshape(-1, 2)

    # -------------------------------------------------------------- images of the last frame

    def masks(self) -> dict[int, np.ndarray]:
        """Per-object boolean masks of what the last rendered frame shows of each object."""
        view = self._w.last_view
        if view is None:
            return {}
        ids = view.seg & ((1 << 24) - 1)
        ids[view.seg < 0] = -1
        return {i: ids == o.body for i, o in enumerate(self._w.objects)}

    def boxes(self) -> dict[int, tuple[float, float, float, float]]:
        """Ground-truth boxes (x, y, w, h) of the visible part of each object in the last frame."""
        out = {}
        for i, m in self.masks().items():
            if m.any():
                ys, xs = np.nonzero(m)
                out[i] = (
                    float(xs.min()),
                    float(ys.min()),
                    float(xs.max() - xs.min() + 1),
                    float(ys.max() - ys.min() + 1),
                )
        return out

    def full_silhouette(self, index: int) -> np.ndarray:
        """The object's whole outline in the last frame, ignoring occluders (projected hull)."""
        w = self._w
        obj: SimObject = w.objects[index]
        h, wd = w.size[1], w.size[0]
        pts = _object_points(w, obj)
        T_cam_base = np.linalg.inv(w.last_view_pose) if w.last_view_pose is not None else np.eye(4)
        pc = pts @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
        pc = pc[pc[:, 2] > 1e-3]
        mask = np.zeros((h, wd), dtype=np.uint8)
        if len(pc) >= 3:
            uv = (pc @ w.K.T)[:, :2] / pc[:, 2:3]
            hull = cv2.convexHull(uv.astype(np.float32)).astype(np.int32)
            cv2.fillConvexPoly(mask, hull, 1)
        return mask.astype(bool)

    def occlusion_ratio(self, index: int) -> float:
        """Fraction of the object's outline hidden in the last frame (by the gripper or anything)."""
        full = self.full_silhouette(index)
        area = int(full.sum())
        if area == 0:
            return 1.0
        visible = int((self.masks().get(index, np.zeros_like(full)) & full).sum())
        return float(1.0 - visible / area)


def _object_points(w: PybulletWorld, obj: SimObject) -> np.ndarray:
    """Points on the object's surface (base frame) for its silhouette."""
    from .bolts import visual_mesh

    T = w.object_pose(obj)
    if obj.bolt is not None:
        local, _ = visual_mesh(obj.bolt, segments=12)
    else:
        sx, sy, sz = obj.size_m
        local = np.array([[x, y, z] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2) for z in (-sz / 2, sz / 2)])
    return local @ T[:3, :3].T + T[:3, 3]
