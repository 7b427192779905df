"""Recording cost, log size and replay speed, side by side in one run.

For a mission (default: a one-bolt pybullet mission; `--fake` for the fake
cell), run it twice — without and with `--record` — and print the wall times
and their ratio (goal: recording costs at most 20 %), the log size per minute
of sim time, and how many times faster than the recorded sim time the log
replays: the whole machine, and the proprioception-only check (goal ≥ 20x).

    python benchmarks/recording.py [--fake] [MISSION]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from pickfsm.config import load_mission, mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording.recorder import McapRecorder
from pickfsm.registry import load_registry
from pickfsm.replay import replay_log, replay_proprio

ROOT = Path(__file__).resolve().parents[1]

ONE_BOLT = {
    "version": 1,
    "name": "recording-benchmark",
    "cell": str(ROOT / "configs" / "pybullet_cell.yaml"),
    "scenario": {
        "bolts": [
            {"category": "M8x40", "position_m": [0.48, 0.03], "yaw_rad": 0.4},
            {"category": "M10x50", "position_m": [0.56, -0.08], "upright": True},
        ]
    },
    "bins": {
        "m8": {"position_m": [0.60, 0.42, 0.0], "categories": ["M8x40"]},
        "m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50"]},
    },
}


def timed_run(loaded, record_to: Path | None) -> tuple[float, dict, McapRecorder | None]:  # type: ignore[no-untyped-def]
    run = MissionRun(loaded, seed=0)
    recorder = None
    if record_to is not None:
        recorder = McapRecorder(record_to)
        recorder.attach(run)
        run.closing.append(recorder.close)
    t0 = time.perf_counter()
    summary = run.run()
    return time.perf_counter() - t0, summary, recorder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?")
    ap.add_argument("--fake", action="store_true", help="the fake cell's examples/fake_recovery.yaml")
    args = ap.parse_args()
    registry = load_registry()
    if args.mission:
        loaded = load_mission(args.mission, registry)
    elif args.fake:
        loaded = load_mission(ROOT / "examples" / "fake_recovery.yaml", registry)
    else:
        loaded = mission_from_data(ONE_BOLT, registry, path=ROOT / "benchmarks" / "recording.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        plain, s0, _ = timed_run(loaded, None)
        recorded, s1, rec = timed_run(loaded, path)
        assert s0["final_state"] == s1["final_state"], "recording changed the run"
        sim = s1["sim_time_s"]
        size = path.stat().st_size
        t0 = time.perf_counter()
        report = replay_log(path, registry)
        full = time.perf_counter() - t0
        t0 = time.perf_counter()
        proprio = replay_proprio(path, registry)
        only = time.perf_counter() - t0
    print(f"mission {loaded.config.name} ({loaded.backend.info.name}): {s1['final_state']}, sim {sim:.1f} s")
    print(f"{'':<34} {'wall s':>8}")
    print(f"{'without recording':<34} {plain:8.2f}")
    print(
        f"{'with recording':<34} {recorded:8.2f}   (recorder's own time {rec.seconds:.2f} s, {rec.messages} messages)"
    )
    print(f"recording overhead: {100 * (recorded / plain - 1):+.1f} % (goal <= +20 %)")
    print(f"log size: {size / 1e6:.2f} MB, {size / 1e6 / (sim / 60):.2f} MB per minute of sim time")
    print(f"replay, whole machine: {full:.2f} s, identical={report.identical}: {sim / full:.1f}x faster than sim time")
    print(
        f"replay, proprioception only: {only:.2f} s, identical={proprio.identical}: "
        f"{sim / only:.1f}x faster than sim time (goal >= 20x)"
    )


if __name__ == "__main__":
    main()
