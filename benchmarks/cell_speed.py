"""Where the wall time of a pybullet mission goes, and the sim-time / wall-time factor.

Runs a mission (default examples/bolt_sorting.yaml) once, timing each part:
rendering (camera images and their noise), physics (the 1 kHz steps of arm,
gripper and engine), perception (detector, pose estimator, tracker),
planning (every planner call) and the rest (states, engine, estimators).
Prints the table and, as its last line, `sim/wall: X` (X > 1 is faster than
real time).

    python benchmarks/cell_speed.py [MISSION] [--seed N] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict
from pathlib import Path

from pickfsm.cliutil import parse_sets
from pickfsm.config import load_mission
from pickfsm.mission import MissionRun
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]


def timed(totals: dict[str, float], counts: dict[str, int], label: str, fn):  # type: ignore[no-untyped-def]
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - t0
            counts[label] += 1

    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default=str(ROOT / "examples" / "bolt_sorting.yaml"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a mission value")
    args = ap.parse_args()

    loaded = load_mission(args.mission, load_registry(), parse_sets(tuple(args.set)))
    run = MissionRun(loaded, seed=args.seed)
    totals: dict[str, float] = defaultdict(float)
    counts: dict[str, int] = defaultdict(int)
    world = getattr(run.backend, "world", None)
    # Rendering happens inside capture(): time it there, then take it out of perception's share.
    if world is not None and hasattr(world, "render"):
        world.render = timed(totals, counts, "rendering", world.render)
    run.backend.step = timed(totals, counts, "physics", run.backend.step)
    camera = run.backend.camera
    camera.capture = timed(totals, counts, "camera (incl. rendering)", camera.capture)
    s = run.services
    for obj, method, label in [
        (s.detector, "detect", "perception"),
        (s.pose, "estimate", "perception"),
        (s.tracker, "init", "perception"),
        (s.tracker, "update", "perception"),
        (s.planner, "plan_pick_place", "planning"),
        (s.planner, "plan_joint_move", "planning"),
        (s.planner, "plan_retreat", "planning"),
        (s.contact, "update", "proprioception"),
    ]:
        setattr(obj, method, timed(totals, counts, label, getattr(obj, method)))
    t0 = time.perf_counter()
    summary = run.run()
    wall = time.perf_counter() - t0
    sim = summary["sim_time_s"]
    camera_only = totals.pop("camera (incl. rendering)", 0.0) - totals.get("rendering", 0.0)
    totals["camera noise model"] = camera_only
    accounted = sum(totals.values())
    totals["states, engine, rest"] = wall - accounted
    print(
        f"mission {loaded.config.name}: {summary['final_state']}, placed {summary['placed']}/{summary['objects']}"
        f", correct bin {summary.get('correct_bin', '?')}, sim {sim:.1f} s, wall {wall:.1f} s"
    )
    print(f"{'part':<24} {'wall s':>8} {'share':>7} {'calls':>7} {'ms/call':>8}")
    for label, t in sorted(totals.items(), key=lambda kv: -kv[1]):
        n = counts.get(label, 0)
        per = f"{1000 * t / n:8.2f}" if n else f"{'':>8}"
        print(f"{label:<24} {t:8.2f} {100 * t / wall:6.1f}% {n:7d} {per}")
    print(f"sim/wall: {sim / wall:.2f}")


if __name__ == "__main__":
    main()
