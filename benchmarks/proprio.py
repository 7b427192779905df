"""Proprioceptive contact and contact-loss detection over the pybullet cell (seed 000 §3.3, §4.3).

The harness drives the simulated cell directly (no mission): for each cycle
it puts the arm above a part, descends, closes with a commanded force, lifts,
moves to the bin and holds, and then the part is lost in one of three ways:

- drop: the world's `drop` failure knocks the held part out of the fingers
  (rigid cuboid and soft block);
- slip: a heavy cuboid (0.6 kg, friction 0.5) held at 4 N slides out while
  it is lifted (seed 000 §4.3.3);
- pop: the world's `pop_out` failure pops the part out of the fingers while
  the grasp is building (seed 000 Fig. 10B).

The sequencing uses the simulator's ground truth (the harness is an
evaluator); the estimators see only what the sensors publish. Every batch of
samples the gripper published (one per 10 ms tick) is kept, and the
estimators replay it afterwards, each exactly as the mission's supervisor
would feed it (reset at each close), so both see the same data. Peer: the
quasi-static estimator, side by side with the momentum observer.

Tables: contact force RMSE against the oracle while in contact; false
contact-loss events over the stable part of every grasp (contact, lift,
move, hold); every injected loss detected or not, with the latency from the
true loss (the first sample at which the oracle force is more than Δ below
its maximum of the previous 20 ms) in samples and ms; contact detection on
rigid and soft parts; μ_max over free open/close motions; throughput of
each estimator chain on one core.

    python benchmarks/proprio.py                  # 90 rigid + 20 soft drops, 20 slips, 10 pops
    python benchmarks/proprio.py --quick          # a few of each (about 20 s)
    python benchmarks/proprio.py --dump runs.npz  # keep the raw data; --from-dump runs.npz re-analyses it
    python benchmarks/proprio.py --from-dump runs.npz --k-o 150 --window 8
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.proprioception.calibrate import calibrate_contact, free_motion_mask
from pickfsm.proprioception.contact import ContactThresholds, QuasiStaticContactEstimator
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.proprioception.observer import MomentumObserverEstimator, MomentumObserverParams
from pickfsm.types import ProprioBatch

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "configs" / "pybullet_cell.yaml"
TICK_S = 0.01

# The parts, each at its own place on the table; one bin takes them all.
PARTS: dict[str, dict[str, Any]] = {
    "rigid": {"shape": "cuboid", "position_m": (0.48, -0.12), "mass_kg": 0.2, "friction": 0.6},
    "soft": {"shape": "soft", "position_m": (0.48, 0.02), "mass_kg": 0.1, "friction": 0.8},
    "heavy": {"shape": "cuboid", "position_m": (0.58, -0.06), "mass_kg": 0.6, "friction": 0.5},
    "pop": {"shape": "cuboid", "position_m": (0.58, 0.08), "mass_kg": 0.1, "friction": 0.6},
}
SIZE_M = (0.05, 0.03, 0.03)
BIN = {"position_m": [0.35, 0.42, 0.0], "categories": list(PARTS)}
HOLD_S = 0.3  # still over the bin before the drop
POP_AFTER_S = 0.45  # after contact, plus the time the grip takes to build (F / 7.5 N/s)
LOOKBACK = 20  # samples: a true loss is the force falling Δ below its max over this many
SAMPLE_S = 1e-3  # the gripper publishes at 1 kHz: latencies are counted in its samples


@dataclass
class Cycle:
    part: str
    kind: str  # drop | slip | pop
    force_n: float
    t_close: float = math.nan
    t_lift: float = math.nan
    t_move: float = math.nan
    t_hold: float = math.nan
    t_inject: float = math.nan  # when the failure was due (drop) or could start (slip: lift, pop: contact)
    t_open: float = math.nan
    t_end: float = math.nan
    close_tick: int = -1
    notes: list[str] = field(default_factory=list)


@dataclass
class Dataset:
    """Every tick's batch, the oracle force at each sample, the cycles, the gripper models."""

    samples: np.ndarray  # (n, 4): stamp, P1, P2, x_f
    tick_end: np.ndarray  # (ticks,): end index of each tick's batch in samples
    truth: np.ndarray  # (n,): oracle fingertip force at the sample (NaN where not logged)
    cycles: list[Cycle]
    nominal: GripperModel
    true_model: GripperModel
    free: tuple[int, int]  # sample range of the free open/close motions
    sim_s: float
    wall_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def finger_damping(self) -> float:
        return float(self.meta.get("finger_damping", float("nan")))

    def free_log(self) -> Any:
        """The free open/close motions as a ProprioLog, batch by batch."""
        from pickfsm.proprioception.proprio_log import ProprioRecorder

        a, b = self.free
        rec = ProprioRecorder()
        starts = np.concatenate([[0], self.tick_end[:-1]])
        for s0, e0 in zip(starts, self.tick_end, strict=False):
            lo, hi = max(s0, a), min(e0, b)
            if hi > lo:
                s = self.samples[lo:hi]
                rec.record_batch(ProprioBatch(s[:, 0], s[:, 1], s[:, 2], s[:, 3]))
        return rec.to_log()

    def save(self, path: Path) -> None:
        fields = [
            "part",
            "kind",
            "force_n",
            "t_close",
            "t_lift",
            "t_move",
            "t_hold",
            "t_inject",
            "t_open",
            "t_end",
            "close_tick",
        ]
        table = {f"cycle_{f}": np.array([getattr(c, f) for c in self.cycles]) for f in fields}
        # numpy's stub takes a ** mapping for its allow_pickle flag
        np.savez_compressed(
            path,
            samples=self.samples,
            tick_end=self.tick_end,
            truth=self.truth,
            free=np.array(self.free),
            nominal=self.nominal.model_dump_json(),
            true_model=self.true_model.model_dump_json(),
            timing=np.array([self.sim_s, self.wall_s]),
            meta=json.dumps(self.meta),
            **table,  # type: ignore[arg-type]
        )

    @staticmethod
    def load(path: Path) -> Dataset:
        z = np.load(path)
        n = len(z["cycle_part"])
        cycles = []
        for i in range(n):
            c = Cycle(str(z["cycle_part"][i]), str(z["cycle_kind"][i]), float(z["cycle_force_n"][i]))
            for f in ("t_close", "t_lift", "t_move", "t_hold", "t_inject", "t_open", "t_end"):
                setattr(c, f, float(z[f"cycle_{f}"][i]))
            c.close_tick = int(z["cycle_close_tick"][i])
            cycles.append(c)
        return Dataset(
            z["samples"],
            z["tick_end"],
            z["truth"],
            cycles,
            GripperModel.model_validate_json(str(z["nominal"])),
            GripperModel.model_validate_json(str(z["true_model"])),
            (int(z["free"][0]), int(z["free"][1])),
            float(z["timing"][0]),
            float(z["timing"][1]),
            json.loads(str(z["meta"])) if "meta" in z.files else {},
        )


# ----------------------------------------------------------------------- simulation


def schedule(n_rigid: int, n_soft: int, n_slip: int, n_pop: int, seed: int) -> list[Cycle]:
    forces = (4.0, 6.0, 8.0)
    cycles = [Cycle("rigid", "drop", forces[i % 3]) for i in range(n_rigid)]
    cycles += [Cycle("soft", "drop", (4.0, 6.0)[i % 2]) for i in range(n_soft)]
    cycles += [Cycle("heavy", "slip", 4.0) for _ in range(n_slip)]
    cycles += [Cycle("pop", "pop", (4.0, 8.0)[i % 2]) for i in range(n_pop)]
    order = np.random.default_rng(seed).permutation(len(cycles))
    return [cycles[i] for i in order]


def _mission(registry: Any, failures: list[dict[str, Any]], mismatch: float | None, seed: int) -> tuple[Any, Any]:
    """(loaded mission, build context) of the benchmark's cell: every part on the table, one bin,
    the scripted `failures`. The harness drives the cell itself: the components are never built."""
    from pickfsm.build import BuildContext, bins_from_config
    from pickfsm.config import mission_from_data, read_yaml

    scenario: dict[str, Any] = {
        "parts": [
            {
                "category": name,
                "size_m": list(SIZE_M),
                **{k: (list(v) if isinstance(v, tuple) else v) for k, v in p.items()},
            }
            for name, p in PARTS.items()
        ],
        "failures": failures,
    }
    if mismatch is not None:
        scenario["gripper_mismatch"] = mismatch
    cell = read_yaml(CELL)
    cell["backend"]["true_force_log"] = True  # the oracle's force beside the estimates
    data = {
        "version": 1,
        "name": "proprio-benchmark",
        "cell": cell,
        "scenario": scenario,
        "components": {"pose": {"name": "table_plane"}},  # the benchmark builds no detector or tracker
        "bins": {"all": BIN},
    }
    loaded = mission_from_data(data, registry, path=ROOT / "benchmarks" / "proprio.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), seed)
    return loaded, build


def _pick_place_plans(loaded: Any, build: Any, homes: dict[str, np.ndarray]) -> dict[str, Any]:
    """One pick-and-place plan per part, from the survey pose to the bin: every cycle on a part repeats it."""
    from pickfsm.perception.table_plane import grasp_pose
    from pickfsm.planning import ArmPlannerParams, make_arm_planner
    from pickfsm.types import Candidate, Detection

    planner = make_arm_planner(ArmPlannerParams(), build)
    q_cam = np.array(loaded.config.cell.robot.camera_q)
    plans = {}
    for i, (name, home) in enumerate(homes.items()):
        cand = Candidate(i, Detection(name, 0.9, (0, 0, 10, 10)), home, 0.0, grasp_pose(home, 0.0), name)
        plans[name] = planner.plan_pick_place(q_cam, cand, build.bins[0])
    return plans


def _scripted_failures(cycles: list[Cycle], drop_after: dict[str, float]) -> list[dict[str, Any]]:
    """The world's failures for the drop and pop cycles, each aimed at its grasp attempt of its part
    (slips need no script: the heavy cuboid slides out by itself)."""
    failures: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    for c in cycles:
        counts[c.part] = counts.get(c.part, 0) + 1
        if c.kind == "drop":
            failures.append(
                {"kind": "drop", "category": c.part, "attempt": counts[c.part], "after_s": round(drop_after[c.part], 3)}
            )
        elif c.kind == "pop":
            failures.append(
                {
                    "kind": "pop_out",
                    "category": c.part,
                    "attempt": counts[c.part],
                    "after_s": round(POP_AFTER_S + c.force_n / 7.5, 3),
                    "offset_m": [0.0, 0.04],
                }
            )
    return failures


class _Rig:
    """The backend stepped tick by tick, keeping every batch of samples the gripper publishes."""

    def __init__(self, backend: Any) -> None:
        self.backend = backend
        self.world = backend.world
        self.bodies = {o.category: o.body for o in self.world.objects}
        self.batches: list[np.ndarray] = []
        self.oracle = backend.oracle()

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.backend.step(TICK_S)
            b = self.backend.proprio.read()
            self.batches.append(np.column_stack([b.stamp, b.p1_kpa, b.p2_kpa, b.x_f_m]))

    def run(self, traj: Any) -> None:
        """Execute a trajectory to its end."""
        self.backend.arm.execute(traj)
        while self.backend.arm.is_moving():
            self.tick()

    def n_samples(self) -> int:
        return sum(len(b) for b in self.batches)


def _free_motions(rig: _Rig) -> tuple[int, int]:
    """Open/close motions with nothing between the fingers, at the survey pose: their sample range."""
    rig.tick(20)
    free0 = rig.n_samples()
    for f in (4.0, 8.0):
        rig.backend.gripper.close(f)
        rig.tick(70)
        rig.backend.gripper.open()
        rig.tick(50)
    return free0, rig.n_samples()


def _reset_cycle(rig: _Rig, c: Cycle, plan: Any, home: np.ndarray) -> None:
    """The part at home, the arm above it, the gripper open (the ground truth sets them)."""
    from pickfsm.backends.pybullet.quiet import pb

    world, body = rig.world, rig.bodies[c.part]
    q_pre = plan.segment("cam_to_pregrasp").q[-1]
    for j, v in zip(world.arm_joints, q_pre, strict=False):
        pb.resetJointState(world.robot, j, float(v), 0.0, physicsClientId=world.cid)
    rig.backend.arm.stop()
    pb.resetBasePositionAndOrientation(body, home.tolist(), [0, 0, 0, 1], physicsClientId=world.cid)
    pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=world.cid)
    rig.tick(30)


def _close_on_part(rig: _Rig, c: Cycle) -> None:
    """Close with the cycle's force until the oracle sees 95 % of it (a pop: for 3 s, the pop-out
    striking while the grip builds)."""
    world = rig.world
    c.t_close, c.close_tick = world.t, len(rig.batches)
    rig.backend.gripper.close(c.force_n)
    t_limit = world.t + (3.0 if c.kind == "pop" else 1.6)
    while world.t < t_limit:
        rig.tick()
        if c.kind != "pop" and rig.oracle.contact_force() >= 0.95 * c.force_n:
            break
    if c.kind == "pop":
        c.t_inject = c.t_close


def _hold_and_open(rig: _Rig, c: Cycle, drop_after_s: float) -> None:
    """Hold over the bin (through the drop, for a drop cycle), then open."""
    world = rig.world
    if c.kind == "drop":
        c.t_inject = c.t_lift + drop_after_s
        rig.tick(int(round((c.t_inject - world.t) / TICK_S)) + 40)
    else:
        rig.tick(20)
    c.t_open = world.t
    rig.backend.gripper.open()
    rig.tick(40)
    c.t_end = world.t


def _run_cycle(rig: _Rig, c: Cycle, plan: Any, home: np.ndarray, drop_after_s: float) -> None:
    """One cycle's phases in order, their times stamped on `c`: descend, close, lift, move, hold, open."""
    world = rig.world
    _reset_cycle(rig, c, plan, home)
    rig.run(plan.segment("pregrasp_to_grasp"))
    _close_on_part(rig, c)
    c.t_lift = world.t
    if c.kind == "slip":
        c.t_inject = c.t_lift
    rig.run(plan.segment("grasp_to_lift"))
    c.t_move = world.t
    rig.run(plan.segment("lift_to_bin"))
    c.t_hold = world.t
    _hold_and_open(rig, c, drop_after_s)


def _recorded(rig: _Rig, seed: int) -> dict[str, Any]:
    """What the run recorded, as Dataset fields: the samples, the oracle force matched to them by
    stamp (NaN where it logged none), the simulated model and noise."""
    samples = np.concatenate(rig.batches)
    log = rig.oracle.true_force_log()
    truth = np.full(len(samples), np.nan)
    idx = np.searchsorted(samples[:, 0], log[:, 0])
    ok = idx < len(samples)
    ok[ok] = np.abs(samples[idx[ok], 0] - log[ok, 0]) < 1e-9
    truth[idx[ok]] = log[ok, 1]
    world = rig.world
    return {
        "samples": samples,
        "tick_end": np.cumsum([len(b) for b in rig.batches]),
        "truth": truth,
        "true_model": world.gripper_model,
        "sim_s": world.t,
        "meta": {
            "finger_damping": world.params.finger_damping_n_s_per_m,
            "seed": seed,
            "pressure_noise_kpa": world.params.pressure_noise_kpa,
            "position_noise_m": world.params.position_noise_m,
        },
    }


def simulate(cycles: list[Cycle], seed: int, mismatch: float | None, progress: bool) -> Dataset:
    """Run the cycles on the pybullet cell: the free motions first, then every cycle in turn."""
    from pickfsm.registry import load_registry

    wall0 = time.perf_counter()
    homes = {name: np.array([p["position_m"][0], p["position_m"][1], SIZE_M[2] / 2]) for name, p in PARTS.items()}
    registry = load_registry(plugins=False)
    # Plans first, on a cell without failures; then the failures timed from them.
    loaded, build = _mission(registry, [], mismatch, seed)
    plans = _pick_place_plans(loaded, build, homes)
    drop_after = {
        n: plans[n].segment("grasp_to_lift").duration + plans[n].segment("lift_to_bin").duration + HOLD_S for n in PARTS
    }
    loaded, build = _mission(registry, _scripted_failures(cycles, drop_after), mismatch, seed)
    rig = _Rig(loaded.backend.info.factory(loaded.backend.params, build))
    try:
        free = _free_motions(rig)
        for i, c in enumerate(cycles):
            _run_cycle(rig, c, plans[c.part], homes[c.part], drop_after[c.part])
            if progress and (i + 1) % 10 == 0:
                wall = time.perf_counter() - wall0
                print(
                    f"  cycle {i + 1}/{len(cycles)}  sim {rig.world.t:7.1f} s  wall {wall:6.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
        recorded = _recorded(rig, seed)
    finally:
        rig.backend.close()
    return Dataset(
        cycles=cycles,
        nominal=loaded.config.cell.gripper,
        free=free,
        wall_s=time.perf_counter() - wall0,
        **recorded,
    )


# ----------------------------------------------------------------------- replay and analysis


class Replay:
    """One estimator fed tick by tick as the supervisor would (reset at each close)."""

    def __init__(self, name: str, estimator: Any, data: Dataset) -> None:
        self.name = name
        self.est = estimator
        n = len(data.samples)
        self.force = np.full(n, np.nan)
        self.lost_tick = np.zeros(len(data.tick_end), dtype=bool)
        self.loss_sample = np.zeros(n, dtype=bool)  # eq. 12 true at this sample
        resets = {c.close_tick for c in data.cycles}
        s = data.samples
        k, delta = estimator.k, estimator.delta_n
        captured: list[np.ndarray] = []
        forces = estimator.forces

        def tap(b: ProprioBatch, v: np.ndarray) -> np.ndarray:
            out = forces(b, v)
            captured.append(out)
            return out

        estimator.forces = tap  # the estimator's per-sample F_g, as its decisions see it
        history = np.zeros(0)
        start = 0
        for ti, end in enumerate(data.tick_end):
            if ti in resets:
                estimator.reset()
                history = np.zeros(0)
            batch = ProprioBatch(s[start:end, 0], s[start:end, 1], s[start:end, 2], s[start:end, 3])
            captured.clear()
            reading = estimator.update(batch)
            if captured:
                f = captured[0]
                self.force[start:end] = f
                seq = np.concatenate([history, f])
                d = seq[k:] - seq[:-k] if len(seq) > k else np.zeros(0)
                flags = np.concatenate([np.zeros(len(f) - len(d)), d]) if len(d) < len(f) else d[-len(f) :]
                self.loss_sample[start:end] = flags < -delta
                history = seq[-k:]
            self.lost_tick[ti] = reading.contact_lost
            start = end
        del estimator.forces
        # The per-sample flags must agree with the estimator's own per-tick decisions.
        starts = np.concatenate([[0], data.tick_end[:-1]])
        per_tick = np.array([self.loss_sample[a:b].any() for a, b in zip(starts, data.tick_end, strict=False)])
        self.disagreements = int(np.sum(per_tick != self.lost_tick))


def first(mask: np.ndarray, lo: int, hi: int) -> int | None:
    hits = np.flatnonzero(mask[lo:hi])
    return lo + int(hits[0]) if len(hits) else None


def true_loss_index(truth: np.ndarray, lo: int, hi: int, delta: float) -> int | None:
    """First sample in [lo, hi) from which the oracle force stays (10 samples) more than Δ below
    its median over the previous LOOKBACK samples: the contact is really gone, not a jolt."""
    f = np.nan_to_num(truth, nan=0.0)
    for i in range(max(lo, LOOKBACK), hi):
        if f[i : i + 10].max() < np.median(f[i - LOOKBACK : i]) - delta:
            return i
    return None


def contact_onset(truth: np.ndarray, lo: int, hi: int, sigma: float) -> int | None:
    """First sample from which the oracle force stays above σ for 5 samples (not the impact spike)."""
    f = np.nan_to_num(truth, nan=0.0)
    above = f > sigma
    run = np.convolve(above[lo:hi].astype(int), np.ones(5, dtype=int), "full")[4 : hi - lo]
    hits = np.flatnonzero(run == 5)
    return lo + int(hits[0]) if len(hits) else None


@dataclass
class CycleResult:
    part: str
    kind: str
    force_n: float
    stable: bool = False  # held through lift, move and hold without a true loss
    injected: bool = False  # a true loss happened in the loss window
    true_i: int | None = None
    contact_true_i: int | None = None  # the oracle force above σ for good (the grip, not the impact)
    touch_i: int | None = None  # the first sample the fingers touch the part
    per_est: dict[str, dict[str, Any]] = field(default_factory=dict)


def analyse(data: Dataset, replays: list[Replay], k_o: float) -> list[CycleResult]:
    s, truth = data.samples, data.truth
    t = s[:, 0]
    sigma = replays[0].est.sigma_n
    delta = replays[0].est.delta_n
    closed_x = data.nominal.closed_x_f_m
    idx = lambda when: int(np.searchsorted(t, when))  # noqa: E731
    results = []
    for c in data.cycles:
        r = CycleResult(c.part, c.kind, c.force_n)
        i_close, i_open, i_end = idx(c.t_close), idx(c.t_open), idx(c.t_end)
        ftrue = np.nan_to_num(truth, nan=0.0)
        r.contact_true_i = contact_onset(truth, i_close, i_open, sigma)
        r.touch_i = first(ftrue > 0.05, i_close, i_open)
        i_inject = idx(c.t_inject) if math.isfinite(c.t_inject) else i_open
        # The loss window: from the injection (drop), the lift (slip), the close (pop) to the opening.
        r.true_i = true_loss_index(truth, max(i_inject - 1, i_close + 1), i_open, delta)
        r.injected = r.true_i is not None
        if c.kind == "drop":
            # Stable until the drop was due, unless the part was already lost.
            early = true_loss_index(truth, (r.contact_true_i or i_close) + LOOKBACK, i_inject - 1, delta)
            r.stable = r.contact_true_i is not None and early is None
            stable_hi = i_inject
        else:
            stable_hi = r.contact_true_i or i_close
        for rep in replays:
            e: dict[str, Any] = {}
            fe = rep.force
            e["contact_i"] = first(fe > sigma, i_close, i_open)
            lo = r.contact_true_i if r.contact_true_i is not None else i_close
            if r.stable:
                e["false_losses"] = int(np.sum(rep.loss_sample[lo:stable_hi]))
                e["false_loss_events"] = int(
                    np.sum(np.diff(rep.loss_sample[lo:stable_hi].astype(int)) == 1) + int(rep.loss_sample[lo])
                )
                f = fe[lo:stable_hi]
                k = rep.est.k
                e["worst_drop"] = float(-(f[k:] - f[:-k]).min()) if len(f) > k else 0.0
            if r.injected:
                assert r.true_i is not None
                det = first(rep.loss_sample, max(r.true_i - 2 * LOOKBACK, i_inject - 1), i_end)
                e["detect_i"] = det
                closed = first(s[:, 3] <= closed_x, r.true_i, i_end)
                e["closed_i"] = closed
            # Force error while in contact: settled samples (30 ms after contact, before the loss).
            hi = r.true_i if r.true_i is not None else i_open
            if r.contact_true_i is not None:
                settle = r.contact_true_i + int(round(3.0 / k_o / 1e-3))
                in_contact = np.arange(settle, hi)
                in_contact = in_contact[ftrue[in_contact] > 0.2]
                e["err_settled"] = fe[in_contact] - ftrue[in_contact]
                all_contact = np.arange(r.contact_true_i, hi)
                all_contact = all_contact[ftrue[all_contact] > 0.2]
                e["err_all"] = fe[all_contact] - ftrue[all_contact]
            r.per_est[rep.name] = e
        results.append(r)
    return results


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  " + "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=False)))
    for row in rows:
        print("  " + "  ".join(v.rjust(w) for v, w in zip(row, widths, strict=False)))


def _print_setup(data: Dataset, params: MomentumObserverParams) -> None:
    """What was simulated, how far the simulated gripper is from the model, the observer's settings."""
    print(
        f"\n{len(data.cycles)} cycles, {data.sim_s:.0f} s simulated in {data.wall_s:.0f} s "
        f"({data.sim_s / max(data.wall_s, 1e-9):.1f}x real time); samples {len(data.samples)}"
    )
    mm = {
        k: getattr(data.true_model, k) / getattr(data.nominal, k) - 1
        for k in ("area_m2", "k_a_n_per_m", "r_x_m_per_rad")
    }
    print("simulated gripper vs the nominal model: " + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in mm.items()))
    print(
        f"momentum observer: K_o = {params.k_o_per_s:g} /s, window w = {params.velocity_window}, "
        f"damping b = {params.damping_n_s_per_m:g} N·s/m; "
        f"σ = {params.sigma_n} N, Δ = {params.delta_n} N, k = {params.k}"
    )


def _errors(results: list[CycleResult], name: str, key: str) -> np.ndarray:
    """Estimator `name`'s force errors `key` over the cycles, in one array."""
    parts = [r.per_est[name][key] for r in results if key in r.per_est[name]]
    return np.concatenate(parts) if parts else np.zeros(0)


def _force_table(results: list[CycleResult], names: list[str]) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    rows = []
    for part in ("rigid", "soft", "heavy", "pop", "all"):
        sel = [r for r in results if part in ("all", r.part)]
        row = [part]
        for n in names:
            es_ = _errors(sel, n, "err_settled")
            ea_ = _errors(sel, n, "err_all")
            row += [f"{rms(es_):.3f}", f"{np.mean(es_) if len(es_) else math.nan:+.3f}", f"{rms(ea_):.3f}"]
            summary[f"rmse_{part}_{n}"] = rms(es_)
        rows.append(row)
    hdr = ["part"] + [f"{n} {h}" for n in names for h in ("RMSE", "bias", "RMSE all")]
    table(
        "Fingertip force vs the oracle while in contact (N; settled: from 3/K_o after contact to the loss; "
        "all: every contact sample; goal RMSE <= 0.2 N)",
        hdr,
        rows,
    )
    return summary


def _false_loss_table(results: list[CycleResult], names: list[str], params: MomentumObserverParams) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    stable = [r for r in results if r.stable]
    rows = []
    for n in names:
        ev = sum(r.per_est[n].get("false_loss_events", 0) for r in stable)
        grasps = sum(1 for r in stable if r.per_est[n].get("false_loss_events", 0))
        samples = sum(int(np.sum(np.isfinite(r.per_est[n]["err_all"]))) for r in stable if "err_all" in r.per_est[n])
        worst = max((r.per_est[n].get("worst_drop", 0.0) for r in stable), default=0.0)
        rows.append([n, str(len(stable)), str(ev), str(grasps), f"{samples / 1000:.0f} s", f"{worst:.2f}"])
        summary[f"false_losses_{n}"] = ev
    summary["stable_grasps"] = len(stable)
    summary["k"] = params.k
    table(
        "False contact-loss events (eq. 12) over stable grasps: contact, lift, move, hold (goal 0)",
        ["estimator", "grasps", "events", "grasps with one", "time held", "worst k-sample drop (N)"],
        rows,
    )
    return summary


def _loss_latencies(sel: list[CycleResult], name: str) -> tuple[np.ndarray, int, np.ndarray]:
    """(detection latencies in samples, losses missed: not detected within 100 samples, latencies
    of the fingers closing) of estimator `name` over the injected losses `sel`."""
    lat = []
    missed = 0
    closed_lat = []
    for r in sel:
        e = r.per_est[name]
        if e.get("detect_i") is None or e["detect_i"] - r.true_i > 100:
            missed += 1
        else:
            lat.append(e["detect_i"] - r.true_i)
        if e.get("closed_i") is not None:
            closed_lat.append(e["closed_i"] - r.true_i)
    return np.array(lat, dtype=float), missed, np.array(closed_lat, dtype=float)


def _latency_stats(lat_a: np.ndarray) -> list[str]:
    """Median, p95 and max in samples, and the max in ms ("-" for each without a detection)."""
    if not len(lat_a):
        return ["-"] * 4
    return [
        f"{np.median(lat_a):.0f}",
        f"{np.percentile(lat_a, 95):.0f}",
        f"{lat_a.max():.0f}",
        f"{lat_a.max() * SAMPLE_S * 1e3:.0f}",
    ]


def _loss_table(results: list[CycleResult], names: list[str], params: MomentumObserverParams) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    rows = []
    for kind in ("drop", "slip", "pop", "all"):
        sel = [r for r in results if r.injected and kind in ("all", r.kind)]
        not_injected = [r for r in results if not r.injected and kind in ("all", r.kind)]
        for n in names:
            lat_a, missed, cl = _loss_latencies(sel, n)
            closed = f"{np.median(cl):.0f}" if len(cl) else "-"
            detected = str(len(sel) - missed)
            rows.append(
                [kind, n, str(len(sel)), detected, str(missed), *_latency_stats(lat_a), closed, str(len(not_injected))]
            )
            if kind == "all":
                summary["losses"] = len(sel)
                summary[f"missed_{n}"] = missed
                summary[f"latency_max_ms_{n}"] = float(lat_a.max() * SAMPLE_S * 1e3) if len(lat_a) else math.nan
                summary[f"latency_median_{n}"] = float(np.median(lat_a) * SAMPLE_S * 1e3) if len(lat_a) else math.nan
    lag = params.velocity_window / 2 + 1.0 / (params.k_o_per_s * SAMPLE_S)
    table(
        f"Contact-loss detection (eq. 12 within 100 ms of the true loss); latency in samples of 1 ms "
        f"(goal <= k + observer lag = {params.k} + {lag:.1f} samples, and < 10 ms)",
        [
            "loss",
            "estimator",
            "losses",
            "detected",
            "missed",
            "median",
            "p95",
            "max",
            "max ms",
            "closed median",
            "no true loss",
        ],
        rows,
    )
    return summary


def _contact_table(results: list[CycleResult], names: list[str]) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    rows = []
    for part in ("rigid", "soft", "heavy", "pop"):
        sel = [r for r in results if r.part == part and r.touch_i is not None]
        for n in names:
            lat = [r.per_est[n]["contact_i"] - r.touch_i for r in sel if r.per_est[n]["contact_i"] is not None]
            missed = len(sel) - len(lat)
            if part in ("rigid", "soft"):  # the goal counts the rigid and soft grasps
                summary[f"contact_missed_{n}"] = summary.get(f"contact_missed_{n}", 0) + missed
            la = np.array(lat, dtype=float)
            rows.append(
                [
                    part,
                    n,
                    str(len(sel)),
                    str(len(lat)),
                    str(missed),
                    f"{np.median(la):.0f}" if len(la) else "-",
                    f"{la.min():.0f}" if len(la) else "-",
                    f"{la.max():.0f}" if len(la) else "-",
                ]
            )
    table(
        "Contact detection (eq. 11, F_g > σ) from the first touch of the part (oracle); latency in samples of 1 ms",
        ["part", "estimator", "grasps", "detected", "missed", "median", "min", "max"],
        rows,
    )
    return summary


def _free_motion_table(data: Dataset, replays: list[Replay]) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    a, b = data.free
    away = free_motion_mask(data.samples[a:b, 3], data.nominal, 1e-3, data.samples[a:b, 0], 0.025)
    rows = []
    for rep in replays:
        f = rep.force[a:b][away]
        rows.append(
            [rep.name, f"{np.abs(f).max():.3f}", f"{f.max():.3f}", f"{f.min():.3f}", f"{np.abs(f).max() + 0.15:.2f}"]
        )
        summary[f"mu_max_{rep.name}"] = float(np.abs(f).max())
    table(
        "Free open/close motions (no object; 1 mm and 25 ms away from the stops): μ_max = max |F_g| (N)",
        ["estimator", "μ_max", "max", "min", "σ = μ_max + 0.15"],
        rows,
    )
    return summary


def report(data: Dataset, replays: list[Replay], results: list[CycleResult], params: MomentumObserverParams) -> dict:
    """Print every table; the figures the goals are judged on."""
    names = [r.name for r in replays]
    _print_setup(data, params)
    summary: dict[str, Any] = {}
    summary |= _force_table(results, names)
    summary |= _false_loss_table(results, names, params)
    summary |= _loss_table(results, names, params)
    summary |= _contact_table(results, names)
    summary |= _free_motion_table(data, replays)
    for rep in replays:
        if rep.disagreements:
            print(f"warning: {rep.name}: per-sample eq. 12 flags disagree with {rep.disagreements} tick decisions")
    return summary


# ----------------------------------------------------------------------- throughput


def throughput(data: Dataset, params: MomentumObserverParams, seconds: float = 1.0) -> float:
    s = data.samples[: min(len(data.samples), 60000)]
    rows = []
    rates: dict[tuple[str, int], float] = {}
    for batch_size in (1, 10):
        batches = [
            ProprioBatch(
                s[i : i + batch_size, 0], s[i : i + batch_size, 1], s[i : i + batch_size, 2], s[i : i + batch_size, 3]
            )
            for i in range(0, len(s), batch_size)
        ]
        makers = {
            "momentum_observer": lambda: MomentumObserverEstimator(params, data.nominal),
            "quasistatic": lambda: QuasiStaticContactEstimator(ContactThresholds(), data.nominal),
        }
        for name, make in makers.items():
            best = 0.0
            for _ in range(3):
                est = make()
                n = 0
                t0 = time.perf_counter()
                while True:
                    for b in batches:
                        est.update(b)
                    n += len(s)
                    el = time.perf_counter() - t0
                    if el > seconds / 3:
                        break
                best = max(best, n / el)
            rates[(name, batch_size)] = best
            rows.append([name, str(batch_size), f"{best / 1e3:.0f} kHz", f"{1e6 / best * batch_size:.1f} µs"])
    for batch_size in (1, 10):
        ratio = rates[("momentum_observer", batch_size)] / rates[("quasistatic", batch_size)]
        rows.append(["ratio observer / quasistatic", str(batch_size), f"{ratio:.2f}", ""])
    table(
        "Throughput of the estimator chain (update: F_g, eq. 11, eq. 12) on one core; goal >= 20 kHz",
        ["estimator", "samples/update", "samples/s", "per update"],
        rows,
    )
    return rates[("momentum_observer", 1)]


# ----------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigid", type=int, default=90, help="drop cycles on the rigid cuboid")
    ap.add_argument("--soft", type=int, default=20, help="drop cycles on the soft block")
    ap.add_argument("--slips", type=int, default=20, help="slip cycles on the heavy cuboid at 4 N")
    ap.add_argument("--pops", type=int, default=10, help="pop-out cycles")
    ap.add_argument("--quick", action="store_true", help="4 rigid, 2 soft, 2 slips, 2 pops")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mismatch", type=float, default=None, help="gripper_mismatch (default: the scenario's, 3 %%)")
    ap.add_argument("--k-o", type=float, default=None, help="observer gain K_o (default: the estimator's)")
    ap.add_argument("--window", type=int, default=None, help="momentum window w (default: the estimator's)")
    ap.add_argument("--damping", type=float, default=None, help="observer damping b, N·s/m (default: fitted)")
    ap.add_argument("--k", type=int, default=3, help="eq. 12 difference interval in samples (paper: 3)")
    ap.add_argument("--dump", type=Path, help="save the simulated data (.npz)")
    ap.add_argument("--from-dump", type=Path, help="analyse saved data instead of simulating")
    ap.add_argument("--no-throughput", action="store_true")
    args = ap.parse_args(argv)
    if args.quick:
        args.rigid, args.soft, args.slips, args.pops = 4, 2, 2, 2
    if args.from_dump:
        data = Dataset.load(args.from_dump)
    else:
        cycles = schedule(args.rigid, args.soft, args.slips, args.pops, args.seed)
        data = simulate(cycles, args.seed, args.mismatch, progress=True)
        if args.dump:
            data.save(args.dump)
    over: dict[str, Any] = {"k": args.k}
    if args.k_o is not None:
        over["k_o_per_s"] = args.k_o
    if args.window is not None:
        over["velocity_window"] = args.window
    base = MomentumObserverParams(**over)
    # The calibration pipeline on the free motions: b fitted, μ_max (σ stays the configured 0.8 N).
    free_log = data.free_log()
    cal = calibrate_contact(free_log, data.nominal, "momentum_observer", base, margin_n=0.15)
    damping = args.damping if args.damping is not None else cal.damping_n_s_per_m
    params = base.model_copy(update={"damping_n_s_per_m": damping})
    print(
        f"calibration on the free motions: damping b = {cal.damping_n_s_per_m} N·s/m (the simulated fingers: "
        f"{data.finger_damping:g}); μ_max {cal.mu_max_n:.3f} N, with b = 0 {cal.mu_max_without_damping_n:.3f} N",
        file=sys.stderr,
    )
    replays = [
        Replay("observer", MomentumObserverEstimator(params, data.nominal), data),
        Replay("observer_b0", MomentumObserverEstimator(base, data.nominal), data),
        Replay("quasistatic", QuasiStaticContactEstimator(ContactThresholds(k=args.k), data.nominal), data),
    ]
    results = analyse(data, replays, params.k_o_per_s)
    summary = report(data, replays, results, params)
    rate = throughput(data, params) if not args.no_throughput else None
    goals(summary, rate)
    return 0


def goals(s: dict[str, Any], rate: float | None) -> None:
    def line(ok: bool, text: str) -> None:
        print(f"  [{'met' if ok else 'NOT met'}] {text}")

    print(f"\nGoals (issue 5), momentum observer with the calibrated damping, k = {s['k']}:")
    rmse = s["rmse_rigid_observer"]
    line(rmse <= 0.2, f"force RMSE on rigid parts while in contact {rmse:.3f} N <= 0.2 N")
    line(
        s["stable_grasps"] >= 100 and s["false_losses_observer"] == 0,
        f"{s['stable_grasps']} stable grasps (>= 100) with {s['false_losses_observer']} false contact-loss events",
    )
    line(
        s["losses"] >= 100 and s["missed_observer"] == 0,
        f"{s['losses']} injected losses (>= 100), {s['losses'] - s['missed_observer']} detected by eq. 12",
    )
    line(
        s["latency_max_ms_observer"] < 10,
        f"worst latency {s['latency_max_ms_observer']:.0f} ms < 10 ms (median {s['latency_median_observer']:.0f} ms)",
    )
    line(s["contact_missed_observer"] == 0, "contact detected on every rigid and soft grasp")
    if rate is not None:
        line(rate >= 20e3, f"throughput {rate / 1e3:.0f} kHz >= 20 kHz (one sample per update)")


if __name__ == "__main__":
    sys.exit(main())
