"""The blackboard of the pick-and-place mission: every key, its type and default."""

from __future__ import annotations

from dataclasses import dataclass, field

from pickfsm.engine import transient
from pickfsm.types import (
    Box,
    Candidate,
    ContactReading,
    FloatArray,
    Frame,
    PickPlacePlan,
    PlacedRecord,
    TrackResult,
)


@dataclass
class CellContext:
    # Sensing, refreshed every tick by the Cell supervisor.
    frame: Frame | None = transient(None)
    contact: ContactReading | None = None
    # Perception and selection.
    candidates: list[Candidate] = field(default_factory=list)
    target: Candidate | None = None
    plan: PickPlacePlan | None = transient(None)
    last_position: FloatArray | None = None  # where the target was last known (base frame)
    # Tracking (phases 1 and 2).
    track: TrackResult | None = None
    track_box0: Box | None = None  # X0: the target's box when the grasp began
    # Grasp (phases 2 and 3).
    grasp_force_n: float = 4.0
    f_max_n: float = 0.0
    mu_star: float = 0.0
    # Book-keeping.
    cycle_start_s: float | None = None
    attempts: int = 0
    placed: list[PlacedRecord] = field(default_factory=list)
