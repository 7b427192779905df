"""A normalised cross-correlation template tracker with scale search.

The classic baseline: the target's appearance is a grey-level template; each
frame it is searched for around its last position at a few scales with
`cv2.matchTemplate` (TM_CCOEFF_NORMED), and the best match becomes the new
box. The template is refreshed slowly while the match is good, and never
while it is poor (so an occluder does not become the target). The peak
correlation is the confidence; below `occluded_below` the result is flagged
occluded (the box is held where it was), and after `lost_after` poor frames
in a row the target is lost. Scale search follows the growth of the target
as an eye-in-hand camera approaches it.
"""

from __future__ import annotations

from typing import Annotated

import cv2
import numpy as np
from pydantic import Field, Strict, StrictFloat, StrictInt

from pickfsm.params import Params
from pickfsm.types import Box, TrackResult

# A resize of the template per frame: its pixels, and the matching cost, grow with the square.
TemplateScale = Annotated[float, Strict(), Field(ge=0.1, le=10.0)]


class TemplateTrackerParams(Params):
    search_factor: StrictFloat = Field(2.5, gt=1, le=10.0, description="search window / target size")
    scales: tuple[TemplateScale, ...] = Field(
        (0.94, 1.0, 1.06, 1.12), min_length=1, max_length=16, description="template scales matched every frame"
    )
    padding: StrictFloat = Field(0.25, ge=0, le=2.0, description="context kept around the box in the template")
    learning_rate: StrictFloat = Field(0.15, ge=0, le=1)
    update_above: StrictFloat = Field(0.7, ge=-1, le=1, description="refresh the template only above this NCC")
    occluded_below: StrictFloat = Field(0.45, ge=-1, le=1)
    lost_after: StrictInt = Field(8, ge=1, le=10_000, description="poor frames in a row before the target is lost")
    min_size_px: StrictInt = Field(8, ge=2, le=512, description="smaller targets get a template this large")


def _grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) if rgb.ndim == 3 else rgb.astype(np.float32)


class TemplateTracker:
    def __init__(self, params: TemplateTrackerParams) -> None:
        self.p = params
        self._template: np.ndarray | None = None
        self._box: Box | None = None
        self._poor = 0

    def _padded(self, box: Box) -> tuple[int, int, int, int]:
        x, y, w, h = box
        pw, ph = w * (1 + 2 * self.p.padding), h * (1 + 2 * self.p.padding)
        cx, cy = x + w / 2, y + h / 2
        return int(round(cx - pw / 2)), int(round(cy - ph / 2)), max(int(round(pw)), 2), max(int(round(ph)), 2)

    def _cut(self, grey: np.ndarray, box: Box) -> np.ndarray:
        x, y, w, h = self._padded(box)
        H, W = grey.shape
        patch = np.zeros((h, w), np.float32)
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
        if x1 > x0 and y1 > y0:
            patch[y0 - y : y1 - y, x0 - x : x1 - x] = grey[y0:y1, x0:x1]
        return patch

    def init(self, rgb: np.ndarray, box: Box) -> None:
        if box[2] < self.p.min_size_px or box[3] < self.p.min_size_px:
            # Small targets are tracked with a minimum template size around their centre.
            cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
            s = float(self.p.min_size_px)
            box = (cx - max(box[2], s) / 2, cy - max(box[3], s) / 2, max(box[2], s), max(box[3], s))
        self._box = tuple(float(v) for v in box)  # type: ignore[assignment]
        self._template = self._cut(_grey(rgb), self._box)  # type: ignore[arg-type]
        self._poor = 0

    def update(self, rgb: np.ndarray) -> TrackResult:
        if self._template is None or self._box is None:
            raise RuntimeError("tracker used before init()")
        grey = _grey(rgb)
        H, W = grey.shape
        x, y, w, h = self._box
        cx, cy = x + w / 2, y + h / 2
        best = (-2.0, self._box)
        for s in self.p.scales:
            tw, th = self._template.shape[1] * s, self._template.shape[0] * s
            tmpl = cv2.resize(self._template, (max(int(round(tw)), 2), max(int(round(th)), 2)))
            sw, sh = tmpl.shape[1] * self.p.search_factor, tmpl.shape[0] * self.p.search_factor
            x0, y0 = int(max(0, cx - sw / 2)), int(max(0, cy - sh / 2))
            x1, y1 = int(min(W, cx + sw / 2)), int(min(H, cy + sh / 2))
            region = grey[y0:y1, x0:x1]
            if region.shape[0] < tmpl.shape[0] or region.shape[1] < tmpl.shape[1] or tmpl.std() < 1e-3:
                continue
            res = cv2.matchTemplate(region, tmpl, cv2.TM_CCOEFF_NORMED)
            _, peak, _, loc = cv2.minMaxLoc(res)
            if peak > best[0]:
                bw, bh = w * s, h * s
                bcx = x0 + loc[0] + tmpl.shape[1] / 2
                bcy = y0 + loc[1] + tmpl.shape[0] / 2
                best = (float(peak), (bcx - bw / 2, bcy - bh / 2, bw, bh))
        peak, box = best
        if peak < self.p.occluded_below:
            self._poor += 1
            return TrackResult(self._box, peak, occluded=True, lost=self._poor >= self.p.lost_after)
        self._poor = 0
        if box[0] + box[2] < 0 or box[1] + box[3] < 0 or box[0] > W or box[1] > H:
            return TrackResult(None, peak, lost=True)
        self._box = box
        patch = self._cut(grey, box)
        resized_old = cv2.resize(self._template, (patch.shape[1], patch.shape[0]))
        if peak > self.p.update_above:
            self._template = (1 - self.p.learning_rate) * resized_old + self.p.learning_rate * patch
        else:
            self._template = resized_old
        return TrackResult(box, peak)
