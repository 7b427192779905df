"""Fingertip force from the generalized momentum observer (seed 000 §3.3.1, eq. 8–9).

The gripper is the linearised model of `gripper_model` (one coordinate θ,
y = r_y·θ, x_f = x_open − r_x·θ, constant inertia M so C = 0, gravity
neglected), whose equation of motion is

    ṗ = τ_a − τ_ext,   p = M·θ̇,   τ_a = (F_a − k_a·y)·∂y/∂θ,   τ_ext = F_g·r_x.

Eq. 8, r = K_o·(p − ∫(τ_a + C − g + r) ds) with the initial momentum
subtracted, is the integral form of ṙ = K_o·(ṗ − τ_a − r) = −K_o·(τ_ext + r):
r follows −τ_ext through a first-order lag of bandwidth K_o, and eq. 9 gives
F_g = (∂x_f/∂θ)⁻¹·r = −r / r_x. Unlike the quasi-static balance, it sees the
finger's own acceleration: when the object leaves the fingers the actuator
still pushes, the finger accelerates, and F_g falls to zero within a few
1/K_o — which is what the contact-loss test (eq. 12) needs to see.

Integration, sample by sample with the measured sample times: over each
interval the input ṗ − τ_a is taken constant and eq. 8 is solved exactly,
r_i = a_i·r_{i−1} + (1 − a_i)·(Δp/Δt − τ̄_a), a_i = exp(−K_o·Δt_i), so an
irregular or long interval cannot make it unstable. A few samples per call
go through a plain float loop; longer batches through numpy, the recursion
in closed form per block (the same result, however the samples are split).

The momentum. The only kinematic measurement is x_f, and differentiating it
sample to sample turns its noise σ_x into a momentum noise that eq. 8
multiplies by K_o: σ_F ≈ K_o·(M/r_x²)·√2·σ_x/(w·T). So θ̇ is taken over a
window of w samples, p_i = M·(θ_i − θ_{i−w})/(t_i − t_{i−w}), and τ_a is
averaged over the same window, so that the windowed momentum still obeys
the windowed equation of motion exactly; the observer then reports the
eq. 8 output of the window-averaged external force (about w/2 samples late).
w = 1 is the plain backward difference.

Defaults, for the cells shipped here (1 kHz, σ_x = 20 µm; M from the cell's
`gripper.inertia_kg_m2`, which is the finger's mass times r_x²: 0.1 kg ×
(0.04 m/rad)² = 1.6e-4 kg·m² for the Panda finger of the pybullet cell).
The contact-loss test (eq. 12) differences F_g over k = 3 samples; that
difference's noise is σ_ΔF ≈ 2·K_o·(M/r_x²)·σ_x/(w·T), and the drop it can
show when a grip F vanishes is bounded twice over: by the window (at most
k/w·F in k samples) and by the bandwidth (at most F·(1 − e^(−k·K_o·T))).
K_o = 200 /s (1/K_o = 5 ms) and w = 9 keep σ_ΔF at 0.09 N, Δ/8 for
Δ = 0.75 N (no false loss over hours of holding), and let a 4 N grip that
vanishes drop F_g by ~0.9 N in 3 samples about 6 samples after the loss;
8 N, ~1.8 N after 4 samples (tests/test_observer.py, benchmarks/proprio.py).
Smaller K_o or w cannot flag a 4 N loss with Δ = 0.75 N; larger ones add
noise faster than signal. Grips below ≈ 3 N are beyond eq. 12 at this noise
whatever the gains; the full-closure check catches those. Unknown viscous
drag in the fingers reads as F_g = b·ẋ in motion; `damping_n_s_per_m` (0 by
default, the paper's model) takes it into the model, and
`pickfsm calibrate contact` fits it from the free motions.

Gaps. A NaN sample never reaches the observer (ContactEstimatorBase skips
it). A sample whose stamp does not advance is skipped too. When the time
since the last used sample exceeds `max_gap_samples` sample periods (the
period is estimated from the stamps), the observer holds its output and
restarts its momentum window: the velocity across a gap is not trusted, so
for the next w + 1 samples F_g stays at the held value, then it converges
from there. Missing samples (stamp steps longer than 1.5 periods) are
counted into the reading's `gap`, like the NaN samples.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import numpy as np
from pydantic import Field, StrictFloat, StrictInt

from pickfsm.proprioception.contact import ContactEstimatorBase, ContactThresholds
from pickfsm.proprioception.gripper_model import KPA, GripperModel
from pickfsm.types import ContactReading, ProprioBatch

# exp(−K_o·Δt) products are formed per block of at most this much K_o·t, so
# their inverses stay far from overflow (e^40 ≈ 2e17).
_BLOCK_DECAY = 40.0


class MomentumObserverParams(ContactThresholds):
    """Contact thresholds (eq. 11–12) and the observer of eq. 8."""

    k_o_per_s: StrictFloat = Field(200.0, gt=0, le=1e4, description="observer gain K_o (eq. 8), its bandwidth in 1/s")
    velocity_window: StrictInt = Field(9, ge=1, le=100, description="samples the momentum M·θ̇ is differenced over")
    max_gap_samples: StrictFloat = Field(
        3.0, gt=1, le=1000, description="a stamp step longer than this many sample periods is a gap: hold, restart"
    )
    # 1e4 N·s/m: a finger closing at 0.1 m/s would meet MAX_FORCE_N of drag.
    damping_n_s_per_m: StrictFloat = Field(
        0.0,
        ge=0,
        le=1e4,
        description="viscous damping of the fingers, at the fingertip (0: the paper's model; "
        "`pickfsm calibrate contact` fits it from free motions)",
    )


class MomentumObserver:
    """The observer's state and its sample-by-sample update (finite samples only).

    `update` takes any number of samples; a few at a time go through a plain
    float loop (numpy's per-call overhead would dominate), more through the
    vectorised closed form. Both give the same result for the same samples,
    however they are split into calls.
    """

    #: up to this many samples per call, the scalar loop is the faster path
    SCALAR_MAX = 12
    #: sample steps kept for the period estimate (their median)
    PERIOD_STEPS = 15

    def __init__(
        self,
        model: GripperModel,
        k_o_per_s: float = 200.0,
        velocity_window: int = 9,
        max_gap_samples: float = 3.0,
        damping_n_s_per_m: float = 0.0,
    ) -> None:
        self.model = model
        self.k_o = float(k_o_per_s)
        self.w = int(velocity_window)
        self.max_gap = float(max_gap_samples)
        m = model
        # τ_a = (A·(P1−P2)·1e3 − k_a·r_y·θ)·r_y = c_p·(P1−P2) − c_th·θ, θ = (x_open − x_f)/r_x.
        self._c_p = m.area_m2 * KPA * m.r_y_m_per_rad
        self._c_th = m.k_a_n_per_m * m.r_y_m_per_rad * m.r_y_m_per_rad
        self._x_open = m.x_open_m
        self._r_x = m.r_x_m_per_rad
        self._inertia = m.inertia_kg_m2
        # Viscous damping of the linkage, D·θ̇ with D = b·r_x² (b at the fingertip), as D/M·p.
        self._d_over_m = damping_n_s_per_m * m.r_x_m_per_rad**2 / m.inertia_kg_m2
        self._to_force = -1.0 / m.r_x_m_per_rad  # eq. 9: F_g = (∂x_f/∂θ)⁻¹·r, ∂x_f/∂θ = −r_x
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next sample starts a new run with r = 0."""
        self.r = 0.0  # observer output, N·m (−τ_ext once converged)
        self.skipped = 0  # samples skipped (stamp not advancing) since the last take_skipped()
        self._steps: deque[float] = deque(maxlen=self.PERIOD_STEPS)
        self._t_last = -math.inf
        self._clear_run()

    def _clear_run(self) -> None:
        # The last w + 1 samples of the current gap-free run: stamp, θ, ∫τ_a dt since the run began.
        self._ht: deque[float] = deque(maxlen=self.w + 1)
        self._hth: deque[float] = deque(maxlen=self.w + 1)
        self._hu: deque[float] = deque(maxlen=self.w + 1)
        self._tau_last = 0.0

    @property
    def force_n(self) -> float:
        """F_g now (eq. 9)."""
        return self.r * self._to_force

    @property
    def period_s(self) -> float:
        """The sample period estimated from the stamps (NaN until two samples came)."""
        return _median(self._steps) if self._steps else math.nan

    def take_skipped(self) -> int:
        n, self.skipped = self.skipped, 0
        return n

    # ------------------------------------------------------------------ update

    def update(self, t: np.ndarray, p1_kpa: np.ndarray, p2_kpa: np.ndarray, x_f_m: np.ndarray) -> np.ndarray:
        """F_g at each of these (finite) samples, in order."""
        n = len(t)
        if n <= self.SCALAR_MAX:
            return np.array(self._update_scalar(_floats(t), _floats(p1_kpa), _floats(p2_kpa), _floats(x_f_m)))
        return self._update_vector(
            np.asarray(t, dtype=float),
            np.asarray(p1_kpa, dtype=float),
            np.asarray(p2_kpa, dtype=float),
            np.asarray(x_f_m, dtype=float),
        )

    def _gap_step(self, steps: list[float] | np.ndarray) -> float:
        """The longest step the momentum is differenced across: max_gap periods."""
        period = self.period_s
        if not math.isfinite(period):  # the first call: this call's own steps
            finite = [s for s in steps if 0 < s < math.inf]
            period = _median(finite) if finite else math.nan
        return self.max_gap * period if math.isfinite(period) else math.inf

    def _update_scalar(self, t: list[float], p1: list[float], p2: list[float], x: list[float]) -> list[float]:
        out = []
        k_o, w, inertia, to_force = self.k_o, self.w, self._inertia, self._to_force
        c_p, c_th, x_open, r_x = self._c_p, self._c_th, self._x_open, self._r_x
        t_last = self._t_last
        steps = [ti - t_last for ti in t[:1]] + [b - a for a, b in zip(t, t[1:], strict=False)]
        gap_step = self._gap_step(steps)
        ht, hth, hu = self._ht, self._hth, self._hu
        for ti, p1i, p2i, xi in zip(t, p1, p2, x, strict=False):
            dt = ti - t_last
            if not dt > 0.0:  # a stamp that does not advance: skipped, held
                self.skipped += 1
                out.append(self.r * to_force)
                continue
            if math.isfinite(dt):
                self._steps.append(dt)
            if dt > gap_step:
                self._clear_run()
                ht, hth, hu = self._ht, self._hth, self._hu
            th = (x_open - xi) / r_x
            tau = c_p * (p1i - p2i) - c_th * th
            if ht:
                u = hu[-1] + 0.5 * (self._tau_last + tau) * dt
            else:
                u = 0.0
            if len(ht) == w + 1:
                # the windowed momentum and τ_a at the previous sample and at this one
                span0 = ht[-1] - ht[0]
                p_prev = inertia * (hth[-1] - hth[0]) / span0
                tb_prev = (hu[-1] - hu[0]) / span0
                span1 = ti - ht[1]
                p_now = inertia * (th - hth[1]) / span1
                tb_now = (u - hu[1]) / span1
                c = (p_now - p_prev) / dt - 0.5 * (tb_now + tb_prev) + 0.5 * self._d_over_m * (p_now + p_prev)
                a = math.exp(-k_o * dt)
                self.r = a * self.r + (1.0 - a) * c
            ht.append(ti)
            hth.append(th)
            hu.append(u)
            self._tau_last = tau
            t_last = ti
            out.append(self.r * to_force)
        self._t_last = t_last
        return out

    def _update_vector(self, t: np.ndarray, p1: np.ndarray, p2: np.ndarray, x: np.ndarray) -> np.ndarray:
        n = t.shape[0]
        held = self.r * self._to_force
        theta = (self._x_open - x) / self._r_x
        tau = self._c_p * (p1 - p2) - self._c_th * theta
        # Samples whose stamp does not advance past every earlier one are skipped (held).
        prev = np.maximum.accumulate(np.concatenate(([self._t_last], t)))[:-1]
        used = t > prev
        dt = t - prev  # for used samples: the step from the previous used sample
        idx = None if used.all() else np.flatnonzero(used)
        if idx is None:
            tu, thu, tauu, dtu = t, theta, tau, dt
        else:
            self.skipped += n - idx.shape[0]
            tu, thu, tauu, dtu = t[idx], theta[idx], tau[idx], dt[idx]
        m = tu.shape[0]
        if m == 0:
            return np.full(n, held)
        gap_step = self._gap_step(dtu)
        finite = dtu[np.isfinite(dtu)]
        self._steps.extend(finite[-self.PERIOD_STEPS :].tolist())
        breaks = np.flatnonzero(dtu > gap_step).tolist()
        forces_u = np.empty(m)
        start = 0
        for b in [*breaks, m]:
            if b > start:
                forces_u[start:b] = self._segment(tu[start:b], thu[start:b], tauu[start:b], dtu[start:b])
            if b < m:
                self._clear_run()  # a gap: hold r, restart the momentum window at sample b
            start = b
        self._t_last = float(tu[-1])
        if idx is None:
            return forces_u
        # A skipped sample repeats the force of the last used one before it (or the held one).
        pos = np.cumsum(used) - 1
        return np.where(pos >= 0, forces_u[np.maximum(pos, 0)], held)

    def _segment(self, t: np.ndarray, th: np.ndarray, tau: np.ndarray, dt: np.ndarray) -> np.ndarray:
        """One gap-free stretch of used samples, continuing the current run."""
        held = self.r * self._to_force
        w = self.w
        m = len(self._ht)
        n = t.shape[0]
        # ∫τ_a dt by the trapezoid, continuing the run (a new run starts at 0).
        incr = np.empty(n)
        incr[0] = 0.5 * (self._tau_last + tau[0]) * dt[0] if m else 0.0
        if n > 1:
            incr[1:] = 0.5 * (tau[:-1] + tau[1:]) * dt[1:]
        u = (self._hu[-1] if m else 0.0) + np.cumsum(incr)
        T = np.concatenate((np.array(self._ht), t))
        TH = np.concatenate((np.array(self._hth), th))
        U = np.concatenate((np.array(self._hu), u))
        N = m + n
        forces = np.empty(n)
        first = max(m, w + 1)  # first index whose interval has the windowed momentum at both ends
        if first < N:
            span = T[w:] - T[:-w]
            p = self._inertia * (TH[w:] - TH[:-w]) / span  # windowed momentum at indices w..N−1
            tbar = (U[w:] - U[:-w]) / span  # τ_a averaged over the same window
            i0 = first - w  # intervals first..N−1 use p[i − w] and p[i − w − 1]
            dti = T[first:] - T[first - 1 : -1]
            c = (p[i0:] - p[i0 - 1 : -1]) / dti - 0.5 * (tbar[i0:] + tbar[i0 - 1 : -1])
            if self._d_over_m:
                c += 0.5 * self._d_over_m * (p[i0:] + p[i0 - 1 : -1])
            r = self._recur(self.r, dti, c)
            self.r = float(r[-1])
            forces[first - m :] = r * self._to_force
            forces[: first - m] = held
        else:
            forces[:] = held
        keep = min(N, w + 1)
        self._ht.extend(T[N - keep :].tolist())
        self._hth.extend(TH[N - keep :].tolist())
        self._hu.extend(U[N - keep :].tolist())
        self._tau_last = float(tau[-1])
        return forces

    def _recur(self, r0: float, dt: np.ndarray, c: np.ndarray) -> np.ndarray:
        """r_i = a_i·r_{i−1} + (1 − a_i)·c_i with a_i = exp(−K_o·Δt_i), in closed form per block."""
        decay = self.k_o * dt
        n = decay.shape[0]
        b = -np.expm1(-decay) * c
        out = np.empty(n)
        block = max(1, int(_BLOCK_DECAY / max(float(decay.max()), 1e-300)))
        for s in range(0, n, block):
            e = min(n, s + block)
            prod = np.exp(-np.cumsum(decay[s:e]))
            out[s:e] = prod * (r0 + np.cumsum(b[s:e] / prod))
            r0 = float(out[e - 1])
        return out


def _median(values: Any) -> float:
    v = sorted(values)
    n = len(v)
    return float(v[n // 2]) if n % 2 else 0.5 * (float(v[n // 2 - 1]) + float(v[n // 2]))


def _floats(a: np.ndarray | list[float]) -> list[float]:
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]


class MomentumObserverEstimator(ContactEstimatorBase):
    """Contact (eq. 11) and contact loss (eq. 12) on the momentum observer's F_g (eq. 8–9).

    `reset()` starts a new grasp: the contact decisions and the loss history
    start afresh, while the observer keeps tracking (its state is the
    gripper's, which does not restart). `reset_observer()` also forgets that.
    """

    def __init__(self, params: MomentumObserverParams, model: GripperModel) -> None:
        self.params = params
        self._stamp_max = -math.inf  # the latest finite stamp seen, valid sample or not
        self._nan_stamps = 0  # samples since that one (without a stamp, or a stale one)
        self.observer = MomentumObserver(
            model, params.k_o_per_s, params.velocity_window, params.max_gap_samples, params.damping_n_s_per_m
        )
        super().__init__(params, model)

    def reset_observer(self) -> None:
        self.observer.reset()
        self.reset()

    def forces(self, batch: ProprioBatch, valid: np.ndarray) -> np.ndarray:
        if valid.all():
            return self.observer.update(batch.stamp, batch.p1_kpa, batch.p2_kpa, batch.x_f_m)
        return self.observer.update(batch.stamp[valid], batch.p1_kpa[valid], batch.p2_kpa[valid], batch.x_f_m[valid])

    def update(self, batch: ProprioBatch) -> ContactReading:
        reading = super().update(batch)
        extra = self.observer.take_skipped() + self._missing(np.asarray(batch.stamp, dtype=float))
        if extra:
            reading = dataclasses.replace(reading, gap=reading.gap + extra)
        return reading

    def _missing(self, stamp: np.ndarray) -> int:
        """Samples that never arrived: steps between advancing stamps of more than 1.5 periods, less
        the samples that did arrive in between (NaN or stale stamps, already counted)."""
        if stamp.shape[0] <= MomentumObserver.SCALAR_MAX:
            return self._missing_scalar(stamp.tolist())
        with np.errstate(invalid="ignore"):
            t = np.where(np.isfinite(stamp), stamp, -math.inf)
        prev = np.maximum.accumulate(np.concatenate(([self._stamp_max], t)))[:-1]
        anchors = np.flatnonzero(t > prev)
        if anchors.shape[0] == 0:
            self._nan_stamps += stamp.shape[0]
            return 0
        between = np.diff(np.concatenate(([-1 - self._nan_stamps], anchors))) - 1
        steps = t[anchors] - prev[anchors]
        self._stamp_max = float(t[anchors[-1]])
        self._nan_stamps = stamp.shape[0] - 1 - int(anchors[-1])
        period = self.observer.period_s
        if not math.isfinite(period):
            return 0
        long = np.isfinite(steps) & (steps > 1.5 * period)
        if not long.any():
            return 0
        expected = np.rint(steps[long] / period) - 1
        return int(np.maximum(expected - between[long], 0).sum())

    def _missing_scalar(self, stamps: list[float]) -> int:
        period = self.observer.period_s
        limit = 1.5 * period if math.isfinite(period) else math.inf
        missing = 0
        for t in stamps:
            if not t > self._stamp_max:  # NaN, or not after the latest stamp
                self._nan_stamps += 1
                continue
            step = t - self._stamp_max
            if limit < step < math.inf:
                missing += max(0, round(step / period) - 1 - self._nan_stamps)
            self._stamp_max = t
            self._nan_stamps = 0
        return missing
