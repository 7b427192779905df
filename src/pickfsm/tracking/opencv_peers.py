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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict

from pickfsm.types import Box, TrackResult


class OpenCVTrackerParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _constructors() -> dict[str, tuple[str, Callable[[], Any] | None]]:
    legacy = getattr(cv2, "legacy", None)

    def find(*names: str) -> Callable[[], Any] | None:
        for name in names:
            mod, _, attr = name.rpartition(".")
            owner = legacy if mod == "legacy" else cv2
            fn = getattr(owner, attr, None) if owner is not None else None
            if fn is not None:
                return fn  # type: ignore[no-any-return]
        return None

    return {
        "csrt": ("OpenCV CSRT (discriminative CF with channel and spatial reliability)",
                 find("TrackerCSRT_create", "legacy.TrackerCSRT_create")),
        "kcf": ("OpenCV KCF (kernelized correlation filter)", find("TrackerKCF_create", "legacy.TrackerKCF_create")),
        "mil": ("OpenCV MIL (multiple-instance learning)", find("TrackerMIL_create", "legacy.TrackerMIL_create")),
        "boosting": ("OpenCV Boosting (online AdaBoost, Grabner et al. 2006)", find("legacy.TrackerBoosting_create")),
        "tld": ("OpenCV TLD (tracking-learning-detection, Kalal et al. 2010)", find("legacy.TrackerTLD_create")),
        "medianflow": ("OpenCV MedianFlow (forward-backward optical flow)", find("legacy.TrackerMedianFlow_create")),
        "mosse": ("OpenCV MOSSE (its PSR has no 11x11 exclusion)", find("legacy.TrackerMOSSE_create")),
    }  # fmt: skip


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
            raise LookupError(f"OpenCV tracker {name!r} is not in this OpenCV build (install opencv-contrib-python-headless)")
        self.name = name
        self._make = fn
        self._t: Any = None
        self._shape = (0, 0)

    def init(self, rgb: np.ndarray, box: Box) -> None:
        self._t = self._make()
        x, y, w, h = box
        # OpenCV wants an integer rectangle of at least one pixel.
        rect = (int(round(x)), int(round(y)), max(int(round(w)), 1), max(int(round(h)), 1))
        self._shape = rgb.shape[:2]
        self._t.init(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), rect)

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
