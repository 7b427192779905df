"""Recording a mission's proprioception to .npz and drawing it like seed 000 Figure 10
(src/pickfsm/proprioception/proprio_log.py, plot.py, cli.py)."""

from __future__ import annotations

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.proprioception import register
from pickfsm.proprioception.cli import plot_proprio as plot_command
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.proprioception.plot import PlotError, nice_ticks, plot_data, plot_proprio, render_opencv
from pickfsm.proprioception.proprio_log import FORMAT, ProprioLog, ProprioLogError, ProprioRecorder, load_proprio_log
from pickfsm.registry import load_registry
from pickfsm.types import ProprioBatch

from conftest import CUBOID, M6, ROOT, fake_mission


@pytest.fixture(scope="module")
def registry_with_observer():  # noqa: ANN201
    reg = load_registry(plugins=False)
    if "momentum_observer" not in reg.names("contact_estimator"):
        register(reg)
    return reg


def recorded_run(registry, estimator: str, failures=None, objects=None, attach: bool = True):  # noqa: ANN001, ANN201
    data = fake_mission(objects or [M6], failures or [], components={"contact": {"name": estimator}})
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "mission.yaml")
    run = MissionRun(loaded, seed=0)
    rec = ProprioRecorder()
    if attach:
        rec.attach(run)
    summary = run.run(on_tick=rec.on_tick)
    return run, rec, summary


@pytest.fixture(scope="module")
def slip_run(registry_with_observer):  # noqa: ANN201
    # The cuboid needs 6 N; the first grasp at 4 N slips when lifted (a phase-3 loss), the retry holds.
    return recorded_run(registry_with_observer, "momentum_observer", objects=[CUBOID])


# ----------------------------------------------------------------------- recording


def test_the_recorder_keeps_every_sample_tick_and_transition(slip_run, tmp_path):
    run, rec, summary = slip_run
    assert summary["final_state"] == "Done"
    path = rec.save(tmp_path / "run.npz")
    log = load_proprio_log(path)
    ticks = run.ticks
    assert len(log.tick_t) == ticks and log.tick_t[-1] == pytest.approx(run.machine.now)
    assert len(log) == log.read_end[-1] == log.tick_read_end[-1]
    assert np.all(np.diff(log.stamp) > 0)  # the fake sensor's 1 kHz stream, nothing lost
    assert len(log) == pytest.approx(run.machine.now * 1000, abs=20)
    finite = np.isfinite(log.p1_kpa) & np.isfinite(log.x_f_m)
    assert np.isfinite(log.f_g_n[finite]).all()  # the estimator's own F_g at every sample
    # the per-tick readings are the ones the states decided on
    assert log.contact["f_g_n"][-1] == pytest.approx(run.machine.context["contact"].f_g_n)
    assert log.contact["contact"].any() and log.contact["contact_lost"].any()
    # transitions = the machine's trace; states per tick
    assert [str(e) for e in log.transitions["event"]] == [r.event for r in run.machine.trace]
    states = set(log.tick_states())
    assert {"Close", "Verify", "Release"} <= states
    assert any("HoldMonitor" in s for s in states)
    assert log.meta["sigma_n"] == 0.8 and log.meta["estimator"] == "MomentumObserverEstimator"
    assert log.meta["mission"] == "test" and "first_tick_missed" not in log.meta


def test_the_recorded_forces_are_the_ones_that_raised_the_loss(slip_run):
    run, rec, _ = slip_run
    log = rec.to_log()
    lost = next(r for r in run.machine.trace if r.event == "contact_lost")
    data = plot_data(log)
    # eq. 12 recomputed from the recorded per-sample F_g fires just before the transition
    assert any(lost.t - 0.011 <= t <= lost.t + 1e-9 for t in data.loss_t)


def test_batches_round_trip(slip_run):
    _, rec, _ = slip_run
    log = rec.to_log()
    batches = log.batches()
    assert sum(len(b) for b in batches) == len(log)
    np.testing.assert_array_equal(np.concatenate([b.stamp for b in batches]), log.stamp)


def test_attach_wraps_and_detach_restores(registry_with_observer):
    data = fake_mission([M6], [])
    loaded = mission_from_data(data, registry_with_observer, path=ROOT / "tests" / "mission.yaml")
    run = MissionRun(loaded, seed=0)
    rec = ProprioRecorder()
    rec.attach(run)
    assert "read" in vars(run.services.proprio) and "forces" in vars(run.services.contact)
    rec.detach()
    assert "read" not in vars(run.services.proprio) and "forces" not in vars(run.services.contact)
    run.backend.close()


def test_on_tick_alone_attaches_and_says_the_first_tick_is_missing(registry_with_observer):
    run, rec, summary = recorded_run(registry_with_observer, "quasistatic", attach=False)
    log = rec.to_log()
    assert log.meta["first_tick_missed"] is True
    assert len(log.tick_t) == run.ticks
    assert 0 < len(log) < run.machine.now * 1000 + 5
    assert log.meta["estimator"] == "QuasiStaticContactEstimator"


def test_nan_samples_are_recorded_as_nan(registry_with_observer, tmp_path):
    failures = [{"kind": "proprio_nan", "start_s": 2.0, "duration_s": 0.05}]
    run, rec, summary = recorded_run(registry_with_observer, "momentum_observer", failures=failures)
    log = load_proprio_log(rec.save(tmp_path / "nan.npz"))
    gap = (log.stamp >= 2.0) & (log.stamp < 2.05)
    assert np.isnan(log.p1_kpa[gap]).all() and np.isnan(log.f_g_n[gap]).all()
    assert log.contact["gap"].sum() >= gap.sum()
    assert summary["final_state"] == "Done"


@pytest.mark.parametrize("content, message", [(b"not a zip", "not a .npz"), (None, "no such file")])
def test_bad_logs_are_refused(tmp_path, content, message):
    p = tmp_path / "x.npz"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(ProprioLogError, match=message):
        load_proprio_log(p)


def test_a_npz_that_is_not_a_proprio_log_is_refused(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, a=np.zeros(3))
    with pytest.raises(ProprioLogError, match=FORMAT):
        load_proprio_log(p)


# ----------------------------------------------------------------------- plotting


def synthetic_log() -> ProprioLog:
    rec = ProprioRecorder()
    rec.meta.update({"sigma_n": 0.8, "delta_n": 0.75, "k": 3, "mission": "synthetic"})
    t = np.arange(1, 3001) * 1e-3
    f = np.where((t > 1.0) & (t < 2.0), 4.0, 0.0)
    x = np.where(t < 1.0, 0.04 - 0.024 * t, 0.016)
    p1 = GripperModel().p1_for(f, x, np.full(len(t), 20.0))  # the static balance of the default model
    for i in range(0, 3000, 10):
        s = slice(i, i + 10)
        rec.record_batch(ProprioBatch(t[s], p1[s], np.full(10, 20.0), x[s]), forces=f[s])
        state = "Close" if t[i] < 1.0 else ("HoldMonitor|Lift" if t[i] < 2.0 else "Relocate")
        rec.record_tick(t[i + 9], (state,), None)
    return rec.to_log()


def test_plot_data_states_events_and_range():
    log = synthetic_log()
    data = plot_data(log)
    assert [s[2] for s in data.states] == ["Close", "HoldMonitor|Lift", "Relocate"]
    assert data.states[0][0] == pytest.approx(0.001) and data.states[-1][1] == pytest.approx(3.0)
    assert data.sigma_n == 0.8 and data.title == "synthetic"
    assert len(data.loss_t) >= 1 and data.loss_t[0] == pytest.approx(2.0, abs=1e-3)  # 4 N -> 0 at t = 2 s
    cut = plot_data(log, (1.5, 2.5))
    assert cut.t[0] >= 1.5 and cut.t[-1] <= 2.5
    assert [s[2] for s in cut.states] == ["HoldMonitor|Lift", "Relocate"]
    with pytest.raises(PlotError, match="no samples between"):
        plot_data(log, (10.0, 11.0))


def test_opencv_rendering_draws_every_panel():
    img = render_opencv(plot_data(synthetic_log()), (1000, 800))
    assert img.shape == (800, 1000, 3) and img.dtype == np.uint8
    dark = img.sum(axis=2) < 200
    rows = np.flatnonzero(dark.any(axis=1))
    assert rows.min() < 100 and rows.max() > 650  # from the title down to the time axis
    # something other than white in each third of the height (the three curve panels)
    for band in np.array_split(np.arange(60, 600), 3):
        assert (img[band].std(axis=2) > 20).any()


def test_plot_writes_a_png(tmp_path):
    out = plot_proprio(synthetic_log(), tmp_path / "f.png", renderer="opencv", size=(900, 700))
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (700, 900, 3)
    with pytest.raises(PlotError, match="png"):
        plot_proprio(synthetic_log(), tmp_path / "f.svg", renderer="opencv")


def test_a_log_without_forces_is_replayed_through_an_estimator():
    log = synthetic_log()
    log.f_g_n = np.full(len(log), np.nan)
    data = plot_data(log)  # replayed with the momentum observer
    assert np.isfinite(data.f).all()
    assert data.f[-1] == pytest.approx(0.0, abs=1e-6)
    held = (data.t > 1.2) & (data.t < 2.0)
    assert np.abs(data.f[held] - 4.0).max() < 1e-3


def test_nice_ticks():
    assert nice_ticks(0.0, 10.0).tolist() == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    ticks = nice_ticks(-1.37, 4.2)
    assert ticks.tolist() == [0.0, 2.0, 4.0]  # steps of 1, 2, 2.5 or 5 times a power of ten, inside the range


def test_mission_plot_end_to_end(slip_run, tmp_path):
    _, rec, _ = slip_run
    log_path = rec.save(tmp_path / "run.npz")
    group = click.Group("plot")
    group.add_command(plot_command)
    out = tmp_path / "run.png"
    r = CliRunner().invoke(group, ["proprio", str(log_path), "--out", str(out), "--t0", "1", "--size", "1200x900"])
    assert r.exit_code == 0, r.output
    assert cv2.imread(str(out)).shape == (900, 1200, 3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing.npz", "--out", "x.png"], "no such file"),
        (["LOG", "--out", "x.png", "--size", "big"], "expected WxH"),
        (["LOG", "--out", "x.png", "--t0", "2", "--t1", "1"], "must be after"),
        (["LOG", "--out", "x.png", "--t0", "100"], "no samples between"),
    ],
)
def test_plot_command_bad_input_is_exit_2(tmp_path, args, message):
    log_path = synthetic_log().save(tmp_path / "log.npz")
    args = [str(log_path) if a == "LOG" else (str(tmp_path / a) if a.endswith(".png") else a) for a in args]
    group = click.Group("plot")
    group.add_command(plot_command)
    r = CliRunner().invoke(group, ["proprio", *args])
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output
