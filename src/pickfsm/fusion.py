"""Visual–proprioceptive grasp-failure fusion for detection phase 2 (seed 000 §3.4, eq. 13–16).

    μ_p = e^{−α|F_g−F_max|²} / (e^{−α|F_g−F_max|²} + e^{−α F_g²})                 (13)
    μ_v = e^{−β d²} / (e^{−β(D−d)²} + e^{−β d²})  if d² < a² + b², else 1          (14)
    μ*  = (1 − λ) μ_p + λ μ_v                                                       (15)
    failure  ⇔  μ* > μ0                                                             (16)

with d = ‖X − X0‖ the tracked displacement of the target since the grasp began
(pixels), a, b the sides of its box and D = √(a² + b²). Both ratios are
evaluated in the algebraically equal logistic form 1 / (1 + e^z), which cannot
overflow. α and β must be negative (the paper says so but gives no values):
with these forms μ_p = 1/2 exactly at F_g = F_max/2 and μ_v = 1/2 at d = D/2,
and |α|, |β| set how sharp the switch is. λ and μ0 are not given either; the
defaults below weigh both cues equally and call a failure past even odds.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pydantic import Field, StrictFloat

from pickfsm.params import MAX_GAIN, Params

if TYPE_CHECKING:
    from pickfsm.registry import Registry


class FusionParams(Params):
    # |α|, |β| only set how sharp the switch is (the logistic form cannot overflow); at
    # MAX_GAIN it is already a step at F_max/2 (at d = D/2), so larger values mean nothing more.
    alpha: StrictFloat = Field(-1.0, ge=-MAX_GAIN, lt=0, description="α of eq. 13 (1/N²), negative")
    beta: StrictFloat = Field(-0.002, ge=-MAX_GAIN, lt=0, description="β of eq. 14 (1/px²), negative")
    blend: StrictFloat = Field(0.5, ge=0, le=1, description="λ of eq. 15: weight of the visual cue")
    mu0: StrictFloat = Field(0.5, gt=0, lt=1, description="μ0 of eq. 16: failure threshold")


def _logistic(z: float) -> float:
    """1 / (1 + e^z), safe for any z."""
    if z > 700.0:
        return 0.0
    if z < -700.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(z))


def proprioceptive_failure_probability(f_g_n: float, f_max_n: float, alpha: float) -> float:
    """μ_p of eq. 13."""
    # (F_g − F_max)² − F_g² = F_max·(F_max − 2F_g): the same z, without squaring huge forces.
    return _logistic(alpha * f_max_n * (f_max_n - 2.0 * f_g_n))


def visual_failure_probability(displacement_px: float, a_px: float, b_px: float, beta: float) -> float:
    """μ_v of eq. 14."""
    diag2 = a_px * a_px + b_px * b_px
    d = abs(displacement_px)
    if d * d >= diag2:
        return 1.0
    diag = math.sqrt(diag2)
    return _logistic(beta * (d * d - (diag - d) ** 2))


class PaperFusion:
    """The seed's blend of eq. 13–16."""

    def __init__(self, params: FusionParams) -> None:
        self.alpha = params.alpha
        self.beta = params.beta
        self.blend = params.blend
        self.mu0 = params.mu0

    def probability(self, f_g_n: float, f_max_n: float, displacement_px: float, box_wh: tuple[float, float]) -> float:
        """μ* of eq. 15."""
        mu_p = proprioceptive_failure_probability(f_g_n, f_max_n, self.alpha)
        mu_v = visual_failure_probability(displacement_px, box_wh[0], box_wh[1], self.beta)
        return (1.0 - self.blend) * mu_p + self.blend * mu_v

    def failed(self, mu_star: float) -> bool:
        """Eq. 16."""
        return mu_star > self.mu0


def register(registry: Registry) -> None:
    """The failure fusion (the `pickfsm` entry point `fusion`)."""
    registry.add(
        "failure_fusion",
        "paper",
        lambda params, build: PaperFusion(params),
        FusionParams,
        "μ* = (1−λ)μ_p + λμ_v > μ0 (seed 000 eq. 13–16)",
    )
