"""Hand-eye calibration (src/pickfsm/calibration): solvers, refinement, board, files, CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import click
import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from pickfsm.calibration.board import BoardDetectionError, Checkerboard, board_pose, detect_corners
from pickfsm.calibration.cellfile import read_T_flange_cam, write_T_flange_cam
from pickfsm.calibration.cli import calibrate
from pickfsm.calibration.handeye import (
    CLOSED_FORM,
    METHODS,
    REFINED,
    BoardObservations,
    HandEyeError,
    NoiseModel,
    calibrate_handeye,
    check_inputs,
    observe_images,
)
from pickfsm.calibration.posefile import PoseFileError, read_flange_poses, write_flange_poses
from pickfsm.calibration.se3 import (
    R_to_quat_xyzw,
    inv_T,
    look_at,
    make_T,
    pose_error,
    quat_xyzw_to_R,
    so3_exp,
    so3_log,
)
from pickfsm.calibration.synthetic import (
    SyntheticSpec,
    default_T_base_board,
    default_T_flange_cam,
    make_synthetic,
    project,
    render_view,
)

ROOT = Path(__file__).resolve().parents[1]
FAKE_CELL = ROOT / "configs" / "fake_cell.yaml"
BOARD = Checkerboard(9, 6, 0.025)


def observations(ds):  # type: ignore[no-untyped-def]
    return BoardObservations(ds.spec.board.object_points(), ds.image_points, ds.K)


# ----------------------------------------------------------------------- solvers


def test_every_method_recovers_X_exactly_without_noise() -> None:
    ds = make_synthetic(SyntheticSpec(n_poses=12, noise_px=0.0, noise_rot_deg=0.0, noise_trans_mm=0.0, seed=7))
    cal = calibrate_handeye(ds.T_base_flange, ds.T_cam_board, observations=observations(ds))
    assert set(cal.estimates) == set(METHODS) and not cal.failures
    for method, est in cal.estimates.items():
        assert np.max(np.abs(est.T_flange_cam - ds.T_flange_cam)) <= 1e-6, method
        rot_deg, trans_mm = pose_error(est.T_flange_cam, ds.T_flange_cam)
        assert rot_deg <= 1e-6 and trans_mm <= 1e-3, method
        assert np.max(np.abs(est.T_base_board - ds.T_base_board)) <= 1e-6, method
    # The poses-only objective (no corners) is exact too.
    poses_only = calibrate_handeye(ds.T_base_flange, ds.T_cam_board, methods=[REFINED], board=BOARD)
    assert poses_only.refinement is not None and poses_only.refinement.objective == "poses"
    assert np.max(np.abs(poses_only.best.T_flange_cam - ds.T_flange_cam)) <= 1e-6


def test_refinement_beats_the_best_opencv_method_with_noise() -> None:
    errors: dict[str, list[tuple[float, float]]] = {m: [] for m in METHODS}
    for seed in range(5):
        ds = make_synthetic(SyntheticSpec(n_poses=20, noise_px=0.3, noise_rot_deg=0.01, noise_trans_mm=0.05, seed=seed))
        cal = calibrate_handeye(
            ds.T_base_flange, ds.T_cam_board, observations=observations(ds), noise=NoiseModel(None, 0.01, 0.05)
        )
        assert cal.refinement is not None and cal.refinement.converged
        # Never worse than its start on what it minimises (the start is the best closed form).
        assert cal.estimates[REFINED].objective <= min(cal.estimates[m].objective for m in CLOSED_FORM)
        assert cal.refinement.cost <= cal.refinement.cost_initial
        for m, est in cal.estimates.items():
            errors[m].append(pose_error(est.T_flange_cam, ds.T_flange_cam))
    mean = {m: np.mean(v, axis=0) for m, v in errors.items()}
    best_rot = min(mean[m][0] for m in CLOSED_FORM)
    best_trans = min(mean[m][1] for m in CLOSED_FORM)
    assert mean[REFINED][0] <= best_rot
    assert mean[REFINED][1] <= best_trans
    assert mean[REFINED][1] < 0.217  # seed 001 §4.3, at a realistic σ_px = 0.3


def test_refinement_shrugs_off_outlier_corners() -> None:
    ds = make_synthetic(SyntheticSpec(n_poses=15, noise_px=0.2, noise_rot_deg=0.0, noise_trans_mm=0.0, seed=3))
    pixels = ds.image_points.copy()
    rng = np.random.default_rng(0)
    bad = rng.choice(pixels.shape[0] * pixels.shape[1], size=40, replace=False)
    flat = pixels.reshape(-1, 2)
    flat[bad] += rng.uniform(-25, 25, size=(40, 2))  # 5 % of the corners are wild
    obs = BoardObservations(BOARD.object_points(), pixels, ds.K)
    cal = calibrate_handeye(ds.T_base_flange, ds.T_cam_board, observations=obs, noise=NoiseModel(0.2, 0.0, 0.0))
    assert cal.refinement is not None
    assert cal.estimates[REFINED].objective <= min(cal.estimates[m].objective for m in CLOSED_FORM)
    rot_deg, trans_mm = pose_error(cal.best.T_flange_cam, ds.T_flange_cam)
    assert rot_deg < 0.1 and trans_mm < 0.5


def test_poses_objective_never_worse_than_its_start() -> None:
    ds = make_synthetic(SyntheticSpec(n_poses=15, noise_px=0.5, seed=11))
    cal = calibrate_handeye(ds.T_base_flange, ds.T_cam_board, board=BOARD)
    assert cal.refinement is not None and cal.refinement.objective == "poses"
    assert cal.estimates[REFINED].objective <= min(cal.estimates[m].objective for m in CLOSED_FORM)
    assert pose_error(cal.best.T_flange_cam, ds.T_flange_cam)[1] < 2.0


def test_a_single_method_runs_alone() -> None:
    ds = make_synthetic(SyntheticSpec(n_poses=10, seed=1))
    cal = calibrate_handeye(ds.T_base_flange, ds.T_cam_board, methods=["park"])
    assert list(cal.estimates) == ["park"] and cal.refinement is None
    assert cal.best.method == "park"


# ----------------------------------------------------------------------- degenerate input


def _poses(n: int = 8, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    ds = make_synthetic(SyntheticSpec(n_poses=n, noise_px=0.0, noise_rot_deg=0.0, noise_trans_mm=0.0, seed=seed))
    return ds.T_base_flange, ds.T_cam_board


def _consistent(T_base_flange: np.ndarray) -> np.ndarray:
    """Board poses that agree with these flange poses (X and the board as in the generator)."""
    X, Y = default_T_flange_cam(), default_T_base_board(BOARD)
    return np.stack([inv_T(T @ X) @ Y for T in T_base_flange])


def test_degenerate_pure_translation() -> None:
    A, _ = _poses()
    A = A.copy()
    A[:, :3, :3] = A[0, :3, :3]
    with pytest.raises(HandEyeError, match="degenerate motion: the flange barely rotates"):
        check_inputs(A, _consistent(A))


def test_degenerate_single_rotation_axis() -> None:
    A0, _ = _poses()
    axis = np.array([0.0, 0.0, 1.0])
    A = np.stack([A0[0] @ make_T(so3_exp(axis * np.radians(15 * k)), [0.01 * k, 0.0, 0.0]) for k in range(6)])
    with pytest.raises(HandEyeError, match="every flange rotation is about one axis"):
        check_inputs(A, _consistent(A))


def _with(poses: np.ndarray, index: tuple, value: float, scale: bool = False) -> np.ndarray:
    out = poses.copy()
    out[index] = out[index] * value if scale else value
    return out


BAD_INPUTS = {
    "too few": (lambda A, B: (A[:2], B[:2]), "need at least 3"),
    "counts": (lambda A, B: (A, B[:-1]), "8 flange poses but 7 board poses"),
    "nan": (lambda A, B: (_with(A, (3, 0, 3), np.nan), B), r"T_base_flange\[3\]: contains NaN"),
    "not a rotation": (
        lambda A, B: (A, _with(B, (2, slice(0, 3), slice(0, 3)), 1.1, scale=True)),
        r"T_cam_board\[2\]: the 3x3 block is not a rotation",
    ),
    "last row": (lambda A, B: (_with(A, (1, 3, 0), 0.5), B), r"T_base_flange\[1\]: last row must be"),
    "shape": (lambda A, B: (A[:, :3, :], B), "expected N 4x4 poses"),
    "order": (lambda A, B: (A, B[::-1]), "flange and board motions disagree"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_inputs_give_clear_errors(case: str) -> None:
    mutate, message = BAD_INPUTS[case]
    A, B = _poses()
    with pytest.raises(HandEyeError, match=message):
        calibrate_handeye(*mutate(A, B))


def test_unknown_method_and_missing_corners() -> None:
    A, B = _poses()
    with pytest.raises(HandEyeError, match="unknown method"):
        calibrate_handeye(A, B, methods=["magic"])
    with pytest.raises(HandEyeError, match="needs the board corners"):
        calibrate_handeye(A, B, objective="reprojection")
    with pytest.raises(HandEyeError, match="image_points must be"):
        obs = BoardObservations(BOARD.object_points(), np.zeros((3, BOARD.n_corners, 2)), np.eye(3))
        calibrate_handeye(A, B, observations=obs)


# ----------------------------------------------------------------------- board


def _view(roll_deg: float, tilt_deg: float = 20.0) -> np.ndarray:
    """T_cam_board of a camera 0.4 m from the board centre, tilted and rolled."""
    centre = np.array([4 * BOARD.square_m, 2.5 * BOARD.square_m, 0.0])
    t = np.radians(tilt_deg)
    position = centre + 0.4 * np.array([np.sin(t), 0.0, -np.cos(t)])  # the printed face looks along -z
    r = np.radians(roll_deg)
    R = look_at(position, centre, np.array([np.cos(r), np.sin(r), 0.0]))
    return inv_T(make_T(R, position))


@pytest.mark.parametrize("roll_deg", [0.0, 100.0, 180.0, -70.0])
def test_detection_and_pnp_recover_the_board_pose(roll_deg: float) -> None:
    K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
    T = _view(roll_deg)
    image = render_view(BOARD, K, T, (640, 480), np.random.default_rng(1), noise=2.0)
    corners = detect_corners(image, BOARD, "view")
    truth = project(K, T, BOARD.object_points())
    assert np.sqrt(np.mean(np.sum((corners - truth) ** 2, axis=1))) < 0.1  # px, in the board's own order
    rot_deg, trans_mm = pose_error(board_pose(corners, BOARD, K), T)
    assert rot_deg < 0.05 and trans_mm < 0.2


def test_a_failing_image_is_named() -> None:
    K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
    blank = np.full((480, 640, 3), 128, np.uint8)
    with pytest.raises(BoardDetectionError, match="shot_07.png: checkerboard 9x6 not found"):
        detect_corners(blank, BOARD, "shot_07.png")
    good = render_view(BOARD, K, _view(0.0), (640, 480))
    with pytest.raises(HandEyeError, match="image 1: checkerboard 9x6 not found"):
        observe_images([good, blank, good], BOARD, K)
    seen = observe_images([good, blank, good], BOARD, K, skip_failed=True)
    assert seen.kept == (0, 2) and len(seen.skipped) == 1


def test_ambiguous_or_bad_boards_are_refused() -> None:
    with pytest.raises(ValueError, match="ambiguous"):
        Checkerboard(7, 7, 0.02)
    with pytest.raises(ValueError, match="ambiguous"):
        Checkerboard.parse("9x7", 0.02)
    with pytest.raises(ValueError, match="expected COLSxROWS"):
        Checkerboard.parse("nine by six", 0.02)
    with pytest.raises(ValueError, match="must be > 0"):
        Checkerboard(9, 6, 0.0)


def test_image_path_end_to_end() -> None:
    ds = make_synthetic(SyntheticSpec(n_poses=10, noise_rot_deg=0.01, noise_trans_mm=0.05, seed=5, render=True))
    assert ds.images is not None
    seen = observe_images(ds.images, BOARD, ds.K)
    cal = calibrate_handeye(ds.T_base_flange, seen.T_cam_board, observations=seen.observations)
    rot_deg, trans_mm = pose_error(cal.best.T_flange_cam, ds.T_flange_cam)
    assert rot_deg < 0.05 and trans_mm < 0.217


# ----------------------------------------------------------------------- geometry and files


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_so3_and_quaternion_round_trips(w: list[float]) -> None:
    R = so3_exp(np.array(w))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.allclose(so3_exp(so3_log(R)), R, atol=1e-9)
    assert np.allclose(quat_xyzw_to_R(R_to_quat_xyzw(R)), R, atol=1e-9)


def test_pose_files_in_every_format(tmp_path: Path) -> None:
    poses, _ = _poses(5)
    quats = [R_to_quat_xyzw(T[:3, :3]) for T in poses]
    write_flange_poses(tmp_path / "m.yaml", poses)
    (tmp_path / "q.yaml").write_text(
        yaml.safe_dump(
            {
                "unit": "mm",
                "poses": [
                    {"xyz": (T[:3, 3] * 1000).tolist(), "quat_xyzw": q.tolist()}
                    for T, q in zip(poses, quats, strict=True)
                ],
            }
        )
    )
    (tmp_path / "w.json").write_text(
        json.dumps(
            [{"xyz": T[:3, 3].tolist(), "quat_wxyz": np.roll(q, 1).tolist()} for T, q in zip(poses, quats, strict=True)]
        )
    )
    header = "stamp,x,y,z,qx,qy,qz,qw\n" + "".join(
        f"{k},{','.join(repr(float(v)) for v in (*T[:3, 3], *q))}\n"
        for k, (T, q) in enumerate(zip(poses, quats, strict=True))
    )
    (tmp_path / "h.csv").write_text(header)
    (tmp_path / "n.csv").write_text("".join(",".join(repr(float(v)) for v in T.ravel()) + "\n" for T in poses))
    for name in ("m.yaml", "q.yaml", "w.json", "h.csv", "n.csv"):
        assert np.allclose(read_flange_poses(tmp_path / name), poses, atol=1e-9), name
    assert np.allclose(read_flange_poses(tmp_path / "m.yaml", unit="mm")[:, :3, 3], poses[:, :3, 3] / 1000)


@pytest.mark.parametrize(
    ("text", "suffix", "message"),
    [
        ("- {xyz: [0, 0, 0], quat_xyzw: [0, 0, 0, 2]}\n", ".yaml", "pose 0: quaternion norm 2"),
        ("- {xyz: [0, 0], quat_xyzw: [0, 0, 0, 1]}\n", ".yaml", r"pose 0: xyz must have shape \(3,\)"),
        ("- {xyz: [0, 0, 0], quat: [0, 0, 0, 1]}\n", ".yaml", "expected keys xyz and one of"),
        ("poses: 3\n", ".yaml", "expected a list of poses"),
        ("a,b,c\n1,2,3\n", ".csv", "must name columns"),
        ("1,2,3\n", ".csv", "rows of 3 numbers"),
        ("{", ".json", "not valid JSON"),
    ],
)
def test_bad_pose_files(tmp_path: Path, text: str, suffix: str, message: str) -> None:
    path = tmp_path / f"poses{suffix}"
    path.write_text(text)
    with pytest.raises(PoseFileError, match=message):
        read_flange_poses(path)


def test_cell_write_keeps_comments_and_other_keys(tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    before = yaml.safe_load(cell.read_text())
    T = default_T_flange_cam()
    assert write_T_flange_cam(cell, T) is True
    after = yaml.safe_load(cell.read_text())
    assert np.allclose(read_T_flange_cam(cell), T, atol=1e-11)
    after["camera"].pop("T_flange_cam")
    before["camera"].pop("T_flange_cam")
    assert after == before
    assert "# A fake cell" in cell.read_text()
    flow = tmp_path / "flow.yaml"
    flow.write_text("name: x  # comment\ncamera: {fx: 600.0}\n")
    assert write_T_flange_cam(flow, T) is False  # layout it does not edit: safe_dump, values kept
    assert yaml.safe_load(flow.read_text())["camera"]["fx"] == 600.0
    assert np.allclose(read_T_flange_cam(flow), T, atol=1e-11)


# ----------------------------------------------------------------------- CLI


def test_cli_synthetic_writes_the_cell(tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    result = CliRunner().invoke(
        calibrate,
        [
            "handeye",
            "--synthetic",
            "--poses-count",
            "20",
            "--noise-px",
            "0.3",
            "--seed",
            "2",
            "--cell",
            str(cell),
            "--write",
        ],
    )
    assert result.exit_code == 0, result.output
    for method in METHODS:
        assert method in result.output
    assert "trans err mm" in result.output and f"wrote camera.T_flange_cam (refined) to {cell}" in result.output
    rot_deg, trans_mm = pose_error(read_T_flange_cam(cell), default_T_flange_cam())
    assert rot_deg < 0.1 and trans_mm < 0.5
    assert "# A fake cell" in cell.read_text()


def test_cli_images_round_trip(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "session"
    result = runner.invoke(
        calibrate,
        [
            "handeye",
            "--synthetic",
            "--render",
            "--poses-count",
            "8",
            "--seed",
            "4",
            "--export",
            str(out),
            "--method",
            "tsai",
        ],
    )
    assert result.exit_code == 0, result.output
    assert len(list((out / "images").glob("*.png"))) == 8
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    result = runner.invoke(
        calibrate,
        [
            "handeye",
            "--poses",
            str(out / "poses.yaml"),
            "--images",
            str(out / "images"),
            "--board",
            "9x6",
            "--square-m",
            "0.025",
            "--cell",
            str(cell),
            "--write",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["chosen"] == REFINED and set(report["methods"]) == set(METHODS)
    truth = np.array(yaml.safe_load((out / "truth.yaml").read_text())["T_flange_cam"])
    rot_deg, trans_mm = pose_error(read_T_flange_cam(cell), truth)
    assert rot_deg < 0.05 and trans_mm < 0.3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--synthetic", "--write"], "--write needs --cell"),
        (["--synthetic", "--poses-count", "2"], "need at least 3"),
        (["--synthetic", "--board", "8x6"], "ambiguous"),
        (["--poses", "nope.yaml", "--images", "."], "the camera intrinsics are needed"),
        (["--images", "."], "give --poses FILE and --images DIR"),
        (["--synthetic", "--dist", "0.1,x"], "--dist"),
        (["--synthetic", "--robot-sigma-mm", "-1"], "robot_trans_mm"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args: list[str], message: str) -> None:
    result = CliRunner().invoke(calibrate, ["handeye", *args])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output and not (result.exception and not isinstance(result.exception, SystemExit))
    assert len([ln for ln in result.output.splitlines() if ln.startswith("error:")]) == 1


def test_cli_mismatched_images_and_poses(tmp_path: Path) -> None:
    poses, _ = _poses(4)
    write_flange_poses(tmp_path / "poses.yaml", poses)
    images = tmp_path / "images"
    images.mkdir()
    for k in range(3):
        cv2.imwrite(str(images / f"{k}.png"), np.full((48, 64), 128, np.uint8))
    result = CliRunner().invoke(
        calibrate,
        ["handeye", "--poses", str(tmp_path / "poses.yaml"), "--images", str(images), "--intrinsics", str(FAKE_CELL)],
    )
    assert result.exit_code == 2
    assert "4 poses" in result.output and "3 images" in result.output
    (images / "3.png").write_bytes(cv2.imencode(".png", np.full((48, 64), 128, np.uint8))[1].tobytes())
    result = CliRunner().invoke(
        calibrate,
        ["handeye", "--poses", str(tmp_path / "poses.yaml"), "--images", str(images), "--intrinsics", str(FAKE_CELL)],
    )
    assert result.exit_code == 2
    assert len([ln for ln in result.output.splitlines() if "checkerboard 9x6 not found" in ln]) == 4


def test_the_group_mounts_and_loads_opencv_only_when_run() -> None:
    import subprocess
    import sys

    main = click.Group("pickfsm")
    main.add_command(calibrate)
    result = CliRunner().invoke(main, ["calibrate", "handeye", "--help"])
    assert result.exit_code == 0 and "--synthetic" in result.output and "--poses-count" in result.output
    code = "import sys, pickfsm.calibration.cli; print('cv2' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_levenberg_marquardt_reports_the_steps_it_took():
    from pickfsm.calibration.lsq import GroupLoss, Segment, levenberg_marquardt

    # A curve fit y = a·exp(b·x) from far off: several damped steps, each counted.
    x = np.linspace(0.0, 1.0, 20)
    y = 2.0 * np.exp(-1.5 * x)
    result = levenberg_marquardt(
        lambda s: s[0] * np.exp(s[1] * x) - y,
        lambda s, d: s + d,
        np.array([0.5, 0.5]),
        2,
        GroupLoss([Segment(20, 1)]),
    )
    assert result.converged
    np.testing.assert_allclose(result.state, [2.0, -1.5], atol=1e-6)
    assert 2 <= result.iterations <= 100
