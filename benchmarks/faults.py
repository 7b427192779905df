"""Fault campaign: hundreds of missions with random multi-failure scripts, run by `pickfsm run`.

Every mission is generated from `--seed` and its index alone (same seed, same missions, byte for
byte): 1-3 objects at random table positions in the cell, a script of 2-6 failures drawn from the
whole vocabulary of `backends/failures.py` (camera dropouts, NaN pressures, a driver error on each
device, arm faults, pushes while approaching, squeeze-outs, pop-outs sudden and gradual, drops,
disturbances, and a slip: a part heavier than the first grasp force can hold), and for about one
mission in six a stop signal (SIGTERM mostly, a few SIGINT and SIGHUP, sometimes twice) that this
harness sends at a random moment once the run has started (its first transition line on stderr).

Each mission runs as its own process, with a wall-time limit:

    pickfsm run DIR/missions/NNNN.yaml --seed K --record DIR/logs/NNNN.mcap --trace DIR/traces/NNNN.jsonl
                --summary DIR/summaries/NNNN.json --log-format json

and is classified: done (exit 0), done with objects left (3), aborted with a reason (1, and the
summary's `abort_reason` is not empty), aborted without one, stopped by a signal (128 + N), crashed
(any other exit status, a traceback on stderr, a missing summary, trace or log) or hung (still
running at `--timeout-s`: it gets SIGABRT, so faulthandler prints where it was, then SIGKILL).

What is checked for every mission:

- the log reads back (`pickfsm.recording.log.read_log`): no exception, not truncated, no problems;
  its transitions are the trace's, and its summary message ends in the summary's final state;
- the summary matches the trace: final state = the last transition's target, `transitions` = the
  trace's lines, `failures_detected` per phase = the trace's events in `FAILURE_PHASE`, `placed` =
  the `released` events, `recoveries` as `MissionRun.summary` counts them, `abort_reason` = the last
  transition's reason;
- the exit status agrees with the summary (0: Done with nothing left, 3: Done with objects left,
  1: Aborted);
- after every abort (exit 1, or a signal that aborted the run): the reason is not empty, and the
  arm was stopped: the log has an `/arm/command` `stop` at or after the abort transition, no
  `execute` after that stop, and if `/arm/moving` was read after the abort, its last value is false.

Outputs in DIR: `missions/`, `logs/` (only of the missions that crashed, hung or failed a check,
unless `--keep-logs all`: a pybullet log is 10-50 MB), `traces/`, `summaries/`, `stderr/`, `stdout/`;
`results.jsonl` (one line per finished mission, appended as it finishes, so a stopped campaign loses
nothing and `--resume` goes on from there); `summary.json`; and a Markdown table on stdout. The exit
status is 1 if any mission crashed or hung or any check failed (a gate), else 0.

    .venv/bin/python benchmarks/faults.py                        # 300 pybullet missions, 2 at a time
    .venv/bin/python benchmarks/faults.py --missions 6 --workers 1 --out out/faults_dev
    .venv/bin/python benchmarks/faults.py --backend fake --missions 50   # the fake cell, a minute
    .venv/bin/python benchmarks/faults.py --resume               # go on with out/faults
    .venv/bin/python benchmarks/faults.py --only 137 --keep-logs all --out out/faults_137   # one again

A campaign of 300 pybullet missions takes about 300 x 40 s / 2 workers, a little under two hours on two
free cores (each mission's wall time is roughly its sim time, 5-90 s).

Progress goes to stderr, one line per finished mission.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import IO, Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
CELLS = {"pybullet": ROOT / "configs" / "pybullet_cell.yaml", "fake": ROOT / "configs" / "fake_cell.yaml"}

# The failure kinds a mission's script draws from ("slip" is a part too heavy for the first grasp
# force, as in examples/failure_recovery.yaml: a physical consequence, not a scripted failure).
DEVICE_ERRORS = ("device_error:camera", "device_error:proprio", "device_error:arm", "device_error:gripper")
RECOVERABLE = (
    "camera_dropout",
    "proprio_nan",
    "displace",
    "squeeze_out",
    "pop_out",
    "pop_out_gradual",
    "drop",
    "disturbance",
    "slip",
)
FATAL = ("arm_fault", *DEVICE_ERRORS)  # each aborts the mission once it fires
KINDS = (*RECOVERABLE, *FATAL)
UNSUPPORTED = {"fake": {"disturbance"}, "pybullet": set()}  # backends/fake/scenario.py UNSUPPORTED
SIGNALS = {"SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT, "SIGHUP": signal.SIGHUP}

# What each cell holds, after the shipped examples: bolt_sorting.yaml / failure_recovery.yaml for the
# pybullet cell (the RandomBolts default region, 9 cm apart), fake_recovery.yaml for the fake cell.
CELL_LAYOUT: dict[str, dict[str, Any]] = {
    "pybullet": {
        "region": ((0.40, 0.62), (-0.14, 0.14)),
        "spacing": 0.09,
        "categories": ("M4x20", "M6x30", "M8x40", "M10x50", "M12x60"),
        "bins": {
            "m4": {"position_m": [0.15, 0.45, 0.0], "categories": ["M4x20"]},
            "m6": {"position_m": [0.40, 0.45, 0.0], "categories": ["M6x30"]},
            "m8": {"position_m": [0.60, 0.42, 0.0], "categories": ["M8x40"]},
            "m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50"]},
            "m12": {"position_m": [0.40, -0.45, 0.0], "categories": ["M12x60"]},
            "parts": {"position_m": [0.60, -0.42, 0.0], "categories": ["cuboid"]},
        },
        "sim_s_per_object": 18.0,  # a pick and place with a recovery or two: 20-30 s sim, about as much wall
        "signal_delay_s": (0.0, 20.0),  # wall seconds after the first transition line, per object
        "second_signal_s": (0.02, 0.4),  # while it stops, writes its outputs or exits
    },
    "fake": {
        "region": ((0.34, 0.56), (-0.12, 0.12)),
        "spacing": 0.08,
        "categories": ("M6", "M8"),
        "sizes": {"M6": [0.040, 0.012, 0.012], "M8": [0.050, 0.016, 0.016]},
        "bins": {
            "small_bolts": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]},
            "large_bolts": {"position_m": [0.15, -0.42, 0.0], "categories": ["M8"]},
            "parts": {"position_m": [0.75, 0.42, 0.0], "categories": ["cuboid"]},
        },
        "sim_s_per_object": 12.0,
        "signal_delay_s": (0.0, 0.05),  # a fake mission runs in well under a second of wall time: per mission
        "second_signal_s": (0.0, 0.01),
    },
}
CUBOID_TEMPLATE = {"category": "cuboid", "long_m": 0.05, "short_m": 0.03, "height_m": 0.03}

ABORT_STATE = "Aborted"
TIME_EPS = 1e-6


# ----------------------------------------------------------------------- mission generation


def _r(x: float, nd: int = 3) -> float:
    return float(round(x, nd))


def run_seed(seed: int, index: int) -> int:
    """The `--seed` of mission `index`'s run (every random stream of the cell)."""
    return (seed * 100_003 + index) % 2**31


def _positions(rng: random.Random, n: int, layout: dict[str, Any]) -> list[list[float]]:
    (x0, x1), (y0, y1) = layout["region"]
    d = layout["spacing"]
    out: list[list[float]] = []
    while len(out) < n:  # 3 discs of 9 cm in a 22 x 28 cm region: rejection ends quickly
        p = [_r(rng.uniform(x0, x1)), _r(rng.uniform(y0, y1))]
        if all(math.dist(p, q) >= d for q in out):
            out.append(p)
    return out


def _draw_kinds(rng: random.Random, n: int, backend: str) -> list[str]:
    """n failure kinds: distinct while they last, recoverable ones three times likelier than the
    fatal ones and at most two fatal ones per mission (so that some missions end Done)."""
    kinds: list[str] = []
    pool = [k for k in KINDS if k not in UNSUPPORTED[backend]]
    while len(kinds) < n:
        left = [k for k in pool if k not in kinds] or pool
        if sum(k in FATAL for k in kinds) >= 2:
            left = [k for k in left if k not in FATAL] or [k for k in pool if k not in FATAL]
        if left.count("slip") and "slip" in kinds:
            left = [k for k in left if k != "slip"]
        weights = [1.0 if k in RECOVERABLE else 0.35 for k in left]
        kinds.append(rng.choices(left, weights)[0])
    return kinds


class _Draws:
    """The random draws a failure entry is made of, from the mission's one stream (so the order in
    which a builder calls them is part of the campaign's seed: keep it)."""

    def __init__(self, rng: random.Random, n_objects: int, horizon_s: float) -> None:
        self.rng = rng
        self.n_objects = n_objects
        self.horizon_s = horizon_s

    def when(self) -> float:
        """A sim time after the start, within the mission's expected length."""
        return _r(self.rng.uniform(1.0, self.horizon_s), 2)

    def attempt(self) -> int:
        """Which grasp attempt it strikes (1 = the first)."""
        return self.rng.randint(1, max(1, self.n_objects))

    def uniform(self, lo: float, hi: float, nd: int = 2) -> float:
        return _r(self.rng.uniform(lo, hi), nd)


def _camera_dropout(d: _Draws) -> dict[str, Any]:
    return {"kind": "camera_dropout", "start_s": d.when(), "duration_s": d.uniform(0.3, 5.0)}


def _proprio_nan(d: _Draws) -> dict[str, Any]:
    return {"kind": "proprio_nan", "start_s": d.when(), "duration_s": d.uniform(0.05, 2.0)}


def _arm_fault(d: _Draws) -> dict[str, Any]:
    messages = ["joint 3 over-current", "joint 6 encoder lost", "reflex: collision detected"]
    return {"kind": "arm_fault", "at_s": d.when(), "message": d.rng.choice(messages)}


def _device_error(device: str, d: _Draws) -> dict[str, Any]:
    message = f"{device} driver error (faults.py)"
    return {"kind": "device_error", "device": device, "at_s": d.when(), "message": message}


def _displace(d: _Draws) -> dict[str, Any]:
    # A nudge (moved -> Relocate) mostly, sometimes a shove out of the close-range view (lost -> Reset).
    rng = d.rng
    r = rng.uniform(0.02, 0.06) if rng.random() < 0.75 else rng.uniform(0.09, 0.13)
    a = rng.uniform(-math.pi, math.pi)
    return {
        "kind": "displace",
        "attempt": d.attempt(),
        "after_s": d.uniform(0.3, 1.2),
        "offset_m": [_r(r * math.cos(a)), _r(r * math.sin(a))],
    }


def _squeeze_out(d: _Draws) -> dict[str, Any]:
    return {"kind": "squeeze_out", "attempt": d.attempt(), "offset_m": [0.0, d.uniform(0.025, 0.04, 3)]}


def _pop_out(d: _Draws) -> dict[str, Any]:
    return {
        "kind": "pop_out",
        "attempt": d.attempt(),
        "after_s": d.uniform(0.05, 0.2),
        "offset_m": [d.uniform(0.03, 0.05, 3), 0.0],
    }


def _pop_out_gradual(d: _Draws) -> dict[str, Any]:
    return {
        "kind": "pop_out",
        "attempt": d.attempt(),
        "after_s": d.uniform(0.05, 0.15),
        "over_s": d.uniform(0.15, 0.4),
        "offset_m": [d.uniform(0.04, 0.06, 3), 0.0],
    }


def _drop(d: _Draws) -> dict[str, Any]:
    return {"kind": "drop", "attempt": d.attempt(), "after_s": d.uniform(0.2, 0.8)}


def _disturbance(d: _Draws) -> dict[str, Any]:
    rng = d.rng
    a = rng.uniform(-math.pi, math.pi)
    f = rng.uniform(5.0, 20.0)
    at, duration = d.when(), d.uniform(0.05, 0.2)
    force = [_r(f * math.cos(a), 2), _r(f * math.sin(a), 2), d.uniform(-20.0, 0.0)]
    return {"kind": "disturbance", "at_s": at, "duration_s": duration, "force_n": force}


# The scenario entry of each scripted failure kind (the device errors and "slip" are `_failure`'s).
_FAILURE_ENTRIES: dict[str, Callable[[_Draws], dict[str, Any]]] = {
    "camera_dropout": _camera_dropout,
    "proprio_nan": _proprio_nan,
    "arm_fault": _arm_fault,
    "displace": _displace,
    "squeeze_out": _squeeze_out,
    "pop_out": _pop_out,
    "pop_out_gradual": _pop_out_gradual,
    "drop": _drop,
    "disturbance": _disturbance,
}


def _failure(kind: str, rng: random.Random, n_objects: int, horizon_s: float) -> dict[str, Any] | None:
    """The scenario entry of one failure kind (None for a slip: it is a heavy part, not a script)."""
    draws = _Draws(rng, n_objects, horizon_s)
    if kind.startswith("device_error:"):
        return _device_error(kind.split(":", 1)[1], draws)
    if kind == "slip":
        return None
    entry = _FAILURE_ENTRIES.get(kind)
    if entry is None:
        raise ValueError(f"unknown failure kind {kind!r}")
    return entry(draws)


def _categories(rng: random.Random, n_objects: int, layout: dict[str, Any], slip: bool) -> list[str]:
    """Each object's category; a slip makes one of them the heavy cuboid."""
    categories = [rng.choice(layout["categories"]) for _ in range(n_objects)]
    if slip:
        categories[rng.randrange(n_objects)] = "cuboid"
    return categories


def _pybullet_part(rng: random.Random, pos: list[float]) -> dict[str, Any]:
    # 0.5-0.7 kg at friction 0.5 needs 4.9-6.9 N: it slips at 4 N, holds at 8 N.
    return {
        "shape": "cuboid",
        "category": "cuboid",
        "position_m": pos,
        "yaw_rad": _r(rng.uniform(-1.2, 1.2)),
        "size_m": [0.05, 0.03, 0.03],
        "mass_kg": _r(rng.uniform(0.5, 0.7), 2),
        "friction": 0.5,
    }


def _pybullet_bolt(rng: random.Random, category: str, pos: list[float]) -> dict[str, Any]:
    bolt: dict[str, Any] = {"category": category, "position_m": pos, "yaw_rad": _r(rng.uniform(-1.2, 1.2))}
    if rng.random() < 0.3:
        bolt["upright"] = True
    return bolt


def _pybullet_scenario(
    rng: random.Random, categories: list[str], positions: list[list[float]]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(scenario, components) of the pybullet cell: bolts, and cuboid parts with the perception
    components that know a cuboid's template."""
    bolts, parts = [], []
    for cat, pos in zip(categories, positions, strict=True):
        if cat == "cuboid":
            parts.append(_pybullet_part(rng, pos))
        else:
            bolts.append(_pybullet_bolt(rng, cat, pos))
    scenario: dict[str, Any] = {"bolts": bolts} if bolts else {}
    components: dict[str, Any] = {}
    if parts:
        scenario["parts"] = parts
        components = {
            "detector": {"name": "depth_segmentation", "extra_templates": [dict(CUBOID_TEMPLATE)]},
            "pose": {"name": "depth", "extra_templates": [dict(CUBOID_TEMPLATE)]},
        }
    return scenario, components


def _fake_scenario(
    rng: random.Random, categories: list[str], positions: list[list[float]], layout: dict[str, Any]
) -> dict[str, Any]:
    """The fake cell's objects; a cuboid's hold force stands for its weight (slips at 4 N)."""
    objects = []
    for cat, pos in zip(categories, positions, strict=True):
        obj: dict[str, Any] = {"category": cat, "position_m": pos, "yaw_rad": _r(rng.uniform(-1.2, 1.2))}
        if cat == "cuboid":
            obj |= {"size_m": [0.05, 0.03, 0.03], "hold_force_n": _r(rng.uniform(5.0, 7.0), 2)}
        else:
            obj["size_m"] = list(layout["sizes"][cat])
        objects.append(obj)
    return {"objects": objects}


def _mission_data(
    rng: random.Random,
    name: str,
    description: str,
    backend: str,
    scenario: dict[str, Any],
    components: dict[str, Any],
) -> dict[str, Any]:
    """The mission YAML as a dict, its keys in the order a person would write them."""
    data: dict[str, Any] = {
        "version": 1,
        "name": name,
        "description": description,
        "cell": str(CELLS[backend]),
        "scenario": scenario,
    }
    if components:
        data["components"] = components
    data |= {
        "bins": json.loads(json.dumps(CELL_LAYOUT[backend]["bins"])),  # a deep copy
        "retries": {"relocate": 3, "grasp": 3, "pick": 3, "reset": 3},
        "grasp": {"initial_force_n": 4.0, "force_step_n": 4.0, "max_force_n": 12.0},
        "limits": {"max_sim_time_s": float(rng.choice([120, 150, 180])), "tick_s": 0.01},
    }
    return data


def _signal_plan(rng: random.Random, backend: str, n_objects: int) -> dict[str, Any] | None:
    """About one mission in six gets a stop signal (SIGTERM mostly), sometimes a second one."""
    layout = CELL_LAYOUT[backend]
    u = rng.random()
    if u >= 0.16:
        return None
    name = "SIGTERM" if u < 0.10 else "SIGINT" if u < 0.13 else "SIGHUP"
    lo, hi = layout["signal_delay_s"]
    hi *= n_objects if backend == "pybullet" else 1
    plan: dict[str, Any] = {"signal": name, "delay_s": _r(rng.uniform(lo, hi), 3), "second_after_s": None}
    if rng.random() < 0.2:  # a second one while the first is being handled
        plan["second_after_s"] = _r(rng.uniform(*layout["second_signal_s"]), 3)
    return plan


def generate_mission(seed: int, index: int, backend: str = "pybullet") -> dict[str, Any]:
    """Mission `index` of the campaign `seed`: {"data": the mission YAML as a dict, "meta": what was
    drawn (failure kinds, the signal plan, the run's seed)}. Deterministic: every draw comes from one
    stream seeded by (backend, seed, index), in a fixed order."""
    if backend not in CELL_LAYOUT:
        raise ValueError(f"unknown backend {backend!r}")
    rng = random.Random(f"pickfsm-faults:{backend}:{seed}:{index}")
    layout = CELL_LAYOUT[backend]
    n_objects = rng.randint(1, 3)
    kinds = _draw_kinds(rng, rng.randint(2, 6), backend)
    horizon = layout["sim_s_per_object"] * n_objects
    positions = _positions(rng, n_objects, layout)
    categories = _categories(rng, n_objects, layout, slip="slip" in kinds)
    failures = [f for f in (_failure(k, rng, n_objects, horizon) for k in kinds) if f is not None]
    rng.shuffle(failures)

    components: dict[str, Any] = {}
    if backend == "pybullet":
        scenario, components = _pybullet_scenario(rng, categories, positions)
    else:
        scenario = _fake_scenario(rng, categories, positions, layout)
    scenario["failures"] = failures
    name = f"faults-{seed}-{index:04d}"
    description = f"fault campaign {seed}, mission {index}: {', '.join(kinds)}"
    data = _mission_data(rng, name, description, backend, scenario, components)

    meta = {
        "index": index,
        "seed": run_seed(seed, index),
        "backend": backend,
        "kinds": kinds,
        "objects": categories,
        "signal": _signal_plan(rng, backend, n_objects),
        "script": failures,
    }
    return {"data": data, "meta": meta}


def mission_yaml(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)


# ----------------------------------------------------------------------- checks (pure functions)


def read_trace(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _failure_phase() -> dict[str, int]:
    from pickfsm.states import FAILURE_PHASE

    return dict(FAILURE_PHASE)


def check_summary_vs_trace(  # noqa: C901 - one comparison per summary field; each check reads better side by side
    summary: dict[str, Any], trace: list[dict[str, Any]], failure_phase: dict[str, int] | None = None
) -> list[str]:
    """What in the summary disagrees with the trace (empty: they match); mission.py's summary()."""
    phase_of = failure_phase if failure_phase is not None else _failure_phase()
    bad: list[str] = []
    if not trace:
        return ["the trace is empty"]
    last = trace[-1]
    if summary.get("final_state") != last.get("to"):
        bad.append(f"final_state {summary.get('final_state')!r} but the trace ends in {last.get('to')!r}")
    if summary.get("transitions") != len(trace):
        bad.append(f"transitions {summary.get('transitions')} but the trace has {len(trace)} lines")
    phases = {"phase1": 0, "phase2": 0, "phase3": 0}
    recoveries = pending = 0
    for rec in trace:
        p = phase_of.get(str(rec.get("event")))
        if p is not None:
            phases[f"phase{p}"] += 1
            pending += 1
        elif rec.get("event") == "released":
            recoveries += pending
            pending = 0
    got = summary.get("failures_detected") or {}
    for k, n in phases.items():
        if got.get(k) != n:
            bad.append(f"failures_detected.{k} {got.get(k)} but the trace has {n}")
    if len(summary.get("failures") or []) != sum(phases.values()):
        bad.append(f"{len(summary.get('failures') or [])} failures listed but the trace has {sum(phases.values())}")
    released = sum(rec.get("event") == "released" for rec in trace)
    if summary.get("placed") != released:
        bad.append(f"placed {summary.get('placed')} but the trace has {released} 'released' events")
    if len(summary.get("per_object") or []) != released:
        bad.append(f"{len(summary.get('per_object') or [])} per_object entries but {released} released")
    if summary.get("recoveries") != recoveries:
        bad.append(f"recoveries {summary.get('recoveries')} but the trace gives {recoveries}")
    if last.get("to") == ABORT_STATE and summary.get("abort_reason") != last.get("reason"):
        bad.append(f"abort_reason {summary.get('abort_reason')!r} but the abort transition says {last.get('reason')!r}")
    sim = summary.get("sim_time_s")
    if not isinstance(sim, (int, float)) or sim + 1e-3 < float(last.get("t", 0.0)):
        bad.append(f"sim_time_s {sim} before the last transition (t={last.get('t')})")
    return bad


def check_exit_vs_summary(exit_code: int, summary: dict[str, Any]) -> list[str]:
    final, left = summary.get("final_state"), summary.get("objects_left")
    if exit_code == 0 and not (final == "Done" and not left):
        return [f"exit 0 but the summary says {final} with {left} object(s) left"]
    if exit_code == 3 and not (final == "Done" and left):
        return [f"exit 3 but the summary says {final} with {left} object(s) left"]
    if exit_code == 1 and final != ABORT_STATE:
        return [f"exit 1 but the summary says {final}"]
    return []


def check_arm_stopped(
    trace: list[dict[str, Any]], arm_commands: list[tuple[float, Any]], arm_moving: list[tuple[float, Any]]
) -> list[str]:
    """After the abort transition: a `stop` command at or after it, no `execute` after that stop,
    and the last `/arm/moving` reading after it (if any) is false. Empty: the arm was stopped.
    `arm_commands`, `arm_moving`: the log's (t, message) pairs, in recorded order."""
    aborts = [rec for rec in trace if rec.get("to") == ABORT_STATE]
    if not aborts:
        return ["no abort transition in the trace"]
    t_abort = float(aborts[-1]["t"])
    stops = [i for i, (t, m) in enumerate(arm_commands) if m.get("kind") == "stop" and t >= t_abort - TIME_EPS]
    if not stops:
        last = arm_commands[-1] if arm_commands else None
        return [
            f"no /arm/command stop at or after the abort (t={t_abort:.3f})"
            + (f"; the last command was {last[1].get('kind')} at t={last[0]:.3f}" if last else "; no commands")
        ]
    bad = []
    t_stop = arm_commands[stops[0]][0]
    later = [t for t, m in arm_commands[stops[0] + 1 :] if m.get("kind") == "execute"]
    if later:
        bad.append(f"{len(later)} execute command(s) after the stop at t={t_stop:.3f} (first at t={later[0]:.3f})")
    # Strictly after: a reading stamped with the abort's own time was taken by the tick that ended in
    # the abort, before it (the machine does not tick again once Aborted; each tick is a new sim time).
    moving = [m for t, m in arm_moving if t > t_abort + TIME_EPS]
    if moving and moving[-1].get("moving") is not False:
        bad.append(f"/arm/moving still {moving[-1].get('moving')!r} after the abort (t={t_abort:.3f})")
    return bad


def check_log(log_path: Path, trace: list[dict[str, Any]] | None, summary: dict[str, Any] | None) -> dict[str, Any]:
    """{"readable": problems, "matches": problems, "arm_commands", "arm_moving"} from the recorded log."""
    from pickfsm.recording.log import read_log

    out: dict[str, Any] = {"readable": [], "matches": [], "arm_commands": [], "arm_moving": []}
    try:
        log = read_log(log_path)
    except Exception as exc:  # noqa: BLE001 - LogError, and anything else read_log should not raise
        out["readable"] = [f"read_log raised {type(exc).__name__}: {exc}"]
        return out
    if getattr(log, "truncated", False):
        out["readable"].append(f"truncated: {getattr(log, 'truncation', '')}")
    for attr in ("problems", "corruption", "corrupt"):  # tolerant of what the reader grows
        items = getattr(log, attr, None)
        if isinstance(items, (list, tuple)) and items:
            out["readable"] += [f"{attr}: {p}" for p in list(items)[:5]]
            if len(items) > 5:
                out["readable"].append(f"{attr}: ... {len(items) - 5} more")
    out["arm_commands"] = list(log.messages("/arm/command"))
    out["arm_moving"] = list(log.messages("/arm/moving"))
    if trace is not None:
        logged = [m for _, m in log.messages("/pickfsm/transition")]
        key = ("from", "to", "event", "reason")
        a = [tuple(m.get(k) for k in key) for m in logged]
        b = [tuple(r.get(k) for k in key) for r in trace]
        if a != b:
            first = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))
            out["matches"].append(f"the log has {len(a)} transitions, the trace {len(b)}; first difference at {first}")
    if summary is not None:
        logged_summary = log.messages("/pickfsm/summary")
        if not logged_summary:
            out["matches"].append("no /pickfsm/summary message in the log")
        elif logged_summary[-1][1].get("final_state") != summary.get("final_state"):
            out["matches"].append(
                f"the log's summary ends {logged_summary[-1][1].get('final_state')!r}, "
                f"the summary file {summary.get('final_state')!r}"
            )
    return out


def classify(
    exit_code: int | None, hung: bool, stderr_text: str, summary: dict[str, Any] | None, outputs_missing: list[str]
) -> tuple[str, str]:
    """(class, why) of a finished mission."""
    if hung:
        return "hung", "killed at the wall-time limit"
    if exit_code is None or exit_code < 0:
        return "crashed", f"killed by signal {-(exit_code or 0)}"
    if "Traceback (most recent call last)" in stderr_text or "Fatal Python error" in stderr_text:
        return "crashed", f"a traceback on stderr (exit {exit_code})"
    if exit_code not in (0, 1, 3) and not 128 < exit_code < 160:
        return "crashed", f"exit {exit_code}"
    if outputs_missing:
        return "crashed", f"exit {exit_code} but no {', '.join(outputs_missing)}"
    assert summary is not None
    if exit_code > 128:
        return "signal", f"exit {exit_code}: {summary.get('abort_reason') or summary.get('final_state')}"
    if exit_code == 0:
        return "done", ""
    if exit_code == 3:
        return "done_objects_left", f"{summary.get('objects_left')} object(s) left"
    reason = summary.get("abort_reason")
    if isinstance(reason, str) and reason.strip():
        return "aborted", reason
    return "aborted_no_reason", f"abort_reason {reason!r}"


# ----------------------------------------------------------------------- running one mission


def pickfsm_command() -> list[str]:
    exe = Path(sys.executable).parent / "pickfsm"
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "from pickfsm.entry import main; main()"]


def run_command(p: dict[str, Path], seed: int) -> list[str]:
    """The `pickfsm run` command line of one mission, writing its outputs to the paths `p`."""
    return [
        *pickfsm_command(),
        "run",
        str(p["mission"]),
        "--seed",
        str(seed),
        "--record",
        str(p["log"]),
        "--trace",
        str(p["trace"]),
        "--summary",
        str(p["summary"]),
        "--log-format",
        "json",
    ]


class Campaign:
    def __init__(self, out: Path, timeout_s: float, keep_logs: str = "failed") -> None:
        self.out = out
        self.timeout_s = timeout_s
        self.keep_logs = keep_logs
        self.stopping = threading.Event()
        self._procs: set[subprocess.Popen[bytes]] = set()
        self._lock = threading.Lock()
        for sub in ("missions", "logs", "traces", "summaries", "stderr", "stdout"):
            (out / sub).mkdir(parents=True, exist_ok=True)

    def paths(self, index: int) -> dict[str, Path]:
        n = f"{index:04d}"
        o = self.out
        return {
            "mission": o / "missions" / f"{n}.yaml",
            "log": o / "logs" / f"{n}.mcap",
            "trace": o / "traces" / f"{n}.jsonl",
            "summary": o / "summaries" / f"{n}.json",
            "stderr": o / "stderr" / f"{n}.txt",
            "stdout": o / "stdout" / f"{n}.txt",
        }

    def stop_all(self) -> None:
        """The harness itself is stopping: stop every mission still running (safely: SIGTERM)."""
        self.stopping.set()
        with self._lock:
            for p in list(self._procs):
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)

    def run(self, mission: dict[str, Any]) -> dict[str, Any] | None:
        """Run one generated mission and check it; None if the harness was stopped meanwhile."""
        meta = mission["meta"]
        p = self.paths(meta["index"])
        p["mission"].write_text(mission_yaml(mission["data"]))
        for k in ("log", "trace", "summary"):
            p[k].unlink(missing_ok=True)  # a rerun's outputs must be its own
        t0 = time.monotonic()
        exit_code, hung, sent = self._execute(run_command(p, meta["seed"]), meta["signal"], p, t0)
        wall = time.monotonic() - t0
        if self.stopping.is_set():
            return None
        result = evaluate(meta, p, exit_code, hung, wall, sent)
        passed = result["class"] not in ("crashed", "hung") and not result["failed_checks"]
        if self.keep_logs == "failed" and passed:
            p["log"].unlink(missing_ok=True)  # checked; ~25 MB a pybullet mission
        result["log_kept"] = p["log"].exists()
        return result

    def _execute(
        self, cmd: list[str], plan: dict[str, Any] | None, p: dict[str, Path], t0: float
    ) -> tuple[int | None, bool, list[dict[str, Any]]]:
        """Run the mission's process to its end (signalled as `plan` says, aborted at the wall-time
        limit): (exit status, hung, the signals sent)."""
        env = {**os.environ, "PYTHONFAULTHANDLER": "1", "PYTHONUNBUFFERED": "1"}
        started = threading.Event()
        sent: list[dict[str, Any]] = []
        with open(p["stdout"], "wb") as out, open(p["stderr"], "w", encoding="utf-8", errors="replace") as err:
            # Own session: a Ctrl-C at the harness's terminal is not also every mission's.
            proc = subprocess.Popen(
                cmd,
                stdout=out,
                stderr=subprocess.PIPE,
                stdin=subprocess.DEVNULL,
                env=env,
                cwd=ROOT,
                start_new_session=True,
            )
            with self._lock:
                self._procs.add(proc)
            # stderr goes through the harness: its first transition line is when the run has started.
            reader = threading.Thread(target=_pump, args=(proc.stderr, err, started), daemon=True)
            reader.start()
            try:
                if plan is not None:
                    self._signal(proc, plan, started, t0, sent)
                hung = self._wait_or_abort(proc, t0)
            finally:
                with self._lock:
                    self._procs.discard(proc)
                reader.join(timeout=30)
        return proc.returncode, hung, sent

    def _wait_or_abort(self, proc: subprocess.Popen[bytes], t0: float) -> bool:
        """Wait for the process until the wall-time limit; True if it hung there and was aborted."""
        left = self.timeout_s - (time.monotonic() - t0)
        try:
            proc.wait(timeout=max(0.0, left))
            return False
        except subprocess.TimeoutExpired:
            pass
        proc.send_signal(signal.SIGABRT)  # faulthandler prints every thread's stack
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return True

    def _signal(
        self,
        proc: subprocess.Popen[bytes],
        plan: dict[str, Any],
        started: threading.Event,
        t0: float,
        sent: list[dict[str, Any]],
    ) -> None:
        """Wait for the run's first transition line, then the plan's delay, and send its signal(s)."""
        while not started.wait(0.1):
            if proc.poll() is not None or time.monotonic() - t0 > self.timeout_s:
                return
        if _wait_exit(proc, min(plan["delay_s"], max(0.0, self.timeout_s - (time.monotonic() - t0)))):
            return
        signum = SIGNALS[plan["signal"]]
        if proc.poll() is None:
            proc.send_signal(signum)
            sent.append({"signal": plan["signal"], "wall_s": _r(time.monotonic() - t0, 3)})
        if plan.get("second_after_s") is not None and not _wait_exit(proc, plan["second_after_s"]):
            proc.send_signal(signum)
            sent.append({"signal": plan["signal"], "wall_s": _r(time.monotonic() - t0, 3)})


def _wait_exit(proc: subprocess.Popen[bytes], seconds: float) -> bool:
    """Wait up to `seconds`; True if the process ended meanwhile."""
    try:
        proc.wait(timeout=seconds)
        return True
    except subprocess.TimeoutExpired:
        return False


def _pump(stream: Any, sink: Any, started: threading.Event) -> None:
    """Copy the child's stderr to its file; set `started` at the first JSON transition line."""
    for raw in iter(stream.readline, b""):
        line = raw.decode("utf-8", errors="replace")
        sink.write(line)
        if not started.is_set() and line.startswith("{"):
            try:
                started.set() if json.loads(line).get("msg") == "transition" else None
            except ValueError:
                pass
    sink.flush()
    stream.close()


def _load_json(path: Path) -> tuple[Any, str | None]:
    try:
        return json.loads(path.read_text()), None
    except FileNotFoundError:
        return None, "missing"
    except (OSError, ValueError) as exc:
        return None, f"unreadable: {exc}"


def _load_trace(path: Path) -> tuple[list[dict[str, Any]] | None, str | None]:
    if not path.exists():
        return None, "missing"
    try:
        return read_trace(path), None
    except (OSError, ValueError) as exc:
        return None, f"unreadable: {exc}"


def _abort_checks(
    summary: dict[str, Any] | None, trace: list[dict[str, Any]] | None, log_info: dict[str, Any] | None
) -> tuple[list[str] | None, list[str] | None]:
    """(abort_has_reason, arm_stopped) problems; None for both unless the summary says Aborted."""
    if summary is None or summary.get("final_state") != ABORT_STATE:
        return None, None
    reason = summary.get("abort_reason")
    has_reason = [] if isinstance(reason, str) and reason.strip() else [f"abort_reason {reason!r}"]
    # The arm's messages come from the log: without a trace and a log read back whole, it is not known.
    if trace is not None and log_info is not None and not log_info["readable"]:
        return has_reason, check_arm_stopped(trace, log_info["arm_commands"], log_info["arm_moving"])
    return has_reason, ["cannot check: " + ("no trace" if trace is None else "the log did not read back")]


def run_checks(
    log_path: Path, exit_code: int | None, summary: dict[str, Any] | None, trace: list[dict[str, Any]] | None
) -> dict[str, dict[str, Any]]:
    """Every check of a finished mission, in CHECKS's order: {"ok": True/False, or None where it
    does not apply, "problems": [...]}."""
    log_info = check_log(log_path, trace, summary) if log_path.exists() else None
    matches: list[str] | None = None
    if summary is not None and trace is not None:
        matches = check_summary_vs_trace(summary, trace) + (log_info["matches"] if log_info else [])
    exit_ok = check_exit_vs_summary(exit_code, summary) if summary is not None and exit_code in (0, 1, 3) else None
    has_reason, arm_stopped = _abort_checks(summary, trace, log_info)
    problems = {
        "log_readable": None if log_info is None else log_info["readable"],
        "summary_matches_trace": matches,
        "exit_matches_summary": exit_ok,
        "abort_has_reason": has_reason,
        "arm_stopped": arm_stopped,
    }
    return {name: {"ok": None if p is None else not p, "problems": p or []} for name, p in problems.items()}


def _result_line(
    meta: dict[str, Any],
    mission: Path,
    exit_code: int | None,
    classified: tuple[str, str],
    summary: dict[str, Any] | None,
    checks: dict[str, dict[str, Any]],
    wall: float,
    sent: list[dict[str, Any]],
) -> dict[str, Any]:
    def reported(key: str) -> Any:
        return summary.get(key) if summary else None

    cls, why = classified
    return {
        "index": meta["index"],
        "seed": meta["seed"],
        "mission": str(mission),
        "backend": meta["backend"],
        "objects": meta["objects"],
        "failures": meta["kinds"],
        "script": meta.get("script"),
        "signal": meta["signal"],
        "signals_sent": sent,
        "exit_code": exit_code,
        "class": cls,
        "why": why,
        "final_state": reported("final_state"),
        "reason": reported("abort_reason"),
        "placed": reported("placed"),
        "objects_left": reported("objects_left"),
        "failures_detected": reported("failures_detected"),
        "checks": checks,
        "failed_checks": [k for k, c in checks.items() if c["ok"] is False],
        "wall_s": _r(wall, 2),
        "sim_time_s": reported("sim_time_s"),
    }


def evaluate(
    meta: dict[str, Any], p: dict[str, Path], exit_code: int | None, hung: bool, wall: float, sent: list[dict[str, Any]]
) -> dict[str, Any]:
    """The result line of a finished mission: its class and every check."""
    stderr_text = p["stderr"].read_text(errors="replace") if p["stderr"].exists() else ""
    summary, summary_err = _load_json(p["summary"])
    trace, trace_err = _load_trace(p["trace"])
    missing = [name for name, why in (("summary", summary_err), ("trace", trace_err)) if why is not None]
    if not p["log"].exists():
        missing.append("log")
    classified = classify(exit_code, hung, stderr_text, summary, missing)
    checks = run_checks(p["log"], exit_code, summary, trace)
    result = _result_line(meta, p["mission"], exit_code, classified, summary, checks, wall, sent)
    if result["class"] in ("crashed", "hung") or result["failed_checks"]:
        result["stderr_tail"] = stderr_text[-3000:]  # enough to see the traceback or the hang's stacks
    return result


# ----------------------------------------------------------------------- the campaign


def load_results(path: Path) -> dict[int, dict[str, Any]]:
    done: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except ValueError:
            continue  # a line cut off by a stop mid-write: that mission runs again
        if isinstance(r, dict) and isinstance(r.get("index"), int):
            done[r["index"]] = r
    return done


CLASSES = (
    ("done", "Done"),
    ("done_objects_left", "Done with objects left"),
    ("aborted", "Aborted with a reason"),
    ("aborted_no_reason", "Aborted without a reason"),
    ("signal", "stopped by signal"),
    ("crashed", "crashed"),
    ("hung", "hung"),
)
CHECKS = (
    ("log_readable", "logs readable"),
    ("summary_matches_trace", "summaries matching traces"),
    ("exit_matches_summary", "exit status matching the summary"),
    ("abort_has_reason", "aborts with a reason"),
    ("arm_stopped", "aborts with the arm stopped"),
)


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    classes = Counter(r["class"] for r in results)
    checks = {}
    for name, _ in CHECKS:
        applicable = [r for r in results if r["checks"].get(name, {}).get("ok") is not None]
        checks[name] = {"passed": sum(r["checks"][name]["ok"] for r in applicable), "applicable": len(applicable)}
    per_kind: dict[str, dict[str, int]] = {}
    for kind in [*KINDS, *SIGNALS]:
        rows = [r for r in results if kind in r["failures"] or any(s["signal"] == kind for s in r["signals_sent"][:1])]
        if not rows:
            continue
        per_kind[kind] = {
            "missions": len(rows),
            "injected": sum(r["failures"].count(kind) for r in rows) if kind in KINDS else len(rows),
            "done": sum(r["final_state"] == "Done" for r in rows),
            "aborted": sum(r["final_state"] == ABORT_STATE for r in rows),
            "other": sum(r["final_state"] not in ("Done", ABORT_STATE) for r in rows),
        }
    walls = [r["wall_s"] for r in results]
    sims = [r["sim_time_s"] for r in results if isinstance(r.get("sim_time_s"), (int, float))]
    bad = [r["index"] for r in results if r["class"] in ("crashed", "hung") or r["failed_checks"]]
    return {
        "missions": len(results),
        "classes": {k: classes.get(k, 0) for k, _ in CLASSES},
        "checks": checks,
        "per_kind": per_kind,
        "wall_s_mean": _r(sum(walls) / len(walls), 2) if walls else None,
        "wall_s_max": _r(max(walls), 2) if walls else None,
        "sim_time_s_mean": _r(sum(sims) / len(sims), 2) if sims else None,
        "signals_planned": sum(r["signal"] is not None for r in results),
        "signals_sent": sum(bool(r["signals_sent"]) for r in results),
        "bad_missions": sorted(bad),
        "gate": "pass" if not bad else "fail",
    }


def markdown(s: dict[str, Any]) -> str:
    lines = [
        "| missions | " + " | ".join(label for _, label in CLASSES) + " |",
        "|---:|" + "---:|" * len(CLASSES),
        f"| {s['missions']} | " + " | ".join(str(s["classes"][k]) for k, _ in CLASSES) + " |",
        "",
        "| check | passed |",
        "|---|---:|",
    ]
    for k, label in CHECKS:
        c = s["checks"][k]
        lines.append(f"| {label} | {c['passed']} / {c['applicable']} |")
    lines += [
        "",
        "| failure | injected | missions | ended Done | ended Aborted | other |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for kind, row in s["per_kind"].items():
        lines.append(
            f"| {kind} | {row['injected']} | {row['missions']} | {row['done']} | {row['aborted']} | {row['other']} |"
        )
    bad = f" (missions {', '.join(map(str, s['bad_missions']))})" if s["bad_missions"] else ""
    lines += [
        "",
        (
            f"mean wall time per mission: {s['wall_s_mean']} s (max {s['wall_s_max']} s); mean sim time "
            f"{s['sim_time_s_mean']} s; signals sent {s['signals_sent']} of {s['signals_planned']} planned"
        ),
        f"gate: {s['gate']}{bad}",
    ]
    return "\n".join(lines)


def _progress(r: dict[str, Any], n_done: int, total: int) -> str:
    sig = f" {r['signals_sent'][0]['signal']}@{r['signals_sent'][0]['wall_s']}s" if r["signals_sent"] else ""
    bad = f" FAILED {','.join(r['failed_checks'])}" if r["failed_checks"] else ""
    why = f": {r['why']}" if r["why"] else ""
    return (
        f"[{n_done}/{total}] #{r['index']:04d} exit {r['exit_code']} {r['class']}{why}{sig}{bad} "
        f"({r['wall_s']:.1f} s wall, {r['sim_time_s']} s sim) [{', '.join(r['failures'])}]"
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    ap.add_argument("--missions", type=int, default=300, help="how many missions (default 300)")
    ap.add_argument("--workers", type=int, default=2, help="missions at a time (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="the campaign's seed: it fixes every mission (default 0)")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "faults", help="output folder (default out/faults)")
    ap.add_argument(
        "--backend",
        choices=sorted(CELL_LAYOUT),
        default="pybullet",
        help="pybullet (the campaign) or fake (a quick check of the harness)",
    )
    ap.add_argument("--timeout-s", type=float, default=600.0, help="wall-time limit per mission (default 600)")
    ap.add_argument("--resume", action="store_true", help="skip missions already in OUT/results.jsonl")
    ap.add_argument("--first", type=int, default=0, help="index of the first mission (default 0)")
    ap.add_argument(
        "--keep-logs",
        choices=["failed", "all"],
        default="failed",
        help="keep the MCAP logs of every mission, or (default) only of those that crashed, hung or "
        "failed a check (a pybullet log is 10-50 MB)",
    )
    ap.add_argument(
        "--only",
        type=str,
        default=None,
        metavar="I,J,...",
        help="run just these mission indices (to rerun a failing one); overrides --first/--missions",
    )
    return ap


def _lock_folder(ap: argparse.ArgumentParser, out: Path) -> IO[str]:
    """The folder's lock, taken: one campaign per folder (two would overwrite each other's outputs)."""
    lock = open(out / ".lock", "w")  # noqa: SIM115 - the caller holds it while the campaign runs
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        ap.error(f"{out} is in use by another fault campaign")
    return lock


def _record_campaign(ap: argparse.ArgumentParser, args: argparse.Namespace, results_path: Path) -> None:
    """Write OUT/campaign.json, after making sure --resume goes on with the same campaign and a
    fresh run does not append to another one's results."""
    out: Path = args.out
    campaign_file = out / "campaign.json"
    settings = {"seed": args.seed, "backend": args.backend}
    if args.resume and campaign_file.exists():
        before = json.loads(campaign_file.read_text())
        if {k: before.get(k) for k in settings} != settings:
            ap.error(f"--resume: {out} holds the campaign {before}, not {settings}")
    elif not args.resume and results_path.exists() and results_path.stat().st_size:
        ap.error(f"{results_path} exists: pass --resume to go on with it, or another --out")
    campaign_file.write_text(json.dumps({**settings, "timeout_s": args.timeout_s}, indent=2) + "\n")


def _indices(ap: argparse.ArgumentParser, args: argparse.Namespace) -> list[int] | range:
    """The mission indices of this run: --only's, else --missions from --first."""
    if args.only is None:
        return range(args.first, args.first + args.missions)
    try:
        indices = sorted({int(x) for x in args.only.split(",") if x.strip()})
    except ValueError:
        ap.error(f"--only {args.only!r}: a comma-separated list of mission indices")
    if not indices or min(indices) < 0:
        ap.error("--only: at least one index, none negative")
    return indices


def _stop_on_signals() -> None:
    """SIGINT, SIGTERM and SIGHUP stop the campaign (as a KeyboardInterrupt in the main thread)."""
    stopping: list[int] = []

    def on_signal(signum: int, frame: Any) -> None:
        if not stopping:  # the first stops the campaign; later ones wait for the missions to stop
            stopping.append(signum)
            raise KeyboardInterrupt

    # Installed whatever was inherited (a shell's background job ignores SIGINT).
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, on_signal)


def _record_result(
    fut: Future[dict[str, Any] | None],
    sink: IO[str],
    results: dict[int, dict[str, Any]],
    harness_errors: list[str],
    total: int,
) -> None:
    """Append a finished mission's result line (synced: a stopped campaign keeps it) and say so."""
    try:
        r = fut.result()
    except Exception as exc:  # noqa: BLE001 - the harness's own failure: say it, go on
        harness_errors.append(f"{type(exc).__name__}: {exc}")
        print(f"harness error: {harness_errors[-1]}", file=sys.stderr, flush=True)
        return
    if r is None:
        return
    sink.write(json.dumps(r) + "\n")
    sink.flush()
    os.fsync(sink.fileno())
    results[r["index"]] = r
    print(_progress(r, len(results), total), file=sys.stderr, flush=True)


def _run_missions(
    campaign: Campaign,
    args: argparse.Namespace,
    todo: list[int],
    results: dict[int, dict[str, Any]],
    total: int,
) -> tuple[bool, list[str]]:
    """Run the missions `todo`, `args.workers` at a time, into `results` and OUT/results.jsonl:
    (interrupted, the harness's own errors)."""
    interrupted = False
    harness_errors: list[str] = []
    results_path = args.out / "results.jsonl"
    with open(results_path, "a", encoding="utf-8") as sink, ThreadPoolExecutor(args.workers) as pool:
        pending: set[Future[dict[str, Any] | None]] = set()
        try:
            for i in todo:
                pending.add(pool.submit(campaign.run, generate_mission(args.seed, i, args.backend)))
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    _record_result(fut, sink, results, harness_errors, total)
        except KeyboardInterrupt:
            interrupted = True
            print("stopping: the missions still running are stopped and will run again with --resume", file=sys.stderr)
            for fut in pending:
                fut.cancel()
            campaign.stop_all()
    return interrupted, harness_errors


def _report(
    args: argparse.Namespace,
    results: dict[int, dict[str, Any]],
    n_indices: int,
    interrupted: bool,
    harness_errors: list[str],
) -> int:
    """Write OUT/summary.json, print the Markdown table; the exit status (130 if interrupted, 1 if the
    gate failed)."""
    ordered = [results[i] for i in sorted(results)]
    s = summarise(ordered)
    s |= {
        "seed": args.seed,
        "backend": args.backend,
        "harness_errors": harness_errors,
        "complete": len(ordered) == n_indices and not interrupted,
    }
    if harness_errors:
        s["gate"] = "fail"
    (args.out / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    print(markdown(s))
    if not s["complete"]:
        print(f"incomplete: {len(ordered)} of {n_indices} missions ran; --resume goes on")
    if interrupted:
        return 130
    return 0 if s["gate"] == "pass" else 1


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.missions < 1 or args.workers < 1 or args.timeout_s <= 0 or args.first < 0:
        ap.error("--missions and --workers must be >= 1, --timeout-s > 0, --first >= 0")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock_folder(ap, out)
    results_path = out / "results.jsonl"
    _record_campaign(ap, args, results_path)
    indices = _indices(ap, args)
    done = {i: r for i, r in load_results(results_path).items() if i in indices} if args.resume else {}
    todo = [i for i in indices if i not in done]
    campaign = Campaign(out, args.timeout_s, args.keep_logs)
    print(
        f"fault campaign: {len(indices)} {args.backend} missions (seed {args.seed}), {len(done)} already done, "
        f"{len(todo)} to run, {args.workers} at a time, into {out}",
        file=sys.stderr,
    )
    _stop_on_signals()
    results = dict(done)
    interrupted, harness_errors = _run_missions(campaign, args, todo, results, len(indices))
    status = _report(args, results, len(indices), interrupted, harness_errors)
    lock.close()  # the folder is free for the next campaign
    return status


if __name__ == "__main__":
    sys.exit(main())
