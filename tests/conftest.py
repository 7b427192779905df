"""Shared fixtures: a registry and a small fake-cell mission builder."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.registry import Registry, load_registry

ROOT = Path(__file__).resolve().parents[1]
FAKE_CELL = ROOT / "configs" / "fake_cell.yaml"

BINS = {
    "small_bolts": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]},
    "large_bolts": {"position_m": [0.15, -0.42, 0.0], "categories": ["M8"]},
    "parts": {"position_m": [0.75, 0.42, 0.0], "categories": ["cuboid"]},
}
M6 = {"category": "M6", "position_m": [0.42, 0.02], "size_m": [0.04, 0.012, 0.012]}
M8 = {"category": "M8", "position_m": [0.50, -0.06], "size_m": [0.05, 0.016, 0.016]}
CUBOID = {"category": "cuboid", "position_m": [0.46, 0.10], "size_m": [0.05, 0.03, 0.03], "hold_force_n": 6.0}


@pytest.fixture(scope="session")
def registry() -> Registry:
    return load_registry(plugins=False)


def fake_mission(
    objects: list[dict[str, Any]] | None = None, failures: list[dict[str, Any]] | None = None, **sections: Any
) -> dict[str, Any]:
    """A mission dict in the fake cell; keyword sections replace or extend the defaults."""
    data: dict[str, Any] = {
        "version": 1,
        "name": "test",
        "cell": str(FAKE_CELL),
        "scenario": {"objects": copy.deepcopy(objects or [M6]), "failures": failures or []},
        "bins": copy.deepcopy(BINS),
        "limits": {"max_sim_time_s": 300, "tick_s": 0.01},
    }
    data.update(sections)
    return data


class Outcome:
    def __init__(self, run: MissionRun, summary: dict[str, Any]) -> None:
        self.run = run
        self.summary = summary
        self.trace = run.machine.trace
        self.world = run.backend.world
        self.oracle = run.backend.oracle()

    def edges(self) -> list[tuple[str, str, str]]:
        return [(r.source, r.event, r.target) for r in self.trace]

    def events(self) -> list[str]:
        return [r.event for r in self.trace]

    def first(self, event: str):  # type: ignore[no-untyped-def]
        return next(r for r in self.trace if r.event == event)


@pytest.fixture
def run_mission(registry: Registry):  # type: ignore[no-untyped-def]
    def run(data: dict[str, Any], seed: int = 0, listeners=()) -> Outcome:  # type: ignore[no-untyped-def]
        loaded = mission_from_data(data, registry, path=ROOT / "tests" / "mission.yaml")
        mission = MissionRun(loaded, seed=seed, listeners=listeners)
        return Outcome(mission, mission.run())

    return run
