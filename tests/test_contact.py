"""Contact (eq. 11) and contact loss (eq. 12) from the soft gripper's proprioception
(src/pickfsm/proprioception/contact.py, gripper_model.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from pickfsm.proprioception.contact import ContactThresholds, QuasiStaticContactEstimator
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.types import ProprioBatch

NOMINAL = GripperModel()
# A model in which F_g = P1 − P2 exactly at x_f = x_open (A·1e3 = 1 N/kPa, r_y/r_x = 1,
# no spring deflection), so dyadic forces survive the round trip bit for bit.
EXACT = GripperModel(area_m2=1e-3, r_y_m_per_rad=0.04, r_x_m_per_rad=0.04)
P2 = 20.0


def batch_for(model: GripperModel, forces, x_f=None, t0: float = 0.0, dt: float = 1e-3) -> ProprioBatch:
    """Samples that hold the given fingertip forces statically (P1 from GripperModel.p1_for)."""
    f = np.asarray(forces, dtype=float)
    x = np.full(f.shape, model.x_open_m if x_f is None else x_f, dtype=float)
    p2 = np.full(f.shape, P2)
    stamp = t0 + dt * np.arange(1, len(f) + 1)
    return ProprioBatch(stamp, model.p1_for(f, x, p2), p2, x)


def estimator(model: GripperModel = NOMINAL, **thresholds) -> QuasiStaticContactEstimator:
    return QuasiStaticContactEstimator(ContactThresholds(**thresholds), model)


# ----------------------------------------------------------------------- gripper model


def test_static_grip_force_by_hand():
    # Nominal model, x_f = 0.02 m: θ = (0.04 − 0.02)/0.04 = 0.5 rad, y = 0.01·0.5 = 0.005 m,
    # spring k_a·y = 800·0.005 = 4 N. P1 = 60, P2 = 20 kPa: F_a = 3e-4·40e3 = 12 N.
    # F_g = (12 − 4)·r_y/r_x = 8·0.25 = 2 N.
    f = NOMINAL.static_grip_force(np.array([60.0]), np.array([20.0]), np.array([0.02]))
    assert f[0] == pytest.approx(2.0, abs=1e-12)
    # And p1_for inverts it: 20 + (4 + 2·4)/(3e-4·1e3) = 20 + 12/0.3 = 60 kPa.
    assert float(NOMINAL.p1_for(2.0, 0.02, 20.0)) == pytest.approx(60.0, abs=1e-9)


def test_theta_and_actuator_displacement():
    assert float(NOMINAL.theta(0.04)) == 0.0
    assert float(NOMINAL.theta(0.0)) == pytest.approx(1.0)  # 0.04 / 0.04
    assert float(NOMINAL.actuator_displacement(0.0)) == pytest.approx(0.01)  # r_y · 1 rad


def test_scaled_model():
    m = NOMINAL.scaled({"area_m2": 1.1, "k_a_n_per_m": 0.5})
    assert m.area_m2 == pytest.approx(3.3e-4)
    assert m.k_a_n_per_m == pytest.approx(400.0)
    assert m.r_x_m_per_rad == NOMINAL.r_x_m_per_rad


# ----------------------------------------------------------------------- force and contact


@pytest.mark.parametrize("x_f", [0.04, 0.025, 0.01, 0.0])
@pytest.mark.parametrize("force", [0.0, 0.3, 2.0, 5.5])
def test_constant_force_is_recovered(force, x_f):
    est = estimator()
    r = est.update(batch_for(NOMINAL, [force] * 20, x_f=x_f))
    assert r.valid
    assert r.f_g_n == pytest.approx(force, abs=1e-9)
    assert r.f_g_max_n == pytest.approx(force, abs=1e-9)
    assert r.x_f_m == x_f
    assert r.stamp == pytest.approx(0.020)  # last of 20 samples at 1 ms
    assert r.gap == 0
    assert abs(r.delta_min_n) < 1e-9
    assert not r.contact_lost


def test_contact_flag_when_any_sample_exceeds_sigma():
    # σ = 0.8 N: 0.5 N everywhere except one sample at 0.9 N -> contact.
    r = estimator(sigma_n=0.8).update(batch_for(NOMINAL, [0.5, 0.5, 0.9, 0.5, 0.5]))
    assert r.contact
    assert r.f_g_max_n == pytest.approx(0.9, abs=1e-9)
    assert r.f_g_n == pytest.approx(0.5, abs=1e-9)  # the last sample, not the peak
    r = estimator(sigma_n=0.8).update(batch_for(NOMINAL, [0.5, 0.7, 0.79]))
    assert not r.contact


def test_no_contact_at_sigma_exactly():
    # EXACT model: F_g = P1 − P2 bit for bit, so a 1.25 N sample is exactly σ = 1.25 N.
    b = batch_for(EXACT, [0.5, 1.25, 1.0])
    assert float(EXACT.static_grip_force(b.p1_kpa, b.p2_kpa, b.x_f_m)[1]) == 1.25
    assert not estimator(EXACT, sigma_n=1.25).update(b).contact
    assert estimator(EXACT, sigma_n=math.nextafter(1.25, 0.0)).update(b).contact


# ----------------------------------------------------------------------- contact loss (eq. 12)


def test_contact_loss_on_a_drop_larger_than_delta_over_k_samples():
    # k = 3, Δ = 0.75: F = [2, 2, 2, 2, 1.2, 1.2, 1.2];
    # ΔF(kT) = F[N] − F[N−3] = [2−2, 1.2−2, 1.2−2, 1.2−2] = [0, −0.8, −0.8, −0.8]; −0.8 < −0.75.
    r = estimator(delta_n=0.75, k=3).update(batch_for(NOMINAL, [2, 2, 2, 2, 1.2, 1.2, 1.2]))
    assert r.contact_lost
    assert r.delta_min_n == pytest.approx(-0.8, abs=1e-9)


def test_no_contact_loss_for_a_drop_of_exactly_delta():
    # EXACT model: 2.0 −> 1.25 is a drop of exactly 0.75 = Δ, and −0.75 < −0.75 is false.
    r = estimator(EXACT, delta_n=0.75, k=3).update(batch_for(EXACT, [2, 2, 2, 2, 1.25, 1.25]))
    assert r.delta_min_n == -0.75
    assert not r.contact_lost
    # One ulp more and it is a loss.
    r = estimator(EXACT, delta_n=math.nextafter(0.75, 0.0), k=3).update(batch_for(EXACT, [2, 2, 2, 2, 1.25, 1.25]))
    assert r.contact_lost


def test_no_contact_loss_for_a_slow_ramp():
    # −0.2 N per sample: over k = 3 samples only −0.6 N > −0.75 N, although it falls 2 N in all.
    forces = [2.0 - 0.2 * i for i in range(11)]  # 2.0, 1.8, ..., 0.0
    r = estimator(delta_n=0.75, k=3).update(batch_for(NOMINAL, forces))
    assert r.delta_min_n == pytest.approx(-0.6, abs=1e-9)
    assert not r.contact_lost
    # The same fall at −0.3 N per sample is a loss: 3·(−0.3) = −0.9 < −0.75.
    forces = [3.0 - 0.3 * i for i in range(11)]
    r = estimator(delta_n=0.75, k=3).update(batch_for(NOMINAL, forces))
    assert r.delta_min_n == pytest.approx(-0.9, abs=1e-9)
    assert r.contact_lost


def test_a_rise_is_not_a_loss():
    r = estimator().update(batch_for(NOMINAL, [0.0, 0.0, 0.0, 3.0, 3.0]))
    assert not r.contact_lost
    assert r.delta_min_n == pytest.approx(3.0, abs=1e-9)  # diffs [3 − 0, 3 − 0], min 3


def test_contact_loss_across_a_batch_boundary():
    est = estimator(delta_n=0.75, k=3)
    # Batch 1: [2, 2, 2, 2, 1.6] -> diffs [2−2, 1.6−2] = [0, −0.4]: no loss yet.
    r1 = est.update(batch_for(NOMINAL, [2, 2, 2, 2, 1.6], t0=0.0))
    assert not r1.contact_lost
    assert r1.delta_min_n == pytest.approx(-0.4, abs=1e-9)
    # Batch 2: [1.2, 1.2]; with the carried [2, 2, 1.6]: [2, 2, 1.6, 1.2, 1.2] -> diffs [−0.8, −0.8].
    r2 = est.update(batch_for(NOMINAL, [1.2, 1.2], t0=0.005))
    assert r2.contact_lost
    assert r2.delta_min_n == pytest.approx(-0.8, abs=1e-9)


def test_single_sample_batches_still_see_the_loss():
    est = estimator(delta_n=0.75, k=3)
    readings = [est.update(batch_for(NOMINAL, [f], t0=i * 1e-3)) for i, f in enumerate([2, 2, 2, 1.2])]
    assert [r.contact_lost for r in readings] == [False, False, False, True]
    # The first three have fewer than k + 1 samples of history: no difference, 0.
    assert [r.delta_min_n for r in readings[:3]] == [0.0, 0.0, 0.0]
    assert readings[3].delta_min_n == pytest.approx(-0.8, abs=1e-9)


def test_reset_clears_history():
    est = estimator(delta_n=0.75, k=3)
    est.update(batch_for(NOMINAL, [2, 2, 2, 2]))
    est.reset()
    r = est.update(batch_for(NOMINAL, [1.2, 1.2]))  # would be a loss against [2, 2, 2]
    assert not r.contact_lost
    assert r.delta_min_n == 0.0
    est.reset()
    held = est.update(ProprioBatch.empty())
    assert (held.f_g_n, held.x_f_m, held.stamp) == (0.0, NOMINAL.x_open_m, 0.0)


# ----------------------------------------------------------------------- bad samples


def _spoil(batch: ProprioBatch, field: str, index: int, value: float) -> ProprioBatch:
    arrays = {f: getattr(batch, f).copy() for f in ("stamp", "p1_kpa", "p2_kpa", "x_f_m")}
    arrays[field][index] = value
    return ProprioBatch(**arrays)


@pytest.mark.parametrize("field", ["stamp", "p1_kpa", "p2_kpa", "x_f_m"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_bad_sample_is_skipped_and_counted(field, value):
    b = _spoil(batch_for(NOMINAL, [2.0, 2.0, 5.0, 2.0]), field, 2, value)
    r = estimator().update(b)
    assert r.valid
    assert r.gap == 1
    # The 5 N sample was the spoiled one: it must not show up anywhere.
    assert r.f_g_max_n == pytest.approx(2.0, abs=1e-9)
    assert r.f_g_n == pytest.approx(2.0, abs=1e-9)
    assert all(math.isfinite(v) for v in (r.f_g_n, r.f_g_max_n, r.delta_min_n, r.x_f_m, r.stamp))


def test_a_bad_last_sample_keeps_the_last_valid_one():
    b = _spoil(batch_for(NOMINAL, [1.0, 1.5, 3.0]), "p1_kpa", 2, math.nan)
    r = estimator().update(b)
    assert r.f_g_n == pytest.approx(1.5, abs=1e-9)
    assert r.stamp == pytest.approx(0.002)  # stamp of sample 2, not of the NaN sample 3
    assert r.gap == 1


def test_a_loss_during_a_dropout_shows_up_on_the_next_valid_sample():
    # [2, 2, 2, 2, NaN, NaN, 1.2]: differences over consecutive *valid* samples,
    # [2, 2, 2, 2, 1.2] -> diffs [0, −0.8].
    b = batch_for(NOMINAL, [2, 2, 2, 2, 0.0, 0.0, 1.2])
    b = _spoil(_spoil(b, "p1_kpa", 4, math.nan), "x_f_m", 5, math.nan)
    r = estimator(delta_n=0.75, k=3).update(b)
    assert r.gap == 2
    assert r.contact_lost
    assert r.delta_min_n == pytest.approx(-0.8, abs=1e-9)


def test_an_all_nan_batch_is_invalid_and_holds_the_last_value():
    est = estimator(delta_n=0.75, k=3)
    good = est.update(batch_for(NOMINAL, [2, 2, 2], x_f=0.015))
    nan3 = np.full(3, math.nan)
    bad = ProprioBatch(np.array([0.004, 0.005, 0.006]), nan3, nan3, nan3)
    r = est.update(bad)
    assert not r.valid
    assert r.gap == 3
    assert r.f_g_n == good.f_g_n == pytest.approx(2.0, abs=1e-9)
    assert r.f_g_max_n == r.f_g_n
    assert r.x_f_m == 0.015
    assert not r.contact and not r.contact_lost
    assert r.delta_min_n == 0.0
    assert r.stamp == 0.006  # the batch's own (finite) stamp
    # With no finite stamp either, the last valid stamp is kept.
    r = est.update(ProprioBatch(nan3, nan3, nan3, nan3))
    assert not r.valid
    assert r.stamp == pytest.approx(0.003)
    assert r.f_g_n == pytest.approx(2.0, abs=1e-9)
    # The history survives the dropout: [2, 2, 2] + [1.2] -> 1.2 − 2 = −0.8 < −0.75.
    after = est.update(batch_for(NOMINAL, [1.2], t0=0.006, x_f=0.015))
    assert after.valid and after.contact_lost
    assert after.delta_min_n == pytest.approx(-0.8, abs=1e-9)


def test_an_empty_batch_is_invalid():
    est = estimator()
    est.update(batch_for(NOMINAL, [1.5, 1.5]))
    r = est.update(ProprioBatch.empty())
    assert not r.valid
    assert r.gap == 0
    assert r.f_g_n == pytest.approx(1.5, abs=1e-9)
    assert not r.contact and not r.contact_lost


def test_thresholds_validation():
    assert ContactThresholds() == ContactThresholds(sigma_n=0.8, delta_n=0.75, k=3)
    for bad in ({"sigma_n": 0.0}, {"delta_n": -1.0}, {"k": 0}, {"typo": 1}):
        with pytest.raises(ValidationError):
            ContactThresholds(**bad)


# ----------------------------------------------------------------------- property


_field_value = st.one_of(
    st.floats(min_value=-50.0, max_value=500.0, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf]),
)


@st.composite
def proprio_batches(draw):
    n = draw(st.integers(0, 12))
    stamp = [draw(st.one_of(st.floats(0.0, 100.0), st.sampled_from([math.nan, math.inf]))) for _ in range(n)]
    p1 = [draw(_field_value) for _ in range(n)]
    p2 = [draw(_field_value) for _ in range(n)]
    x = [draw(st.one_of(st.floats(-0.05, 0.1), st.sampled_from([math.nan, -math.inf]))) for _ in range(n)]
    return ProprioBatch(*(np.array(v, dtype=float) for v in (stamp, p1, p2, x)))


@settings(max_examples=150, deadline=None)
@given(batches=st.lists(proprio_batches(), min_size=1, max_size=5), k=st.integers(1, 5))
def test_readings_are_always_finite(batches, k):
    est = estimator(k=k)
    for b in batches:
        r = est.update(b)
        values = (r.stamp, r.f_g_n, r.f_g_max_n, r.delta_min_n, r.x_f_m)
        assert all(math.isfinite(v) for v in values), r
        n_bad = sum(
            1
            for i in range(len(b))
            if not all(math.isfinite(float(getattr(b, f)[i])) for f in ("stamp", "p1_kpa", "p2_kpa", "x_f_m"))
        )
        assert r.gap == n_bad
        assert r.valid == (len(b) > n_bad)
        if not r.valid:
            assert not r.contact and not r.contact_lost
