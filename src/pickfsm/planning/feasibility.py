"""Clearance between the arm and the cell: the table, the bins, the other detected objects.

The arm's bodies are the convex hulls of the URDF collision meshes (coal,
through Pinocchio's geometry model). The scene is the table plane, each bin
as four wall boxes standing on the table, and each other detected object as
a box (a lying bolt of known length and diameter, turned by ψ) or a vertical
cylinder (unknown size, or upright).

A check runs over a batch of configurations at once:

- the table: a convex hull's distance to a plane is its lowest vertex, so
  the table clearance of every body at every configuration is one
  vectorised numpy pass, exact;
- obstacles: each body's bounding sphere against each obstacle's bounding
  box gives a lower bound on their distance; only the pairs whose bound is
  under the threshold go to coal's GJK for the exact distance.

Bodies fixed to the base (the Panda's link0, standing on the table) are not
checked: they cannot move. Fingertip bodies may be exempted from the table
at chosen configurations (a grasp touches the table).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np

from pickfsm.types import BinSpec, Candidate

from .kinematics import ArmModel


@dataclass(frozen=True)
class Obstacle:
    name: str
    shape: coal.CollisionGeometry
    pose: np.ndarray  # 4x4, base frame
    lo: np.ndarray  # world axis-aligned bounding box
    hi: np.ndarray

    @property
    def transform(self) -> coal.Transform3s:
        return coal.Transform3s(self.pose[:3, :3], self.pose[:3, 3])


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _rot_z(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box_obstacle(name: str, size: Sequence[float], center: np.ndarray, yaw: float = 0.0) -> Obstacle:
    dims = np.asarray(size, dtype=float)
    R = _rot_z(yaw)
    half = np.abs(R) @ (dims / 2.0)
    c = np.asarray(center, dtype=float)
    return Obstacle(name, coal.Box(*dims), _pose(R, c), c - half, c + half)


def cylinder_obstacle(name: str, radius: float, height: float, base_center: np.ndarray) -> Obstacle:
    """A vertical cylinder standing on `base_center`."""
    c = np.asarray(base_center, dtype=float) + np.array([0.0, 0.0, height / 2.0])
    half = np.array([radius, radius, height / 2.0])
    return Obstacle(name, coal.Cylinder(radius, height), _pose(np.eye(3), c), c - half, c + half)


def bin_obstacles(spec: BinSpec, size: Sequence[float], wall: float) -> list[Obstacle]:
    """The four walls of a bin whose floor centre is `spec.position_base` (the floor is the table)."""
    sx, sy, sz = size
    p = np.asarray(spec.position_base, dtype=float)
    base = p + np.array([0.0, 0.0, sz / 2.0])
    walls = []
    for sign, label in ((1.0, "+x"), (-1.0, "-x")):
        walls.append(
            box_obstacle(
                f"bin {spec.name} wall {label}", (wall, sy, sz), base + np.array([sign * (sx - wall) / 2.0, 0.0, 0.0])
            )
        )
    for sign, label in ((1.0, "+y"), (-1.0, "-y")):
        walls.append(
            box_obstacle(
                f"bin {spec.name} wall {label}",
                (sx - 2 * wall, wall, sz),
                base + np.array([0.0, sign * (sy - wall) / 2.0, 0.0]),
            )
        )
    return walls


def object_obstacle(c: Candidate, table_z: float, default_radius: float, default_height: float) -> Obstacle:
    """Another detected object as an obstacle: a box for a lying object of known size, else a cylinder."""
    p = np.asarray(c.position_base, dtype=float)
    length, diameter = c.size_m
    floor = np.array([p[0], p[1], table_z])
    # The grasp point is at mid-height of a lying object: it is at least twice as tall.
    height = max(2.0 * (p[2] - table_z), 1e-3)
    name = f"object #{c.id} ({c.category})"
    if length > 0.0 and diameter > 0.0:
        if c.upright:
            return cylinder_obstacle(name, diameter / 2.0, max(length, height), floor)
        h = max(diameter, height)
        return box_obstacle(name, (length, diameter, h), floor + np.array([0.0, 0.0, h / 2.0]), c.psi_rad)
    return cylinder_obstacle(name, default_radius, max(default_height, height), floor)


@dataclass(frozen=True)
class Violation:
    """The first configuration of a batch closer to something than allowed."""

    index: int
    link: str
    obstacle: str
    clearance_m: float
    threshold_m: float


class ClearanceChecker:
    def __init__(self, arm: ArmModel, table_z: float, contact_links: Sequence[str]) -> None:
        self.arm = arm
        self.table_z = table_z
        self.moving = [i for i, b in enumerate(arm.bodies) if b.joint != 0]
        bodies = [arm.bodies[i] for i in self.moving]
        self.links = [b.link for b in bodies]
        self.contact = np.array([b.link in contact_links for b in bodies])
        self._verts = [b.vertices for b in bodies]
        self._centers = np.array([b.sphere_center for b in bodies])  # (B, 3), body frames
        self._radii = np.array([b.sphere_radius for b in bodies])
        self._shapes = [b.shape for b in bodies]
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()

    def clearances(
        self,
        Q: np.ndarray,
        obstacles: Sequence[Obstacle],
        cutoff: float,
        *,
        table_exempt: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Table clearance (N, B) and obstacle clearance (N, B, O) for configurations Q (N, dof).

        Clearances are exact where they are below `cutoff` and +inf (meaning "at least
        cutoff") elsewhere. `table_exempt` (N,) marks the configurations at which the
        contact bodies may touch the table."""
        Q = np.atleast_2d(Q)
        poses = self.arm.body_poses(Q)[:, self.moving]  # (N, B, 4, 4)
        R, t = poses[:, :, :3, :3], poses[:, :, :3, 3]
        centers = np.einsum("nbij,bj->nbi", R, self._centers) + t  # bounding spheres, base frame

        table = np.full(R.shape[:2], np.inf)
        near_table = centers[:, :, 2] - self._radii - self.table_z < cutoff
        if table_exempt is not None:
            near_table[np.ix_(np.asarray(table_exempt, dtype=bool), self.contact)] = False
        for b, V in enumerate(self._verts):
            rows = np.flatnonzero(near_table[:, b])
            if len(rows):  # lowest vertex of the hull: its exact distance to the plane
                low = (R[rows, b, 2, :] @ V.T).min(axis=1) + t[rows, b, 2] - self.table_z
                table[rows, b] = np.where(low < cutoff, low, np.inf)

        n_obs = len(obstacles)
        clear = np.full((Q.shape[0], len(self.moving), n_obs), np.inf)
        if n_obs:
            lo = np.array([o.lo for o in obstacles])  # (O, 3)
            hi = np.array([o.hi for o in obstacles])
            c = centers[:, :, None, :]
            gap = np.maximum(np.maximum(lo - c, c - hi), 0.0)
            bound = np.sqrt((gap * gap).sum(axis=-1)) - self._radii[None, :, None]
            near = np.argwhere(bound < cutoff)
            req, res = self._req, self._res
            tfs = [o.transform for o in obstacles]
            for n, b, o in near:
                tf = coal.Transform3s(R[n, b], t[n, b])
                res.clear()
                d = coal.distance(self._shapes[b], tf, obstacles[o].shape, tfs[o], req, res)
                if d < cutoff:
                    clear[n, b, o] = d
        return table, clear

    def first_violation(
        self,
        Q: np.ndarray,
        obstacles: Sequence[Obstacle],
        d_min: float,
        *,
        table_exempt: np.ndarray | None = None,
        leaving: int = 0,
    ) -> Violation | None:
        """The first configuration (in order) where a body is nearer than d_min to the table or
        an obstacle, with its worst pair; None when all are clear.

        `leaving`: the first `leaving` rows of Q are a move away from Q[0], which may already
        be closer than d_min to something; there each pair needs only its clearance at Q[0]
        (less 1 mm) where that is below d_min."""
        table, clear = self.clearances(Q, obstacles, d_min, table_exempt=table_exempt)
        n_rows = len(table)
        th_table = np.full(table.shape, d_min)  # (N, B)
        th_obs = np.full(clear.shape, d_min)  # (N, B, O)
        if leaving:
            th_table[:leaving] = np.minimum(d_min, table[0] - 1e-3)
            th_obs[:leaving] = np.minimum(d_min, clear[0] - 1e-3)
        margin_table = table - th_table
        margin_obs = clear - th_obs
        worst_table = margin_table.min(axis=1)
        worst_obs = margin_obs.reshape(n_rows, -1).min(axis=1) if clear.shape[2] else np.full(n_rows, np.inf)
        bad = np.flatnonzero(np.minimum(worst_table, worst_obs) < 0.0)
        if not len(bad):
            return None
        n = int(bad[0])
        if worst_table[n] <= worst_obs[n]:
            b = int(np.argmin(margin_table[n]))
            return Violation(n, self.links[b], "the table", float(table[n, b]), float(th_table[n, b]))
        b, o = (int(i) for i in np.unravel_index(int(np.argmin(margin_obs[n])), margin_obs.shape[1:]))
        return Violation(n, self.links[b], obstacles[o].name, float(clear[n, b, o]), float(th_obs[n, b, o]))
