"""SIGTERM, SIGHUP and SIGINT stop `pickfsm run` safely, at start-up and mid-run.

Each test runs the real command in a subprocess (`python -m pickfsm`), the way
`timeout`, systemd and docker stop it: exit 128 + N, no traceback; mid-run the
machine aborts through the chart (the arm is stopped) and the trace, the
summary and the recording are all written.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pickfsm.recording.log import read_log

from conftest import CUBOID, M6, M8, ROOT, fake_mission

SIGNALS = [signal.SIGTERM, signal.SIGHUP, signal.SIGINT]


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "pickfsm", *args], cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def _long_mission(tmp_path: Path) -> Path:
    """A fake mission whose run outlasts the signals' delays: at a 10 ms tick the whole command
    ended within 0.9 s on a fast machine; at 2 ms its run alone takes over a second."""
    path = tmp_path / "long.yaml"
    objects = [M6, M8, CUBOID, {**M6, "position_m": [0.40, -0.12]}, {**M8, "position_m": [0.55, 0.12]}]
    limits = {"max_sim_time_s": 300, "tick_s": 0.002}
    path.write_text(yaml.safe_dump(fake_mission(objects, limits=limits)), encoding="utf-8")
    return path


def _wait_until_caught(pid: int, signum: int, timeout_s: float = 60.0) -> None:
    """Until the process has a handler for `signum` (Linux: SigCgt in /proc/PID/status)."""
    status = Path(f"/proc/{pid}/status")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            caught = next(line for line in status.read_text().splitlines() if line.startswith("SigCgt:"))
        except (OSError, StopIteration):
            return  # no /proc (or the process is gone): nothing to wait for
        if int(caught.split()[1], 16) >> (signum - 1) & 1:
            return
        time.sleep(0.005)


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
@pytest.mark.parametrize("delay_s", [0.3, 0.9])
def test_a_signal_during_start_up_exits_quietly(tmp_path, signum, delay_s):
    p = _start(["run", str(_long_mission(tmp_path)), "-q", "--summary", str(tmp_path / "s.json")])
    t0 = time.monotonic()
    # Before the interpreter has run pickfsm's first lines the signal has its default
    # action (a loaded machine can take longer than delay_s to get there): wait for it.
    _wait_until_caught(p.pid, signum)
    time.sleep(max(0.0, delay_s - (time.monotonic() - t0)))  # importing, reading and checking
    p.send_signal(signum)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signum, err
    assert "Traceback" not in err and "interrupted: stopped by" in err


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_a_signal_mid_run_stops_the_arm_and_writes_every_output(tmp_path, signum):
    record, trace, summary = tmp_path / "run.mcap", tmp_path / "t.jsonl", tmp_path / "s.json"
    p = _start(
        [
            "run",
            str(_long_mission(tmp_path)),
            "--log-format",
            "json",
            "--record",
            str(record),
            "--trace",
            str(trace),
            "--summary",
            str(summary),
        ]
    )
    assert p.stderr is not None
    while "Survey" not in p.stderr.readline():  # the run is under way
        assert p.poll() is None, "the mission ended before it could be stopped"
    p.send_signal(signum)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signum, err
    assert "Traceback" not in err and "the arm was stopped safely" in err
    s = json.loads(summary.read_text())
    assert s["final_state"] == "Aborted" and s["abort_reason"] == f"stopped by {signal.Signals(signum).name}" + (
        " (Ctrl-C)" if signum == signal.SIGINT else ""
    )
    lines = [json.loads(line) for line in trace.read_text().splitlines()]
    assert (lines[-1]["event"], lines[-1]["to"]) == ("interrupt", "Aborted") and len(lines) == s["transitions"]
    log = read_log(record)
    assert not log.truncated
    # The last command the arm got is a stop, sent when the machine aborted (a motion begun
    # in the same control period, before the signal was taken, may share its time stamp).
    t_abort = log.messages("/pickfsm/transition")[-1][0]
    t_last, last = log.messages("/arm/command")[-1]
    assert last["kind"] == "stop" and t_last >= t_abort - 1e-9
    assert log.messages("/pickfsm/summary")[-1][1]["final_state"] == "Aborted"


def test_a_second_signal_while_stopping_still_writes_the_outputs(tmp_path):
    summary = tmp_path / "s.json"
    p = _start(["run", str(_long_mission(tmp_path)), "--log-format", "json", "--summary", str(summary)])
    assert p.stderr is not None
    while "Survey" not in p.stderr.readline():
        assert p.poll() is None
    p.send_signal(signal.SIGTERM)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143 and "Traceback" not in err
    assert json.loads(summary.read_text())["final_state"] == "Aborted"


def test_once_the_command_is_done_a_late_signal_cannot_kill_the_interpreter():
    # Python puts the default handlers back while it tears down, and a library's thread
    # may take a signal: a late one would turn a safe stop into a death by signal.
    code = (
        "import signal, sys\nfrom pickfsm.entry import main\nsys.argv = ['pickfsm', '--version']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print([signal.getsignal(s) == signal.SIG_IGN for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.stdout.strip().splitlines()[-1] == "[True, True, True]", out.stderr


def test_a_signal_a_library_turned_into_its_own_error_still_exits_as_stopped(monkeypatch, tmp_path):
    """pydantic building a schema turns the Interrupted raised inside it into a SchemaError
    (seen with SIGHUP 0.9 s into start-up): the signal, not the error, ends the command."""
    from click.testing import CliRunner

    from pickfsm import cli
    from pickfsm.signals import StopSignals

    def starting_up(*args, **kwargs):
        StopSignals.install().received = signal.SIGHUP  # as the handler does, before it raises
        raise RuntimeError("Error building 'literal' validator: Interrupted: stopped by SIGHUP")

    monkeypatch.setattr(cli, "_run", starting_up)
    result = CliRunner().invoke(cli.main, ["run", str(_long_mission(tmp_path))])
    assert result.exit_code == 128 + signal.SIGHUP
    assert "interrupted: stopped by SIGHUP while starting up (RuntimeError); nothing was moved" in result.output
    assert result.exc_info is None or result.exc_info[0] is SystemExit

    def broken(*args, **kwargs):  # with no signal, an error stays an error
        raise RuntimeError("a real bug")

    monkeypatch.setattr(cli, "_run", broken)
    result = CliRunner().invoke(cli.main, ["run", str(_long_mission(tmp_path))])
    assert isinstance(result.exception, RuntimeError) and result.exit_code == 1
