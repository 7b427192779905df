"""The pybullet cell end to end (slow: each test runs the simulator; they still run in CI)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from pickfsm.config import ConfigError, load_mission, mission_from_data
from pickfsm.mission import MissionRun, preflight

from conftest import ROOT

CELL = ROOT / "configs" / "pybullet_cell.yaml"
SORTING = yaml.safe_load((ROOT / "examples" / "bolt_sorting.yaml").read_text())

pytestmark = pytest.mark.slow


def sorting(**changes):  # type: ignore[no-untyped-def]
    data = copy.deepcopy(SORTING)
    data["cell"] = str(CELL)
    for key, value in changes.items():
        data[key] = value
    return data


def run(data, registry, seed=0):  # type: ignore[no-untyped-def]
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "mission.yaml")
    mission = MissionRun(loaded, seed=seed)
    return mission, mission.run()


def test_a_short_sorting_mission_puts_each_bolt_in_its_bin(registry):
    scenario = {
        "bolts": [
            {"category": "M8x40", "position_m": [0.46, 0.06], "yaw_rad": 0.4},
            {"category": "M10x50", "position_m": [0.56, -0.07], "upright": True},
        ]
    }
    mission, summary = run(sorting(scenario=scenario), registry)
    assert summary["final_state"] == "Done"
    assert summary["placed"] == 2 and summary["correct_bin"] == 2
    assert summary["failures_detected"] == {"phase1": 0, "phase2": 0, "phase3": 0}
    assert [p["bin"] for p in summary["per_object"]] and all(p["attempts"] == 1 for p in summary["per_object"])


def test_each_injected_failure_is_caught_by_its_phase_and_recovered(registry):
    loaded = load_mission(ROOT / "examples" / "failure_recovery.yaml", registry)
    mission = MissionRun(loaded, seed=0)
    summary = mission.run()
    assert summary["final_state"] == "Done"
    assert summary["placed"] == summary["objects"] == summary["correct_bin"] == 3
    caught = {(f["phase"], f["event"]) for f in summary["failures"]}
    assert (1, "moved") in caught  # the pushed M8 bolt
    assert (2, "grasp_failed") in caught  # the M10 squeezed out: no contact
    assert (3, "contact_lost") in caught  # the heavy cuboid slipping at 4 N
    squeeze = next(f for f in summary["failures"] if f["phase"] == 2)
    assert "without contact" in squeeze["reason"]
    slip = next(f for f in summary["failures"] if f["phase"] == 3)
    assert "with 4.0 N commanded" in slip["reason"]
    assert summary["recoveries"] == len(summary["failures"])


def test_a_spent_retry_budget_aborts_with_the_arm_stopped(registry):
    scenario = {
        "bolts": [{"category": "M10x50", "position_m": [0.50, 0.0], "yaw_rad": 0.2}],
        "failures": [{"kind": "squeeze_out", "attempt": n} for n in (1, 2, 3)],
    }
    mission, summary = run(
        sorting(scenario=scenario, retries={"relocate": 3, "grasp": 1, "pick": 3, "reset": 3}), registry
    )
    assert summary["final_state"] == "Aborted"
    assert "retry budget 'grasp' spent" in summary["abort_reason"]
    assert summary["failures_detected"]["phase2"] == 2
    arm = mission.backend.arm
    assert not arm.is_moving()


def test_bad_cells_are_refused_before_the_mission_starts(registry, tmp_path):
    cell = yaml.safe_load(CELL.read_text())
    bad_urdf = copy.deepcopy(cell)
    bad_urdf["robot"]["urdf"] = "missing/arm.urdf"
    with pytest.raises(ConfigError, match=r"cell\.robot\.urdf: no such file"):
        mission_from_data(sorting(cell=bad_urdf), registry, path=tmp_path / "m.yaml")
    bad_category = sorting()
    bad_category["scenario"]["bolts"][0]["category"] = "M7x35"
    with pytest.raises(ConfigError, match=r"scenario\.bolts\[0\]\.category: .*unknown bolt category 'M7x35'"):
        mission_from_data(bad_category, registry, path=tmp_path / "m.yaml")
    far_bin = sorting()
    far_bin["bins"]["m12"]["position_m"] = [1.4, 0.0, 0.0]
    loaded = mission_from_data(far_bin, registry, path=tmp_path / "m.yaml")
    with pytest.raises(ConfigError, match=r"bins\.m12: unreachable"):
        MissionRun(loaded)
    blind = copy.deepcopy(cell)
    blind["camera"]["T_flange_cam"] = [[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0.02], [0, 0, 0, 1]]
    loaded = mission_from_data(sorting(cell=blind), registry, path=ROOT / "configs" / "m.yaml")
    # Found on the planner's robot model, before the simulator starts (and by `validate`).
    assert any("does not see the table" in p for p in preflight(loaded))
    with pytest.raises(ConfigError, match="does not see the table"):
        MissionRun(loaded)


def test_the_camera_reports_real_sensor_data_only(registry):
    loaded = mission_from_data(sorting(), registry, path=ROOT / "tests" / "mission.yaml")
    mission = MissionRun(loaded)
    try:
        frame = mission.backend.camera.capture()
        assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth.dtype == np.float32 and np.isnan(frame.depth).any()  # metal and edges leave holes
        valid = frame.depth[np.isfinite(frame.depth)]
        assert 0.09 <= valid.min() and valid.max() < 1.0  # D435 range gate at 0.1 m (plus noise)
        # The pose a real robot would report: kinematics times the configured mount.
        T_flange_cam = np.array(loaded.config.cell.camera.T_flange_cam)
        world = mission.backend.world
        assert np.allclose(frame.T_base_cam, world.link_pose(world.flange_link) @ T_flange_cam)
        batch = mission.backend.proprio.read()
        mission.backend.step(0.05)
        batch = mission.backend.proprio.read()
        assert len(batch) == 50  # 1 kHz
        assert np.all(np.diff(batch.stamp) > 0)
    finally:
        mission.backend.close()


def test_a_pop_out_is_caught_in_phase_2_and_a_drop_in_phase_3(registry):
    scenario = {
        "bolts": [
            {"category": "M8x40", "position_m": [0.45, 0.09], "yaw_rad": 0.3},
            {"category": "M10x50", "position_m": [0.58, -0.08], "yaw_rad": -0.5},
        ],
        "failures": [
            {"kind": "pop_out", "category": "M10x50", "attempt": 1, "after_s": 0.2},
            {"kind": "drop", "category": "M8x40", "attempt": 1, "after_s": 0.8},
        ],
    }
    bins = {
        "m8": {"position_m": [0.40, 0.45, 0.0], "categories": ["M8x40"]},
        "m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50"]},
    }
    mission, summary = run(sorting(scenario=scenario, bins=bins), registry)
    assert summary["final_state"] == "Done" and summary["correct_bin"] == 2
    by_phase = {f["phase"]: f for f in summary["failures"]}
    assert by_phase[2]["state"] == "Verify"  # popped out while the grasp was being verified
    assert by_phase[3]["state"] == "HoldMonitor"  # dropped on the way to the bin


def test_clutter_needs_no_bin_and_is_not_an_object_to_place(registry):
    scenario = {
        "bolts": [{"category": "M8x40", "position_m": [0.46, 0.06]}],
        "clutter": [{"shape": "cylinder", "size_m": [0.016, 0.016, 0.007], "position_m": [0.52, 0.0]}],
        "parts": [{"shape": "cuboid", "category": "M8x40", "position_m": [0.56, -0.08]}],
    }
    loaded = mission_from_data(sorting(scenario=scenario), registry, path=ROOT / "tests" / "mission.yaml")
    mission = MissionRun(loaded)
    try:
        assert mission.backend.object_count() == 2  # the bolt and the part, not the clutter
        assert [o.kind for o in mission.backend.oracle().objects()] == ["bolt", "cuboid"]
    finally:
        mission.backend.close()
    unsorted = {**scenario, "parts": [{"shape": "cuboid", "category": "nuts", "position_m": [0.56, -0.08]}]}
    with pytest.raises(ConfigError, match=r"scenario.parts\[0\].category: 'nuts' has no bin"):
        mission_from_data(sorting(scenario=unsorted), registry, path=ROOT / "tests" / "mission.yaml")


CLUTTERED = ROOT / "examples" / "bolt_sorting_cluttered.yaml"


def test_in_the_cluttered_example_depth_alone_mistakes_the_touching_bolts(registry):
    """What makes the cluttered example need the learned detector: the three bolts that touch a
    part are, to depth alone, regions too long for their category (no candidate, or a wrong one)."""
    from pickfsm.build import BuildContext, bins_from_config

    data = yaml.safe_load(CLUTTERED.read_text())
    data["cell"] = str(CELL)
    data["components"] = {"detector": {"name": "depth_segmentation"}, "pose": {"name": "depth"}}
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "mission.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), 0)
    backend = loaded.backend.info.factory(loaded.backend.params, build)
    try:
        frame = backend.camera.capture()
        bolts = [o for o in backend.oracle().objects() if o.kind == "bolt"]
        spec = loaded.components
        detector, pose = (spec[k].info.factory(spec[k].params, build) for k in ("detector", "pose"))
        candidates = pose.estimate(frame, detector.detect(frame))
    finally:
        backend.close()

    def found(o):  # a candidate of the bolt's category within 5 mm of its grasp point
        near = [c for c in candidates if np.linalg.norm(c.position_base - o.grasp_point) < 0.005]
        return any(c.category == o.category for c in near)

    missed = sorted(o.category for o in bolts if not found(o))
    assert missed == ["M12x60", "M6x30", "M8x40"], missed


def test_the_cluttered_example_is_sorted_with_the_learned_detector(registry):
    mission = MissionRun(load_mission(CLUTTERED, registry), seed=0)
    summary = mission.run()
    assert summary["final_state"] == "Done"
    assert summary["placed"] == summary["correct_bin"] == summary["objects"] == 5
