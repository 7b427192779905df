"""The pybullet cell dressed for one tracking sequence (`pickfsm dataset tracking`).

What the dataset adds to the mission's cell: a box with letters printed on
top as the target, a visual-only plate slid across the line of sight, and
grasp candidates read from the truth (the dataset knows its target). The
dataset reaches it through `PybulletBackend.tracking_scene()`, never by
importing the backend.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pickfsm.perception.table_plane import grasp_pose
from pickfsm.protocols import PlanningError
from pickfsm.types import Candidate, Detection

from .quiet import pb
from .world import PybulletWorld, SimObject


class TrackingScene:
    def __init__(self, world: PybulletWorld) -> None:
        self.world = world
        self._occluder: _Occluder | None = None

    def bolts(self) -> list[int]:
        """The indices of the bolts on the table."""
        return [i for i, o in enumerate(self.world.objects) if o.bolt is not None]

    def category(self, index: int) -> str:
        return self.world.objects[index].category

    def add_box_target(self, rng: np.random.Generator, texture: Path) -> int:
        """A box with `texture` on its top face, placed clear of the bolts; returns its object index."""
        w = self.world
        sx, sy, sz = float(rng.uniform(0.045, 0.06)), float(rng.uniform(0.028, 0.036)), 0.025
        vis = _textured_box_visual(w.cid, sx / 2, sy / 2, sz / 2)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=w.cid)
        others = [w.grasp_point(o)[:2] for o in w.objects]
        for _ in range(500):
            xy = np.array([rng.uniform(0.42, 0.60), rng.uniform(-0.12, 0.12)])
            if all(np.linalg.norm(xy - o) >= 0.105 for o in others):
                break
        else:
            raise PlanningError("no free place for the box")
        yaw = float(rng.uniform(-math.pi / 2, math.pi / 2))
        body = pb.createMultiBody(
            0.08,
            col,
            vis,
            [float(xy[0]), float(xy[1]), sz / 2 + 0.001],
            pb.getQuaternionFromEuler([0, 0, yaw]),
            physicsClientId=w.cid,
        )
        pb.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=w.cid)
        tex = pb.loadTexture(str(texture), physicsClientId=w.cid)
        pb.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=w.cid)
        w.objects.append(SimObject(body, "box", "cuboid", None, False, (sx, sy, sz)))
        w.settle(0.3)
        return len(w.objects) - 1

    def candidates(self, index: int) -> tuple[Candidate, list[Candidate]]:
        """The grasp candidate of object `index` and those of all the others, from the truth."""
        others = [self._candidate(i) for i in range(len(self.world.objects)) if i != index]
        return self._candidate(index), others

    def _candidate(self, index: int) -> Candidate:
        w = self.world
        obj = w.objects[index]
        T = w.object_pose(obj)
        p = w.grasp_point(obj)
        if obj.bolt is not None and obj.upright:
            psi = 0.0
        else:
            axis = T[:3, 2] if obj.bolt is not None else T[:3, 0]
            psi = math.atan2(axis[1], axis[0])
            psi = (psi + math.pi / 2) % math.pi - math.pi / 2
        tool = np.array([p[0], p[1], max(p[2], 0.0105)])
        det = Detection(obj.category, 1.0, (0.0, 0.0, 1.0, 1.0))
        return Candidate(
            index, det, p, psi, grasp_pose(tool, psi), obj.category, obj.upright, (obj.size_m[0], obj.size_m[1])
        )

    def add_occluder(self, rng: np.random.Generator, cover: float, t0: float, duration: float) -> None:
        """A plate that covers `cover` of the target at its deepest, between `t0` and `t0 + duration`."""
        self._occluder = _Occluder(self.world, rng, cover, t0, duration)

    def place_occluder(self, index: int) -> None:
        """Put the plate where it should be now, in the line of sight to object `index`."""
        if self._occluder is None:
            return
        obj = self.world.objects[index]
        radius = 0.5 * float(max(obj.size_m))
        self._occluder.place(self.world.t, self.world.object_pose(obj)[:3, 3], radius)


def _textured_box_visual(client: int, hx: float, hy: float, hz: float) -> int:
    """A box mesh whose top face carries the whole texture; the other faces sample a plain corner of it."""
    faces = [
        ([[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]], [0, 0, 1], True),
        ([[-hx, -hy, -hz], [-hx, hy, -hz], [hx, hy, -hz], [hx, -hy, -hz]], [0, 0, -1], False),
        ([[hx, -hy, -hz], [hx, hy, -hz], [hx, hy, hz], [hx, -hy, hz]], [1, 0, 0], False),
        ([[-hx, -hy, -hz], [-hx, -hy, hz], [-hx, hy, hz], [-hx, hy, -hz]], [-1, 0, 0], False),
        ([[-hx, hy, -hz], [-hx, hy, hz], [hx, hy, hz], [hx, hy, -hz]], [0, 1, 0], False),
        ([[-hx, -hy, -hz], [hx, -hy, -hz], [hx, -hy, hz], [-hx, -hy, hz]], [0, -1, 0], False),
    ]
    verts: list[list[float]] = []
    norms: list[list[int]] = []
    uvs: list[list[float]] = []
    idx: list[int] = []
    for quad, n, top in faces:
        base = len(verts)
        verts += quad
        norms += [n] * 4
        uvs += [[1, 1], [0, 1], [0, 0], [1, 0]] if top else [[0.01, 0.01]] * 4
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return int(
        pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=verts,
            indices=idx,
            uvs=uvs,
            normals=norms,
            rgbaColor=[1, 1, 1, 1],
            physicsClientId=client,
        )
    )


class _Occluder:
    """A visual-only plate (no collision: it cannot disturb the physics) slid across the line of
    sight to the target, then withdrawn."""

    def __init__(
        self, world: PybulletWorld, rng: np.random.Generator, cover: float, t0: float, duration: float
    ) -> None:
        self.world = world
        colour = [float(v) for v in rng.uniform(0.1, 0.9, 3)] + [1.0]
        self.half = 0.04
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[self.half, self.half, 0.002], rgbaColor=colour, physicsClientId=world.cid
        )
        self.body = pb.createMultiBody(0, -1, vis, [0, 0, -1.0], physicsClientId=world.cid)
        self.cover, self.t0, self.duration = cover, t0, duration
        self.side = rng.choice([-1.0, 1.0])
        self.axis = int(rng.integers(2))  # slide along the camera's x or y axis

    def place(self, t: float, target_xyz: np.ndarray, target_radius_m: float) -> None:
        """Put the plate where it should be at time t (hidden outside its window)."""
        w = self.world
        u = (t - self.t0) / self.duration
        if not 0.0 <= u <= 1.0:
            pb.resetBasePositionAndOrientation(self.body, [0, 0, -1.0], [0, 0, 0, 1], physicsClientId=w.cid)
            return
        T = w.camera_pose()
        cam = T[:3, 3]
        along = 0.45  # the plate's depth between camera and target, as a share of the distance
        centre = cam + along * (target_xyz - cam)
        # Its edge moves from outside the target to `cover` of it and back (a smooth in-and-out).
        depth = 1.0 - along
        r = target_radius_m * (1.0 - depth)  # the target's apparent half-size at the plate's depth
        half = self.half
        reach = math.sin(math.pi * u)  # 0 -> 1 -> 0
        edge = r * (1.0 + 0.6) - reach * (0.6 * r + 2.0 * r * self.cover)
        offset = self.side * (edge + half)
        d = T[:3, self.axis]
        pos = centre + offset * d
        quat = _quat_from_matrix(T[:3, :3])
        pb.resetBasePositionAndOrientation(self.body, pos.tolist(), quat, physicsClientId=w.cid)


def _quat_from_matrix(R: np.ndarray) -> list[float]:
    # pybullet has no matrix->quaternion: go through Euler angles (XYZ, as getQuaternionFromEuler expects).
    sy = math.hypot(R[0, 0], R[1, 0])
    if sy > 1e-6:
        ex, ey, ez = math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], sy), math.atan2(R[1, 0], R[0, 0])
    else:
        ex, ey, ez = math.atan2(-R[1, 2], R[1, 1]), math.atan2(-R[2, 0], sy), 0.0
    return list(pb.getQuaternionFromEuler([ex, ey, ez]))
