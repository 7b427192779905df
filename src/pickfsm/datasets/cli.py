"""`pickfsm dataset ...`: the commands that make data sets.

    pickfsm dataset tracking --out DIR --sequences N --seed S

Each checks its options and output folder before anything is rendered, and
shows a progress bar on a terminal.
"""

from __future__ import annotations

from pathlib import Path

import click

from pickfsm.cliutil import Progress, bug, fail, output_folder_problem, problem


@click.group("dataset")
def dataset() -> None:
    """Make evaluation data sets."""


@dataset.command("tracking")
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path), help="folder for the sequences")
@click.option("--sequences", default=21, show_default=True, type=click.IntRange(1, 1000))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option(
    "--cell",
    "cell_path",
    default=None,
    type=click.Path(path_type=Path),
    help="cell file (default: configs/pybullet_cell.yaml)",
)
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
    if not cell.is_file():
        fail(problem("no_file", option="--cell", path=cell))
    folder_problem = output_folder_problem("--out", out_dir)
    if folder_problem:
        fail(folder_problem)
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
        from pickfsm.config import ConfigError

        if isinstance(exc, ConfigError):
            fail("; ".join(exc.problems))
        fail(bug("cannot render the sequences", exc))
    frames = sum(i.frames for i in infos)
    covered = sum(1 for i in infos if i.band_frames > 0)
    click.echo(f"wrote {len(infos)} sequences ({frames} frames) to {out_dir}; {covered} have the target 30-70% covered")
