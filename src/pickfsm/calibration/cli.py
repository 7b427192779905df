"""`pickfsm calibrate handeye`: eye-in-hand calibration from recorded or synthetic stations.

Mount with `main.add_command(calibrate)`. Exit codes: 0 success, 2 bad input
(one line per problem on stderr, never a traceback).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
import numpy as np

from pickfsm.cliutil import fail, problem

if TYPE_CHECKING:
    from pickfsm.calibration.handeye import HandEyeCalibration
    from pickfsm.calibration.synthetic import SyntheticDataset
    from pickfsm.calibration.workflow import HandEyeRun

# The calibration modules (and OpenCV) load when the command runs, not when it is mounted.
METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis", "refined")


def _check_writable(path: str | Path | None) -> None:
    """Refuse a --write target that cannot be updated, before any work is done."""
    from pickfsm.safeio import FileProblem, check_output

    try:
        check_output(str(path), "--write")
    except FileProblem as exc:
        fail(str(exc))


def _parse_dist(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        fail(problem("expected", option="--dist", value=text, what="comma-separated numbers k1,k2,p1,p2[,k3...]"))
    if len(values) not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(values)):
        fail(f"--dist {text!r}: OpenCV takes 4, 5, 8, 12 or 14 finite coefficients, got {len(values)}")
    return np.array(values)


calibrate = click.Group("calibrate", help="Calibrate the cell: hand-eye (camera on the flange).")


@calibrate.command("handeye")
@click.option(
    "--poses",
    "poses_path",
    type=click.Path(dir_okay=False),
    help="flange poses T_base_flange, one per image (YAML/JSON/CSV; 4x4 or xyz + quaternion)",
)
@click.option(
    "--pose-unit",
    type=click.Choice(["m", "mm"]),
    default=None,
    help="unit of the translations in --poses (default: the file's `unit:`, else m)",
)
@click.option(
    "--images",
    "images_dir",
    type=click.Path(file_okay=False),
    help="one board image per pose, taken in the sorted order of the file names",
)
@click.option("--board", "board_text", default="9x6", show_default=True, help="inner corners COLSxROWS")
@click.option("--square-m", type=float, default=0.025, show_default=True, help="checkerboard square side (m)")
@click.option(
    "--intrinsics",
    "intrinsics_path",
    type=click.Path(dir_okay=False),
    help="cell config whose camera: fx, fy, cx, cy to use (default: --cell)",
)
@click.option("--dist", "dist_text", default=None, help="lens distortion k1,k2,p1,p2[,k3] (default: none)")
@click.option("--skip-bad-images", is_flag=True, help="leave out images without a board (and their poses)")
@click.option("--synthetic", is_flag=True, help="generate the stations instead of reading them")
@click.option("--poses-count", type=int, default=20, show_default=True, help="synthetic: number of stations")
@click.option("--noise-px", type=float, default=0.3, show_default=True, help="synthetic: corner noise (px)")
@click.option(
    "--noise-rot-deg",
    type=float,
    default=0.01,
    show_default=True,
    help="synthetic: flange rotation noise (deg, per axis)",
)
@click.option(
    "--noise-trans-mm",
    type=float,
    default=0.05,
    show_default=True,
    help="synthetic: flange translation noise (mm, per axis)",
)
@click.option("--seed", type=int, default=0, show_default=True, help="synthetic: random seed")
@click.option("--render", is_flag=True, help="synthetic: render images and detect the board in them")
@click.option(
    "--export",
    "export_dir",
    type=click.Path(file_okay=False),
    help="synthetic: write poses.yaml, images/ (with --render) and truth.yaml there",
)
@click.option("--method", type=click.Choice([*METHODS, "all"]), default="all", show_default=True)
@click.option(
    "--pixel-sigma",
    type=float,
    default=None,
    help="corner noise (px) the refinement assumes (default: estimated from the PnP residuals)",
)
@click.option(
    "--robot-sigma-deg",
    type=float,
    default=None,
    help="flange rotation noise the refinement assumes (default 0.01; synthetic: --noise-rot-deg)",
)
@click.option(
    "--robot-sigma-mm",
    type=float,
    default=None,
    help="flange translation noise the refinement assumes (default 0.05; synthetic: --noise-trans-mm)",
)
@click.option("--cell", "cell_path", type=click.Path(dir_okay=False), help="cell config (intrinsics; --write target)")
@click.option(
    "--write", is_flag=True, help="write the result (refined with --method all) into the cell's camera.T_flange_cam"
)
@click.option("--json", "as_json", is_flag=True, help="print the results as JSON instead of a table")
def handeye(
    board_text: str,
    square_m: float,
    dist_text: str | None,
    cell_path: str | None,
    write: bool,
    as_json: bool,
    **options: Any,  # the fields of HandEyeRequest and SyntheticOptions, by the same names
) -> None:
    """Solve AX = XB for X = T_flange_cam (eye-in-hand, seed 001 §3.2.1).

    \b
    Recorded:  --poses poses.yaml --images shots/ --board 9x6 --square-m 0.025 --cell cell.yaml
    Synthetic: --synthetic --poses-count 20 --noise-px 0.3 --noise-rot-deg 0.01 --noise-trans-mm 0.05 --seed 0

    Every OpenCV method (tsai, park, horaud, andreff, daniilidis) and our
    refinement (reprojection of every corner, jointly with the board pose and
    small flange-pose corrections) are run; the table shows each one's
    reprojection RMS and the board's scatter in the base frame, and in
    synthetic mode its error against the truth. `--cell FILE --write` stores
    the result in camera.T_flange_cam, keeping the file's other content
    (comments too, when the layout allows; it says when it could not).
    """
    from dataclasses import fields

    from pickfsm.calibration.board import Checkerboard
    from pickfsm.calibration.handeye import HandEyeError
    from pickfsm.calibration.workflow import HandEyeRequest, SyntheticOptions, problem_lines, run_handeye

    if write and not cell_path:
        fail(problem("needs", option="--write", what="--cell FILE (the cell config to update)"))
    if write:
        _check_writable(cell_path)
    try:
        board = Checkerboard.parse(board_text, square_m)
    except ValueError as exc:
        fail(str(exc))
    dist = _parse_dist(dist_text)
    generate = SyntheticOptions(**{f.name: options.pop(f.name) for f in fields(SyntheticOptions)})
    request = HandEyeRequest(board, dist, cell_path=cell_path, generate=generate, **options)
    try:
        run = run_handeye(request)
    except HandEyeError as exc:
        fail(problem_lines(exc))
    _report(run, _write_cell(cell_path, run) if write else None, as_json)


def _write_cell(cell_path: str | None, run: HandEyeRun) -> str:
    """Store the chosen estimate in the cell's camera.T_flange_cam; the line that says so."""
    from pickfsm.calibration.cellfile import CellFileError, write_T_flange_cam
    from pickfsm.calibration.workflow import problem_lines

    assert cell_path is not None
    try:
        kept = write_T_flange_cam(cell_path, run.estimate.T_flange_cam)
    except (CellFileError, OSError) as exc:
        fail(problem_lines(exc))
    return f"wrote camera.T_flange_cam ({run.chosen}) to {cell_path}" + (
        "" if kept else " (rewritten with yaml.safe_dump: its comments were not preserved)"
    )


def _report(run: HandEyeRun, written: str | None, as_json: bool) -> None:
    """The result on stdout (JSON, or a table then the line saying what was written), warnings on stderr."""
    if as_json:
        click.echo(json.dumps(_as_dict(run, written), indent=2))
    else:
        _print_table(run)
        if written:
            click.echo(written)
    for line in run.calibration.warnings:
        click.echo(f"warning: {line}", err=True)


def _errors(result: HandEyeCalibration, truth: SyntheticDataset | None) -> dict[str, tuple[float, float]]:
    from pickfsm.calibration.se3 import pose_error

    if truth is None:
        return {}
    return {m: pose_error(e.T_flange_cam, truth.T_flange_cam) for m, e in result.estimates.items()}


def _print_table(run: HandEyeRun) -> None:
    result = run.calibration
    click.echo(_heading(run))
    for line in run.notes:
        click.echo(f"  {line}")
    for line in _method_table(result, _errors(result, run.truth)):
        click.echo(line)
    for m, why in result.failures.items():
        click.echo(f"{m}: no result ({why})")
    ref = result.refinement
    if ref is not None:
        sigma = "" if ref.pixel_sigma_px is None else f", σ_px {ref.pixel_sigma_px:.3f}"
        click.echo(
            f"refined: {ref.objective} objective from {ref.initial_method}, cost {ref.cost_initial:.6g} -> "
            f"{ref.cost:.6g} in {ref.iterations} iterations ({ref.reason}){sigma}; flange corrections "
            f"{ref.robot_correction_rms_deg:.4f}° / {ref.robot_correction_rms_mm:.4f} mm RMS"
        )
    click.echo(f"T_flange_cam ({run.chosen}):")
    for row in run.estimate.T_flange_cam:
        click.echo("  [" + ", ".join(f"{v: .9f}" for v in row) + "]")


def _heading(run: HandEyeRun) -> str:
    head = f"hand-eye calibration (eye-in-hand), {run.stations} stations"
    if run.truth is not None:
        s = run.truth.spec
        pixels = f"rendered images (grey noise {s.image_noise:g})" if s.render else f"σ_px {s.noise_px:g}"
        head += f", synthetic seed {s.seed}: {pixels}, robot {s.noise_rot_deg:g}° / {s.noise_trans_mm:g} mm"
    return head


def _method_table(result: HandEyeCalibration, errors: dict[str, tuple[float, float]]) -> list[str]:
    """One line per method (errors against the truth when known), columns aligned."""
    cols = ["method", "reproj px", "scatter mm", "x mm", "y mm", "z mm"]
    if errors:
        cols[1:1] = ["rot err °", "trans err mm"]
    rows = []
    for m, e in result.estimates.items():
        t = e.T_flange_cam[:3, 3] * 1000.0
        q = e.quality
        row = [
            m,
            "-" if q.reprojection_rms_px is None else f"{q.reprojection_rms_px:.3f}",
            f"{q.board_scatter_mm:.3f}",
            f"{t[0]:.3f}",
            f"{t[1]:.3f}",
            f"{t[2]:.3f}",
        ]
        if errors:
            row[1:1] = [f"{errors[m][0]:.4f}", f"{errors[m][1]:.4f}"]
        rows.append(row)
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    return [
        "  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths, strict=True)))
        for r in [cols, *rows]
    ]


def _as_dict(run: HandEyeRun, written: str | None) -> dict[str, Any]:
    result, truth = run.calibration, run.truth
    errors = _errors(result, truth)
    out: dict[str, Any] = {"chosen": run.chosen, "methods": {}, "failures": result.failures, "notes": list(run.notes)}
    for m, e in result.estimates.items():
        item: dict[str, Any] = {
            "T_flange_cam": e.T_flange_cam.tolist(),
            "T_base_board": e.T_base_board.tolist(),
            "objective": e.objective,
            "reprojection_rms_px": e.quality.reprojection_rms_px,
            "board_scatter_mm": e.quality.board_scatter_mm,
            "axxb_rot_deg": e.quality.axxb_rot_deg,
            "axxb_trans_mm": e.quality.axxb_trans_mm,
        }
        if errors:
            item["rot_err_deg"], item["trans_err_mm"] = errors[m]
        out["methods"][m] = item
    if result.refinement is not None:
        out["refinement"] = dict(result.refinement.__dict__)
    if truth is not None:
        out["truth"] = {"T_flange_cam": truth.T_flange_cam.tolist()}
    if written:
        out["written"] = written
    return out


__all__ = ["calibrate", "handeye"]
