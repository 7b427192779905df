"""`pickfsm` command line: validate, run, graph, components.

Exit codes: 0 success; 1 the mission ended Aborted; 2 a bad file or bad
arguments (one line per problem, never a traceback).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

import click

from pickfsm import __version__
from pickfsm.cliutil import (
    EXIT_ABORTED,
    EXIT_BAD_INPUT,
    EXIT_INCOMPLETE,
    fail,
    load_registry_with_warnings,
    parse_sets,
    printable,
    problem,
)
from pickfsm.config import (
    SLOTS,
    CellConfig,
    ConfigError,
    LoadedMission,
    format_errors,
    load_mission,
    mission_from_data,
    read_yaml,
)
from pickfsm.registry import KINDS, Registry, UnknownComponent
from pickfsm.safeio import FileProblem, check_output, describe_os_error, write_atomic
from pickfsm.signals import NAMES, Interrupted, StopSignals


def _fail_config(exc: ConfigError, path: str) -> NoReturn:
    fail(exc.problems, None if exc.located else path)


def _load(path: str, registry: Registry, sets: tuple[str, ...] = ()) -> LoadedMission:
    overrides = parse_sets(sets)
    try:
        return load_mission(path, registry, overrides)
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
    """Check mission and cell files: everything `run` checks before it starts a backend.

    The schema, component names and parameters, the planner against the cell
    (every bin reachable, the survey pose within the joint limits), the chart.
    A mission has a `cell:` key; a cell file has a `backend:` key. Prints one
    line per problem with its dotted path and exits 2 if there is any.
    """
    from pickfsm.mission import chart_for_inspection, preflight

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
                problems = preflight(loaded)  # what `run` checks before it starts the backend
                what = "mission" if problems else f"mission, {len(chart_for_inspection(loaded.config).nodes)} states"
            except ConfigError as exc:
                problems, what = exc.problems, "mission"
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
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="override a mission value, e.g. --set components.contact.sigma_n=0.9",
)
@click.option(
    "--log-format",
    type=click.Choice(["auto", "json", "console", "off"]),
    default="auto",
    show_default=True,
    help="one log event per transition on stderr (auto: JSON unless a terminal)",
)
@click.option(
    "--record",
    "record_path",
    type=click.Path(dir_okay=False),
    help="record everything the machine saw and did to an MCAP file",
)
@click.option(
    "--proprio-log",
    "proprio_path",
    type=click.Path(dir_okay=False),
    help="save P1, P2, x_f, F_g, the decisions and the states as .npz (for `pickfsm plot proprio`)",
)
@click.option("--quiet", "-q", is_flag=True, help="print neither the summary nor the log")
def run(
    file: str,
    seed: int,
    trace_path: str | None,
    summary_path: str | None,
    sets: tuple[str, ...],
    log_format: str,
    record_path: str | None,
    proprio_path: str | None,
    quiet: bool,
) -> None:
    """Run a mission to its end and print what happened.

    Exits 0 when it ends Done with every object placed, 3 when it ends Done with
    objects left in the cell, 1 when it ends Aborted, 2 on a bad file or an output
    that cannot be written, 128 + N when stopped by signal N (130 Ctrl-C, 143
    SIGTERM, 129 SIGHUP: the arm is stopped and every output written first).
    """
    ours = not StopSignals.is_installed()  # `pickfsm` installs them first; a caller of main() may not
    signals = StopSignals.install().reset()
    try:
        code = _run(
            file,
            seed,
            sets,
            log_format,
            quiet,
            signals,
            {"--trace": trace_path, "--summary": summary_path, "--record": record_path, "--proprio-log": proprio_path},
        )
    except Interrupted as exc:
        click.echo(f"interrupted: {exc} while starting up; nothing was moved", err=True)
        code = exc.exit_code
    except (Exception, SystemExit) as exc:
        # A library may turn the Interrupted raised inside it into its own error (pydantic
        # building a schema reports a SchemaError): once a signal came, it is what stopped us.
        if signals.received is None:
            raise
        stopped = Interrupted(signals.received)
        click.echo(f"interrupted: {stopped} while starting up ({type(exc).__name__}); nothing was moved", err=True)
        code = stopped.exit_code
    finally:
        if ours:
            StopSignals.uninstall()
    sys.exit(code)


def _run(
    file: str,
    seed: int,
    sets: tuple[str, ...],
    log_format: str,
    quiet: bool,
    signals: StopSignals,
    outputs: dict[str, str | None],
) -> int:
    from pickfsm.log import make_logger, transition_listener
    from pickfsm.mission import MissionRun

    registry = load_registry_with_warnings()
    loaded = _load(file, registry, sets)
    _check_outputs(outputs, loaded)
    try:
        mission = MissionRun(loaded, seed=seed)
    except ConfigError as exc:
        _fail_config(exc, file)
    except (ValueError, OSError) as exc:
        fail([f"{file}: cannot set up the cell: {exc}"])
    signals.attach(mission.request_stop)
    # From the first closing hook on, a signal no longer interrupts: the outputs get written whole.
    mission.closing.append(lambda _summary: setattr(signals, "finalising", True))
    if log_format != "off" and not quiet:
        logger = make_logger(fmt=log_format, mission=loaded.config.name, seed=seed)
        mission.machine.add_listener(transition_listener(logger, mission.chart))
    progress, on_tick = _attach_outputs(mission, outputs, quiet)
    try:
        summary = mission.run(on_tick=on_tick)
    except (KeyboardInterrupt, Interrupted):
        summary = mission.summary()
    finally:
        signals.finalising = True
        if progress is not None:
            progress.close()
    problems = _write_outputs(mission, summary, outputs)
    if signals.received is not None:
        click.echo(
            f"interrupted: stopped by {NAMES.get(signals.received, signals.received)}; the arm was stopped safely",
            err=True,
        )
    if not quiet:
        _print_summary(summary)
    return _exit_code(summary, problems, signals)


def _check_outputs(outputs: dict[str, str | None], loaded: LoadedMission) -> None:
    """Every output can be written, and none is an input, a folder or another output."""
    inputs = [p for p in (loaded.path, loaded.cell_path) if p is not None]
    urdf = loaded.config.cell.robot.urdf
    if urdf:
        inputs.append(loaded.cell_dir / urdf)
    problems: list[str] = []
    seen: dict[str, str] = {}
    for label, path in outputs.items():
        if not path:
            continue
        try:
            check_output(path, label, inputs=inputs)
        except FileProblem as exc:
            problems.append(str(exc))
            continue
        other = next((lbl for lbl, q in seen.items() if _same_path(q, path)), None)
        if other is not None:
            problems.append(f"{label} {path}: the same file as {other}")
        seen[label] = path
    if problems:
        fail(problems)


def _same_path(a: str, b: str) -> bool:
    return os.path.realpath(a) == os.path.realpath(b)


def _attach_outputs(mission: Any, outputs: dict[str, str | None], quiet: bool) -> tuple[Any, Any]:
    """The recorders and the progress bar on the run; (progress, on_tick)."""
    ticks: list[Any] = []
    record_path, proprio_path = outputs["--record"], outputs["--proprio-log"]
    if record_path:
        from pickfsm.recording.recorder import McapRecorder

        try:
            recorder = McapRecorder(
                record_path, on_error=lambda why: mission.request_stop(f"recording failed: {why}", "recording_failed")
            )
        except (OSError, ValueError) as exc:
            mission.backend.close()
            why = describe_os_error(exc) if isinstance(exc, OSError) else str(exc)
            fail([f"--record {record_path}: {why}"])
        recorder.attach(mission)
        mission.closing.append(recorder.close)
        mission.recorder = recorder
    if proprio_path:
        from pickfsm.proprioception.proprio_log import ProprioRecorder

        proprio = ProprioRecorder()
        proprio.attach(mission)
        ticks.append(proprio.on_tick)
        mission.proprio_recorder = proprio
    progress = _progress(mission, quiet)
    if progress is not None:
        ticks.append(progress)

    def on_tick(m: Any) -> None:
        for fn in ticks:
            fn(m)

    return progress, (on_tick if ticks else None)


def _write_outputs(mission: Any, summary: dict[str, Any], outputs: dict[str, str | None]) -> list[str]:
    """Write the trace, the summary and the proprio log, each whole or not at all.
    Returns one line per output that could not be written, and says what was kept."""
    from pickfsm.mission import trace_text

    writes: list[tuple[str, str, Any]] = []
    if outputs["--trace"]:
        writes.append(("--trace", outputs["--trace"], lambda p: write_atomic(p, trace_text(mission.machine.trace))))
    if outputs["--summary"]:
        text = json.dumps(summary, indent=2, sort_keys=True) + "\n"
        writes.append(("--summary", outputs["--summary"], lambda p: write_atomic(p, text)))
    if outputs["--proprio-log"]:
        writes.append(("--proprio-log", outputs["--proprio-log"], mission.proprio_recorder.save))
    problems, kept = [], []
    for label, path, write in writes:
        try:
            write(path)
            kept.append(f"{label} {path}")
        except (OSError, FileProblem) as exc:
            why = describe_os_error(exc) if isinstance(exc, OSError) else str(exc)
            problems.append(f"{label} {path}: not written: {why}")
    recorder = getattr(mission, "recorder", None)
    if recorder is not None and recorder.error:
        problems.append(f"--record {outputs['--record']}: {recorder.error}")
    problems += [f"closing the run: {line}" for line in mission.closing_errors]
    if problems:
        for line in problems:
            click.echo(f"error: {printable(line)}", err=True)
        click.echo(f"kept: {', '.join(kept) or 'nothing else'}; the summary is printed below", err=True)
    return problems


def _exit_code(summary: dict[str, Any], problems: list[str], signals: StopSignals) -> int:
    if problems:
        return EXIT_BAD_INPUT
    if signals.exit_code is not None:
        return signals.exit_code
    if summary["final_state"] != "Done":
        return EXIT_ABORTED
    if summary.get("objects_left"):
        return EXIT_INCOMPLETE
    return 0


class _Progress:
    """A progress bar in sim time, on a terminal only."""

    def __init__(self, total_s: float) -> None:
        from rich.progress import BarColumn, Progress, TextColumn

        self._p = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"), transient=True
        )
        self._task = self._p.add_task("mission", total=total_s, info="")
        self._p.start()

    def __call__(self, mission: Any) -> None:
        if mission.ticks % 50:
            return
        m = mission.machine
        self._p.update(
            self._task,
            completed=m.now,
            info=f"t={m.now:6.1f} s  placed {len(m.context['placed'])}  {m.active_leaves[-1]}",
        )

    def close(self) -> None:
        self._p.stop()


def _progress(mission: Any, quiet: bool) -> _Progress | None:
    if quiet or not sys.stderr.isatty():
        return None
    return _Progress(mission.config.limits.max_sim_time_s)


def _shown(value: Any) -> str:
    """Text from a file (names, reasons, messages) as the summary prints it: no control
    characters for the terminal, no markup for rich."""
    from rich.markup import escape

    return escape(printable(str(value)))


def _print_summary(s: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False)
    f = s["failures_detected"]
    console.print(
        f"[bold]{_shown(s['mission'])}[/bold] ended [bold]{s['final_state']}[/bold] after "
        f"{s['sim_time_s']:.1f} s sim time ({s['transitions']} transitions)"
    )
    objects = s.get("objects")
    console.print(
        f"placed {s['placed']} of {objects if objects is not None else '?'} objects"
        + (f", {s['correct_bin']} in the correct bin" if "correct_bin" in s else "")
    )
    if s["final_state"] == "Done" and s.get("objects_left"):
        why = f": {_shown(s['incomplete_reason'])}" if s.get("incomplete_reason") else ""
        console.print(f"[yellow]incomplete:[/yellow] {s['objects_left']} object(s) left in the cell{why}")
    console.print(
        f"failures detected: phase 1 (approach) {f['phase1']}, phase 2 (grasp) {f['phase2']}, "
        f"phase 3 (pick-up) {f['phase3']}; recovered from {s['recoveries']}"
    )
    names = {1: "approach", 2: "grasp", 3: "pick-up"}
    for f_ in s.get("failures", []):
        console.print(
            f"  t={f_['t']:7.2f} s  phase {f_['phase']} ({names[f_['phase']]}) in {f_['state']}: "
            f"{f_['event']} -> {f_['to']}: {_shown(f_['reason'])}"
        )
    if s["per_object"]:
        table = Table("#", "object", "bin", "sim time (s)", "attempts")
        for i, p in enumerate(s["per_object"], 1):
            table.add_row(
                str(i), _shown(p["category"]), _shown(p["bin"]), f"{p['cycle_time_s']:.2f}", str(p["attempts"])
            )
        console.print(table)
    if "abort_reason" in s:
        console.print(f"[red]aborted:[/red] {_shown(s['abort_reason'])}")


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
        fail([f"--active {a!r}: no such state (states: {', '.join(chart.state_names())})" for a in unknown])
    text = chart.to_mermaid(active=active) if fmt == "mermaid" else chart.to_dot(active=active)
    if out:
        try:
            check_output(out, "--out", inputs=[file])
            write_atomic(out, text)
        except FileProblem as exc:
            fail([str(exc)])
        except OSError as exc:
            fail(problem("not_written", option="--out", path=out, why=describe_os_error(exc)))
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


@main.command()
@click.argument("what", metavar="mission|cell|scenario|KIND")
@click.argument("name", required=False)
def schema(what: str, name: str | None) -> None:
    """The JSON schema of a file or a component's parameters: every key, its default and bounds.

    `pickfsm schema mission`, `pickfsm schema cell`, `pickfsm schema scenario pybullet`
    (a backend's scenario), `pickfsm schema tracker partcf` (a component's parameters;
    kinds: see `pickfsm components`). A value outside the bounds is refused.
    """
    from pickfsm.config import MissionConfig

    registry = load_registry_with_warnings()
    if what in ("mission", "cell"):
        model: Any = MissionConfig if what == "mission" else CellConfig
    elif what == "scenario" or what in KINDS:
        if name is None:
            fail([f"schema {what}: give the component's name (see `pickfsm components`)"])
        try:
            info = registry.get("backend" if what == "scenario" else what, name)
        except UnknownComponent as exc:
            fail([str(exc)])
        model = info.scenario if what == "scenario" else info.params
        if model is None:
            fail([f"backend {name!r} takes no scenario"])
    else:
        fail([f"schema {what!r}: give mission, cell, scenario BACKEND or one of: {', '.join(KINDS)}"])
    click.echo(json.dumps(model.model_json_schema(), indent=2, ensure_ascii=False))


@click.group()
def plot() -> None:
    """Plots of recorded runs."""


@click.group("train")
def train_group() -> None:
    """Train a learned component."""


@click.group("eval")
def eval_group() -> None:
    """Score a learned component on a dataset."""


@click.group("export")
def export_group() -> None:
    """Export a learned component for other runtimes."""


def _mount_subcommands() -> None:
    from pickfsm.calibration.cli import calibrate
    from pickfsm.campaign.cli import campaign
    from pickfsm.datasets.cli import dataset
    from pickfsm.detection.cli import eval_detector, export_detector, train_detector
    from pickfsm.proprioception.cli import calibrate_contact, plot_proprio
    from pickfsm.recording.cli import inspect, replay
    from pickfsm.tracking.cli import eval_tracking

    calibrate.add_command(calibrate_contact)
    main.add_command(calibrate)
    plot.add_command(plot_proprio)
    main.add_command(plot)
    main.add_command(eval_tracking)
    train_group.add_command(train_detector)
    main.add_command(train_group)
    eval_group.add_command(eval_detector)
    main.add_command(eval_group)
    export_group.add_command(export_detector)
    main.add_command(export_group)
    main.add_command(dataset)
    main.add_command(replay)
    main.add_command(inspect)
    main.add_command(campaign)


_mount_subcommands()


if __name__ == "__main__":  # pragma: no cover
    main()
