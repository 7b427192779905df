"""What a backend and each pluggable component must provide (structural typing).

A backend bundles one object per device plus `step(dt)` and `close()`. States
talk only to these protocols and to components, never to a concrete backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from pickfsm.types import (
    BinSpec,
    Box,
    Candidate,
    ContactReading,
    Detection,
    Frame,
    JointState,
    PickPlacePlan,
    ProprioBatch,
    TrackResult,
    Trajectory,
)

# ----------------------------------------------------------------------- devices


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds on the backend's clock (sim time in simulation and replay)."""
        ...


@runtime_checkable
class Camera(Protocol):
    def capture(self) -> Frame | None:
        """The latest frame, or None when the camera delivered none this time."""
        ...


@runtime_checkable
class Proprioception(Protocol):
    def read(self) -> ProprioBatch:
        """Every sample since the previous read (possibly none)."""
        ...


@runtime_checkable
class Arm(Protocol):
    joint_names: tuple[str, ...]

    def joint_state(self) -> JointState: ...

    def execute(self, trajectory: Trajectory) -> None:
        """Start following `trajectory` from now; returns at once."""
        ...

    def is_moving(self) -> bool: ...

    def stop(self) -> None:
        """Stop as soon as possible and hold position."""
        ...


@runtime_checkable
class Gripper(Protocol):
    def close(self, force_n: float) -> None:
        """Close with the commanded grasp force."""
        ...

    def open(self) -> None: ...


@runtime_checkable
class Backend(Protocol):
    clock: Clock
    camera: Camera
    proprio: Proprioception
    arm: Arm
    gripper: Gripper

    def step(self, dt: float) -> None:
        """Advance the world by dt (simulation, replay); real hardware waits for the next tick."""
        ...

    def close(self) -> None: ...


# ----------------------------------------------------------------------- components


class Detector(Protocol):
    def detect(self, frame: Frame) -> list[Detection]: ...


class PoseEstimator(Protocol):
    def estimate(self, frame: Frame, detections: Sequence[Detection]) -> list[Candidate]:
        """3D grasp candidates (base frame) for the detections it could recover."""
        ...


class Tracker(Protocol):
    def init(self, rgb: np.ndarray, box: Box) -> None: ...

    def update(self, rgb: np.ndarray) -> TrackResult: ...


class ContactEstimator(Protocol):
    """Fingertip force F_g from the gripper's pressures and finger position,
    with contact (eq. 11) and contact-loss (eq. 12) decisions."""

    sigma_n: float  # contact threshold σ (eq. 11)
    delta_n: float  # contact-loss threshold Δ (eq. 12)
    k: int  # contact-loss difference interval, in samples (eq. 12)
    # False for a gripper without proprioception (finger position only): F_g is NaN and the
    # states decide on x_f alone, saying so.
    measures_force: bool

    def reset(self) -> None: ...

    def update(self, batch: ProprioBatch) -> ContactReading: ...


class FailureFusion(Protocol):
    """Phase-2 grasp-failure probability μ* from visual and proprioceptive cues."""

    mu0: float

    def probability(
        self, f_g_n: float, f_max_n: float, displacement_px: float, box_wh: tuple[float, float]
    ) -> float: ...


class PlanningError(Exception):
    """A motion cannot be planned; the message says why (unreachable, joint limit, collision)."""


class MotionPlanner(Protocol):
    joint_names: tuple[str, ...]

    def camera_configuration(self) -> np.ndarray:
        """The joint configuration of the image-acquisition (survey) pose."""
        ...

    def forward(self, q: np.ndarray) -> np.ndarray:
        """T_base_tool at joint configuration q."""
        ...

    def plan_pick_place(
        self,
        q_start: np.ndarray,
        candidate: Candidate,
        bin_spec: BinSpec,
        others: Sequence[Candidate] = (),
    ) -> PickPlacePlan:
        """The five segments for `candidate`; raises PlanningError (saying why) when
        infeasible. `others` are the other detected objects, obstacles to keep clear of."""
        ...

    def plan_joint_move(self, q_start: np.ndarray, q_goal: np.ndarray) -> Trajectory: ...

    def check_bins(self, bins: Sequence[BinSpec]) -> list[str]:
        """One readable line per bin the arm cannot reach (checked before a mission starts)."""
        ...

    def plan_retreat(self, q_start: np.ndarray, height_m: float) -> Trajectory:
        """Straight up to height_m above the table (Cartesian); no motion if already higher."""
        ...


class TargetSelector(Protocol):
    s_min: float  # candidates below this confidence are infeasible

    def select(
        self,
        candidates: Sequence[Candidate],
        plans: Sequence[PickPlacePlan],
        neighbours: np.ndarray | None = None,
    ) -> int | None:
        """Index of the candidate to grasp next among feasible ones (plans aligned), or None.

        `neighbours` (M, 3) are the positions of every detected object, for interference."""
        ...
