"""Re-running a recorded mission's machine over its log, and comparing what it does.

    report = replay_log("run.mcap", load_registry())
    report.identical          # same transitions and the same commands
    report.first_divergence   # where they part, if they do

With `overrides` (dotted keys, as `--set`), the replay shows how a decision
would have gone with other parameters: the contact estimator, the fusion, the
selector and the planner run again on the recorded data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickfsm.config import ConfigError, mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording.log import read_log
from pickfsm.registry import Registry


@dataclass
class ReplayReport:
    path: str
    identical: bool
    recorded_transitions: int
    replayed_transitions: int
    first_divergence: str | None
    commands_checked: int
    missing_commands: list[str] = field(default_factory=list)
    replayed_components: dict[str, str] = field(default_factory=dict)
    truncated: bool = False
    summary: dict[str, Any] = field(default_factory=dict)
    trace: list[dict[str, Any]] = field(default_factory=list)


def _key(rec: dict[str, Any]) -> tuple[Any, ...]:
    return (round(rec["t"], 6), rec["from"], rec["to"], rec["event"], rec["reason"])


def replay_log(path: str | Path, registry: Registry, overrides: dict[str, Any] | None = None) -> ReplayReport:
    from pickfsm.backends.replay import ReplayBackend, ReplayedComponent

    log = read_log(path)
    try:
        loaded = mission_from_data(log.config, registry, path=None, overrides=overrides)
    except ConfigError as exc:
        raise ConfigError([f"the logged mission: {p}" for p in exc.problems]) from None
    backend = ReplayBackend(log)
    replayed: dict[str, str] = {}

    def fallback(slot: str, error: Exception) -> Any:
        replayed[slot] = str(error)
        return ReplayedComponent(slot, log, str(error))

    run = MissionRun(loaded, seed=int(log.metadata.get("seed", 0)), backend=backend, fallback_component=fallback)
    backend.state_of = lambda: ".".join(run.machine.active_leaves)
    summary = run.run()
    recorded = [m for _, m in log.messages("/pickfsm/transition")]
    got = [r.to_json() for r in run.machine.trace]
    first = None
    for i, (a, b) in enumerate(zip(recorded, got)):
        if _key(a) != _key(b):
            first = (f"transition {i + 1}: expected t={a['t']:.3f} s {a['from']} --{a['event']}--> {a['to']} "
                     f"({a['reason']}), got t={b['t']:.3f} s {b['from']} --{b['event']}--> {b['to']} ({b['reason']})")
            break
    if first is None and len(recorded) != len(got):
        n = min(len(recorded), len(got))
        extra = (recorded if len(recorded) > n else got)[n]
        whose = "the log has" if len(recorded) > n else "the replay made"
        first = (f"transition {n + 1}: {whose} one more: t={extra['t']:.3f} s {extra['from']} "
                 f"--{extra['event']}--> {extra['to']}")  # fmt: skip
    if backend.divergence is not None:
        cmd = f"command: {backend.divergence}"
        first = cmd if first is None else f"{first}; {cmd}"
    missing = backend.missing_commands() if first is None else []
    if missing and first is None:
        first = f"command: the replay never sent {missing[0]}"
    return ReplayReport(
        path=str(path), identical=first is None, recorded_transitions=len(recorded),
        replayed_transitions=len(got), first_divergence=first, commands_checked=backend.commands_checked,
        missing_commands=missing, replayed_components=replayed, truncated=log.truncated,
        summary=summary, trace=got,
    )  # fmt: skip


def assert_log_replays(path: str | Path, registry: Registry) -> ReplayReport:
    """A recorded log as a regression test: the same transitions and commands, forever."""
    report = replay_log(path, registry)
    if not report.identical:
        raise AssertionError(f"{path}: the replay diverged: {report.first_divergence}")
    return report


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

    from pickfsm.build import BuildContext, bins_from_config
    from pickfsm.recording import codec
    from pickfsm.types import ProprioBatch

    log = read_log(path, topics={"/proprio", "/estimates/contact"})
    loaded = mission_from_data(log.config, registry, path=None, overrides=overrides)
    rc = loaded.components["contact"]
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config),
                         int(log.metadata.get("seed", 0)))  # fmt: skip
    estimator = rc.info.factory(rc.params, build)
    recorded = [(t, m) for t, m in log.messages("/estimates/contact") if "reset" not in m]
    events = log.messages("/estimates/contact")
    batches = [m for _, m in log.messages("/proprio")]  # one per read, in order: one per reading
    if len(batches) != len(recorded):
        raise ValueError(f"{path}: {len(batches)} proprio reads but {len(recorded)} contact readings")
    changed, contacts, losses = [], [], []
    samples = 0
    k = 0
    for t, m in events:
        if "reset" in m:
            estimator.reset()
            continue
        raw = batches[k]
        rec = m
        k += 1
        cols = [np.array([np.nan if v is None else v for v in raw[c]], dtype=float)
                for c in ("t", "p1_kpa", "p2_kpa", "x_f_m")]  # fmt: skip
        batch = ProprioBatch(*cols)
        samples += len(batch)
        got = codec.CONTACT.dump_python(estimator.update(batch), mode="json")
        if got["contact"] != rec["contact"] or got["contact_lost"] != rec["contact_lost"]:
            changed.append(f"t={t:.3f} s: contact {rec['contact']} -> {got['contact']}, "
                           f"contact lost {rec['contact_lost']} -> {got['contact_lost']}")  # fmt: skip
        if got["contact"]:
            contacts.append(t)
        if got["contact_lost"]:
            losses.append(t)
    return ProprioReport(str(path), len(recorded), samples, not changed, changed,
                         recorded[-1][0] if recorded else 0.0, contacts, losses)  # fmt: skip
