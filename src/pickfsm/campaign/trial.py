"""One trial of a campaign: a mission run in a fresh cell, turned into one row of results.

`run_trial` is the function every executor runs (a local process pool or a Ray
task): it takes a picklable `TrialTask`, never raises, and returns a plain dict.
A trial that raises is a row with outcome `error` and the error's text; one that
runs past its wall-time budget is stopped safely through the chart (the machine
aborts, every exit action runs) and is a row with outcome `timeout`.

What a row says of each target (seed 001 §4.3): an *attempt* starts when a
target is selected (or found again after a recovery) and ends when it is
released over a bin, when a detection phase reports a failure, or when the run
ends. A target is a *first-try success* when its first attempt ends released and
the object lies in its bin at the end (the bin check is the oracle's, for
evaluation only). The objects a mission is asked for (`objects_wanted`: all, or
`limits.max_objects`) are the grasps it should make: one it never attempts (the
detector missed it) is a failed grasp too. The *task time* of a placed target is from its selection
(pose estimation complete) to its release; the *time-cost* of seed 000 §4.4 is
from the first grasp planning to the final successful placement.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickfsm.engine import TransitionRecord
from pickfsm.states import FAILURE_PHASE

START_EVENTS = ("selected", "found")


@dataclass(frozen=True)
class TrialTask:
    trial_id: str
    mission_path: str
    overrides: dict[str, Any]
    seed: int
    timeout_s: float
    record: str = "none"  # failed | all | none
    record_dir: str | None = None  # where kept MCAP logs go


@dataclass
class AttemptLog:
    """The attempts of a mission, from its transitions (a machine listener)."""

    attempts: list[dict[str, Any]] = field(default_factory=list)
    _open: dict[str, Any] | None = None

    def __call__(self, rec: TransitionRecord) -> None:
        if rec.event in START_EVENTS:
            self._close(rec.t, "abandoned")
            self._open = {"t0": round(rec.t, 3), "first": rec.event == "selected"}
        elif rec.event in FAILURE_PHASE:
            self._close(rec.t, f"phase{FAILURE_PHASE[rec.event]}:{rec.event}")
        elif rec.event == "released":
            self._close(rec.t, "released")

    def finish(self, t: float, final_state: str) -> None:
        self._close(t, final_state.lower())

    def _close(self, t: float, result: str) -> None:
        if self._open is not None:
            self.attempts.append({**self._open, "t1": round(t, 3), "result": result})
            self._open = None


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Run one trial; always returns its row (see the module's doc)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"trial_id": task.trial_id, "seed": task.seed}
    try:
        row.update(_run(task))
    except Exception as exc:  # noqa: BLE001 - a trial that raises is a row, never the campaign's end
        row.update(outcome="error", error=_error_text(exc))
    row["wall_time_s"] = round(time.perf_counter() - t0, 3)
    return row


def _run(task: TrialTask) -> dict[str, Any]:
    from pickfsm.config import ConfigError, load_mission
    from pickfsm.mission import MissionRun
    from pickfsm.registry import load_registry

    try:
        loaded = load_mission(task.mission_path, load_registry(), task.overrides)
    except ConfigError as exc:
        return {"outcome": "error", "error": "; ".join(exc.problems)}
    log = AttemptLog()
    run = MissionRun(loaded, seed=task.seed, listeners=[log])
    log_path = _attach_recorder(run, task)
    timer = threading.Timer(task.timeout_s, run.request_stop, args=(f"trial timeout ({task.timeout_s:g} s wall)",))
    timer.daemon = True
    timer.start()
    try:
        summary = run.run()
    finally:
        timer.cancel()
    log.finish(summary["sim_time_s"], summary["final_state"])
    row = trial_row(summary, log.attempts)
    if row["outcome"] == "aborted" and "trial timeout" in str(summary.get("abort_reason", "")):
        row["outcome"] = "timeout"
        row["error"] = summary["abort_reason"]
    if run.closing_errors:
        row["error"] = "; ".join(run.closing_errors)
    row["log_path"] = _keep_log(log_path, task, row)
    return row


def trial_row(summary: dict[str, Any], attempts: list[dict[str, Any]]) -> dict[str, Any]:
    """The store's columns of a finished mission (its summary and its attempts)."""
    objects, placed = summary.get("objects"), summary["placed"]
    left = summary.get("objects_left")
    final = summary["final_state"]
    if final != "Done":
        outcome = "aborted"
    else:
        outcome = "incomplete" if left else "done"
    targets = [a for a in attempts if a["first"]]
    per_object = summary.get("per_object", [])
    successes = first_try_successes(per_object, summary.get("in_bin_by_category"))
    times = [p["cycle_time_s"] for p in successes]
    wanted = summary.get("objects_wanted", objects)
    return {
        "outcome": outcome,
        "final_state": final,
        "objects": objects,
        "objects_wanted": wanted,
        "placed": placed,
        "correct_bin": summary.get("correct_bin"),
        "targets": len(targets),
        "first_try_successes": len(successes),
        "task_times_s": times,
        "attempts": len(attempts),
        "phase1": summary["failures_detected"]["phase1"],
        "phase2": summary["failures_detected"]["phase2"],
        "phase3": summary["failures_detected"]["phase3"],
        "recoveries": summary["recoveries"],
        "sim_time_s": summary["sim_time_s"],
        "time_cost_s": time_cost(summary, attempts),
        "per_object": per_object,
        "attempt_log": attempts,
        # Why it did not end done: the abort's reason, or what the last survey left and why.
        "error": summary.get("abort_reason") if outcome == "aborted" else summary.get("incomplete_reason"),
    }


def first_try_successes(per_object: list[dict[str, Any]], in_bin: dict[str, int] | None) -> list[dict[str, Any]]:
    """The targets placed on their first attempt whose object ends in a bin of its category,
    counted per category against the oracle: an object the controller released that is not in
    its bin was dropped, or never held. Placements after a recovery fill a category's bin
    first; of the first tries, the latest are kept (a release with nothing held comes before
    the pick that finally places the object)."""
    if in_bin is None:
        return []
    later = Counter(p["category"] for p in per_object if p["attempts"] > 1)
    out = []
    for category in dict.fromkeys(p["category"] for p in per_object):
        first = [p for p in per_object if p["category"] == category and p["attempts"] == 1]
        keep = max(0, min(len(first), in_bin.get(category, 0) - later[category]))
        out += first[len(first) - keep :]
    return sorted(out, key=lambda p: p["t"])


def time_cost(summary: dict[str, Any], attempts: list[dict[str, Any]]) -> float | None:
    """Seed 000 §4.4: from the first grasp planning to the final successful placement, for a
    trial of one object that ends in its bin (None otherwise)."""
    if summary.get("objects") != 1 or summary.get("correct_bin") != 1 or not attempts:
        return None
    released = [a for a in attempts if a["result"] == "released"]
    if not released:
        return None
    return round(released[-1]["t1"] - attempts[0]["t0"], 3)


def _attach_recorder(run: Any, task: TrialTask) -> Path | None:
    if task.record == "none" or task.record_dir is None:
        return None
    from pickfsm.recording.recorder import McapRecorder

    path = Path(task.record_dir) / (log_file_name(task.trial_id) + ".part")
    recorder = McapRecorder(path, on_error=lambda why: run.request_stop(f"recording failed: {why}", "recording_failed"))
    recorder.attach(run)
    run.closing.append(recorder.close)
    return path


def _keep_log(path: Path | None, task: TrialTask, row: dict[str, Any]) -> str | None:
    """The trial's MCAP log under its id when the record mode keeps it; deleted otherwise."""
    if path is None:
        return None
    if task.record == "all" or (task.record == "failed" and trial_failed(row)):
        final = path.with_name(log_file_name(task.trial_id))
        os.replace(path, final)
        return final.name
    path.unlink(missing_ok=True)
    return None


def trial_failed(row: dict[str, Any]) -> bool:
    """The mission did not end Done with the objects it was asked for in their bins (a failure
    it recovered from is not one): its log is kept by `--record failed`."""
    wanted = row["objects_wanted"]
    return row["outcome"] != "done" or (wanted is not None and (row["correct_bin"] or 0) < wanted)


def log_file_name(trial_id: str) -> str:
    safe = "".join(ch if ch.isalnum() or ch in "-_.=" else "_" for ch in trial_id)
    return f"{safe}.mcap"


def _error_text(exc: BaseException) -> str:
    """The error and where it was raised (the last frames), for the store."""
    tb = traceback.extract_tb(exc.__traceback__)[-3:]
    where = " <- ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(tb))
    return f"{type(exc).__name__}: {exc}" + (f" (at {where})" if where else "")
