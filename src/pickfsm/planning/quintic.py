"""Time scaling shared by planners: quintic point-to-point profiles (seed 001 §3.2.3).

q(t) = a0 + a1 t + … + a5 t⁵ with zero velocity and acceleration at both ends
is q0 + Δq·s(τ), s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t/T. Its peak velocity is
15/8·Δq/T and its peak acceleration 10/√3·Δq/T², which give the shortest T
that respects per-joint velocity and acceleration limits.
"""

from __future__ import annotations

import math

import numpy as np

from pickfsm.types import Trajectory

QUINTIC_PEAK_VEL = 15.0 / 8.0
QUINTIC_PEAK_ACC = 10.0 / math.sqrt(3.0)


def quintic_duration(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """Shortest duration of a synchronised quintic move under the limits."""
    d = np.abs(np.asarray(dq, dtype=float))
    if not np.any(d > 0):
        return 0.0
    t_v = QUINTIC_PEAK_VEL * d / np.asarray(v_max, dtype=float)
    t_a = np.sqrt(QUINTIC_PEAK_ACC * d / np.asarray(a_max, dtype=float))
    return float(max(t_v.max(), t_a.max()))


def quintic_scaling(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dτ, d²s/dτ² of the rest-to-rest quintic at normalised times τ ∈ [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = 30.0 * t**2 * (1.0 - t) ** 2
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


def quintic_trajectory(
    q0: np.ndarray,
    q1: np.ndarray,
    duration: float,
    joint_names: tuple[str, ...],
    *,
    dt: float = 0.01,
    label: str = "",
) -> Trajectory:
    """Joint-space quintic from q0 to q1 (rest to rest), sampled every dt."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if duration <= 0.0:
        z = np.zeros((1, len(q0)))
        return Trajectory(joint_names, np.zeros(1), q1[None, :].copy(), z, z.copy(), label)
    n = max(2, int(math.ceil(duration / dt)) + 1)
    t = np.linspace(0.0, duration, n)
    s, ds, dds = quintic_scaling(t / duration)
    dq = q1 - q0
    q = q0 + s[:, None] * dq
    qd = (ds / duration)[:, None] * dq
    qdd = (dds / duration**2)[:, None] * dq
    return Trajectory(joint_names, t, q, qd, qdd, label)
