"""Visual–proprioceptive failure fusion, eq. 13–16 of seed 000 (src/pickfsm/fusion.py)."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from pickfsm.fusion import (
    FusionParams,
    PaperFusion,
    proprioceptive_failure_probability,
    visual_failure_probability,
)


def literal_mu_p(f_g: float, f_max: float, alpha: float) -> float:
    """Eq. 13 exactly as printed in the paper."""
    num = math.exp(-alpha * abs(f_g - f_max) ** 2)
    return num / (num + math.exp(-alpha * f_g**2))


def literal_mu_v(d: float, a: float, b: float, beta: float) -> float:
    """Eq. 14 exactly as printed in the paper."""
    if d * d >= a * a + b * b:
        return 1.0
    D = math.sqrt(a * a + b * b)
    num = math.exp(-beta * d * d)
    return num / (math.exp(-beta * (D - d) ** 2) + num)


# ----------------------------------------------------------------------- μ_p (eq. 13)


def test_mu_p_at_f_max_is_about_zero():
    # α = −1, F_g = F_max = 10: z = α((F_g−F_max)² − F_g²) = −1·(0 − 100) = 100,
    # μ_p = 1/(1 + e^100) = 3.72e-44.
    mu = proprioceptive_failure_probability(10.0, 10.0, -1.0)
    assert mu == pytest.approx(3.7200759760208356e-44, rel=1e-9)
    # F_max = 100: z = 10 000, far past the logistic's cut-off -> exactly 0.
    assert proprioceptive_failure_probability(100.0, 100.0, -1.0) == 0.0


def test_mu_p_at_zero_force_is_about_one():
    # F_g = 0, F_max = 10, α = −1: z = −1·(100 − 0) = −100, μ_p = 1/(1 + e^−100) = 1 − 3.7e-44.
    assert proprioceptive_failure_probability(0.0, 10.0, -1.0) == pytest.approx(1.0, abs=1e-15)
    assert proprioceptive_failure_probability(0.0, 100.0, -1.0) == 1.0


@pytest.mark.parametrize("f_max", [10.0, 7.3, 4.0, 0.9, 123.456])
@pytest.mark.parametrize("alpha", [-1.0, -0.01, -25.0])
def test_mu_p_is_exactly_one_half_at_half_f_max(f_max, alpha):
    # F_g = F_max/2: (F_max/2 − F_max)² = (F_max/2)², so both exponentials are equal -> 1/2.
    assert proprioceptive_failure_probability(f_max / 2, f_max, alpha) == 0.5


def test_mu_p_hand_computed_value():
    # α = −0.3, F_g = 2.5, F_max = 4: e^{0.3·2.25} / (e^{0.3·2.25} + e^{0.3·6.25})
    #   = 1 / (1 + e^{0.3·(6.25 − 2.25)}) = 1 / (1 + e^{1.2}) = 0.231475216...
    assert proprioceptive_failure_probability(2.5, 4.0, -0.3) == pytest.approx(0.23147521650098238, rel=1e-12)


@pytest.mark.parametrize(
    ("f_g", "f_max", "alpha"),
    [
        (2.5, 4.0, -0.3),
        (1.0, 4.0, -1.0),
        (3.9, 4.0, -0.5),
        (6.0, 8.0, -0.2),
        (0.3, 1.2, -2.0),
        (5.0, 4.0, -0.4),
        (0.0, 2.0, -0.7),
        (12.0, 12.0, -0.05),
    ],
)
def test_mu_p_matches_the_literal_formula(f_g, f_max, alpha):
    assert proprioceptive_failure_probability(f_g, f_max, alpha) == pytest.approx(
        literal_mu_p(f_g, f_max, alpha), rel=1e-12, abs=1e-300
    )


def test_mu_p_falls_as_the_grip_force_rises():
    values = [proprioceptive_failure_probability(f, 8.0, -0.3) for f in (0.0, 1.0, 2.0, 4.0, 6.0, 8.0)]
    assert values == sorted(values, reverse=True)
    assert values[0] > 0.99 and values[-1] < 0.01


@pytest.mark.parametrize("f_g", [1e6, -1e6, 1e12, 1e200, -1e200])
def test_mu_p_does_not_overflow_for_huge_forces(f_g):
    mu = proprioceptive_failure_probability(f_g, 10.0, -1.0)
    assert math.isfinite(mu) and 0.0 <= mu <= 1.0
    # A force far above F_max/2 means the grasp holds (μ_p -> 0); far below, it failed.
    assert mu == (0.0 if f_g > 0 else 1.0)


def test_mu_p_huge_f_max():
    # F_g = 0 with F_max = 1e6: z = α·F_max² = −1e12 -> μ_p = 1.
    assert proprioceptive_failure_probability(0.0, 1e6, -1.0) == 1.0
    assert proprioceptive_failure_probability(1e6, 1e6, -1.0) == 0.0
    assert proprioceptive_failure_probability(5e5, 1e6, -1.0) == 0.5


# ----------------------------------------------------------------------- μ_v (eq. 14)


def test_mu_v_at_start_position_is_about_zero():
    # d = 0, a = 60, b = 80 -> D = 100; β = −0.002:
    # z = β(d² − (D−d)²) = −0.002·(0 − 10 000) = 20, μ_v = 1/(1 + e^20) = 2.06e-9.
    assert visual_failure_probability(0.0, 60.0, 80.0, -0.002) == pytest.approx(2.0611536181902037e-09, rel=1e-9)


@pytest.mark.parametrize(("a", "b"), [(30.0, 40.0), (60.0, 80.0), (12.0, 5.0), (7.0, 7.0)])
def test_mu_v_is_exactly_one_half_at_half_diagonal(a, b):
    D = math.sqrt(a * a + b * b)
    assert visual_failure_probability(D / 2, a, b, -0.002) == 0.5
    assert visual_failure_probability(-D / 2, a, b, -0.002) == 0.5  # only |d| matters


def test_mu_v_is_one_on_and_beyond_the_diagonal():
    # a = 30, b = 40: a² + b² = 2500, so d = 50 is on the diagonal.
    assert visual_failure_probability(50.0, 30.0, 40.0, -0.002) == 1.0
    assert visual_failure_probability(math.nextafter(50.0, math.inf), 30.0, 40.0, -0.002) == 1.0
    assert visual_failure_probability(50.0001, 30.0, 40.0, -0.002) == 1.0
    assert visual_failure_probability(-50.0, 30.0, 40.0, -0.002) == 1.0
    assert visual_failure_probability(1e3, 30.0, 40.0, -0.002) == 1.0
    # Just inside the diagonal eq. 14 still applies: z = −0.002·(2500 − 0) = −5,
    # μ_v = 1/(1 + e^−5) = 0.99330714907...
    inside = visual_failure_probability(49.999999, 30.0, 40.0, -0.002)
    assert inside == pytest.approx(0.9933071490757153, rel=1e-6)
    assert inside < 1.0


def test_mu_v_hand_computed_value():
    # d = 10, a = 30, b = 40 (D = 50), β = −0.002:
    # e^{0.002·100} / (e^{0.002·1600} + e^{0.002·100}) = 1/(1 + e^{3.2 − 0.2}) = 1/(1 + e^3) = 0.047425873...
    assert visual_failure_probability(10.0, 30.0, 40.0, -0.002) == pytest.approx(0.04742587317756678, rel=1e-12)


@pytest.mark.parametrize(
    ("d", "a", "b", "beta"),
    [
        (10.0, 30.0, 40.0, -0.002),
        (0.0, 30.0, 40.0, -0.002),
        (37.0, 30.0, 40.0, -0.01),
        (3.0, 12.0, 5.0, -0.05),
        (49.0, 30.0, 40.0, -0.002),
        (80.0, 100.0, 20.0, -0.001),
    ],
)
def test_mu_v_matches_the_literal_formula(d, a, b, beta):
    assert visual_failure_probability(d, a, b, beta) == pytest.approx(
        literal_mu_v(d, a, b, beta), rel=1e-12, abs=1e-300
    )


@pytest.mark.parametrize("d", [1e6, -1e6, 1e12, 1e200])
def test_mu_v_does_not_overflow_for_huge_displacements(d):
    assert visual_failure_probability(d, 30.0, 40.0, -0.002) == 1.0


def test_mu_v_does_not_overflow_for_huge_boxes():
    # a = b = 1e6: z = β(0 − 2e12) = 4e9 -> 0 (target still, huge box), no OverflowError.
    assert visual_failure_probability(0.0, 1e6, 1e6, -0.002) == 0.0


# ----------------------------------------------------------------------- μ* and eq. 16


F_G, F_MAX, DISP, BOX = 2.5, 4.0, 10.0, (30.0, 40.0)
MU_P = 0.23147521650098238  # 1/(1 + e^1.2), α = −0.3 (see above)
MU_V = 0.04742587317756678  # 1/(1 + e^3),   β = −0.002 (see above)


@pytest.mark.parametrize(
    ("blend", "expected"),
    [
        (0.0, MU_P),  # λ = 0: proprioception only
        (1.0, MU_V),  # λ = 1: vision only
        (0.5, 0.13945054483927458),  # (0.231475 + 0.047426) / 2
        (0.25, 0.75 * MU_P + 0.25 * MU_V),  # 0.173607 + 0.011856 = 0.185463
    ],
)
def test_blend_of_eq_15(blend, expected):
    fusion = PaperFusion(FusionParams(alpha=-0.3, beta=-0.002, blend=blend))
    assert fusion.probability(F_G, F_MAX, DISP, BOX) == pytest.approx(expected, rel=1e-12)


def test_failed_is_strictly_greater_than_mu0():
    fusion = PaperFusion(FusionParams(mu0=0.5))
    assert fusion.failed(0.5) is False
    assert fusion.failed(math.nextafter(0.5, 1.0)) is True
    assert fusion.failed(0.4999) is False
    assert fusion.failed(0.9) is True
    strict = PaperFusion(FusionParams(mu0=0.8))
    assert strict.failed(0.8) is False
    assert strict.failed(0.81) is True


def test_a_held_still_object_is_not_a_failure_and_a_slid_out_one_is():
    fusion = PaperFusion(FusionParams())  # α = −1, β = −0.002, λ = 0.5, μ0 = 0.5
    # Full force, no motion: μ_p = 1/(1+e^16) ≈ 1.1e-7, μ_v = 1/(1+e^5) ≈ 0.0067 -> μ* ≈ 0.0034.
    held = fusion.probability(4.0, 4.0, 0.0, (30.0, 40.0))
    assert held == pytest.approx(0.5 * 1 / (1 + math.exp(16)) + 0.5 / (1 + math.exp(5)), rel=1e-12)
    assert not fusion.failed(held)
    # No force, moved a whole diagonal: μ_p ≈ 1, μ_v = 1 -> μ* ≈ 1.
    gone = fusion.probability(0.0, 4.0, 60.0, (30.0, 40.0))
    assert gone == pytest.approx(1.0, abs=1e-6)
    assert fusion.failed(gone)


# ----------------------------------------------------------------------- parameters


def test_default_params():
    p = FusionParams()
    assert (p.alpha, p.beta, p.blend, p.mu0) == (-1.0, -0.002, 0.5, 0.5)


@pytest.mark.parametrize(
    "bad",
    [
        {"alpha": 0.0},
        {"alpha": 1.0},
        {"beta": 0.0},
        {"beta": 0.5},
        {"blend": -0.01},
        {"blend": 1.01},
        {"mu0": 0.0},
        {"mu0": 1.0},
        {"gamma": 1.0},
    ],
)
def test_bad_params_are_refused(bad):
    with pytest.raises(ValidationError):
        FusionParams(**bad)


@pytest.mark.parametrize("blend", [0.0, 1.0])
def test_blend_limits_are_accepted(blend):
    assert FusionParams(blend=blend).blend == blend
