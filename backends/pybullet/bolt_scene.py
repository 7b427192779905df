"""The pybullet cell dressed for bolt detection images (`pickfsm dataset bolts`).

Nothing here goes through the physics (the world is never stepped, so a view
costs one render): the arm's joints are set directly, by IK for the camera
pose asked for; bolts are put at the resting poses their geometry gives (lying
on a hex flat with the shank tip on the table, standing on the head, or
leaning across another bolt with the head on the table); distractors (nuts,
washers, boxes, pins), a table patch and an occluding plate are visual-only
bodies. The light is given to every render.

The depth of a view is what the cell's camera gives (`BoltScene.camera_depth`): its
stereo noise model (`noisy_depth`: σ_z = k·z², holes at grazing angles, beside
depth edges and on a fraction of the metal, here the bolts and the metal
distractors) on the render's true depth, then its z16 stream (`encode_depth_png`).
It draws from a generator of its own, so the colour images and their noise are
the same with or without it.

The truth for the labels: the renderer's segmentation mask gives each bolt's
visible pixels (the YOLO box is theirs); its unoccluded pixel count comes from
rasterising its own outline (the projected convex hulls of head and shank, two
polygon fills, no second render), which tells a bolt hidden for the most part.
The dataset reaches this through `PybulletBackend.bolt_scene()`, never by
importing the backend.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pickfsm.depthpng import encode_depth_png

from .bolts import CATEGORIES, BoltCategory
from .camera import Light, decode_rgb, encode_rgb, noisy_depth, noisy_rgb, render
from .quiet import pb
from .world import METAL_RGBA, PybulletWorld

PARKED_XY = (4.0, 4.0)  # far off the table, out of every view (nothing falls: no physics runs)
PATCH_TOP_M = 0.0004  # a table patch is a thin sheet on the table top
MASK_SCALE = 4  # the robot's image mask is rendered at 1/4 of the camera's resolution
MARGIN_PX = 6  # a placed bolt's outline stays this far inside the image
# The tiny renderer's rows sit one pixel above the pinhole projection K·p/z (its vertical flip):
# the outlines drawn here are moved by as much to lie on its segmentation mask.
RENDER_ROW_OFFSET_PX = -1.0


# ----------------------------------------------------------------------- results


@dataclass(frozen=True)
class BoltBox:
    """One bolt in a rendered view: its visible pixels' box (x0, y0, x1, y1, inclusive) and counts."""

    index: int
    category: str
    box: tuple[int, int, int, int] | None
    visible_px: int
    full_px: int  # its unoccluded outline, inside the image

    @property
    def visible_fraction(self) -> float:
        return min(1.0, self.visible_px / self.full_px) if self.full_px else 0.0


@dataclass
class Shot:
    rgb: np.ndarray  # as rendered (no camera noise yet: `BoltScene.as_camera`)
    boxes: list[BoltBox]
    T_base_cam: np.ndarray
    depth_true: np.ndarray  # metres along the optical axis, as rendered (no noise yet: `BoltScene.camera_depth`)
    metal: np.ndarray  # bool: the pixels of shiny metal (bolts, metal distractors), where stereo depth drops out
    K: np.ndarray
    # The robot state a real cell stamps on the frame (the self filter of depth perception uses them).
    T_base_tool: np.ndarray
    gripper_opening_m: float


# ----------------------------------------------------------------------- geometry


def _quat(R: np.ndarray) -> list[float]:
    """The quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = float(np.trace(R))
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1e-12, 1.0 + R[i, i] - R[j, j] - R[k, k]))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i], q[j], q[k] = 0.25 * s, (R[j, i] + R[i, j]) / s, (R[k, i] + R[i, k]) / s
    return [float(v) for v in q]


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _pose(R: np.ndarray, p: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def lying_tilt(cat: BoltCategory) -> float:
    """How far the axis of a bolt lying on a hex flat dips to its shank tip (rad): head flat and
    tip both on the table."""
    return math.atan2(cat.head_af_m - cat.diameter_m, 2.0 * cat.length_m)


def _lying_pose(cat: BoltCategory, centre: np.ndarray, yaw: float, tilt: float, z0: float | None = None) -> np.ndarray:
    """T_base_bolt of a bolt lying along `yaw`, the middle of its length over `centre`; its axis dips
    by `tilt` towards the tip (a negative tilt raises the tip); a flat of the head faces down."""
    R = _rot_z(yaw) @ _rot_y(math.pi / 2 + tilt)
    u = np.array([math.cos(yaw), math.sin(yaw)])
    mid = 0.5 * (cat.length_m - cat.head_height_m) * math.cos(tilt)
    if z0 is None:
        z0 = 0.5 * cat.head_af_m * math.cos(tilt) + max(0.0, -cat.head_height_m * math.sin(tilt))
    xy = np.asarray(centre, dtype=float) - mid * u
    return _pose(R, [xy[0], xy[1], z0])


def _standing_pose(cat: BoltCategory, centre: np.ndarray, yaw: float) -> np.ndarray:
    return _pose(_rot_z(yaw), [float(centre[0]), float(centre[1]), cat.head_height_m])


def _discs(cat: BoltCategory, T: np.ndarray, upright: bool) -> tuple[np.ndarray, np.ndarray]:
    """The bolt's footprint on the table as discs (centres (n, 2), radii): the head and the shank."""
    rh, rs = cat.head_ac_m / 2, cat.diameter_m / 2
    if upright:
        return T[None, :2, 3].copy(), np.array([rh])
    n = max(2, math.ceil((cat.length_m - 2 * rs) / rs) + 1)
    ts = np.concatenate([[-cat.head_height_m / 2], np.linspace(rs, cat.length_m - rs, n)])
    pts = T[:2, 3] + ts[:, None] * T[None, :2, 2]
    return pts, np.concatenate([[rh], np.full(n, rs)])


def clearance(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """The smallest gap between two sets of discs (negative where they overlap)."""
    if len(a[0]) == 0 or len(b[0]) == 0:
        return math.inf
    d = np.linalg.norm(a[0][:, None, :] - b[0][None, :, :], axis=2)
    return float((d - a[1][:, None] - b[1][None, :]).min())


def _hull_points(cat: BoltCategory) -> tuple[np.ndarray, np.ndarray]:
    """Points on the head (a hexagonal prism) and the shank (a cylinder), in the bolt frame."""
    a = math.pi / 6 + np.arange(6) * math.pi / 3
    r = cat.head_ac_m / 2
    head = np.array([[r * math.cos(t), r * math.sin(t), z] for t in a for z in (-cat.head_height_m, 0.0)])
    b = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    rs = cat.diameter_m / 2
    shank = np.array([[rs * math.cos(t), rs * math.sin(t), z] for t in b for z in (0.0, cat.length_m)])
    return head, shank


_HULLS = {name: _hull_points(cat) for name, cat in CATEGORIES.items()}


def _camera_target(look_at: Sequence[float], height: float, tilt: float, azimuth: float, roll: float) -> np.ndarray:
    """T_base_cam of a camera `height` above the table looking at `look_at` (x, y), its axis `tilt`
    from the vertical towards `azimuth`, turned by `roll` about its axis (0: image x along base −y)."""
    axis = np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), -math.cos(tilt)])
    pos = np.array([look_at[0], look_at[1], 0.0]) - axis * height / math.cos(tilt)
    x0 = np.array([0.0, -1.0, 0.0]) - axis * (-axis[1])
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(axis, x0)
    x = math.cos(roll) * x0 + math.sin(roll) * y0
    return _pose(np.column_stack([x, np.cross(axis, x), axis]), pos)


# ----------------------------------------------------------------------- shapes


def _annulus_mesh(outer: np.ndarray, inner: np.ndarray, height: float) -> tuple[list[list[float]], list[int]]:
    """A flat ring (a nut, a washer) between two closed outlines of the same point count."""
    n = len(outer)
    rings = [np.column_stack([p, np.full(n, z)]) for p in (outer, inner) for z in (0.0, height)]
    verts = np.concatenate(rings).tolist()
    ob, ot, ib, it = 0, n, 2 * n, 3 * n
    idx: list[int] = []
    for i in range(n):
        j = (i + 1) % n
        idx += [ob + i, ob + j, ot + j, ob + i, ot + j, ot + i]  # outer wall
        idx += [ib + i, it + j, ib + j, ib + i, it + i, it + j]  # inner wall
        idx += [ot + i, ot + j, it + j, ot + i, it + j, it + i]  # top
        idx += [ob + i, ib + j, ob + j, ob + i, ib + i, ib + j]  # bottom
    return verts, idx


def _hexagon_outline(across_flats: float, n: int) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = across_flats / 2 / np.cos((a % (math.pi / 3)) - math.pi / 6)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def _circle(r: float, n: int) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


@dataclass
class _Extra:
    """A visual-only distractor: its body, footprint radius and height (a pin lies along its x)."""

    body: int
    kind: str
    radius: float
    height: float
    length: float = 0.0  # a pin: lies along its local x
    metal: bool = False  # the bolts' shiny metal: holes in the depth as on the bolts


# ----------------------------------------------------------------------- the scene


@dataclass
class _Placed:
    index: int
    T: np.ndarray
    upright: bool


@dataclass
class _Layout:
    """What is on the table in the current view, as footprints (for spacing) and poses."""

    bolts: list[_Placed] = field(default_factory=list)
    discs: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


class BoltScene:
    """The cell's table, arm and camera, dressed view by view for detection images."""

    def __init__(self, world: PybulletWorld, rng: np.random.Generator) -> None:
        self.world = world
        world.table_renderer = None  # its lights and table patches change how the table looks
        self._rng = rng  # the camera's noise
        self._q_survey = np.asarray(world.q_hold, dtype=float).copy()
        self._light = Light()
        self._shadows = world.params.shadows
        self._extras: list[_Extra] = []
        self._patch: int | None = None
        self._plate: int | None = None
        self._layout = _Layout()
        # The camera rides on the hand: the robot's place in the image changes with the fingers only.
        self._robot_masks: dict[float, np.ndarray] = {}
        self._fingers = round(float(world.finger_state()[0]), 5)
        self._ik_limits = self._movable_limits()
        self.clear()

    # ------------------------------------------------------------------ what is there

    def categories(self) -> tuple[str, ...]:
        """The bolt categories of the cell, in their order (the dataset's classes)."""
        return tuple(CATEGORIES)

    def bolts(self) -> list[tuple[int, str]]:
        """(object index, category) of every bolt in the world."""
        return [(i, o.category) for i, o in enumerate(self.world.objects) if o.bolt is not None]

    def placed(self) -> list[tuple[int, bool]]:
        """(object index, upright) of the bolts on the table in this view."""
        return [(p.index, p.upright) for p in self._layout.bolts]

    # ------------------------------------------------------------------ camera and light

    def aim(
        self, look_at: Sequence[float], height_m: float, tilt_deg: float, azimuth_deg: float, roll_deg: float
    ) -> bool:
        """Set the arm's joints (IK from the survey pose) so that the camera looks as asked; False where
        the arm cannot: the camera then stays where it was."""
        w = self.world
        target = _camera_target(
            look_at, height_m, math.radians(tilt_deg), math.radians(azimuth_deg), math.radians(roll_deg)
        )
        T_flange = target @ np.linalg.inv(w.T_flange_cam)
        before = w.arm_state()[0]
        self._set_arm(self._q_survey)
        lo, hi, ranges = self._ik_limits
        for _ in range(3):
            q = pb.calculateInverseKinematics(
                w.robot,
                w.flange_link,
                T_flange[:3, 3].tolist(),
                _quat(T_flange[:3, :3]),
                lowerLimits=lo,
                upperLimits=hi,
                jointRanges=ranges,
                restPoses=[*self._q_survey.tolist(), *[0.04] * (len(lo) - len(self._q_survey))],
                maxNumIterations=200,
                residualThreshold=1e-5,
                physicsClientId=w.cid,
            )
            self._set_arm(np.asarray(q[: len(w.arm_joints)]))
        T = w.camera_pose()
        ok = bool(np.linalg.norm(T[:3, 3] - target[:3, 3]) < 0.02 and T[:3, 2] @ target[:3, 2] > math.cos(0.03))
        if not ok:
            self._set_arm(before)
        return ok

    def camera_pose(self) -> np.ndarray:
        return self.world.camera_pose()

    def set_fingers(self, opening_m: float) -> None:
        """Open the fingers to `opening_m` (each finger's travel; 0.04 is wide open)."""
        for j in self.world.finger_joints:
            pb.resetJointState(self.world.robot, j, float(opening_m), physicsClientId=self.world.cid)
        self._fingers = round(float(opening_m), 5)

    def set_light(
        self,
        direction: Sequence[float],
        colour: Sequence[float] = (1.0, 1.0, 1.0),
        ambient: float = 0.6,
        diffuse: float = 0.35,
        specular: float = 0.05,
        shadows: bool | None = None,
    ) -> None:
        """The light of every render from now on (the defaults are the renderer's own)."""
        d, c = [float(v) for v in direction], [float(v) for v in colour]
        self._light = Light((d[0], d[1], d[2]), (c[0], c[1], c[2]), float(ambient), float(diffuse), float(specular))
        if shadows is not None:
            self._shadows = bool(shadows)

    def set_shine(self, specular: float) -> None:
        """The bolts' specular colour (the cell's metal has 0.9): how strongly they mirror the light."""
        for i, _ in self.bolts():
            body = self.world.objects[i].body
            pb.changeVisualShape(body, -1, specularColor=[specular] * 3, physicsClientId=self.world.cid)

    # ------------------------------------------------------------------ internals

    def _movable_limits(self) -> tuple[list[float], list[float], list[float]]:
        w = self.world
        lo, hi = [], []
        for j in range(pb.getNumJoints(w.robot, physicsClientId=w.cid)):
            info = pb.getJointInfo(w.robot, j, physicsClientId=w.cid)
            if info[2] != pb.JOINT_FIXED:
                lo.append(float(info[8]))
                hi.append(float(info[9]))
        return lo, hi, [max(1e-3, b - a) for a, b in zip(lo, hi, strict=True)]

    def _set_arm(self, q: np.ndarray) -> None:
        w = self.world
        for j, v in zip(w.arm_joints, q, strict=False):
            pb.resetJointState(w.robot, j, float(v), physicsClientId=w.cid)

    def _park(self, body: int) -> None:
        pb.resetBasePositionAndOrientation(
            body, [PARKED_XY[0], PARKED_XY[1], 0.1], [0, 0, 0, 1], physicsClientId=self.world.cid
        )

    def _move_bolt(self, index: int, T: np.ndarray) -> None:
        """Put bolt `index`'s own frame at T (pybullet poses a body by its centre of mass)."""
        w = self.world
        body = w.objects[index].body
        info = pb.getDynamicsInfo(body, -1, physicsClientId=w.cid)
        pos, orn = pb.multiplyTransforms(T[:3, 3].tolist(), _quat(T[:3, :3]), info[3], info[4])
        pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=w.cid)

    # ------------------------------------------------------------------ dressing

    def add_distractor(self, kind: str, size_m: float, colour: Sequence[float] | None = None) -> int:
        """A visual-only part that is not a bolt: `nut` (size: across flats), `washer` (outer
        diameter), `box` (length), `pin` (diameter; six diameters long); `colour` None: the bolts'
        shiny metal. Returns its id (for `scatter`)."""
        rgba = list(METAL_RGBA) if colour is None else [float(v) for v in colour]
        extra = self._distractor_shape(kind, size_m, rgba)
        extra.metal = colour is None
        if colour is None:
            pb.changeVisualShape(extra.body, -1, specularColor=[0.9] * 3, physicsClientId=self.world.cid)
        self._park(extra.body)
        self._extras.append(extra)
        return len(self._extras) - 1

    def _distractor_shape(self, kind: str, s: float, rgba: list[float]) -> _Extra:
        c = self.world.cid
        if kind in ("nut", "washer"):
            n = 36
            outer = _hexagon_outline(s, n) if kind == "nut" else _circle(s / 2, n)
            height = 0.45 * s if kind == "nut" else 0.12 * s
            inner = _circle(0.3 * s if kind == "nut" else 0.26 * s, n)
            verts, idx = _annulus_mesh(outer, inner, height)
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=rgba, physicsClientId=c)
            radius = s / 2 / math.cos(math.pi / 6) if kind == "nut" else s / 2
            return _Extra(self._body(vis), kind, radius, height)
        if kind == "box":
            half = [s / 2, s / 2 * 0.7, s / 2 * 0.45]
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
            return _Extra(self._body(vis), kind, math.hypot(half[0], half[1]), 2 * half[2])
        length = 6.0 * s
        vis = pb.createVisualShape(
            pb.GEOM_CYLINDER,
            radius=s / 2,
            length=length,
            rgbaColor=rgba,
            visualFrameOrientation=pb.getQuaternionFromEuler([0, math.pi / 2, 0]),
            physicsClientId=c,
        )
        return _Extra(self._body(vis), "pin", s / 2, s, length)

    def _body(self, vis: int) -> int:
        return int(pb.createMultiBody(0, -1, vis, [PARKED_XY[0], PARKED_XY[1], 0.1], physicsClientId=self.world.cid))

    def distractors(self) -> list[str]:
        return [e.kind for e in self._extras]

    def lay_patch(
        self,
        centre: Sequence[float],
        size_m: Sequence[float],
        yaw: float,
        colour: Sequence[float],
        texture: Path | None = None,
    ) -> None:
        """A visual-only sheet on the table (a mat, a printed or stained surface) under the views."""
        c = self.world.cid
        half = [float(size_m[0]) / 2, float(size_m[1]) / 2, PATCH_TOP_M / 2 - 0.00005]
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[float(v) for v in colour], physicsClientId=c
        )
        z = PATCH_TOP_M - half[2]
        self._patch = int(
            pb.createMultiBody(
                0,
                -1,
                vis,
                [float(centre[0]), float(centre[1]), z],
                pb.getQuaternionFromEuler([0, 0, yaw]),
                physicsClientId=c,
            )
        )
        if texture is not None:
            tex = pb.loadTexture(str(texture), physicsClientId=c)
            pb.changeVisualShape(self._patch, -1, textureUniqueId=tex, physicsClientId=c)

    # ------------------------------------------------------------------ placing

    def clear(self) -> None:
        """Take every bolt, distractor and the plate off the table."""
        for i, _ in self.bolts():
            self._park(self.world.objects[i].body)
        for e in self._extras:
            self._park(e.body)
        if self._plate is not None:
            self._park(self._plate)
        self._layout = _Layout()

    def place(
        self,
        rng: np.random.Generator,
        group: Sequence[tuple[int, bool]],
        gap_m: float,
        avoid_robot: bool,
        cluster_gap_m: tuple[float, float] | None = None,
        cross: bool = False,
        at_px: tuple[float, float] | None = None,
        tries: int = 60,
    ) -> list[int]:
        """Put a group of bolts ((index, upright) each) somewhere free in the view, at least `gap_m`
        from everything already there; with `cluster_gap_m` the group's bolts touch each other
        (that gap range between them, `cross`: the second leaning across the first), otherwise it is
        one bolt. `at_px`: about where in the image (else anywhere). Returns the indices placed
        (none where no free place was found)."""
        for _ in range(tries):
            anchor = self._anchor(rng, at_px)
            if anchor is None:
                continue
            poses = self._group_poses(rng, group, anchor, cluster_gap_m, cross)
            if poses is not None and self._fits(group, poses, gap_m, avoid_robot):
                for (index, upright), T in zip(group, poses, strict=True):
                    self._move_bolt(index, T)
                    self._layout.bolts.append(_Placed(index, T, upright))
                    self._layout.discs.append(self._bolt_discs(index, T, upright))
                return [i for i, _ in group]
        return []

    def _anchor(self, rng: np.random.Generator, at_px: tuple[float, float] | None) -> tuple[np.ndarray, float] | None:
        """A point of the table seen in the image (random, or near pixel `at_px`) and a yaw."""
        wd, h = self.world.size
        if at_px is None:
            u, v = rng.uniform(0.08 * wd, 0.92 * wd), rng.uniform(0.1 * h, 0.9 * h)
        else:
            u, v = at_px[0] + rng.normal(0, 4), at_px[1] + rng.normal(0, 4)
        xy = self.table_point(u, v)
        return None if xy is None else (xy, float(rng.uniform(-math.pi, math.pi)))

    def table_point(self, u: float, v: float) -> np.ndarray | None:
        """Where the ray through pixel (u, v) meets the table top (x, y), or None."""
        T = self.world.camera_pose()
        K = self.world.K
        ray = T[:3, :3] @ np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        if ray[2] > -1e-3:
            return None
        s = -T[2, 3] / ray[2]
        return (T[:3, 3] + s * ray)[:2]

    def _group_poses(
        self,
        rng: np.random.Generator,
        group: Sequence[tuple[int, bool]],
        anchor: tuple[np.ndarray, float],
        cluster_gap_m: tuple[float, float] | None,
        cross: bool,
    ) -> list[np.ndarray] | None:
        xy, yaw = anchor
        index, upright = group[0]
        poses = [self._rest_pose(index, upright, xy, yaw)]
        if len(group) == 1 or cluster_gap_m is None:
            return poses
        if cross and not group[0][1] and not group[1][1]:
            top = self._across(rng, group[0][0], poses[0], group[1][0])
            if top is not None:
                poses.append(top)
        for index, upright in group[len(poses) :]:
            T = self._touching(rng, poses, group, index, upright, yaw, float(rng.uniform(*cluster_gap_m)))
            if T is None:
                return None
            poses.append(T)
        return poses

    def _rest_pose(self, index: int, upright: bool, xy: np.ndarray, yaw: float) -> np.ndarray:
        cat = self._cat(index)
        return _standing_pose(cat, xy, yaw) if upright else _lying_pose(cat, xy, yaw, lying_tilt(cat))

    def _cat(self, index: int) -> BoltCategory:
        bolt = self.world.objects[index].bolt
        assert bolt is not None
        return bolt

    def _bolt_discs(self, index: int, T: np.ndarray, upright: bool) -> tuple[np.ndarray, np.ndarray]:
        return _discs(self._cat(index), T, upright)

    def _touching(
        self,
        rng: np.random.Generator,
        poses: list[np.ndarray],
        group: Sequence[tuple[int, bool]],
        index: int,
        upright: bool,
        yaw: float,
        gap: float,
    ) -> np.ndarray | None:
        """The pose of bolt `index` slid towards the bolts already posed until `gap` separates them
        (side by side when parallel, which half of them are)."""
        near = [self._bolt_discs(i, T, up) for (i, up), T in zip(group, poses, strict=False)]
        others = (np.concatenate([d[0] for d in near]), np.concatenate([d[1] for d in near]))
        centre = others[0].mean(axis=0)
        own_yaw = yaw + (float(rng.normal(0, 0.04)) if rng.random() < 0.5 else float(rng.uniform(-math.pi, math.pi)))
        own_yaw += math.pi * float(rng.random() < 0.5)  # head at either end
        a = float(rng.uniform(-math.pi, math.pi))
        direction = np.array([math.cos(a), math.sin(a)])
        lo, hi = 0.0, 0.25
        if (
            clearance(
                self._bolt_discs(index, self._rest_pose(index, upright, centre + hi * direction, own_yaw), upright),
                others,
            )
            < gap
        ):
            return None
        for _ in range(18):
            mid = 0.5 * (lo + hi)
            T = self._rest_pose(index, upright, centre + mid * direction, own_yaw)
            lo, hi = (mid, hi) if clearance(self._bolt_discs(index, T, upright), others) < gap else (lo, mid)
        return self._rest_pose(index, upright, centre + hi * direction, own_yaw)

    def _across(self, rng: np.random.Generator, bottom: int, T_b: np.ndarray, top: int) -> np.ndarray | None:
        """The pose of bolt `top` leaning across the shank of the lying bolt `bottom`: its head on the
        table, its shank resting on the other's (stacked, as bolts poured into a tray lie)."""
        cb, ct = self._cat(bottom), self._cat(top)
        angle = float(rng.uniform(0.6, 1.57)) * (1 if rng.random() < 0.5 else -1)
        sin_a = abs(math.sin(angle))
        rs_b, rs_t = cb.diameter_m / 2, ct.diameter_m / 2
        tb_lo = cb.head_ac_m / 2 + rs_t / sin_a + 0.002
        tt_lo = (ct.head_ac_m / 2 + rs_b + 0.001) / sin_a
        if tb_lo > cb.length_m - rs_t or tt_lo > ct.length_m - 2 * rs_b:
            return None
        t_b = float(rng.uniform(tb_lo, cb.length_m - rs_t))
        t_t = float(rng.uniform(tt_lo, ct.length_m - 2 * rs_b))
        P = T_b[:3, 3] + t_b * T_b[:3, 2]  # on the bottom bolt's axis
        h_c = P[2] + rs_b + rs_t  # the top bolt's axis where it rests on the bottom one
        half_af, D = ct.head_af_m / 2, ct.head_height_m + t_t
        R = math.hypot(half_af, D)
        if h_c >= R:
            return None
        beta = math.acos(h_c / R) - math.atan2(D, half_af)  # negative: the tip rises
        yaw_b = math.atan2(T_b[1, 2], T_b[0, 2])
        yaw_t = yaw_b + angle + (math.pi if rng.random() < 0.5 else 0.0)
        u = np.array([math.cos(yaw_t), math.sin(yaw_t)])
        origin = P[:2] - t_t * math.cos(beta) * u
        centre = origin + 0.5 * (ct.length_m - ct.head_height_m) * math.cos(beta) * u
        z0 = half_af * math.cos(beta) - ct.head_height_m * math.sin(beta)
        return _lying_pose(ct, centre, yaw_t, beta, z0)

    def _fits(
        self, group: Sequence[tuple[int, bool]], poses: list[np.ndarray], gap_m: float, avoid_robot: bool
    ) -> bool:
        """Whether bolts at `poses` keep `gap_m` from what is on the table, show whole in the image and
        (if asked) keep clear of the robot in it."""
        upright = [up for _, up in group] + [False] * (len(poses) - len(group))
        indices = [i for i, _ in group]
        for i, T, up in zip(indices, poses, upright, strict=False):
            own = self._bolt_discs(i, T, up)
            if any(clearance(own, other) < gap_m for other in self._layout.discs):
                return False
        T_cam = np.linalg.inv(self.world.camera_pose())
        wd, h = self.world.size
        for i, T in zip(indices, poses, strict=False):
            for pts in self._outline_px(i, T, T_cam):
                if pts is None or pts[:, 0].min() < MARGIN_PX or pts[:, 1].min() < MARGIN_PX:
                    return False
                if pts[:, 0].max() > wd - 1 - MARGIN_PX or pts[:, 1].max() > h - 1 - MARGIN_PX:
                    return False
        return not avoid_robot or not self._touches_robot(indices, poses, T_cam)

    def _outline_px(self, index: int, T: np.ndarray, T_cam: np.ndarray) -> list[np.ndarray | None]:
        """The head's and the shank's hull points in the image (None for a part behind the camera)."""
        out: list[np.ndarray | None] = []
        for local in _HULLS[self._cat(index).name]:
            pc = (T_cam @ T)[:3, :3] @ local.T + (T_cam @ T)[:3, 3:4]
            if (pc[2] < 1e-3).any():
                out.append(None)
                continue
            uv = (self.world.K @ pc)[:2] / pc[2]
            uv[1] += RENDER_ROW_OFFSET_PX
            out.append(uv.T)
        return out

    def _silhouette(self, index: int, T: np.ndarray, T_cam: np.ndarray, scale: int = 1) -> np.ndarray:
        """The bolt's unoccluded outline in the image (at 1/`scale` of its resolution)."""
        wd, h = self.world.size
        mask = np.zeros((h // scale, wd // scale), np.uint8)
        for pts in self._outline_px(index, T, T_cam):
            if pts is not None:
                hull = cv2.convexHull(np.round(pts * (16 / scale)).astype(np.int32))
                cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
        return mask

    def _touches_robot(self, indices: list[int], poses: list[np.ndarray], T_cam: np.ndarray) -> bool:
        robot = self.robot_mask()
        near = cv2.dilate(robot, np.ones((5, 5), np.uint8))
        return any(
            (self._silhouette(i, T, T_cam, MASK_SCALE) & near).any() for i, T in zip(indices, poses, strict=False)
        )

    def robot_mask(self) -> np.ndarray:
        """Where the hand and the fingers are in the image (1/MASK_SCALE resolution, uint8 0/1)."""
        mask = self._robot_masks.get(self._fingers)
        if mask is None:
            w = self.world
            K = w.K.copy()
            K[:2] /= MASK_SCALE
            size = (w.size[0] // MASK_SCALE, w.size[1] // MASK_SCALE)
            view = render(w.cid, K, size, w.camera_pose(), w._renderer, False, self._light)
            mask = ((view.seg >= 0) & ((view.seg & ((1 << 24) - 1)) == w.robot)).astype(np.uint8)
            self._robot_masks[self._fingers] = mask
        return mask

    def under_finger_px(self, rng: np.random.Generator) -> tuple[float, float] | None:
        """A pixel on the edge of the robot in the image, inside the image (a bolt there is partly
        hidden by a finger), or None where the robot is not in view."""
        robot = self.robot_mask()
        edge = robot & (1 - cv2.erode(robot, np.ones((3, 3), np.uint8)))
        edge[:3], edge[-3:], edge[:, :3], edge[:, -3:] = 0, 0, 0, 0
        ys, xs = np.nonzero(edge)
        if len(xs) == 0:
            return None
        k = int(rng.integers(len(xs)))
        return (float(xs[k] + 0.5) * MASK_SCALE, float(ys[k] + 0.5) * MASK_SCALE)

    def scatter(self, rng: np.random.Generator, distractor: int, gap_m: float, tries: int = 40) -> bool:
        """Put a distractor somewhere free in the view, `gap_m` from the rest (a small gap: clutter)."""
        e = self._extras[distractor]
        for _ in range(tries):
            anchor = self._anchor(rng, None)
            if anchor is None:
                continue
            xy, yaw = anchor
            discs = self._extra_discs(e, xy, yaw)
            if all(clearance(discs, other) >= gap_m for other in self._layout.discs):
                z = e.height / 2 if e.kind == "box" else (e.height / 2 if e.kind == "pin" else 0.0)
                pb.resetBasePositionAndOrientation(
                    e.body,
                    [float(xy[0]), float(xy[1]), z],
                    pb.getQuaternionFromEuler([0, 0, yaw]),
                    physicsClientId=self.world.cid,
                )
                self._layout.discs.append(discs)
                return True
        return False

    @staticmethod
    def _extra_discs(e: _Extra, xy: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        if e.kind != "pin":
            return xy[None, :].copy(), np.array([e.radius])
        ts = np.linspace(-e.length / 2 + e.radius, e.length / 2 - e.radius, max(2, int(e.length / e.radius / 2) + 1))
        return xy + ts[:, None] * np.array([[math.cos(yaw), math.sin(yaw)]]), np.full(len(ts), e.radius)

    def cover(self, rng: np.random.Generator, index: int, fraction: float) -> None:
        """A visual-only plate between the camera and bolt `index`, its edge across about `fraction`
        of the bolt (a hand, a sheet, a part held over the table)."""
        w = self.world
        placed = next(p for p in self._layout.bolts if p.index == index)
        cat = self._cat(index)
        T = w.camera_pose()
        cam = T[:3, 3]
        target = (placed.T @ np.array([0.0, 0.0, (cat.length_m - cat.head_height_m) / 2, 1.0]))[:3]
        r = cat.head_ac_m / 2 if placed.upright else cat.total_length_m / 2
        f = float(rng.uniform(0.35, 0.6))  # the plate's depth, as a share of the distance to the bolt
        R = T[:3, :3] @ _rot_z(float(rng.uniform(-math.pi, math.pi)))
        a = float(rng.uniform(0.012, 0.03))
        b = max(a, 1.5 * f * r)
        centre = cam + f * (target - cam) + R[:, 0] * (f * r * (1 - 2 * fraction) + a)
        if self._plate is not None:
            pb.removeBody(self._plate, physicsClientId=w.cid)
        colour = [float(v) for v in rng.uniform(0.05, 0.95, 3)] + [1.0]
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[a, b, 0.001], rgbaColor=colour, physicsClientId=w.cid)
        self._plate = int(pb.createMultiBody(0, -1, vis, centre.tolist(), _quat(R), physicsClientId=w.cid))

    # ------------------------------------------------------------------ images

    def capture(self) -> Shot:
        """Render the view with the scene's light; each placed bolt's visible box and pixel counts."""
        w = self.world
        T = w.camera_pose()
        view = render(w.cid, w.K, w.size, T, w._renderer, self._shadows, self._light)
        ids = np.where(view.seg >= 0, view.seg & ((1 << 24) - 1), -1)
        T_cam = np.linalg.inv(T)
        boxes = [self._box(p, ids, T_cam) for p in self._layout.bolts]
        shiny = [w.objects[i].body for i, _ in self.bolts()] + [e.body for e in self._extras if e.metal]
        metal = np.isin(ids, shiny)
        return Shot(view.rgb, boxes, T, view.depth_true, metal, w.K.copy(), w.tool_pose(), float(w.finger_state()[0]))

    def _box(self, p: _Placed, ids: np.ndarray, T_cam: np.ndarray) -> BoltBox:
        obj = self.world.objects[p.index]
        visible = (ids == obj.body).astype(np.uint8)
        n = int(np.count_nonzero(visible))
        full = int(np.count_nonzero(self._silhouette(p.index, p.T, T_cam)))
        box = None
        if n:
            x, y, bw, bh = cv2.boundingRect(visible)
            box = (int(x), int(y), int(x + bw - 1), int(y + bh - 1))
        return BoltBox(p.index, obj.category, box, n, full)

    def camera_depth(self, shot: Shot, rng: np.random.Generator) -> np.ndarray:
        """The view's depth as the cell's camera gives it: its noise model on the true depth (NaN where
        it has none). `rng` is the depth's own: the camera's colour noise stream is left as it is."""
        w = self.world
        return noisy_depth(shot.depth_true, w.K, shot.metal, w.params.depth_noise, rng)

    @staticmethod
    def depth_png(depth: np.ndarray, unit_m: float) -> bytes:
        """`depth` (metres, NaN: none) as the camera's z16 stream: a 16-bit PNG in `unit_m` steps, 0 = none."""
        return encode_depth_png(depth, unit_m)

    def as_camera(self, rgb: np.ndarray) -> np.ndarray:
        """`rgb` as the cell's camera delivers it: its colour noise, then its JPEG stream decoded."""
        p = self.world.params
        _, data = encode_rgb(noisy_rgb(rgb, p.rgb_noise, self._rng), p.jpeg_quality)
        return decode_rgb(data)
