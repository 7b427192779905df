"""The fault campaign harness (benchmarks/faults.py): its generator, its checks, a small fake run."""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from pickfsm.config import mission_from_data
from pickfsm.mission import preflight
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "faults.py"


def _load_faults():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("faults_benchmark", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["faults_benchmark"] = module  # dataclass-free, but keep imports of it consistent
    spec.loader.exec_module(module)
    return module


faults = _load_faults()


# ----------------------------------------------------------------------- the generator


@pytest.mark.parametrize("backend", ["pybullet", "fake"])
def test_generator_is_deterministic(backend: str) -> None:
    a = [faults.mission_yaml(faults.generate_mission(7, i, backend)["data"]) for i in range(50)]
    b = [faults.mission_yaml(faults.generate_mission(7, i, backend)["data"]) for i in range(50)]
    assert a == b
    assert [faults.generate_mission(7, i, backend)["meta"] for i in range(5)] == [
        faults.generate_mission(7, i, backend)["meta"] for i in range(5)
    ]
    other = [faults.mission_yaml(faults.generate_mission(8, i, backend)["data"]) for i in range(50)]
    assert sum(x != y for x, y in zip(a, other, strict=False)) > 40
    assert len(set(a)) == 50


@pytest.mark.parametrize("backend", ["pybullet", "fake"])
def test_generator_covers_every_failure_kind(backend: str) -> None:
    missions = [faults.generate_mission(0, i, backend) for i in range(50)]
    kinds = {k for m in missions for k in m["meta"]["kinds"]}
    assert kinds == set(faults.KINDS) - faults.UNSUPPORTED[backend]
    signals = {m["meta"]["signal"]["signal"] for m in missions if m["meta"]["signal"]}
    assert "SIGTERM" in signals
    layout = faults.CELL_LAYOUT[backend]
    for m in missions:
        meta, data = m["meta"], m["data"]
        assert 1 <= len(meta["objects"]) <= 3
        assert 2 <= len(meta["kinds"]) <= 6
        scenario = data["scenario"]
        objects = scenario.get("objects") or [*scenario.get("bolts", []), *scenario.get("parts", [])]
        assert len(objects) == len(meta["objects"])
        pos = [o["position_m"] for o in objects]
        assert all(math.dist(p, q) >= layout["spacing"] - 1e-9 for i, p in enumerate(pos) for q in pos[:i])
        (x0, x1), (y0, y1) = layout["region"]
        assert all(x0 <= x <= x1 and y0 <= y <= y1 for x, y in pos)
        limit = data["limits"]["max_sim_time_s"]
        assert 120 <= limit <= 180
        for f in scenario["failures"]:
            for key in ("at_s", "start_s"):
                if key in f:
                    assert 0 < f[key] < limit
        if "pop_out_gradual" in meta["kinds"]:
            assert any(f["kind"] == "pop_out" and f.get("over_s", 0) > 0 for f in scenario["failures"])
        if "slip" in meta["kinds"]:
            assert "cuboid" in meta["objects"]
        assert sum(k in faults.FATAL for k in meta["kinds"]) <= 2


def test_generated_missions_pass_preflight() -> None:
    """What `pickfsm validate` checks, in process: the schema and scenario (all 50 of each cell),
    and the planner and chart (every fake one; pybullet's placo preflight costs ~0.6 s, so 4)."""
    registry = load_registry()
    where = ROOT / "out" / "faults_test" / "m.yaml"  # the cell path is absolute: the folder need not exist
    for backend, n_preflight in (("fake", 50), ("pybullet", 4)):
        for i in range(50):
            data = faults.generate_mission(0, i, backend)["data"]
            loaded = mission_from_data(copy.deepcopy(data), registry, path=where)
            if i < n_preflight:
                assert preflight(loaded) == [], (backend, i)


# ----------------------------------------------------------------------- the checks, on doctored inputs


def _trace(final: str = "Aborted", reason: str = "RuntimeError in Close.on_entry: gripper: driver error") -> list:
    return [
        {"t": 0.01, "from": "Reset", "to": "Survey", "event": "arrived", "reason": ""},
        {"t": 0.02, "from": "Survey", "to": "Select", "event": "surveyed", "reason": "1 detection"},
        {"t": 0.02, "from": "Select", "to": "Approach", "event": "selected", "reason": "#1"},
        {"t": 2.50, "from": "Approach", "to": "Relocate", "event": "moved", "reason": "moved 30 mm"},
        {"t": 4.00, "from": "Redetect", "to": "Approach", "event": "found", "reason": ""},
        {"t": 9.00, "from": "Release", "to": "Released", "event": "released", "reason": "M6 in bin a"},
        {"t": 9.50, "from": "Close", "to": final, "event": "fault", "reason": reason},
    ]


def _summary(trace: list) -> dict:
    return {
        "final_state": trace[-1]["to"],
        "transitions": len(trace),
        "failures_detected": {"phase1": 1, "phase2": 0, "phase3": 0},
        "failures": [{"t": 2.5, "phase": 1, "event": "moved"}],
        "placed": 1,
        "per_object": [{"category": "M6"}],
        "recoveries": 1,
        "sim_time_s": 9.5,
        "objects": 2,
        "objects_left": 1,
        "abort_reason": trace[-1]["reason"],
    }


def test_summary_check_accepts_a_matching_summary_and_finds_each_doctored_field() -> None:
    trace = _trace()
    good = _summary(trace)
    assert faults.check_summary_vs_trace(good, trace) == []
    doctored = {
        "final_state": "Done",
        "transitions": 6,
        "failures_detected": {"phase1": 0, "phase2": 1, "phase3": 0},
        "placed": 2,
        "recoveries": 0,
        "abort_reason": "something else",
        "sim_time_s": 1.0,
    }
    for key, value in doctored.items():
        bad = {**good, key: value}
        problems = faults.check_summary_vs_trace(bad, trace)
        assert problems, key
    assert (
        "final_state 'Done' but the trace ends in 'Aborted'"
        in faults.check_summary_vs_trace({**good, "final_state": "Done"}, trace)[0]
    )
    assert faults.check_summary_vs_trace(good, []) == ["the trace is empty"]


def test_exit_check() -> None:
    trace = _trace()
    s = _summary(trace)
    assert faults.check_exit_vs_summary(1, s) == []
    assert faults.check_exit_vs_summary(0, s)
    done = {**s, "final_state": "Done", "objects_left": 0}
    assert faults.check_exit_vs_summary(0, done) == []
    assert faults.check_exit_vs_summary(3, done)
    assert faults.check_exit_vs_summary(1, done)


def test_arm_stopped_check() -> None:
    trace = _trace()
    execute = {"kind": "execute", "label": "x"}
    stop = {"kind": "stop"}
    good = [(0.02, execute), (9.5, stop)]
    assert faults.check_arm_stopped(trace, good, [(9.4, {"moving": True}), (9.5, {"moving": True})]) == []
    # no stop after the abort
    problems = faults.check_arm_stopped(trace, [(0.02, execute), (3.0, stop), (4.0, execute)], [])
    assert problems and "no /arm/command stop" in problems[0]
    # a stop, then the arm is sent off again
    problems = faults.check_arm_stopped(trace, [*good, (9.6, execute)], [])
    assert problems and "execute" in problems[0]
    # the arm reported moving after the abort
    problems = faults.check_arm_stopped(trace, good, [(9.7, {"moving": True})])
    assert problems and "/arm/moving" in problems[0]
    assert faults.check_arm_stopped(trace, good, [(9.7, {"moving": False})]) == []
    assert faults.check_arm_stopped(_trace(final="Done"), good, []) == ["no abort transition in the trace"]


def test_classify() -> None:
    s = _summary(_trace())
    assert faults.classify(1, False, "", s, [])[0] == "aborted"
    assert faults.classify(1, False, "", {**s, "abort_reason": ""}, [])[0] == "aborted_no_reason"
    assert faults.classify(143, False, "", s, [])[0] == "signal"
    assert faults.classify(0, False, "", {**s, "final_state": "Done"}, [])[0] == "done"
    assert faults.classify(3, False, "", s, [])[0] == "done_objects_left"
    assert faults.classify(1, False, "Traceback (most recent call last):\n  ...", s, [])[0] == "crashed"
    assert faults.classify(2, False, "error: x", s, [])[0] == "crashed"
    assert faults.classify(-11, False, "", None, ["summary"])[0] == "crashed"
    assert faults.classify(0, False, "", None, ["summary", "log"]) == ("crashed", "exit 0 but no summary, log")
    assert faults.classify(None, True, "", None, [])[0] == "hung"


# ----------------------------------------------------------------------- a small fake campaign


def _seed_with_sigterm() -> int:
    """A campaign seed whose first 4 fake missions hold one signal, a SIGTERM, and another mission with
    a fatal failure early enough to fire (an arm fault or a driver error in the first 4 s)."""
    for seed in range(1000):
        metas = [faults.generate_mission(seed, i, "fake")["meta"] for i in range(4)]
        plans = [m["signal"] for m in metas]
        sigterm = [p for p in plans if p and p["signal"] == "SIGTERM" and p["second_after_s"] is None]
        early_fatal = [
            m
            for m in metas
            if m["signal"] is None
            and any(f["kind"] in ("arm_fault", "device_error") and f["at_s"] < 4.0 for f in m["script"])
        ]
        if len(sigterm) == 1 and sum(p is not None for p in plans) == 1 and early_fatal:
            return seed
    raise AssertionError("no seed with a SIGTERM in its first 4 missions")


@pytest.fixture(scope="module")
def fake_campaign(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("faults")
    seed = _seed_with_sigterm()
    cmd = [
        sys.executable,
        str(SCRIPT),
        "--backend",
        "fake",
        "--missions",
        "4",
        "--workers",
        "2",
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--timeout-s",
        "120",
        "--keep-logs",
        "all",
    ]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=300, cwd=ROOT)
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    return {"out": out, "seed": seed, "proc": proc, "cmd": cmd, "results": {r["index"]: r for r in results}}


def test_fake_campaign_classifies_and_checks(fake_campaign) -> None:  # type: ignore[no-untyped-def]
    proc, results = fake_campaign["proc"], fake_campaign["results"]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(results) == [0, 1, 2, 3]
    assert "| missions | Done |" in proc.stdout and "gate: pass" in proc.stdout
    assert len([line for line in proc.stderr.splitlines() if line.startswith("[")]) == 4  # one per mission
    for r in results.values():
        assert r["class"] not in ("crashed", "hung"), r
        assert r["failed_checks"] == [], r
        assert r["checks"]["log_readable"]["ok"] is True
        assert r["checks"]["summary_matches_trace"]["ok"] is True
        if r["final_state"] == "Aborted":
            assert r["checks"]["arm_stopped"]["ok"] is True
            assert r["checks"]["abort_has_reason"]["ok"] is True
    (term,) = [r for r in results.values() if r["signal"] and r["signal"]["signal"] == "SIGTERM"]
    assert term["signals_sent"] and term["signals_sent"][0]["signal"] == "SIGTERM"
    if term["final_state"] == "Aborted":  # the signal came while the mission ran (it nearly always does)
        assert term["exit_code"] == 143 and term["class"] == "signal"
        assert "SIGTERM" in term["reason"]
    assert any(r["final_state"] == "Aborted" and r["class"] == "aborted" for r in results.values())
    summary = json.loads((fake_campaign["out"] / "summary.json").read_text())
    assert summary["missions"] == 4 and summary["gate"] == "pass"
    assert sum(summary["classes"].values()) == 4


def test_fake_campaign_resume_runs_nothing_again(fake_campaign) -> None:  # type: ignore[no-untyped-def]
    out = fake_campaign["out"]
    before = (out / "results.jsonl").read_text()
    proc = subprocess.run(
        [*fake_campaign["cmd"], "--resume"], check=False, capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    assert "4 already done, 0 to run" in proc.stderr
    assert (out / "results.jsonl").read_text() == before
    # Without --resume it refuses to mix campaigns in one folder.
    proc = subprocess.run(fake_campaign["cmd"], check=False, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2 and "--resume" in proc.stderr


def test_checks_fail_on_a_doctored_real_run(fake_campaign, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The checks on a real log, trace and summary pass; doctored copies of them fail."""
    from pickfsm.recording.log import read_log

    out = fake_campaign["out"]
    aborted = [r for r in fake_campaign["results"].values() if r["final_state"] == "Aborted"]
    assert aborted
    n = f"{aborted[0]['index']:04d}"
    trace = faults.read_trace(out / "traces" / f"{n}.jsonl")
    summary = json.loads((out / "summaries" / f"{n}.json").read_text())
    log = read_log(out / "logs" / f"{n}.mcap")
    commands, moving = log.messages("/arm/command"), log.messages("/arm/moving")
    assert faults.check_summary_vs_trace(summary, trace) == []
    assert faults.check_arm_stopped(trace, commands, moving) == []
    # A summary whose final state is not the trace's.
    assert faults.check_summary_vs_trace({**summary, "final_state": "Done"}, trace)
    # An abort with no stop command after it.
    t_abort = trace[-1]["t"]
    no_stop = [(t, m) for t, m in commands if not (m["kind"] == "stop" and t >= t_abort - 1e-6)]
    assert faults.check_arm_stopped(trace, no_stop, moving)
    # The log cut short: not readable whole.
    data = (out / "logs" / f"{n}.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert faults.check_log(cut, trace, summary)["readable"]
    assert faults.check_log(out / "logs" / f"{n}.mcap", trace, summary)["readable"] == []
    assert faults.check_log(out / "logs" / f"{n}.mcap", trace[:-1], summary)["matches"]
