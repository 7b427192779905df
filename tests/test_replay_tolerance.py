"""Replay compares within tolerances fitted to each quantity, at every proprio rate, up to the end of a
truncated log (recording/codec.py, replay.py, backends/replay)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_log_integrity as integrity
import yaml

from pickfsm.backends.replay import ReplayBackend
from pickfsm.recording import codec
from pickfsm.recording.log import ENVIRONMENT_KEYS, read_log
from pickfsm.recording.recorder import cpu_model
from pickfsm.replay import assert_log_replays, replay_log, same_reason, same_transition

from conftest import FAKE_CELL, M6, fake_mission

LOGS = Path(__file__).resolve().parent / "data" / "logs"


@pytest.fixture(scope="module")
def fresh(registry, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    """A mission recorded here and now (so on this CPU, with these libraries), to its lift at 3.69 s:
    five arm commands (the first a single-sample joint move) and a gripper close."""
    path = tmp_path_factory.mktemp("fresh") / "m6.mcap"
    recorder, summary = integrity.record(registry, path, data=fake_mission([M6], limits={"max_sim_time_s": 4}))
    assert summary["placed"] == 0 and recorder.error is None
    assert len(read_log(path).messages("/arm/command")) >= 4
    return path


def shifted(
    topic: str,
    field: str,
    delta: float,
    *,  # type: ignore[no-untyped-def]
    number: int | None = None,
    at: Any = None,
):
    """An edit for `integrity.rewrite_log`: `field` of the commands on `topic` (only the `number`th one if
    given; only the element `at` if given) moved by `delta`."""

    def edit(t: str, n: int, message: Any) -> Any:
        if t != topic or field not in message or (number is not None and n != number):
            return message
        value = np.asarray(message[field], dtype=float)
        if at is None:
            value = value + delta
        else:
            value[at] += delta
        return dict(message, **{field: value.tolist()})

    return edit


def perturbed(fresh: Path, tmp_path: Path, *edits: Any, metadata: Any = None) -> Path:
    def edit(topic: str, n: int, message: Any) -> Any:
        for e in edits:
            message = e(topic, n, message)
        return message

    return integrity.rewrite_log(fresh, tmp_path / "perturbed.mcap", edit, metadata=metadata)


# ----------------------------------------------------------------------- the tolerances


def test_a_log_replays_bit_for_bit_on_the_machine_that_recorded_it(registry, fresh):
    report = replay_log(fresh, registry, exact=True)
    assert report.identical, report.first_divergence
    assert report.largest_deviation is None and report.commands_checked >= 5


def test_commands_a_hair_off_replay_within_tolerance_and_diverge_exactly(registry, fresh, tmp_path):
    hair = [shifted("/arm/command", f, 1e-12) for f in ("t", "q", "qd")] + [
        shifted("/gripper/command", "force_n", 1e-12)
    ]
    path = perturbed(fresh, tmp_path, *hair)
    report = assert_log_replays(path, registry)
    assert "differs by 1.0e-12" in report.largest_deviation
    exact = replay_log(path, registry, exact=True)
    assert not exact.identical
    assert "/arm/command 1: different command: " in exact.first_divergence
    assert "differs by 1.0e-12" in exact.first_divergence
    assert integrity.invoke("replay", path).exit_code == 0
    result = integrity.invoke("replay", path, "--exact")
    assert result.exit_code == 1 and "DIVERGED, commands compared bit for bit" in result.stdout


@pytest.mark.parametrize(
    ("topic", "field", "at", "unit", "where"),
    [
        ("/arm/command", "q", (10, 2), "rad", "q (sample 10, joint z)"),
        ("/arm/command", "qd", (40, 0), "rad/s", "qd (sample 40, joint x)"),
        ("/arm/command", "t", (-1,), "s", "t (sample "),
        ("/gripper/command", "force_n", None, "N", "force_n differs"),
    ],
)
def test_a_change_that_matters_diverges_at_that_command(registry, fresh, tmp_path, topic, field, at, unit, where):
    number = 3 if topic == "/arm/command" else 1
    path = perturbed(fresh, tmp_path, shifted(topic, field, 1e-3, number=number, at=at))
    report = replay_log(path, registry)
    assert not report.identical
    assert f"{topic} {number}: different command: {where}" in report.first_divergence, report.first_divergence
    assert f"differs by 1.0e-03 {unit}" in report.first_divergence
    # Nothing else differs: the replayed transitions are the recorded ones.
    assert report.transitions_identical == report.recorded_transitions == report.replayed_transitions


def test_compare_command_field_by_field():
    traj = {
        "kind": "execute",
        "label": "a",
        "joint_names": ["x", "y"],
        "t": [0.0, 0.1],
        "q": [[0.0, 1.0], [0.5, float("nan")]],
        "qd": [[0.0, 0.0], [1.0, 0.0]],
    }
    assert codec.compare_command(traj, dict(traj), exact=True) == (None, None)  # NaN is the NaN it was
    problem, _ = codec.compare_command(traj, dict(traj, label="b"))
    assert problem == "label: expected 'a', got 'b'"
    problem, _ = codec.compare_command(traj, dict(traj, t=[0.0, 0.1, 0.2]))
    assert problem == "t: shape (3,), expected (2,)"
    problem, dev = codec.compare_command(traj, dict(traj, q=[[0.0, 1.0], [0.5, 2.0]]))
    assert problem.startswith("q (sample 1, joint y) differs by inf rad") and dev.field == "q"  # NaN vs 2.0
    close = {"kind": "close", "force_n": 4.0}
    assert codec.same_command(close, {"kind": "close", "force_n": 4.0 + 5e-7})
    assert not codec.same_command(close, {"kind": "close", "force_n": 4.0 + 5e-7}, exact=True)
    assert not codec.same_command(close, {"kind": "close", "force_n": 4.001})


def test_reasons_agree_when_only_the_last_printed_digit_of_a_decimal_moved():
    assert same_reason("F_g 0.83 N > σ 0.8 N", "F_g 0.84 N > σ 0.8 N")
    assert same_reason("ΔF_g(3T) = -0.00 N", "ΔF_g(3T) = 0.00 N")
    assert same_reason("mu 1.25e-05", "mu 1.26e-05")
    assert not same_reason("F_g 0.83 N > σ 0.8 N", "F_g 0.85 N > σ 0.8 N")
    assert not same_reason("#0 M6 (score 0.90) of 1 feasible", "#1 M6 (score 0.90) of 1 feasible")  # integers exact
    assert not same_reason("#0 M6 (score 0.90)", "#0 M8 (score 0.90)")
    assert not same_reason("moved 2 px", "moved 3 px")
    assert not same_reason("F_g 0.83 N", "F_g 0.83 kN")


def test_transition_times_agree_within_a_rounding_step():
    a = {"t": 3.38, "from": "Close", "to": "Verify", "event": "contact", "reason": "F_g 1.04 N", "via": "Close"}
    assert same_transition(a, dict(a, t=3.380001))
    assert not same_transition(a, dict(a, t=3.380001), exact=True)
    assert not same_transition(a, dict(a, t=3.39))
    assert not same_transition(a, dict(a, via="Grasp"))


# ----------------------------------------------------------------------- where the log was recorded


def test_inspect_shows_the_recording_machine(registry, fresh, tmp_path):
    info = json.loads(integrity.invoke("inspect", fresh, "--json").stdout)
    assert info["environment"]["cpu"] == cpu_model()
    assert {"platform", "python", "lib.numpy", "lib.pin"} <= set(info["environment"])
    text = integrity.invoke("inspect", fresh).stdout
    assert f"recorded on: {cpu_model()}, " in text and "numpy " in text

    # A log from before the machine was recorded (as the first shipped logs were).
    def unsaid(meta: dict[str, str]) -> dict[str, str]:
        return {k: v for k, v in meta.items() if k not in ENVIRONMENT_KEYS and not k.startswith("lib.")}

    old_log = perturbed(fresh, tmp_path, metadata=unsaid)
    old = integrity.invoke("inspect", old_log)
    assert old.exit_code == 0 and "recorded on: not recorded in this log" in old.stdout
    assert replay_log(fresh, registry).environment_known
    assert not replay_log(old_log, registry).environment_known


def test_a_divergence_on_another_machine_says_so(registry, fresh, tmp_path):
    def elsewhere(meta: dict[str, str]) -> dict[str, str]:
        return dict(meta, cpu="Imaginary CPU 9000", **{"lib.numpy": "0.0.1"})

    path = perturbed(fresh, tmp_path, shifted("/arm/command", "q", 1e-3, number=2, at=(5, 0)), metadata=elsewhere)
    report = replay_log(path, registry)
    assert not report.identical
    assert f"cpu: recorded with Imaginary CPU 9000, replayed with {cpu_model()}" in report.environment_changes
    assert any(c.startswith("numpy: recorded with 0.0.1, replayed with ") for c in report.environment_changes)
    result = integrity.invoke("replay", path)
    assert result.exit_code == 1
    assert "recorded on another machine: cpu: recorded with Imaginary CPU 9000" in result.stdout
    # Where it replays identically, the machine is not worth a line.
    same = perturbed(fresh, tmp_path, metadata=elsewhere)
    assert "recorded on another machine" not in integrity.invoke("replay", same).stdout


# ----------------------------------------------------------------------- every proprio rate


def _make_logs():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("make_logs", LOGS / "make_logs.py")
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def _cell_at(tmp_path: Path, rate_hz: int) -> str:
    cell = yaml.safe_load(FAKE_CELL.read_text(encoding="utf-8"))
    cell["backend"]["proprio_rate_hz"] = rate_hz
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump(cell), encoding="utf-8")
    return str(tmp_path / "cell.yaml")


@pytest.mark.parametrize("rate_hz", [1000, 2000, 5000, 10000, 20000])
def test_every_read_replays_the_recorded_batch_at_every_proprio_rate(registry, tmp_path, rate_hz):
    path = tmp_path / "rate.mcap"
    integrity.record(registry, path, data=dict(integrity.SHORT, cell=_cell_at(tmp_path, rate_hz)))
    report = replay_log(path, registry, exact=True)
    assert report.identical, report.first_divergence
    # Each read gets the batch the recorded read got: no sample twice (a sample a hair past a tick used to
    # be served again by the next read, at every rate), none lost.
    log = read_log(path)
    backend = ReplayBackend(log)
    ticks = {codec.ns(m["t"]): m["t"] for _, m in log.messages("/clock")}
    for t, recorded in log.messages("/proprio"):
        backend.t = ticks[codec.ns(t)]  # the tick time itself, as the replay clock gives it
        assert backend.proprio.read().stamp.tolist() == recorded["t"]


def test_the_false_divergence_at_5_khz_is_gone(registry, tmp_path):
    # The shipped failures mission up to its second grasp, which replayed as "F_g 1.12 N" instead of 1.08.
    data = _make_logs().mission("fake_failures")
    data["cell"] = _cell_at(tmp_path, 5000)
    data["limits"]["max_sim_time_s"] = 9
    integrity.record(registry, tmp_path / "5khz.mcap", data=data)
    report = replay_log(tmp_path / "5khz.mcap", registry, exact=True)
    assert report.identical and report.recorded_transitions >= 16, report.first_divergence


# ----------------------------------------------------------------------- truncated logs


def _cut(path: Path, fraction: float, to: Path) -> Path:
    data = path.read_bytes()
    to.write_bytes(data[: int(len(data) * fraction)])
    return to


def test_a_truncated_log_is_identical_up_to_where_it_ends(fresh, tmp_path):
    cut = _cut(fresh, 0.6, tmp_path / "cut.mcap")
    result = integrity.invoke("replay", cut)
    assert result.exit_code == 0, result.output
    first = result.stdout.splitlines()[0]
    assert "identical up to the end of the truncated log (t=" in first
    n = int(first.split("transitions replayed (")[1].split(" recorded")[0])
    assert "the log is truncated at t=" in result.stdout and f"{n} of its {n} transitions up to there" in result.stdout
    info = json.loads(integrity.invoke("replay", cut, "--json").stdout)
    assert info["truncated"] and 0 < info["truncated_at_s"] < read_log(fresh).duration_s


def test_a_truncated_log_that_diverged_before_its_end_says_where(registry, fresh, tmp_path):
    path = perturbed(fresh, tmp_path, shifted("/arm/command", "q", 1e-3, number=2, at=(3, 1)))
    cut = _cut(path, 0.6, tmp_path / "cut.mcap")
    result = integrity.invoke("replay", cut)
    assert result.exit_code == 1
    assert "DIVERGED before the end of the truncated log (t=" in result.stdout
    assert "/arm/command 2: different command: q (sample 3, joint y)" in result.stdout
    # A change recorded after the cut is not in the log any more: up to the cut, all is identical.
    late = perturbed(fresh, tmp_path, shifted("/arm/command", "q", 1e-3, number=4, at=(3, 1)))
    report = replay_log(_cut(late, 0.5, tmp_path / "late.mcap"), registry)
    assert report.truncated and report.identical, report.first_divergence
    assert report.truncated_at_s < read_log(fresh).messages("/arm/command")[3][0]
