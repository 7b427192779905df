"""`pickfsm` command line: validate, run, graph, components.

Exit codes: 0 success; 1 the mission ended Aborted; 2 a bad file or bad
arguments (one line per problem, never a traceback).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, NoReturn

import click
import yaml

from pickfsm import __version__
from pickfsm.config import (
    SLOTS,
    CellConfig,
    ConfigError,
    LoadedMission,
    format_errors,
    mission_from_data,
    read_yaml,
)
from pickfsm.cliutil import EXIT_ABORTED, EXIT_BAD_INPUT, fail, load_registry_with_warnings, parse_sets
from pickfsm.registry import KINDS, Registry, UnknownComponent


def _fail(problems: list[str], where: str | None = None) -> NoReturn:
    fail(problems, where)


def _fail_config(exc: ConfigError, path: str) -> NoReturn:
    fail(exc.problems, None if exc.located else path)


def _load(path: str, registry: Registry, sets: tuple[str, ...] = ()) -> LoadedMission:
    overrides = parse_sets(sets)
    try:
        data = read_yaml(Path(path))
        return mission_from_data(data, registry, path=Path(path), overrides=overrides)
    except ConfigError as exc:
        _fail_config(exc, path)
        raise  # unreachable


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pickfsm")
def main() -> None:
    """Robust pick-and-place cell controllers as hierarchical state machines."""


# ----------------------------------------------------------------------- validate


def _validate_cell(data: dict[str, Any], registry: Registry) -> list[str]:
    from pydantic import ValidationError

    problems: list[str] = []
    try:
        CellConfig.model_validate(data)
    except ValidationError as exc:
        problems.extend(format_errors(exc, CellConfig))
    # The components are checked from the raw data, so their problems show up
    # in the same run as the schema's.
    comps = data.get("components")
    specs = [("backend", "backend", data.get("backend"))] + [
        (f"components.{slot}", SLOTS.get(slot, ""), spec)
        for slot, spec in (comps.items() if isinstance(comps, dict) else [])
    ]
    for where, kind, spec in specs:
        if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
            continue  # already reported by the schema
        if kind == "":
            problems.append(f"{where}: unknown component slot (slots: {', '.join(SLOTS)})")
            continue
        try:
            info = registry.get(kind, spec["name"])
        except UnknownComponent as exc:
            problems.append(f"{where}.name: {exc}")
            continue
        try:
            info.params.model_validate({k: v for k, v in spec.items() if k != "name"})
        except ValidationError as exc:
            problems.extend(format_errors(exc, info.params, prefix=where))
    return list(dict.fromkeys(problems))


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
def validate(files: tuple[str, ...]) -> None:
    """Check mission and cell files: schema, component names and parameters, the chart.

    A mission has a `cell:` key; a cell file has a `backend:` key. Prints one
    line per problem with its dotted path and exits 2 if there is any.
    """
    from pickfsm.engine import ChartError
    from pickfsm.mission import chart_for_inspection

    registry = load_registry_with_warnings()
    bad = False
    for name in files:
        path = Path(name)
        try:
            data = read_yaml(path)
        except ConfigError as exc:
            bad = True
            for line in exc.problems:
                click.echo(f"error: {line}", err=True)  # they name their file
            continue
        if isinstance(data, dict) and "cell" not in data and "backend" in data:
            problems = _validate_cell(data, registry)
            what = "cell"
        else:
            try:
                loaded = mission_from_data(data, registry, path=path)
                chart = chart_for_inspection(loaded.config)
                problems, what = [], f"mission, {len(chart.nodes)} states"
            except ConfigError as exc:
                problems, what = exc.problems, "mission"
            except ChartError as exc:
                problems, what = [f"chart: {p}" for p in exc.problems], "mission"
        if problems:
            bad = True
            for line in problems:
                click.echo(f"error: {path}: {line}", err=True)
        else:
            click.echo(f"ok: {path} ({what})")
    if bad:
        sys.exit(EXIT_BAD_INPUT)


# ----------------------------------------------------------------------- run


@main.command()
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--seed", type=int, default=0, show_default=True, help="seed of every random stream")
@click.option("--trace", "trace_path", type=click.Path(dir_okay=False), help="write one JSON line per transition")
@click.option("--summary", "summary_path", type=click.Path(dir_okay=False), help="write the summary as JSON")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="override a mission value, e.g. --set components.contact.sigma_n=0.9")
@click.option("--log-format", type=click.Choice(["auto", "json", "console", "off"]), default="auto",
              show_default=True, help="one log event per transition on stderr (auto: JSON unless a terminal)")
@click.option("--record", "record_path", type=click.Path(dir_okay=False),
              help="record everything the machine saw and did to an MCAP file")
@click.option("--proprio-log", "proprio_path", type=click.Path(dir_okay=False),
              help="save P1, P2, x_f, F_g, the decisions and the states as .npz (for `pickfsm plot proprio`)")
@click.option("--quiet", "-q", is_flag=True, help="print neither the summary nor the log")
def run(file: str, seed: int, trace_path: str | None, summary_path: str | None, sets: tuple[str, ...],
        log_format: str, record_path: str | None, proprio_path: str | None, quiet: bool) -> None:  # fmt: skip
    """Run a mission to its end and print what happened.

    Exits 0 when it ends Done, 1 when it ends Aborted, 2 on a bad file.
    """
    from pickfsm.log import make_logger, transition_listener
    from pickfsm.mission import MissionRun, save_trace

    registry = load_registry_with_warnings()
    loaded = _load(file, registry, sets)
    try:
        mission = MissionRun(loaded, seed=seed)
    except ConfigError as exc:
        _fail_config(exc, file)
        return
    except (ValueError, OSError) as exc:
        _fail([f"{file}: cannot set up the cell: {exc}"])
        return
    if log_format != "off" and not quiet:
        logger = make_logger(fmt=log_format, mission=loaded.config.name, seed=seed)
        mission.machine.add_listener(transition_listener(logger, mission.chart))
    if record_path:
        from pickfsm.recording.recorder import McapRecorder

        try:
            recorder = McapRecorder(record_path)
        except OSError as exc:
            mission.backend.close()
            _fail([f"--record {record_path}: {exc}"])
            return
        recorder.attach(mission)
        mission.closing.append(recorder.close)
    ticks = []
    if proprio_path:
        from pickfsm.proprioception.recording import ProprioRecorder

        proprio = ProprioRecorder()
        proprio.attach(mission)
        ticks.append(proprio.on_tick)
        mission.closing.append(lambda summary: proprio.save(proprio_path))
    progress = _progress(mission, quiet)
    if progress is not None:
        ticks.append(progress)
    def on_tick(m: Any) -> None:
        for fn in ticks:
            fn(m)

    try:
        summary = mission.run(on_tick=on_tick if ticks else None)
    except KeyboardInterrupt:
        summary = mission.summary()
        click.echo("interrupted: the mission was stopped safely", err=True)
    finally:
        if progress is not None:
            progress.close()
        if trace_path:
            save_trace(mission.machine.trace, trace_path)
    if summary_path:
        Path(summary_path).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    if not quiet:
        _print_summary(summary)
    if summary["final_state"] != "Done":
        sys.exit(EXIT_ABORTED)


class _Progress:
    """A progress bar in sim time, on a terminal only."""

    def __init__(self, total_s: float) -> None:
        from rich.progress import BarColumn, Progress, TextColumn

        self._p = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                           TextColumn("{task.fields[info]}"), transient=True)  # fmt: skip
        self._task = self._p.add_task("mission", total=total_s, info="")
        self._p.start()

    def __call__(self, mission: Any) -> None:
        if mission.ticks % 50:
            return
        m = mission.machine
        self._p.update(self._task, completed=m.now,
                       info=f"t={m.now:6.1f} s  placed {len(m.context['placed'])}  {m.active_leaves[-1]}")  # fmt: skip

    def close(self) -> None:
        self._p.stop()


def _progress(mission: Any, quiet: bool) -> _Progress | None:
    if quiet or not sys.stderr.isatty():
        return None
    return _Progress(mission.config.limits.max_sim_time_s)


def _print_summary(s: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    f = s["failures_detected"]
    console.print(f"[bold]{s['mission']}[/bold] ended [bold]{s['final_state']}[/bold] after "
                  f"{s['sim_time_s']:.1f} s sim time ({s['transitions']} transitions)")  # fmt: skip
    objects = s.get("objects")
    console.print(f"placed {s['placed']} of {objects if objects is not None else '?'} objects"
                  + (f", {s['correct_bin']} in the correct bin" if "correct_bin" in s else ""))
    console.print(f"failures detected: phase 1 (approach) {f['phase1']}, phase 2 (grasp) {f['phase2']}, "
                  f"phase 3 (pick-up) {f['phase3']}; recovered from {s['recoveries']}")  # fmt: skip
    names = {1: "approach", 2: "grasp", 3: "pick-up"}
    for f_ in s.get("failures", []):
        console.print(f"  t={f_['t']:7.2f} s  phase {f_['phase']} ({names[f_['phase']]}) in {f_['state']}: "
                      f"{f_['event']} -> {f_['to']}: {f_['reason']}", highlight=False)  # fmt: skip
    if s["per_object"]:
        table = Table("#", "object", "bin", "sim time (s)", "attempts")
        for i, p in enumerate(s["per_object"], 1):
            table.add_row(str(i), p["category"], p["bin"], f"{p['cycle_time_s']:.2f}", str(p["attempts"]))
        console.print(table)
    if "abort_reason" in s:
        console.print(f"[red]aborted:[/red] {s['abort_reason']}")


# ----------------------------------------------------------------------- graph


@main.command()
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["mermaid", "dot"]), default="mermaid", show_default=True)
@click.option("--active", multiple=True, metavar="STATE", help="highlight these states")
@click.option("--out", type=click.Path(dir_okay=False), help="write to a file instead of stdout")
def graph(file: str, fmt: str, active: tuple[str, ...], out: str | None) -> None:
    """Export the mission's state chart as Mermaid or Graphviz DOT."""
    from pickfsm.mission import chart_for_inspection

    loaded = _load(file, load_registry_with_warnings())
    chart = chart_for_inspection(loaded.config)
    unknown = [a for a in active if a not in chart.by_name]
    if unknown:
        _fail([f"--active {a!r}: no such state (states: {', '.join(chart.state_names())})" for a in unknown])
    text = chart.to_mermaid(active=active) if fmt == "mermaid" else chart.to_dot(active=active)
    if out:
        Path(out).write_text(text, encoding="utf-8")
    else:
        click.echo(text, nl=False)


# ----------------------------------------------------------------------- components


@main.command()
@click.option("--kind", type=click.Choice(sorted(KINDS)), help="only this kind")
def components(kind: str | None) -> None:
    """List the registered components a mission file can name."""
    for info in load_registry_with_warnings():
        if kind and info.kind != kind:
            continue
        click.echo(f"{KINDS[info.kind]:<22} {info.name:<14} {info.summary}")


@click.group()
def plot() -> None:
    """Plots of recorded runs."""


def _mount_subcommands() -> None:
    from pickfsm.calibration.cli import calibrate
    from pickfsm.recording.cli import inspect, replay
    from pickfsm.proprioception.cli import calibrate_contact, plot_proprio
    from pickfsm.tracking.cli import dataset, eval_tracking

    calibrate.add_command(calibrate_contact)
    main.add_command(calibrate)
    plot.add_command(plot_proprio)
    main.add_command(plot)
    main.add_command(eval_tracking)
    main.add_command(dataset)
    main.add_command(replay)
    main.add_command(inspect)


_mount_subcommands()


if __name__ == "__main__":  # pragma: no cover
    main()
