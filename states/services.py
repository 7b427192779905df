"""Everything the mission's states may talk to: the devices and the components.

States receive this at construction; they never see a concrete backend.
"""

from __future__ import annotations

from dataclasses import dataclass

from pickfsm.config import MissionConfig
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
from pickfsm.types import BinSpec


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
    settings: MissionConfig

    def bin_for(self, category: str) -> BinSpec | None:
        for b in self.bins:
            if category in b.categories:
                return b
        return None
