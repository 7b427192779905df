"""Recording the gripper's proprioception during a mission, to one .npz file, and reading it back.

    recorder = ProprioRecorder()
    recorder.attach(mission)              # before run(): wraps the sensor read and the estimator
    mission.run(on_tick=recorder.on_tick)
    recorder.save("run.npz")
    log = load_proprio_log("run.npz")

`attach(run)` replaces `run.services.proprio.read` (an instance attribute on
the driver object, so the states are untouched) with a wrapper that keeps
every batch the supervisor reads, and taps the contact estimator's per-sample
F_g (`forces`, for estimators built on ContactEstimatorBase). `on_tick(run)`
attaches itself if `attach` was not called (then the batch of the first tick,
read before the first on_tick, is not in the log; `meta["first_tick_missed"]`
says so), and records the tick: the time, the ContactReading the supervisor
put in the context, the active leaf states. The transitions are taken from
the machine's trace when the log is built.

The .npz layout (format "pickfsm.proprio/1"; n samples, m reads, T ticks, E transitions):

    format          ()    str    "pickfsm.proprio/1"
    meta            ()    str    JSON: sigma_n, delta_n, k, estimator, mission, gripper model, notes
    stamp           (n,)  float  sample time, s (the backend clock)
    p1_kpa, p2_kpa  (n,)  float  active / passive bellows pressure, kPa (NaN: the sensor gave none)
    x_f_m           (n,)  float  finger position, m
    f_g_n           (n,)  float  the estimator's F_g at the sample (NaN: skipped, or not tapped)
    read_end        (m,)  int    end index (exclusive) of each read's batch in the sample arrays
    tick_t          (T,)  float  machine time at the end of the tick, s
    tick_read_end   (T,)  int    samples read by the end of the tick (aligns ticks with samples)
    tick_leaf       (T,)  int    index into leaf_names of the tick's active leaf states
    leaf_names      (L,)  str    "A|B" joins several active leaves (orthogonal regions)
    contact_stamp, contact_f_g_n, contact_f_g_max_n, contact_delta_min_n, contact_x_f_m
                    (T,)  float  the tick's ContactReading (NaN when there was none)
    contact, contact_lost, contact_valid
                    (T,)  bool   its decisions (False when there was none)
    contact_gap     (T,)  int    its count of skipped samples
    tr_t            (E,)  float  transition time, s
    tr_source, tr_target, tr_event, tr_reason, tr_via
                    (E,)  str    from the machine's trace
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.safeio import write_atomic
from pickfsm.types import ContactReading, ProprioBatch

FORMAT = "pickfsm.proprio/1"
READING_FLOATS = ("stamp", "f_g_n", "f_g_max_n", "delta_min_n", "x_f_m")
READING_BOOLS = {"contact": "contact", "contact_lost": "contact_lost", "valid": "contact_valid"}  # field: array


class ProprioLogError(ValueError):
    """A file that is not a readable proprioception log; the message says why."""


@dataclass
class ProprioLog:
    """A recorded proprioception log (see the module docstring for the fields)."""

    stamp: np.ndarray
    p1_kpa: np.ndarray
    p2_kpa: np.ndarray
    x_f_m: np.ndarray
    f_g_n: np.ndarray
    read_end: np.ndarray
    tick_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tick_read_end: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tick_leaf: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    leaf_names: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))
    contact: dict[str, np.ndarray] = field(default_factory=dict)  # the ContactReading fields, per tick
    transitions: dict[str, np.ndarray] = field(default_factory=dict)  # t, source, target, event, reason, via
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp.shape[0])

    def batches(self) -> list[ProprioBatch]:
        """The batches as they were read, in order."""
        out = []
        start = 0
        for end in self.read_end.tolist():
            out.append(
                ProprioBatch(
                    self.stamp[start:end], self.p1_kpa[start:end], self.p2_kpa[start:end], self.x_f_m[start:end]
                )
            )
            start = end
        return out

    def tick_states(self) -> list[str]:
        """The active leaf states of each tick ("A|B" for several)."""
        names = self.leaf_names.tolist()
        return [names[i] if i >= 0 else "" for i in self.tick_leaf.tolist()]

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        arrays: dict[str, Any] = {
            "format": np.array(FORMAT),
            "meta": np.array(json.dumps(self.meta, sort_keys=True, default=str)),
            "stamp": self.stamp,
            "p1_kpa": self.p1_kpa,
            "p2_kpa": self.p2_kpa,
            "x_f_m": self.x_f_m,
            "f_g_n": self.f_g_n,
            "read_end": self.read_end.astype(np.int64),
            "tick_t": self.tick_t,
            "tick_read_end": self.tick_read_end.astype(np.int64),
            "tick_leaf": self.tick_leaf.astype(np.int64),
            "leaf_names": np.asarray(self.leaf_names, dtype=str),
        }
        ticks = len(self.tick_t)
        for name in READING_FLOATS:
            arrays[f"contact_{name}"] = self.contact.get(name, np.full(ticks, np.nan))
        for name, key in READING_BOOLS.items():
            arrays[key] = self.contact.get(name, np.zeros(ticks, dtype=bool))
        arrays["contact_gap"] = self.contact.get("gap", np.zeros(ticks, dtype=np.int64))
        for name in ("t", "source", "target", "event", "reason", "via"):
            default = np.zeros(0) if name == "t" else np.zeros(0, dtype=str)
            arrays[f"tr_{name}"] = self.transitions.get(name, default)
        buffer = io.BytesIO()  # to this very name (np.savez would append ".npz"), all or nothing
        np.savez_compressed(buffer, **arrays)
        write_atomic(path, buffer.getvalue())
        return path


def load_proprio_log(path: str | Path) -> ProprioLog:
    """Read a log written by ProprioLog.save (ProprioRecorder.save, `pickfsm calibrate contact --save-log`)."""
    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise ProprioLogError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise ProprioLogError(f"{path}: not a .npz proprioception log ({exc})") from None
    with z:
        if "format" not in z.files or str(z["format"]) != FORMAT:
            raise ProprioLogError(f"{path}: not a proprioception log (format {FORMAT!r} expected)")
        missing = [k for k in ("stamp", "p1_kpa", "p2_kpa", "x_f_m", "read_end") if k not in z.files]
        if missing:
            raise ProprioLogError(f"{path}: missing arrays {', '.join(missing)}")
        n = z["stamp"].shape[0]
        if any(z[k].shape != (n,) for k in ("p1_kpa", "p2_kpa", "x_f_m")):
            raise ProprioLogError(f"{path}: the sample arrays differ in length")
        get = lambda k, default: z[k] if k in z.files else default  # noqa: E731
        read_end = get("read_end", np.array([n]))
        if len(read_end) and (read_end[-1] != n or np.any(np.diff(read_end) < 0)):
            raise ProprioLogError(f"{path}: read_end does not partition the {n} samples")
        contact = {name: z[f"contact_{name}"] for name in READING_FLOATS if f"contact_{name}" in z.files}
        for name, key in [*READING_BOOLS.items(), ("gap", "contact_gap")]:
            if key in z.files:
                contact[name] = z[key]
        transitions = {
            name: z[f"tr_{name}"]
            for name in ("t", "source", "target", "event", "reason", "via")
            if f"tr_{name}" in z.files
        }
        try:
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
        except json.JSONDecodeError:
            meta = {}
        return ProprioLog(
            stamp=z["stamp"],
            p1_kpa=z["p1_kpa"],
            p2_kpa=z["p2_kpa"],
            x_f_m=z["x_f_m"],
            f_g_n=get("f_g_n", np.full(n, np.nan)),
            read_end=read_end,
            tick_t=get("tick_t", np.zeros(0)),
            tick_read_end=get("tick_read_end", np.zeros(0, dtype=np.int64)),
            tick_leaf=get("tick_leaf", np.zeros(0, dtype=np.int64)),
            leaf_names=get("leaf_names", np.zeros(0, dtype=str)),
            contact=contact,
            transitions=transitions,
            meta=meta if isinstance(meta, dict) else {},
        )


class ProprioRecorder:
    """Keeps the raw batches, the per-sample F_g, the per-tick readings and states of a run."""

    def __init__(self) -> None:
        self._batches: list[ProprioBatch] = []
        self._forces: list[np.ndarray] = []  # per batch, NaN where the estimator gave nothing
        self._ticks: list[tuple[float, int, str, ContactReading | None]] = []
        self._samples = 0
        self._machine: Any = None
        self._restore: list[tuple[Any, str, Any]] = []
        self._last: ProprioBatch | None = None
        self.meta: dict[str, Any] = {}

    # ------------------------------------------------------------------ wiring

    @property
    def attached(self) -> bool:
        return bool(self._restore) or self._machine is not None

    def attach(self, run: Any) -> None:
        """Start recording a MissionRun (call before run.run())."""
        services = run.services
        self._wrap(services.proprio, "read", self._reading_wrapper)
        contact = services.contact
        if callable(getattr(contact, "forces", None)):
            self._wrap(contact, "forces", self._forces_wrapper)
        self._machine = run.machine
        self.meta.update(_estimator_meta(contact))
        config = getattr(run, "config", None)
        if config is not None:
            self.meta["mission"] = getattr(config, "name", "")
            cell = getattr(config, "cell", None)
            if cell is not None:
                self.meta["cell"] = getattr(cell, "name", "")
                gripper = getattr(cell, "gripper", None)
                if gripper is not None and hasattr(gripper, "model_dump"):
                    self.meta["gripper"] = gripper.model_dump()
        self.meta.setdefault("seed", getattr(run, "seed", None))

    def detach(self) -> None:
        """Put the wrapped methods back."""
        for obj, name, before in reversed(self._restore):
            if before is None:
                try:
                    delattr(obj, name)
                except AttributeError:
                    pass
            else:
                setattr(obj, name, before)
        self._restore.clear()

    def _wrap(self, obj: Any, name: str, make: Any) -> None:
        original = getattr(obj, name)
        before = obj.__dict__.get(name) if hasattr(obj, "__dict__") else None
        try:
            setattr(obj, name, make(original))
        except (AttributeError, TypeError) as exc:
            raise TypeError(
                f"cannot record {type(obj).__name__}.{name}: the object does not allow it ({exc})"
            ) from None
        self._restore.append((obj, name, before))

    def _reading_wrapper(self, read: Any) -> Any:
        def recording_read(*args: Any, **kwargs: Any) -> ProprioBatch:
            batch = read(*args, **kwargs)
            self.record_batch(batch)
            return batch

        return recording_read

    def _forces_wrapper(self, forces: Any) -> Any:
        def recording_forces(batch: ProprioBatch, valid: np.ndarray) -> np.ndarray:
            out = forces(batch, valid)
            if batch is self._last and self._forces:
                full = np.full(len(batch), np.nan)
                full[np.asarray(valid, dtype=bool)] = out
                self._forces[-1] = full
            return out

        return recording_forces

    # ------------------------------------------------------------------ recording

    def record_batch(self, batch: ProprioBatch, forces: np.ndarray | None = None) -> None:
        """One batch as read from the sensor (and, optionally, F_g at each of its samples)."""
        self._batches.append(batch)
        self._forces.append(np.full(len(batch), np.nan) if forces is None else np.asarray(forces, dtype=float))
        self._samples += len(batch)
        self._last = batch

    def record_tick(self, t: float, leaves: tuple[str, ...] | list[str], reading: ContactReading | None) -> None:
        self._ticks.append((float(t), self._samples, "|".join(leaves), reading))

    def on_tick(self, run: Any) -> None:
        """The MissionRun on_tick hook."""
        if not self.attached:
            self.attach(run)
            self.meta["first_tick_missed"] = True
        m = run.machine
        self._machine = m
        self.record_tick(m.now, m.active_leaves, m.context.get("contact"))

    # ------------------------------------------------------------------ output

    def to_log(self) -> ProprioLog:
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
        b = self._batches
        leaf_names: list[str] = []
        index: dict[str, int] = {}
        tick_leaf = []
        for _, _, leaf, _ in self._ticks:
            if leaf not in index:
                index[leaf] = len(leaf_names)
                leaf_names.append(leaf)
            tick_leaf.append(index[leaf])
        contact: dict[str, np.ndarray] = {}
        readings = [r for _, _, _, r in self._ticks]
        for name in READING_FLOATS:
            contact[name] = np.array([getattr(r, name) if r is not None else np.nan for r in readings], dtype=float)
        for name in READING_BOOLS:
            contact[name] = np.array([bool(getattr(r, name)) if r is not None else False for r in readings], dtype=bool)
        contact["gap"] = np.array([int(r.gap) if r is not None else 0 for r in readings], dtype=np.int64)
        transitions: dict[str, np.ndarray] = {}
        trace = list(self._machine.trace) if self._machine is not None else []
        transitions["t"] = np.array([rec.t for rec in trace], dtype=float)
        for name in ("source", "target", "event", "reason", "via"):
            transitions[name] = np.array([str(getattr(rec, name)) for rec in trace], dtype=str)
        return ProprioLog(
            stamp=cat([x.stamp for x in b]),
            p1_kpa=cat([x.p1_kpa for x in b]),
            p2_kpa=cat([x.p2_kpa for x in b]),
            x_f_m=cat([x.x_f_m for x in b]),
            f_g_n=cat(self._forces),
            read_end=np.cumsum([len(x) for x in b], dtype=np.int64),
            tick_t=np.array([t for t, _, _, _ in self._ticks], dtype=float),
            tick_read_end=np.array([n for _, n, _, _ in self._ticks], dtype=np.int64),
            tick_leaf=np.array(tick_leaf, dtype=np.int64),
            leaf_names=np.array(leaf_names, dtype=str),
            contact=contact,
            transitions=transitions,
            meta=dict(self.meta),
        )

    def save(self, path: str | Path) -> Path:
        """Write the .npz log; returns its path."""
        return self.to_log().save(path)


def _estimator_meta(contact: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"estimator": type(contact).__name__}
    for key in ("sigma_n", "delta_n", "k"):
        value = getattr(contact, key, None)
        if value is not None:
            out[key] = value
    params = getattr(contact, "params", None)
    if params is not None and hasattr(params, "model_dump"):
        out["estimator_params"] = params.model_dump()
    return out
