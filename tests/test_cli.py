"""The `pickfsm` command line (src/pickfsm/cli.py): exit codes, messages, outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from pickfsm.cli import main

from conftest import M6, fake_mission

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
EXAMPLE = ROOT / "examples" / "fake_recovery.yaml"
PICKFSM = Path(sys.executable).with_name("pickfsm")
SHIPPED = sorted((ROOT / "examples").glob("*.yaml")) + sorted((ROOT / "configs").glob("*.yaml"))

# Every broken fixture and what its problem lines must name (one entry per line).
BROKEN = {
    "bad_syntax.yaml": ["bad_syntax.yaml:5:1: YAML syntax error"],
    "missing_cell.yaml": ["no_such_cell.yaml: no such file"],
    "missing_key.yaml": ["name: required key missing"],
    "no_bin.yaml": ["scenario.objects[1].category: 'M10' has no bin"],
    "not_mapping.yaml": ["(top level): must be a mapping of keys, not a list"],
    "out_of_range.yaml": ["components.contact.sigma_n: must be > 0"],
    "unknown_component.yaml": [
        "components.contact.name: unknown contact estimator 'quasi' (did you mean 'quasistatic'?); "
        "known: finger_position, momentum_observer, quasistatic"
    ],
    "unknown_failure.yaml": ["scenario.failures[0].kind: unknown kind 'explode' (one of: 'displace'"],
    "unknown_key.yaml": ["retries.relocat: unknown key (did you mean 'relocate'?"],
    "wrong_type.yaml": ["limits.tick_s: expected a number, got 'fast'"],
    "several_problems.yaml": ["limits.tick_s: must be >= 0.0001", "retries.pick: must be >= 0", "colour: unknown key"],
    "bad_cell.yaml": ["gripper.area_m2: must be > 0", "camera.colour: unknown key"],
}


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_no_traceback(result) -> None:
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception


def test_every_broken_fixture_is_listed():
    assert sorted(BROKEN) == sorted(p.name for p in DATA.glob("*.yaml"))


# ----------------------------------------------------------------------- validate


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_validate_passes_on_every_shipped_file(path):
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"ok: {path} (")
    assert result.stderr == ""


def test_validate_several_files_at_once():
    result = invoke("validate", *SHIPPED)
    assert result.exit_code == 0
    assert len(result.stdout.splitlines()) == len(SHIPPED)
    assert "(mission, " in result.stdout and "(cell)" in result.stdout


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_validate_broken_file(name):
    path = DATA / name
    result = invoke("validate", path)
    assert result.exit_code == 2
    assert_no_traceback(result)
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    expected = BROKEN[name]
    assert len(lines) == len(expected), lines  # one line per problem
    for line in lines:
        assert line.startswith("error: ")
        assert name in line  # every line says which file
    for fragment in expected:
        assert sum(fragment in line for line in lines) == 1, (fragment, lines)


def test_validate_cell_reports_schema_and_component_problems_together(tmp_path):
    cell = tmp_path / "cell.yaml"
    cell.write_text("name: c\nbackend: {name: fake, proprio_rate_hz: 0}\ngripper: {area_m2: -1.0}\n", encoding="utf-8")
    result = invoke("validate", cell)
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert any("gripper.area_m2: must be > 0" in line for line in lines)
    assert any("backend.proprio_rate_hz: must be >= 10" in line for line in lines)


def test_validate_through_the_installed_script_never_prints_a_traceback():
    broken = [DATA / n for n in sorted(BROKEN)]
    proc = subprocess.run(
        [PICKFSM, "validate", EXAMPLE, *broken], capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert proc.stdout == f"ok: {EXAMPLE} (mission, 31 states)\n"
    assert len(proc.stderr.splitlines()) == sum(len(v) for v in BROKEN.values())


def test_validate_missing_file():
    result = invoke("validate", DATA / "absent.yaml")
    assert result.exit_code == 2
    assert result.stderr == f"error: {DATA / 'absent.yaml'}: no such file\n"


# ----------------------------------------------------------------------- run


def _run_example(tmp_path: Path, tag: str) -> tuple[Path, Path, subprocess.CompletedProcess]:
    trace, summary = tmp_path / f"trace-{tag}.jsonl", tmp_path / f"summary-{tag}.json"
    proc = subprocess.run(
        [PICKFSM, "run", EXAMPLE, "--seed", "0", "--trace", trace, "--summary", summary, "-q"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    return trace, summary, proc


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    return _run_example(tmp, "a"), _run_example(tmp, "b")


def test_run_example_ends_done_with_a_summary(two_runs):
    (trace, summary_path, proc), _ = two_runs
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    for key in ("final_state", "objects", "placed", "failures_detected", "recoveries", "sim_time_s"):
        assert key in summary
    assert summary["final_state"] == "Done"
    assert summary["objects"] == 4
    assert summary["placed"] == 4
    assert set(summary["failures_detected"]) == {"phase1", "phase2", "phase3"}
    # The example injects failures in every phase, and each is caught by its phase.
    assert all(summary["failures_detected"][p] >= 1 for p in ("phase1", "phase2", "phase3"))
    assert summary["recoveries"] >= 1
    assert 0 < summary["sim_time_s"] <= 600  # within the mission's watchdog
    assert summary["seed"] == 0


def test_run_trace_is_one_json_transition_per_line(two_runs):
    (trace, summary_path, _), _ = two_runs
    lines = trace.read_text(encoding="utf-8").splitlines()
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    assert len(lines) == summary["transitions"] > 0
    times = []
    for line in lines:
        record = json.loads(line)
        assert {"t", "from", "to", "event", "reason"} <= set(record)
        assert isinstance(record["event"], str) and isinstance(record["reason"], str)
        times.append(record["t"])
    assert times == sorted(times)
    assert json.loads(lines[-1])["to"] == "Done"


def test_run_twice_with_the_same_seed_gives_identical_traces(two_runs):
    (trace_a, summary_a, _), (trace_b, summary_b, proc_b) = two_runs
    assert proc_b.returncode == 0
    assert trace_a.read_bytes() == trace_b.read_bytes()
    assert summary_a.read_bytes() == summary_b.read_bytes()


def test_run_set_with_a_bad_value_exits_2():
    result = invoke("run", EXAMPLE, "--set", "components.contact.sigma_n=abc")
    assert result.exit_code == 2
    assert_no_traceback(result)
    assert result.stderr == f"error: {EXAMPLE}: components.contact.sigma_n: expected a number, got 'abc'\n"


def test_run_set_without_equals_exits_2():
    result = invoke("run", EXAMPLE, "--set", "components.contact.sigma_n")
    assert result.exit_code == 2
    assert_no_traceback(result)
    assert "expected KEY=VALUE" in result.stderr


def test_run_broken_file_exits_2():
    result = invoke("run", DATA / "out_of_range.yaml")
    assert result.exit_code == 2
    assert_no_traceback(result)
    assert result.stderr.startswith(f"error: {DATA / 'out_of_range.yaml'}: components.contact.sigma_n: must be > 0")


def test_done_with_objects_left_is_not_a_success(tmp_path):
    # The second M6 scores under the detector's threshold: the controller never sees it.
    hidden = {"category": "M6", "position_m": [0.42, 0.05], "score": 0.05}
    path = tmp_path / "left.yaml"
    path.write_text(yaml.safe_dump(fake_mission([M6, hidden])), encoding="utf-8")
    summary = tmp_path / "s.json"
    result = invoke("run", str(path), "--log-format", "off", "--summary", str(summary))
    assert result.exit_code == 3, result.output
    s = json.loads(summary.read_text())
    assert (s["final_state"], s["placed"], s["objects_left"]) == ("Done", 1, 1)
    assert "confidence 0.05 < s_min" in s["incomplete_reason"]
    assert "incomplete: 1 object(s) left in the cell" in result.stdout


def test_the_printed_summary_escapes_what_came_from_files(capsys):
    from pickfsm.cli import _print_summary

    evil = "\x1b[2J[red]x[/red]\n"
    _print_summary(
        {
            "mission": evil,
            "final_state": "Aborted",
            "sim_time_s": 1.0,
            "transitions": 1,
            "placed": 0,
            "objects": 1,
            "failures_detected": {"phase1": 0, "phase2": 0, "phase3": 0},
            "recoveries": 0,
            "failures": [],
            "per_object": [],
            "abort_reason": evil,
        }
    )
    out = capsys.readouterr().out
    assert "\x1b" not in out and "[red]x[/red]" in out and "\\x1b[2J" in out


# ----------------------------------------------------------------------- graph


def test_the_readme_diagram_is_the_bolt_sorting_chart_as_drawn():
    readme = (ROOT / "README.md").read_text()
    start = readme.index("```mermaid\n") + len("```mermaid\n")
    drawn = invoke("graph", ROOT / "examples" / "bolt_sorting.yaml")
    assert drawn.exit_code == 0
    assert readme[start : readme.index("```", start)] == drawn.stdout


def test_graph_mermaid():
    result = invoke("graph", EXAMPLE, "--format", "mermaid")
    assert result.exit_code == 0
    assert result.stdout.startswith("stateDiagram-v2")
    assert "Descend" in result.stdout
    assert "class Descend active" not in result.stdout


def test_graph_dot():
    result = invoke("graph", EXAMPLE, "--format", "dot")
    assert result.exit_code == 0
    assert result.stdout.startswith("digraph")
    assert '"Descend" [label="Descend"];' in result.stdout


def test_graph_active_highlights():
    mermaid = invoke("graph", EXAMPLE, "--active", "Descend")
    assert mermaid.exit_code == 0
    assert "class Descend active" in mermaid.stdout
    dot = invoke("graph", EXAMPLE, "--format", "dot", "--active", "Descend")
    assert dot.exit_code == 0
    assert '"Descend" [label="Descend", fillcolor=' in dot.stdout


def test_graph_unknown_active_state_exits_2():
    result = invoke("graph", EXAMPLE, "--active", "Nope")
    assert result.exit_code == 2
    assert_no_traceback(result)
    assert result.stderr.startswith("error: --active 'Nope': no such state (states: Cell, ")
    assert "Descend" in result.stderr


def test_graph_to_a_file(tmp_path):
    out = tmp_path / "chart.mmd"
    result = invoke("graph", EXAMPLE, "--out", out)
    assert result.exit_code == 0 and result.stdout == ""
    assert out.read_text(encoding="utf-8").startswith("stateDiagram-v2")


# ----------------------------------------------------------------------- components, help


def test_components_lists_the_builtins():
    result = invoke("components")
    assert result.exit_code == 0
    names = {line.split()[1] for line in result.stdout.splitlines()}
    assert {"quasistatic", "paper", "optimization", "random", "confidence", "nearest", "fake"} <= names
    assert any(line.startswith("components.contact") and " quasistatic " in line for line in result.stdout.splitlines())


def test_components_of_one_kind():
    result = invoke("components", "--kind", "target_selector")
    assert result.exit_code == 0
    assert [line.split()[1] for line in result.stdout.splitlines()] == [
        "confidence",
        "nearest",
        "optimization",
        "random",
    ]


@pytest.mark.parametrize("command", [[], *[[name] for name in sorted(main.commands)]])
def test_help_on_every_subcommand(command):
    result = invoke(*command, "--help")
    assert result.exit_code == 0
    assert result.stdout.startswith("Usage: ")


def test_the_subcommands():
    assert {"validate", "run", "graph", "components"} <= set(main.commands)


def test_schema_publishes_every_bound():
    result = invoke("schema", "tracker", "partcf")
    assert result.exit_code == 0
    lam = json.loads(result.stdout)["properties"]["lam"]
    assert lam["minimum"] > 0 and lam["maximum"] < 1e9
    assert "limits" in json.loads(invoke("schema", "mission").stdout)["properties"]
    assert json.loads(invoke("schema", "scenario", "pybullet").stdout)["title"] == "PybulletScenario"
    missing = invoke("schema", "tracker")
    assert missing.exit_code == 2 and "give the component's name" in missing.stderr
    assert invoke("schema", "tracker", "nope").exit_code == 2
