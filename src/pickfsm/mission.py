"""Assembling and running a mission: backend + components + chart + machine, in sim time.

    loaded = load_mission("examples/fake_recovery.yaml", load_registry())
    run = MissionRun(loaded, seed=0)
    summary = run.run()

Each control period the backend advances by `limits.tick_s`, then the machine
ticks (run-to-completion). The chart's watchdog (`limits.max_sim_time_s`) and
the retry budgets guarantee the loop ends; a backend that raises while
stepping aborts the machine (every exit action runs) and the run ends.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import replace
from pathlib import Path
from typing import IO, Any

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import ConfigError, LoadedMission, MissionConfig
from pickfsm.engine import Chart, Machine, TransitionRecord
from pickfsm.safeio import write_atomic
from pickfsm.signals import Interrupted
from pickfsm.states import FAILURE_PHASE, CellServices, build_pick_place_chart


class _Unavailable:
    """Stands in for devices and components when a chart is built only to be checked or drawn."""

    def __init__(self, what: str) -> None:
        self._what = what

    def __getattr__(self, name: str) -> Any:
        raise RuntimeError(f"{self._what} is not available: the chart was built for inspection only")


def chart_for_inspection(config: MissionConfig) -> Chart:
    """The mission's chart, with no backend started (for `validate` and `graph`)."""
    names = (
        "camera",
        "proprio",
        "arm",
        "gripper",
        "detector",
        "pose",
        "tracker",
        "contact",
        "fusion",
        "selector",
        "planner",
    )
    services = CellServices(
        **{n: _Unavailable(n) for n in names},
        bins=bins_from_config(config),
        config=config,
    )
    return build_pick_place_chart(services)


def _build_context(loaded: LoadedMission, seed: int) -> BuildContext:
    return BuildContext(
        mission=loaded.config,
        cell_dir=loaded.cell_dir,
        scenario=loaded.scenario,
        bins=bins_from_config(loaded.config),
        seed=seed,
    )


def build_planner(loaded: LoadedMission, seed: int = 0) -> tuple[Any, list[str]]:
    """The mission's motion planner (it needs no backend: a robot model and the bins) and
    the problems it and the backend's preflight find with the cell: unreachable bins, a
    survey pose off the joint limits, a camera that does not see the table."""
    rc = loaded.components["planner"]
    build = _build_context(loaded, seed)
    try:
        planner = rc.info.factory(rc.params, build)
    except ValueError as exc:
        return None, [f"components.planner: {exc}"]
    problems = list(planner.check_bins(build.bins))
    check = loaded.backend.info.preflight
    if check is not None:
        problems += check(loaded.backend.params, build, planner)
    return planner, problems


def preflight(loaded: LoadedMission) -> list[str]:
    """Every check of a mission that needs no backend, as `run` makes them before it
    starts one (`validate` makes exactly these): the planner against the cell, the chart."""
    from pickfsm.engine import ChartError

    _, problems = build_planner(loaded)
    try:
        chart_for_inspection(loaded.config)
    except ChartError as exc:
        problems += [f"chart: {p}" for p in exc.problems]
    return problems


class MissionRun:
    def __init__(
        self,
        loaded: LoadedMission,
        *,
        seed: int = 0,
        listeners: Iterable[Callable[[TransitionRecord], None]] = (),
        backend: Any = None,
        fallback_component: Callable[[str, Exception], Any] | None = None,
    ) -> None:
        """`backend`: use this one instead of the mission's (replay). `fallback_component`:
        called with (slot, error) when a component cannot be built on this backend.
        Raises ConfigError, before any backend starts, for what `preflight` finds."""
        self.loaded = loaded
        self.config = loaded.config
        self.seed = seed
        planner, problems = build_planner(loaded, seed)
        if problems:
            raise ConfigError(problems)
        build = _build_context(loaded, seed)
        self.backend = backend if backend is not None else loaded.backend.info.factory(loaded.backend.params, build)
        self.closing: list[Callable[[dict[str, Any] | None], None]] = []
        self.closing_errors: list[str] = []
        self._stop: tuple[str, str] | None = None
        try:
            build = replace(build, backend=self.backend)
            comp = {"planner": planner}
            for slot, rc in loaded.components.items():
                if slot == "planner":
                    continue
                try:
                    comp[slot] = rc.info.factory(rc.params, build)
                except ValueError as exc:
                    if fallback_component is None:
                        raise
                    comp[slot] = fallback_component(slot, exc)
            self.services = CellServices(
                camera=self.backend.camera,
                proprio=self.backend.proprio,
                arm=self.backend.arm,
                gripper=self.backend.gripper,
                bins=build.bins,
                config=loaded.config,
                **comp,
            )
            self.chart = build_pick_place_chart(self.services)
            self.tally = FailureTally()
            self.machine = Machine(
                self.chart,
                clock=self.backend.clock,
                initial={"grasp_force_n": loaded.config.grasp.initial_force_n},
                listeners=[self.tally, *listeners],
            )
        except BaseException:  # Ctrl-C or SIGTERM while starting up too: the backend is closed
            self.backend.close()
            raise
        self.ticks = 0

    def request_stop(self, reason: str, event: str = "interrupt") -> None:
        """Ask the run to stop safely before its next tick (from a signal handler, a
        recorder that failed, a watchdog): the machine aborts through the chart."""
        if self._stop is None:
            self._stop = (reason, event)

    def run(self, on_tick: Callable[[MissionRun], None] | None = None) -> dict[str, Any]:
        """Run to a final state. Whatever happens, the `closing` hooks get the summary (None
        only if the run could not even be aborted) and then the backend is closed."""
        m = self.machine
        dt = self.config.limits.tick_s
        # The watchdog is the chart's; this bound only guards against a clock that stops.
        max_ticks = int(self.config.limits.max_sim_time_s / dt) + 1000
        summary: dict[str, Any] | None = None
        try:
            m.start()
            while not m.finished and self.ticks < max_ticks:
                if self._stop is not None:
                    m.abort(*self._stop)
                    break
                try:
                    self.backend.step(dt)
                except Exception as exc:  # noqa: BLE001 - a failing backend is a safe stop
                    m.abort(f"backend step failed: {type(exc).__name__}: {exc}", event="backend_fault")
                    break
                m.tick()
                self.ticks += 1
                if on_tick is not None:
                    try:
                        on_tick(self)
                    except Exception as exc:  # noqa: BLE001 - a broken observer is a safe stop
                        m.abort(f"a tick hook failed: {type(exc).__name__}: {exc}", event="fault")
                        break
            if not m.finished:
                m.abort(f"sim clock did not reach the watchdog within {max_ticks} ticks")
            summary = self.summary()
        except (KeyboardInterrupt, Interrupted) as exc:
            reason = self._stop[0] if self._stop else "interrupted (Ctrl-C)"
            m.abort(str(exc) if isinstance(exc, Interrupted) else reason, event="interrupt")
            # Aborted now: the recording's summary is the one the command writes (a second
            # signal while stopping lands here, and the log must still end with it).
            summary = self.summary()
            raise
        finally:
            self._close(summary)
        return summary

    def _close(self, summary: dict[str, Any] | None) -> None:
        """Every closing hook, then the backend, each even if an earlier one fails."""
        for hook in [*self.closing, lambda _: self.backend.close()]:
            try:
                hook(summary)
            except Exception as exc:  # noqa: BLE001 - one broken output must not lose the others
                self.closing_errors.append(f"{type(exc).__name__}: {exc}")

    def summary(self) -> dict[str, Any]:
        m = self.machine
        trace = m.trace
        tally = self.tally
        placed = m.context["placed"]
        objects = _call(self.backend, "object_count")
        wanted = objects
        if objects is not None and self.config.limits.max_objects is not None:
            wanted = min(objects, self.config.limits.max_objects)
        out: dict[str, Any] = {
            "mission": self.config.name,
            "seed": self.seed,
            "backend": self.loaded.backend.info.name,
            "final_state": m.final_state,
            "objects": objects,
            "placed": len(placed),
            "objects_wanted": wanted,  # all of them, or limits.max_objects
            # Done with objects left means the controller stopped seeing them, not success.
            "objects_left": None if wanted is None else max(0, wanted - len(placed)),
            "failures_detected": dict(tally.phases),
            "failures": list(tally.failures),
            "recoveries": tally.recoveries,
            "sim_time_s": round(m.now, 6),
            "per_object": [
                {
                    "category": p.category,
                    "bin": p.bin_name,
                    "cycle_time_s": round(p.cycle_time_s, 3),
                    "attempts": p.attempts,
                    "t": round(p.t, 3),
                }
                for p in placed
            ],
            "transitions": m.transitions_taken,
        }
        if len(trace) < m.transitions_taken:
            out["trace_kept"] = len(trace)  # the machine keeps the latest; the tally saw every one
        if m.final_state == (self.chart.abort_node.name if self.chart.abort_node else None) and trace:
            out["abort_reason"] = trace[-1].reason
        elif out["objects_left"] and trace:
            out["incomplete_reason"] = trace[-1].reason  # what the last survey left, and why
        if m.faults:
            out["faults"] = list(m.faults)
        extra = _call(self.backend, "evaluation")
        if isinstance(extra, dict):
            out.update(extra)
        return out


class FailureTally:
    """Counts the detected failures and recoveries from every transition, as it
    happens (a listener): the machine's trace keeps only the latest ones."""

    def __init__(self) -> None:
        self.phases = {"phase1": 0, "phase2": 0, "phase3": 0}
        self.failures: list[dict[str, Any]] = []
        self.recoveries = 0
        self._pending = 0

    def __call__(self, rec: TransitionRecord) -> None:
        phase = FAILURE_PHASE.get(rec.event)
        if phase is not None:
            self.phases[f"phase{phase}"] += 1
            self.failures.append(
                {
                    "t": round(rec.t, 3),
                    "phase": phase,
                    "event": rec.event,
                    "state": rec.source,
                    "reason": rec.reason,
                    "to": rec.target,
                }
            )
            self._pending += 1
        elif rec.event == "released":
            self.recoveries += self._pending
            self._pending = 0


def _call(obj: Any, name: str) -> Any:
    fn = getattr(obj, name, None)
    return fn() if callable(fn) else None


def trace_text(trace: Iterable[TransitionRecord]) -> str:
    """The trace as JSON lines, one per transition."""
    return "".join(json.dumps(rec.to_json(), ensure_ascii=False) + "\n" for rec in trace)


def write_trace(trace: Iterable[TransitionRecord], stream: IO[str]) -> None:
    stream.write(trace_text(trace))


def save_trace(trace: Iterable[TransitionRecord], path: str | Path) -> None:
    """Write the trace to `path` whole (atomically), or not at all."""
    write_atomic(path, trace_text(trace))
