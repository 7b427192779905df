"""The campaign statistics against published values, and the reports built on them."""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from pickfsm.campaign.metrics import chi2_sf, chi_square_successes, mean_sd, rate_difference, wilson
from pickfsm.campaign.report import build_report, markdown
from pickfsm.campaign.store import ResultStore
from pickfsm.cli import main

# Critical values of the chi-square distribution at P = 0.05 and 0.01 (any statistics table).
CRITICAL = [(3.841, 1, 0.05), (5.991, 2, 0.05), (7.815, 3, 0.05), (9.488, 4, 0.05), (11.070, 5, 0.05), (6.635, 1, 0.01)]


@pytest.mark.parametrize(("x", "dof", "p"), CRITICAL)
def test_chi_square_tail_matches_the_tables(x, dof, p):
    assert chi2_sf(x, dof) == pytest.approx(p, abs=2e-4)


def test_chi_square_on_the_papers_category_counts_gives_its_p_value():
    # Seed 001 §4.3: 197, 196, 194, 193, 190 successes of 200 per category, "p = 0.272".
    test = chi_square_successes([(197, 200), (196, 200), (194, 200), (193, 200), (190, 200)])
    assert test is not None and test.dof == 4
    assert round(test.p, 3) == 0.272


def test_chi_square_is_undefined_without_a_failure_or_a_second_group():
    assert chi_square_successes([(10, 10), (5, 5)]) is None
    assert chi_square_successes([(3, 10)]) is None


def test_wilson_interval_matches_the_reference_values():
    # 97/100: 0.9155 to 0.9897 (Wilson 1927; e.g. statsmodels proportion_confint(method="wilson")).
    r = wilson(97, 100)
    assert (r.low, r.high) == (pytest.approx(0.91548, abs=1e-5), pytest.approx(0.98975, abs=1e-5))
    assert wilson(0, 10).low == 0.0 and wilson(10, 10).high == 1.0
    assert math.isnan(wilson(0, 0).value)
    with pytest.raises(ValueError):
        wilson(3, 2)


@given(st.integers(0, 500), st.integers(1, 500))
def test_wilson_interval_holds_the_estimate(k, n):
    k = min(k, n)
    r = wilson(k, n)
    assert 0.0 <= r.low <= r.value <= r.high <= 1.0


def test_newcombe_difference_matches_his_worked_example():
    # Newcombe (1998), Stat. Med. 17:873, table II, method 10: 56/70 - 48/80 = 0.2000, 95 % CI 0.0524 to 0.3339.
    d = rate_difference(wilson(56, 70), wilson(48, 80))
    assert (d.value, d.low, d.high) == (
        pytest.approx(0.2),
        pytest.approx(0.0524, abs=1e-4),
        pytest.approx(0.3339, abs=1e-4),
    )


def test_mean_and_sample_sd():
    s = mean_sd([8.0, 9.0, 10.0])
    assert (s.n, s.mean, s.sd) == (3, 9.0, 1.0)
    assert mean_sd([]).n == 0 and mean_sd([4.0]).sd == 0.0


def _row(trial_id, cell, time_cost, outcome="done", successes=1):
    return {
        "trial_id": trial_id,
        "cell": cell,
        "trial_index": 0,
        "seed": 1,
        "outcome": outcome,
        "final_state": "Done",
        "objects": 1,
        "placed": 1,
        "correct_bin": 1 if time_cost is not None else 0,
        "targets": 1,
        "first_try_successes": successes,
        "attempts": 1,
        "phase1": 0,
        "phase2": 1 - successes,
        "phase3": 0,
        "recoveries": 1 - successes,
        "sim_time_s": 20.0,
        "time_cost_s": time_cost,
        "task_times_s": [time_cost] if successes and time_cost else [],
        "per_object": [{"category": "M8x40", "attempts": 2 - successes, "cycle_time_s": time_cost or 0.0}],
        "attempt_log": [],
        "error": None,
        "code_version": "test",
        "wall_time_s": 1.0,
    }


def test_the_failure_handling_report_gives_the_papers_improvement_figure(tmp_path):
    rows = [
        _row("a#0", {"failure": "drop", "handling": "on"}, 40.0, successes=0),
        _row("a#1", {"failure": "drop", "handling": "on"}, 44.0, successes=0),
        _row("b#0", {"failure": "drop", "handling": "off"}, 60.0),
        _row("b#1", {"failure": "drop", "handling": "off"}, None, outcome="aborted", successes=0),
        _row("b#2", {"failure": "drop", "handling": "off"}, None, outcome="error", successes=0),
    ]
    report = build_report({"name": "t", "report": "seed000_failure_handling", "trials": "5"}, rows)
    ours = report["figures"]["ours"]
    assert ours["time_cost_on_s"] == 42.0 and ours["time_cost_off_s"] == 60.0
    assert ours["improvement"] == pytest.approx((60 - 42) / 42)
    assert report["outcomes"] == {"aborted": 1, "done": 3, "error": 1}
    text = markdown(report)
    assert "ours 42.9 %, paper 40.7 %" in text
    assert "not placed within the mission's budget: 0 with handling, 1 without" in text
    assert "| drop | on | 2 |" in text  # the generic table too


def test_an_object_never_attempted_is_a_failed_grasp():
    missed = {**_row("a#1", {"x": "1"}, None, successes=0), "targets": 0, "objects_wanted": 1}
    rows = [_row("a#0", {"x": "1"}, 9.0), missed]
    assert build_report({"name": "t"}, rows)["grasp_success"]["n"] == 2
    # Three picks asked of a scene of five (limits.max_objects): three grasps, not five.
    scene = {**_row("b#0", {"x": "1"}, 9.0), "objects": 5, "objects_wanted": 3, "targets": 3, "first_try_successes": 3}
    assert build_report({"name": "t"}, [scene])["grasp_success"] == {
        "k": 3,
        "n": 3,
        "value": 1.0,
        "low": pytest.approx(0.4385, abs=1e-4),
        "high": 1.0,
    }


def test_the_report_keeps_the_campaign_files_order_of_factors_and_levels():
    text = (
        "name: t\nmission: m.yaml\ntrials: 1\n"
        "factors:\n  size: {key: k, levels: [M12, M4]}\n  g: {key: j, levels: [soft, rigid]}\n"
    )
    cells = [{"g": g, "size": size} for g in ("rigid", "soft") for size in ("M4", "M12")]
    rows = [_row(f"r#{i}", cell, 9.0) for i, cell in enumerate(cells)]
    table = build_report({"name": "t", "campaign_text": text}, rows)["tables"][-1]
    assert table["columns"][:2] == ["size", "g"]
    assert [r[:2] for r in table["rows"]] == [["M12", "soft"], ["M12", "rigid"], ["M4", "soft"], ["M4", "rigid"]]


def test_a_layout_whose_factors_are_missing_falls_back_to_the_generic_table():
    report = build_report({"name": "t", "report": "seed001_table6"}, [_row("a#0", {"x": "1"}, 9.0)])
    assert "figures" not in report and "no factor" in report["notes"][0]
    assert [t["title"] for t in report["tables"]] == ["Per cell"]


def test_campaign_report_reads_a_store_and_writes_json_and_plots(tmp_path):
    store = ResultStore.open(tmp_path, {"name": "t", "report": "generic", "trials": "2"}, {}, resume=False)
    for r in (_row("a#0", {"selector": "random"}, 9.0), _row("a#1", {"selector": "nearest"}, 8.0, successes=0)):
        store.add(r)
    store.close()
    result = CliRunner().invoke(main, ["campaign", "report", str(tmp_path), "--format", "json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["grasp_success"]["k"] == 1 and report["grasp_success"]["n"] == 2
    assert {p.rsplit("/", 1)[-1] for p in report["plots"]} == {"success.png", "times.png"}
    assert (tmp_path / "plots" / "success.png").stat().st_size > 1000
    missing = CliRunner().invoke(main, ["campaign", "report", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and "no results.sqlite" in missing.output
