"""The soft-actuated rigid gripper of seed 000 §3.3 (Wang and Wang 2020), linearised.

Antagonistic bellows drive a six-bar linkage with one generalised coordinate,
the link angle θ (0 = fully open). Near its working range the linkage is
taken as linear:

    y(θ)   = r_y · θ                  actuator (bellows) displacement, m
    x_f(θ) = x_open − r_x · θ         fingertip position, m; 0 = the fingertips meet

so ∂y/∂θ = r_y and |∂x_f/∂θ| = r_x (the configurable linkage ratio is r_x / r_y).
The actuation force is F_a = A · (P1 − P2) with the pressures in Pa, the bellows
act as an axial spring k_a, the link has inertia M (constant in θ, so the
Coriolis term C vanishes) and gravity g(θ) is neglected for horizontal fingers.
The equation of motion is

    M θ̈ = (F_a − k_a·y) · r_y − F_g · r_x

with F_g the force the fingertips press on the object. In a static grasp
θ̈ = 0 and F_g = (F_a − k_a·y) · r_y / r_x, which is what the quasi-static
estimator uses; the momentum observer of eq. 8 also accounts for M θ̈.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, StrictFloat, model_validator

from pickfsm.params import MAX_GAIN, MAX_PRESSURE_KPA, Params

KPA = 1e3  # Pa per kPa


# Floors of the divisors: far below any real gripper; a tiny positive value would turn the
# forces, pressures and closing speeds computed from the model into inf.
SMALLEST = {"area_m2": 1e-6, "r_y_m_per_rad": 1e-4, "r_x_m_per_rad": 1e-4, "inertia_kg_m2": 1e-9}


class GripperModel(Params):
    """Nominal model parameters (from calibration). Defaults: a bench-top prototype.

    Upper bounds: what a gripper's finger can be, with room for the ±50 % mismatch a scenario
    may apply (`scaled`).
    """

    area_m2: StrictFloat = Field(3.0e-4, gt=0, le=0.1, description="effective bellows area A")
    k_a_n_per_m: StrictFloat = Field(800.0, gt=0, le=MAX_GAIN, description="axial stiffness of the actuator")
    r_y_m_per_rad: StrictFloat = Field(0.01, gt=0, le=1.0, description="∂y/∂θ")
    r_x_m_per_rad: StrictFloat = Field(0.04, gt=0, le=1.0, description="|∂x_f/∂θ|")
    x_open_m: StrictFloat = Field(0.04, gt=0, le=1.0, description="fingertip position when fully open")
    inertia_kg_m2: StrictFloat = Field(1.0e-4, gt=0, le=1.0, description="link inertia M")
    p2_kpa: StrictFloat = Field(20.0, ge=0, le=MAX_PRESSURE_KPA, description="passive bellows pressure at rest")
    closed_x_f_m: StrictFloat = Field(
        0.0008, ge=0, le=1.0, description="x_f below which the gripper counts as fully closed"
    )

    @model_validator(mode="after")
    def _physical(self) -> GripperModel:
        for name, low in SMALLEST.items():
            if getattr(self, name) < low:
                raise ValueError(f"{name} must be >= {low:g} (a gripper's is far larger)")
        if self.closed_x_f_m >= self.x_open_m:
            raise ValueError("closed_x_f_m must be below x_open_m (the fully open fingertip position)")
        return self

    def theta(self, x_f_m: np.ndarray | float) -> np.ndarray:
        return (self.x_open_m - np.asarray(x_f_m, dtype=float)) / self.r_x_m_per_rad

    def actuator_displacement(self, x_f_m: np.ndarray | float) -> np.ndarray:
        return self.r_y_m_per_rad * self.theta(x_f_m)

    def actuation_force(self, p1_kpa: np.ndarray, p2_kpa: np.ndarray) -> np.ndarray:
        """F_a = A · (P1 − P2)."""
        return self.area_m2 * (np.asarray(p1_kpa) - np.asarray(p2_kpa)) * KPA

    def static_grip_force(self, p1_kpa: np.ndarray, p2_kpa: np.ndarray, x_f_m: np.ndarray) -> np.ndarray:
        """F_g of a static grasp: (F_a − k_a·y) · r_y / r_x."""
        f_a = self.actuation_force(p1_kpa, p2_kpa)
        spring = self.k_a_n_per_m * self.actuator_displacement(x_f_m)
        return (f_a - spring) * self.r_y_m_per_rad / self.r_x_m_per_rad

    def p1_for(self, f_g_n: np.ndarray, x_f_m: np.ndarray, p2_kpa: np.ndarray) -> np.ndarray:
        """The active pressure that holds force f_g_n at finger position x_f_m (static)."""
        f_a = (
            self.k_a_n_per_m * self.actuator_displacement(x_f_m)
            + np.asarray(f_g_n) * self.r_x_m_per_rad / self.r_y_m_per_rad
        )
        return np.asarray(p2_kpa) + f_a / (self.area_m2 * KPA)

    def scaled(self, factors: dict[str, float]) -> GripperModel:
        """A copy with some parameters multiplied (a calibration mismatch). Not validated again:
        the simulated true gripper may lie past the bounds a nominal model is held to."""
        data = self.model_dump()
        return self.model_copy(update={key: float(data[key] * f) for key, f in factors.items()})
