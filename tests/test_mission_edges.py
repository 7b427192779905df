"""Every edge of the pick-and-place chart, driven through the fake backend."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickfsm.engine import Machine
from pickfsm.states import FAILURE_PHASE

from conftest import CUBOID, M6, M8, fake_mission

NOMINAL_EDGES = [
    ("Reset", "arrived", "Survey"),
    ("Survey", "surveyed", "Select"),
    ("Select", "selected", "Approach"),
    ("ToPreGrasp", "arrived", "Descend"),
    ("Descend", "arrived", "AtGrasp"),
    ("Approach", "done.Approach", "Grasp"),
    ("Close", "contact", "Verify"),
    ("Verify", "verified", "Grasped"),
    ("Grasp", "done.Grasp", "Transport"),
    ("Lift", "arrived", "ToBin"),
    ("ToBin", "arrived", "AtBin"),
    ("Transport", "done.Transport", "Place"),
    ("Lower", "arrived", "Release"),
    ("Release", "released", "Released"),
    ("Place", "done.Place", "Reset"),
]


def test_nominal_pick_and_place_takes_every_nominal_edge(run_mission):
    out = run_mission(fake_mission([M6, M8]))
    assert out.summary["final_state"] == "Done"
    assert out.summary["placed"] == 2
    assert out.oracle.correct_bin() == 2
    edges = out.edges()
    for edge in NOMINAL_EDGES:
        assert edge in edges, edge
    assert edges[-1] == ("Select", "none_left", "Done")
    assert out.summary["failures_detected"] == {"phase1": 0, "phase2": 0, "phase3": 0}
    # The two placements record their own cycle times.
    assert [p["category"] for p in out.summary["per_object"]] == ["M8", "M6"] or sorted(
        p["category"] for p in out.summary["per_object"]
    ) == ["M6", "M8"]
    assert all(p["cycle_time_s"] > 0 for p in out.summary["per_object"])


def test_phase1_target_moved_relocates_and_approaches_again(run_mission):
    out = run_mission(fake_mission([M6], [{"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [0.03, 0.0]}]))
    edges = out.edges()
    assert ("TargetWatch", "moved", "Relocate") in edges
    assert ("Retreat", "arrived", "Redetect") in edges
    assert ("Redetect", "found", "Approach") in edges
    assert out.summary["failures_detected"]["phase1"] == 1
    assert out.summary["recoveries"] == 1
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1
    # Detected as moved before the hand got to it: the grasp never started on the old spot.
    moved = out.first("moved")
    assert moved.t < out.first("contact").t
    assert "mm from where it was detected" in moved.reason


def test_phase1_target_lost_resets_and_surveys_again(run_mission):
    out = run_mission(
        fake_mission([M6], [{"kind": "displace", "attempt": 1, "after_s": 1.6, "offset_m": [0.0, -0.12]}])
    )
    edges = out.edges()
    assert ("TargetWatch", "lost", "Reset") in edges
    i = edges.index(("TargetWatch", "lost", "Reset"))
    assert edges[i + 1] == ("Reset", "arrived", "Survey")
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1
    assert out.run.machine.context["retries"]["reset"] == 0  # refilled by the placement


def test_relocation_that_finds_nothing_nearby_resets(run_mission):
    out = run_mission(
        fake_mission(
            [M6],
            [{"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [-0.10, 0.0]}],
            monitors={"relocate_radius_m": 0.05},
        )
    )
    edges = out.edges()
    assert ("TargetWatch", "moved", "Relocate") in edges
    assert ("Redetect", "not_found", "Reset") in edges
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_phase2_full_closure_without_contact(run_mission):
    out = run_mission(fake_mission([M6], [{"kind": "squeeze_out", "attempt": 1}]))
    rec = next(r for r in out.trace if r.event == "grasp_failed")
    assert (rec.source, rec.target) == ("Close", "Relocate")
    assert "without contact" in rec.reason
    assert out.summary["failures_detected"]["phase2"] == 1
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_phase2_fused_cue_catches_a_slow_slide_out(run_mission):
    out = run_mission(
        fake_mission([M6], [{"kind": "pop_out", "attempt": 1, "after_s": 0.1, "over_s": 0.2, "offset_m": [0.06, 0.0]}])
    )
    rec = next(r for r in out.trace if r.event == "grasp_failed")
    assert (rec.source, rec.target) == ("Verify", "Relocate")
    assert "μ*" in rec.reason and "> μ0" in rec.reason
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_phase2_contact_loss_while_grasping(run_mission):
    out = run_mission(fake_mission([M6], [{"kind": "pop_out", "attempt": 1, "after_s": 0.1}]))
    rec = next(r for r in out.trace if r.event == "grasp_failed")
    assert rec.source == "Verify" and "contact lost while grasping" in rec.reason
    assert out.summary["final_state"] == "Done"


def test_phase3_slip_raises_the_grasp_force_and_retries(run_mission):
    forces = []
    out = run_mission(fake_mission([CUBOID]), listeners=[])
    # Commanded 4 N first (slips: the cuboid needs 6 N), then 4 + 4 = 8 N (seed 000 §4.3.3).
    edges = out.edges()
    assert ("HoldMonitor", "contact_lost", "Relocate") in edges
    rec = out.first("contact_lost")
    assert "with 4.0 N commanded" in rec.reason
    forces.append(out.world.gripper.f_cmd)
    assert forces == [8.0]
    assert out.summary["failures_detected"]["phase3"] == 1
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1
    # After the placement the next object starts from the initial force again.
    assert out.run.machine.context["grasp_force_n"] == 4.0


def test_phase3_drop_during_transport(run_mission):
    out = run_mission(fake_mission([M8], [{"kind": "drop", "attempt": 1, "after_s": 0.6}]))
    rec = out.first("contact_lost")
    assert rec.source == "HoldMonitor" and rec.target == "Relocate"
    # It was detected while moving (in Transport), and the part was then placed after all.
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_spent_retry_budget_aborts_with_the_arm_stopped(run_mission):
    failures = [{"kind": "squeeze_out", "attempt": n} for n in range(1, 6)]
    out = run_mission(fake_mission([M6], failures, retries={"grasp": 2}))
    assert out.summary["final_state"] == "Aborted"
    assert "retry budget 'grasp' spent (2 retries)" in out.summary["abort_reason"]
    assert [r.event for r in out.trace].count("grasp_failed") == 3
    assert out.trace[-1].target == "Aborted"
    assert not out.world.is_moving()


def test_arm_fault_aborts(run_mission):
    out = run_mission(fake_mission([M6], [{"kind": "arm_fault", "at_s": 1.0, "message": "joint 2 over-current"}]))
    assert out.summary["final_state"] == "Aborted"
    last = out.trace[-1]
    assert (last.event, last.target) == ("arm_fault", "Aborted")
    assert last.reason == "joint 2 over-current"


def test_a_backend_that_raises_gives_a_safe_stop_naming_the_state(run_mission):
    out = run_mission(
        fake_mission([M6], [{"kind": "device_error", "at_s": 2.0, "device": "camera", "message": "USB reset"}])
    )
    assert out.summary["final_state"] == "Aborted"
    last = out.trace[-1]
    assert last.event == "fault"
    assert last.reason.startswith("RuntimeError in ") and last.reason.endswith(".on_tick: camera: USB reset")
    assert out.summary["faults"] == [last.reason]
    assert not out.world.is_moving()


def test_watchdog_aborts_a_mission_that_runs_too_long(run_mission):
    out = run_mission(fake_mission([M6, M8], limits={"max_sim_time_s": 5.0, "tick_s": 0.01}))
    assert out.summary["final_state"] == "Aborted"
    assert out.trace[-1].event == "watchdog"
    assert out.summary["sim_time_s"] == pytest.approx(5.0, abs=0.02)


def test_motion_timeout_aborts(run_mission):
    out = run_mission(fake_mission([M6], monitors={"motion_timeout_s": 0.3}))
    assert out.summary["final_state"] == "Aborted"
    assert out.trace[-1].event == "motion_timeout"


def test_unreachable_target_is_not_selected(run_mission):
    far = {**M6, "position_m": [0.55, 0.0]}
    planner = {"name": "gantry", "workspace_max": [0.5, 0.6, 0.6]}
    near_bins = {"small_bolts": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]}}
    out = run_mission(fake_mission([far], components={"planner": planner}, bins=near_bins))
    # In view but out of this gantry's workspace (x <= 0.5): infeasible, so nothing is attempted.
    assert out.summary["final_state"] == "Done" and out.summary["placed"] == 0
    assert "outside the workspace" in out.trace[-1].reason


def test_camera_without_frames_times_the_survey_out(run_mission):
    out = run_mission(fake_mission([M6], [{"kind": "camera_dropout", "start_s": 0.0, "duration_s": 4.0}]))
    edges = out.edges()
    assert ("Survey", "timeout", "Reset") in edges
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_camera_that_never_comes_back_aborts_when_resets_are_spent(run_mission):
    out = run_mission(
        fake_mission([M6], [{"kind": "camera_dropout", "start_s": 0.0, "duration_s": 1000.0}], retries={"reset": 2})
    )
    assert out.summary["final_state"] == "Aborted"
    assert "retry budget 'reset' spent" in out.summary["abort_reason"]


def test_nan_pressures_never_produce_a_decision(run_mission):
    seen = []

    def spy(rec):  # type: ignore[no-untyped-def]
        seen.append(rec)

    # NaN from just before the fingers close until after contact would be made.
    out = run_mission(fake_mission([M6], [{"kind": "proprio_nan", "start_s": 2.5, "duration_s": 1.5}]), listeners=[spy])
    contact = out.first("contact")
    assert contact.t >= 4.0  # not decided while the samples were NaN
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1
    assert seen and seen == out.trace


def test_nan_pressures_at_release_time_out_to_a_safe_stop(run_mission):
    first = run_mission(fake_mission([M6]))
    t_release = next(r.t for r in first.trace if r.source == "Lower")
    out = run_mission(fake_mission([M6], [{"kind": "proprio_nan", "start_s": t_release - 0.05, "duration_s": 10.0}]))
    assert out.summary["final_state"] == "Aborted"
    assert out.trace[-1].event == "release_failed"


def test_soft_object_contact(run_mission):
    soft = {**M6, "soft": True, "stiffness_n_per_m": 300.0}
    out = run_mission(fake_mission([soft]))
    assert out.summary["final_state"] == "Done" and out.oracle.correct_bin() == 1


def test_failure_counts_follow_the_phase_of_each_event(run_mission):
    out = run_mission(
        fake_mission(
            [M6],
            [
                {"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [0.03, 0.0]},
                {"kind": "squeeze_out", "attempt": 1},
            ],
        )
    )
    counted = {"phase1": 0, "phase2": 0, "phase3": 0}
    for r in out.trace:
        if r.event in FAILURE_PHASE:
            counted[f"phase{FAILURE_PHASE[r.event]}"] += 1
    assert counted == out.summary["failures_detected"] == {"phase1": 1, "phase2": 1, "phase3": 0}


def test_same_seed_same_trace(run_mission):
    data = fake_mission([M6, M8], [{"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [0.03, 0.0]}])
    a = [json.dumps(r.to_json()) for r in run_mission(data, seed=7).trace]
    b = [json.dumps(r.to_json()) for r in run_mission(data, seed=7).trace]
    assert a == b


def test_mission_snapshot_restores_into_a_fresh_machine(registry, run_mission):
    from pickfsm.config import mission_from_data
    from pickfsm.mission import MissionRun

    from conftest import ROOT

    loaded = mission_from_data(fake_mission([M6]), registry, path=ROOT / "tests" / "m.yaml")
    mission = MissionRun(loaded, seed=0)
    m = mission.machine
    m.start()
    while not m.is_active("Verify"):
        mission.backend.step(0.01)
        m.tick()
    snap = m.snapshot_json()
    data = json.loads(snap)
    assert "Verify" in data["active"] and "frame" not in data["context"]
    restored = Machine.restore(mission.chart, snap, clock=mission.backend.clock, reenter=False)
    assert restored.configuration == m.configuration
    target = restored.context["target"]
    assert target is not None and np.allclose(target.position_base, m.context["target"].position_base)
    assert restored.context["grasp_force_n"] == m.context["grasp_force_n"]


def test_a_bin_out_of_reach_is_refused_before_the_mission_starts(registry):
    from pickfsm.config import ConfigError, mission_from_data
    from pickfsm.mission import MissionRun

    from conftest import ROOT

    data = fake_mission([M6], components={"planner": {"name": "gantry", "workspace_max": [0.5, 0.6, 0.6]}})
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml")
    with pytest.raises(ConfigError) as exc:
        MissionRun(loaded)
    assert exc.value.problems == [
        "bins.parts: unreachable: above bin pose [0.75, 0.42, 0.25] is outside the workspace "
        "(0.05, -0.6, 0.0)..(0.5, 0.6, 0.6)"
    ]


def test_a_second_signal_while_stopping_still_gives_the_closing_hooks_the_summary(registry):
    """The first signal asks the run to stop; a second one raises in the middle of it. The run
    is aborted through the chart and the recording (a closing hook) still gets the summary."""
    import signal

    from pickfsm.config import mission_from_data
    from pickfsm.mission import MissionRun
    from pickfsm.signals import Interrupted

    from conftest import ROOT

    loaded = mission_from_data(fake_mission([M6]), registry, path=ROOT / "tests" / "mission.yaml")
    run = MissionRun(loaded, seed=0)
    closed: list = []
    run.closing.append(closed.append)

    def second_signal(r: MissionRun) -> None:
        if r.ticks == 20:
            r.request_stop("stopped by SIGTERM", "interrupt")
            raise Interrupted(signal.SIGTERM)

    with pytest.raises(Interrupted):
        run.run(on_tick=second_signal)
    assert run.machine.final_state == "Aborted"
    assert closed and closed[0] is not None
    assert closed[0]["final_state"] == "Aborted" and closed[0]["transitions"] == len(run.machine.trace)
    assert run.backend.closed
