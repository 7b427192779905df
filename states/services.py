"""Everything the mission's states may talk to: the devices and the components, and the base of
the states that talk to them.

States receive this at construction; they never see a concrete backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pickfsm.config import MissionConfig
from pickfsm.engine import State
from pickfsm.protocols import (
    Arm,
    Camera,
    ContactEstimator,
    Detector,
    FailureFusion,
    Gripper,
    MotionPlanner,
    PoseEstimator,
    Proprioception,
    TargetSelector,
    Tracker,
)
from pickfsm.selection import plan_feasible
from pickfsm.types import BinSpec, Candidate, PickPlacePlan


@dataclass(frozen=True)
class CellServices:
    camera: Camera
    proprio: Proprioception
    arm: Arm
    gripper: Gripper
    detector: Detector
    pose: PoseEstimator
    tracker: Tracker
    contact: ContactEstimator
    fusion: FailureFusion
    selector: TargetSelector
    planner: MotionPlanner
    bins: tuple[BinSpec, ...]
    config: MissionConfig  # the mission as loaded

    def plan_feasible(
        self, q: np.ndarray, candidates: Sequence[Candidate], scene: Sequence[Candidate] | None = None
    ) -> tuple[list[Candidate], list[PickPlacePlan], list[str]]:
        """The feasible candidates with their plans, and why the rest are not (`selection.plan_feasible`)."""
        return plan_feasible(self.planner, self.selector.s_min, self.bin_for, q, candidates, scene)

    def bin_for(self, category: str) -> BinSpec | None:
        for b in self.bins:
            if category in b.categories:
                return b
        return None


class CellState(State):
    """A state of the mission: it talks to the cell through `self.cell`, and keeps nothing else
    on itself (what a visit needs goes in its `scratch`)."""

    def __init__(self, services: CellServices) -> None:
        self.cell = services

    @property
    def closed_x_f_m(self) -> float:
        """The finger position at which the fingers have met (the cell's gripper model)."""
        return self.cell.config.cell.gripper.closed_x_f_m

    @property
    def measures_force(self) -> bool:
        """Does the contact estimator give F_g? (An estimator written before the attribute does.)"""
        return bool(getattr(self.cell.contact, "measures_force", True))
