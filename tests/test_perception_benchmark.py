"""The perception benchmark (benchmarks/perception.py): its scenes, its matching rule, its goals,
and one simulated scene through both pipelines."""

from __future__ import annotations

import importlib.util
import itertools
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pickfsm.config import mission_from_data
from pickfsm.registry import Registry

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "perception.py"


def _load() -> Any:
    spec = importlib.util.spec_from_file_location("perception_benchmark", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["perception_benchmark"] = module  # its dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


P = _load()


def _nearest_gaps(bolts: list[dict]) -> list[float]:
    prints = [P.bolt_footprint(b) for b in bolts]
    return [min(P.clearance(a, b) for b in prints if b is not a) for a in prints]


# ----------------------------------------------------------------------- geometry and scenes (pure)


def test_segment_distance() -> None:
    a = [np.array(p, float) for p in ((0, 0), (1, 0), (0.5, -1), (0.5, 1), (0, 2), (1, 2), (3, 0))]
    assert P.segment_distance(a[0], a[1], a[2], a[3]) == 0.0  # crossing
    assert P.segment_distance(a[0], a[1], a[4], a[5]) == pytest.approx(2.0)  # parallel
    assert P.segment_distance(a[6], a[6], a[0], a[1]) == pytest.approx(2.0)  # a point
    disc = [(a[6], a[6], 0.5)]
    assert P.clearance(disc, [(a[0], a[1], 0.5)]) == pytest.approx(1.0)


def test_controlled_scenes_hold_a_few_bolts_apart_on_a_clean_table() -> None:
    rng = np.random.default_rng(1)
    scenes = [P.controlled_scene(rng) for _ in range(60)]
    assert {len(s["bolts"]) for s in scenes} == {1, 2, 3, 4}
    assert not any(s["parts"] for s in scenes)
    for s in scenes:
        assert all(P.in_region(P.bolt_footprint(b)) for b in s["bolts"])
        if len(s["bolts"]) > 1:
            assert min(_nearest_gaps(s["bolts"])) >= P.APART_M
    assert P.controlled_scene(np.random.default_rng(5)) == P.controlled_scene(np.random.default_rng(5))


def test_challenging_scenes_cluster_bolts_and_add_parts() -> None:
    rng = np.random.default_rng(2)
    scenes = [P.challenging_scene(rng) for _ in range(40)]
    bolts = [b for s in scenes for b in s["bolts"]]
    assert {len(s["bolts"]) for s in scenes} <= {3, 4, 5, 6}
    assert 0.25 < np.mean([b["upright"] for b in bolts]) < 0.55  # upright and lying mixed
    for s in scenes:
        # Every bolt touches a neighbour: 0.5-4 mm between the footprints.
        for gap in _nearest_gaps(s["bolts"]):
            assert P.CLUSTER_GAP_M[0] - 1e-6 <= gap <= P.CLUSTER_GAP_M[1] + 1e-6
        assert 1 <= len(s["parts"]) <= 3
        for part in s["parts"]:
            fp = P.part_footprint(part)
            assert P.in_region(fp) and part["category"] == P.PART_CATEGORY
            assert min(P.clearance(fp, P.bolt_footprint(b)) for b in s["bolts"]) >= P.PART_GAP_M[0]
    assert {p["shape"] for s in scenes for p in s["parts"]} == {"cuboid", "cylinder", "soft"}


def test_the_scenes_are_valid_missions_for_both_pipelines(registry: Registry) -> None:
    rng = np.random.default_rng(3)
    learned = {"detector": {"name": "boltlite", "weights": "w.pt"}, "pose": {"name": "box_depth"}}
    for scene in itertools.chain(
        (P.controlled_scene(rng) for _ in range(5)), (P.challenging_scene(rng) for _ in range(5))
    ):
        for components in (None, learned):
            loaded = mission_from_data(P.mission_data(scene, components), registry, path=SCRIPT)
            assert len(loaded.scenario.bolts) == len(scene["bolts"])
            assert len(loaded.scenario.parts) == len(scene["parts"])


# ----------------------------------------------------------------------- scoring (pure)


def test_matching_is_one_to_one_nearest_first_within_10_mm() -> None:
    truth = [np.array([0.0, 0.0, 0.0]), np.array([0.008, 0.0, 0.0])]
    found = [np.array([0.006, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])]
    # The candidate is nearer the second bolt: it goes there; the first bolt gets none.
    assert P.match(truth, found) == {1: 0}
    assert P.match(truth, [np.array([0.0, 0.0105, 0.0])]) == {}
    assert P.match(truth, [np.array([0.0, 0.0, 0.0]), np.array([0.008, 0.001, 0.0])]) == {0: 0, 1: 1}


def test_psi_error_is_modulo_180_degrees() -> None:
    T = np.eye(4)
    T[:3, 2] = [math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0]
    assert P.psi_error_deg(math.radians(30), T) == pytest.approx(0.0)
    assert P.psi_error_deg(math.radians(-150), T) == pytest.approx(0.0, abs=1e-9)
    assert P.psi_error_deg(math.radians(-60), T) == pytest.approx(90.0)
    assert P.psi_error_deg(math.radians(25), T) == pytest.approx(5.0)


def _scene(detected: list[bool], error_mm: float, false: int) -> dict:
    rows = [
        {"upright": False, "detected": d} | ({"correct": True, "error_mm": error_mm, "psi_deg": 1.0} if d else {})
        for d in detected
    ]
    return {"bolts": rows, "false": false, "seconds": 0.05}


def test_summaries_and_the_goal_lines() -> None:
    s = P.summarise([_scene([True, False], 1.2, 1), _scene([True, True], 1.4, 0)])
    assert s.bolts == 4 and s.detection_rate == 0.75 and s.category_accuracy == 1.0
    assert s.error_mm[0] == pytest.approx(1.4) and s.false_per_scene == 0.5 and s.ms_per_frame == pytest.approx(50)
    good = {
        ("controlled", "baseline"): P.summarise([_scene([True], 2.0, 0)]),
        ("controlled", "learned"): P.summarise([_scene([True], 1.2, 0)]),
        ("challenging", "baseline"): P.summarise([_scene([True, False], 2.0, 0)]),
        ("challenging", "learned"): P.summarise([_scene([True, True], 2.0, 0)]),
    }
    assert [line.split(": ")[1][:4] for line in P.goal_lines(good)] == ["PASS", "PASS"]
    bad = good | {("controlled", "learned"): P.summarise([_scene([False], 0.0, 3)])}
    bad[("challenging", "learned")] = P.summarise([_scene([True, False], 2.0, 0)])  # a tie is not ahead
    assert P.goal_lines(bad) == [
        f"{P.GOALS[0]}: FAIL (50.0% vs 50.0%)",
        f"{P.GOALS[1]}: FAIL (no bolt matched)",
    ]
    baseline_only = {k: v for k, v in good.items() if k[1] == "baseline"}
    assert all(line.endswith("n/a (no learned detector)") for line in P.goal_lines(baseline_only))
    lines = P.table(good)
    assert lines[0].split() == ["controlled", "controlled", "challenging", "challenging"]
    assert lines[1].split() == ["baseline", "learned"] * 2 and len(lines) == 2 + len(P.TABLE_ROWS)


def test_without_weights_the_baseline_alone_is_scored(
    registry: Registry, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import pickfsm.detection.weights as weights

    monkeypatch.setattr(weights, "shipped_weights", lambda: tmp_path / "none.pt")
    assert P.learned_pipeline(registry, None) is None
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "scoring the baseline only" in out
    learned = P.learned_pipeline(registry, tmp_path / "mine.pt")  # resolved, not loaded: no torch here
    assert learned is not None and learned.detector_spec.params.weights == str((tmp_path / "mine.pt").resolve())
    assert learned.pose_spec.info.name == "box_depth"


# ----------------------------------------------------------------------- one simulated scene


def test_one_challenging_scene_through_both_pipelines(registry: Registry) -> None:
    """The baseline and a learned pipeline (its detector stood in for by the depth one: no weights
    needed) on the same frame; every bolt of the scene is in view from the survey pose."""
    from pickfsm.perception.depth_segmentation import DepthSegmentationDetector, DepthSegmentationParams

    scene = P.challenging_scene(np.random.default_rng(4))
    learned = P.learned_pipeline(registry, SCRIPT)  # any existing file: the detector is replaced below
    learned.detector, learned.warm = DepthSegmentationDetector(DepthSegmentationParams()), True
    obs = P.observe(registry, scene, 0, learned)
    assert [o.category for o in obs.truth] == [b["category"] for b in scene["bolts"]]
    assert all(px >= P.MIN_VISIBLE_PX for px in obs.visible_px)
    for pipeline in P.PIPELINES:
        row = P.score(obs, pipeline)
        assert len(row["bolts"]) == len(scene["bolts"]) and row["seconds"] > 0 and row["false"] >= 0
        for b in row["bolts"]:
            assert not b["detected"] or b["error_mm"] <= 10.0
        assert any(b["detected"] for b in row["bolts"])
