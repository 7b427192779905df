"""`pickfsm dataset ...`: the commands that make data sets.

    pickfsm dataset tracking --out DIR --sequences N --seed S
    pickfsm dataset bolts --split controlled|challenging --n N --out DIR --seed S

`tracking`: eye-in-hand occlusion sequences (OTB layout); `bolts`: bolt
detection images with their boxes (YOLO layout: images/, labels/, data.yaml).
Each checks its options and output folder before anything is rendered, and
shows a progress bar on a terminal.
"""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn, cast

import click

from pickfsm.cliutil import Progress, bug, fail, output_folder_problem, problem

CELL_OPTION = click.option(
    "--cell",
    "cell_path",
    default=None,
    type=click.Path(path_type=Path),
    help="cell file (default: configs/pybullet_cell.yaml)",
)


def _check_cell_and_out(cell: Path, out_dir: Path) -> None:
    """Both commands render in a cell file into a folder: refused before anything is rendered."""
    if not cell.is_file():
        fail(problem("no_file", option="--cell", path=cell))
    folder_problem = output_folder_problem("--out", out_dir)
    if folder_problem:
        fail(folder_problem)


def _render_failed(exc: Exception, what: str) -> NoReturn:
    """A render's error as one line: a bad cell file its problems, anything else a bug."""
    from pickfsm.config import ConfigError

    if isinstance(exc, ConfigError):
        fail("; ".join(exc.problems))
    fail(bug(f"cannot render the {what}", exc))


@click.group("dataset")
def dataset() -> None:
    """Make evaluation data sets."""


@dataset.command("tracking")
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path), help="folder for the sequences")
@click.option("--sequences", default=21, show_default=True, type=click.IntRange(1, 1000))
@click.option("--seed", default=0, show_default=True, type=int)
@CELL_OPTION
@click.option(
    "--rate",
    "rate_hz",
    default=10.0,
    show_default=True,
    type=click.FloatRange(1.0, 100.0),
    help="frames per second captured",
)
def dataset_tracking(out_dir: Path, sequences: int, seed: int, cell_path: Path | None, rate_hz: float) -> None:
    """Render eye-in-hand approach-and-grasp sequences with partial occlusion in the pybullet cell (OTB layout)."""
    from pickfsm.datasets.tracking import DEFAULT_CELL, SequenceInfo, generate

    cell = cell_path or DEFAULT_CELL
    _check_cell_and_out(cell, out_dir)
    prog = Progress(sequences, "sequences")

    def on_sequence(i: SequenceInfo) -> None:
        prog.advance(i.spec.name)
        prog.say(
            f"{i.spec.name}: {i.frames} frames, max covered {100 * i.max_occlusion:.0f}%, "
            f"{i.band_frames} frames 30-70% covered, mount yaw {i.spec.mount_yaw_deg:+.1f}°"
        )

    try:
        with prog.run():
            infos = generate(out_dir, sequences, seed, cell, rate_hz, on_sequence=on_sequence)
    except Exception as exc:  # noqa: BLE001 - the simulator's own errors become one line
        _render_failed(exc, "sequences")
    frames = sum(i.frames for i in infos)
    covered = sum(1 for i in infos if i.band_frames > 0)
    click.echo(f"wrote {len(infos)} sequences ({frames} frames) to {out_dir}; {covered} have the target 30-70% covered")


@dataset.command("bolts")
@click.option(
    "--split",
    required=True,
    metavar="controlled|challenging",
    help="controlled: bolts apart on the clean table in the cell's light; challenging: varied light, clusters, "
    "occlusion, reflections, clutter, blur and noise",
)
@click.option("--n", "n", required=True, type=int, help="number of images")
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path), help="folder for the dataset")
@click.option("--seed", default=0, show_default=True, type=int)
@CELL_OPTION
@click.option("--val-fraction", default=0.15, show_default=True, type=float, help="share of the scenes for val")
@click.option("--test-fraction", default=0.15, show_default=True, type=float, help="share of the scenes for test")
@click.option("--overwrite", is_flag=True, help="replace the dataset (or unfinished run) already in --out")
def dataset_bolts(
    split: str,
    n: int,
    out_dir: Path,
    seed: int,
    cell_path: Path | None,
    val_fraction: float,
    test_fraction: float,
    overwrite: bool,
) -> None:
    """Render bolt detection images of the pybullet cell's eye-in-hand camera, labelled from the
    renderer's segmentation (YOLO layout; seed 001 §4.1)."""
    from pickfsm.datasets.bolts import DEFAULT_CELL, MAX_IMAGES, ImageInfo, Split, generate, output_problem

    cell = cell_path or DEFAULT_CELL
    _check_bolt_options(split, n, val_fraction, test_fraction, MAX_IMAGES)
    _check_cell_and_out(cell, out_dir)
    taken = output_problem(out_dir, overwrite)
    if taken:
        fail(problem("not_written", option="--out", path=out_dir, why=taken))
    prog = Progress(n, "images")

    def on_image(i: ImageInfo) -> None:
        prog.advance(i.name)

    try:
        with prog.run():
            info = generate(
                out_dir,
                cast(Split, split),
                n,
                seed,
                cell,
                val_fraction,
                test_fraction,
                overwrite=overwrite,
                on_image=on_image,
            )
    except Exception as exc:  # noqa: BLE001 - the simulator's own errors become one line
        if isinstance(exc, ValueError):  # the plan's own refusals (ConfigError is not one)
            fail(str(exc))
        if isinstance(exc, OSError):
            from pickfsm.safeio import describe_os_error

            fail(problem("not_written", option="--out", path=out_dir, why=describe_os_error(exc)))
        _render_failed(exc, "images")
    subsets = ", ".join(f"{k} {v}" for k, v in info.per_subset.items())
    classes = ", ".join(f"{k} {v}" for k, v in info.per_class.items())
    click.echo(
        f"wrote {info.images} images ({subsets}) with {info.boxes} boxes ({classes}) to {out_dir} "
        f"in {info.seconds:.0f} s ({info.seconds / max(1, info.images):.2f} s an image)"
    )


def _check_bolt_options(split: str, n: int, val_fraction: float, test_fraction: float, max_images: int) -> None:
    problems = []
    if split not in ("controlled", "challenging"):
        problems.append(problem("expected", option="--split", value=split, what="controlled or challenging"))
    if not 1 <= n <= max_images:
        problems.append(
            problem("at_least", option="--n", least=1)
            if n < 1
            else problem("expected", option="--n", value=n, what=f"at most {max_images} images")
        )
    for option, value in (("--val-fraction", val_fraction), ("--test-fraction", test_fraction)):
        if not 0.0 <= value < 1.0:
            problems.append(problem("expected", option=option, value=value, what="a share of the scenes, 0 to below 1"))
    if not problems and val_fraction + test_fraction >= 1.0:
        problems.append(
            problem(
                "expected",
                option="--val-fraction",
                value=val_fraction,
                what=f"a share that leaves scenes for training with --test-fraction {test_fraction} (a sum below 1)",
            )
        )
    if problems:
        fail(problems)
