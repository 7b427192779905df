"""The replayed-logs backend: a recorded mission's sensor streams served again in recorded sim time,
and the commands the machine sends compared with the recorded ones (`pickfsm replay`).

What it serves is the recorded log itself, in the place of a scenario:
`pickfsm.replay` builds it through the registry with the log in hand as
`build.scenario`; a mission file cannot name it (its preflight says so).
Components that cannot run on recorded data (the fake backend's, which read
its world) are stood in for by `ReplayBackend.replayed_component`, which
serves their recorded outputs. `register` adds it to a registry.
"""

from __future__ import annotations

from typing import Any

from pickfsm.build import BuildContext
from pickfsm.recording.log import Log
from pickfsm.registry import Registry

from .backend import Divergence, ReplayBackend
from .components import ReplayedComponent
from .devices import LogEnded
from .params import ReplayBackendParams

__all__ = [
    "Divergence",
    "LogEnded",
    "ReplayBackend",
    "ReplayBackendParams",
    "ReplayedComponent",
    "make_backend",
    "register",
]

NOT_FROM_A_MISSION = "backend 'replay' serves a recorded log: replay one with `pickfsm replay LOG`"


def make_backend(params: ReplayBackendParams, build: BuildContext) -> ReplayBackend:
    if not isinstance(build.scenario, Log):
        raise ValueError(NOT_FROM_A_MISSION)
    return ReplayBackend(build.scenario, exact=params.exact)


def preflight(params: ReplayBackendParams, build: BuildContext, planner: Any) -> list[str]:
    return [] if isinstance(build.scenario, Log) else [f"cell.backend: {NOT_FROM_A_MISSION}"]


def register(registry: Registry) -> None:
    registry.add(
        "backend",
        "replay",
        make_backend,
        ReplayBackendParams,
        "a recorded log served again in recorded time (pickfsm replay)",
        preflight=preflight,
    )
