"""Contact and contact-loss decisions from the fingertip force F_g (seed 000 §3.3.2–3.3.3).

Contact (eq. 11): cd(F_g) = F_g > σ, with σ = μ_max + ε_safe (0.8 N in the paper).
Contact loss (eq. 12): ΔF_g(kT) = F_g[N] − F_g[N−k] < −Δ (k = 3, Δ = 0.75 N).

The estimators here turn a batch of (P1, P2, x_f) samples into F_g and apply
both decisions sample by sample, carrying the last k values across batches.
A sample with any NaN or infinite reading is skipped: it never enters a
difference or a threshold; the reading counts it in `gap`, and a batch with
no valid sample is `valid=False` so no state may decide on it. Differences
are taken over consecutive *valid* samples, so a force that fell during a
dropout still shows up as a loss on the first sample after it.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, StrictFloat, StrictInt

from pickfsm.params import MAX_FORCE_N, Params
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.types import ContactReading, ProprioBatch


class ContactThresholds(Params):
    sigma_n: StrictFloat = Field(0.8, gt=0, le=MAX_FORCE_N, description="contact threshold σ = μ_max + ε_safe (eq. 11)")
    delta_n: StrictFloat = Field(0.75, gt=0, le=MAX_FORCE_N, description="contact-loss threshold Δ (eq. 12)")
    k: StrictInt = Field(
        3, ge=1, le=1000, description="contact-loss difference interval in samples (eq. 12; 1000: a second at 1 kHz)"
    )


class ContactEstimatorBase:
    """Shared decision logic; subclasses say how F_g comes from the samples."""

    measures_force = True

    def __init__(self, thresholds: ContactThresholds, model: GripperModel) -> None:
        self.sigma_n = thresholds.sigma_n
        self.delta_n = thresholds.delta_n
        self.k = thresholds.k
        self.model = model
        self.reset()

    def reset(self) -> None:
        self._history = np.zeros(0)
        self._last_f = 0.0
        self._last_x = self.model.x_open_m
        self._last_stamp = 0.0

    def forces(self, batch: ProprioBatch, valid: np.ndarray) -> np.ndarray:
        """F_g at the valid samples of the batch (in order)."""
        raise NotImplementedError

    def update(self, batch: ProprioBatch) -> ContactReading:
        if len(batch) == 0:
            return self._reading(batch, np.zeros(0), valid_any=False, gap=0)
        valid = (
            np.isfinite(batch.p1_kpa) & np.isfinite(batch.p2_kpa) & np.isfinite(batch.x_f_m) & np.isfinite(batch.stamp)
        )
        gap = int(len(batch) - np.count_nonzero(valid))
        if not valid.any():
            return self._reading(batch, np.zeros(0), valid_any=False, gap=gap)
        f = self.forces(batch, valid)
        return self._reading(batch, f, valid_any=True, gap=gap, valid=valid)

    def _reading(
        self,
        batch: ProprioBatch,
        f: np.ndarray,
        *,
        valid_any: bool,
        gap: int,
        valid: np.ndarray | None = None,
    ) -> ContactReading:
        if not valid_any:
            stamp = float(batch.stamp[-1]) if len(batch) and np.isfinite(batch.stamp[-1]) else (self._last_stamp)
            return ContactReading(stamp, self._last_f, self._last_f, False, False, 0.0, self._last_x, False, gap)
        seq = np.concatenate([self._history, f])
        k = self.k
        diffs = seq[k:] - seq[:-k] if len(seq) > k else np.zeros(0)
        delta_min = float(diffs.min()) if len(diffs) else 0.0
        self._history = seq[-k:]
        self._last_f = float(f[-1])
        assert valid is not None
        self._last_x = float(batch.x_f_m[valid][-1])
        self._last_stamp = float(batch.stamp[valid][-1])
        return ContactReading(
            stamp=self._last_stamp,
            f_g_n=self._last_f,
            f_g_max_n=float(f.max()),
            contact=bool((f > self.sigma_n).any()),
            contact_lost=delta_min < -self.delta_n,
            delta_min_n=delta_min,
            x_f_m=self._last_x,
            valid=True,
            gap=gap,
        )


class QuasiStaticContactEstimator(ContactEstimatorBase):
    """F_g from the static balance of the gripper model (no inertia term).

    Exact in a held grasp; in free motion the neglected M·θ̈ shows up as a small
    force, which σ = μ_max + ε_safe must cover (`pickfsm calibrate contact`).
    """

    def forces(self, batch: ProprioBatch, valid: np.ndarray) -> np.ndarray:
        return self.model.static_grip_force(batch.p1_kpa[valid], batch.p2_kpa[valid], batch.x_f_m[valid])
