"""The first perception baseline: objects segmented from the table plane with depth and colour.

Seed 001 §3.2.1 recovers a grasp pose from a detection and a depth map: the
depth at the centre, back-projection with the intrinsics, the base frame via
T_base_cam, and the in-plane angle ψ of a minimum-area rectangle fitted to
the object's region. This module does that without a learned detector:

1. Every valid depth pixel is back-projected to the base frame; its height
   above the table plane is the foreground cue. Metal leaves holes in stereo
   depth, so pixels without depth whose colour differs from the table's
   (and is not just darker: a shadow) count as foreground too.
2. The robot's own fingers and hand are removed with a self filter: their
   boxes in the tool frame, placed with the frame's T_base_tool and gripper
   opening, projected into the image; and nothing above the fingertips is
   scene.
3. Connected regions become objects. The footprint of each (its 3D points
   on the table plane) gets a minimum-area rectangle: long side, short side
   and ψ; with the height above the table these three sizes are matched
   against the category templates (each bolt lying and standing; other parts
   by their box), which gives the category and a confidence.
4. The grasp point is mid-shank for a bolt (seed 001 §3.2.2; `shank_fit`
   finds the axis from the side of the shank the camera sees), the footprint
   centre at half height for another lying part; the tool pose that grasps it
   stays high enough for the fingertips to clear the table.

Only the RGB-D frame and the robot state stamped on it are used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import Field, StrictFloat, StrictInt, model_validator

from pickfsm.params import CELL_M, Params
from pickfsm.perception.shank_fit import lying_grasp, upright_axis_xy
from pickfsm.perception.table_plane import grasp_pose, wrap_axis_angle
from pickfsm.types import Candidate, Detection, Frame

# ISO 4017-like hex bolts: (name, d, L, s across flats, k head height), metres.
BOLTS = (
    ("M4x20", 0.004, 0.020, 0.007, 0.0028),
    ("M6x30", 0.006, 0.030, 0.010, 0.0040),
    ("M8x40", 0.008, 0.040, 0.013, 0.0053),
    ("M10x50", 0.010, 0.050, 0.016, 0.0064),
    ("M12x60", 0.012, 0.060, 0.018, 0.0075),
)


class SizeTemplate(Params):
    """What a category looks like from above in one resting pose."""

    category: str
    long_m: StrictFloat = Field(gt=0, le=CELL_M, description="longer side seen from above")
    short_m: StrictFloat = Field(gt=0, le=CELL_M, description="shorter side seen from above")
    height_m: StrictFloat = Field(gt=0, le=CELL_M, description="above the table")
    upright: bool = False

    @model_validator(mode="after")
    def _long_side_first(self) -> SizeTemplate:
        if self.short_m > self.long_m:
            raise ValueError("short_m must not exceed long_m")
        return self


def bolt_templates() -> list[SizeTemplate]:
    out = []
    for name, _d, length, s, k in BOLTS:
        ac = s / math.cos(math.pi / 6)
        out.append(SizeTemplate(category=name, long_m=length + k, short_m=ac, height_m=s))
        out.append(SizeTemplate(category=name, long_m=ac, short_m=s, height_m=length + k, upright=True))
    return out


MAX_TEMPLATES = 1000  # every region is scored against every template
MAX_RGB_DISTANCE = 442.0  # √3 · 255: the largest distance between two RGB colours


class DepthSegmentationParams(Params):
    table_z_m: StrictFloat = Field(0.0, ge=-CELL_M, le=CELL_M, description="table surface in the base frame")
    min_height_m: StrictFloat = Field(
        0.003, gt=0, le=CELL_M, description="above the table: foreground (≈4σ of the depth noise)"
    )
    max_height_m: StrictFloat = Field(0.12, gt=0, le=CELL_M, description="above the table: higher points are not parts")
    colour_threshold: StrictFloat = Field(
        28.0, gt=0, le=MAX_RGB_DISTANCE, description="RGB distance from the table colour"
    )
    min_area_px: StrictInt = Field(30, ge=1, le=4096 * 4096, description="smaller regions are noise (at most an image)")
    templates: list[SizeTemplate] = Field(default_factory=bolt_templates, max_length=MAX_TEMPLATES)
    extra_templates: list[SizeTemplate] = Field(
        default_factory=list, max_length=MAX_TEMPLATES, description="parts added to the bolts"
    )
    # Below 1e-3 the score exp(−err / 2·tol²) is 0 for any error and 0/0 for a perfect match.
    size_tolerance: StrictFloat = Field(0.15, ge=1e-3, le=10.0, description="relative size error scored 1/e")
    min_score: StrictFloat = Field(0.05, ge=0, le=1, description="drop regions that match nothing")
    min_tool_height_m: StrictFloat = Field(
        0.0105, ge=0, le=CELL_M, description="lowest tool point: the fingertips reach 9 mm below it"
    )
    self_filter: bool = True

    @model_validator(mode="after")
    def _heights_ordered(self) -> DepthSegmentationParams:
        if self.min_height_m >= self.max_height_m:
            raise ValueError("min_height_m must be below max_height_m")
        return self


BOLT_SIZES = {name: (d, length, k, s) for name, d, length, s, k in BOLTS}  # shank d, length L, head k, flats s


@dataclass
class Blob:
    """One segmented object: its image region and its 3D description."""

    box: tuple[float, float, float, float]
    mask: np.ndarray  # full-image bool
    centre_xy: np.ndarray  # footprint centre (base frame)
    long_m: float
    short_m: float
    height_m: float
    psi_rad: float
    points: np.ndarray  # (N, 3) base frame


def _finger_boxes(opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The two finger boxes in the tool frame (z along the fingers, out of the hand).

    The hand itself is not listed: the camera sits beside it and cannot see it."""
    inner, outer = opening - 0.004, opening + 0.031
    return [
        (np.array([-0.0145, inner, -0.05]), np.array([0.0145, outer, 0.012])),
        (np.array([-0.0145, -outer, -0.05]), np.array([0.0145, -inner, 0.012])),
    ]


class DepthSegmenter:
    def __init__(self, params: DepthSegmentationParams) -> None:
        self.p = params
        self.templates = [*params.templates, *params.extra_templates]
        self._rays_key: bytes | None = None
        self._rays: np.ndarray | None = None
        self._cache_key: tuple[int, float] | None = None
        self._cache: list[Blob] = []

    # -------------------------------------------------------------- geometry

    def _camera_rays(self, K: np.ndarray, w: int, h: int) -> np.ndarray:
        key = K.tobytes() + bytes([w % 256, h % 256])
        if key != self._rays_key:
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pix = np.stack([u, v, np.ones_like(u)], axis=-1)
            self._rays = (pix @ np.linalg.inv(K).T).astype(np.float32)
            self._rays_key = key
        assert self._rays is not None
        return self._rays

    def heights(self, frame: Frame) -> np.ndarray:
        """Height above the table of every pixel's 3D point (NaN where the depth is invalid)."""
        if frame.depth is None:
            raise ValueError("depth segmentation needs a depth image (the camera gave none)")
        rays = self._camera_rays(frame.K, frame.width, frame.height)
        R, t = frame.T_base_cam[:3, :3], frame.T_base_cam[:3, 3]
        return frame.depth * (rays @ R[2].astype(np.float32)) + np.float32(t[2] - self.p.table_z_m)

    def points_in(self, frame: Frame, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """Base-frame 3D points of the given pixels."""
        if frame.depth is None:
            raise ValueError("depth segmentation needs a depth image (the camera gave none)")
        rays = self._camera_rays(frame.K, frame.width, frame.height)[ys, xs]
        pc = rays.astype(np.float64) * frame.depth[ys, xs, None]
        return pc @ frame.T_base_cam[:3, :3].T + frame.T_base_cam[:3, 3]

    def self_mask(self, frame: Frame) -> np.ndarray:
        """Pixels showing the robot's own fingers or hand."""
        mask = np.zeros((frame.height, frame.width), dtype=np.uint8)
        if frame.T_base_tool is None or not self.p.self_filter:
            return mask.astype(bool)
        opening = frame.gripper_opening_m if frame.gripper_opening_m is not None else 0.04
        T_cam_tool = np.linalg.inv(frame.T_base_cam) @ frame.T_base_tool
        for lo, hi in _finger_boxes(opening):
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            pc = corners @ T_cam_tool[:3, :3].T + T_cam_tool[:3, 3]
            if np.any(pc[:, 2] <= 0.005):
                continue  # not in front of the camera: a mount this self filter does not model
            uv = (pc @ frame.K.T)[:, :2] / pc[:, 2:3]
            uv = np.clip(uv, -4 * frame.width, 4 * frame.width)
            hull = cv2.convexHull(uv.astype(np.float32)).astype(np.int32)
            cv2.fillConvexPoly(mask, hull, 1)
        return mask.astype(bool)

    # -------------------------------------------------------------- segmentation

    def foreground(self, frame: Frame, height: np.ndarray) -> np.ndarray:
        p = self.p
        valid = np.isfinite(height)
        fg = valid & (height > p.min_height_m) & (height < p.max_height_m)
        holes = ~valid
        table = valid & (np.abs(height) < 0.002)
        if holes.any() and table.sum() > 50:
            ref = np.median(frame.rgb[table][::16].astype(np.float32), axis=0)
            diff = frame.rgb[holes].astype(np.float32) - ref
            differs = (np.linalg.norm(diff, axis=-1) > p.colour_threshold) & ~np.all(diff < 0, axis=-1)
            fg[holes] = differs  # a hole of another colour, not just darker (a shadow): a part
        if frame.T_base_tool is not None and p.self_filter:
            tip = frame.T_base_tool[2, 3] - p.table_z_m - 0.012
            fg &= ~(valid & (height > tip - 0.003))  # nothing above the fingertips is scene
            fg &= ~self.self_mask(frame)
        m = fg.astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))
        return m.astype(bool)

    def segment(self, frame: Frame) -> list[Blob]:
        key = (frame.seq, frame.stamp)
        if key == self._cache_key:
            return self._cache
        height = self.heights(frame)
        fg = self.foreground(frame, height)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
        raised = np.isfinite(height) & (height > self.p.min_height_m)
        blobs = []
        for i in range(1, n):
            x, y, w, h, area = stats[i]
            if area < self.p.min_area_px:
                continue
            crop = labels[y : y + h, x : x + w] == i
            # The region's 3D points: only those really above the table (closing adds table pixels).
            ys, xs = np.nonzero(crop & raised[y : y + h, x : x + w])
            if len(ys) < 5:
                continue
            pts = self.points_in(frame, ys + y, xs + x)
            mask = np.zeros(labels.shape, dtype=bool)
            mask[y : y + h, x : x + w] = crop
            blob = self.describe((float(x), float(y), float(w), float(h)), mask, pts)
            if blob is not None:
                blobs.append(blob)
        self._cache_key, self._cache = key, blobs
        return blobs

    def describe(self, box: tuple[float, float, float, float], mask: np.ndarray, pts: np.ndarray) -> Blob | None:
        heights = pts[:, 2] - self.p.table_z_m
        top = float(np.percentile(heights, 95))
        # The footprint: the region's points dropped onto the table, in mm for minAreaRect.
        xy = (pts[:, :2] * 1000.0).astype(np.float32)
        (cx, cy), (a, b), angle = cv2.minAreaRect(xy)
        long_side, short_side = (a, b) if a >= b else (b, a)
        theta = math.radians(angle if a >= b else angle + 90.0)
        return Blob(
            box=box,
            mask=mask,
            centre_xy=np.array([cx, cy]) / 1000.0,
            long_m=long_side / 1000.0,
            short_m=short_side / 1000.0,
            height_m=top,
            psi_rad=wrap_axis_angle(theta),
            points=pts,
        )

    # -------------------------------------------------------------- interpretation

    def classify(self, blob: Blob) -> tuple[SizeTemplate | None, float]:
        """The best matching template and a confidence in [0, 1].

        A standing bolt shows little footprint (its head, partly hidden) but
        its height; a lying part shows its length and its height. So the
        placement is decided first (taller than long: standing), then the
        sizes that are well observed in that placement are compared."""
        upright = blob.height_m > 1.3 * blob.long_m
        best, best_err = None, float("inf")
        for tpl in self.templates:
            if tpl.upright != upright:
                continue
            if upright:
                rel_h = (blob.height_m - tpl.height_m) / tpl.height_m
                rel_w = (blob.long_m - tpl.long_m) / max(tpl.long_m, 0.006)
                err = rel_h**2 + 0.05 * rel_w**2
            else:
                rel_l = (blob.long_m - tpl.long_m) / tpl.long_m
                rel_h = (blob.height_m - tpl.height_m) / max(tpl.height_m, 0.006)
                rel_w = (blob.short_m - tpl.short_m) / max(tpl.short_m, 0.006)
                err = rel_l**2 + 0.25 * rel_h**2 + 0.1 * rel_w**2
            if err < best_err:
                best, best_err = tpl, err
        score = math.exp(-best_err / (2 * self.p.size_tolerance**2)) if best is not None else 0.0
        return best, score

    def grasp_point(self, blob: Blob, tpl: SizeTemplate) -> np.ndarray:
        p = self.p
        sizes = BOLT_SIZES.get(tpl.category)
        if tpl.upright:
            xy = upright_axis_xy(blob.points, p.table_z_m, blob.height_m, sizes[0] if sizes else None)
            z = 0.55 * blob.height_m
        elif sizes is not None:
            return lying_grasp(blob.points, p.table_z_m, blob.centre_xy, blob.psi_rad, sizes)
        else:
            xy = blob.centre_xy
            z = 0.5 * blob.height_m
        return np.array([xy[0], xy[1], p.table_z_m + z])


class DepthSegmentationDetector:
    """Detector: every segmented region that matches a category template."""

    def __init__(self, params: DepthSegmentationParams) -> None:
        self.seg = DepthSegmenter(params)
        self.min_score = params.min_score

    def detect(self, frame: Frame) -> list[Detection]:
        out = []
        for blob in self.seg.segment(frame):
            tpl, score = self.seg.classify(blob)
            if tpl is not None and score >= self.min_score:
                out.append(Detection(tpl.category, score, blob.box))
        return out


def _iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


class DepthPoseEstimator:
    """3D grasp pose for each detection: the segmented region under its box (seed 001 §3.2.1)."""

    def __init__(self, params: DepthSegmentationParams) -> None:
        self.seg = DepthSegmenter(params)

    def estimate(self, frame: Frame, detections: Sequence[Detection]) -> list[Candidate]:
        blobs = self.seg.segment(frame)
        out = []
        for i, det in enumerate(detections):
            match = max(blobs, key=lambda b: _iou(b.box, det.box), default=None)
            if match is None or _iou(match.box, det.box) < 0.3:
                continue
            tpl = next((t for t in self.seg.templates if t.category == det.label), None)
            if tpl is None:
                tpl, _ = self.seg.classify(match)
                if tpl is None:
                    continue
            # The pose of the region's own best template (lying or standing) for this category.
            same = [t for t in self.seg.templates if t.category == det.label]
            if same:
                tpl = min(same, key=lambda t: abs(t.height_m - match.height_m))
            p = self.seg.grasp_point(match, tpl)
            psi = 0.0 if tpl.upright else match.psi_rad
            # The tool may have to stay higher than the grasp point: the fingertips reach below it.
            tool = np.array([p[0], p[1], max(p[2], self.seg.p.table_z_m + self.seg.p.min_tool_height_m)])
            out.append(
                Candidate(
                    id=i,
                    detection=det,
                    position_base=p,
                    psi_rad=psi,
                    T_base_grasp=grasp_pose(tool, psi),
                    category=det.label,
                    upright=tpl.upright,
                    size_m=(match.long_m, match.short_m),
                )
            )
        return out
