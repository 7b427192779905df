"""Command-line tools of the tracking package, mounted on `pickfsm`:

    pickfsm eval-tracking DIR --trackers partcf,csrt,kcf,mil --out OUT [--runs N]

Bad input gives one `error:` line and exit code 2, never a traceback: the
dataset and `--out` are checked before any tracker runs, and a report that
cannot be written (a full disk, a permission) says which file failed and
what was written already (the scores table is printed before writing).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from pickfsm.cliutil import Progress, fail, output_folder_problem, printable, problem
from pickfsm.safeio import describe_os_error

if TYPE_CHECKING:
    from .evaluation import OTBSequence


def _written(paths: list[Path], out_dir: Path) -> str:
    """What a failed report had written already, in a few words."""
    top = [p.name for p in paths if p.parent == out_dir]
    boxes = len(paths) - len(top)
    parts = top + ([f"{boxes} box file(s) under {out_dir / 'results'}"] if boxes else [])
    return ", ".join(parts) if parts else "nothing"


@click.command("eval-tracking")
@click.argument("directory", type=click.Path(path_type=Path))
@click.option(
    "--trackers",
    default="partcf,csrt,kcf,mil",
    show_default=True,
    help="comma-separated tracker names (see `pickfsm components`)",
)
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path), help="folder for the report")
@click.option(
    "--runs",
    default=1,
    show_default=True,
    type=click.IntRange(1, 100),
    help="runs per sequence (stochastic trackers differ between runs)",
)
@click.option("--sequences", "only", default="", help="comma-separated sequence names (default: all)")
def eval_tracking(directory: Path, trackers: str, out_dir: Path, runs: int, only: str) -> None:
    """One-pass evaluation (OTB protocol) of trackers over a folder of OTB-layout sequences.

    Writes OUT/summary.json, OUT/results.md, OUT/precision.png, OUT/success.png
    and each tracker's boxes (OTB format) under OUT/results/TRACKER/SEQ.txt.
    OpenCV runs on one thread, so every tracker's FPS is on one core.

    Checked before any tracker runs (one error line, exit 2): OUT is a folder
    or can be made; every sequence's ground truth is a regular text file of
    4 numbers a row, one row per frame; all frames of a sequence have one
    size; the first box is finite, at least 5x5 px inside the first frame
    and at least half inside it. Other ground-truth rows that are NaN, <= 0,
    infinite or beyond 100x the image are invalid frames, as in OTB.

    A tracker that raises or gives no usable box on a frame has no box there
    (OTB takes its previous one); one whose init raises has none after frame
    1. Both are counted (failed updates, failed inits) in the report.
    OpenCV's trackers start from the part of the box inside the image.
    """
    import cv2

    cv2.setNumThreads(1)
    seqs, factories = _checked_inputs(directory, trackers, out_dir, only)
    _note_rows_beyond_otb(seqs)
    try:
        out_dir.mkdir(exist_ok=True)
    except OSError as exc:
        fail(problem("not_made", option="--out", path=out_dir, why=describe_os_error(exc)))
    _evaluate_and_report(seqs, factories, runs, out_dir)


def _checked_inputs(
    directory: Path, trackers: str, out_dir: Path, only: str
) -> tuple[list[OTBSequence], dict[str, Callable[..., Any]]]:
    """The options checked before any tracker runs: the sequences and a factory per tracker."""
    from . import make_tracker_factory
    from .evaluation import EvaluationError, read_dataset

    names = [t.strip() for t in trackers.split(",") if t.strip()]
    if not names:
        fail(problem("none_given", option="--trackers", what="tracker name"))
    folder_problem = output_folder_problem("--out", out_dir)
    if folder_problem:
        fail(folder_problem)
    try:
        seqs = read_dataset(directory, [s.strip() for s in only.split(",") if s.strip()] or None)
        factories = {n: make_tracker_factory(n) for n in names}
    except (EvaluationError, LookupError, ValueError) as exc:
        fail(str(exc))
    return seqs, factories


def _note_rows_beyond_otb(seqs: list[OTBSequence]) -> None:
    for seq in seqs:
        rows = seq.rows_invalid_beyond_otb()
        if rows:
            shown = ", ".join(map(str, rows[:10])) + (f" and {len(rows) - 10} more" if len(rows) > 10 else "")
            click.echo(
                printable(
                    f"note: {seq.name}/groundtruth_rect.txt: row(s) {shown} infinite or beyond "
                    "100x the image: scored as invalid frames (overlap -1, error -1)"
                ),
                err=True,
            )


def _evaluate_and_report(
    seqs: list[OTBSequence], factories: dict[str, Callable[..., Any]], runs: int, out_dir: Path
) -> None:
    """Every tracker over every sequence, the scores printed, then the report written."""
    from .evaluation import EvaluationError, ReportError, evaluate, write_report

    prog = Progress(len(factories) * len(seqs) * runs, "tracking")
    try:
        with prog.run():
            result = evaluate(seqs, factories, runs=runs, on_run=lambda t, s: prog.advance(f"{t} {s}"))
    except EvaluationError as exc:
        fail(str(exc))
    # The scores first: a report that then cannot be written does not lose them.
    click.echo(result.markdown_table())
    for tr in result.trackers.values():
        line = tr.failure_line()
        if line:
            click.echo(printable(line))
    try:
        paths = write_report(result, out_dir)
    except ReportError as exc:
        fail(f"--out: {exc}; written already: {_written(exc.written, out_dir)}")
    click.echo(f"wrote {', '.join(str(p) for p in paths)}")
