"""Accuracy of the first perception baseline (depth segmentation) against the oracle.

Random single-bolt scenes in the pybullet cell (category, standing or lying,
position and yaw drawn at random), seen once from the survey pose. For each:
was it detected, was its category right, the 3D error of the grasp point
(mid-shank, seed 001 §3.2.2) and, for lying bolts, of ψ (modulo 180°).
Prints the median and p95 of each and the category accuracy.

    python benchmarks/perception.py [--scenes 100] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import mission_from_data
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]
CATEGORIES = ("M4x20", "M6x30", "M8x40", "M10x50", "M12x60")


def scene(rng: np.random.Generator) -> dict:
    return {
        "category": CATEGORIES[int(rng.integers(len(CATEGORIES)))],
        "position_m": [float(rng.uniform(0.40, 0.62)), float(rng.uniform(-0.14, 0.14))],
        "yaw_rad": float(rng.uniform(-math.pi, math.pi)),
        "upright": bool(rng.random() < 0.5),
    }


def mission_data(bolt: dict) -> dict:
    """A mission of the pybullet cell holding the one bolt (its bin takes every category)."""
    return {
        "version": 1,
        "name": "perception-benchmark",
        "cell": str(ROOT / "configs" / "pybullet_cell.yaml"),
        "scenario": {"bolts": [bolt]},
        "bins": {"all": {"position_m": [0.15, 0.45, 0.0], "categories": list(CATEGORIES)}},
    }


def observe(registry: Any, bolt: dict, seed: int) -> tuple[list, Any]:
    """(the candidates the detector and pose estimator find in one survey frame, the oracle's bolt)."""
    loaded = mission_from_data(mission_data(bolt), registry, path=ROOT / "benchmarks" / "scene.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), seed)
    backend = loaded.backend.info.factory(loaded.backend.params, build)
    try:
        detector = loaded.components["detector"].info.factory(loaded.components["detector"].params, build)
        pose = loaded.components["pose"].info.factory(loaded.components["pose"].params, build)
        frame = backend.camera.capture()
        candidates = pose.estimate(frame, detector.detect(frame))
        truth = backend.oracle().objects()[0]
    finally:
        backend.close()
    return candidates, truth


def score(candidates: list, truth: Any) -> dict:
    """One scene's row: detected, and for the candidate nearest the true grasp point, whether its
    category is right, its grasp point error and (a lying bolt) its ψ error."""
    row = {"category": truth.category, "upright": truth.upright, "detected": bool(candidates)}
    if candidates:
        gp = truth.grasp_point
        c = min(candidates, key=lambda c: float(np.linalg.norm(c.position_base - gp)))
        row["correct"] = c.category == truth.category
        row["error_mm"] = 1000 * float(np.linalg.norm(c.position_base - gp))
        if not truth.upright:
            axis = truth.T_base_object[:3, 2]
            true_psi = math.atan2(axis[1], axis[0])
            d = (math.degrees(c.psi_rad - true_psi) + 90) % 180 - 90  # ψ is an axis: modulo 180°
            row["psi_deg"] = abs(d)
    return row


def stats(values: list[float]) -> str:
    if not values:
        return "n/a"
    return f"median {np.median(values):6.2f}  p95 {np.percentile(values, 95):6.2f}  (n={len(values)})"


def print_report(rows: list[dict], seed: int) -> None:
    detected = [r for r in rows if r["detected"]]
    print(f"\nperception baseline (depth segmentation), {len(rows)} single-bolt scenes, seed {seed}")
    print(f"detected              {len(detected)}/{len(rows)} ({100 * len(detected) / len(rows):.1f}%)")
    print(
        f"category accuracy     {sum(r['correct'] for r in detected)}/{len(detected)} "
        f"({100 * sum(r['correct'] for r in detected) / max(len(detected), 1):.1f}% of detected)"
    )
    for label, subset in (
        ("all", detected),
        ("standing", [r for r in detected if r["upright"]]),
        ("lying", [r for r in detected if not r["upright"]]),
    ):
        print(f"grasp point error mm  {label:<9} {stats([r['error_mm'] for r in subset])}")
    print(f"psi error deg (lying) {'':<9} {stats([r['psi_deg'] for r in detected if 'psi_deg' in r])}")
    for cat in CATEGORIES:
        sub = [r for r in rows if r["category"] == cat]
        ok = sum(r.get("correct", False) for r in sub)
        print(f"  {cat:<7} {ok}/{len(sub)} correct")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    registry = load_registry()
    rng = np.random.default_rng(args.seed)
    rows = []
    t0 = time.perf_counter()
    for i in range(args.scenes):
        candidates, truth = observe(registry, scene(rng), i)  # scene i's simulator seed is i
        rows.append(score(candidates, truth))
        if (i + 1) % 10 == 0:
            print(f"  {i + 1}/{args.scenes} scenes, {time.perf_counter() - t0:.0f} s", flush=True)
    print_report(rows, args.seed)


if __name__ == "__main__":
    main()
