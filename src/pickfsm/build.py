"""What a component factory gets: the mission, the scenario, the bins, seeded randomness."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.config import MissionConfig
from pickfsm.types import BinSpec


@dataclass(frozen=True)
class BuildContext:
    mission: MissionConfig
    cell_dir: Path
    scenario: Any
    bins: tuple[BinSpec, ...]
    seed: int
    backend: Any = None  # set once the backend exists, for the components

    def rng(self, purpose: str) -> np.random.Generator:
        """An independent, reproducible random stream per purpose (same seed, same run)."""
        return np.random.default_rng([self.seed, zlib.crc32(purpose.encode())])

    def resolve_path(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else (self.cell_dir / p)


def bins_from_config(mission: MissionConfig) -> tuple[BinSpec, ...]:
    return tuple(
        BinSpec(name, np.array(b.position_m, dtype=float), tuple(b.categories), b.size_m, b.wall_m)
        for name, b in mission.bins.items()
    )
