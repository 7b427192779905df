"""The occlusion-robust part-based correlation-filter tracker of seed 000 §3.2.1.

The target box is split into a grid of overlapping patches ("parts"), each
with its own correlation filter (eq. 5–7, `dcf.CorrelationFilter`) and its
own Peak-to-Sidelobe Ratio (11×11 exclusion window). A filter over the whole
target runs beside them. Each frame:

1. Prediction. The camera is on the hand and approaches the target, so the
   target's image moves smoothly and grows steadily (up to ~4× in ~25 frames
   at 10 Hz). Centre and scale are predicted with damped constant-velocity
   models (the scale in log space), and every filter searches around its
   predicted place.
2. Scale. Every filter is evaluated at three scales around the predicted one;
   the scale whose responses are strongest over the reliable filters wins,
   refined by a parabola through the three scores.
3. Occlusion. A filter is reliable when its PSR is above an absolute floor
   and not far below its own running mean. Parts covered by the gripper or by
   another object lose their peak, so the count of reliable parts measures how
   much of the target is hidden.
4. Location. Each reliable filter votes for the target centre (its peak minus
   its offset in the target, at the new scale); the centre is the PSR-weighted
   median of the votes, averaged over the votes that agree with it.
5. Update. Only reliable filters whose vote agrees are updated, so an
   occluder never becomes part of the model; the whole-target filter learns
   only when no part is covered.
6. Full occlusion. With too few reliable parts the target is "hallucinated":
   the box coasts on the predicted motion and scale (the velocities decay),
   nothing is learned, and the result is flagged occluded; after `lost_after`
   such frames it is also flagged lost. The search keeps running at the
   predicted place with a wider window, and the target is re-acquired as soon
   as enough parts agree again with a clear peak.

The result's `psr` is the median PSR of the reliable filters (the best one's
when none is reliable); `occluded` is set when fewer than
`occluded_below` of the parts are reliable — the box is then a guess.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pickfsm.types import Box, TrackResult

from .dcf import CorrelationFilter, FilterBank, perturbed_spectra, template_shape, to_grey


class PartCFParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    grid: tuple[int, int] = Field((3, 3), description="parts: rows × columns over the target box")
    part_overlap: float = Field(0.5, ge=0, le=2, description="each part is (1 + overlap) × its grid cell")
    part_padding: float = Field(1.5, ge=0, description="context around each part in its filter's window")
    part_template_px: int = Field(32, ge=16, le=128)
    whole_padding: float = Field(1.5, ge=0, description="context around the whole target in its filter")
    whole_template_px: int = Field(48, ge=16, le=128)
    use_whole: bool = Field(True, description="run a whole-target filter beside the parts")
    sigma_factor: float = Field(0.1, gt=0)
    lam: float = Field(1e-2, gt=0)
    learning_rate: float = Field(0.1, ge=0, le=1)
    features: Literal["grey", "grey_grad"] = "grey"
    scale_step: float = Field(1.05, ge=1.0, description="scales tried around the prediction: step^-1, 1, step")
    max_scale_change: float = Field(1.25, ge=1.0, description="largest change of scale in one frame")
    shape_weight: float = Field(0.5, ge=0, le=1, description="weight of the parts' spread in the per-axis scale")
    velocity_damping: float = Field(0.7, ge=0, le=1, description="share of the last motion carried on")
    scale_damping: float = Field(0.9, ge=0, le=1, description="share of the last scale change carried on")
    coast_damping: float = Field(0.95, ge=0, le=1, description="per-frame decay of the motion while coasting")
    redetect_spacing: float = Field(0.6, gt=0, description="re-detection lattice step, in whole-filter windows")
    psr_reliable: float = Field(5.0, ge=0, description="PSR floor of a reliable filter")
    psr_relative: float = Field(0.35, ge=0, le=1, description="a reliable filter keeps this share of its mean PSR")
    psr_update: float = Field(7.0, ge=0, description="update a filter only at or above this PSR")
    psr_reacquire: float = Field(7.0, ge=0, description="PSR a part needs to re-acquire after full occlusion")
    vote_tolerance: float = Field(0.2, gt=0, description="votes within this share of the target size agree")
    min_reliable: int = Field(2, ge=1, description="fewer reliable filters than this: full occlusion")
    occluded_below: float = Field(0.5, ge=0, le=1, description="flag occluded below this share of reliable parts")
    lost_after: int = Field(10, ge=1, description="fully occluded frames in a row before the target is lost")
    min_target_px: float = Field(12.0, ge=2, description="smaller boxes are tracked as this size around the centre")
    init_perturbations: int = Field(4, ge=0)
    seed: int = 0


class PartCFTracker:
    """Occlusion-robust part-based tracker (seed 000 §3.2.1); see the module docstring."""

    def __init__(self, params: PartCFParams | None = None) -> None:
        self.p = params or PartCFParams()
        self.bank: FilterBank | None = None  # the parts' filters
        self.whole: FilterBank | None = None  # the whole-target filter
        self._offsets = np.zeros((0, 2))  # filter centre − target centre, target px at scale 1 (parts, then whole)
        self._grid_scale = np.zeros(0)  # image px per grid px at scale 1, per filter
        self._psr_mean = np.zeros(0)  # running mean PSR per filter (0: none yet)
        self.psr_last = np.zeros(0)
        self.reliable = np.zeros(0, bool)
        self._n_parts = 0
        self._c = np.zeros(2)
        self._size = np.zeros(2)
        self._reported = np.zeros(2)  # the box size asked for at init (may be below min_target_px)
        self._scale = 1.0  # isotropic scale of the filters' windows (geometric mean of _axes)
        self._axes = np.ones(2)  # the box's scale along x and y (relative to the initial box)
        self._v = np.zeros(2)
        self._log_rate = 0.0  # log of the predicted scale change per frame
        self._occluded_frames = 0
        self.reliable_share = 1.0

    # ------------------------------------------------------------------ set-up

    def init(self, rgb: np.ndarray, box: Box) -> None:
        p = self.p
        x, y, w, h = (float(v) for v in box)
        grey = to_grey(rgb)
        self._c = np.array([x + w / 2.0, y + h / 2.0])
        self._reported = np.array([max(w, 1.0), max(h, 1.0)])
        self._size = np.maximum(self._reported, p.min_target_px)
        w, h = self._size
        self._scale, self._v, self._log_rate, self._occluded_frames = 1.0, np.zeros(2), 0.0, 0
        self._axes = np.ones(2)
        rng = np.random.default_rng(p.seed)
        rows, cols = p.grid
        cw, ch = w / cols, h / rows
        pw, ph = cw * (1.0 + p.part_overlap), ch * (1.0 + p.part_overlap)
        offsets = [np.array([(c + 0.5) * cw - w / 2.0, (r + 0.5) * ch - h / 2.0]) for r in range(rows) for c in range(cols)]
        self._n_parts = len(offsets)
        (th, tw), gs = template_shape(pw, ph, p.part_padding, p.part_template_px)
        sigma = max(p.sigma_factor * np.sqrt((pw / gs) * (ph / gs)), 0.75)
        self.bank = FilterBank(len(offsets), (th, tw), sigma, p.lam, p.features)
        grid_scales = [gs] * len(offsets)
        for j, off in enumerate(offsets):
            self._train_initial(self.bank, j, grey, self._c + off, gs, rng)
        self.whole = None
        if p.use_whole:
            (th, tw), gw = template_shape(w, h, p.whole_padding, p.whole_template_px)
            sigma = max(p.sigma_factor * np.sqrt((w / gw) * (h / gw)), 0.75)
            self.whole = FilterBank(1, (th, tw), sigma, p.lam, p.features)
            self._train_initial(self.whole, 0, grey, self._c, gw, rng)
            offsets.append(np.zeros(2))
            grid_scales.append(gw)
        self._offsets = np.array(offsets)
        self._grid_scale = np.array(grid_scales)
        n = len(offsets)
        # No reference PSR yet: the PSR on a filter's own training patch is far above any later one.
        self._psr_mean = np.zeros(n)
        self.psr_last = np.zeros(n)
        self.reliable = np.ones(n, bool)
        self.reliable_share = 1.0

    def _train_initial(self, bank: FilterBank, j: int, grey: np.ndarray, c: np.ndarray, gs: float,
                       rng: np.random.Generator) -> None:  # fmt: skip
        one = CorrelationFilter((bank.th, bank.tw), 1.0, bank.lam, bank.features)
        one.bank.window = bank.window
        spectra = np.stack(perturbed_spectra(one, grey, float(c[0]), float(c[1]), gs, self.p.init_perturbations, rng))
        bank.train(spectra, np.full(len(spectra), j))

    def box(self) -> Box:
        """The target's box (it may reach outside the image)."""
        w, h = self._reported * self._axes
        return (float(self._c[0] - w / 2), float(self._c[1] - h / 2), float(w), float(h))

    def _visible_box(self, H: int, W: int) -> Box | None:
        """The box clipped to the image (as OTB annotates), None when none of it is inside."""
        x, y, w, h = self.box()
        x0, y0, x1, y1 = max(x, 0.0), max(y, 0.0), min(x + w, float(W)), min(y + h, float(H))
        if x1 - x0 < 1.0 or y1 - y0 < 1.0:
            return None
        return (x0, y0, x1 - x0, y1 - y0)

    # ------------------------------------------------------------------ per frame

    def _detect_all(self, grey: np.ndarray, c: np.ndarray, axes: np.ndarray, scale: float,
                    factors: tuple[float, ...]) -> tuple[np.ndarray, ...]:  # fmt: skip
        """Every filter at every scale factor: (K, n) arrays dx, dy (grid px), peak, psr."""
        assert self.bank is not None
        P, K = self._n_parts, len(factors)
        k = np.repeat(np.array(factors), P)
        off = np.tile(self._offsets[:P], (K, 1))
        centres = c + off * (axes * 1.0)[None] * k[:, None]
        scales = self._grid_scale[0] * scale * k
        out = [a.reshape(K, P) for a in self.bank.detect(grey, centres, scales, np.tile(np.arange(P), K))]
        if self.whole is not None:
            kk = np.array(factors)
            w_out = self.whole.detect(grey, np.repeat(c[None], K, axis=0), self._grid_scale[-1] * scale * kk,
                                      np.zeros(K, int))  # fmt: skip
            out = [np.concatenate([a, b.reshape(K, 1)], axis=1) for a, b in zip(out, w_out)]
        return tuple(out)

    def update(self, rgb: np.ndarray) -> TrackResult:
        if self.bank is None:
            raise RuntimeError("tracker used before init()")
        p = self.p
        grey = to_grey(rgb)
        H, W = grey.shape
        full_occlusion = self._occluded_frames > 0
        if full_occlusion:
            self._redetect(grey)
        # 1. prediction
        c_pred = self._c + self._v
        rate = float(np.exp(self._log_rate))
        s_pred = self._scale * rate
        axes_pred = self._axes * rate
        step = p.scale_step
        factors = (1.0,) if step <= 1.0 else (1.0 / step, 1.0, step)
        # 2. every filter at every scale
        dx, dy, peak, psr_all = self._detect_all(grey, c_pred, axes_pred, s_pred, factors)
        n = dx.shape[1]
        best_psr = psr_all.max(axis=0)
        floor = p.psr_reacquire if full_occlusion else p.psr_reliable
        rel = best_psr >= np.maximum(floor, p.psr_relative * self._psr_mean)
        # Scale: the factor with the strongest responses over the reliable filters.
        weights = rel.astype(float) if rel.any() else np.ones(n)
        scores = (peak * weights[None]).sum(axis=1)
        i_best = int(np.argmax(scores))
        k_best = factors[i_best]
        k_fine = k_best
        if len(factors) == 3 and i_best == 1:
            a, b, c = scores
            den = a - 2 * b + c
            if den < 0:
                k_fine = float(step ** float(np.clip(0.5 * (a - c) / den, -1.0, 1.0)))
        s_det = s_pred * k_best
        axes_new = axes_pred * k_fine
        # 3-4. where each reliable filter found its part, at the chosen scale
        d_psr = psr_all[i_best]
        self.psr_last = d_psr
        use = rel & (d_psr >= floor)
        idx = np.nonzero(use)[0]
        found = (c_pred + self._offsets[idx] * axes_pred * k_best
                 + np.stack([dx[i_best, idx], dy[i_best, idx]], axis=1) * (self._grid_scale[idx] * s_det)[:, None])  # fmt: skip
        vw = d_psr[idx]
        parts_only = idx < self._n_parts
        # The box's shape: the spread of the found parts against their offsets, per axis.
        axes_new = self._fit_axes(found[parts_only], self._offsets[idx[parts_only]], vw[parts_only], axes_new)
        votes = found - self._offsets[idx] * axes_new
        centre, agree = self._consensus(votes, vw, float(np.sqrt(axes_new.prod())))
        agree_idx = idx[agree] if len(agree) else np.zeros(0, int)
        self.reliable = np.zeros(n, bool)
        self.reliable[agree_idx] = True
        self.reliable_share = float(self.reliable[: self._n_parts].mean())
        if centre is None or len(agree_idx) < p.min_reliable:
            return self._hallucinate(best_psr, H, W)
        # A confident update: motion and scale velocities follow the measurement.
        lim = p.max_scale_change
        axes_ratio = np.clip(axes_new / self._axes, 1.0 / lim, lim)
        ratio = float(np.sqrt(axes_ratio.prod()))
        if full_occlusion:
            self._v[:] = 0.0  # re-acquired: no velocity from the jump back onto the target
        else:
            self._v = p.velocity_damping * (centre - self._c)
            self._log_rate = p.scale_damping * float(np.log(ratio))
        self._c = centre
        self._axes = self._axes * axes_ratio
        self._scale = float(np.sqrt(self._axes.prod()))
        self._occluded_frames = 0
        pm = self._psr_mean[agree_idx]
        self._psr_mean[agree_idx] = np.where(pm <= 0, d_psr[agree_idx], 0.9 * pm + 0.1 * d_psr[agree_idx])
        # 5. learn from the agreeing filters only; the whole-target one only when no part is covered
        if p.learning_rate > 0:
            learn = agree_idx[d_psr[agree_idx] >= p.psr_update]
            parts = learn[learn < self._n_parts]
            if len(parts):
                cs = self._c + self._offsets[parts] * self._axes
                sc = np.full(len(parts), self._grid_scale[0] * self._scale)
                Z = self.bank.spectra(self.bank.sample(grey, cs, sc))
                self.bank.train(Z, parts, p.learning_rate)
            if self.whole is not None and (learn == self._n_parts).any() and self.reliable_share >= 0.999:
                Z = self.whole.spectra(self.whole.sample(grey, self._c[None], np.array([self._grid_scale[-1] * self._scale])))
                self.whole.train(Z, np.zeros(1, int), p.learning_rate)
        psr_out = float(np.median(d_psr[agree_idx]))
        box = self._visible_box(H, W)
        if box is None:
            return TrackResult(None, psr_out, occluded=False, lost=True)
        return TrackResult(box, psr_out, occluded=self.reliable_share < p.occluded_below)

    def _consensus(self, votes: np.ndarray, weights: np.ndarray, scale: float) -> tuple[np.ndarray | None, np.ndarray]:
        """PSR-weighted median of the votes, then the weighted mean of the votes near it."""
        if len(votes) == 0:
            return None, np.zeros(0, int)
        med = np.array([_weighted_median(votes[:, d], weights) for d in (0, 1)])
        tol = self.p.vote_tolerance * self._size * scale
        near = np.all(np.abs(votes - med) <= np.maximum(tol, 2.0), axis=1)
        if not near.any():
            return None, np.zeros(0, int)
        w = weights[near]
        return (votes[near] * w[:, None]).sum(axis=0) / w.sum(), np.nonzero(near)[0]

    def _redetect(self, grey: np.ndarray) -> None:
        """While fully occluded: look for the target around the predicted place with the whole-target
        filter over a 3×3 lattice of windows; a clear peak moves the search there."""
        if self.whole is None:
            return
        f = self.whole
        gs = self._grid_scale[-1] * self._scale
        c_pred = self._c + self._v
        step = np.array([f.tw, f.th], dtype=float) * gs * self.p.redetect_spacing
        lattice = np.array([[ox, oy] for oy in (-1, 0, 1) for ox in (-1, 0, 1)], dtype=float)
        centres = c_pred + lattice * step
        dx, dy, _, ratio = f.detect(grey, centres, np.full(9, gs), np.zeros(9, int))
        b = int(np.argmax(ratio))
        if ratio[b] >= self.p.psr_reacquire:
            self._c = centres[b] + np.array([dx[b], dy[b]]) * gs - self._v

    def _fit_axes(self, found: np.ndarray, offsets: np.ndarray, w: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """Per-axis scale from the found parts (weighted least squares of position on offset),
        blended into the searched scale; an axis along which the parts do not spread keeps the prior."""
        out = prior.copy()
        beta = self.p.shape_weight
        if beta <= 0 or len(found) < 3:
            return out
        wm = w / w.sum()
        for d in (0, 1):
            o = offsets[:, d]
            if o.max() - o.min() < 0.3 * self._size[d]:
                continue
            om, pm = (wm * o).sum(), (wm * found[:, d]).sum()
            var = (wm * (o - om) ** 2).sum()
            slope = (wm * (o - om) * (found[:, d] - pm)).sum() / var
            if not np.isfinite(slope) or slope <= 0:
                continue
            out[d] = prior[d] * float(np.clip(slope / prior[d], 0.8, 1.25)) ** beta
        return out

    def _hallucinate(self, best_psr: np.ndarray, H: int, W: int) -> TrackResult:
        """Full occlusion: coast on the predicted motion and scale, learn nothing."""
        p = self.p
        self._occluded_frames += 1
        self._c = self._c + self._v
        grow = float(np.exp(self._log_rate))
        self._scale *= grow
        self._axes = self._axes * grow
        self._v *= p.coast_damping
        self._log_rate *= p.coast_damping
        self.reliable_share = 0.0
        lost = self._occluded_frames >= p.lost_after
        box = self._visible_box(H, W)
        if box is None:
            return TrackResult(None, float(best_psr.max(initial=0.0)), occluded=True, lost=True)
        return TrackResult(box, float(best_psr.max(initial=0.0)), occluded=True, lost=lost)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])
