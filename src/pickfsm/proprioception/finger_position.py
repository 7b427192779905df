"""Contact for a gripper without proprioception: a rigid parallel gripper under position
control with a force limit reports its finger position only (seed 001's parallel gripper).

Closing, the fingers move at their commanded speed until they meet the part, where the
force limit stops them: *contact* is the fingers at rest (less than `stall_travel_m` of
travel over the last `stall_s`: a window, so the encoder's noise does not read as motion)
while still more than `margin_m` open of the closed position (at or below it nothing is between them,
which the states read from x_f as for the soft gripper). There is no force: F_g is NaN,
*contact loss* (eq. 12) is never reported, and the states that need F_g (phase 2's
force and μ* checks, phase 3's force drop, the release by force) say so and decide on
the finger position alone (`measures_force` is False). Pressures in the samples are
ignored; a sample whose stamp or x_f is not finite is skipped and counted in `gap`.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pydantic import Field, StrictFloat

from pickfsm.params import MAX_FORCE_N, Params
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.types import ContactReading, ProprioBatch


class FingerPositionParams(Params):
    stall_s: StrictFloat = Field(0.03, gt=0, le=10, description="window over which the fingers must be at rest")
    stall_travel_m: StrictFloat = Field(
        3e-4, gt=0, le=0.1, description="finger travel over stall_s below which they are at rest"
    )
    margin_m: StrictFloat = Field(
        0.001, ge=0, le=0.1, description="open by more than this above the closed position to count as contact"
    )
    # The protocol's thresholds, for states that print them; no force is compared with them.
    sigma_n: StrictFloat = Field(0.8, gt=0, le=MAX_FORCE_N, description="unused: no force is measured")
    delta_n: StrictFloat = Field(0.75, gt=0, le=MAX_FORCE_N, description="unused: no force is measured")


class FingerPositionContact:
    measures_force = False
    k = 1

    def __init__(self, params: FingerPositionParams, model: GripperModel) -> None:
        self.params = params
        self.sigma_n = params.sigma_n
        self.delta_n = params.delta_n
        self.closed_x_f_m = model.closed_x_f_m
        self.reset()

    def reset(self) -> None:
        self._window: deque[tuple[float, float]] = deque()
        self._last: tuple[float, float] = (math.nan, math.nan)

    def update(self, batch: ProprioBatch) -> ContactReading:
        valid = np.isfinite(batch.stamp) & np.isfinite(batch.x_f_m)
        gap = int(len(batch) - np.count_nonzero(valid))
        t, x = batch.stamp[valid], batch.x_f_m[valid]
        if len(t) == 0:
            last_t, last_x = self._last
            return ContactReading(last_t, math.nan, math.nan, False, False, math.nan, last_x, False, gap)
        contact = False
        for ti, xi in zip(t.tolist(), x.tolist(), strict=True):
            contact |= self._at_rest_open(ti, xi)
        self._last = (float(t[-1]), float(x[-1]))
        return ContactReading(float(t[-1]), math.nan, math.nan, contact, False, math.nan, float(x[-1]), True, gap)

    def _at_rest_open(self, t: float, x: float) -> bool:
        """One sample: have the fingers moved less than stall_travel_m over the last stall_s, open?"""
        p, window = self.params, self._window
        window.append((t, x))
        while len(window) > 1 and t - window[1][0] >= p.stall_s:
            window.popleft()  # keep one sample at least stall_s old
        t0 = window[0][0]
        if t - t0 < p.stall_s:
            return False
        xs = [xi for _, xi in window]
        return max(xs) - min(xs) < p.stall_travel_m and x > self.closed_x_f_m + p.margin_m
