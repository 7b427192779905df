"""The occlusion-robust part-based correlation-filter tracker of seed 000 §3.2.1.

The target box is split into a grid of overlapping patches ("parts"), each
with its own correlation filter (eq. 5–7, `dcf.FilterBank`) and its own
Peak-to-Sidelobe Ratio (11×11 exclusion window). A filter over the whole
target runs beside them. The target's state is its centre, an in-plane
rotation and a scale along each of its own axes: the camera is on the hand,
so during the approach the target's image moves, turns (the wrist turns the
camera to the grasp angle) and grows (up to ~4× in ~25 frames at 10 Hz).

Each frame:

1. Prediction. Centre, rotation and scale are predicted with damped
   constant-velocity models (scale in log space).
2. Scale search. Every filter samples its patch at its predicted place, in the
   target's frame (turned by the predicted rotation), at three scales around
   the predicted one; the scale whose responses are strongest over the
   reliable filters wins, refined by a parabola through the three scores.
3. Occlusion. A filter is reliable when its PSR is above an absolute floor and
   not far below its own running mean (or above a level that is always
   confident). Parts covered by the gripper or by another object lose their
   peak, so the share of reliable parts measures how much of the target is
   hidden.
4. Location. Each reliable filter votes for the target centre (where it found
   its part, less its offset in the target at the new pose); the centre is the
   PSR-weighted median of the votes, averaged over the votes that agree. The
   rotation comes from the whole-target filter tried at the predicted angle
   and ±3° (refined by a parabola) while nothing is covered, otherwise from a
   weighted Procrustes fit of the agreeing parts on their offsets; the
   per-axis scale from the same parts' spread, blended into the searched
   scale. Both fits only while most of the parts agree: the parts at an
   occluder's edge are pulled by it. The motion model learns only from
   frames where most of the target is seen, and its predicted growth is
   capped.
5. Update. Only agreeing filters with a clear peak learn, from patches in the
   target's frame, so an occluder never becomes part of the model; the
   whole-target filter learns only when no part is covered.
6. Full occlusion. With too few reliable filters the target is hallucinated:
   the state coasts on its velocities (which decay), nothing is learned, the
   result is flagged occluded, and after `lost_after` such frames lost. The
   whole-target filter searches a 3×3 lattice of windows around the predicted
   place at several scales (the camera keeps approaching), and the target is
   re-acquired when the parts then agree there with a clear peak (otherwise
   the tentative move is undone).
7. Lost. After `lost_after` frames in a row with most of the target hidden,
   it may be anywhere: squeezed out of the fingers or dropped, smaller (the
   arm lifts) or larger (the camera kept approaching), or the tracker may be
   following something else. Until most of the parts agree again, the
   whole-target filter is also tried over the whole image every fourth
   frame, at 0.3–2.2 of the tracked scale and, if that ran off, of the scale
   the target had when last seen well, at the tracked rotation and at one
   turned by ±30° (in turn: it may have turned while hidden, the wrist turns
   the camera and a pushed box turns); its best clear peaks are measured
   again in windows centred on them, and the best wins if most of the parts
   agree there, and more of them than where the tracker is. A target is
   never re-acquired where most of its box would be outside the image:
   parts beyond the border see the image's replicated edge.

In the code, `_track` is one frame: the prediction (1, `Motion.carry`), then
`_measure` (2–3), `_locate` (4), `_advance` (4: the pose and the motion model)
and `_learn` (5), or `_coast` (6); `update` adds the search of step 7
(`_search_lost`). Everything a frame changes is one `TrackState`, so each
candidate of that search is tracked from its own copy of the state before the
frame.

The reported box is, as OTB annotates, the axis-aligned extent of the
target's outline carried by the tracked pose, clipped to the image. The
outline is the convex hull of the pixels that differ from the target's
surroundings, found in the first box and measured again in every frame where
most of the target is seen and its surroundings are plain (perspective
changes its shape as the camera comes over it); a measurement that merges
with something else or jumps in size is dropped, and through occlusions the
last one is carried by the pose. `psr` is the median PSR of the agreeing
filters (the best one's when none agrees); `occluded` is set when fewer than
`occluded_below` of the parts are reliable: the box is then a guess.
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field, replace
from typing import Annotated, Literal

import cv2
import numpy as np
from pydantic import Field, Strict, StrictFloat, StrictInt, model_validator

from pickfsm.params import Params
from pickfsm.types import Box, TrackResult

from .dcf import (
    MAX_LAMBDA,
    MAX_PADDING,
    MAX_PERTURBATIONS,
    MAX_PSR,
    MAX_SEED,
    MAX_SIGMA_FACTOR,
    MIN_LAMBDA,
    CorrelationFilter,
    FilterBank,
    perturbed_spectra,
    template_shape,
    to_grey,
)

# Every filter runs at every scale each frame: rows × columns (+1) filters, at most 8 × 8.
GridSide = Annotated[int, Strict(), Field(ge=1, le=8)]
# Scale factors of the re-detection and whole-image searches (relative to the tracked scale).
SearchScale = Annotated[float, Strict(), Field(ge=0.05, le=20.0)]
Turn = Annotated[float, Strict(), Field(ge=-180.0, le=180.0)]  # degrees
MAX_SEARCH = 16  # scales or turns per search: each scale is up to 12 × 9 windows
MAX_RATIO = 4.0  # a change of scale or outline between two frames


class PartCFParams(Params):
    grid: tuple[GridSide, GridSide] = Field((3, 3), description="parts: rows × columns over the target box")
    part_overlap: StrictFloat = Field(0.5, ge=0, le=2, description="each part is (1 + overlap) × its grid cell")
    part_padding: StrictFloat = Field(
        1.5, ge=0, le=MAX_PADDING, description="context around each part in its filter's window"
    )
    part_template_px: StrictInt = Field(32, ge=16, le=128)
    whole_padding: StrictFloat = Field(
        1.5, ge=0, le=MAX_PADDING, description="context around the whole target in its filter"
    )
    whole_template_px: StrictInt = Field(48, ge=16, le=128)
    use_whole: bool = Field(True, description="run a whole-target filter beside the parts")
    sigma_factor: StrictFloat = Field(0.1, gt=0, le=MAX_SIGMA_FACTOR)
    lam: StrictFloat = Field(1e-2, ge=MIN_LAMBDA, le=MAX_LAMBDA)
    learning_rate: StrictFloat = Field(0.1, ge=0, le=1)
    features: Literal["grey", "grey_grad"] = "grey"
    scale_step: StrictFloat = Field(
        1.05, ge=1.0, le=2.0, description="ratio between the scales tried around the prediction"
    )
    scale_count: StrictInt = Field(
        3, ge=1, le=9, description="scales tried (odd): step^-n..step^n around the prediction"
    )
    max_scale_change: StrictFloat = Field(
        1.25, ge=1.0, le=MAX_RATIO, description="largest change of scale in one frame"
    )
    max_scale_rate: StrictFloat = Field(
        1.15, ge=1.0, le=MAX_RATIO, description="largest predicted change of scale per frame"
    )
    shape_weight: StrictFloat = Field(0.8, ge=0, le=1, description="weight of the parts' spread in the per-axis scale")
    shape_min_share: StrictFloat = Field(0.7, ge=0, le=1, description="agreeing parts the rotation and shape fits need")
    rotation: bool = Field(True, description="follow the target's in-plane rotation")
    rotation_weight: StrictFloat = Field(0.7, ge=0, le=1, description="weight of the parts' fit in the rotation")
    rotation_step_deg: StrictFloat = Field(
        3.0, ge=0, le=45.0, description="rotation search of the whole-target filter (0: none)"
    )
    max_rotation_deg: StrictFloat = Field(10.0, ge=0, le=180.0, description="largest change of rotation in one frame")
    velocity_damping: StrictFloat = Field(0.7, ge=0, le=1, description="share of the last motion carried on")
    scale_damping: StrictFloat = Field(
        0.9, ge=0, le=1, description="share of the last scale and rotation change carried on"
    )
    coast_damping: StrictFloat = Field(0.95, ge=0, le=1, description="per-frame decay of the motion while coasting")
    redetect_spacing: StrictFloat = Field(
        0.6, gt=0, le=10.0, description="re-detection lattice step, in whole-filter windows"
    )
    redetect_scales: tuple[SearchScale, ...] = Field(
        (0.8, 1.0, 1.25, 1.6, 2.0), max_length=MAX_SEARCH, description="scales re-detection tries"
    )
    image_search: bool = Field(True, description="search the whole image once the target is lost (see lost_after)")
    search_scales: tuple[SearchScale, ...] = Field(
        (0.3, 0.45, 0.65, 1.0, 1.5, 2.2), max_length=MAX_SEARCH, description="scales of the whole-image search"
    )
    search_turns_deg: tuple[Turn, ...] = Field(
        (-30.0, 30.0),
        max_length=MAX_SEARCH,
        description="turns from the tracked rotation the whole-image search also tries, one per search in turn",
    )
    psr_reliable: StrictFloat = Field(5.0, ge=0, le=MAX_PSR, description="PSR floor of a reliable filter")
    psr_relative: StrictFloat = Field(
        0.35, ge=0, le=1, description="a reliable filter keeps this share of its mean PSR"
    )
    psr_confident: StrictFloat = Field(
        10.0, ge=0, le=MAX_PSR, description="a PSR this high is reliable whatever the filter's mean"
    )
    psr_update: StrictFloat = Field(7.0, ge=0, le=MAX_PSR, description="update a filter only at or above this PSR")
    psr_reacquire: StrictFloat = Field(
        7.0, ge=0, le=MAX_PSR, description="PSR a part needs to re-acquire after full occlusion"
    )
    vote_tolerance: StrictFloat = Field(
        0.2, gt=0, le=10.0, description="votes within this share of the target size agree"
    )
    min_reliable: StrictInt = Field(2, ge=1, le=65, description="fewer agreeing filters than this: full occlusion")
    occluded_below: StrictFloat = Field(0.5, ge=0, le=1, description="flag occluded below this share of reliable parts")
    lost_after: StrictInt = Field(
        10, ge=1, le=10_000, description="hidden frames in a row before the target is lost, and searched"
    )
    min_target_px: StrictFloat = Field(
        12.0, ge=2, le=4096, description="smaller boxes are tracked as this size around the centre"
    )
    outline: bool = Field(True, description="report the extent of the target's outline (else the turned box)")
    outline_refresh: bool = Field(True, description="re-measure the outline while the target is seen")
    outline_change: StrictFloat = Field(
        1.2, ge=1.0, le=MAX_RATIO, description="largest change of the outline's extent in a frame"
    )
    init_perturbations: StrictInt = Field(4, ge=0, le=MAX_PERTURBATIONS)
    seed: StrictInt = Field(0, ge=0, le=MAX_SEED)

    @model_validator(mode="after")
    def _enough_filters(self) -> PartCFParams:
        filters = self.grid[0] * self.grid[1] + int(self.use_whole)
        if self.min_reliable > filters:
            raise ValueError(
                f"min_reliable must be at most the number of filters ({filters}: grid rows × columns"
                f"{' + the whole-target filter' if self.use_whole else ''}); the target would always be occluded"
            )
        return self


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def outline_points(rgb: np.ndarray, box: Box, max_points: int = 48) -> np.ndarray:
    """The target's outline inside its first box, relative to the box centre (px): the convex hull
    of the pixels whose colour differs from the box's surroundings. The box corners when no clear
    outline is found (a textured target filling its box, or one like its background)."""
    x, y, w, h = box
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    H, W = rgb.shape[:2]
    x0, y0, x1, y1 = int(np.floor(x)), int(np.floor(y)), int(np.ceil(x + w)), int(np.ceil(y + h))
    m = max(3, int(0.15 * max(w, h)))
    X0, Y0, X1, Y1 = max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, W), min(y1 + m, H)
    if x1 - x0 < 4 or y1 - y0 < 4 or x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return corners
    region = rgb[Y0:Y1, X0:X1].astype(np.float32)
    ring = np.ones(region.shape[:2], bool)
    ring[y0 - Y0 : y1 - Y0, x0 - X0 : x1 - X0] = False
    if ring.sum() < 10:
        return corners
    fg = _differs_from(region, ring)
    fg[ring] = 0
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    inside = fg[y0 - Y0 : y1 - Y0, x0 - X0 : x1 - X0]
    if inside.sum() < 0.05 * inside.size:
        return corners
    # The target is the largest blob: a neighbour or the gripper reaching into the box is not.
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n > 2:
        fg = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    hull = _pixel_hull(fg, max_points) + [X0, Y0]
    # Hull extent vs the box: an outline much smaller than the box is not the target's.
    ext = hull.max(axis=0) - hull.min(axis=0)
    if ext[0] < 0.7 * w or ext[1] < 0.7 * h:
        return corners
    return hull - [x + w / 2, y + h / 2]


def _differs_from(region: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """uint8 mask of the region's pixels whose colour differs from the surroundings (`ring`): the
    ring's median colour is the reference, and the noise level is robust to other things in it
    (the gripper, a neighbour)."""
    ref = np.median(region[ring], axis=0)
    dist = np.sqrt(((region - ref) ** 2).sum(axis=2))
    noise = float(np.median(dist[ring]))
    return (dist > max(4.0 * noise, 20.0)).astype(np.uint8)


def _pixel_hull(mask: np.ndarray, max_points: int) -> np.ndarray:
    """Convex hull of a mask's pixel squares (not their centres), at most `max_points` vertices."""
    hull = cv2.convexHull(cv2.findNonZero(mask)).reshape(-1, 2).astype(float)
    hull = np.concatenate([hull + d for d in ([0, 0], [1, 0], [0, 1], [1, 1])])
    hull = cv2.convexHull(hull.astype(np.float32)).reshape(-1, 2).astype(float)
    if len(hull) > max_points:
        hull = hull[np.linspace(0, len(hull) - 1, max_points).astype(int)]
    return hull


def measured_outline(
    rgb: np.ndarray, predicted: np.ndarray, max_change: float, max_points: int = 48
) -> np.ndarray | None:
    """The target's outline (image px) measured around its predicted outline (image px): the convex
    hull of the blob that differs from the surroundings and covers most of the prediction. Where
    the blob reaches the image's border, the predicted outline beyond it is kept. None when the
    measurement is not trustworthy: the surroundings are not plain (another object, the gripper),
    the blob reaches the region's edge inside the image (it merges with something) or its extent
    differs from the prediction's (both within the image) by more than `max_change` per axis."""
    H, W = rgb.shape[:2]
    lo, hi = predicted.min(axis=0), predicted.max(axis=0)
    ext = np.minimum(hi, [W, H]) - np.maximum(lo, 0.0)
    if ext.min() < 4:
        return None
    m = np.maximum(6.0, 0.3 * (hi - lo))
    X0, Y0 = max(int(np.floor(lo[0] - m[0])), 0), max(int(np.floor(lo[1] - m[1])), 0)
    X1, Y1 = min(int(np.ceil(hi[0] + m[0])), W), min(int(np.ceil(hi[1] + m[1])), H)
    # A large region is measured at a lower resolution: the outline needs a few pixels' accuracy.
    f = max(1, int(np.ceil(max(X1 - X0, Y1 - Y0) / 160)))
    region = rgb[Y0:Y1:f, X0:X1:f].astype(np.float32)
    inside = np.zeros(region.shape[:2], np.uint8)
    cv2.fillPoly(inside, [np.round((predicted - [X0, Y0]) / f).astype(np.int32)], 1)
    grown = cv2.dilate(inside, np.ones((5, 5), np.uint8), iterations=max(1, int(0.1 * ext.max() / f / 2)))
    ring = grown == 0
    if ring.sum() < 20 or inside.sum() < 16:
        return None
    fg = _differs_from(region, ring)
    if fg[ring].mean() > 0.1:
        return None  # the surroundings are not plain: no clean segmentation here
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    if n < 2:
        return None
    cover = np.bincount(labels[inside > 0], minlength=n)[1:]
    k = 1 + int(np.argmax(cover))
    if cover[k - 1] < 0.3 * inside.sum():
        return None
    x, y, w, h = stats[k, :4]
    at_left, at_top = x == 0, y == 0
    at_right, at_bottom = x + w >= region.shape[1], y + h >= region.shape[0]
    if (at_left and X0 > 0) or (at_top and Y0 > 0) or (at_right and X1 < W) or (at_bottom and Y1 < H):
        return None  # it runs out of the region: merged with something, or far bigger than predicted
    ratio = f * np.array([w, h], float) / np.maximum(ext, 1.0)
    if (ratio > max_change).any() or (ratio < 1.0 / max_change).any():
        return None
    hull = f * _pixel_hull((labels == k).astype(np.uint8), max_points) + [X0, Y0]
    if at_left or at_top or at_right or at_bottom:
        beyond = (predicted < 0).any(axis=1) | (predicted[:, 0] > W) | (predicted[:, 1] > H)
        if beyond.any():
            both = np.concatenate([hull, predicted[beyond]]).astype(np.float32)
            hull = cv2.convexHull(both).reshape(-1, 2).astype(float)
    return hull


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no plain ==
class Pose:
    """Where the target is: its centre (image px), its scale along its own x and y axes (relative
    to the first box) and its in-plane rotation since the first box (rad; image axes, y down).
    Its arrays are never written in place (a new pose replaces the old), so poses can share them."""

    centre: np.ndarray
    axes: np.ndarray
    angle: float

    @property
    def scale(self) -> float:
        """The overall scale: the geometric mean of the two axes."""
        return float(np.sqrt(self.axes.prod()))

    def scaled(self, k: float) -> Pose:
        return Pose(self.centre, self.axes * k, self.angle)

    def turned(self, offsets: np.ndarray) -> np.ndarray:
        """Points given in the target's frame (px at scale 1) in the image's axes, relative to the centre."""
        return (offsets * self.axes) @ _rot(self.angle).T

    def place(self, offsets: np.ndarray) -> np.ndarray:
        """Points given in the target's frame (px at scale 1) in the image (px)."""
        return self.centre + self.turned(offsets)


@dataclass(frozen=True, eq=False)
class Motion:
    """The damped constant-velocity model, per frame: the centre's velocity (px), the log of the
    change of scale and the rotation (rad). Like `Pose`, replaced whole, never written in place."""

    velocity: np.ndarray
    log_growth: float
    spin: float

    @staticmethod
    def still() -> Motion:
        return Motion(np.zeros(2), 0.0, 0.0)

    def carry(self, pose: Pose) -> Pose:
        """`pose` one frame on."""
        axes = pose.axes * float(np.exp(self.log_growth))
        return Pose(pose.centre + self.velocity, axes, pose.angle + self.spin)

    def damped(self, factor: float) -> Motion:
        return Motion(self.velocity * factor, self.log_growth * factor, self.spin * factor)


@dataclass(eq=False)
class TrackState:
    """Everything a frame changes. The lost-mode search (step 7) tracks the frame once per
    candidate, each from its own copy of the state before the frame, and keeps the best one."""

    pose: Pose
    motion: Motion
    parts: FilterBank  # the parts' filters
    whole: FilterBank | None  # the whole-target filter
    outline: np.ndarray  # the target's outline in its own frame (px at scale 1)
    psr_mean: np.ndarray  # running mean PSR per filter (0: none yet)
    psr_last: np.ndarray  # each filter's PSR in the last frame, at the scale chosen
    reliable: np.ndarray  # the filters that agreed on the centre in the last frame
    reliable_share: float = 1.0  # the share of the parts among them (0 when the target is hidden)
    occluded_frames: int = 0  # frames in a row with too few agreeing filters
    hidden_frames: int = 0  # frames in a row with most of the target hidden
    searching: bool = False  # lost: the image is searched until the target is seen well again
    search_tick: int = 0
    seen_axes: np.ndarray = field(default_factory=lambda: np.ones(2))  # the scale when last seen well

    def copy(self) -> TrackState:
        return deepcopy(self)


@dataclass(frozen=True, eq=False)
class Measurement:
    """What the filters saw at the scale that won the search (steps 2–3)."""

    fine_scale: float  # the winning factor on the predicted scale, refined by a parabola
    psr: np.ndarray  # each filter's PSR there
    best_psr: np.ndarray  # each filter's best PSR over the scales tried
    filters: np.ndarray  # the reliable filters (indices)
    found: np.ndarray  # where they found their parts (image px), a row each


class PartCFTracker:
    """Occlusion-robust part-based tracker (seed 000 §3.2.1); see the module docstring."""

    def __init__(self, params: PartCFParams | None = None) -> None:
        self.p = params or PartCFParams()
        self._state: TrackState | None = None
        # The geometry, fixed at init:
        self._offsets = np.zeros((0, 2))  # filter centre − target centre, target px at scale 1 (parts, then whole)
        self._grid_scale = np.zeros(0)  # image px per grid px at scale 1, per filter
        self._n_parts = 0
        self._size = np.zeros(2)  # the first box's w, h (at least min_target_px)

    @property
    def state(self) -> TrackState:
        if self._state is None:
            raise RuntimeError("tracker used before init()")
        return self._state

    @state.setter
    def state(self, state: TrackState) -> None:
        self._state = state

    # ------------------------------------------------------------------ set-up

    def init(self, rgb: np.ndarray, box: Box) -> None:
        p = self.p
        x, y, w, h = (float(v) for v in box)
        w, h = max(w, 1.0), max(h, 1.0)
        grey = to_grey(rgb)
        centre = np.array([x + w / 2.0, y + h / 2.0])
        half = np.array([w / 2, h / 2])
        box_corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        outline = outline_points(rgb, (x, y, w, h)) if p.outline else box_corners
        self._size = np.maximum(np.array([w, h]), p.min_target_px)
        parts, whole = self._train_filters(grey, centre)
        n = len(self._offsets)
        # No reference PSR yet: the PSR on a filter's own training patch is far above any later one.
        self._state = TrackState(
            pose=Pose(centre, np.ones(2), 0.0),
            motion=Motion.still(),
            parts=parts,
            whole=whole,
            outline=outline,
            psr_mean=np.zeros(n),
            psr_last=np.zeros(n),
            reliable=np.ones(n, bool),
        )

    def _train_filters(self, grey: np.ndarray, centre: np.ndarray) -> tuple[FilterBank, FilterBank | None]:
        """The parts' filters on a grid over the target (its size `_size`) and the whole-target
        filter, trained on the first frame; their offsets and grid scales."""
        p = self.p
        w, h = self._size
        rng = np.random.default_rng(p.seed)
        rows, cols = p.grid
        cw, ch = w / cols, h / rows
        pw, ph = cw * (1.0 + p.part_overlap), ch * (1.0 + p.part_overlap)
        offsets = [
            np.array([(c + 0.5) * cw - w / 2.0, (r + 0.5) * ch - h / 2.0]) for r in range(rows) for c in range(cols)
        ]
        self._n_parts = len(offsets)
        (th, tw), gs = template_shape(pw, ph, p.part_padding, p.part_template_px)
        sigma = max(p.sigma_factor * np.sqrt((pw / gs) * (ph / gs)), 0.75)
        parts = FilterBank(len(offsets), (th, tw), sigma, p.lam, p.features)
        grid_scales = [gs] * len(offsets)
        for j, off in enumerate(offsets):
            self._train_initial(parts, j, grey, centre + off, gs, rng)
        whole = None
        if p.use_whole:
            (th, tw), gw = template_shape(w, h, p.whole_padding, p.whole_template_px)
            sigma = max(p.sigma_factor * np.sqrt((w / gw) * (h / gw)), 0.75)
            whole = FilterBank(1, (th, tw), sigma, p.lam, p.features)
            self._train_initial(whole, 0, grey, centre, gw, rng)
            offsets.append(np.zeros(2))
            grid_scales.append(gw)
        self._offsets = np.array(offsets)
        self._grid_scale = np.array(grid_scales)
        return parts, whole

    def _train_initial(
        self, bank: FilterBank, j: int, grey: np.ndarray, c: np.ndarray, gs: float, rng: np.random.Generator
    ) -> None:
        one = CorrelationFilter((bank.th, bank.tw), 1.0, bank.lam, bank.features)
        one.bank.window = bank.window
        spectra = np.stack(perturbed_spectra(one, grey, float(c[0]), float(c[1]), gs, self.p.init_perturbations, rng))
        bank.train(spectra, np.full(len(spectra), j))

    def _outline_at(self, pose: Pose) -> np.ndarray:
        """The target's outline (image px) at `pose`."""
        return pose.place(self.state.outline)

    def _extent(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Corners (top-left, bottom-right) of the outline's axis-aligned extent at `pose`."""
        pts = self._outline_at(pose)
        return pts.min(axis=0), pts.max(axis=0)

    def box(self) -> Box:
        """The extent of the target's outline at the tracked pose (it may reach outside the image)."""
        lo, hi = self._extent(self.state.pose)
        return (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))

    def _visible_share(self, pose: Pose, H: int, W: int) -> float:
        """Share of the target's box at `pose` inside the image."""
        lo, hi = self._extent(pose)
        inside = np.clip(np.minimum(hi, [W, H]) - np.maximum(lo, 0.0), 0.0, None)
        return float(inside.prod() / max((hi - lo).prod(), 1e-9))

    def _visible_box(self, H: int, W: int) -> Box | None:
        """The box clipped to the image (as OTB annotates), None when none of it is inside."""
        x, y, w, h = self.box()
        x0, y0, x1, y1 = max(x, 0.0), max(y, 0.0), min(x + w, float(W)), min(y + h, float(H))
        if x1 - x0 < 1.0 or y1 - y0 < 1.0:
            return None
        return (x0, y0, x1 - x0, y1 - y0)

    # ------------------------------------------------------------------ per frame

    def update(self, rgb: np.ndarray) -> TrackResult:
        p, st = self.p, self.state
        # Every fourth frame: a search (two rotations) costs about as much as three or four updates.
        st.searching = st.searching or st.hidden_frames >= p.lost_after
        search = p.image_search and st.searching and st.search_tick % 4 == 0
        turns = [0.0]
        if p.search_turns_deg:
            turns.append(p.search_turns_deg[(st.search_tick // 4) % len(p.search_turns_deg)])
        st.search_tick = st.search_tick + 1 if st.searching else 0
        before = st.copy() if search else None
        res = self._track(rgb)
        if before is not None and self.state.reliable_share < p.shape_min_share:
            res = self._search_lost(rgb, before, turns, res)
        st = self.state
        st.hidden_frames = st.hidden_frames + 1 if st.reliable_share < p.occluded_below else 0
        if st.reliable_share >= p.shape_min_share:
            # Seen well again: a re-acquisition after a loss is trusted only then (the parts can
            # agree on the gripper's edges at a wrong scale for a while).
            st.searching = False
            st.seen_axes = st.pose.axes.copy()
        return res

    def _search_lost(self, rgb: np.ndarray, before: TrackState, turns: list[float], res: TrackResult) -> TrackResult:
        """Step 7, once the frame has been tracked from `before` (into `res`) and the target is
        still lost (squeezed out, dropped, or followed onto something else): it may be anywhere,
        and smaller (the arm lifts), at a scale relative to the tracked one or, if that ran off, to
        the one it had when last seen well. A candidate from the whole image is kept only if most
        of the parts agree there, and more than where the tracker is. It may also have turned (the
        wrist turns the camera while it is hidden, a pushed box turns): the search also tries it
        turned, by each of `turns` (degrees). Each candidate is tracked from its own copy of `before`."""
        p = self.p
        best, best_share = self.state, self.state.reliable_share
        grey = to_grey(rgb)
        refs = [before.pose.axes]
        ratio = float(np.sqrt((before.seen_axes / before.pose.axes).prod()))
        if not 0.8 <= ratio <= 1.25:
            refs.append(before.seen_axes)
        for axes, turn in [(a, t) for a in refs for t in turns]:
            self.state = st = before.copy()
            at = self._search_image(grey, replace(st.pose, axes=axes, angle=st.pose.angle + float(np.radians(turn))))
            if at is None:
                continue
            st.pose, st.motion, st.occluded_frames = at, Motion.still(), 0
            result = self._track(rgb)
            if st.reliable_share >= p.occluded_below and st.reliable_share > best_share:
                res, best, best_share = result, st, st.reliable_share
        self.state = best
        return res

    def _track(self, rgb: np.ndarray) -> TrackResult:
        """One frame (steps 1–6): predict, measure, locate, then advance and learn; or coast when
        too few filters agree."""
        p, st = self.p, self.state
        grey = to_grey(rgb)
        H, W = grey.shape
        reacquiring = st.occluded_frames > 0
        coast_from = st.pose
        if reacquiring:
            # A tentative move: kept only if the parts then agree there.
            st.pose = self._redetect(grey, p.psr_reacquire)
        predicted = st.motion.carry(st.pose)
        m = self._measure(grey, predicted, p.psr_reacquire if reacquiring else p.psr_reliable)
        st.psr_last = m.psr
        located = self._locate(grey, m, predicted, reacquiring)
        if located is None:
            return self._coast(coast_from, m.best_psr, H, W)
        self._advance(located, reacquiring)
        agreeing = np.flatnonzero(st.reliable)
        self._learn(grey, rgb, agreeing, m.psr)
        psr_out = float(np.median(m.psr[agreeing]))
        box = self._visible_box(H, W)
        if box is None:
            return TrackResult(None, psr_out, occluded=False, lost=True)
        return TrackResult(box, psr_out, occluded=st.reliable_share < p.occluded_below)

    def _measure(self, grey: np.ndarray, predicted: Pose, floor: float) -> Measurement:
        """Steps 2–3: every filter at every scale around the prediction; the scale with the strongest
        responses over the reliable filters (PSR at least `floor`), and where they found their parts."""
        p = self.p
        step, half = p.scale_step, p.scale_count // 2
        factors = (1.0,) if step <= 1.0 else tuple(float(step**e) for e in range(-half, half + 1))
        dx, dy, peak, psr_all = self._detect_all(grey, predicted, factors)
        best_psr = psr_all.max(axis=0)
        # Relative to its own history, but a PSR above `psr_confident` is always reliable.
        rel = best_psr >= np.maximum(floor, np.minimum(p.psr_relative * self.state.psr_mean, p.psr_confident))
        weights = rel.astype(float) if rel.any() else np.ones(len(rel))
        i, fine = self._best_scale((peak * weights[None]).sum(axis=1), factors)
        psr = psr_all[i]
        idx = np.nonzero(rel & (psr >= floor))[0]
        grid_px = self._grid_scale[idx] * (predicted.scale * factors[i])
        shift = np.stack([dx[i, idx], dy[i, idx]], axis=1) * grid_px[:, None]
        found = predicted.scaled(factors[i]).place(self._offsets[idx]) + shift @ _rot(predicted.angle).T
        return Measurement(fine, psr, best_psr, idx, found)

    def _best_scale(self, scores: np.ndarray, factors: tuple[float, ...]) -> tuple[int, float]:
        """The factor with the best score (its index), and its value refined by a parabola."""
        i = int(np.argmax(scores))
        fine = factors[i]
        if 0 < i < len(factors) - 1:
            a, b, c = scores[i - 1 : i + 2]
            den = a - 2 * b + c
            if den < 0:
                fine = factors[i] * float(self.p.scale_step ** float(np.clip(0.5 * (a - c) / den, -1.0, 1.0)))
        return i, fine

    def _detect_all(
        self, grey: np.ndarray, pose: Pose, factors: tuple[float, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every filter at every scale factor: (K, n) arrays dx, dy (grid px, target frame), peak, psr."""
        st = self.state
        P = self._n_parts
        out: list[list[np.ndarray]] = [[], [], [], []]
        for k in factors:
            centres = pose.scaled(k).place(self._offsets[:P])
            scales = np.full(P, self._grid_scale[0] * pose.scale * k)
            res = st.parts.detect(grey, centres, scales, np.arange(P), pose.angle)
            if st.whole is not None:
                whole_scale = np.array([self._grid_scale[-1] * pose.scale * k])
                w_res = st.whole.detect(grey, pose.centre[None], whole_scale, np.zeros(1, int), pose.angle)
                res = tuple(np.concatenate([a, b]) for a, b in zip(res, w_res, strict=False))
            for lst, a in zip(out, res, strict=False):
                lst.append(a)
        dx, dy, peak, psr = (np.stack(lst) for lst in out)
        return dx, dy, peak, psr

    def _locate(self, grey: np.ndarray, m: Measurement, predicted: Pose, reacquiring: bool) -> Pose | None:
        """Step 4: the filters that agree on the centre (flagged in the state), and the pose they give;
        None when too few agree or, re-acquiring, where most of the target is outside the image."""
        p, st = self.p, self.state
        at = predicted.scaled(m.fine_scale)
        votes = m.found - at.turned(self._offsets[m.filters])
        centre, agree = self._consensus(votes, m.psr[m.filters], at.scale)
        agreeing = m.filters[agree] if len(agree) else np.zeros(0, int)
        st.reliable = np.zeros(len(m.psr), bool)
        st.reliable[agreeing] = True
        st.reliable_share = float(st.reliable[: self._n_parts].mean())
        if centre is None or len(agreeing) < p.min_reliable:
            return None
        H, W = grey.shape
        # Parts beyond the border see the image's replicated edge, not the target: a target is
        # re-acquired only where it can be seen (its box at the tracked rotation).
        if reacquiring and self._visible_share(Pose(centre, at.axes, st.pose.angle), H, W) < 0.3:
            return None
        return self._fit(grey, m, agree, Pose(centre, at.axes, at.angle))

    def _fit(self, grey: np.ndarray, m: Measurement, agree: np.ndarray, at: Pose) -> Pose:
        """The pose from the agreeing parts (`agree`: of `m.filters`): rotation and per-axis scale,
        blended into `at`; when the whole target is in view its filter measures the rotation
        directly. The centre is then their weighted mean vote at that pose."""
        p, st = self.p, self.state
        idx, weights = m.filters, m.psr[m.filters]
        sel = agree[idx[agree] < self._n_parts]
        angle_ref = at.angle
        whole_ok = st.whole is not None and bool(st.reliable[-1]) and st.reliable_share >= 0.999
        if whole_ok and p.rotation and p.rotation_step_deg > 0:
            angle_ref = self._search_rotation(grey, at.centre, at.scale, at.angle)
        angle, axes = self._fit_pose(
            m.found[sel], self._offsets[idx[sel]], weights[sel], angle_ref, at.axes, fit_rotation=not whole_ok
        )
        votes = m.found[agree] - Pose(at.centre, axes, angle).turned(self._offsets[idx[agree]])
        w = weights[agree]
        return Pose((votes * w[:, None]).sum(axis=0) / w.sum(), axes, angle)

    def _advance(self, located: Pose, reacquiring: bool) -> None:
        """A confident frame (step 4): the pose moves to `located` (its scale by at most
        `max_scale_change`) and the motion model follows the move."""
        p, st = self.p, self.state
        was, motion = st.pose, st.motion
        lim = p.max_scale_change
        axes_ratio = np.clip(located.axes / was.axes, 1.0 / lim, lim)
        if reacquiring:
            # Re-acquired: no velocity from the jump back onto the target.
            motion = Motion(np.zeros(2), 0.0, motion.spin)
        elif st.reliable_share >= p.occluded_below:
            # The motion model learns only from frames where most of the target is seen, so an
            # occluder sliding in does not drag the coasting velocity along with it.
            motion = Motion(
                p.velocity_damping * (located.centre - was.centre),
                p.scale_damping * float(np.log(np.sqrt(axes_ratio.prod()))),
                p.scale_damping * _wrap(located.angle - was.angle),
            )
        else:
            # Mostly covered: the motion model coasts, and the growth it predicts fades (a scale
            # estimate from a few parts must not compound frame after frame).
            motion = Motion(motion.velocity * p.coast_damping, motion.log_growth * 0.5, motion.spin * 0.5)
        cap = float(np.log(p.max_scale_rate))
        st.motion = replace(motion, log_growth=float(np.clip(motion.log_growth, -cap, cap)))
        st.pose = Pose(located.centre, was.axes * axes_ratio, located.angle)
        st.occluded_frames = 0

    def _learn(self, grey: np.ndarray, rgb: np.ndarray, agreeing: np.ndarray, psr: np.ndarray) -> None:
        """Step 5: the agreeing filters' mean PSR, then those with a clear peak learn (the whole-target
        one only when no part is covered); the outline is re-measured while most of the target is seen."""
        p, st = self.p, self.state
        pm = st.psr_mean[agreeing]
        st.psr_mean[agreeing] = np.where(pm <= 0, psr[agreeing], 0.9 * pm + 0.1 * psr[agreeing])
        if p.learning_rate > 0:
            self._train(grey, agreeing[psr[agreeing] >= p.psr_update])
        if p.outline and p.outline_refresh and st.reliable_share >= p.occluded_below:
            self._refresh_outline(rgb)

    def _refresh_outline(self, rgb: np.ndarray) -> None:
        """The outline re-measured from the image, kept in the target's frame so the pose carries it
        through later occlusions (perspective changes its shape as the camera comes closer)."""
        st = self.state
        found = measured_outline(rgb, self._outline_at(st.pose), self.p.outline_change)
        if found is not None:
            st.outline = ((found - st.pose.centre) @ _rot(st.pose.angle)) / st.pose.axes

    def _train(self, grey: np.ndarray, learn: np.ndarray) -> None:
        """Filters `learn` learn from patches at the tracked pose, in the target's frame."""
        p, st = self.p, self.state
        pose = st.pose
        parts = learn[learn < self._n_parts]
        if len(parts):
            cs = pose.place(self._offsets[parts])
            sc = np.full(len(parts), self._grid_scale[0] * pose.scale)
            st.parts.train(st.parts.spectra(st.parts.sample(grey, cs, sc, pose.angle)), parts, p.learning_rate)
        if st.whole is not None and (learn == self._n_parts).any() and st.reliable_share >= 0.999:
            patch = st.whole.sample(grey, pose.centre[None], np.array([self._grid_scale[-1] * pose.scale]), pose.angle)
            st.whole.train(st.whole.spectra(patch), np.zeros(1, int), p.learning_rate)

    def _consensus(self, votes: np.ndarray, weights: np.ndarray, scale: float) -> tuple[np.ndarray | None, np.ndarray]:
        """PSR-weighted median of the votes, then the weighted mean of the votes near it."""
        if len(votes) == 0:
            return None, np.zeros(0, int)
        med = np.array([_weighted_median(votes[:, d], weights) for d in (0, 1)])
        tol = self.p.vote_tolerance * float(self._size.max()) * scale
        near = np.linalg.norm(votes - med, axis=1) <= max(tol, 2.0)
        if not near.any():
            return None, np.zeros(0, int)
        w = weights[near]
        return (votes[near] * w[:, None]).sum(axis=0) / w.sum(), np.nonzero(near)[0]

    def _search_rotation(self, grey: np.ndarray, c: np.ndarray, scale: float, angle: float) -> float:
        """The whole-target filter at the predicted rotation and one step either side; the best peak,
        refined by a parabola through the three."""
        whole = self.state.whole
        assert whole is not None
        step = np.radians(self.p.rotation_step_deg)
        peaks = []
        for a in (angle - step, angle, angle + step):
            _, _, pk, _ = whole.detect(grey, c[None], np.array([self._grid_scale[-1] * scale]), np.zeros(1, int), a)
            peaks.append(float(pk[0]))
        left, m, r = peaks
        if m >= left and m >= r:
            den = left - 2 * m + r
            return angle + (float(np.clip(0.5 * (left - r) / den, -1, 1)) * step if den < 0 else 0.0)
        return angle + (step if r > left else -step)

    def _fit_pose(
        self,
        found: np.ndarray,
        offsets: np.ndarray,
        w: np.ndarray,
        angle: float,
        axes: np.ndarray,
        fit_rotation: bool = True,
    ) -> tuple[float, np.ndarray]:
        """Rotation and per-axis scale of the found parts against their offsets (weighted least
        squares), blended into the predicted rotation and the searched scale."""
        p = self.p
        if len(found) < 3:
            return angle, axes
        wm = w / w.sum()
        q = found - (wm[:, None] * found).sum(axis=0)
        o = offsets - (wm[:, None] * offsets).sum(axis=0)
        # Both fits only with most of the target in view: the parts at an occluder's edge are pulled by it.
        most_seen = len(found) >= p.shape_min_share * self._n_parts
        if fit_rotation and p.rotation and p.rotation_weight > 0 and most_seen:
            # Weighted Procrustes: the rotation that best turns the offsets onto the found parts.
            M = (wm[:, None, None] * (o * axes)[:, :, None] * q[:, None, :]).sum(axis=0)
            fit = float(np.arctan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1]))
            lim = np.radians(p.max_rotation_deg)
            turn = float(np.clip(_wrap(fit - angle), -lim, lim))
            angle = angle + p.rotation_weight * turn
        if p.shape_weight > 0 and most_seen:
            local = q @ _rot(angle)  # found parts in the target's frame
            out = axes.copy()
            for d in (0, 1):
                od = o[:, d]
                if od.max() - od.min() < 0.3 * self._size[d]:
                    continue
                var = (wm * od * od).sum()
                slope = (wm * od * local[:, d]).sum() / var
                if np.isfinite(slope) and slope > 0:
                    out[d] = axes[d] * float(np.clip(slope / axes[d], 0.8, 1.25)) ** p.shape_weight
            axes = out
        return angle, axes

    def _redetect(self, grey: np.ndarray, threshold: float) -> Pose:
        """While fully occluded: look for the target around the predicted place with the whole-target
        filter over a 3×3 lattice of windows; a clear peak moves the pose there (so that the motion
        then predicts it at the peak)."""
        st = self.state
        pose, velocity = st.pose, st.motion.velocity
        if st.whole is None:
            return pose
        f = st.whole
        gs = self._grid_scale[-1] * pose.scale
        c_pred = pose.centre + velocity
        step = np.array([f.tw, f.th], dtype=float) * gs * self.p.redetect_spacing
        lattice = np.array([[ox, oy] for oy in (-1, 0, 1) for ox in (-1, 0, 1)], dtype=float)
        # The camera keeps approaching while the target is hidden: look at larger scales too.
        scales = np.array(self.p.redetect_scales)
        centres = np.concatenate([c_pred + (lattice * step * k) @ _rot(pose.angle).T for k in scales])
        found = self._whole_peak(grey, pose, centres, np.repeat(scales, len(lattice)), threshold)
        if found is None:
            return pose
        at, k = found
        return Pose(at - velocity, pose.axes * k, pose.angle)

    def _search_image(self, grey: np.ndarray, pose: Pose) -> Pose | None:
        """The whole-target filter over a lattice covering the image at `search_scales` of `pose`'s
        scale, at its rotation: `pose` moved to the best clear peak, at that peak's scale (None
        without one)."""
        f = self.state.whole
        if f is None:
            return None
        H, W = grey.shape
        gs = self._grid_scale[-1] * pose.scale
        cs, ks = [], []
        for k in self.p.search_scales:
            # Windows `redetect_spacing` of a window apart, at most 12 × 9 of them per scale.
            window = np.array([f.tw, f.th], dtype=float) * gs * k
            spacing = np.maximum(window * self.p.redetect_spacing, [W / 12, H / 9])
            # (At least one window, at the image's centre, when the window is larger than the image.)
            x0, y0 = min(spacing[0] / 2, W / 2), min(spacing[1] / 2, H / 2)
            g = np.stack(np.meshgrid(np.arange(x0, W, spacing[0]), np.arange(y0, H, spacing[1])), axis=-1)
            cs.append(g.reshape(-1, 2))
            ks.append(np.full(len(cs[-1]), k))
        found = self._whole_peak(grey, pose, np.concatenate(cs), np.concatenate(ks), self.p.psr_confident)
        if found is None:
            return None
        at, k = found
        return Pose(at, pose.axes * k, pose.angle)

    def _whole_peak(
        self, grey: np.ndarray, pose: Pose, centres: np.ndarray, ks: np.ndarray, threshold: float
    ) -> tuple[np.ndarray, float] | None:
        """The whole-target filter at `pose`'s scale and rotation in windows at `centres` (image px)
        and scale factors `ks`: where its best peak is and at which factor, if that peak's PSR
        reaches `threshold`. A target off a window's centre is dimmed by the cosine window, so the
        three best peaks are measured again in windows centred on them."""
        whole = self.state.whole
        assert whole is not None
        gs = self._grid_scale[-1] * pose.scale
        rot = _rot(pose.angle).T

        def detect(c: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            dx, dy, _, ratio = whole.detect(grey, c, gs * k, np.zeros(len(c), int), pose.angle)
            return c + (np.stack([dx, dy], axis=1) * (gs * k)[:, None]) @ rot, ratio

        at, ratio = detect(centres, ks)
        top = np.argsort(-ratio)[:3]
        at, ratio = detect(at[top], ks[top])
        b = int(np.argmax(ratio))
        if ratio[b] < threshold:
            return None
        return at[b], float(ks[top][b])

    def _coast(self, pose: Pose, best_psr: np.ndarray, H: int, W: int) -> TrackResult:
        """Full occlusion (step 6): the target coasts from `pose` on the motion, which decays; nothing
        is learned."""
        p, st = self.p, self.state
        st.occluded_frames += 1
        st.pose = st.motion.carry(pose)
        st.motion = st.motion.damped(p.coast_damping)
        st.reliable_share = 0.0
        psr = float(best_psr.max(initial=0.0))
        box = self._visible_box(H, W)
        if box is None:
            return TrackResult(None, psr, occluded=True, lost=True)
        return TrackResult(box, psr, occluded=True, lost=st.occluded_frames >= p.lost_after)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])
