"""Target selection among feasible candidates (seed 001 §3.3, Table 6).

The optimisation-oriented selector minimises

    J_i = λd·D̂_i + λt·T̂_i + λu·Û_i + λr·R̂_i − λs·ŝ_i

over the feasible candidates, every term min–max normalised over the current
set (a term that is equal for all candidates contributes 0). D_i is the path
length over the key poses and T_i the summed duration of the five planned
segments (both from the planner), U_i = (1 − s_i) + κ / (w_i·h_i + ε) the
localisation uncertainty (κ = 1000 px², ε = 1e-6) and
R_i = Σ_{j≠i} exp(−‖p_i − p_j‖² / 2σ_r²) the interference risk with the other
detected objects (σ_r = 25 mm). Default weights are the paper's (0.20, 0.15,
0.30, 0.25, 0.10). The three baselines of Table 6 share the interface.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pickfsm.types import Candidate, PickPlacePlan


class SelectorParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    s_min: float = Field(0.5, ge=0, le=1, description="minimum detection confidence (feasibility)")


class OptimizationParams(SelectorParams):
    lambda_d: float = Field(0.20, ge=0)
    lambda_t: float = Field(0.15, ge=0)
    lambda_u: float = Field(0.30, ge=0)
    lambda_r: float = Field(0.25, ge=0)
    lambda_s: float = Field(0.10, ge=0)
    kappa_px2: float = Field(1000.0, ge=0)
    epsilon: float = Field(1e-6, gt=0)
    sigma_r_m: float = Field(0.025, gt=0)


def minmax(values: np.ndarray) -> np.ndarray:
    lo, hi = float(values.min()), float(values.max())
    if hi - lo <= 1e-12:
        return np.zeros_like(values, dtype=float)
    return (values - lo) / (hi - lo)


def interference_risk(positions: np.ndarray, sigma_r_m: float) -> np.ndarray:
    """R_i for every candidate (positions: (N, 3), base frame)."""
    d2 = ((positions[:, None, :] - positions[None, :, :]) ** 2).sum(-1)
    k = np.exp(-d2 / (2.0 * sigma_r_m**2))
    np.fill_diagonal(k, 0.0)
    return k.sum(axis=1)


def localisation_uncertainty(
    candidates: Sequence[Candidate], kappa_px2: float, epsilon: float
) -> np.ndarray:
    scores = np.array([c.score for c in candidates])
    areas = np.array([c.detection.box[2] * c.detection.box[3] for c in candidates])
    return (1.0 - scores) + kappa_px2 / (areas + epsilon)


class OptimizationSelector:
    def __init__(self, params: OptimizationParams) -> None:
        self.p = params
        self.s_min = params.s_min

    def costs(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> np.ndarray:
        """J_i for each candidate. `neighbours` (M, 3): every detected object,
        feasible or not, for the interference term; defaults to the candidates."""
        p = self.p
        positions = np.array([c.position_base for c in candidates], dtype=float).reshape(-1, 3)
        if neighbours is None:
            risk = interference_risk(positions, p.sigma_r_m)
        else:
            risk = _risk_against(positions, np.asarray(neighbours, float), p.sigma_r_m)
        D = np.array([pl.path_length for pl in plans])
        T = np.array([pl.duration for pl in plans])
        U = localisation_uncertainty(candidates, p.kappa_px2, p.epsilon)
        S = np.array([c.score for c in candidates])
        return (
            p.lambda_d * minmax(D) + p.lambda_t * minmax(T) + p.lambda_u * minmax(U)
            + p.lambda_r * minmax(risk) - p.lambda_s * minmax(S)
        )  # fmt: skip

    def select(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> int | None:
        if not candidates:
            return None
        return int(np.argmin(self.costs(candidates, plans, neighbours)))


def _risk_against(positions: np.ndarray, others: np.ndarray, sigma_r_m: float) -> np.ndarray:
    """R_i against every other detected object (an object at the same spot is itself)."""
    d2 = ((positions[:, None, :] - others[None, :, :]) ** 2).sum(-1)
    k = np.exp(-d2 / (2.0 * sigma_r_m**2))
    k[d2 < 1e-12] = 0.0
    return k.sum(axis=1)


class RandomSelector:
    """Random feasible selection (Table 6 baseline)."""

    def __init__(self, params: SelectorParams, rng: np.random.Generator) -> None:
        self.s_min = params.s_min
        self.rng = rng

    def select(self, candidates, plans, neighbours=None) -> int | None:  # type: ignore[no-untyped-def]
        return int(self.rng.integers(len(candidates))) if candidates else None


class ConfidenceSelector:
    """Highest-confidence-first (Table 6 baseline)."""

    def __init__(self, params: SelectorParams) -> None:
        self.s_min = params.s_min

    def select(self, candidates, plans, neighbours=None) -> int | None:  # type: ignore[no-untyped-def]
        return int(np.argmax([c.score for c in candidates])) if candidates else None


class NearestSelector:
    """Nearest-target-first: shortest camera-to-grasp distance (Table 6 baseline)."""

    def __init__(self, params: SelectorParams) -> None:
        self.s_min = params.s_min

    def select(self, candidates, plans, neighbours=None) -> int | None:  # type: ignore[no-untyped-def]
        if not candidates:
            return None
        d = [float(np.linalg.norm(pl.key_positions[2] - pl.key_positions[0])) for pl in plans]
        return int(np.argmin(d))
