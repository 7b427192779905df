"""One structured log event per transition; a broken log sink never stops the cell."""

from __future__ import annotations

import io
import json

from pickfsm.log import make_logger, transition_listener

from conftest import M6, fake_mission


def test_one_json_event_per_transition_bound_to_the_mission(run_mission, registry):
    stream = io.StringIO()
    logged = []

    def sink(rec):  # type: ignore[no-untyped-def]
        logged.append(rec)

    out = run_mission(fake_mission([M6]), listeners=[sink])
    logger = make_logger(stream, fmt="json", mission="test")
    log = transition_listener(logger, out.run.chart)
    for rec in logged:
        log(rec)
    lines = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert len(lines) == len(out.trace)
    first = lines[0]
    assert first["msg"] == "transition" and first["mission"] == "test"
    assert (first["from"], first["to"], first["event"]) == ("Reset", "Survey", "arrived")
    assert first["state"] == "Cell.Survey" and "t" in first and "reason" in first
    grasp = next(line for line in lines if line["to"] == "Verify")
    assert grasp["state"] == "Cell.Grasp.Verify"


def test_a_failing_listener_is_recorded_and_the_mission_goes_on(run_mission):
    def broken(rec):  # type: ignore[no-untyped-def]
        raise OSError("disk full")

    out = run_mission(fake_mission([M6]), listeners=[broken])
    assert out.summary["final_state"] == "Done"
    errors = out.run.machine.listener_errors
    assert len(errors) == len(out.trace) and "disk full" in errors[0]
