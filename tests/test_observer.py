"""The generalized momentum observer (seed 000 eq. 8–9) and its contact decisions
(src/pickfsm/proprioception/observer.py).

The gripper is simulated here from the model's own equation of motion,
M·θ̈ = τ_a − D·θ̇ − F_ext·r_x, finely sub-stepped, and sampled at 1 kHz: the
observer must recover F_ext from P1, P2 and x_f alone.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pydantic import ValidationError

from pickfsm.proprioception import register
from pickfsm.proprioception.gripper_model import KPA, GripperModel
from pickfsm.proprioception.observer import MomentumObserver, MomentumObserverEstimator, MomentumObserverParams
from pickfsm.registry import Registry
from pickfsm.types import ProprioBatch

# The pybullet cell's finger: 0.1 kg at the fingertip, M = 0.1·r_x².
MODEL = GripperModel(inertia_kg_m2=1.6e-4)
THETA0 = 0.5  # x_f = 20 mm
DP0 = MODEL.k_a_n_per_m * MODEL.r_y_m_per_rad * THETA0 / (MODEL.area_m2 * KPA)  # holds θ0 with no force


def simulate(
    f_ext,  # noqa: ANN001 - t -> N
    dp=lambda t: DP0 + 5.0 * math.sin(2 * math.pi * 1.5 * t),  # noqa: ANN001 - t -> P1 − P2, kPa
    *,
    model: GripperModel = MODEL,
    duration: float = 0.6,
    rate: float = 1000.0,
    substeps: int = 40,
    damping: float = 2.0,
    p2: float = 20.0,
    theta0: float = THETA0,
    stamps: np.ndarray | None = None,
) -> ProprioBatch:
    """Samples of the model gripper pushed by an external fingertip force f_ext(t)."""
    m = model
    c_p = m.area_m2 * KPA * m.r_y_m_per_rad
    c_th = m.k_a_n_per_m * m.r_y_m_per_rad**2
    d = damping * m.r_x_m_per_rad**2
    if stamps is None:
        stamps = np.arange(1, int(round(duration * rate)) + 1) / rate
    th, thd, t = theta0, 0.0, 0.0
    x, p1 = np.empty(len(stamps)), np.empty(len(stamps))
    for i, ts in enumerate(stamps):
        n = max(1, int(round((ts - t) * rate * substeps)))
        h = (ts - t) / n
        for _ in range(n):
            tau = c_p * dp(t) - c_th * th
            thd += (tau - d * thd - f_ext(t) * m.r_x_m_per_rad) / m.inertia_kg_m2 * h
            th += thd * h
            t += h
        x[i] = m.x_open_m - m.r_x_m_per_rad * th
        p1[i] = p2 + dp(t)
    return ProprioBatch(np.asarray(stamps, dtype=float), p1, np.full(len(stamps), p2), x)


def step_force(at: float, value: float):  # noqa: ANN201
    return lambda t: value if t >= at else 0.0


def observe(batch: ProprioBatch, observer: MomentumObserver, chunk: int | None = None) -> np.ndarray:
    if chunk is None:
        return observer.update(batch.stamp, batch.p1_kpa, batch.p2_kpa, batch.x_f_m)
    return np.concatenate(
        [
            observer.update(
                batch.stamp[i : i + chunk],
                batch.p1_kpa[i : i + chunk],
                batch.p2_kpa[i : i + chunk],
                batch.x_f_m[i : i + chunk],
            )
            for i in range(0, len(batch), chunk)
        ]
    )


def noisy(batch: ProprioBatch, rng: np.random.Generator, sigma_x: float = 2e-5, sigma_p: float = 0.2) -> ProprioBatch:
    n = len(batch)
    return ProprioBatch(
        batch.stamp,
        batch.p1_kpa + rng.normal(0, sigma_p, n),
        batch.p2_kpa + rng.normal(0, sigma_p, n),
        batch.x_f_m + rng.normal(0, sigma_x, n),
    )


def sub(batch: ProprioBatch, sl: slice) -> ProprioBatch:
    return ProprioBatch(batch.stamp[sl], batch.p1_kpa[sl], batch.p2_kpa[sl], batch.x_f_m[sl])


# ----------------------------------------------------------------------- convergence


@pytest.mark.parametrize("k_o, w", [(50.0, 1), (100.0, 5), (200.0, 9)])
def test_converges_to_a_constant_external_force_in_about_one_over_k_o(k_o, w):
    # The finger moves the whole time (the pressure oscillates, then the push moves it by ~1 cm).
    batch = simulate(step_force(0.3, 0.5))
    assert np.ptp(batch.x_f_m) > 0.01
    f = observe(batch, MomentumObserver(MODEL, k_o, w, damping_n_s_per_m=2.0), chunk=10)
    i_step = int(np.searchsorted(batch.stamp, 0.3))
    assert np.abs(f[w + 2 : i_step]).max() < 1e-3  # no force, none seen, though the finger moves
    # Once the momentum window has passed the step, the error decays as exp(−K_o·t): by 1/e in 1/K_o.
    i0 = i_step + w + 2
    m = int(round(1.0 / (k_o * 1e-3)))
    assert (0.5 - f[i0 + m]) / (0.5 - f[i0]) == pytest.approx(math.exp(-1.0), abs=0.02)
    # and 63 % of the step comes 1/K_o after the window's middle, give or take a sample
    t63 = int(np.flatnonzero(f[i_step:] >= 0.632 * 0.5)[0]) * 1e-3
    assert 1.0 / k_o <= t63 <= 1.0 / k_o + (w / 2 + 1.5) * 1e-3
    settled = i_step + int(round((5.0 / k_o + w * 1e-3) * 1e3))
    assert np.abs(f[settled:] - 0.5).max() < 0.005  # within 1 % after five time constants
    assert f[-1] == pytest.approx(0.5, abs=1e-4)  # steady state


def test_the_quasi_static_balance_misreads_the_same_motion():
    # The peer: the static balance sees the finger's inertia and drag as force.
    batch = simulate(step_force(0.3, 0.5))
    static = MODEL.static_grip_force(batch.p1_kpa, batch.p2_kpa, batch.x_f_m)
    f = observe(batch, MomentumObserver(MODEL, 100.0, 5, damping_n_s_per_m=2.0))
    late = np.searchsorted(batch.stamp, 0.4)
    assert np.abs(static[late:] - 0.5).max() > 0.1
    assert np.abs(f[late:] - 0.5).max() < 0.005


def test_unknown_damping_shows_up_as_force_proportional_to_speed():
    batch = simulate(step_force(0.3, 0.5))
    f = observe(batch, MomentumObserver(MODEL, 100.0, 5, damping_n_s_per_m=0.0))
    speed = -np.gradient(batch.x_f_m, batch.stamp)  # closing speed, m/s
    late = slice(int(np.searchsorted(batch.stamp, 0.4)), None)
    # F_g = F_ext + b·ẋ_closing (b = 2 N·s/m), up to the observer's lag
    assert np.corrcoef(f[late] - 0.5, speed[late])[0, 1] > 0.95
    assert np.polyfit(speed[late], f[late] - 0.5, 1)[0] == pytest.approx(2.0, rel=0.15)


def test_irregular_sample_times_give_the_same_steady_state():
    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.uniform(0.6e-3, 1.4e-3, 600))
    batch = simulate(step_force(0.2, 1.2), stamps=stamps, damping=2.0)
    f = observe(batch, MomentumObserver(MODEL, 100.0, 5, damping_n_s_per_m=2.0), chunk=7)
    late = batch.stamp > 0.35
    assert np.abs(f[late] - 1.2).max() < 0.01


def test_sign_convention_of_eq_9():
    # A force pushing the fingers open is positive F_g (a grip); pulling them closed is negative.
    for value in (0.4, -0.4):
        batch = simulate(step_force(0.1, value), duration=0.4)
        f = observe(batch, MomentumObserver(MODEL, 100.0, 5, damping_n_s_per_m=2.0))
        assert f[-1] == pytest.approx(value, abs=1e-3)


# ----------------------------------------------------------------------- implementation equivalences


def reference_observer(batch: ProprioBatch, model: GripperModel, k_o: float, w: int, b: float) -> np.ndarray:
    """The same discretisation written as a plain per-sample loop, straight from the docstring."""
    th = (model.x_open_m - batch.x_f_m) / model.r_x_m_per_rad
    tau = (model.area_m2 * KPA * (batch.p1_kpa - batch.p2_kpa) - model.k_a_n_per_m * model.r_y_m_per_rad * th) * (
        model.r_y_m_per_rad
    )
    t = batch.stamp
    u = np.concatenate([[0.0], np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(t))])
    r, out = 0.0, np.zeros(len(t))
    for i in range(len(t)):
        if i >= w + 1:
            p = [model.inertia_kg_m2 * (th[j] - th[j - w]) / (t[j] - t[j - w]) for j in (i - 1, i)]
            tb = [(u[j] - u[j - w]) / (t[j] - t[j - w]) for j in (i - 1, i)]
            dt = t[i] - t[i - 1]
            c = (
                (p[1] - p[0]) / dt
                - 0.5 * (tb[0] + tb[1])
                + 0.5 * b * model.r_x_m_per_rad**2 / model.inertia_kg_m2 * (p[0] + p[1])
            )
            a = math.exp(-k_o * dt)
            r = a * r + (1 - a) * c
        out[i] = -r / model.r_x_m_per_rad
    return out


def test_matches_the_plain_loop_reference():
    rng = np.random.default_rng(0)
    batch = noisy(simulate(step_force(0.25, 2.0), duration=0.5), rng)
    ref = reference_observer(batch, MODEL, 150.0, 6, 1.5)
    f = observe(batch, MomentumObserver(MODEL, 150.0, 6, damping_n_s_per_m=1.5))
    np.testing.assert_allclose(f, ref, atol=1e-9)


@pytest.mark.parametrize("chunks", [[1], [10], [3, 17, 1, 40, 2], [600], [13, 1000]])
def test_result_does_not_depend_on_how_the_samples_are_split(chunks):
    rng = np.random.default_rng(1)
    batch = noisy(simulate(step_force(0.25, 2.0)), rng)
    whole = observe(batch, MomentumObserver(MODEL, 200.0, 9))
    ob = MomentumObserver(MODEL, 200.0, 9)
    parts, i, j = [], 0, 0
    while i < len(batch):
        n = chunks[j % len(chunks)]
        parts.append(observe(sub(batch, slice(i, i + n)), ob))
        i, j = i + n, j + 1
    np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-9)


def test_long_batches_stay_finite():
    # One call over 60 s at 1 kHz: the closed form is evaluated block by block.
    rng = np.random.default_rng(2)
    n = 60_000
    t = np.arange(1, n + 1) * 1e-3
    x = np.full(n, 0.02) + rng.normal(0, 2e-5, n)
    p1 = np.asarray(MODEL.p1_for(3.0, 0.02, 20.0)) + rng.normal(0, 0.2, n)
    f = MomentumObserver(MODEL, 200.0, 9).update(t, p1, np.full(n, 20.0), x)
    assert np.all(np.isfinite(f))
    assert np.mean(f[1000:]) == pytest.approx(3.0, abs=0.01)


def test_noise_level_matches_the_docstring_formula():
    # ΔF(kT) noise ≈ 2·K_o·(M/r_x²)·σ_x/(w·T) for a still finger and w > k.
    rng = np.random.default_rng(4)
    n = 20_000
    t = np.arange(1, n + 1) * 1e-3
    x = 0.02 + rng.normal(0, 2e-5, n)
    p1 = np.asarray(MODEL.p1_for(4.0, 0.02, 20.0)) + np.zeros(n)
    for k_o, w in [(100.0, 5), (200.0, 9)]:
        f = MomentumObserver(MODEL, k_o, w).update(t, p1, np.full(n, 20.0), x)[100:]
        predicted = 2 * k_o * (MODEL.inertia_kg_m2 / MODEL.r_x_m_per_rad**2) * 2e-5 / (w * 1e-3)
        assert np.std(f[3:] - f[:-3]) == pytest.approx(predicted, rel=0.2)


# ----------------------------------------------------------------------- gaps, NaN, dropped samples


def estimator(**params) -> MomentumObserverEstimator:  # noqa: ANN003
    return MomentumObserverEstimator(MomentumObserverParams(**params), MODEL)


def hold(
    force: float, n: int, t0: float = 0.0, x: float = 0.02, rng: np.random.Generator | None = None
) -> ProprioBatch:
    """A still finger holding `force` (static balance), n samples at 1 kHz after t0."""
    t = t0 + np.arange(1, n + 1) * 1e-3
    xs = np.full(n, x)
    p2 = np.full(n, 20.0)
    p1 = np.asarray(MODEL.p1_for(np.full(n, force), xs, p2), dtype=float)
    b = ProprioBatch(t, p1, p2, xs)
    return noisy(b, rng) if rng is not None else b


def feed(est: MomentumObserverEstimator, batch: ProprioBatch, tick: int = 10) -> list:  # noqa: ANN001
    return [est.update(sub(batch, slice(i, i + tick))) for i in range(0, len(batch), tick)]


def with_nan(batch: ProprioBatch, sl: slice, which: str = "x_f_m") -> ProprioBatch:
    arrays = {k: getattr(batch, k).copy() for k in ("stamp", "p1_kpa", "p2_kpa", "x_f_m")}
    arrays[which][sl] = np.nan
    return ProprioBatch(**arrays)


def test_a_steady_grip_reads_its_force_and_never_a_loss():
    rng = np.random.default_rng(5)
    est = estimator()
    readings = feed(est, hold(4.0, 30_000, rng=rng))  # 30 s of a held part, sensor noise as in the cell
    assert not any(r.contact_lost for r in readings)
    assert all(r.contact for r in readings[5:])
    assert readings[-1].f_g_n == pytest.approx(4.0, abs=0.3)


@pytest.mark.parametrize("which", ["p1_kpa", "p2_kpa", "x_f_m", "stamp"])
def test_nan_samples_are_skipped_counted_and_decide_nothing(which):
    rng = np.random.default_rng(6)
    est = estimator()
    feed(est, hold(4.0, 500, rng=rng))
    before = est.observer.force_n
    bad = with_nan(hold(4.0, 200, t0=0.5, rng=rng), slice(20, 140), which)
    readings = feed(est, bad)
    assert sum(r.gap for r in readings) >= 120
    dead = [r for r in readings if not r.valid]
    assert len(dead) == 12  # ticks made only of NaN: no decision may be taken on them
    assert all(not r.contact and not r.contact_lost for r in dead)
    for r in readings:
        assert math.isfinite(r.f_g_n) and math.isfinite(r.f_g_max_n) and math.isfinite(r.delta_min_n)
        assert not r.contact_lost
    assert dead[0].f_g_n == pytest.approx(before, abs=0.3)  # held through the gap
    after = feed(est, hold(4.0, 300, t0=0.7, rng=rng))
    assert not any(r.contact_lost for r in after)
    assert after[-1].f_g_n == pytest.approx(4.0, abs=0.3)


def test_dropped_samples_are_counted_and_the_velocity_across_them_is_not_trusted():
    rng = np.random.default_rng(7)
    est = estimator()
    feed(est, hold(4.0, 500, rng=rng))
    # 2 samples missing (integrated through), then 50 missing (a gap: hold, restart the window)
    b = hold(4.0, 400, t0=0.5, rng=rng)
    keep = np.ones(400, dtype=bool)
    keep[100:102] = False
    keep[200:250] = False
    dropped = ProprioBatch(b.stamp[keep], b.p1_kpa[keep], b.p2_kpa[keep], b.x_f_m[keep])
    readings = feed(est, dropped)
    assert sum(r.gap for r in readings) == 52
    assert not any(r.contact_lost for r in readings)
    assert all(abs(r.f_g_n - 4.0) < 0.4 for r in readings)


def test_a_force_lost_during_a_gap_shows_as_a_loss_after_it():
    est = estimator()
    feed(est, hold(4.0, 500))
    readings = feed(est, hold(0.0, 200, t0=0.6))  # 100 ms of nothing, then no force
    assert readings[0].gap == 100
    assert any(r.contact_lost for r in readings[:3])
    assert readings[-1].f_g_n == pytest.approx(0.0, abs=0.05)


def test_stamps_that_do_not_advance_are_skipped():
    est = estimator()
    feed(est, hold(4.0, 300))
    b = hold(4.0, 20, t0=0.3)
    stamp = b.stamp.copy()
    stamp[5] = stamp[4]  # a repeated stamp
    stamp[12] = stamp[3]  # one from the past
    r = est.update(ProprioBatch(stamp, b.p1_kpa, b.p2_kpa, b.x_f_m))
    assert r.gap == 2 and r.valid and not r.contact_lost
    assert r.f_g_n == pytest.approx(4.0, abs=0.05)


def test_an_empty_or_all_nan_batch_is_not_valid():
    est = estimator()
    assert not est.update(ProprioBatch.empty()).valid
    nan = np.full(5, np.nan)
    r = est.update(ProprioBatch(np.arange(5) * 1e-3, nan, nan, nan))
    assert not r.valid and not r.contact and not r.contact_lost and r.gap == 5


def test_the_first_samples_hold_zero_until_the_window_is_full():
    est = estimator(velocity_window=5)
    r = est.update(hold(3.0, 6))  # w + 1 samples: no interval with both momenta yet
    assert r.f_g_n == 0.0 and not r.contact
    r = est.update(hold(3.0, 200, t0=0.006))
    assert r.contact and r.f_g_n == pytest.approx(3.0, abs=1e-6)


# ----------------------------------------------------------------------- decisions


def test_contact_when_the_force_passes_sigma():
    est = estimator(sigma_n=0.8)
    feed(est, hold(0.0, 300))
    readings = feed(est, hold(2.0, 200, t0=0.3))
    first = next(i for i, r in enumerate(readings) if r.contact)
    assert first <= 1  # within 10 ms: 1 − e^(−K_o·t) of 2 N passes 0.8 N after ~3 ms
    assert not any(r.contact_lost for r in readings)


@pytest.mark.parametrize("force", [4.0, 6.0, 8.0])
def test_a_lost_grip_is_a_contact_loss_within_ten_samples(force):
    # The part leaves: no external force, the actuator (held pressure) now accelerates the finger.
    dp = MODEL.area_m2 * KPA  # kPa → N at F_a
    m = MODEL
    hold_dp = (m.k_a_n_per_m * m.r_y_m_per_rad * THETA0 + force * m.r_x_m_per_rad / m.r_y_m_per_rad) / dp
    batch = simulate(lambda t: force if t < 0.3 else 0.0, lambda t: hold_dp, duration=0.33, damping=2.0)
    rng = np.random.default_rng(int(force))
    est = estimator(damping_n_s_per_m=2.0)
    loss_at = None
    for i in range(len(batch)):  # sample by sample, to time the decision
        r = est.update(sub(noisy(batch, rng), slice(i, i + 1)))
        if r.contact_lost and loss_at is None:
            loss_at = batch.stamp[i]
        if batch.stamp[i] < 0.3:
            assert not r.contact_lost
    assert loss_at is not None
    assert (loss_at - 0.3) * 1e3 <= 10.0


def test_reset_restarts_the_decisions_but_not_the_observer():
    est = estimator()
    feed(est, hold(4.0, 300))
    est.reset()
    r = est.update(hold(4.0, 2, t0=0.3))
    assert r.f_g_n == pytest.approx(4.0, abs=1e-6)  # still tracking
    assert r.delta_min_n == 0.0  # but no difference across the reset
    est.reset_observer()
    assert est.observer.force_n == 0.0


# ----------------------------------------------------------------------- params and registry


def test_default_params():
    p = MomentumObserverParams()
    assert (p.sigma_n, p.delta_n, p.k) == (0.8, 0.75, 3)  # the paper's
    assert p.k_o_per_s == 200.0 and p.velocity_window == 9 and p.damping_n_s_per_m == 0.0


@pytest.mark.parametrize(
    "bad",
    [
        {"k_o_per_s": 0},
        {"k_o_per_s": -5},
        {"velocity_window": 0},
        {"max_gap_samples": 1.0},
        {"damping_n_s_per_m": -1},
        {"sigma_n": 0},
        {"gain": 3},
    ],
)
def test_bad_params_are_refused(bad):
    with pytest.raises(ValidationError):
        MomentumObserverParams(**bad)


def test_registered_as_a_contact_estimator():
    reg = Registry()
    register(reg)
    info = reg.get("contact_estimator", "momentum_observer")
    assert info.params is MomentumObserverParams
    build = SimpleNamespace(mission=SimpleNamespace(cell=SimpleNamespace(gripper=MODEL)))
    est = info.factory(MomentumObserverParams(sigma_n=0.5), build)
    assert isinstance(est, MomentumObserverEstimator)
    assert est.sigma_n == 0.5 and est.model is MODEL
