"""Recording to MCAP, replaying, inspecting; logs as regression tests."""

from __future__ import annotations

import json
import shutil

import pytest
from mcap.writer import Writer

from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording.log import LogError, inspect_log, read_log
from pickfsm.recording.recorder import McapRecorder
from pickfsm.replay import assert_log_replays, replay_log, replay_proprio
from pickfsm.states import FAILURE_PHASE

from conftest import CUBOID, M6, ROOT, fake_mission

LOGS = ROOT / "tests" / "data" / "logs"


def record(data, registry, path, seed=0, on_tick=None):  # type: ignore[no-untyped-def]
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml")
    run = MissionRun(loaded, seed=seed)
    recorder = McapRecorder(path)
    recorder.attach(run)
    run.closing.append(recorder.close)
    return run, run.run(on_tick=on_tick)


@pytest.mark.parametrize("name", ["fake_nominal", "fake_failures"])
def test_shipped_logs_replay_identically(registry, name):
    report = assert_log_replays(LOGS / f"{name}.mcap", registry)
    assert report.replayed_transitions == report.recorded_transitions > 10
    assert report.commands_checked > 5
    # The fake perception reads the fake world: it is served from the log.
    assert set(report.replayed_components) == {"detector", "tracker"}


def test_record_and_replay_a_fake_mission(registry, tmp_path):
    path = tmp_path / "run.mcap"
    run, summary = record(fake_mission([M6, CUBOID]), registry, path)
    assert summary["final_state"] == "Done"
    report = replay_log(path, registry)
    assert report.identical, report.first_divergence
    assert [r["event"] for r in report.trace] == [r.event for r in run.machine.trace]
    assert report.summary["placed"] == summary["placed"] == 2


def test_a_changed_threshold_changes_the_decision(registry, tmp_path):
    path = tmp_path / "slip.mcap"
    _, summary = record(fake_mission([CUBOID]), registry, path)
    assert summary["failures_detected"]["phase3"] == 1  # the slip at 4 N
    # With Δ = 5 N the drop of about 3 N is not a contact loss (eq. 12) any more.
    report = replay_log(path, registry, {"components.contact.delta_n": 5.0})
    assert not report.identical
    assert "HoldMonitor --contact_lost--> Relocate" in report.first_divergence
    proprio = replay_proprio(path, registry, {"components.contact.delta_n": 5.0})
    assert not proprio.identical and any("contact lost True -> False" in c for c in proprio.changed)
    same = replay_proprio(path, registry)
    assert same.identical and same.samples > 1000


def test_inspect_lists_channels_transitions_and_failures(registry):
    info = inspect_log(LOGS / "fake_failures.mcap", FAILURE_PHASE)
    assert info["mission"] == "fake_failures" and info["final_state"] == "Done"
    assert {"/camera/image", "/proprio", "/arm/command", "/pickfsm/transition", "/estimates/contact"} <= set(
        info["channels"]
    )
    assert info["channels"]["/clock"]["rate_hz"] == pytest.approx(100, rel=0.02)
    assert {f["phase"] for f in info["failures"]} == {1, 2, 3}


def test_a_truncated_log_reads_up_to_its_last_complete_chunk(registry, tmp_path):
    full = read_log(LOGS / "fake_failures.mcap")
    cut = tmp_path / "cut.mcap"
    data = (LOGS / "fake_failures.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    log = read_log(cut)
    assert log.truncated and log.truncation
    n_full = len(full.messages("/pickfsm/transition"))
    n_cut = len(log.messages("/pickfsm/transition"))
    assert 0 < n_cut < n_full
    # Replaying it runs until the log ends and compares up to there: identical, and it says where it stops.
    report = replay_log(cut, registry)
    assert report.truncated and report.identical, report.first_divergence
    assert 0 < report.truncated_at_s < full.duration_s
    assert 0 < report.transitions_identical == report.recorded_transitions <= n_cut
    # As a regression test a truncated log fails: it no longer holds the whole mission.
    with pytest.raises(AssertionError, match="truncated at t="):
        assert_log_replays(cut, registry)


def test_wrong_files_give_clear_errors(tmp_path):
    yaml_file = tmp_path / "mission.mcap"
    shutil.copy(ROOT / "examples" / "fake_recovery.yaml", yaml_file)
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(yaml_file)
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "absent.mcap")
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    with pytest.raises(LogError, match="not a pickfsm log"):
        read_log(other)
    old = tmp_path / "old.mcap"
    with open(old, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("pickfsm", {"format": "pickfsm-log", "version": "0", "pickfsm": "0.0.1"})
        w.finish()
    with pytest.raises(LogError, match="log format version '0'.*reads version 1"):
        read_log(old)


def test_ctrl_c_while_recording_leaves_a_readable_file(registry, tmp_path):
    path = tmp_path / "interrupted.mcap"

    def interrupt(run):  # type: ignore[no-untyped-def]
        if run.ticks == 300:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        record(fake_mission([M6]), registry, path, on_tick=interrupt)
    log = read_log(path)
    assert not log.truncated  # finalised on the way out
    last = log.messages("/pickfsm/transition")[-1][1]
    assert (last["event"], last["to"]) == ("interrupt", "Aborted")
    assert log.duration_s == pytest.approx(3.0, abs=0.05)


def test_log_files_carry_the_mission_config(registry):
    log = read_log(LOGS / "fake_nominal.mcap")
    assert log.config["name"] == "fake_nominal"
    assert log.metadata["format"] == "pickfsm-log" and log.metadata["backend"] == "fake"
    assert json.loads(json.dumps(log.config))["cell"]["backend"]["name"] == "fake"


@pytest.mark.slow
def test_record_and_replay_a_short_pybullet_mission(registry, tmp_path):
    data = {
        "version": 1,
        "name": "short-pybullet",
        "cell": str(ROOT / "configs" / "pybullet_cell.yaml"),
        "scenario": {"bolts": [{"category": "M10x50", "position_m": [0.52, 0.0], "upright": True}]},
        "bins": {"m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50"]}},
    }
    path = tmp_path / "pb.mcap"
    _, summary = record(data, registry, path)
    assert summary["final_state"] == "Done" and summary["correct_bin"] == 1
    report = replay_log(path, registry)
    # Every component runs again on the recorded RGB-D frames and pressures.
    assert report.replayed_components == {}
    assert report.identical, report.first_divergence
    info = inspect_log(path, FAILURE_PHASE)
    assert info["channels"]["/camera/depth"]["messages"] == info["channels"]["/camera/image"]["messages"] > 10
