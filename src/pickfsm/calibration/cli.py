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
import yaml

from pickfsm.cliutil import fail

if TYPE_CHECKING:
    from pickfsm.calibration.handeye import HandEyeCalibration
    from pickfsm.calibration.synthetic import SyntheticDataset

# The calibration modules (and OpenCV) load when the command runs, not when it is mounted.
METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis", "refined")
REFINED = "refined"


def _check_writable(path: str | Path | None) -> None:
    """Refuse a --write target that cannot be updated, before any work is done."""
    from pickfsm.safeio import FileProblem, check_output

    try:
        check_output(str(path), "--write")
    except FileProblem as exc:
        fail(str(exc))


def _problems(exc: Exception) -> list[str]:
    lines = getattr(exc, "problems", None)
    return list(lines) if lines else [str(exc) or type(exc).__name__]


def _parse_dist(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        fail(f"--dist {text!r}: expected comma-separated numbers k1,k2,p1,p2[,k3...]")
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
def handeye(  # noqa: C901 - issue 15: to become a workflow that returns its result, with a thin command
    poses_path: str | None,
    pose_unit: str | None,
    images_dir: str | None,
    board_text: str,
    square_m: float,
    intrinsics_path: str | None,
    dist_text: str | None,
    skip_bad_images: bool,
    synthetic: bool,
    poses_count: int,
    noise_px: float,
    noise_rot_deg: float,
    noise_trans_mm: float,
    seed: int,
    render: bool,
    export_dir: str | None,
    method: str,
    pixel_sigma: float | None,
    robot_sigma_deg: float | None,
    robot_sigma_mm: float | None,
    cell_path: str | None,
    write: bool,
    as_json: bool,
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
    from pickfsm.calibration.board import BoardDetectionError, Checkerboard, list_images
    from pickfsm.calibration.cellfile import CellFileError, read_intrinsics, write_T_flange_cam
    from pickfsm.calibration.handeye import (
        BoardObservations,
        HandEyeError,
        NoiseModel,
        calibrate_handeye,
        observe_images,
    )
    from pickfsm.calibration.posefile import PoseFileError, read_flange_poses
    from pickfsm.calibration.synthetic import SyntheticSpec, make_synthetic
    from pickfsm.types import CameraIntrinsics

    if write and not cell_path:
        fail("--write needs --cell FILE (the cell config to update)")
    if write:
        _check_writable(cell_path)
    try:
        board = Checkerboard.parse(board_text, square_m)
    except ValueError as exc:
        fail(str(exc))
    dist = _parse_dist(dist_text)
    intrinsics_source = intrinsics_path or cell_path
    try:
        intrinsics = read_intrinsics(intrinsics_source) if intrinsics_source else None
    except CellFileError as exc:
        fail(exc.problems)
    if cell_path and not Path(cell_path).is_file():
        fail(f"{cell_path}: no such file")

    truth: SyntheticDataset | None = None
    notes: list[str] = []
    images: list[Any] | None = None  # arrays or paths to detect the board in
    T_cam_board: np.ndarray | None = None
    observations: BoardObservations | None = None
    if synthetic:
        if poses_path or images_dir:
            fail("--synthetic generates the stations: leave out --poses and --images")
        try:
            spec = SyntheticSpec(
                n_poses=poses_count,
                noise_px=noise_px,
                noise_rot_deg=noise_rot_deg,
                noise_trans_mm=noise_trans_mm,
                seed=seed,
                board=board,
                intrinsics=intrinsics or CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0),
                render=render,
            )
            truth = make_synthetic(spec)
        except (ValueError, BoardDetectionError) as exc:
            fail(f"synthetic: {exc}")
        T_base_flange = truth.T_base_flange
        K = truth.K
        if export_dir:
            _export(Path(export_dir), truth)
            notes.append(f"exported the stations to {export_dir}")
        if render:
            images = list(truth.images or [])
        else:
            T_cam_board = truth.T_cam_board
            observations = BoardObservations(board.object_points(), truth.image_points, K)
        robot_deg = noise_rot_deg if robot_sigma_deg is None else robot_sigma_deg
        robot_mm = noise_trans_mm if robot_sigma_mm is None else robot_sigma_mm
    else:
        if render or export_dir:
            fail("--render and --export only apply with --synthetic")
        if not poses_path or not images_dir:
            fail("give --poses FILE and --images DIR (or --synthetic)")
        if intrinsics is None:
            fail("the camera intrinsics are needed: --intrinsics CELL.yaml or --cell CELL.yaml")
        try:
            T_base_flange = read_flange_poses(poses_path, pose_unit)
            files = list_images(Path(images_dir))
        except (PoseFileError, ValueError) as exc:
            fail(str(exc))
        if len(files) != len(T_base_flange):
            fail(
                f"{len(T_base_flange)} poses in {poses_path} but {len(files)} images in {images_dir}: "
                "one image per pose, in sorted file-name order"
            )
        K = intrinsics.K
        images = [str(f) for f in files]
        robot_deg = 0.01 if robot_sigma_deg is None else robot_sigma_deg
        robot_mm = 0.05 if robot_sigma_mm is None else robot_sigma_mm

    try:
        if images is not None:
            seen = observe_images(images, board, K, dist, skip_failed=skip_bad_images)
            T_base_flange = T_base_flange[list(seen.kept)]
            T_cam_board = seen.T_cam_board
            observations = seen.observations
            notes += [f"skipped: {line}" for line in seen.skipped]
            if truth is not None:
                truth = _subset(truth, seen.kept)
        methods = list(METHODS) if method == "all" else [method]
        noise = NoiseModel(pixel_sigma, robot_deg, robot_mm)
        assert T_cam_board is not None  # from the synthetic stations or the detected boards
        result = calibrate_handeye(
            T_base_flange, T_cam_board, observations=observations, methods=methods, noise=noise, board=board
        )
    except (HandEyeError, BoardDetectionError) as exc:
        fail(_problems(exc))

    chosen = REFINED if method == "all" else method
    estimate = result.estimates[chosen]
    written = None
    if write:
        assert cell_path is not None
        try:
            kept = write_T_flange_cam(cell_path, estimate.T_flange_cam)
        except (CellFileError, OSError) as exc:
            fail(_problems(exc))
        written = f"wrote camera.T_flange_cam ({chosen}) to {cell_path}" + (
            "" if kept else " (rewritten with yaml.safe_dump: its comments were not preserved)"
        )
    if as_json:
        click.echo(json.dumps(_as_dict(result, truth, chosen, written, notes), indent=2))
    else:
        _print_table(result, truth, chosen, len(T_base_flange), notes)
        if written:
            click.echo(written)
    for line in result.warnings:
        click.echo(f"warning: {line}", err=True)


def _subset(ds: SyntheticDataset, kept: tuple[int, ...]) -> SyntheticDataset:
    from dataclasses import replace

    idx = list(kept)
    return replace(
        ds,
        T_base_flange=ds.T_base_flange[idx],
        T_base_flange_true=ds.T_base_flange_true[idx],
        T_cam_board_true=ds.T_cam_board_true[idx],
        T_cam_board=ds.T_cam_board[idx],
        image_points=ds.image_points[idx],
    )


def _export(directory: Path, ds: SyntheticDataset) -> None:
    import cv2

    from pickfsm.calibration.posefile import write_flange_poses

    try:
        directory.mkdir(parents=True, exist_ok=True)
        write_flange_poses(directory / "poses.yaml", ds.T_base_flange)
        if ds.images is not None:
            (directory / "images").mkdir(exist_ok=True)
            for j, img in enumerate(ds.images):
                cv2.imwrite(str(directory / "images" / f"{j:03d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        truth = {
            "T_flange_cam": ds.T_flange_cam.tolist(),
            "T_base_board": ds.T_base_board.tolist(),
            "board": {"cols": ds.spec.board.cols, "rows": ds.spec.board.rows, "square_m": ds.spec.board.square_m},
            "camera": {
                "fx": float(ds.K[0, 0]),
                "fy": float(ds.K[1, 1]),
                "cx": float(ds.K[0, 2]),
                "cy": float(ds.K[1, 2]),
            },
            "noise": {"px": ds.spec.noise_px, "rot_deg": ds.spec.noise_rot_deg, "trans_mm": ds.spec.noise_trans_mm},
            "seed": ds.spec.seed,
        }
        (directory / "truth.yaml").write_text(
            yaml.safe_dump(truth, sort_keys=False, default_flow_style=None), encoding="utf-8"
        )
    except OSError as exc:
        fail(f"--export {directory}: {exc}")


def _errors(result: HandEyeCalibration, truth: SyntheticDataset | None) -> dict[str, tuple[float, float]]:
    from pickfsm.calibration.se3 import pose_error

    if truth is None:
        return {}
    return {m: pose_error(e.T_flange_cam, truth.T_flange_cam) for m, e in result.estimates.items()}


def _print_table(
    result: HandEyeCalibration, truth: SyntheticDataset | None, chosen: str, n: int, notes: list[str]
) -> None:
    errors = _errors(result, truth)
    ref = result.refinement
    head = f"hand-eye calibration (eye-in-hand), {n} stations"
    if truth is not None:
        s = truth.spec
        pixels = f"rendered images (grey noise {s.image_noise:g})" if s.render else f"σ_px {s.noise_px:g}"
        head += f", synthetic seed {s.seed}: {pixels}, robot {s.noise_rot_deg:g}° / {s.noise_trans_mm:g} mm"
    click.echo(head)
    for line in notes:
        click.echo(f"  {line}")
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
    click.echo("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cols, widths, strict=True))))
    for r in rows:
        click.echo("  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths, strict=True))))
    for m, why in result.failures.items():
        click.echo(f"{m}: no result ({why})")
    if ref is not None:
        sigma = "" if ref.pixel_sigma_px is None else f", σ_px {ref.pixel_sigma_px:.3f}"
        click.echo(
            f"refined: {ref.objective} objective from {ref.initial_method}, cost {ref.cost_initial:.6g} -> "
            f"{ref.cost:.6g} in {ref.iterations} iterations ({ref.reason}){sigma}; flange corrections "
            f"{ref.robot_correction_rms_deg:.4f}° / {ref.robot_correction_rms_mm:.4f} mm RMS"
        )
    click.echo(f"T_flange_cam ({chosen}):")
    for row in result.estimates[chosen].T_flange_cam:
        click.echo("  [" + ", ".join(f"{v: .9f}" for v in row) + "]")


def _as_dict(
    result: HandEyeCalibration, truth: SyntheticDataset | None, chosen: str, written: str | None, notes: list[str]
) -> dict[str, Any]:
    errors = _errors(result, truth)
    out: dict[str, Any] = {"chosen": chosen, "methods": {}, "failures": result.failures, "notes": notes}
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
