"""Synthetic hand-eye data: a board on the table, an eye-in-hand camera of known X.

Each station puts the camera 0.30–0.50 m from the board centre, tilted up to
35° from the vertical, looking at a point near the centre, rolled about its
optical axis by up to ±90°; the flange pose follows from the true X,
T_base_flange = T_base_cam X⁻¹. Stations whose view would cut the printed
board (or come within `margin_px` of the image border) are drawn again.

Noise: pixel noise N(0, σ_px) on each corner coordinate; the recorded flange
pose is the true one perturbed by a rotation with N(0, σ_rot) components
(flange frame) and a translation with N(0, σ_trans) components (base frame).
Optionally each view is rendered (a warped board texture, 2x supersampled,
slightly blurred, with grey-level noise) so detection and PnP run end to end.
Everything comes from one seeded numpy Generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import cv2
import numpy as np
import numpy.typing as npt

from pickfsm.calibration.board import Checkerboard, board_pose, board_texture
from pickfsm.calibration.se3 import inv_T, look_at, make_T, random_rotation, so3_exp
from pickfsm.types import CameraIntrinsics

_DEFAULT_BOARD = Checkerboard(9, 6, 0.025)


def default_T_flange_cam() -> np.ndarray:
    """A plausible wrist camera: about 90° about the tool axis, slightly tilted, 7 cm off."""
    R = so3_exp(np.radians([0.0, 0.0, 92.0])) @ so3_exp(np.radians([3.0, -2.0, 0.0]))
    return make_T(R, [0.045, -0.012, 0.065])


def default_T_base_board(board: Checkerboard) -> np.ndarray:
    """Board face up on the table (z = 0), centred 0.5 m in front of the base, yawed 10°."""
    yaw = np.radians(10.0)
    # Board z points into the table (down); x along base x turned by the yaw.
    R = so3_exp([0.0, 0.0, yaw]) @ np.diag([1.0, -1.0, -1.0])
    centre_board = np.array([(board.cols - 1) / 2, (board.rows - 1) / 2, 0.0]) * board.square_m
    return make_T(R, np.array([0.5, 0.0, 0.0]) - R @ centre_board)


@dataclass(frozen=True)
class SyntheticSpec:
    n_poses: int = 20
    noise_px: float = 0.3
    noise_rot_deg: float = 0.01
    noise_trans_mm: float = 0.05
    seed: int = 0
    board: Checkerboard = _DEFAULT_BOARD
    intrinsics: CameraIntrinsics = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)
    T_flange_cam: np.ndarray | None = None  # None: default_T_flange_cam()
    T_base_board: np.ndarray | None = None  # None: default_T_base_board(board)
    distance_m: tuple[float, float] = (0.30, 0.50)
    max_tilt_deg: float = 35.0
    max_roll_deg: float = 90.0
    margin_px: float = 10.0
    render: bool = False
    image_noise: float = 2.0  # grey levels (std) added to rendered images

    def __post_init__(self) -> None:
        problems = []
        if self.n_poses < 3:
            problems.append(f"n_poses {self.n_poses}: need at least 3")
        for name in ("noise_px", "noise_rot_deg", "noise_trans_mm", "image_noise"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                problems.append(f"{name} {value!r}: must be a finite number >= 0")
        lo, hi = self.distance_m
        if not 0 < lo <= hi:
            problems.append(f"distance_m {self.distance_m}: need 0 < min <= max")
        if problems:
            raise ValueError("; ".join(problems))


@dataclass(frozen=True)
class SyntheticDataset:
    spec: SyntheticSpec
    K: np.ndarray
    T_flange_cam: np.ndarray  # the truth
    T_base_board: np.ndarray  # the truth
    T_base_flange_true: np.ndarray  # (N, 4, 4)
    T_base_flange: np.ndarray  # (N, 4, 4) as the robot reports it (noisy)
    T_cam_board_true: np.ndarray  # (N, 4, 4)
    image_points: np.ndarray  # (N, P, 2) noisy corners
    T_cam_board: np.ndarray  # (N, 4, 4) PnP on the noisy corners
    images: list[np.ndarray] | None = field(default=None, repr=False)  # HxWx3 uint8 RGB


def project(K: np.ndarray, T_cam_board: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = points @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    uv = p[:, :2] / p[:, 2:3]
    return uv @ K[:2, :2].T + K[:2, 2]


def _station(spec: SyntheticSpec, rng: np.random.Generator, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """A T_base_cam that sees the whole printed board."""
    board, intr = spec.board, spec.intrinsics
    centre = Y @ np.array([(board.cols - 1) / 2 * board.square_m, (board.rows - 1) / 2 * board.square_m, 0.0, 1.0])
    up_board = -Y[:3, 2]  # the board's printed face looks along -z_board
    outline = board.outline()
    K = intr.K
    for _ in range(2000):
        tilt = np.radians(spec.max_tilt_deg) * np.sqrt(rng.uniform())
        azimuth = rng.uniform(0, 2 * np.pi)
        # Direction from the board centre to the camera, within the tilt cone about the face normal.
        helper = np.array([1.0, 0.0, 0.0]) if abs(up_board[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(up_board, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(up_board, e1)
        direction = np.cos(tilt) * up_board + np.sin(tilt) * (np.cos(azimuth) * e1 + np.sin(azimuth) * e2)
        position = centre[:3] + rng.uniform(*spec.distance_m) * direction
        target = centre[:3] + rng.uniform(-0.03, 0.03, size=3) * np.array([1.0, 1.0, 0.0])
        roll = np.radians(rng.uniform(-spec.max_roll_deg, spec.max_roll_deg))
        ref = Y[:3, 0] * np.cos(roll) + Y[:3, 1] * np.sin(roll)
        try:
            R = look_at(position, target, ref)
        except ValueError:
            continue
        T_base_cam = make_T(R, position)
        C = inv_T(T_base_cam) @ Y
        p = outline @ C[:3, :3].T + C[:3, 3]
        if np.any(p[:, 2] <= 0.05):
            continue
        uv = project(K, C, outline)
        m = spec.margin_px
        if np.all(
            (uv[:, 0] >= m) & (uv[:, 0] <= intr.width - 1 - m) & (uv[:, 1] >= m) & (uv[:, 1] <= intr.height - 1 - m)
        ):
            return T_base_cam
    raise ValueError("synthetic: no station sees the whole board; widen the distance range or the image")


def render_view(
    board: Checkerboard,
    K: np.ndarray,
    T_cam_board: np.ndarray,
    size: tuple[int, int],
    rng: np.random.Generator | None = None,
    noise: float = 2.0,
    background: int = 110,
) -> np.ndarray:
    """An HxWx3 uint8 RGB image of the board seen from T_cam_board (no distortion)."""
    width, height = size
    tex, M = board_texture(board, px_per_square=64)
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    H_plane = K @ np.column_stack([R[:, 0], R[:, 1], t])  # board (x, y, 1) metres -> pixels
    ss = 2  # supersampling: pixel u of the output is at 2u + 0.5 in the big image
    S = np.array([[ss, 0.0, (ss - 1) / 2], [0.0, ss, (ss - 1) / 2], [0.0, 0.0, 1.0]])
    H = S @ H_plane @ np.linalg.inv(M)
    big = cv2.warpPerspective(
        tex,
        H,
        (width * ss, height * ss),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=background,
    )
    img = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA).astype(np.float64)
    # GaussianBlur keeps its input's depth: float64 in, float64 out (OpenCV's stubs say any number type).
    img = cast(npt.NDArray[np.float64], cv2.GaussianBlur(img, (0, 0), 0.6))
    if rng is not None and noise > 0:
        img += rng.normal(0.0, noise, size=img.shape)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return np.repeat(gray[:, :, None], 3, axis=2)


def make_synthetic(spec: SyntheticSpec = SyntheticSpec()) -> SyntheticDataset:
    rng = np.random.default_rng(spec.seed)
    board = spec.board
    K = spec.intrinsics.K
    X = default_T_flange_cam() if spec.T_flange_cam is None else np.asarray(spec.T_flange_cam, dtype=np.float64)
    Y = default_T_base_board(board) if spec.T_base_board is None else np.asarray(spec.T_base_board, dtype=np.float64)
    obj = board.object_points()
    X_inv = inv_T(X)
    flange_true, flange_meas, cam_board_true, pixels, cam_board = [], [], [], [], []
    for _ in range(spec.n_poses):
        T_base_cam = _station(spec, rng, X, Y)
        T_bf = T_base_cam @ X_inv
        C = inv_T(T_base_cam) @ Y
        uv = project(K, C, obj) + rng.normal(0.0, spec.noise_px, size=(len(obj), 2))
        noisy = make_T(
            T_bf[:3, :3] @ random_rotation(rng, np.radians(spec.noise_rot_deg)),
            T_bf[:3, 3] + rng.normal(0.0, spec.noise_trans_mm / 1000.0, size=3),
        )
        flange_true.append(T_bf)
        flange_meas.append(noisy)
        cam_board_true.append(C)
        pixels.append(uv)
        cam_board.append(board_pose(uv, board, K))
    images = None
    if spec.render:
        size = (spec.intrinsics.width, spec.intrinsics.height)
        images = [render_view(board, K, C, size, rng, spec.image_noise) for C in cam_board_true]
    return SyntheticDataset(
        spec=spec,
        K=K,
        T_flange_cam=X,
        T_base_board=Y,
        T_base_flange_true=np.stack(flange_true),
        T_base_flange=np.stack(flange_meas),
        T_cam_board_true=np.stack(cam_board_true),
        image_points=np.stack(pixels),
        T_cam_board=np.stack(cam_board),
        images=images,
    )
