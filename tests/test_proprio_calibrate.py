"""σ = μ_max + ε_safe from free open/close motions, and `pickfsm calibrate contact`
(src/pickfsm/proprioception/calibrate.py, cli.py)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import click
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import mission_from_data
from pickfsm.proprioception.calibrate import (
    CalibrationError,
    calibrate_contact,
    estimator_params,
    free_motion_mask,
    record_free_motions,
    write_contact_params,
)
from pickfsm.proprioception.cli import calibrate_contact as calibrate_command
from pickfsm.proprioception.gripper_model import KPA, GripperModel
from pickfsm.proprioception.observer import MomentumObserverParams
from pickfsm.proprioception.proprio_log import ProprioRecorder, load_proprio_log
from pickfsm.types import ProprioBatch

ROOT = Path(__file__).resolve().parents[1]
FAKE_CELL = ROOT / "configs" / "fake_cell.yaml"
PYBULLET_CELL = ROOT / "configs" / "pybullet_cell.yaml"
MODEL = GripperModel(inertia_kg_m2=1.6e-4)


def fake_backend(registry, seed: int = 0):  # noqa: ANN001, ANN201
    data = {
        "version": 1,
        "name": "cal",
        "cell": str(FAKE_CELL),
        "scenario": {"objects": [{"category": "M6", "position_m": [0.45, -0.3]}]},
        "bins": {"b": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]}},
    }
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "cal.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), seed)
    return loaded, loaded.backend.info.factory(loaded.backend.params, build)


def synthetic_free_log(damping: float, *, seconds: float = 3.0, rate: float = 1000.0, sigma_x: float = 0.0):  # noqa: ANN201 - a ProprioLog
    """The model gripper driven open and closed by a pressure wave, with viscous drag, no contact."""
    m = MODEL
    c_p, c_th = m.area_m2 * KPA * m.r_y_m_per_rad, m.k_a_n_per_m * m.r_y_m_per_rad**2
    d = damping * m.r_x_m_per_rad**2
    n, sub = int(seconds * rate), 40
    h = 1.0 / rate / sub
    th, thd, t = 0.5, 0.0, 0.0
    stamp, p1, x = np.empty(n), np.empty(n), np.empty(n)
    dp = lambda t: 13.33 + 9.0 * math.sin(2 * math.pi * 1.2 * t)  # noqa: E731 - θ between ~0.15 and ~0.85 rad
    for i in range(n):
        for _ in range(sub):
            thd += (c_p * dp(t) - c_th * th - d * thd) / m.inertia_kg_m2 * h
            th += thd * h
            t += h
        stamp[i], p1[i], x[i] = t, 20.0 + dp(t), m.x_open_m - m.r_x_m_per_rad * th
    rng = np.random.default_rng(0)
    x = x + rng.normal(0, sigma_x, n)
    rec = ProprioRecorder()
    for i in range(0, n, 10):
        rec.record_batch(
            ProprioBatch(stamp[i : i + 10], p1[i : i + 10], np.full(len(stamp[i : i + 10]), 20.0), x[i : i + 10])
        )
    return rec.to_log()


# ----------------------------------------------------------------------- μ_max, σ, damping


def test_free_motion_mask_leaves_out_both_stops():
    x = np.array([0.04, 0.0395, 0.0389, 0.02, 0.0019, 0.0017, 0.0, np.nan])
    assert free_motion_mask(x, MODEL).tolist() == [False, False, True, True, True, False, False, False]


def test_free_motion_mask_also_leaves_out_the_moments_after_a_stop():
    t = np.arange(10) * 0.01
    x = np.array([0.04, 0.04, 0.03, 0.03, 0.03, 0.02, 0.0, 0.01, 0.01, 0.01])
    mask = free_motion_mask(x, MODEL, 1e-3, t, stop_memory_s=0.025)
    assert mask.tolist() == [False, False, False, False, True, True, False, False, False, True]


def test_sigma_is_mu_max_plus_the_margin_on_the_fake_cell(registry):
    loaded, backend = fake_backend(registry)
    try:
        log = record_free_motions(backend, loaded.config.cell.gripper, cycles=3)
    finally:
        backend.close()
    assert log.meta["kind"] == "free_motions"
    assert set(log.tick_states()) == {"free_open", "free_close"}
    x = log.x_f_m
    assert x.min() <= loaded.config.cell.gripper.closed_x_f_m and x.max() >= loaded.config.cell.gripper.x_open_m - 1e-3
    for name in ("quasistatic", "momentum_observer"):
        cal = calibrate_contact(log, loaded.config.cell.gripper, name, margin_n=0.2)
        assert cal.samples > 100
        assert 0 < cal.mu_max_n < 0.8  # the paper's σ = 0.8 N covers the fake gripper's free motion
        assert cal.sigma_n == pytest.approx(cal.mu_max_n + 0.2, abs=1e-3)
        assert abs(cal.f_at_max_n) == pytest.approx(cal.mu_max_n)


def test_damping_is_fitted_from_free_motions_and_lowers_mu_max():
    log = synthetic_free_log(damping=2.0, sigma_x=2e-5)
    params = MomentumObserverParams()
    cal = calibrate_contact(log, MODEL, "momentum_observer", params, margin_n=0.1)
    assert cal.damping_n_s_per_m == pytest.approx(2.0, rel=0.05)
    assert cal.mu_max_without_damping_n > cal.mu_max_n + 0.1  # the drag, not the noise, set μ_max
    no_fit = calibrate_contact(log, MODEL, "momentum_observer", params, margin_n=0.1, fit_damping=False)
    assert no_fit.damping_n_s_per_m is None
    assert no_fit.mu_max_n == pytest.approx(cal.mu_max_without_damping_n)
    quasi = calibrate_contact(log, MODEL, "quasistatic", margin_n=0.1)
    assert quasi.damping_n_s_per_m is None


def test_no_drag_fits_no_damping():
    cal = calibrate_contact(synthetic_free_log(damping=0.0), MODEL, "momentum_observer", margin_n=0.1)
    assert cal.damping_n_s_per_m == pytest.approx(0.0, abs=0.02)
    assert cal.mu_max_n < 0.01  # the model is exact: nothing but discretisation error


def test_a_log_of_fingers_that_never_moved_is_refused():
    rec = ProprioRecorder()
    n = 500
    rec.record_batch(ProprioBatch(np.arange(1, n + 1) * 1e-3, np.zeros(n), np.full(n, 20.0), np.full(n, 0.04)))
    with pytest.raises(CalibrationError, match="did not open and close"):
        calibrate_contact(rec.to_log(), MODEL, "quasistatic")


def test_bad_margin_and_estimator_are_refused():
    log = synthetic_free_log(0.0, seconds=1.0)
    with pytest.raises(CalibrationError):
        calibrate_contact(log, MODEL, "quasistatic", margin_n=-0.1)
    with pytest.raises(CalibrationError):
        estimator_params("kalman", {})


def test_estimator_params_keep_only_the_fields_it_takes():
    p = estimator_params("quasistatic", {"name": "x", "sigma_n": 0.5, "k_o_per_s": 100.0})
    assert p.sigma_n == 0.5 and not hasattr(p, "k_o_per_s")
    q = estimator_params("momentum_observer", {"sigma_n": 0.5, "k_o_per_s": 100.0})
    assert q.k_o_per_s == 100.0


@pytest.mark.slow
def test_the_pybullet_cell_calibrates_both_estimators(registry):
    from pickfsm.proprioception.workflow import PLACEHOLDER_BIN, PLACEHOLDER_SCENARIOS

    data = {
        "version": 1,
        "name": "cal",
        "cell": str(PYBULLET_CELL),
        "scenario": PLACEHOLDER_SCENARIOS["pybullet"],
        "bins": {"calibration": PLACEHOLDER_BIN},
    }
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "cal.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), 0)
    backend = loaded.backend.info.factory(loaded.backend.params, build)
    try:
        log = record_free_motions(backend, loaded.config.cell.gripper, cycles=3)
    finally:
        backend.close()
    model = loaded.config.cell.gripper
    quasi = calibrate_contact(log, model, "quasistatic", margin_n=0.15)
    obs = calibrate_contact(log, model, "momentum_observer", margin_n=0.15)
    # the simulated fingers have 2 N·s/m of drag the model does not know
    assert obs.damping_n_s_per_m == pytest.approx(2.0, rel=0.15)
    assert obs.mu_max_n < quasi.mu_max_n
    assert quasi.sigma_n <= 0.95 and obs.sigma_n <= 0.8


# ----------------------------------------------------------------------- writing the cell file


FLOW = """# a cell
version: 1
name: c
backend: {name: fake}
gripper:
  x_open_m: 0.04   # open
components:                             # defaults
  detector: {name: fake}
  contact: {name: quasistatic, sigma_n: 0.8, delta_n: 0.75, k: 3}   # eq. 11-12
  planner: {name: gantry}
"""

BLOCK = """version: 1
name: c
backend: {name: fake}
components:
  contact:
    name: momentum_observer
    sigma_n: 0.8   # paper
    k: 3
  planner: {name: gantry}
# end
"""


def test_write_keeps_a_flow_style_entry_and_its_comments(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text(FLOW)
    assert write_contact_params(p, {"sigma_n": 0.62})
    text = p.read_text()
    assert "  contact: {name: quasistatic, sigma_n: 0.62, delta_n: 0.75, k: 3}   # eq. 11-12\n" in text
    assert text.replace("sigma_n: 0.62", "sigma_n: 0.8") == FLOW


def test_write_keeps_a_block_entry_and_adds_a_missing_key(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text(BLOCK)
    assert write_contact_params(p, {"sigma_n": 0.5, "damping_n_s_per_m": 1.97})
    data = yaml.safe_load(p.read_text())
    assert data["components"]["contact"] == {
        "name": "momentum_observer",
        "sigma_n": 0.5,
        "k": 3,
        "damping_n_s_per_m": 1.97,
    }
    text = p.read_text()
    assert "    sigma_n: 0.5   # paper\n" in text and text.endswith("# end\n")


def test_write_adds_a_contact_entry_when_there_is_none(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text(FLOW.replace("  contact: {name: quasistatic, sigma_n: 0.8, delta_n: 0.75, k: 3}   # eq. 11-12\n", ""))
    assert write_contact_params(p, {"sigma_n": 0.7})
    assert yaml.safe_load(p.read_text())["components"]["contact"] == {"name": "quasistatic", "sigma_n": 0.7}
    assert "# a cell" in p.read_text()


def test_write_falls_back_to_a_plain_dump_for_other_layouts(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text("# c\nversion: 1\nname: c\nbackend: {name: fake}\ncomponents: {contact: {name: quasistatic}}\n")
    assert write_contact_params(p, {"sigma_n": 0.7}) is False  # comments lost, values kept
    assert yaml.safe_load(p.read_text())["components"]["contact"] == {"name": "quasistatic", "sigma_n": 0.7}


def test_write_refuses_what_is_not_a_cell(tmp_path):
    p = tmp_path / "cell.yaml"
    p.write_text("- a list\n")
    with pytest.raises(CalibrationError):
        write_contact_params(p, {"sigma_n": 0.7})
    with pytest.raises(CalibrationError):
        write_contact_params(tmp_path / "missing.yaml", {"sigma_n": 0.7})


# ----------------------------------------------------------------------- the command


def cli() -> click.Group:
    group = click.Group("calibrate")
    group.add_command(calibrate_command)
    return group


def test_command_calibrates_writes_and_reads_back_its_log(tmp_path):
    cell = tmp_path / "fake_cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    before = cell.read_text()
    log = tmp_path / "free.npz"
    r = CliRunner().invoke(cli(), ["contact", str(cell), "--cycles", "2", "--save-log", str(log), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["estimator"] == "quasistatic" and out["sigma_n"] == pytest.approx(out["mu_max_n"] + 0.15, abs=1e-3)
    assert load_proprio_log(log).meta["kind"] == "free_motions"
    assert cell.read_text() == before  # no --write, no change
    r = CliRunner().invoke(cli(), ["contact", str(cell), "--from-log", str(log), "--write", "--margin-n", "0.1"])
    assert r.exit_code == 0, r.output
    sigma = yaml.safe_load(cell.read_text())["components"]["contact"]["sigma_n"]
    assert sigma == pytest.approx(out["mu_max_n"] + 0.1, abs=1e-3)
    assert "comments could not be kept" not in r.output
    assert cell.read_text().startswith("# A fake cell")


def test_command_on_a_mission_writes_into_its_cell(tmp_path):
    cell = tmp_path / "fake_cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    mission = tmp_path / "m.yaml"
    mission.write_text(
        yaml.safe_dump(
            {
                "version": 1,
                "name": "m",
                "cell": "fake_cell.yaml",
                "scenario": {"objects": [{"category": "M6", "position_m": [0.42, 0.02]}]},
                "components": {"contact": {"name": "quasistatic", "sigma_n": 0.9}},
                "bins": {"b": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]}},
            }
        )
    )
    r = CliRunner().invoke(cli(), ["contact", str(mission), "--cycles", "1", "--write"])
    assert r.exit_code == 0, r.output
    assert "overrides the cell's" in r.output
    assert yaml.safe_load(cell.read_text())["components"]["contact"]["sigma_n"] < 0.8


def test_command_refuses_to_write_another_estimators_sigma(tmp_path):
    cell = tmp_path / "fake_cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    r = CliRunner().invoke(cli(), ["contact", str(cell), "--estimator", "momentum_observer", "--write"])
    assert r.exit_code == 2
    assert "uses the 'quasistatic' contact estimator" in r.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["nope.yaml"], "no such file"),
        ([str(FAKE_CELL), "--cycles", "0"], "at least 1"),
        ([str(FAKE_CELL), "--margin-n", "-1"], "--margin-n must be at least 0"),
        ([str(FAKE_CELL), "--from-log", "missing.npz"], "no such file"),
        ([str(FAKE_CELL), "--from-log", "a.npz", "--save-log", "b.npz"], "give one of the two"),
        ([str(FAKE_CELL), "--save-log", "/dev/null/free.npz"], "--save-log /dev/null/free.npz"),
        ([str(FAKE_CELL), "--save-log", "missing_folder/free.npz"], "does not exist"),
    ],
)
def test_command_bad_input_is_one_line_and_exit_2(args, message):
    r = CliRunner().invoke(cli(), ["contact", *args])
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output


def test_command_refuses_a_file_that_is_neither_mission_nor_cell(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("name: x\n")
    r = CliRunner().invoke(cli(), ["contact", str(p)])
    assert r.exit_code == 2 and "neither a mission" in r.output
