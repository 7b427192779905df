"""The hand-eye calibration as a workflow: stations in, every method's X = T_flange_cam out.

    from pickfsm.calibration.workflow import HandEyeRequest, run_handeye

    run = run_handeye(HandEyeRequest(Checkerboard(9, 6, 0.025), poses_path="poses.yaml",
                                     images_dir="shots", cell_path="cell.yaml"))
    run.estimate.T_flange_cam

The stations come from files (flange poses and one board image per pose) or
from the synthetic generator; the workflow reads or makes them, detects the
board, runs the calibration and returns the result. It prints nothing and
writes nothing but a requested export of synthetic stations: `pickfsm
calibrate handeye` (cli.py) prints the result and writes it into the cell.
Every problem is raised as a HandEyeError, one line per problem, in the
wording the command shows.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pickfsm.calibration.board import BoardDetectionError, Checkerboard, list_images
from pickfsm.calibration.cellfile import CellFileError, read_intrinsics
from pickfsm.calibration.handeye import (
    METHODS,
    REFINED,
    BoardObservations,
    HandEyeCalibration,
    HandEyeError,
    HandEyeEstimate,
    NoiseModel,
    calibrate_handeye,
    observe_images,
)
from pickfsm.calibration.posefile import PoseFileError, read_flange_poses
from pickfsm.calibration.synthetic import SyntheticDataset, SyntheticSpec, make_synthetic
from pickfsm.types import CameraIntrinsics

DEFAULT_INTRINSICS = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)  # synthetic, without a cell
ROBOT_SIGMA_DEG, ROBOT_SIGMA_MM = 0.01, 0.05  # recorded stations: the flange noise assumed by default


@dataclass(frozen=True)
class SyntheticOptions:
    """The stations to generate with `synthetic=True` (render and export_dir apply only then)."""

    poses_count: int = 20
    noise_px: float = 0.3
    noise_rot_deg: float = 0.01
    noise_trans_mm: float = 0.05
    seed: int = 0
    render: bool = False  # render images and detect the board in them
    export_dir: str | None = None  # write poses.yaml, images/ and truth.yaml there


@dataclass(frozen=True)
class HandEyeRequest:
    """What to calibrate from, and how (the options of `pickfsm calibrate handeye`)."""

    board: Checkerboard
    dist: np.ndarray | None = None  # lens distortion of the recorded images
    intrinsics_path: str | None = None  # a cell config whose camera: to use (default: cell_path)
    cell_path: str | None = None  # the cell config (intrinsics; the command's --write target)
    poses_path: str | None = None
    pose_unit: str | None = None
    images_dir: str | None = None
    skip_bad_images: bool = False
    synthetic: bool = False
    generate: SyntheticOptions = SyntheticOptions()
    method: str = "all"  # one of METHODS, or all of them
    pixel_sigma: float | None = None
    robot_sigma_deg: float | None = None  # default: the synthetic noise, else ROBOT_SIGMA_DEG
    robot_sigma_mm: float | None = None


@dataclass(frozen=True)
class HandEyeRun:
    """The calibration, and what the report needs to describe it."""

    calibration: HandEyeCalibration
    chosen: str  # the method whose estimate is the result: refined with method "all"
    stations: int  # the stations used (skipped images left out)
    truth: SyntheticDataset | None  # the synthetic stations, for their errors against the truth
    notes: tuple[str, ...] = ()

    @property
    def estimate(self) -> HandEyeEstimate:
        return self.calibration.estimates[self.chosen]


@dataclass
class _Stations:
    """Flange poses with what was seen from them: board poses, or images to find the board in."""

    T_base_flange: np.ndarray
    K: np.ndarray
    robot_sigma_deg: float
    robot_sigma_mm: float
    images: list[Any] | None = None  # arrays or paths
    T_cam_board: np.ndarray | None = None
    observations: BoardObservations | None = None
    truth: SyntheticDataset | None = None
    notes: list[str] = field(default_factory=list)


def run_handeye(request: HandEyeRequest) -> HandEyeRun:
    """Read or generate the stations, find the board in their images, and calibrate."""
    intrinsics = _camera(request)
    stations = _synthetic(request, intrinsics) if request.synthetic else _recorded(request, intrinsics)
    try:
        if stations.images is not None:
            _observe(stations, request)
        calibration = _calibrate(stations, request)
    except BoardDetectionError as exc:
        raise HandEyeError(problem_lines(exc)) from None
    chosen = REFINED if request.method == "all" else request.method
    return HandEyeRun(calibration, chosen, len(stations.T_base_flange), stations.truth, tuple(stations.notes))


def problem_lines(exc: Exception) -> list[str]:
    """An error's problems, one line each (its message when it lists none)."""
    lines = getattr(exc, "problems", None)
    return list(lines) if lines else [str(exc) or type(exc).__name__]


def _camera(request: HandEyeRequest) -> CameraIntrinsics | None:
    """The intrinsics, from intrinsics_path or else the cell; a cell given must exist."""
    source = request.intrinsics_path or request.cell_path
    try:
        intrinsics = read_intrinsics(source) if source else None
    except CellFileError as exc:
        raise HandEyeError(exc.problems) from None
    if request.cell_path and not Path(request.cell_path).is_file():
        raise HandEyeError(f"{request.cell_path}: no such file")
    return intrinsics


def _synthetic(request: HandEyeRequest, intrinsics: CameraIntrinsics | None) -> _Stations:
    if request.poses_path or request.images_dir:
        raise HandEyeError("--synthetic generates the stations: leave out --poses and --images")
    gen = request.generate
    try:
        spec = SyntheticSpec(
            n_poses=gen.poses_count,
            noise_px=gen.noise_px,
            noise_rot_deg=gen.noise_rot_deg,
            noise_trans_mm=gen.noise_trans_mm,
            seed=gen.seed,
            board=request.board,
            intrinsics=intrinsics or DEFAULT_INTRINSICS,
            render=gen.render,
        )
        truth = make_synthetic(spec)
    except (ValueError, BoardDetectionError) as exc:
        raise HandEyeError(f"synthetic: {exc}") from None
    deg, mm = request.robot_sigma_deg, request.robot_sigma_mm
    stations = _Stations(
        truth.T_base_flange,
        truth.K,
        gen.noise_rot_deg if deg is None else deg,
        gen.noise_trans_mm if mm is None else mm,
        truth=truth,
    )
    if gen.export_dir:
        export_stations(Path(gen.export_dir), truth)
        stations.notes.append(f"exported the stations to {gen.export_dir}")
    if gen.render:
        stations.images = list(truth.images or [])
    else:  # the generator's corners and PnP poses, as detection would give them
        stations.T_cam_board = truth.T_cam_board
        stations.observations = BoardObservations(request.board.object_points(), truth.image_points, truth.K)
    return stations


def _recorded(request: HandEyeRequest, intrinsics: CameraIntrinsics | None) -> _Stations:
    if request.generate.render or request.generate.export_dir:
        raise HandEyeError("--render and --export only apply with --synthetic")
    poses_path, images_dir = request.poses_path, request.images_dir
    if not poses_path or not images_dir:
        raise HandEyeError("give --poses FILE and --images DIR (or --synthetic)")
    if intrinsics is None:
        raise HandEyeError("the camera intrinsics are needed: --intrinsics CELL.yaml or --cell CELL.yaml")
    try:
        T_base_flange = read_flange_poses(poses_path, request.pose_unit)
        files = list_images(Path(images_dir))
    except (PoseFileError, ValueError) as exc:
        raise HandEyeError(str(exc)) from None
    if len(files) != len(T_base_flange):
        raise HandEyeError(
            f"{len(T_base_flange)} poses in {poses_path} but {len(files)} images in {images_dir}: "
            "one image per pose, in sorted file-name order"
        )
    deg, mm = request.robot_sigma_deg, request.robot_sigma_mm
    return _Stations(
        T_base_flange,
        intrinsics.K,
        ROBOT_SIGMA_DEG if deg is None else deg,
        ROBOT_SIGMA_MM if mm is None else mm,
        images=[str(f) for f in files],
    )


def _observe(stations: _Stations, request: HandEyeRequest) -> None:
    """The board's pose and corners in every image; the stations whose image fails are
    left out with skip_bad_images (one note each), else they are the error."""
    assert stations.images is not None
    seen = observe_images(stations.images, request.board, stations.K, request.dist, skip_failed=request.skip_bad_images)
    stations.T_base_flange = stations.T_base_flange[list(seen.kept)]
    stations.T_cam_board = seen.T_cam_board
    stations.observations = seen.observations
    stations.notes += [f"skipped: {line}" for line in seen.skipped]
    if stations.truth is not None:
        stations.truth = _subset(stations.truth, seen.kept)


def _calibrate(stations: _Stations, request: HandEyeRequest) -> HandEyeCalibration:
    methods = list(METHODS) if request.method == "all" else [request.method]
    noise = NoiseModel(request.pixel_sigma, stations.robot_sigma_deg, stations.robot_sigma_mm)
    assert stations.T_cam_board is not None  # from the synthetic stations or the detected boards
    return calibrate_handeye(
        stations.T_base_flange,
        stations.T_cam_board,
        observations=stations.observations,
        methods=methods,
        noise=noise,
        board=request.board,
    )


def _subset(ds: SyntheticDataset, kept: tuple[int, ...]) -> SyntheticDataset:
    idx = list(kept)
    return replace(
        ds,
        T_base_flange=ds.T_base_flange[idx],
        T_base_flange_true=ds.T_base_flange_true[idx],
        T_cam_board_true=ds.T_cam_board_true[idx],
        T_cam_board=ds.T_cam_board[idx],
        image_points=ds.image_points[idx],
    )


def export_stations(directory: Path, ds: SyntheticDataset) -> None:
    """poses.yaml, images/ (when rendered) and truth.yaml: a session `--poses --images` can read back."""
    import cv2

    from pickfsm.calibration.posefile import write_flange_poses

    try:
        directory.mkdir(parents=True, exist_ok=True)
        write_flange_poses(directory / "poses.yaml", ds.T_base_flange)
        if ds.images is not None:
            (directory / "images").mkdir(exist_ok=True)
            for j, img in enumerate(ds.images):
                cv2.imwrite(str(directory / "images" / f"{j:03d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        (directory / "truth.yaml").write_text(
            yaml.safe_dump(_truth(ds), sort_keys=False, default_flow_style=None), encoding="utf-8"
        )
    except OSError as exc:
        raise HandEyeError(f"--export {directory}: {exc}") from None


def _truth(ds: SyntheticDataset) -> dict[str, Any]:
    return {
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


__all__ = ["HandEyeRequest", "HandEyeRun", "SyntheticOptions", "export_stations", "problem_lines", "run_handeye"]
