"""The baseline of seed 000 §4.4 (`monitors.handling: false`): no phase monitor, every
pick-and-place carried to the end, and a fresh survey finds what is still on the table."""

from __future__ import annotations

import pytest

from pickfsm.campaign.trial import AttemptLog, time_cost
from pickfsm.config import mission_from_data
from pickfsm.mission import chart_for_inspection

from conftest import ROOT, fake_mission

FAILURES = {
    "drop": [{"kind": "drop", "attempt": 1, "after_s": 0.6}],
    "displace": [{"kind": "displace", "attempt": 1, "after_s": 0.5, "offset_m": [0.035, 0.0]}],
    "squeeze_out": [{"kind": "squeeze_out", "attempt": 1, "offset_m": [0.0, 0.03]}],
}


def test_without_handling_the_chart_has_no_monitor_and_no_recovery(registry):
    data = fake_mission(monitors={"handling": False})
    chart = chart_for_inspection(mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml").config)
    names = {n.name for n in chart.nodes}
    assert {"Approach", "Grasp", "Transport", "Place", "Close"} <= names
    assert not names & {"TargetWatch", "Verify", "HoldMonitor", "Relocate", "Redetect"}


@pytest.mark.parametrize("failure", sorted(FAILURES))
def test_a_failed_pick_is_carried_to_the_bin_then_the_object_is_picked_again(run_mission, failure):
    runs = {}
    for handling in (True, False):
        log = AttemptLog()
        out = run_mission(fake_mission(failures=FAILURES[failure], monitors={"handling": handling}), listeners=[log])
        log.finish(out.summary["sim_time_s"], out.summary["final_state"])
        runs[handling] = (out, log)
    (on, on_log), (off, off_log) = runs[True], runs[False]
    assert on.summary["final_state"] == off.summary["final_state"] == "Done"
    assert on.summary["correct_bin"] == off.summary["correct_bin"] == 1
    assert sum(on.summary["failures_detected"].values()) >= 1
    assert sum(off.summary["failures_detected"].values()) == 0
    # The baseline released over the bin once with nothing held, then surveyed and picked again.
    assert off.events().count("released") == 2 and off.events().count("surveyed") == 3
    assert on.events().count("released") == 1
    # Seed 000 §4.4: handling the failure where it happens costs less time than a whole wasted cycle.
    assert time_cost(on.summary, on_log.attempts) < time_cost(off.summary, off_log.attempts)


def test_max_objects_ends_the_mission_done_once_that_many_are_placed(run_mission):
    objects = [
        {"category": "M6", "position_m": [0.40, 0.06], "size_m": [0.040, 0.012, 0.012]},
        {"category": "M6", "position_m": [0.36, -0.08], "size_m": [0.040, 0.012, 0.012]},
        {"category": "M6", "position_m": [0.48, 0.10], "size_m": [0.040, 0.012, 0.012]},
    ]
    out = run_mission(fake_mission(objects=objects, limits={"max_sim_time_s": 300, "tick_s": 0.01, "max_objects": 2}))
    assert out.summary["final_state"] == "Done"
    assert out.summary["placed"] == 2 and out.summary["objects"] == 3
    assert out.summary["objects_left"] == 0  # the mission asked for two
    assert "limits.max_objects" in out.trace[-1].reason
