"""A small robust Levenberg–Marquardt solver on a manifold (numpy only, no scipy).

The residual vector is made of segments of equal-size groups (2-D
reprojection errors, 3-D prior terms...); a group of norm e costs Huber's
ρ(e) = e² for e ≤ δ and 2δe − δ² beyond, with δ per segment (None: plain
least squares). Each iteration re-weights the groups (IRLS), solves the damped
normal equations with Marquardt's diagonal scaling, and accepts a step only
when the true robust cost goes down, so the result is never worse than the
start on the objective. The Jacobian is by central differences through
`retract` unless the caller supplies one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

S = TypeVar("S")


@dataclass(frozen=True)
class Segment:
    groups: int
    dim: int
    huber: float | None = None


class GroupLoss:
    """Huber cost over the groups of a flat residual vector laid out as `segments`."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        self.segments = tuple(segments)
        self.size = sum(s.groups * s.dim for s in self.segments)

    def _split(self, r: np.ndarray) -> list[tuple[np.ndarray, Segment]]:
        out, at = [], 0
        for seg in self.segments:
            n = seg.groups * seg.dim
            out.append((r[at : at + n].reshape(seg.groups, seg.dim), seg))
            at += n
        return out

    def cost(self, r: np.ndarray) -> float:
        if r.size != self.size:
            raise ValueError(f"residual of size {r.size}, layout expects {self.size}")
        if not np.all(np.isfinite(r)):
            return float("inf")
        total = 0.0
        for block, seg in self._split(r):
            e2 = np.sum(block * block, axis=1)
            if seg.huber is None:
                total += float(e2.sum())
            else:
                e = np.sqrt(e2)
                total += float(np.where(e <= seg.huber, e2, 2.0 * seg.huber * e - seg.huber**2).sum())
        return total

    def sqrt_weights(self, r: np.ndarray) -> np.ndarray:
        out = []
        for block, seg in self._split(r):
            if seg.huber is None:
                w = np.ones(seg.groups)
            else:
                e = np.linalg.norm(block, axis=1)
                w = np.where(e <= seg.huber, 1.0, seg.huber / np.maximum(e, 1e-300))
            out.append(np.repeat(np.sqrt(w), seg.dim))
        return np.concatenate(out)


@dataclass(frozen=True)
class LsqResult(Generic[S]):
    state: S
    cost_initial: float
    cost: float
    iterations: int
    converged: bool
    reason: str


def numeric_jacobian(
    residual: Callable[[S], np.ndarray],
    retract: Callable[[S, np.ndarray], S],
    state: S,
    n_params: int,
    step: float = 1e-6,
) -> np.ndarray:
    r0 = residual(state)
    J = np.empty((r0.size, n_params))
    for k in range(n_params):
        d = np.zeros(n_params)
        d[k] = step
        J[:, k] = (residual(retract(state, d)) - residual(retract(state, -d))) / (2.0 * step)
    return J


def levenberg_marquardt(
    residual: Callable[[S], np.ndarray],
    retract: Callable[[S, np.ndarray], S],
    state: S,
    n_params: int,
    loss: GroupLoss,
    *,
    jacobian: Callable[[S], np.ndarray] | None = None,
    max_iterations: int = 100,
    rtol: float = 1e-12,
) -> LsqResult[S]:
    """Minimise loss.cost(residual(state)) over `n_params` local coordinates.

    `residual(state)` returns the flat residual vector; `retract(state, delta)`
    moves the state by a local step. Non-finite residuals cost +inf, so a
    step into them is rejected.
    """
    jac = jacobian or (lambda s: numeric_jacobian(residual, retract, s, n_params))
    r = np.asarray(residual(state), dtype=np.float64)
    cost = cost0 = loss.cost(r)
    if not np.isfinite(cost0):
        return LsqResult(state, cost0, cost0, 0, False, "non-finite residuals at the start")
    lam = 1e-3
    reason, converged, it = "iteration limit", False, 0
    for _ in range(max_iterations):
        H, g = _normal_equations(jac(state), r, loss)
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(g))):
            reason = "non-finite Jacobian"
            break
        if np.max(np.abs(g)) <= 1e-15 * max(1.0, cost):
            reason, converged = "gradient ~ 0", True
            break
        step, lam = _damped_step(residual, retract, loss, state, H, g, cost, lam)
        if step is None:
            reason, converged = "no step lowers the cost (at a minimum)", True
            break
        improvement = cost - step.cost
        state, r, cost = step.state, step.r, step.cost
        it += 1  # steps taken
        lam = max(lam / 3.0, 1e-12)
        if improvement <= rtol * max(cost, 1e-300) or np.max(np.abs(step.delta)) < 1e-14:
            reason, converged = "cost converged", True
            break
    return LsqResult(state, float(cost0), float(cost), it, converged, reason)


def _normal_equations(J: np.ndarray, r: np.ndarray, loss: GroupLoss) -> tuple[np.ndarray, np.ndarray]:
    """H = JᵀWJ and g = JᵀWr with the IRLS weights of the robust loss at r."""
    sw = loss.sqrt_weights(r)
    Jw = J * sw[:, None]
    return Jw.T @ Jw, Jw.T @ (r * sw)


@dataclass(frozen=True)
class _Step(Generic[S]):
    state: S
    r: np.ndarray
    cost: float
    delta: np.ndarray


def _damped_step(
    residual: Callable[[S], np.ndarray],
    retract: Callable[[S, np.ndarray], S],
    loss: GroupLoss,
    state: S,
    H: np.ndarray,
    g: np.ndarray,
    cost: float,
    lam: float,
) -> tuple[_Step[S] | None, float]:
    """The first Marquardt-scaled step that lowers the cost, raising the damping until one
    does (12 tries), and the damping it took; None when none did."""
    diag = np.maximum(np.diag(H), 1e-12 * max(1e-300, float(np.max(np.diag(H)))))
    for _ in range(12):
        try:
            delta = np.linalg.solve(H + lam * np.diag(diag), -g)
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        candidate = retract(state, delta)
        r_new = np.asarray(residual(candidate), dtype=np.float64)
        cost_new = loss.cost(r_new)
        if cost_new < cost:
            return _Step(candidate, r_new, cost_new, delta), lam
        lam *= 4.0
    return None, lam
