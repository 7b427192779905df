"""The second end-effector: a rigid parallel gripper with finger position only, no proprioception."""

from __future__ import annotations

import numpy as np
import pytest

from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun, preflight
from pickfsm.proprioception.finger_position import FingerPositionContact, FingerPositionParams
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.types import ProprioBatch

from conftest import ROOT

CELL = ROOT / "configs" / "pybullet_cell.yaml"
RIGID = {"cell.backend.gripper": "rigid", "components.contact": {"name": "finger_position"}}


def _estimator() -> FingerPositionContact:
    model = GripperModel(
        area_m2=3e-4, k_a_n_per_m=800.0, r_y_m_per_rad=0.01, r_x_m_per_rad=0.04, x_open_m=0.04,
        inertia_kg_m2=1e-4, p2_kpa=20.0, closed_x_f_m=0.0008,
    )  # fmt: skip
    return FingerPositionContact(FingerPositionParams(), model)


def _batch(t: np.ndarray, x: np.ndarray) -> ProprioBatch:
    nan = np.full_like(t, np.nan)  # no pressures: the estimator must not need them
    return ProprioBatch(t, nan, nan, x)


def _closing(stop_at_m: float, noise_m: float = 2e-5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Fingers closing from 40 mm at 50 mm/s until stop_at_m, then at rest; 1 kHz, with encoder noise."""
    t = np.arange(0.0, 1.0, 0.001)
    x = np.maximum(0.04 - 0.05 * t, stop_at_m)
    return t, x + np.random.default_rng(seed).normal(0.0, noise_m, t.shape)


def _first_contact(est: FingerPositionContact, t: np.ndarray, x: np.ndarray) -> float | None:
    for i in range(0, len(t), 10):  # the supervisor reads 10 samples a tick
        r = est.update(_batch(t[i : i + 10], x[i : i + 10]))
        assert r.valid and np.isnan(r.f_g_n) and not r.contact_lost
        if r.contact:
            return float(r.stamp)
    return None


def test_contact_is_the_fingers_at_rest_while_open_and_never_in_free_motion():
    t, x = _closing(stop_at_m=0.005)
    stopped = (0.04 - 0.005) / 0.05
    first = _first_contact(_estimator(), t, x)
    # stall_s (30 ms) after the stop, less the last stall_travel_m (0.3 mm) of motion, 6 ms at 50 mm/s.
    assert first is not None and stopped + 0.02 <= first <= stopped + 0.04
    # Closing on nothing: the fingers meet and rest closed, which is no contact.
    assert _first_contact(_estimator(), *_closing(stop_at_m=0.0)) is None
    # Still moving all along: no contact, whatever the noise.
    t = np.arange(0.0, 0.6, 0.001)
    assert _first_contact(_estimator(), t, 0.04 - 0.05 * t + np.random.default_rng(1).normal(0, 2e-5, t.shape)) is None


def test_bad_samples_are_skipped_and_counted():
    est = _estimator()
    t = np.arange(0.0, 0.01, 0.001)
    x = np.full_like(t, 0.01)
    x[3] = np.nan
    r = est.update(_batch(t, x))
    assert r.valid and r.gap == 1
    r = est.update(_batch(t + 0.01, np.full_like(t, np.nan)))
    assert not r.valid and r.gap == 10


def _mission(**overrides):  # type: ignore[no-untyped-def]
    data = {
        "version": 1,
        "name": "rigid",
        "cell": str(CELL),
        "scenario": {"bolts": [{"category": "M8x40", "position_m": [0.50, 0.02], "yaw_rad": 0.4}]},
        "bins": {"m8": {"position_m": [0.60, 0.42, 0.0], "categories": ["M8x40"]}},
        "limits": {"max_sim_time_s": 120, "tick_s": 0.01},
    }
    return data, {**RIGID, **overrides}


def test_a_rigid_gripper_with_an_estimator_that_needs_pressures_is_refused(registry):
    data, sets = _mission()
    del sets["components.contact"]
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml", overrides=sets)
    problems = preflight(loaded)
    assert any("components.contact" in p and "finger_position" in p for p in problems), problems


@pytest.mark.slow
@pytest.mark.parametrize("failure", [None, "squeeze_out"])
def test_the_rigid_gripper_sorts_a_bolt_and_phase_2_says_what_it_cannot_check(registry, failure):
    data, sets = _mission()
    if failure:
        data["scenario"]["failures"] = [{"kind": failure, "attempt": 1}]
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml", overrides=sets)
    mission = MissionRun(loaded, seed=0)
    summary = mission.run()
    assert summary["final_state"] == "Done" and summary["correct_bin"] == 1
    reasons = {r.event: r.reason for r in mission.machine.trace}
    assert "no force sensing" in reasons["contact"]
    assert "no proprioception" in reasons["verified"]
    if failure:
        # The fingers close on through: phase 2 sees it from the finger position alone.
        assert summary["failures_detected"]["phase2"] == 1
        assert "without contact" in reasons["grasp_failed"]
