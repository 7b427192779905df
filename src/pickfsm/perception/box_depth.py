"""From a detector's box to a grasp (seed 001 §3.2.1–3.2.2): the bolt segmented inside its box.

The detector says where a bolt is and which it is; depth says where it lies in 3D. For each box:

1. the pixels of the box that stand above the table plane (the depth segmenter's foreground, with
   its self filter and its colour test for the holes metal leaves in stereo depth), and of them the
   largest connected region: the bolt, not a neighbour's corner reaching into the box;
2. only pixels with valid depth give 3D points (back-projected with K and T_base_cam); a box with
   fewer than `min_valid_px` of them is reported as "no valid depth" (`rejections`) and yields no
   candidate, never a point guessed from a hole;
3. the region's footprint on the table gets a minimum-area rectangle: ψ and the long and short
   sides; its height above the table, against the detected category's upright and lying sizes,
   tells upright from lying;
4. the grasp point is mid-shank (`shank_fit`: the shank's circle of the category's diameter
   fitted to the side the camera sees, lying or standing, and a lying bolt's head told by its
   taller end); `Candidate.axis_point` gives the second point along the axis of a two-point
   (dexterous-hand) grasp.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from pydantic import Field, StrictFloat, StrictInt

from pickfsm.perception.depth_segmentation import Blob, DepthSegmentationParams, DepthSegmenter, SizeTemplate
from pickfsm.perception.table_plane import grasp_pose
from pickfsm.types import Candidate, Detection, Frame


class BoxDepthParams(DepthSegmentationParams):
    min_valid_px: StrictInt = Field(8, ge=3, le=4096 * 4096, description="fewer 3D points: no valid depth")
    label_size_tolerance: StrictFloat = Field(
        0.35, gt=0, le=10, description="relative size error past which depth's metric size overrules the label"
    )


class BoxDepthPoseEstimator:
    """3D grasp pose for each detection from the depth inside its own box."""

    def __init__(self, params: BoxDepthParams) -> None:
        self.p = params
        self.seg = DepthSegmenter(params)
        self.rejections: list[tuple[Detection, str]] = []  # the last frame's boxes without a pose, and why

    def estimate(self, frame: Frame, detections: Sequence[Detection]) -> list[Candidate]:
        self.rejections = []
        if not detections:
            return []
        height = self.seg.heights(frame)
        fg = self.seg.foreground(frame, height)
        raised = np.isfinite(height) & (height > self.p.min_height_m) & (height < self.p.max_height_m)
        out = []
        for i, det in enumerate(detections):
            blob = self._region(frame, det, fg, raised)
            if isinstance(blob, str):
                self.rejections.append((det, blob))
                continue
            out.append(self._candidate(i, det, blob))
        return out

    def _region(self, frame: Frame, det: Detection, fg: np.ndarray, raised: np.ndarray) -> Blob | str:
        """The bolt's region inside the box, or why there is none."""
        x, y, w, h = det.box
        x0, y0 = max(int(np.floor(x)), 0), max(int(np.floor(y)), 0)
        x1, y1 = min(int(np.ceil(x + w)), frame.width), min(int(np.ceil(y + h)), frame.height)
        if x1 <= x0 or y1 <= y0:
            return "box outside the image"
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg[y0:y1, x0:x1].astype(np.uint8), connectivity=8)
        if n < 2:
            return "nothing above the table in the box"
        region = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        ys, xs = np.nonzero(region & raised[y0:y1, x0:x1])
        if len(ys) < self.p.min_valid_px:
            return "no valid depth"
        pts = self.seg.points_in(frame, ys + y0, xs + x0)
        mask = np.zeros(fg.shape, dtype=bool)
        mask[y0:y1, x0:x1] = region
        blob = self.seg.describe((float(x0), float(y0), float(x1 - x0), float(y1 - y0)), mask, pts)
        return blob if blob is not None else "no valid depth"

    def _placement(self, det: Detection, blob: Blob) -> SizeTemplate | None:
        """The detected category's template (upright or lying) whose height is nearest the region's;
        the template depth's metric sizes match best where those of the label are far off (an image
        label says size in pixels, and is wrong when the camera is nearer than in training)."""
        same = [t for t in self.seg.templates if t.category == det.label]
        if not same:
            return self.seg.classify(blob)[0]
        tpl = min(same, key=lambda t: abs(np.log(max(blob.height_m, 1e-4) / t.height_m)))
        if _size_error(blob, tpl) <= self.p.label_size_tolerance:
            return tpl
        return self.seg.classify(blob)[0] or tpl

    def _candidate(self, i: int, det: Detection, blob: Blob) -> Candidate:
        tpl = self._placement(det, blob)
        upright = bool(tpl is not None and tpl.upright)
        p = self.seg.grasp_point(blob, tpl) if tpl is not None else np.array([*blob.centre_xy, blob.height_m / 2])
        psi = 0.0 if upright else blob.psi_rad
        tool = np.array([p[0], p[1], max(p[2], self.p.table_z_m + self.p.min_tool_height_m)])
        return Candidate(
            id=i,
            detection=det,
            position_base=p,
            psi_rad=psi,
            T_base_grasp=grasp_pose(tool, psi),
            category=tpl.category if tpl is not None else det.label,
            upright=upright,
            size_m=(blob.long_m, blob.short_m) if not upright else (blob.height_m, blob.long_m),
        )


def _size_error(blob: Blob, tpl: SizeTemplate) -> float:
    """The larger relative error of the region's height and its long side against the template's
    (upright: the footprint is the head; lying: the long side is the bolt's length)."""
    return max(abs(blob.height_m - tpl.height_m) / tpl.height_m, abs(blob.long_m - tpl.long_m) / tpl.long_m)
