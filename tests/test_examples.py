"""The shipped examples do what their comments say."""

from __future__ import annotations

from pickfsm.config import load_mission
from pickfsm.mission import MissionRun

from conftest import ROOT

RECOVERY_EDGES = {
    ("TargetWatch", "moved", "Relocate"),
    ("TargetWatch", "lost", "Reset"),
    ("Redetect", "found", "Approach"),
    ("Redetect", "not_found", "Reset"),
    ("Close", "grasp_failed", "Relocate"),
    ("Verify", "grasp_failed", "Relocate"),
    ("HoldMonitor", "contact_lost", "Relocate"),
}


def test_fake_recovery_catches_a_failure_in_each_phase_and_places_everything(registry):
    loaded = load_mission(ROOT / "examples" / "fake_recovery.yaml", registry)
    mission = MissionRun(loaded, seed=0)
    summary = mission.run()
    assert summary["final_state"] == "Done"
    assert summary["placed"] == summary["objects"] == 4
    assert summary["correct_bin"] == 4
    assert all(n >= 1 for n in summary["failures_detected"].values()), summary["failures_detected"]
    edges = {(r.source, r.event, r.target) for r in mission.machine.trace}
    assert RECOVERY_EDGES <= edges, RECOVERY_EDGES - edges
    reasons = [r.reason for r in mission.machine.trace if r.event == "grasp_failed"]
    assert any("without contact" in r for r in reasons)
    assert any("> μ0" in r for r in reasons)
    assert any("contact lost while grasping" in r for r in reasons)
    assert summary["recoveries"] == sum(summary["failures_detected"].values())
