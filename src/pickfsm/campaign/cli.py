"""`pickfsm campaign run|report|show`: the papers' experiments as trial campaigns.

Exit codes: 0 every trial of the campaign is in the store (whatever their
outcomes); 2 a bad campaign file, flag or output folder (one line per problem);
128 + N stopped by signal N (the store keeps every finished trial; `--resume`
runs the rest).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import click

from pickfsm.cliutil import Progress, fail, load_registry_with_warnings, output_folder_problem, parse_sets
from pickfsm.config import ConfigError
from pickfsm.safeio import describe_os_error, write_atomic
from pickfsm.signals import NAMES, StopSignals


@click.group("campaign")
def campaign() -> None:
    """Run the papers' experiments (or your own) as reproducible trial campaigns."""


def _load(file: str, quick: bool, sets: tuple[str, ...], trials: int | None = None) -> Any:
    from pickfsm.campaign.spec import load_campaign

    try:
        return load_campaign(file, load_registry_with_warnings(), quick=quick, sets=parse_sets(sets), trials=trials)
    except ConfigError as exc:
        fail(exc.problems, None if exc.located else file)


_quick = click.option("--quick", is_flag=True, help="the campaign's quick scale (its `quick:` section)")
_trials = click.option(
    "--trials",
    type=click.IntRange(1),
    default=None,
    help="only the first N trials of each cell (the full campaign's own: --resume grows them)",
)
_sets = click.option(
    "--set", "sets", multiple=True, metavar="KEY=VALUE", help="override a mission value in every trial"
)


@campaign.command("run")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path), help="folder of the results store")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1, 256), help="local worker processes")
@click.option(
    "--ray",
    "ray_address",
    is_flag=False,
    flag_value="local",
    default=None,
    metavar="[ADDRESS]",
    help='run the trials as Ray tasks: a local Ray, or the cluster at ADDRESS (pip install -e ".[ray]")',
)
@click.option("--resume", is_flag=True, help="run only the trials the store in --out lacks")
@click.option(
    "--record",
    type=click.Choice(["failed", "all", "none"]),
    default=None,
    help="keep MCAP logs (DIR/logs) of failed trials, of all, or none [default: the campaign's, else failed]",
)
@_quick
@_trials
@_sets
def run_campaign_command(
    file: str,
    out_dir: Path,
    workers: int,
    ray_address: str | None,
    resume: bool,
    record: str | None,
    quick: bool,
    trials: int | None,
    sets: tuple[str, ...],
) -> None:
    """Run a campaign's trials into DIR/results.sqlite, with a progress bar.

    A trial's seed comes from the campaign seed, its cell and its index, so the
    store does not depend on the number of workers or on Ray. A trial that
    raises or times out is recorded and the campaign goes on. Ctrl-C stops at
    once and keeps every finished trial; `--resume` runs the missing ones.
    """
    from pickfsm.campaign.runner import campaign_meta
    from pickfsm.campaign.store import ResultStore, StoreMismatch

    camp = _load(file, quick, sets, trials)
    problem = output_folder_problem("--out", out_dir)
    if problem:
        fail(problem)
    try:
        store = ResultStore.open(out_dir, campaign_meta(camp), camp.spec_hashes(), resume=resume)
    except StoreMismatch as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"--out {out_dir}: {describe_os_error(exc)}")
    record = record or camp.config.record
    record_dir = out_dir / "logs" if record != "none" else None
    if record_dir is not None:
        record_dir.mkdir(exist_ok=True)
    try:
        code = _run(camp, store, workers, ray_address, record, record_dir)
    finally:
        store.close()
    sys.exit(code)


def _executor(workers: int, ray_address: str | None) -> Any:
    from pickfsm.campaign.runner import LocalPool, RayPool

    if ray_address is None:
        return LocalPool(workers)
    try:
        return RayPool(None if ray_address == "local" else ray_address, workers if workers > 1 else None)
    except RuntimeError as exc:
        fail(str(exc))


def _run(camp: Any, store: Any, workers: int, ray_address: str | None, record: str, record_dir: Path | None) -> int:
    from pickfsm.campaign.runner import run_campaign

    stop = threading.Event()
    signals = StopSignals.install().reset()
    executor = _executor(workers, ray_address)
    todo = len(set(camp.spec_hashes()) - store.done_ids())
    where = f"{len(camp.trials)} trials, {todo} to run, on {'Ray' if ray_address else f'{workers} worker(s)'}"
    click.echo(f"campaign {camp.config.name}: {where}", err=True)
    bar, lines = Progress(todo, "trials"), _Lines(todo)
    signals.attach(lambda reason, event: stop.set())
    try:
        with bar.run():
            tally = run_campaign(
                camp,
                store,
                executor,
                record=record,
                record_dir=record_dir,
                on_row=lambda row, p: _on_row(bar, lines, row, p),
                stop=stop,
            )
    finally:
        signals.finalising = True
        executor.close()
        signals.detach()
    left = len(set(camp.spec_hashes()) - store.done_ids())
    click.echo(f"{tally.done} of {tally.total} trials in {store.path}: {tally.note()}", err=True)
    if signals.received is not None:
        name = NAMES.get(signals.received, signals.received)
        click.echo(f"interrupted: stopped by {name}; {left} trials left (run again with --resume)", err=True)
        return 128 + signals.received
    click.echo(f"report: pickfsm campaign report {store.path.parent}", err=True)
    return 0


class _Lines:
    """Without a terminal (a log file, CI) the bar shows nothing: a line at most every `every_s`."""

    def __init__(self, todo: int, every_s: float = 30.0) -> None:
        self.todo, self.every_s = todo, every_s
        self.t0 = self.last = time.monotonic()
        self.ran = 0

    def __call__(self, progress: Any) -> None:
        self.ran += 1
        now = time.monotonic()
        if sys.stderr.isatty() or (now - self.last < self.every_s and self.ran < self.todo):
            return
        self.last = now
        eta = (now - self.t0) / self.ran * (self.todo - self.ran)
        click.echo(f"trials {progress.done}/{progress.total}, {progress.note()}, ETA {eta / 60:.0f} min", err=True)


def _on_row(bar: Progress, lines: _Lines, row: dict[str, Any], progress: Any) -> None:
    if row["outcome"] in ("error", "timeout"):
        bar.say(f"{row['trial_id']}: {row['outcome']}: {row.get('error')}")
    bar.advance(progress.note())
    lines(progress)


@campaign.command("report")
@click.argument("folder", type=click.Path(file_okay=False, path_type=Path))
@click.option("--format", "fmt", type=click.Choice(["md", "json"]), default="md", show_default=True)
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), help="write here, not to stdout")
@click.option("--plots/--no-plots", default=True, show_default=True, help="PNG plots in FOLDER/plots")
def report_command(folder: Path, fmt: str, out_path: Path | None, plots: bool) -> None:
    """The campaign's tables in its paper's layout, ours beside the paper's figures."""
    from pickfsm.campaign.report import build_report, markdown
    from pickfsm.campaign.store import ResultStore

    try:
        store = ResultStore.read(folder)
    except FileNotFoundError as exc:
        fail(str(exc))
    try:
        meta, rows = store.meta(), list(store.rows())
    finally:
        store.close()
    report = build_report(meta, rows)
    if plots and rows:
        from pickfsm.campaign.plots import write_plots

        (folder / "plots").mkdir(exist_ok=True)
        report["plots"] = [str(p) for p in write_plots(meta, rows, folder / "plots")]
    text = json.dumps(report, indent=2, ensure_ascii=False) + "\n" if fmt == "json" else markdown(report)
    if out_path is None:
        click.echo(text, nl=False)
        return
    try:
        write_atomic(out_path, text)
    except OSError as exc:
        fail(f"--out {out_path}: {describe_os_error(exc)}")


@campaign.command("show")
@click.argument("file", type=click.Path(dir_okay=False))
@_quick
@_trials
@_sets
def show_command(file: str, quick: bool, trials: int | None, sets: tuple[str, ...]) -> None:
    """Check a campaign file (and the mission of every cell) and list its grid."""
    camp = _load(file, quick, sets, trials)
    per_cell = len(camp.trials) // max(1, len(camp.cells))
    click.echo(f"campaign {camp.config.name}: {len(camp.cells)} cells x {per_cell} trials = {len(camp.trials)} trials")
    click.echo(f"mission {camp.mission_path} (sha256 {camp.mission_sha})")
    for cell in camp.cells:
        click.echo("  " + (", ".join(f"{k}={v}" for k, v in cell.items()) or "(one cell)"))
