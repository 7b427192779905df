"""Campaigns: files, seeds, the runner on local processes and on Ray, the store, resume."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from pickfsm.campaign.runner import LocalPool, run_campaign
from pickfsm.campaign.spec import expand, load_campaign, trial_seed
from pickfsm.campaign.store import COLUMNS, WALL_CLOCK_COLUMNS, ResultStore, StoreMismatch
from pickfsm.campaign.trial import AttemptLog, TrialTask, first_try_successes, run_trial
from pickfsm.cli import main
from pickfsm.config import ConfigError
from pickfsm.engine import TransitionRecord

from conftest import ROOT

DATA = ROOT / "tests" / "data" / "campaign"
CAMPAIGN = DATA / "fake_campaign.yaml"


def _store_content(folder: Path) -> list[tuple[object, ...]]:
    """Every row of the store but its wall-clock columns, in trial order."""
    kept = [c for c in COLUMNS if c not in WALL_CLOCK_COLUMNS]
    with sqlite3.connect(folder / "results.sqlite") as db:
        return db.execute(f"SELECT {', '.join(kept)} FROM trials ORDER BY trial_id").fetchall()


def _run(registry, out: Path, workers: int, path: Path = CAMPAIGN, quick: bool = False) -> None:
    from pickfsm.campaign.runner import campaign_meta

    camp = load_campaign(path, registry, quick=quick)
    store = ResultStore.open(out, campaign_meta(camp), camp.spec_hashes(), resume=False)
    pool = LocalPool(workers)
    try:
        run_campaign(camp, store, pool, record="none", record_dir=None)
    finally:
        pool.close()
        store.close()


# ----------------------------------------------------------------------- files and seeds


def test_the_grid_is_the_product_of_the_levels_and_seeds_follow_cell_and_index(registry):
    camp = load_campaign(CAMPAIGN, registry)
    assert len(camp.trials) == 2 * 2 * 3
    assert [t.trial_id for t in camp.trials[:3]] == [f"failure=none,selector=optimization#{i}" for i in range(3)]
    drop = next(t for t in camp.trials if t.cell["failure"] == "drop")
    assert drop.overrides["scenario.failures"][0]["kind"] == "drop"
    assert {t.overrides["components.selector.name"] for t in camp.trials} == {"optimization", "random"}
    # `paired: [selector]`: both selectors see the same scenes; other factors and indices do not.
    seeds = {(t.cell["failure"], t.cell["selector"], t.index): t.seed for t in camp.trials}
    assert seeds[("none", "optimization", 1)] == seeds[("none", "random", 1)]
    assert seeds[("none", "optimization", 1)] != seeds[("drop", "optimization", 1)]
    assert len({seeds[("none", "random", i)] for i in range(3)}) == 3
    # The seed is a function of its inputs only (not of the order the grid is built in).
    assert drop.seed == trial_seed(7, {"failure": "drop", "selector": "whatever"}, drop.index, ["selector"])
    assert expand(camp.config) == camp.trials


def test_quick_scale_keeps_the_named_levels_and_fewer_trials(registry):
    camp = load_campaign(CAMPAIGN, registry, quick=True)
    assert [t.trial_id for t in camp.trials] == [
        "failure=none,selector=optimization#0",
        "failure=drop,selector=optimization#0",
    ]
    assert set(camp.spec_hashes()) < set(load_campaign(CAMPAIGN, registry).spec_hashes())
    # --trials N: the first N of every cell, the very trials of the full campaign.
    first = load_campaign(CAMPAIGN, registry, trials=1)
    assert [t.trial_id for t in first.trials] == [
        f"{c}#0"
        for c in (
            "failure=none,selector=optimization",
            "failure=none,selector=random",
            "failure=drop,selector=optimization",
            "failure=drop,selector=random",
        )
    ]
    assert set(first.spec_hashes().items()) < set(load_campaign(CAMPAIGN, registry).spec_hashes().items())


def test_a_bad_campaign_file_exits_2_with_one_line_per_problem(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "version: 1\nname: bad\nmission: missing.yaml\ntrials: 0\nspeed: 3\n"
        "factors: {selector: {levels: [a, b]}}\npaired: [nothing]\n"
    )
    result = CliRunner().invoke(main, ["campaign", "run", str(bad), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error:")]
    assert any("trials" in ln and ">= 1" in ln for ln in lines), lines
    assert any("speed" in ln for ln in lines), lines
    assert any("factors.selector" in ln and "key" in ln for ln in lines), lines
    assert len(lines) == 3, lines  # `paired` is checked once the factors are valid
    assert not (tmp_path / "out").exists()


def test_a_level_that_breaks_the_mission_is_refused_before_any_trial(tmp_path, registry):
    text = CAMPAIGN.read_text().replace("levels: [optimization, random]", "levels: [optimization, no_such_selector]")
    path = tmp_path / "c.yaml"
    path.write_text(text.replace("mission: fake_mission.yaml", f"mission: {DATA / 'fake_mission.yaml'}"))
    with pytest.raises(ConfigError) as exc:
        load_campaign(path, registry)
    assert any("selector=no_such_selector" in p and "components.selector.name" in p for p in exc.value.problems)
    assert not any("selector=optimization" in p for p in exc.value.problems)


# ----------------------------------------------------------------------- trials and their rows


def _rec(t: float, event: str, source: str = "S") -> TransitionRecord:
    return TransitionRecord(t=t, source=source, target="T", event=event, reason="", via=source)


def test_attempts_start_at_selection_and_end_at_release_or_a_detected_failure():
    log = AttemptLog()
    for rec in [
        _rec(1, "selected"),
        _rec(3, "contact_lost"),
        _rec(4, "found"),
        _rec(9, "released"),
        _rec(10, "selected"),
    ]:
        log(rec)
    log.finish(12.0, "Aborted")
    assert [(a["t0"], a["t1"], a["result"], a["first"]) for a in log.attempts] == [
        (1, 3, "phase3:contact_lost", True),
        (4, 9, "released", False),
        (10, 12.0, "aborted", True),
    ]


def test_first_try_successes_need_the_object_in_its_bin():
    per_object = [
        {"category": "M6", "attempts": 1, "t": 10.0},
        {"category": "M8", "attempts": 2, "t": 20.0},
        {"category": "M6", "attempts": 1, "t": 30.0},
    ]
    assert first_try_successes(per_object, {"M6": 2, "M8": 1}) == [per_object[0], per_object[2]]
    # One M6 was released but is not in its bin: the later release is the one that placed it.
    assert first_try_successes(per_object, {"M6": 1, "M8": 1}) == [per_object[2]]
    assert first_try_successes(per_object, {"M6": 2}) == [per_object[0], per_object[2]]
    assert first_try_successes(per_object, {"M8": 1}) == []
    assert first_try_successes(per_object, None) == []


def test_a_trial_that_raises_is_a_row_with_its_error(tmp_path, monkeypatch):
    import pickfsm.mission

    def broken(*args, **kwargs):
        raise RuntimeError("the cell's driver is gone")

    monkeypatch.setattr(pickfsm.mission.MissionRun, "run", broken)
    row = run_trial(TrialTask("a#0", str(DATA / "fake_mission.yaml"), {}, 1, 30.0))
    assert row["outcome"] == "error"
    assert "RuntimeError: the cell's driver is gone" in row["error"]
    assert row["trial_id"] == "a#0" and row["wall_time_s"] >= 0


def test_a_trial_past_its_wall_time_is_stopped_through_the_chart():
    row = run_trial(TrialTask("a#0", str(DATA / "fake_mission.yaml"), {}, 1, timeout_s=0.05))
    assert row["outcome"] == "timeout", row
    assert "trial timeout" in row["error"]
    assert row["final_state"] == "Aborted"


def test_record_failed_keeps_the_log_of_a_failed_trial_only_and_it_replays(tmp_path):
    mission = str(DATA / "fake_mission.yaml")
    ok = run_trial(TrialTask("ok#0", mission, {}, 1, 60.0, "failed", str(tmp_path)))
    cut = run_trial(TrialTask("cut#0", mission, {"limits.max_sim_time_s": 3.0}, 1, 60.0, "failed", str(tmp_path)))
    assert ok["outcome"] == "done" and ok["log_path"] is None
    assert cut["outcome"] == "aborted" and cut["log_path"] == "cut_0.mcap"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut_0.mcap"]  # nothing half written left
    result = CliRunner().invoke(main, ["replay", str(tmp_path / "cut_0.mcap")])
    assert result.exit_code == 0, result.output


# ----------------------------------------------------------------------- the runner and the store


@pytest.mark.slow
def test_one_and_two_workers_give_the_same_store(tmp_path, registry):
    _run(registry, tmp_path / "one", workers=1)
    _run(registry, tmp_path / "two", workers=2)
    one, two = _store_content(tmp_path / "one"), _store_content(tmp_path / "two")
    assert len(one) == 12 and one == two
    outcomes = {row[4] for row in one}
    assert outcomes == {"done"}


@pytest.mark.slow
def test_a_trial_that_raises_in_a_worker_is_recorded_and_the_campaign_goes_on(tmp_path, registry):
    mission = tmp_path / "m.yaml"
    mission.write_text((DATA / "fake_mission.yaml").read_text().replace("../../../configs", str(ROOT / "configs")))
    path = tmp_path / "c.yaml"
    path.write_text(CAMPAIGN.read_text().replace("mission: fake_mission.yaml", f"mission: {mission}"))
    camp = load_campaign(path, registry, quick=True)
    mission.write_text("version: 1\nname: [broken\n")  # the file is edited while the campaign runs
    from pickfsm.campaign.runner import campaign_meta

    store = ResultStore.open(tmp_path / "out", campaign_meta(camp), camp.spec_hashes(), resume=False)
    pool = LocalPool(1)
    try:
        tally = run_campaign(camp, store, pool, record="none", record_dir=None)
        rows = list(store.rows())
    finally:
        pool.close()
        store.close()
    assert tally.done == tally.total == 2 and tally.errors == 2
    assert all(r["outcome"] == "error" and "m.yaml" in r["error"] for r in rows), rows


def dies_or_hangs(task: TrialTask) -> dict:
    """A trial function for the pool's rescue paths (module level: spawned workers import it)."""
    if task.trial_id == "dies#0":
        os._exit(3)  # a simulator that segfaults takes its worker with it
    if task.trial_id == "hangs#0":
        time.sleep(600)  # stuck where the chart cannot stop it
    return {"trial_id": task.trial_id, "seed": task.seed, "outcome": "done", "wall_time_s": 0.0}


@pytest.mark.slow
def test_a_dead_worker_and_a_hung_trial_are_recorded_and_the_others_run():
    tasks = [
        TrialTask(name, "unused.yaml", {}, 1, timeout_s=0.5) for name in ("a#0", "dies#0", "b#0", "hangs#0", "c#0")
    ]
    pool = LocalPool(2, trial=dies_or_hangs, hung_grace_s=2.0)
    try:
        rows = {r["trial_id"]: r for r in pool.run(tasks, threading.Event())}
    finally:
        pool.close()
    assert sorted(rows) == sorted(t.trial_id for t in tasks)
    assert rows["dies#0"]["outcome"] == "error" and "died" in rows["dies#0"]["error"]
    assert rows["hangs#0"]["outcome"] == "timeout" and "killed" in rows["hangs#0"]["error"]
    assert all(rows[k]["outcome"] == "done" for k in ("a#0", "b#0", "c#0"))


def test_a_row_the_pool_made_for_a_killed_trial_enters_the_tally():
    from pickfsm.campaign.runner import CampaignProgress, failed_row

    progress = CampaignProgress(total=1)
    progress.count(failed_row(TrialTask("hangs#0", "unused.yaml", {}, 1, 0.5), "timeout", "killed"))
    assert (progress.targets, progress.successes) == (0, 0)


def _campaign_process(out: Path, *extra: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "pickfsm", "campaign", "run", str(CAMPAIGN), "--out", str(out), "--record", "none"]
    return subprocess.Popen(
        [*cmd, *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )


def _wait_for_rows(out: Path, n: int, proc: subprocess.Popen[str], limit_s: float = 120) -> None:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with sqlite3.connect(out / "results.sqlite", timeout=1) as db:
                if db.execute("SELECT count(*) FROM trials").fetchone()[0] >= n:
                    return
        except sqlite3.OperationalError:
            pass  # not made yet
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} rows in the store after {limit_s} s")


@pytest.mark.slow
def test_ctrl_c_and_kill_keep_the_store_and_resume_runs_only_the_missing_trials(tmp_path, registry):
    _run(registry, tmp_path / "whole", workers=1)
    out = tmp_path / "broken"
    # Ctrl-C: the coordinator stops, says how many are left, exits 130.
    proc = _campaign_process(out)
    _wait_for_rows(out, 2, proc)
    os.kill(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    assert "--resume" in text
    # A kill of the whole process group: no handler runs at all.
    proc = _campaign_process(out, "--resume")
    _wait_for_rows(out, len(_store_content(out)) + 2, proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    have = len(_store_content(out))
    assert 4 <= have < 12
    # A plain run refuses the folder; --resume runs exactly the rest.
    again = _campaign_process(out)
    text, _ = again.communicate(timeout=60)
    assert again.returncode == 2 and "--resume" in text
    proc = _campaign_process(out, "--resume")
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, text
    assert f"12 trials, {12 - have} to run" in text
    assert _store_content(out) == _store_content(tmp_path / "whole")


def test_resume_grows_a_campaign_and_refuses_rows_its_file_no_longer_describes(tmp_path, registry):
    quick = load_campaign(CAMPAIGN, registry, quick=True)
    _run(registry, tmp_path, workers=1, quick=True)
    # The full scale holds the quick trials (same ids, seeds, overrides): it resumes into the store.
    full = load_campaign(CAMPAIGN, registry)
    assert set(quick.spec_hashes()) < set(full.spec_hashes())
    from pickfsm.campaign.runner import campaign_meta

    store = ResultStore.open(tmp_path, campaign_meta(full), full.spec_hashes(), resume=True)
    pool = LocalPool(1)
    try:
        tally = run_campaign(full, store, pool, record="none", record_dir=None)
    finally:
        pool.close()
        store.close()
    assert (tally.total, tally.done) == (12, 12)
    assert _store_content(tmp_path) == _store_content(_fresh(registry, tmp_path / "fresh"))
    # Another seed changes what every trial ran: refused, with the trials named.
    reseeded = tmp_path / "reseeded.yaml"
    reseeded.write_text(
        CAMPAIGN.read_text().replace("seed: 7", "seed: 8").replace("fake_mission.yaml", str(DATA / "fake_mission.yaml"))
    )
    other = load_campaign(reseeded, registry)
    with pytest.raises(StoreMismatch, match="12 stored trials"):
        ResultStore.open(tmp_path, campaign_meta(other), other.spec_hashes(), resume=True)
    with pytest.raises(StoreMismatch, match="--resume"):
        ResultStore.open(tmp_path, campaign_meta(full), full.spec_hashes(), resume=False)


def _fresh(registry, folder: Path) -> Path:
    _run(registry, folder, workers=2)
    return folder


# ----------------------------------------------------------------------- Ray


@pytest.mark.slow
def test_the_ray_path_runs_the_same_trials_as_the_process_pool(tmp_path, registry):
    pytest.importorskip("ray", reason='the Ray extra is not installed (pip install -e ".[ray]")')
    from pickfsm.campaign.runner import RayPool, campaign_meta

    camp = load_campaign(CAMPAIGN, registry)
    camp = type(camp)(camp.config, camp.path, camp.mission_path, camp.trials[:4], camp.quick)
    for name, make in (("pool", lambda: LocalPool(2)), ("ray", lambda: RayPool(None, 2))):
        store = ResultStore.open(tmp_path / name, campaign_meta(camp), camp.spec_hashes(), resume=False)
        executor = make()
        try:
            tally = run_campaign(camp, store, executor, record="none", record_dir=None, stop=threading.Event())
        finally:
            executor.close()
            store.close()
        assert tally.done == 4 and tally.errors == 0
    assert _store_content(tmp_path / "ray") == _store_content(tmp_path / "pool")
