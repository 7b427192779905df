"""The failure script both simulated worlds share (backends/failures.py) and the replay backend's entry."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter

from pickfsm.backends.failures import ArmFault, Displace, Failure, FailureScript, SqueezeOut

FAILURES = TypeAdapter(list[Failure])


def script(*failures: dict) -> FailureScript:
    return FailureScript(FAILURES.validate_python(list(failures)))


def test_each_failure_goes_to_the_handler_of_its_kind_and_fires_once():
    s = script(
        {"kind": "arm_fault", "at_s": 1.0},
        {"kind": "displace"},
        {"kind": "arm_fault", "at_s": 2.0},
        {"kind": "camera_dropout", "start_s": 0.0, "duration_s": 1.0},  # a window: no handler
    )
    offered: list[tuple[str, float]] = []
    now = {"t": 1.5}

    def on_arm_fault(f: ArmFault) -> bool:
        offered.append((f.kind, f.at_s))
        return now["t"] >= f.at_s

    handlers = {ArmFault: on_arm_fault}  # this world simulates no displace
    s.apply(handlers)
    assert offered == [("arm_fault", 1.0), ("arm_fault", 2.0)] and s.watch.fired == {0}
    offered.clear()
    now["t"] = 2.5
    s.apply(handlers)
    assert offered == [("arm_fault", 2.0)] and s.watch.fired == {0, 2}


def test_fire_first_takes_the_failures_of_the_current_attempt_in_order():
    s = script({"kind": "squeeze_out", "attempt": 2}, {"kind": "squeeze_out", "attempt": 1}, {"kind": "displace"})
    s.watch.grasp("M6")
    first = s.fire_first(SqueezeOut, "grasp")
    assert isinstance(first, SqueezeOut) and first.attempt == 1
    assert s.fire_first(SqueezeOut, "grasp") is None  # fired already; the other is for the second grasp
    s.watch.grasp("M6")
    assert s.fire_first(SqueezeOut, "grasp").attempt == 2
    assert s.fire_first(Displace, "grasp") is None  # not a grasp failure's kind
    assert s.watch.fired == {0, 1}


def test_a_device_error_raises_once_at_the_first_use_of_its_device_after_its_time():
    s = script({"kind": "device_error", "at_s": 1.0, "device": "gripper", "message": "valve stuck"})
    s.raise_if_due("gripper", 0.5)
    s.raise_if_due("arm", 1.5)
    with pytest.raises(RuntimeError, match="gripper: valve stuck"):
        s.raise_if_due("gripper", 1.5)
    s.raise_if_due("gripper", 2.0)
    assert s.pending_errors == {}


def test_windows_drop_frames_and_blank_readings_but_not_stamps():
    s = script(
        {"kind": "camera_dropout", "start_s": 1.0, "duration_s": 0.5},
        {"kind": "proprio_nan", "start_s": 0.2, "duration_s": 0.2},
    )
    assert [s.in_camera_dropout(t) for t in (0.9, 1.0, 1.49, 1.5)] == [False, True, True, False]
    samples = np.column_stack([np.arange(6) * 0.1, np.ones((6, 3))])
    s.blank_proprio(samples)
    assert samples[:, 0].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert np.isnan(samples[:, 1:]).all(axis=1).tolist() == [False, False, True, True, False, False]


def test_the_replay_backend_is_registered_and_refused_in_a_mission(registry):
    info = registry.get("backend", "replay")
    assert info.params.model_validate({}).exact is False
    assert info.preflight is not None
    problems = info.preflight(info.params.model_validate({}), type("Build", (), {"scenario": None})(), None)
    assert problems and "pickfsm replay" in problems[0]


def test_a_grasp_on_nothing_counts_once():
    from pickfsm.backends.failures import PhaseWatcher

    watch = PhaseWatcher()
    watch.grasp(None)  # closing on nothing (the part was squeezed out)
    watch.grasp("M6")
    second = SqueezeOut(kind="squeeze_out", attempt=2)
    assert watch.counts["grasp"] == {None: 2, "M6": 1}
    assert watch.is_attempt("grasp", second)
    assert watch.is_attempt("grasp", SqueezeOut(kind="squeeze_out", attempt=1, category="M6"))
