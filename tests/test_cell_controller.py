"""examples/cell_controller.py: pickfsm used as a library, with a backend, listeners and a safety thread of its own."""

from __future__ import annotations

import importlib.util
import io
import sys

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def cell_controller():
    spec = importlib.util.spec_from_file_location("cell_controller", ROOT / "examples" / "cell_controller.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["cell_controller"] = module  # dataclasses and pydantic resolve names through it
    spec.loader.exec_module(module)
    yield module
    del sys.modules["cell_controller"]


def test_the_sdk_cell_places_every_part_in_its_bin_and_the_display_shows_each_transition(cell_controller):
    out = io.StringIO()
    summary, run, _ = cell_controller.run_cell(seed=0, out=out)
    assert summary["final_state"] == "Done"
    assert summary["placed"] == summary["objects"] == 3
    assert summary["correct_bin"] == 3
    lines = out.getvalue().splitlines()
    assert len(lines) == len(run.machine.trace) == summary["transitions"]
    assert "--arrived--> AtGrasp" in out.getvalue()
    assert lines[-1].endswith("Select --none_left--> Done  (0 candidates, none feasible)")


def test_the_light_curtain_thread_aborts_the_run_and_the_arm_is_stopped(cell_controller):
    out = io.StringIO()
    summary, run, curtain = cell_controller.run_cell(seed=0, trip_after_s=5.0, out=out)
    assert summary["final_state"] == "Aborted"
    assert summary["abort_reason"] == "light curtain interrupted"
    last = run.machine.trace[-1]
    assert (last.event, last.target) == ("safety_stop", "Aborted")
    # The cell runs faster than real time, so the thread sees the clock late on a loaded machine;
    # from the moment it trips, the machine aborts at its next tick, not at the end of the move.
    assert curtain.tripped_at_s is not None and 5.0 <= curtain.tripped_at_s < 20.0
    assert curtain.tripped_at_s <= last.t <= curtain.tripped_at_s + 0.5
    assert not run.backend.sdk.busy()  # tripped while moving to the bin: the motion was stopped
    assert summary["placed"] < summary["objects"]


def test_main_prints_the_outcome_and_exits_1_when_the_curtain_trips(cell_controller, capsys):
    assert cell_controller.main(["--trip-after", "1.0"]) == 1
    assert capsys.readouterr().out.splitlines()[-1].startswith("Aborted: 0 of 3 placed")
