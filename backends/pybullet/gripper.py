"""The simulated proprioceptive soft gripper (seed 000 §3.3): bellows, valve, linkage.

Model (the linearised gripper of `pickfsm.proprioception.gripper_model`, with
the *true* parameters of this simulated gripper):

- Each finger of the Panda hand is driven through its own identical linkage
  from one antagonistic bellows pair: link angle θ = (x_open − x_f) / r_x,
  actuator displacement y = r_y·θ, so each finger's closing force is
  F_finger = (F_a − k_a·y)·r_y / r_x with F_a = A·(P1 − P2).
- The passive bellows (P2) is a closed air volume of length L0 pre-charged at
  `p2_kpa`; the actuator compresses it isothermally:
  P2_abs = P2_abs,0 · L0 / (L0 − y).
- The active bellows (P1) is filled through a valve: P1 follows its set point
  with a first-order lag (τ_p) and a flow-rate limit (fill / exhaust rate).
  To close with a commanded grasp force F_cmd the controller's set point is
  P1* = P2 + (k_a·y + F_cmd·r_x/r_y) / A, recomputed from the measured
  finger position: in free motion the fingers follow the pressure ramp
  (spring balance), at contact they stop and P1 settles where the fingertips
  press with F_cmd. To open, P1* = 0 and the passive side pushes the fingers open.
- The finger joints also see viscous damping, which the estimators do not know.

What a real gripper would publish — P1, P2 and the finger position x_f, at
the physics rate (1 kHz), with noise — is all the controller gets. The force
the fingertips really exert comes from the physics engine's contacts and is
the oracle's alone.
"""

from __future__ import annotations

import math

from pickfsm.proprioception.gripper_model import KPA, GripperModel

ATMOSPHERE_KPA = 101.325


class GripperCommand:
    """What the controller last asked of the gripper: close with a force, or open."""

    def __init__(self) -> None:
        self.f_cmd = 0.0
        self.closing = False

    def close(self, force_n: float) -> None:
        self.closing = True
        self.f_cmd = float(force_n)

    def open(self) -> None:
        self.closing = False


class BellowsActuator(GripperCommand):
    def __init__(
        self,
        model: GripperModel,
        *,
        fill_rate_kpa_s: float,
        exhaust_rate_kpa_s: float,
        time_constant_s: float,
        bellows_length_m: float,
    ) -> None:
        self.m = model
        self.fill_rate = fill_rate_kpa_s
        self.exhaust_rate = exhaust_rate_kpa_s
        self.tau = time_constant_s
        self.length = bellows_length_m
        self.p1 = 0.0
        self.p2 = model.p2_kpa
        super().__init__()

    def displacement(self, x_f: float) -> float:
        m = self.m
        return m.r_y_m_per_rad * (m.x_open_m - x_f) / m.r_x_m_per_rad

    def passive_pressure(self, y: float) -> float:
        p_abs = (self.m.p2_kpa + ATMOSPHERE_KPA) * self.length / max(self.length - y, 1e-4)
        return p_abs - ATMOSPHERE_KPA

    def step(self, h: float, x_f: float) -> float:
        """Advance the valve by h seconds at finger position x_f; each finger's closing force (N)."""
        m = self.m
        y = self.displacement(x_f)
        self.p2 = self.passive_pressure(y)
        if self.closing:
            target = self.p2 + (m.k_a_n_per_m * y + self.f_cmd * m.r_x_m_per_rad / m.r_y_m_per_rad) / (m.area_m2 * KPA)
            rate = self.fill_rate
        else:
            target, rate = 0.0, self.exhaust_rate
        dp = (target - self.p1) * min(1.0, h / self.tau)
        limit = rate * h
        self.p1 = max(0.0, self.p1 + max(-limit, min(limit, dp)))
        f_a = m.area_m2 * (self.p1 - self.p2) * KPA
        return (f_a - m.k_a_n_per_m * y) * m.r_y_m_per_rad / m.r_x_m_per_rad


def mismatched(model: GripperModel, mismatch: float, signs: tuple[float, float, float]) -> GripperModel:
    """The simulated gripper's true parameters: the nominal ones off by ±mismatch."""
    if mismatch == 0:
        return model
    return model.scaled(
        {
            "area_m2": 1 + signs[0] * mismatch,
            "k_a_n_per_m": 1 + signs[1] * mismatch,
            "r_x_m_per_rad": 1 + signs[2] * mismatch,
        }
    )


def finger_closing_speed(model: GripperModel, fill_rate_kpa_s: float) -> float:
    """Free-closing speed of a fingertip (m/s) when the valve fills at its limit (spring balance)."""
    dy_dt = fill_rate_kpa_s * KPA * model.area_m2 / model.k_a_n_per_m
    return dy_dt * model.r_x_m_per_rad / model.r_y_m_per_rad if math.isfinite(dy_dt) else 0.0


class RigidFingers(GripperCommand):
    """A rigid parallel gripper: the Panda's own fingers under position control with a force
    limit (the world sends the commands). Closing drives both fingers towards 0 at `speed_m_s`
    until the part stops them at the commanded force; opening drives them back to `x_open_m`.
    It has no proprioception: no pressures (NaN in the samples), only the finger position."""

    p1 = math.nan
    p2 = math.nan

    def __init__(self, speed_m_s: float, open_force_n: float, x_open_m: float) -> None:
        self.speed_m_s = speed_m_s
        self.open_force_n = open_force_n
        self.x_open_m = x_open_m
        super().__init__()

    def target(self) -> tuple[float, float]:
        """(finger position target, force limit) of the command now."""
        return (0.0, self.f_cmd) if self.closing else (self.x_open_m, self.open_force_n)
