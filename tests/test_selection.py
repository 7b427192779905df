"""Target selection J_i and the Table 6 baselines of seed 001 §3.3 (src/pickfsm/selection.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from pickfsm.selection import (
    ConfidenceSelector,
    NearestSelector,
    OptimizationParams,
    OptimizationSelector,
    RandomSelector,
    SelectorParams,
    interference_risk,
    localisation_uncertainty,
    minmax,
)
from pickfsm.types import Candidate, Detection, PickPlacePlan, Trajectory


def candidate(i: int, score: float, wh: tuple[float, float], pos) -> Candidate:
    return Candidate(
        id=i,
        detection=Detection("M6", score, (100.0, 100.0, wh[0], wh[1])),
        position_base=np.asarray(pos, dtype=float),
        psi_rad=0.0,
        T_base_grasp=np.eye(4),
        category="M6",
    )


def segment(duration: float) -> Trajectory:
    return Trajectory(("x",), np.array([0.0, duration]), np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)))


def plan(i: int, x: float, durations) -> PickPlacePlan:
    """Key poses cam (0,0,.4) -> pre (x,0,.4) -> grasp (x,0,0) -> lift (x,0,.4) -> bin (x,.5,.4)
    -> release (x,.5,.1): path length x + 0.4 + 0.4 + 0.5 + 0.3 = x + 1.6."""
    keys = np.array([[0, 0, 0.4], [x, 0, 0.4], [x, 0, 0.0], [x, 0, 0.4], [x, 0.5, 0.4], [x, 0.5, 0.1]], dtype=float)
    return PickPlacePlan(i, "bin", tuple(segment(d) for d in durations), keys)


# Three candidates:      score  box (px)   area   position (m)
#   A                    0.9    50 x 20    1000   (0,     0, 0)
#   B                    0.6    25 x 20     500   (0.025, 0, 0)
#   C                    0.8    50 x 40    2000   (0.1,   0, 0)
CANDS = [
    candidate(0, 0.9, (50.0, 20.0), (0.0, 0.0, 0.0)),
    candidate(1, 0.6, (25.0, 20.0), (0.025, 0.0, 0.0)),
    candidate(2, 0.8, (50.0, 40.0), (0.1, 0.0, 0.0)),
]
# Plans:  pre x   D = x + 1.6   segment durations          T
#   A     0.3     1.9           1.0 0.5 0.5 1.5 0.5        4.0
#   B     0.1     1.7           1.0 0.5 0.5 1.0 0.5        3.5
#   C     0.6     2.2           1.5 0.5 0.5 2.0 0.5        5.0
PLANS = [
    plan(0, 0.3, (1.0, 0.5, 0.5, 1.5, 0.5)),
    plan(1, 0.1, (1.0, 0.5, 0.5, 1.0, 0.5)),
    plan(2, 0.6, (1.5, 0.5, 0.5, 2.0, 0.5)),
]


def test_plan_terms():
    assert [p.path_length for p in PLANS] == pytest.approx([1.9, 1.7, 2.2], abs=1e-12)
    assert [p.duration for p in PLANS] == pytest.approx([4.0, 3.5, 5.0], abs=1e-12)


def test_default_weights_are_the_papers():
    p = OptimizationParams()
    assert (p.lambda_d, p.lambda_t, p.lambda_u, p.lambda_r, p.lambda_s) == (0.20, 0.15, 0.30, 0.25, 0.10)
    assert (p.kappa_px2, p.epsilon, p.sigma_r_m, p.s_min) == (1000.0, 1e-6, 0.025, 0.5)


def test_interference_risk_by_hand():
    # σ_r = 25 mm -> 2σ_r² = 0.00125 m².
    #   A–B: d = 0.025, d² = 0.000625 -> exp(−0.5)
    #   A–C: d = 0.1,   d² = 0.01     -> exp(−8)
    #   B–C: d = 0.075, d² = 0.005625 -> exp(−4.5)
    positions = np.array([c.position_base for c in CANDS])
    expected = [
        math.exp(-0.5) + math.exp(-8.0),  # R_A = 0.606531 + 0.000335 = 0.606866
        math.exp(-0.5) + math.exp(-4.5),  # R_B = 0.606531 + 0.011109 = 0.617640
        math.exp(-8.0) + math.exp(-4.5),  # R_C = 0.000335 + 0.011109 = 0.011444
    ]
    assert interference_risk(positions, 0.025) == pytest.approx(expected, rel=1e-12)
    assert interference_risk(positions, 0.025) == pytest.approx([0.606866, 0.617640, 0.011444], abs=1e-6)


def test_localisation_uncertainty_by_hand():
    # U = (1 − s) + κ/(w·h + ε), κ = 1000, ε = 1e-6
    expected = [
        0.1 + 1000 / (1000 + 1e-6),  # A: 0.1 + 0.999999999 = 1.099999999
        0.4 + 1000 / (500 + 1e-6),  # B: 0.4 + 1.999999996 = 2.399999996
        0.2 + 1000 / (2000 + 1e-6),  # C: 0.2 + 0.49999999975 = 0.69999999975
    ]
    assert localisation_uncertainty(CANDS, 1000.0, 1e-6) == pytest.approx(expected, rel=1e-12)


def test_j_by_hand_with_the_papers_weights():
    sel = OptimizationSelector(OptimizationParams())
    # Min–max normalisation of every term over {A, B, C}:
    D_hat = [(1.9 - 1.7) / (2.2 - 1.7), 0.0, 1.0]  # [0.4, 0, 1]
    T_hat = [(4.0 - 3.5) / (5.0 - 3.5), 0.0, 1.0]  # [1/3, 0, 1]
    U = [0.1 + 1000 / (1000 + 1e-6), 0.4 + 1000 / (500 + 1e-6), 0.2 + 1000 / (2000 + 1e-6)]
    U_hat = [(U[0] - U[2]) / (U[1] - U[2]), 1.0, 0.0]  # [0.4/1.7 = 0.235294, 1, 0]
    R = [math.exp(-0.5) + math.exp(-8), math.exp(-0.5) + math.exp(-4.5), math.exp(-8) + math.exp(-4.5)]
    R_hat = [(R[0] - R[2]) / (R[1] - R[2]), 1.0, 0.0]  # [0.595422/0.606195 = 0.982228, 1, 0]
    S_hat = [(0.9 - 0.6) / (0.9 - 0.6), 0.0, (0.8 - 0.6) / (0.9 - 0.6)]  # [1, 0, 2/3]
    expected = [
        0.20 * D_hat[i] + 0.15 * T_hat[i] + 0.30 * U_hat[i] + 0.25 * R_hat[i] - 0.10 * S_hat[i] for i in range(3)
    ]
    # J_A = 0.08 + 0.05 + 0.070588 + 0.245557 − 0.1      = 0.346145
    # J_B = 0    + 0    + 0.3      + 0.25     − 0        = 0.55
    # J_C = 0.2  + 0.15 + 0        + 0        − 0.066667 = 0.283333
    assert expected == pytest.approx([0.346145, 0.55, 0.283333], abs=1e-6)
    assert sel.costs(CANDS, PLANS) == pytest.approx(expected, abs=1e-9)
    assert sel.select(CANDS, PLANS) == 2  # C has the lowest J


def test_weights_steer_the_choice():
    # Only the path-length weight: the shortest path (B, D = 1.7) wins.
    only_d = OptimizationParams(lambda_d=1.0, lambda_t=0, lambda_u=0, lambda_r=0, lambda_s=0)
    assert OptimizationSelector(only_d).select(CANDS, PLANS) == 1
    assert OptimizationSelector(only_d).costs(CANDS, PLANS) == pytest.approx([0.4, 0.0, 1.0], abs=1e-9)
    # Only confidence (−λs·ŝ): the most confident (A, s = 0.9) wins.
    only_s = OptimizationParams(lambda_d=0, lambda_t=0, lambda_u=0, lambda_r=0, lambda_s=1.0)
    assert OptimizationSelector(only_s).costs(CANDS, PLANS) == pytest.approx([-1.0, 0.0, -2 / 3], abs=1e-9)
    assert OptimizationSelector(only_s).select(CANDS, PLANS) == 0


def test_minmax():
    assert minmax(np.array([2.0, 4.0, 3.0])).tolist() == [0.0, 1.0, 0.5]
    assert minmax(np.array([7.0, 7.0, 7.0])).tolist() == [0.0, 0.0, 0.0]
    assert minmax(np.array([5.0])).tolist() == [0.0]


def test_equal_terms_contribute_nothing():
    # Same plan, box and spacing for all three; only the score differs -> J = −λs·ŝ.
    same = [candidate(i, s, (40.0, 30.0), (0.2 * i, 0.0, 0.0)) for i, s in enumerate([0.7, 0.9, 0.8])]
    plans = [plan(i, 0.3, (1.0, 1.0, 1.0, 1.0, 1.0)) for i in range(3)]
    # Boxes equal but scores differ, so U = (1 − s) + κ/area still varies: Û = [1, 0, 0.5].
    # Positions 0.2 m apart: R ≈ e^{−32} ≈ 1.3e-14 and e^{−128}; spread < 1e-12 -> 0.
    costs = OptimizationSelector(OptimizationParams()).costs(same, plans)
    # J = 0.30·Û − 0.10·ŝ with ŝ = [0, 1, 0.5]: [0.3, −0.1, 0.15 − 0.05 = 0.1]
    assert costs == pytest.approx([0.3, -0.1, 0.1], abs=1e-9)
    # Everything equal: J is 0 for all.
    clones = [candidate(i, 0.8, (40.0, 30.0), (0.2 * i, 0.0, 0.0)) for i in range(3)]
    assert OptimizationSelector(OptimizationParams()).costs(clones, plans).tolist() == [0.0, 0.0, 0.0]


def test_risk_against_every_detected_object():
    # Only A and C are feasible, but B is on the table too: R_A = e^−0.5 + e^−8, R_C = e^−8 + e^−4.5,
    # R̂ = [1, 0] -> J_A gains λr = 0.25 over the same pair scored without B (where R_A = R_C).
    sel = OptimizationSelector(OptimizationParams())
    pair, pair_plans = [CANDS[0], CANDS[2]], [PLANS[0], PLANS[2]]
    neighbours = np.array([c.position_base for c in CANDS])
    with_b = sel.costs(pair, pair_plans, neighbours)
    without_b = sel.costs(pair, pair_plans)
    assert (with_b - without_b).tolist() == pytest.approx([0.25, 0.0], abs=1e-12)


def test_select_of_nothing_is_none():
    rng = np.random.default_rng(0)
    assert OptimizationSelector(OptimizationParams()).select([], []) is None
    assert RandomSelector(SelectorParams(), rng).select([], []) is None
    assert ConfidenceSelector(SelectorParams()).select([], []) is None
    assert NearestSelector(SelectorParams()).select([], []) is None


def test_confidence_baseline_picks_the_highest_score():
    assert ConfidenceSelector(SelectorParams()).select(CANDS, PLANS) == 0  # A: 0.9


def test_nearest_baseline_picks_the_shortest_camera_to_grasp_distance():
    # ‖grasp − cam‖ = √(x² + 0.4²): A √0.25 = 0.5, B √0.17 = 0.412, C √0.52 = 0.721 -> B.
    assert NearestSelector(SelectorParams()).select(CANDS, PLANS) == 1


def test_random_baseline_follows_its_seeded_rng():
    sel = RandomSelector(SelectorParams(), np.random.default_rng(1234))
    reference = np.random.default_rng(1234)
    picks = [sel.select(CANDS, PLANS) for _ in range(20)]
    assert picks == [int(reference.integers(3)) for _ in range(20)]
    assert set(picks) <= {0, 1, 2}
    assert len(set(picks)) > 1  # 20 draws from 3: not all the same for this seed
    again = RandomSelector(SelectorParams(), np.random.default_rng(1234))
    assert [again.select(CANDS, PLANS) for _ in range(20)] == picks


@pytest.mark.parametrize("bad", [{"lambda_d": -0.1}, {"sigma_r_m": 0.0}, {"s_min": 1.5}, {"epsilon": 0}, {"x": 1}])
def test_bad_selector_params_are_refused(bad):
    with pytest.raises(ValidationError):
        OptimizationParams(**bad)
