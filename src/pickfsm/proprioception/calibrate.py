"""The contact threshold σ = μ_max + ε_safe from free open/close motions (seed 000 §3.3.2).

With nothing between the fingers the true fingertip force is zero, so
whatever F_g an estimator reports during free motions is its error: model
mismatch, the finger's inertia (the quasi-static balance ignores it),
viscous drag, sensor noise. μ_max = max |F_g| over them, and the contact
test F_g > σ (eq. 11) with σ = μ_max + ε_safe does not fire in free motion.

Only the samples away from the two stops count (`stop_margin_m` from
x_open and from the full-closure position, and `stop_memory_s` after the
fingers left one): at a stop the stop itself pushes on the finger, which is
a real external force, not an error, and the observer carries it for a few
1/K_o after.

For the momentum observer the same motions also identify the fingers'
viscous damping b (N·s/m at the fingertip), which the paper's model leaves
out: the observer is linear in b, so its F_g with b is F_g(0) − b·g with
g = F_g(0) − F_g(b = 1), and b is the least-squares fit of F_g(0) = b·g
over the free samples (closing and opening, so drag is told apart from
errors that depend on position only). μ_max is then taken with that b.

    log = record_free_motions(backend, model, cycles=5)
    cal = calibrate_contact(log, model, "momentum_observer", params, margin_n=0.15)
    cal.sigma_n, cal.damping_n_s_per_m
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pickfsm.config import ConfigError, read_yaml
from pickfsm.proprioception.contact import (
    ContactThresholds,
    QuasiStaticContactEstimator,
)
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.proprioception.observer import (
    MomentumObserverEstimator,
    MomentumObserverParams,
)
from pickfsm.proprioception.proprio_log import ProprioLog, ProprioRecorder
from pickfsm.safeio import FileProblem, describe_os_error, read_input, write_atomic
from pickfsm.yamledit import TopLevelBlock, top_level_block
from pickfsm.yamlfile import YamlProblem, load_yaml

ESTIMATORS = ("quasistatic", "momentum_observer")
PARAMS = {"quasistatic": ContactThresholds, "momentum_observer": MomentumObserverParams}


class CalibrationError(ValueError):
    """Calibration cannot be done or written; one line per problem."""

    def __init__(self, problems: list[str] | str) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


@dataclass(frozen=True)
class ContactCalibration:
    estimator: str
    mu_max_n: float  # max |F_g| over the free samples
    margin_n: float  # ε_safe
    sigma_n: float  # μ_max + ε_safe
    samples: int  # free samples used
    t_at_max_s: float  # when |F_g| peaked
    f_at_max_n: float  # signed F_g there
    damping_n_s_per_m: float | None = None  # fitted (momentum observer), else None
    mu_max_without_damping_n: float | None = None  # μ_max with b = 0, for comparison

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


# ----------------------------------------------------------------------- estimators


def estimator_params(name: str, values: dict[str, Any]) -> ContactThresholds:
    """The estimator's params from a components.contact spec (fields it does not take are left out)."""
    if name not in PARAMS:
        raise CalibrationError(f"estimator {name!r}: calibration knows {', '.join(ESTIMATORS)}")
    model = PARAMS[name]
    return model(**{k: v for k, v in values.items() if k in model.model_fields})


def make_estimator(name: str, params: ContactThresholds, model: GripperModel) -> Any:
    if name == "momentum_observer":
        assert isinstance(params, MomentumObserverParams)
        return MomentumObserverEstimator(params, model)
    return QuasiStaticContactEstimator(params, model)


def estimator_forces(estimator: Any, log: ProprioLog) -> np.ndarray:
    """F_g at every sample of the log, the estimator fed batch by batch as recorded (NaN: skipped)."""
    out = np.full(len(log), np.nan)
    captured: list[np.ndarray] = []
    forces = estimator.forces

    def tap(batch: Any, valid: np.ndarray) -> np.ndarray:
        f = forces(batch, valid)
        captured.append(np.asarray(valid, dtype=bool))
        captured.append(f)
        return f

    estimator.forces = tap
    try:
        start = 0
        for batch in log.batches():
            captured.clear()
            estimator.update(batch)
            if captured:
                seg = out[start : start + len(batch)]
                seg[captured[0]] = captured[1]
            start += len(batch)
    finally:
        del estimator.forces
    return out


def free_motion_mask(
    x_f_m: np.ndarray,
    model: GripperModel,
    stop_margin_m: float = 1e-3,
    stamp: np.ndarray | None = None,
    stop_memory_s: float = 0.0,
) -> np.ndarray:
    """Samples away from both stops (open: x_open; closed: closed_x_f_m), and, given the stamps,
    at least stop_memory_s after the last sample at a stop."""
    x = np.asarray(x_f_m, dtype=float)
    with np.errstate(invalid="ignore"):
        away = (x > model.closed_x_f_m + stop_margin_m) & (x < model.x_open_m - stop_margin_m)
    if stamp is None or stop_memory_s <= 0:
        return away
    t = np.asarray(stamp, dtype=float)
    at_stop = ~away & np.isfinite(x) & np.isfinite(t)
    last = np.maximum.accumulate(np.where(at_stop, t, -np.inf))
    with np.errstate(invalid="ignore"):
        return away & ~(t - last < stop_memory_s)


def calibrate_contact(
    log: ProprioLog,
    model: GripperModel,
    estimator: str,
    params: ContactThresholds | None = None,
    *,
    margin_n: float = 0.15,
    fit_damping: bool = True,
    stop_margin_m: float = 1e-3,
    stop_memory_s: float = 0.025,
) -> ContactCalibration:
    """μ_max of the estimator over the free motions in `log`, σ = μ_max + ε_safe."""
    if not margin_n >= 0 or not math.isfinite(margin_n):
        raise CalibrationError(f"ε_safe must be a finite number >= 0, got {margin_n}")
    params = params if params is not None else PARAMS[estimator]()
    mask = free_motion_mask(log.x_f_m, model, stop_margin_m, log.stamp, stop_memory_s)
    if int(mask.sum()) < 50:
        raise CalibrationError(
            f"only {int(mask.sum())} samples away from the stops: the fingers did not open and close freely "
            "(check that nothing is between them, or give more cycles)"
        )
    damping = None
    before = None
    if estimator == "momentum_observer" and fit_damping:
        assert isinstance(params, MomentumObserverParams)
        observer = params  # the narrowed type, for the closure (params is reassigned below)

        def with_damping(b: float) -> np.ndarray:
            p = observer.model_copy(update={"damping_n_s_per_m": b})
            return estimator_forces(make_estimator(estimator, p, model), log)

        f0, f1 = with_damping(0.0), with_damping(1.0)
        g = f0 - f1
        ok = mask & np.isfinite(f0) & np.isfinite(g)
        denom = float(np.sum(g[ok] ** 2))
        damping = max(0.0, float(np.sum(f0[ok] * g[ok]) / denom)) if denom > 0 else 0.0
        damping = float(f"{damping:.3g}")
        before = float(np.max(np.abs(f0[ok]))) if ok.any() else math.nan
        params = params.model_copy(update={"damping_n_s_per_m": damping})
    f = estimator_forces(make_estimator(estimator, params, model), log)
    ok = mask & np.isfinite(f)
    if not ok.any():
        raise CalibrationError("the estimator gave no force on the free samples (all NaN?)")
    idx = np.flatnonzero(ok)
    i = int(idx[np.argmax(np.abs(f[idx]))])
    mu_max = float(abs(f[i]))
    return ContactCalibration(
        estimator=estimator,
        mu_max_n=mu_max,
        margin_n=float(margin_n),
        sigma_n=round(mu_max + margin_n, 3),
        samples=int(ok.sum()),
        t_at_max_s=float(log.stamp[i]),
        f_at_max_n=float(f[i]),
        damping_n_s_per_m=damping,
        mu_max_without_damping_n=before,
    )


# ----------------------------------------------------------------------- recording free motions


def record_free_motions(
    backend: Any,
    model: GripperModel,
    *,
    cycles: int = 5,
    forces_n: Sequence[float] = (4.0, 8.0),
    tick_s: float = 0.01,
    settle_s: float = 0.3,
    max_close_s: float = 1.5,
    max_open_s: float = 1.0,
    dwell_s: float = 0.1,
) -> ProprioLog:
    """Close and open the (empty) gripper `cycles` times where the arm stands; every sample read.

    Each close runs until the fingers have been closed for `dwell_s` (or
    `max_close_s`), each open until they have been open for `dwell_s`.
    The log's ticks are labelled free_close / free_open for the plot.
    """
    if cycles < 1:
        raise CalibrationError("--cycles must be at least 1")
    if not forces_n or any(not (f > 0 and math.isfinite(f)) for f in forces_n):
        raise CalibrationError("closing forces must be positive numbers")
    motions = _FreeMotions(backend, model, tick_s, dwell_s)
    backend.gripper.open()
    motions.run_until("free_open", motions.is_open, max(settle_s, max_open_s))
    for i in range(cycles):
        backend.gripper.close(float(forces_n[i % len(forces_n)]))
        motions.run_until("free_close", motions.is_closed, max_close_s)
        backend.gripper.open()
        motions.run_until("free_open", motions.is_open, max_open_s)
    log = motions.recorder.to_log()
    log.meta.update(
        {
            "kind": "free_motions",
            "cycles": cycles,
            "forces_n": list(map(float, forces_n)),
            "tick_s": tick_s,
            "gripper": model.model_dump(),
        }
    )
    return log


class _FreeMotions:
    """Steps the backend tick by tick, recording every sample read, and follows the finger position."""

    def __init__(self, backend: Any, model: GripperModel, tick_s: float, dwell_s: float) -> None:
        self.backend, self.model, self.tick_s, self.dwell_s = backend, model, tick_s, dwell_s
        self.clock = backend.clock
        self.recorder = ProprioRecorder()
        self.last_x = model.x_open_m  # the last finite x_f read

    def is_open(self, x: float) -> bool:
        return x >= self.model.x_open_m - 1e-3

    def is_closed(self, x: float) -> bool:
        return x <= self.model.closed_x_f_m

    def tick(self, label: str) -> None:
        self.backend.step(self.tick_s)
        batch = self.backend.proprio.read()
        self.recorder.record_batch(batch)
        self.recorder.record_tick(self.clock.now(), (label,), None)
        xs = batch.x_f_m[np.isfinite(batch.x_f_m)]
        if len(xs):
            self.last_x = float(xs[-1])

    def run_until(self, label: str, done: Callable[[float], bool], limit_s: float) -> None:
        """Tick until `done(x_f)` has held for dwell_s, or for limit_s at most."""
        held = 0.0
        t = 0.0
        while t < limit_s - 1e-9:
            self.tick(label)
            t += self.tick_s
            held = held + self.tick_s if done(self.last_x) else 0.0
            if held >= self.dwell_s - 1e-9:
                break


# ----------------------------------------------------------------------- writing σ into the cell file


def write_contact_params(path: str | Path, values: dict[str, Any], default_name: str = "quasistatic") -> bool:
    """Set components.contact.<key> = value in the cell file; True when its comments and layout were kept.

    The edit is made in the text (the `contact:` entry under the top-level
    `components:`, flow `{...}` on one line or a block mapping) and checked by
    parsing the result; a layout it does not understand falls back to
    `yaml.safe_dump` of the whole file (same values, comments lost).
    """
    path = Path(path)
    try:
        data = read_yaml(path)
        text = read_input(path).decode("utf-8")
    except (ConfigError, FileProblem) as exc:
        raise CalibrationError(getattr(exc, "problems", None) or [str(exc)]) from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: a cell config must be a mapping of keys")
    wanted = copy.deepcopy(data)
    comps = wanted.get("components")
    if comps is None:
        comps = wanted["components"] = {}
    if not isinstance(comps, dict):
        raise CalibrationError(f"{path}: components: must be a mapping")
    contact = comps.get("contact")
    had_contact = contact is not None
    if contact is None:
        contact = comps["contact"] = {"name": default_name}
    if not isinstance(contact, dict):
        raise CalibrationError(f"{path}: components.contact: must be a mapping")
    contact.update(values)
    edited = _edit_contact(text, values, None if had_contact else contact)
    kept = False
    if edited is not None:
        try:
            kept = load_yaml(edited) == wanted
        except YamlProblem:
            kept = False
    if edited is None or not kept:  # (kept implies edited is not None)
        edited = yaml.safe_dump(wanted, sort_keys=False, default_flow_style=None, allow_unicode=True)
    try:
        write_atomic(path, edited)
    except FileProblem as exc:
        raise CalibrationError(f"--write: {exc}") from None
    except OSError as exc:
        raise CalibrationError(f"--write {path}: not written: {describe_os_error(exc)}") from None
    return kept


def _scalar(v: Any) -> str:
    out = yaml.safe_dump(v, default_flow_style=True).strip()
    return out[:-3].strip() if out.endswith("...") else out  # the document-end marker of a bare scalar


def _flow(mapping: dict[str, Any]) -> str:
    return "{" + ", ".join(f"{k}: {_scalar(v)}" for k, v in mapping.items()) + "}"


def _edit_contact(text: str, values: dict[str, Any], new_spec: dict[str, Any] | None) -> str | None:
    """The text with components.contact edited in place, its comments and layout kept; None
    for a layout it does not edit. `new_spec`: the entry to add when the cell has none."""
    b = top_level_block(text, "components")
    if b is None:
        return None
    if new_spec is not None:  # no contact entry: add one at the end of the block
        return _insert(b.lines, b.body[-1] + 1, f"{' ' * b.child}contact: {_flow(new_spec)}{b.newline}", b.newline)
    key = b.child_key("contact")
    if key is None:
        return None
    after = b.lines[key].rstrip("\r\n").split(":", 1)[1].strip()
    if after.startswith("{"):
        return _edit_flow_entry(b, key, after, values)
    if after and not after.startswith("#"):
        return None
    return _edit_block_entry(b, key, values)


def _insert(lines: list[str], at: int, added: str, newline: str) -> str:
    """The lines with `added` put before line `at` (the line above it ended first, if it was not)."""
    prefix = "".join(lines[:at])
    if not prefix.endswith(("\n", "\r")):
        prefix += newline
    return prefix + added + "".join(lines[at:])


def _edit_flow_entry(b: TopLevelBlock, key: int, after: str, values: dict[str, Any]) -> str | None:
    """`contact: {...}` on one line: the mapping written again with the values set (what follows it kept)."""
    end = _closing_brace(after)
    if end < 0:
        return None
    try:
        spec = yaml.safe_load(after[: end + 1])
    except yaml.YAMLError:
        return None
    if not isinstance(spec, dict):
        return None
    ending = b.lines[key][len(b.lines[key].rstrip("\r\n")) :]
    b.lines[key] = f"{' ' * b.child}contact: {_flow({**spec, **values})}{after[end + 1 :]}{ending}"
    return "".join(b.lines)


def _closing_brace(text: str) -> int:
    """Index of the `}` that closes the `{` text starts with; -1 if none does."""
    depth = 0
    for j, ch in enumerate(text):
        depth += ch == "{"
        depth -= ch == "}"
        if depth == 0:
            return j
    return -1


def _edit_block_entry(b: TopLevelBlock, key: int, values: dict[str, Any]) -> str | None:
    """`contact:` with its keys on the lines below: each value set on its own line (its
    comment kept), the keys it lacks added after its last line."""
    kids = []
    for i in b.body:
        if i <= key:
            continue
        if b.indent(i) <= b.child:
            break
        kids.append(i)
    if not kids:
        return None
    grand = b.indent(kids[0])
    pending = dict(values)
    for i in kids:
        if b.indent(i) == grand:
            _set_value(b.lines, i, pending)
    if not pending:
        return "".join(b.lines)
    added = "".join(f"{' ' * grand}{k}: {_scalar(v)}{b.newline}" for k, v in pending.items())
    return _insert(b.lines, kids[-1] + 1, added, b.newline)


def _set_value(lines: list[str], i: int, pending: dict[str, Any]) -> None:
    """Line i's value replaced when its key is one of `pending`, which then drops it."""
    text = lines[i].rstrip("\r\n")
    m = re.match(r"^(\s*)([A-Za-z_][\w]*)(\s*:\s*)([^#]*?)(\s*#.*)?$", text)
    if m and m.group(2) in pending:
        value = _scalar(pending.pop(m.group(2)))
        lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{value}{m.group(5) or ''}{lines[i][len(text) :]}"
