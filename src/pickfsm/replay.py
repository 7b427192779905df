"""Re-running a recorded mission's machine over its log, and comparing what it does.

    report = replay_log("run.mcap", load_registry())
    report.identical          # same transitions and the same commands
    report.first_divergence   # where they part, if they do
    report.largest_deviation  # the largest difference in a command's numbers, and where

Commands agree within a tolerance per quantity (`codec.TOLERANCES`: the last bits of a planner's output
differ between CPUs and library versions); `exact=True` compares them bit for bit. Transitions agree
when their states, event and origin are equal, their times within `TRANSITION_TIME_TOLERANCE_S`, and
their reasons word for word, each decimal number within one unit of its last printed digit (`same_reason`).

A log with problems (corrupt chunks, malformed messages: `recording.log`) is refused with LogError: a
damaged log is no regression test. A truncated log is replayed up to its last complete tick and compared
up to there (`truncated_at_s`); `identical` then means identical up to the cut.

With `overrides` (dotted keys, as `--set`), the replay shows how a decision
would have gone with other parameters: the contact estimator, the fusion, the
selector and the planner run again on the recorded data.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import ConfigError, mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording.log import ENVIRONMENT_KEYS, Log, LogError, read_log
from pickfsm.recording.recorder import environment
from pickfsm.registry import Registry

# Transition times are stored rounded to the microsecond: two runs a rounding step apart differ by 1e-6.
TRANSITION_TIME_TOLERANCE_S = 2e-6


@dataclass
class ReplayReport:
    path: str
    identical: bool  # for a truncated log: identical up to where it ends
    recorded_transitions: int  # those compared: up to the cut for a truncated log
    replayed_transitions: int
    first_divergence: str | None
    commands_checked: int
    missing_commands: list[str] = field(default_factory=list)
    replayed_components: dict[str, str] = field(default_factory=dict)
    truncated: bool = False
    summary: dict[str, Any] = field(default_factory=dict)
    trace: list[dict[str, Any]] = field(default_factory=list)
    exact: bool = False
    truncated_at_s: float | None = None  # the last complete tick of a truncated log
    transitions_identical: int = 0  # recorded transitions replayed identically, from the first on
    largest_deviation: str | None = None  # the largest difference in a command's numbers, and where
    environment_changes: list[str] = field(default_factory=list)  # how this machine differs from the recording one
    environment_known: bool = True  # False: the log predates recording the CPU and library versions


def replay_log(
    path: str | Path, registry: Registry, overrides: dict[str, Any] | None = None, *, exact: bool = False
) -> ReplayReport:
    """Replay a log and compare; raises LogError for a log with problems, ConfigError for a bad override."""
    log = read_log(path)
    refuse_damaged(log)
    loaded = _mission(log, registry, overrides)
    backend = _replay_backend(registry, loaded, log, exact)
    replayed: dict[str, str] = {}

    def fallback(slot: str, error: Exception) -> Any:
        replayed[slot] = str(error)
        return backend.replayed_component(slot, str(error))

    run = MissionRun(loaded, seed=int(log.metadata.get("seed", 0)), backend=backend, fallback_component=fallback)
    backend.state_of = lambda: ".".join(run.machine.active_leaves)
    made: list[tuple[dict[str, Any], bool]] = []  # each transition, and whether the log had ended before it
    run.machine.add_listener(lambda rec: made.append((rec.to_json(), backend.ended)))
    summary = run.run()
    if backend.problems:
        raise LogError([*backend.problems, f"{path}: not replayed to the end: its recorded data is unusable"])
    # The safe stop a truncated log ends in is the end of the data, not a divergence.
    got = [tr for tr, after_end in made if not (after_end and log.truncated)]
    recorded = [m for t, m in log.messages("/pickfsm/transition") if not log.truncated or t <= backend.end_t + 1e-6]
    matched, first = compare_transitions(recorded, got, exact=exact)
    if backend.divergence is not None:
        cmd = f"command: {backend.divergence}"
        first = cmd if first is None else f"{first}; {cmd}"
    missing = backend.missing_commands() if first is None else []
    if missing and first is None:
        first = f"command: the replay never sent {missing[0]}"
    largest = f"{backend.largest[0]}: {backend.largest[1]}" if backend.largest else None
    return ReplayReport(
        path=str(path),
        identical=first is None,
        recorded_transitions=len(recorded),
        replayed_transitions=len(got),
        first_divergence=first,
        commands_checked=backend.commands_checked,
        missing_commands=missing,
        replayed_components=replayed,
        truncated=log.truncated,
        summary=summary,
        trace=got,
        exact=exact,
        truncated_at_s=backend.end_t if log.truncated else None,
        transitions_identical=matched,
        largest_deviation=largest,
        environment_changes=environment_changes(log.metadata),
        environment_known=bool(log.environment),
    )


def _replay_backend(registry: Registry, loaded: Any, log: Log, exact: bool) -> Any:
    """The registry's replay backend, serving `log` (what it serves stands where a scenario would)."""
    info = registry.get("backend", "replay")
    seed = int(log.metadata.get("seed", 0))
    build = BuildContext(loaded.config, loaded.cell_dir, log, bins_from_config(loaded.config), seed)
    return info.factory(info.params.model_validate({"exact": exact}), build)


def refuse_damaged(log: Log) -> None:
    if log.problems:
        raise LogError(
            [
                *log.problems,
                f"{log.path}: not replayed: the log is damaged ({len(log.problems)} "
                "problems); a damaged log is no regression test",
            ]
        )


def _mission(log: Log, registry: Registry, overrides: dict[str, Any] | None) -> Any:
    try:
        return mission_from_data(log.config, registry, path=None, overrides=overrides)
    except ConfigError as exc:
        raise ConfigError([f"the logged mission: {p}" for p in exc.problems]) from None


def assert_log_replays(path: str | Path, registry: Registry, *, exact: bool = False) -> ReplayReport:
    """A recorded log as a regression test: the same transitions and commands, forever.

    A truncated log fails too, even when identical up to its end: it no longer checks the whole mission."""
    report = replay_log(path, registry, exact=exact)
    if not report.identical:
        raise AssertionError(f"{path}: the replay diverged: {report.first_divergence}")
    if report.truncated:
        raise AssertionError(
            f"{path}: the log is truncated at t={report.truncated_at_s:.3f} s; identical up to "
            "there, but a regression log must hold the whole mission"
        )
    return report


# ----------------------------------------------------------------------- comparing transitions


def compare_transitions(
    recorded: list[dict[str, Any]], got: list[dict[str, Any]], *, exact: bool = False
) -> tuple[int, str | None]:
    """(how many agree from the first on, the first difference or None)."""
    for i, (a, b) in enumerate(zip(recorded, got, strict=False)):
        if not same_transition(a, b, exact=exact):
            return i, (
                f"transition {i + 1}: expected t={a['t']:.3f} s {a['from']} --{a['event']}--> {a['to']} "
                f"({a['reason']}), got t={b['t']:.3f} s {b['from']} --{b['event']}--> {b['to']} "
                f"({b['reason']})"
            )
    n = min(len(recorded), len(got))
    if len(recorded) == len(got):
        return n, None
    extra = (recorded if len(recorded) > n else got)[n]
    whose = "the log has" if len(recorded) > n else "the replay made"
    return n, (
        f"transition {n + 1}: {whose} one more: t={extra['t']:.3f} s {extra['from']} "
        f"--{extra['event']}--> {extra['to']}"
    )


def same_transition(a: dict[str, Any], b: dict[str, Any], *, exact: bool = False) -> bool:
    if (a["from"], a["to"], a["event"], a.get("via")) != (b["from"], b["to"], b["event"], b.get("via")):
        return False
    if exact:
        return (a["t"], a["reason"]) == (b["t"], b["reason"])
    return abs(a["t"] - b["t"]) <= TRANSITION_TIME_TOLERANCE_S and same_reason(a["reason"], b["reason"])


# A decimal number standing alone (not the 6 of "M6", nor a version). Integers are left out on purpose:
# counts, indices and ids in a reason must match exactly.
_DECIMAL = re.compile(r"(?<![\w.])([-+]?\d+\.(\d+)(?:[eE]([-+]?\d+))?)(?![\w.])")


def same_reason(a: str, b: str) -> bool:
    """Reasons agree word for word, each decimal number within one unit of its last printed digit: two
    values a hair apart (0.834999 and 0.835001) print as 0.83 and 0.84, and the decision was the same."""
    if a == b:
        return True
    pa, pb = _DECIMAL.split(a), _DECIMAL.split(b)
    # split() gives [text, number, decimals, exponent, text, ...]
    if len(pa) != len(pb) or pa[::4] != pb[::4]:
        return False
    for i in range(1, len(pa), 4):
        unit = max(_last_digit(pa[i + 1], pa[i + 2]), _last_digit(pb[i + 1], pb[i + 2]))
        if abs(float(pa[i]) - float(pb[i])) > unit * (1 + 1e-9):
            return False
    return True


def _last_digit(decimals: str, exponent: str | None) -> float:
    return 10.0 ** (int(exponent or 0) - len(decimals))


# ----------------------------------------------------------------------- the recording machine


def environment_changes(metadata: dict[str, str]) -> list[str]:
    """How this machine's CPU, platform, Python and numeric libraries differ from the recording one's
    (nothing when the log does not say: see `Log.environment`)."""
    recorded = {k: v for k, v in metadata.items() if k in ENVIRONMENT_KEYS or k.startswith("lib.")}
    if not recorded:
        return []
    here = environment()
    out = []
    for key in sorted(set(recorded) | set(here)):
        if recorded.get(key) != here.get(key):
            name = key.removeprefix("lib.")
            out.append(f"{name}: recorded with {recorded.get(key, 'none')}, replayed with {here.get(key, 'none')}")
    return out


# ----------------------------------------------------------------------- proprioception only


@dataclass
class ProprioReport:
    """The contact estimator re-run over a log's proprioception, tick by tick."""

    path: str
    ticks: int
    samples: int
    identical: bool
    changed: list[str]
    sim_time_s: float
    contacts: list[float] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)


def replay_proprio(path: str | Path, registry: Registry, overrides: dict[str, Any] | None = None) -> ProprioReport:
    """Proprioception-only check: feed the recorded batches to the (re-configured) contact
    estimator and compare its contact / contact-loss decisions with the recorded ones."""
    import numpy as np

    from pickfsm.recording import codec
    from pickfsm.types import ProprioBatch

    log = read_log(path, topics={"/proprio", "/estimates/contact"})
    refuse_damaged(log)
    loaded = _mission(log, registry, overrides)
    rc = loaded.components["contact"]
    build = BuildContext(
        loaded.config,
        loaded.cell_dir,
        loaded.scenario,
        bins_from_config(loaded.config),
        int(log.metadata.get("seed", 0)),
    )
    estimator = rc.info.factory(rc.params, build)
    events = log.messages("/estimates/contact")
    batches = [m for _, m in log.messages("/proprio")]  # one per read, in order: one per reading
    recorded = [(t, m) for t, m in events if "reset" not in m]
    if len(batches) != len(recorded) and not log.truncated:  # a cut may fall between a read and its reading
        raise ValueError(f"{path}: {len(batches)} proprio reads but {len(recorded)} contact readings")
    changed, contacts, losses = [], [], []
    samples = 0
    k = 0
    for t, m in events:
        if "reset" in m:
            estimator.reset()
            continue
        if k >= len(batches):
            break
        raw = batches[k]
        k += 1
        cols = [
            np.array([np.nan if v is None else v for v in raw[c]], dtype=float)
            for c in ("t", "p1_kpa", "p2_kpa", "x_f_m")
        ]
        batch = ProprioBatch(*cols)
        samples += len(batch)
        got = codec.CONTACT.dump_python(estimator.update(batch), mode="json")
        if got["contact"] != m["contact"] or got["contact_lost"] != m["contact_lost"]:
            changed.append(
                f"t={t:.3f} s: contact {m['contact']} -> {got['contact']}, "
                f"contact lost {m['contact_lost']} -> {got['contact_lost']}"
            )
        if got["contact"]:
            contacts.append(t)
        if got["contact_lost"]:
            losses.append(t)
    return ProprioReport(
        str(path), k, samples, not changed, changed, recorded[k - 1][0] if k else 0.0, contacts, losses
    )
