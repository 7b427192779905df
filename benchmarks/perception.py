"""Perception against the oracle: the depth-segmentation baseline beside the learned detector.

Two scene kinds in the pybullet cell, built as mission data (`mission_from_data` and the registry,
no backend import) and seen once from the survey pose:

- controlled: one to four bolts, at least 25 mm apart, on the clean table;
- challenging: three to six bolts in touching groups of two or three (0.5–4 mm between their
  footprints), upright and lying mixed, and one to three distractor parts of the scenario's
  `parts:` (small cuboids, pucks, soft blocks) a few millimetres from them.

Two pipelines run on the same frame: the baseline (`depth_segmentation` detector + `depth` pose)
and the learned one (`boltlite` detector + `box_depth` pose; `--weights W`, else the shipped
weights; without either the baseline alone is scored).

Matching: the candidates and the scene's true bolts are paired one to one, nearest grasp points
first, a pair only where the candidate's grasp point is within 10 mm of the true (oracle,
mid-shank) grasp point; a true bolt is detected if it is paired. Scored over the bolts in view
(the oracle's mask of the frame shows at least 25 pixels of them); a candidate paired with no
bolt at all (one on a part, a ghost) is a false candidate. Category accuracy, the grasp-point 3D
error and the ψ error of lying bolts (modulo 180°) are of the paired ones, so the errors are
below 10 mm by construction. Wall time: detector plus pose estimator on one frame (the learned
detector's first frame, which builds its runtime, is run once untimed).

    python benchmarks/perception.py [--scenes 100] [--seed 0] [--weights W]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import mission_from_data
from pickfsm.perception.depth_segmentation import BOLTS
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]
CATEGORIES = tuple(b[0] for b in BOLTS)
DIMS = {name: (d, length, s, k) for name, d, length, s, k in BOLTS}  # shank d, length L, across flats s, head k
PART_CATEGORY = "part"
KINDS = ("controlled", "challenging")
PIPELINES = ("baseline", "learned")
MATCH_M = 0.010
MIN_VISIBLE_PX = 25  # as the bolts dataset labels a bolt
REGION = ((0.40, 0.62), (-0.14, 0.14))  # in view from the survey pose, clear of the fingertips
APART_M = 0.025
CLUSTER_GAP_M = (0.0005, 0.004)
GROUP_APART_M = 0.012
PART_GAP_M = (0.002, 0.012)
UPRIGHT_P = {"controlled": 0.5, "challenging": 0.4}
LEARNED = {"detector": {"name": "boltlite"}, "pose": {"name": "box_depth"}}
GOALS = (
    "learned ahead of the baseline on challenging scenes (detection rate)",
    "median 3D grasp-point error <= 1.5 mm on controlled scenes (learned)",
)

Capsule = tuple[np.ndarray, np.ndarray, float]  # a segment on the table and a radius


# ----------------------------------------------------------------------- footprints (pure)


def bolt_footprint(bolt: dict) -> list[Capsule]:
    """A bolt's footprint on the table, a little larger than it: standing, the head's circumscribed
    disc; lying along its yaw from the head's bearing face, the head (a k x across-corners rectangle,
    its circumscribed disc) and the shank (a capsule of its radius)."""
    d, length, s, k = DIMS[bolt["category"]]
    ac = s / math.cos(math.pi / 6)
    o = np.asarray(bolt["position_m"], dtype=float)
    if bolt["upright"]:
        return [(o, o, ac / 2)]
    u = np.array([math.cos(bolt["yaw_rad"]), math.sin(bolt["yaw_rad"])])
    head = o - 0.5 * k * u
    return [(head, head, math.hypot(k / 2, ac / 2)), (o, o + length * u, d / 2)]


def part_footprint(part: dict) -> list[Capsule]:
    c = np.asarray(part["position_m"], dtype=float)
    sx, sy, _ = part["size_m"]
    return [(c, c, sx / 2 if part["shape"] == "cylinder" else math.hypot(sx, sy) / 2)]


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """The least distance between two segments in the plane (0 where they cross)."""
    if (p1 - p0).any() and (q1 - q0).any():
        d1, d2 = _cross(q0, q1, p0), _cross(q0, q1, p1)
        d3, d4 = _cross(p0, p1, q0), _cross(p0, p1, q1)
        if d1 * d2 < 0 and d3 * d4 < 0:
            return 0.0
    return min(
        _point_segment(p0, q0, q1), _point_segment(p1, q0, q1), _point_segment(q0, p0, p1), _point_segment(q1, p0, p1)
    )


def clearance(a: list[Capsule], b: list[Capsule]) -> float:
    """The smallest gap between two footprints (negative where they overlap)."""
    return min(segment_distance(p0, p1, q0, q1) - ra - rb for p0, p1, ra in a for q0, q1, rb in b)


def in_region(footprint: list[Capsule]) -> bool:
    (x0, x1), (y0, y1) = REGION
    return all(x0 + r <= p[0] <= x1 - r and y0 + r <= p[1] <= y1 - r for p0, p1, r in footprint for p in (p0, p1))


# ----------------------------------------------------------------------- scenes (pure)


def _bolt(rng: np.random.Generator, kind: str, xy: np.ndarray, yaw: float | None = None) -> dict:
    return {
        "category": CATEGORIES[int(rng.integers(len(CATEGORIES)))],
        "position_m": [round(float(xy[0]), 5), round(float(xy[1]), 5)],
        "yaw_rad": round(float(rng.uniform(-math.pi, math.pi) if yaw is None else yaw), 4),
        "upright": bool(rng.random() < UPRIGHT_P[kind]),
    }


def _random_xy(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(*REGION[0]), rng.uniform(*REGION[1])])


def _fits(footprint: list[Capsule], taken: list[list[Capsule]], gap: float) -> bool:
    return in_region(footprint) and all(clearance(footprint, t) >= gap for t in taken)


def controlled_scene(rng: np.random.Generator) -> dict:
    """One to four bolts, each at least APART_M from the others."""
    bolts: list[dict] = []
    taken: list[list[Capsule]] = []
    for _ in range(int(rng.integers(1, 5))):
        for _try in range(200):
            b = _bolt(rng, "controlled", _random_xy(rng))
            if _fits(bolt_footprint(b), taken, APART_M):
                bolts.append(b)
                taken.append(bolt_footprint(b))
                break
    return {"bolts": bolts, "parts": []}


def _slid(rng: np.random.Generator, bolt: dict, group: list[list[Capsule]], gap: float) -> dict | None:
    """`bolt` moved along a random direction from the group's centre until `gap` separates its
    footprint from the group's (bisection: the gap grows with the distance along the ray)."""
    centre = np.mean([p for fp in group for c in fp for p in c[:2]], axis=0)
    a = float(rng.uniform(-math.pi, math.pi))
    direction = np.array([math.cos(a), math.sin(a)])

    def at(t: float) -> dict:
        xy = centre + t * direction
        return bolt | {"position_m": [round(float(xy[0]), 5), round(float(xy[1]), 5)]}

    def gap_at(t: float) -> float:
        return min(clearance(bolt_footprint(at(t)), fp) for fp in group)

    lo, hi = 0.0, 0.15
    if gap_at(hi) < gap:
        return None
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap_at(mid) < gap else (lo, mid)
    return at(hi)


def _cluster(rng: np.random.Generator, size: int) -> list[dict] | None:
    """`size` bolts touching one another: half of them parallel to the first, the rest at random."""
    first = _bolt(rng, "challenging", _random_xy(rng))
    bolts, prints = [first], [bolt_footprint(first)]
    while len(bolts) < size:
        yaw = first["yaw_rad"] + (rng.normal(0, 0.05) if rng.random() < 0.5 else rng.uniform(-math.pi, math.pi))
        yaw += math.pi * float(rng.random() < 0.5)  # head at either end
        b = _slid(rng, _bolt(rng, "challenging", np.zeros(2), yaw), prints, float(rng.uniform(*CLUSTER_GAP_M)))
        if b is None:
            return None
        bolts.append(b)
        prints.append(bolt_footprint(b))
    return bolts


def _add_cluster(rng: np.random.Generator, size: int, bolts: list[dict], taken: list[list[Capsule]]) -> None:
    for _try in range(100):
        group = _cluster(rng, size)
        if group is not None and all(_fits(bolt_footprint(b), taken, GROUP_APART_M) for b in group):
            bolts.extend(group)
            taken.extend(bolt_footprint(b) for b in group)
            return


def _part(rng: np.random.Generator) -> dict:
    shape = ("cuboid", "cylinder", "soft")[int(rng.integers(3))]
    if shape == "cylinder":  # a washer or a nut-sized puck
        d = float(rng.uniform(0.012, 0.03))
        size = [d, d, float(rng.uniform(0.003, 0.012))]
    else:
        size = [float(rng.uniform(0.015, 0.045)), float(rng.uniform(0.012, 0.03)), float(rng.uniform(0.008, 0.03))]
    xy = _random_xy(rng)
    return {
        "shape": shape,
        "category": PART_CATEGORY,
        "position_m": [round(float(xy[0]), 5), round(float(xy[1]), 5)],
        "yaw_rad": round(float(rng.uniform(-math.pi, math.pi)), 4),
        "size_m": [round(v, 4) for v in size],
    }


def challenging_scene(rng: np.random.Generator) -> dict:
    """Three to six bolts in touching groups of two or three, and one to three parts close by."""
    bolts: list[dict] = []
    taken: list[list[Capsule]] = []
    left = int(rng.integers(3, 7))
    while left > 0:
        size = left if left <= 3 else int(rng.integers(2, min(3, left - 2) + 1))  # no bolt left alone
        _add_cluster(rng, size, bolts, taken)
        left -= size
    parts = []
    for _ in range(int(rng.integers(1, 4))):
        for _try in range(200):
            p = _part(rng)
            near = min((clearance(part_footprint(p), t) for t in taken), default=0.0)
            if _fits(part_footprint(p), taken, PART_GAP_M[0]) and near <= PART_GAP_M[1]:
                parts.append(p)
                taken.append(part_footprint(p))
                break
    return {"bolts": bolts, "parts": parts}


SCENES: dict[str, Callable[[np.random.Generator], dict]] = {
    "controlled": controlled_scene,
    "challenging": challenging_scene,
}


def mission_data(scenario: dict, components: dict | None = None) -> dict:
    """A mission of the pybullet cell holding the scene (one bin takes every category)."""
    data = {
        "version": 1,
        "name": "perception-benchmark",
        "cell": str(ROOT / "configs" / "pybullet_cell.yaml"),
        "scenario": {k: v for k, v in scenario.items() if v},
        "bins": {"all": {"position_m": [0.15, 0.45, 0.0], "categories": [*CATEGORIES, PART_CATEGORY]}},
    }
    if components:
        data["components"] = components
    return data


# ----------------------------------------------------------------------- running the pipelines


@dataclass
class Learned:
    """The learned pipeline's components, resolved once; the detector is built once (its weights
    load and its runtime is made on the first frame), the pose estimator per scene."""

    detector_spec: Any
    pose_spec: Any
    detector: Any = None
    warm: bool = False
    warm_s: float = 0.0  # the untimed first frame


@dataclass
class Observation:
    truth: list[Any]  # the oracle's bolts
    visible_px: list[int]
    results: dict[str, tuple[list, float]] = field(default_factory=dict)  # pipeline -> (candidates, seconds)


def _build(spec: Any, build: BuildContext) -> Any:
    return spec.info.factory(spec.params, build)


def _timed(detector: Any, pose: Any, frame: Any) -> tuple[list, float]:
    t0 = time.perf_counter()
    candidates = pose.estimate(frame, detector.detect(frame))
    return candidates, time.perf_counter() - t0


def observe(registry: Any, scenario: dict, seed: int, learned: Learned | None) -> Observation:
    """One survey frame of the scene through both pipelines, and the oracle's bolts in it. The
    baseline is built per scene: it caches its segmentation per frame (seq, stamp), which every
    scene's first frame shares."""
    loaded = mission_from_data(mission_data(scenario), registry, path=ROOT / "benchmarks" / "scene.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), seed)
    backend = loaded.backend.info.factory(loaded.backend.params, build)
    try:
        frame = backend.camera.capture()
        oracle = backend.oracle()
        bolts = [o for o in oracle.objects() if o.kind == "bolt"]
        masks = oracle.masks()
        obs = Observation(bolts, [int(masks[o.index].sum()) if o.index in masks else 0 for o in bolts])
        base = (_build(loaded.components["detector"], build), _build(loaded.components["pose"], build))
        obs.results["baseline"] = _timed(*base, frame)
        if learned is not None:
            if learned.detector is None:
                learned.detector = _build(learned.detector_spec, build)
            if not learned.warm:
                t0 = time.perf_counter()
                learned.detector.detect(frame)  # the runtime is made on the first frame: not timed
                learned.warm, learned.warm_s = True, time.perf_counter() - t0
            obs.results["learned"] = _timed(learned.detector, _build(learned.pose_spec, build), frame)
    finally:
        backend.close()
    return obs


# ----------------------------------------------------------------------- scoring


def match(truth: list[np.ndarray], found: list[np.ndarray], radius: float = MATCH_M) -> dict[int, int]:
    """True index -> candidate index, one to one, nearest pairs first, pairs within `radius` only."""
    pairs = sorted((float(np.linalg.norm(f - t)), i, j) for i, t in enumerate(truth) for j, f in enumerate(found))
    out: dict[int, int] = {}
    used: set[int] = set()
    for d, i, j in pairs:
        if d <= radius and i not in out and j not in used:
            out[i] = j
            used.add(j)
    return out


def psi_error_deg(psi_rad: float, T_base_object: np.ndarray) -> float:
    """|ψ − the bolt's axis angle| on the table, modulo 180° (ψ is an axis, not a direction)."""
    axis = T_base_object[:3, 2]
    d = (math.degrees(psi_rad - math.atan2(axis[1], axis[0])) + 90) % 180 - 90
    return abs(d)


def score(obs: Observation, pipeline: str) -> dict:
    """One scene's rows for one pipeline: per bolt in view, detected / correct / errors; and the
    candidates paired with no bolt."""
    candidates, seconds = obs.results[pipeline]
    pairs = match([o.grasp_point for o in obs.truth], [c.position_base for c in candidates])
    rows = []
    for i, o in enumerate(obs.truth):
        if obs.visible_px[i] < MIN_VISIBLE_PX:
            continue
        row: dict[str, Any] = {"upright": o.upright, "detected": i in pairs}
        if i in pairs:
            c = candidates[pairs[i]]
            row["correct"] = c.category == o.category
            row["error_mm"] = 1000 * float(np.linalg.norm(c.position_base - o.grasp_point))
            if not o.upright:
                row["psi_deg"] = psi_error_deg(c.psi_rad, o.T_base_object)
        rows.append(row)
    return {"bolts": rows, "false": len(candidates) - len(pairs), "seconds": seconds}


@dataclass
class Summary:
    bolts: int
    detection_rate: float
    category_accuracy: float
    error_mm: tuple[float, float]  # median, p95
    psi_deg: tuple[float, float]
    false_per_scene: float
    ms_per_frame: float


def _pct(values: list[float]) -> tuple[float, float]:
    if not values:
        return (math.nan, math.nan)
    return (float(np.median(values)), float(np.percentile(values, 95)))


def summarise(scenes: list[dict]) -> Summary:
    bolts = [b for s in scenes for b in s["bolts"]]
    hit = [b for b in bolts if b["detected"]]
    return Summary(
        len(bolts),
        len(hit) / len(bolts) if bolts else math.nan,
        sum(b["correct"] for b in hit) / len(hit) if hit else math.nan,
        _pct([b["error_mm"] for b in hit]),
        _pct([b["psi_deg"] for b in hit if "psi_deg" in b]),
        float(np.mean([s["false"] for s in scenes])) if scenes else math.nan,
        1000 * float(np.mean([s["seconds"] for s in scenes])) if scenes else math.nan,
    )


# ----------------------------------------------------------------------- the report


def _cell(v: float, fmt: str) -> str:
    return "n/a" if math.isnan(v) else format(v, fmt)


TABLE_ROWS: tuple[tuple[str, Callable[[Summary], str]], ...] = (
    ("bolts in view", lambda s: str(s.bolts)),
    ("detection rate %", lambda s: _cell(100 * s.detection_rate, ".1f")),
    ("category accuracy %", lambda s: _cell(100 * s.category_accuracy, ".1f")),
    ("grasp point error median mm", lambda s: _cell(s.error_mm[0], ".2f")),
    ("grasp point error p95 mm", lambda s: _cell(s.error_mm[1], ".2f")),
    ("psi error (lying) median deg", lambda s: _cell(s.psi_deg[0], ".2f")),
    ("psi error (lying) p95 deg", lambda s: _cell(s.psi_deg[1], ".2f")),
    ("false candidates / scene", lambda s: _cell(s.false_per_scene, ".2f")),
    ("wall time / frame ms", lambda s: _cell(s.ms_per_frame, ".0f")),
)


def table(summaries: dict[tuple[str, str], Summary]) -> list[str]:
    """One row per measure, a column per (scene kind, pipeline)."""
    cols = list(summaries)
    lines = [f"{'':30}" + "".join(f"{kind:>14}" for kind, _ in cols), f"{'':30}" + "".join(f"{p:>14}" for _, p in cols)]
    for label, cell in TABLE_ROWS:
        lines.append(f"{label:30}" + "".join(f"{cell(summaries[c]):>14}" for c in cols))
    return lines


def goal_lines(summaries: dict[tuple[str, str], Summary]) -> list[str]:
    """The issue's goals, PASS or FAIL (n/a without the learned pipeline)."""
    base, learned = summaries.get(("challenging", "baseline")), summaries.get(("challenging", "learned"))
    controlled = summaries.get(("controlled", "learned"))
    if base is None or learned is None or controlled is None:
        return [f"{g}: n/a (no learned detector)" for g in GOALS]
    ahead = learned.detection_rate > base.detection_rate
    median = controlled.error_mm[0]  # NaN (no bolt matched) fails
    error = "no bolt matched" if math.isnan(median) else f"{median:.2f} mm"
    return [
        f"{GOALS[0]}: {'PASS' if ahead else 'FAIL'} "
        f"({_cell(100 * learned.detection_rate, '.1f')}% vs {_cell(100 * base.detection_rate, '.1f')}%)",
        f"{GOALS[1]}: {'PASS' if median <= 1.5 else 'FAIL'} ({error})",
    ]


def print_report(
    summaries: dict[tuple[str, str], Summary], scenes: int, seed: int, seconds: float, learned: Learned | None = None
) -> None:
    names = "baseline = depth_segmentation + depth, learned = boltlite + box_depth"
    print(f"\nperception against the oracle: {scenes} scenes of each kind, seed {seed} ({names})")
    for line in table(summaries):
        print(line)
    print(
        f"matching: one to one, nearest first, candidate grasp point within {1000 * MATCH_M:.0f} mm of the true one; "
        f"bolts in view: >= {MIN_VISIBLE_PX} px in the oracle's mask"
    )
    for line in goal_lines(summaries):
        print(line)
    warm = f" (of which {learned.warm_s:.1f} s the learned detector's untimed first frame)" if learned else ""
    print(f"{seconds:.0f} s in all{warm}, {seconds / max(1, scenes * len(KINDS)):.1f} s a scene")


# ----------------------------------------------------------------------- main


def learned_pipeline(registry: Any, weights: Path | None) -> Learned | None:
    """The learned pipeline's components resolved through a mission (None: no weights to run)."""
    from pickfsm.detection.weights import shipped_weights

    if weights is None and not shipped_weights().is_file():
        print(f"no shipped detector weights ({shipped_weights()}) and no --weights: scoring the baseline only")
        return None
    components = {"detector": dict(LEARNED["detector"]), "pose": dict(LEARNED["pose"])}
    if weights is not None:
        components["detector"]["weights"] = str(weights.resolve())
    data = mission_data(controlled_scene(np.random.default_rng(0)), components)
    loaded = mission_from_data(data, registry, path=ROOT / "benchmarks" / "scene.yaml")
    return Learned(loaded.components["detector"], loaded.components["pose"])


def run(registry: Any, scenes: int, seed: int, learned: Learned | None) -> dict[tuple[str, str], Summary]:
    rows: dict[tuple[str, str], list[dict]] = {}
    t0 = time.perf_counter()
    for k, kind in enumerate(KINDS):
        rng = np.random.default_rng([seed, k])
        for i in range(scenes):
            # The simulator's seed: scene i of each kind, apart from the other kind's.
            obs = observe(registry, SCENES[kind](rng), 100_000 * k + i, learned)
            for pipeline in obs.results:
                rows.setdefault((kind, pipeline), []).append(score(obs, pipeline))
            if (i + 1) % 10 == 0:
                print(f"  {kind} {i + 1}/{scenes}, {time.perf_counter() - t0:.0f} s", flush=True)
    return {key: summarise(v) for key, v in rows.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--scenes", type=int, default=100, help="scenes of each kind")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--weights", type=Path, default=None, help="detector weights (default: the shipped ones)")
    args = ap.parse_args()
    if args.scenes < 1:
        ap.error("--scenes must be at least 1")
    if args.weights is not None and not args.weights.is_file():
        ap.error(f"--weights {args.weights}: no such file")
    registry = load_registry()
    learned = learned_pipeline(registry, args.weights)
    t0 = time.perf_counter()
    summaries = run(registry, args.scenes, args.seed, learned)
    print_report(summaries, args.scenes, args.seed, time.perf_counter() - t0, learned)


if __name__ == "__main__":
    main()
