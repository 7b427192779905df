"""Campaign files: a base mission, factors forming a grid, trials per cell, and each
trial's seed.

    version: 1
    name: failure-handling
    mission: ../examples/failure_recovery.yaml   # relative to this file
    seed: 0
    trials: 20                                   # per cell of the grid
    timeout_s: 600                               # wall time of one trial
    set: {limits.max_sim_time_s: 300}            # every trial
    factors:
      handling:                                  # levels as values set at `key`
        key: monitors.handling
        levels: [on, off]
      failure:                                   # levels as named --set overrides
        levels:
          displace: {scenario.failures: [{kind: displace, attempt: 1, offset_m: [0.04, 0.0]}]}
          drop: {scenario.failures: [{kind: drop, attempt: 1}]}
    paired: [handling]                           # left out of the seed: every level sees the same scenes
    quick: {trials: 2}

The grid is the product of the factors' levels in file order. A trial's seed is
derived from the campaign seed, the levels of its cell (minus the `paired`
factors) and its index, by hashing: it does not depend on the worker, on the
order trials run in, or on how many workers there are.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, StrictBool, StrictFloat, StrictInt, StrictStr, ValidationError, model_validator

from pickfsm.config import ConfigError, format_errors, mission_from_data, read_yaml
from pickfsm.params import MAX_DURATION_S, Params
from pickfsm.registry import Registry

MAX_LEVELS = 100
MAX_TRIALS = 1_000_000
Scalar = StrictStr | StrictBool | StrictInt | StrictFloat


class Factor(Params):
    """One axis of the grid: its levels, as values set at `key` or as named overrides."""

    key: str | None = Field(None, max_length=200, description="the mission key each level's value is set at")
    levels: list[Scalar] | dict[str, dict[str, Any]] = Field(min_length=1, max_length=MAX_LEVELS)

    @model_validator(mode="after")
    def _levels_fit_the_form(self) -> Factor:
        if isinstance(self.levels, list):
            if self.key is None:
                raise ValueError("a list of levels needs `key` (the mission key each value is set at)")
            names = [level_name(v) for v in self.levels]
            if len(set(names)) != len(names):
                raise ValueError(f"levels repeat: {names}")
        elif self.key is not None:
            raise ValueError("`key` goes with a list of levels; named levels carry their own overrides")
        return self

    def overrides(self) -> dict[str, dict[str, Any]]:
        """level name -> {dotted mission key: value}."""
        if isinstance(self.levels, list):
            assert self.key is not None
            return {level_name(v): {self.key: v} for v in self.levels}
        return dict(self.levels)


class QuickScale(Params):
    """A small version of the campaign (`--quick`): fewer trials, optionally fewer levels."""

    trials: StrictInt = Field(2, ge=1, le=MAX_TRIALS)
    levels: dict[str, list[str]] = Field(default_factory=dict, description="factor -> the levels kept")


class CampaignConfig(Params):
    version: Literal[1] = 1
    name: str = Field(max_length=200)
    description: str = ""
    mission: str = Field(max_length=1000, description="the base mission file, relative to the campaign file")
    seed: StrictInt = Field(0, ge=0, le=2**31 - 1)
    trials: StrictInt = Field(ge=1, le=MAX_TRIALS, description="trials per cell of the grid")
    timeout_s: StrictFloat = Field(900.0, gt=0, le=MAX_DURATION_S, description="wall time of one trial")
    set: dict[str, Any] = Field(default_factory=dict, description="mission overrides for every trial")
    factors: dict[str, Factor] = Field(default_factory=dict, max_length=20)
    paired: list[str] = Field(default_factory=list, description="factors left out of the seed")
    quick: QuickScale = QuickScale()
    report: Literal["generic", "seed000_failure_handling", "seed001_table5", "seed001_table6"] = "generic"
    record: Literal["failed", "all", "none"] = "failed"

    @model_validator(mode="after")
    def _names_known(self) -> CampaignConfig:
        unknown = [p for p in self.paired if p not in self.factors]
        if unknown:
            raise ValueError(f"paired: {unknown} are not factors ({', '.join(self.factors) or 'none'})")
        for name, kept in self.quick.levels.items():
            if name not in self.factors:
                raise ValueError(f"quick.levels: {name!r} is not a factor")
            missing = [k for k in kept if k not in self.factors[name].overrides()]
            if missing:
                raise ValueError(f"quick.levels.{name}: {missing} are not levels of {name}")
        return self


def level_name(value: Any) -> str:
    """A level's name as the store and the report show it (YAML's `on` reads as true)."""
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value)


@dataclass(frozen=True)
class TrialSpec:
    """One trial: what it runs and how it is named in the store."""

    trial_id: str  # "failure=drop,handling=on#3"
    cell: dict[str, str]  # factor -> level
    index: int
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)

    def spec_hash(self, mission_sha: str) -> str:
        """What makes a stored row this trial's: its id, seed and overrides, and the base mission."""
        blob = json.dumps([self.trial_id, self.seed, self.overrides, mission_sha], sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Campaign:
    config: CampaignConfig
    path: Path
    mission_path: Path
    trials: list[TrialSpec]
    quick: bool = False

    @property
    def cells(self) -> list[dict[str, str]]:
        return [t.cell for t in _unique_cells(self.trials)]

    @property
    def scale(self) -> str:
        """How much of the campaign this is: its quick scale, its first trials of each cell, or all."""
        if self.quick:
            return "quick"
        per_cell = len(self.trials) // max(1, len(self.cells))
        return "full" if per_cell >= self.config.trials else f"first {per_cell} of {self.config.trials} trials a cell"

    @cached_property
    def mission_sha(self) -> str:
        """The base mission file's hash, read once (it is in every trial's spec hash)."""
        return hashlib.sha256(self.mission_path.read_bytes()).hexdigest()[:16]

    def spec_hashes(self) -> dict[str, str]:
        """trial id -> the hash a stored row of it must carry (`--resume` checks them)."""
        sha = self.mission_sha
        return {t.trial_id: t.spec_hash(sha) for t in self.trials}


def cell_key(cell: dict[str, str]) -> str:
    return ",".join(f"{k}={v}" for k, v in cell.items())


def trial_seed(campaign_seed: int, cell: dict[str, str], index: int, paired: list[str]) -> int:
    """A 31-bit seed from the campaign seed, the cell's unpaired levels and the trial index."""
    seeded = {k: v for k, v in cell.items() if k not in paired}
    text = f"{campaign_seed}|{cell_key(seeded)}|{index}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF


def expand(config: CampaignConfig, *, quick: bool = False, trials: int | None = None) -> list[TrialSpec]:
    """Every trial of the grid, cell by cell in file order, then trial by trial; `trials`: only
    the first so many of each cell (the same trials as the full campaign's: it resumes into them)."""
    axes = []
    for name, factor in config.factors.items():
        levels = factor.overrides()
        if quick and name in config.quick.levels:
            levels = {k: levels[k] for k in config.quick.levels[name]}
        axes.append([(name, level, sets) for level, sets in levels.items()])
    trials_per_cell = config.quick.trials if quick else config.trials
    if trials is not None:
        trials_per_cell = min(trials_per_cell, trials)
    out = []
    for combo in itertools.product(*axes):
        cell = {name: level for name, level, _ in combo}
        overrides = dict(config.set)
        for _, _, sets in combo:
            overrides.update(sets)
        for i in range(trials_per_cell):
            seed = trial_seed(config.seed, cell, i, config.paired)
            out.append(TrialSpec(f"{cell_key(cell)}#{i}", cell, i, seed, overrides))
    return out


def load_campaign(
    path: str | Path,
    registry: Registry,
    *,
    quick: bool = False,
    sets: dict[str, Any] | None = None,
    trials: int | None = None,
) -> Campaign:
    """Read and check a campaign file: its schema, and the mission of every cell of its grid
    (checked as `pickfsm validate` checks a mission, before any trial runs: schema, components,
    the planner against the cell, the chart). ConfigError lists every problem, one line each."""
    from pickfsm.mission import preflight

    path = Path(path)
    data = read_yaml(path)
    if isinstance(data, dict) and sets:
        data = {**data, "set": {**(data.get("set") or {}), **sets}}
    try:
        config = CampaignConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError([f"{path}: {line}" for line in format_errors(exc, CampaignConfig)], located=True) from None
    mission_path = (path.parent / config.mission).resolve()
    try:
        mission_data = read_yaml(mission_path)
    except ConfigError as exc:
        raise ConfigError([f"{path}: mission: {line}" for line in exc.problems], located=True) from None
    specs = expand(config, quick=quick, trials=trials)
    problems: list[str] = []
    for cell in _unique_cells(specs):
        where = cell_key(cell.cell) or "every trial"
        try:
            loaded = mission_from_data(mission_data, registry, path=mission_path, overrides=cell.overrides)
        except ConfigError as exc:
            problems += [f"{path}: {where}: {line}" for line in exc.problems]
            continue
        problems += [f"{path}: {where}: {line}" for line in preflight(loaded)]
    if problems:
        raise ConfigError(list(dict.fromkeys(problems)), located=True)
    return Campaign(config, path, mission_path, specs, quick)


def _unique_cells(trials: list[TrialSpec]) -> list[TrialSpec]:
    seen: dict[str, TrialSpec] = {}
    for t in trials:
        seen.setdefault(cell_key(t.cell), t)
    return list(seen.values())
