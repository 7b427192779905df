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

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, StrictFloat

from pickfsm.params import CELL_M, MAX_GAIN, Params
from pickfsm.protocols import MotionPlanner, PlanningError
from pickfsm.types import BinSpec, Candidate, PickPlacePlan

if TYPE_CHECKING:
    from pickfsm.registry import Registry


def plan_feasible(
    planner: MotionPlanner,
    s_min: float,
    bin_for: Callable[[str], BinSpec | None],
    q: np.ndarray,
    candidates: Sequence[Candidate],
    scene: Sequence[Candidate] | None = None,
) -> tuple[list[Candidate], list[PickPlacePlan], list[str]]:
    """The feasible candidates (seed 001 §3.3 constraints) with their plans, and why the rest are not.

    Feasible: confidence at least `s_min`, a bin that takes the category, and a pick-and-place plan
    from `q` that avoids the other objects of `scene` (every detected object; defaults to the
    candidates)."""
    scene = candidates if scene is None else scene
    feasible, plans, rejected = [], [], []
    for c in candidates:
        if c.score < s_min:
            rejected.append(f"#{c.id} {c.category}: confidence {c.score:.2f} < s_min {s_min}")
            continue
        bin_spec = bin_for(c.category)
        if bin_spec is None:
            rejected.append(f"#{c.id} {c.category}: no bin takes this category")
            continue
        try:
            others = [o for o in scene if o is not c]
            plans.append(planner.plan_pick_place(q, c, bin_spec, others))
        except PlanningError as exc:
            rejected.append(f"#{c.id} {c.category}: {exc}")
            continue
        feasible.append(c)
    return feasible, plans, rejected


class SelectorParams(Params):
    s_min: StrictFloat = Field(0.5, ge=0, le=1, description="minimum detection confidence (feasibility)")


def _weight(default: float, description: str) -> Any:
    # The terms are min-max normalised, so only the weights' ratios matter; MAX_GAIN keeps J finite.
    return Field(default, ge=0, le=MAX_GAIN, description=description)


class OptimizationParams(SelectorParams):
    lambda_d: StrictFloat = _weight(0.20, "λd: weight of the path length D")
    lambda_t: StrictFloat = _weight(0.15, "λt: weight of the duration T")
    lambda_u: StrictFloat = _weight(0.30, "λu: weight of the localisation uncertainty U")
    lambda_r: StrictFloat = _weight(0.25, "λr: weight of the interference risk R")
    lambda_s: StrictFloat = _weight(0.10, "λs: weight of the confidence s (subtracted)")
    kappa_px2: StrictFloat = Field(
        1000.0, ge=0, le=1e8, description="κ of U (px²): compared with box areas, at most 4096² ≈ 1.7e7 px²"
    )
    epsilon: StrictFloat = Field(
        1e-6, ge=1e-12, le=1.0, description="ε of U (px²): keeps κ / (w·h + ε) finite for an empty box"
    )
    sigma_r_m: StrictFloat = Field(
        0.025, ge=1e-4, le=CELL_M, description="σ_r of R (m); below 0.1 mm no position is that accurate"
    )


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


def localisation_uncertainty(candidates: Sequence[Candidate], kappa_px2: float, epsilon: float) -> np.ndarray:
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
            p.lambda_d * minmax(D)
            + p.lambda_t * minmax(T)
            + p.lambda_u * minmax(U)
            + p.lambda_r * minmax(risk)
            - p.lambda_s * minmax(S)
        )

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

    def select(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> int | None:
        return int(self.rng.integers(len(candidates))) if candidates else None


class ConfidenceSelector:
    """Highest-confidence-first (Table 6 baseline)."""

    def __init__(self, params: SelectorParams) -> None:
        self.s_min = params.s_min

    def select(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> int | None:
        return int(np.argmax([c.score for c in candidates])) if candidates else None


class NearestSelector:
    """Nearest-target-first: shortest camera-to-grasp distance (Table 6 baseline)."""

    def __init__(self, params: SelectorParams) -> None:
        self.s_min = params.s_min

    def select(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> int | None:
        if not candidates:
            return None
        d = [float(np.linalg.norm(pl.key_positions[2] - pl.key_positions[0])) for pl in plans]
        return int(np.argmin(d))


def register(registry: Registry) -> None:
    """The target selectors (the `pickfsm` entry point `selection`): seed 001 §3.3 and Table 6's baselines."""
    registry.add(
        "target_selector",
        "optimization",
        lambda params, build: OptimizationSelector(params),
        OptimizationParams,
        "min J_i over feasible candidates (seed 001 §3.3)",
    )
    registry.add(
        "target_selector",
        "random",
        lambda params, build: RandomSelector(params, build.rng("random-selector")),
        SelectorParams,
        "random feasible (Table 6 baseline)",
    )
    registry.add(
        "target_selector",
        "confidence",
        lambda params, build: ConfidenceSelector(params),
        SelectorParams,
        "highest confidence first (Table 6 baseline)",
    )
    registry.add(
        "target_selector",
        "nearest",
        lambda params, build: NearestSelector(params),
        SelectorParams,
        "nearest target first (Table 6 baseline)",
    )
