"""Regenerate the small shipped logs used as regression tests (tests/test_recording.py).

    .venv/bin/python tests/data/logs/make_logs.py

Run it only when a change of behaviour is intended: the logs pin the transitions
and commands of these missions, and the replay test fails when they change.
"""

from __future__ import annotations

from pathlib import Path

from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording.recorder import McapRecorder
from pickfsm.registry import load_registry

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]

MISSIONS = {
    "fake_nominal": {
        "objects": [{"category": "M6", "position_m": [0.42, 0.02], "size_m": [0.04, 0.012, 0.012]}],
        "failures": [],
    },
    "fake_failures": {
        "objects": [
            {"category": "M6", "position_m": [0.42, 0.02], "size_m": [0.04, 0.012, 0.012]},
            {"category": "cuboid", "position_m": [0.46, 0.10], "size_m": [0.05, 0.03, 0.03], "hold_force_n": 6.0},
        ],
        "failures": [
            {"kind": "squeeze_out", "attempt": 1},
            {"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [0.03, 0.0]},
        ],
    },
}


def mission(name: str) -> dict:
    return {
        "version": 1,
        "name": name,
        "cell": str(ROOT / "configs" / "fake_cell.yaml"),
        "scenario": MISSIONS[name],
        "bins": {
            "small_bolts": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]},
            "parts": {"position_m": [0.75, 0.42, 0.0], "categories": ["cuboid"]},
        },
        "limits": {"max_sim_time_s": 120, "tick_s": 0.01},
    }


def record(name: str, path: Path) -> dict:
    loaded = mission_from_data(mission(name), load_registry(plugins=False), path=HERE / f"{name}.yaml")
    run = MissionRun(loaded, seed=0)
    recorder = McapRecorder(path)
    recorder.attach(run)
    run.closing.append(recorder.close)
    return run.run()


if __name__ == "__main__":
    for name in MISSIONS:
        summary = record(name, HERE / f"{name}.mcap")
        print(name, summary["final_state"], summary["failures_detected"], (HERE / f"{name}.mcap").stat().st_size)
