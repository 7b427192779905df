"""OpenCV's trackers behind pickfsm's Tracker interface, as peers for the evaluation.

Which exist depends on the OpenCV build: opencv-python-headless 5.x has only
MIL (plus the DNN trackers, which need model files) in the main module; CSRT,
KCF and the legacy Boosting, TLD, MedianFlow and MOSSE come with
opencv-contrib-python-headless (the `contrib` extra). `available()` lists
what this installation has, and only those are registered.

OpenCV's trackers report no confidence; the result's `psr` is NaN, and a
failed update (OpenCV returns False) gives no box and `lost=True`. OpenCV's
MOSSE computes its PSR over the whole response, without Bolme's 11×11
exclusion window, and does not expose it either.

The box given to `init` is clipped to the image first: OpenCV's trackers need
it inside (MIL asserts on a box partly outside and raises std::bad_alloc on
one outside entirely; KCF and CSRT assert, or allocate without bound on a box
100× the image). What is left must be at least `MIN_SIDE` × `MIN_SIDE` px,
else `init` raises ValueError: MIL and Boosting never return from `init` on
a 4×4 box (their random Haar-feature sampler finds no feature that fits and
keeps drawing), and CSRT and MOSSE assert on 1×1. 5×5 is the smallest square
every one of them was seen to survive (OpenCV 5.1). MIL also asserts on a
box that fills the image (it finds no negative samples around it); that
cv2.error, like the ValueError, is the caller's to handle (the evaluation
counts it as a failed init). A tracker whose `init` failed is not used:
`update` then raises.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from pickfsm.params import Params
from pickfsm.types import Box, TrackResult

# The least width and height, in px, of the box an OpenCV tracker starts from (see above).
MIN_SIDE = 5


class OpenCVTrackerParams(Params):
    """OpenCV's trackers are run with their own defaults: no parameters."""


def _constructors() -> dict[str, tuple[str, Callable[[], Any] | None]]:
    legacy = getattr(cv2, "legacy", None)

    def find(*names: str) -> Callable[[], Any] | None:
        for name in names:
            mod, _, attr = name.rpartition(".")
            owner = legacy if mod == "legacy" else cv2
            fn = getattr(owner, attr, None) if owner is not None else None
            if fn is not None:
                return fn
        return None

    return {
        "csrt": (
            "OpenCV CSRT (discriminative CF with channel and spatial reliability)",
            find("TrackerCSRT_create", "legacy.TrackerCSRT_create"),
        ),
        "kcf": ("OpenCV KCF (kernelized correlation filter)", find("TrackerKCF_create", "legacy.TrackerKCF_create")),
        "mil": ("OpenCV MIL (multiple-instance learning)", find("TrackerMIL_create", "legacy.TrackerMIL_create")),
        "boosting": ("OpenCV Boosting (online AdaBoost, Grabner et al. 2006)", find("legacy.TrackerBoosting_create")),
        "tld": ("OpenCV TLD (tracking-learning-detection, Kalal et al. 2010)", find("legacy.TrackerTLD_create")),
        "medianflow": ("OpenCV MedianFlow (forward-backward optical flow)", find("legacy.TrackerMedianFlow_create")),
        "mosse": ("OpenCV MOSSE (its PSR has no 11x11 exclusion)", find("legacy.TrackerMOSSE_create")),
    }


def available() -> dict[str, str]:
    """name -> summary of the OpenCV trackers this installation has."""
    return {name: summary for name, (summary, fn) in _constructors().items() if fn is not None}


def missing() -> list[str]:
    return [name for name, (_, fn) in _constructors().items() if fn is None]


class OpenCVTracker:
    """One OpenCV tracker; images arrive as RGB and are handed to OpenCV as BGR."""

    def __init__(self, name: str) -> None:
        summary, fn = _constructors()[name]
        if fn is None:
            raise LookupError(
                f"OpenCV tracker {name!r} is not in this OpenCV build (install opencv-contrib-python-headless)"
            )
        self.name = name
        self._make = fn
        self._t: Any = None
        self._shape = (0, 0)

    def init(self, rgb: np.ndarray, box: Box) -> None:
        self._t = None  # a failed init leaves no half-made tracker behind
        rect = inside_rect(box, rgb.shape[1], rgb.shape[0])
        self._shape = rgb.shape[:2]
        tracker = self._make()
        tracker.init(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), rect)
        self._t = tracker

    def update(self, rgb: np.ndarray) -> TrackResult:
        if self._t is None:
            raise RuntimeError("tracker used before init()")
        try:
            ok, rect = self._t.update(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        except cv2.error:
            ok, rect = False, None
        if not ok or rect is None or rect[2] <= 0 or rect[3] <= 0:
            return TrackResult(None, float("nan"), occluded=False, lost=True)
        return TrackResult(tuple(float(v) for v in rect), float("nan"))  # type: ignore[arg-type]


def inside_rect(box: Box, width: int, height: int) -> tuple[int, int, int, int]:
    """The part of `box` inside a width x height image as OpenCV's integer rectangle.

    Both corners are rounded half up, so an integer-sized box keeps its size
    wherever it lies. Raises ValueError for a box that is not finite or leaves
    less than MIN_SIDE x MIN_SIDE px inside the image (see the module doc)."""
    x, y, w, h = (float(v) for v in box)
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        raise ValueError(f"box {x:g},{y:g},{w:g},{h:g} is not finite")

    def corner(v: float, size: int) -> int:  # rounded half up; clamped before floor() so x + w = inf is fine
        return math.floor(min(max(v + 0.5, 0.0), float(size)))

    left, top = corner(x, width), corner(y, height)
    iw, ih = max(0, corner(x + w, width) - left), max(0, corner(y + h, height) - top)
    if iw < MIN_SIDE or ih < MIN_SIDE:
        raise ValueError(
            f"box {x:g},{y:g},{w:g},{h:g} leaves {iw}x{ih} px inside the {width}x{height} image; "
            f"OpenCV's trackers need at least {MIN_SIDE}x{MIN_SIDE} px"
        )
    return left, top, iw, ih
