"""The checkerboard: its corner model, detection in an image, its pose by PnP, a texture.

Board frame: the origin is the first inner corner, x runs along a row of
`cols` inner corners, y along the `rows` direction, z = x × y points into the
board (away from a camera that sees its printed face), as in OpenCV's
calibration samples. The square diagonally outside the origin corner is
black. The orientation of a detection is fixed from the image itself: the
corner order is made right-handed in the image (the printed face is seen from
the front) and then turned by 180° if the square colours say so, which needs
`cols + rows` odd (one even and one odd count, as OpenCV recommends).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pickfsm.calibration.se3 import make_T, so3_exp

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class BoardDetectionError(ValueError):
    """The board was not found (or not trusted) in one image; the message names it."""


@dataclass(frozen=True)
class Checkerboard:
    """A checkerboard of `cols` x `rows` inner corners, squares `square_m` on a side."""

    cols: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"board {self.cols}x{self.rows}: needs at least 3x3 inner corners")
        if self.cols == self.rows or (self.cols + self.rows) % 2 == 0:
            raise ValueError(
                f"board {self.cols}x{self.rows}: its orientation would be ambiguous; "
                "use one even and one odd count of inner corners (e.g. 9x6)"
            )
        if not np.isfinite(self.square_m) or self.square_m <= 0:
            raise ValueError(f"board square size {self.square_m!r} m: must be > 0")

    @classmethod
    def parse(cls, text: str, square_m: float) -> Checkerboard:
        """From 'COLSxROWS' (inner corners), e.g. '9x6'."""
        match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
        if not match:
            raise ValueError(f"board {text!r}: expected COLSxROWS inner corners, e.g. 9x6")
        return cls(int(match.group(1)), int(match.group(2)), float(square_m))

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """(rows*cols, 3) inner corners in the board frame, row by row (OpenCV's order)."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1)
        return pts * self.square_m

    def outline(self) -> np.ndarray:
        """(4, 3) outer corners of the printed squares (one square beyond the inner corners)."""
        s = self.square_m
        x0, y0, x1, y1 = -s, -s, self.cols * s, self.rows * s
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    def extent_m(self) -> float:
        """Diagonal of the inner-corner grid: the board's characteristic size."""
        return float(np.hypot(self.cols - 1, self.rows - 1) * self.square_m)


# ----------------------------------------------------------------------- detection


def to_gray(image: np.ndarray) -> np.ndarray:
    """8-bit grey from an HxW or HxWx3 (RGB) image."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    elif image.ndim != 2:
        raise BoardDetectionError(f"image of shape {image.shape}: expected HxW or HxWx3")
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return image


def detect_corners(image: np.ndarray, board: Checkerboard, name: str = "image") -> np.ndarray:
    """(rows*cols, 2) inner corners in pixels, in the board's order (see the module doc).

    Tries the classic `findChessboardCorners` + `cornerSubPix` first (on
    rendered and real boards alike it was both the fastest and the most
    accurate here: ~0.03 px against ~0.05 px for the sector-based detector),
    then `findChessboardCornersSB`, which copes better with blur and glare.
    Raises BoardDetectionError naming `name` when neither finds the board.
    """
    gray = to_gray(image)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, board.pattern_size, flags=flags)
    if found and corners is not None and len(corners) == board.n_corners:
        grid = corners.reshape(board.rows, board.cols, 2)
        spacing = min(
            float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
            float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
        )
        win = int(np.clip(0.35 * spacing, 2, 15))  # the search window stays inside one square
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), criteria)
    else:
        found = False
        for sb_flags in (0, cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY):
            found, corners = cv2.findChessboardCornersSB(gray, board.pattern_size, flags=sb_flags)
            if found:
                break
    if not found or corners is None or len(corners) != board.n_corners:
        raise BoardDetectionError(
            f"{name}: checkerboard {board.cols}x{board.rows} not found "
            "(whole board in view, sharp, not over-exposed, and COLSxROWS counting inner corners?)"
        )
    return _orient(gray, corners.reshape(-1, 2).astype(np.float64), board, name)


def _orient(gray: np.ndarray, pts: np.ndarray, board: Checkerboard, name: str) -> np.ndarray:
    grid = pts.reshape(board.rows, board.cols, 2)
    # Printed face seen from the front: x (along a row) then y (down the rows) turn
    # clockwise in the image (v points down), i.e. a positive cross product.
    ex = grid[0, -1] - grid[0, 0]
    ey = grid[-1, 0] - grid[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:
        grid = grid[:, ::-1]  # mirror each row
    # Squares (i, j) between inner corners: colour parity (i + j) even is black
    # in the board's convention (square (0, 0) lies outside the origin corner).
    flat = grid.reshape(-1, 2)
    H, _ = cv2.findHomography(board.object_points()[:, :2] / board.square_m, flat)
    if H is None:
        raise BoardDetectionError(f"{name}: checkerboard corners are degenerate (no homography)")
    i, j = np.mgrid[1 : board.cols, 1 : board.rows]
    centres = np.stack([i.ravel() - 0.5, j.ravel() - 0.5], axis=1)
    uv = cv2.perspectiveTransform(centres.reshape(-1, 1, 2), H).reshape(-1, 2)
    h, w = gray.shape
    u = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
    blurred = cv2.blur(gray, (3, 3)).astype(np.float64)
    values = blurred[v, u]
    black = ((i.ravel() + j.ravel()) % 2) == 0
    if values[black].mean() > values[~black].mean():
        grid = grid[::-1, ::-1]  # the detector started from the opposite corner
    return grid.reshape(-1, 2).copy()


def board_pose(
    corners: np.ndarray, board: Checkerboard, K: np.ndarray, dist: np.ndarray | None = None, name: str = "image"
) -> np.ndarray:
    """T_cam_board from detected corners: IPPE (planar) then Levenberg–Marquardt refinement."""
    obj = board.object_points()
    img = np.asarray(corners, dtype=np.float64).reshape(-1, 1, 2)
    dist = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise BoardDetectionError(f"{name}: solvePnP failed")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    T = make_T(so3_exp(rvec.ravel()), tvec.ravel())
    if T[2, 3] <= 0:
        raise BoardDetectionError(f"{name}: board pose behind the camera (z = {T[2, 3]:.3f} m)")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    if rms > 5.0:
        raise BoardDetectionError(
            f"{name}: board pose reprojects badly (RMS {rms:.1f} px): wrong intrinsics or square size?"
        )
    return T


def undistort_corners(corners: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Pixel corners with the lens distortion removed (ideal pinhole pixels, same K)."""
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 1, 2)
    if dist is None or not np.any(dist):
        return pts.reshape(-1, 2).copy()
    return cv2.undistortPoints(pts, K, np.asarray(dist, dtype=np.float64), P=K).reshape(-1, 2)


def list_images(directory: Path) -> list[Path]:
    """Image files in a directory, sorted by name."""
    if not directory.is_dir():
        raise ValueError(f"{directory}: not a directory")
    files = sorted(p for p in directory.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise ValueError(f"{directory}: no images ({', '.join(IMAGE_SUFFIXES)})")
    return files


def read_gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise BoardDetectionError(f"{path}: cannot read the image")
    return image


# ----------------------------------------------------------------------- texture


def board_texture(
    board: Checkerboard, px_per_square: int = 40, margin_squares: float = 0.75
) -> tuple[np.ndarray, np.ndarray]:
    """A grey board texture and the 3x3 map from board-plane metres to texture pixels.

    The printed squares sit on white paper `margin_squares` wide, so the outer
    squares have the contrast the detectors need.
    """
    s = px_per_square
    m = int(round(margin_squares * s))
    nx, ny = board.cols + 1, board.rows + 1
    tex = np.full((ny * s + 2 * m, nx * s + 2 * m), 235, dtype=np.uint8)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                tex[m + j * s : m + (j + 1) * s, m + i * s : m + (i + 1) * s] = 20
    # Board metres -> texture pixel coordinates (pixel centres at integers, so
    # the left edge of square (0, 0), x = -square, is at m - 0.5).
    k = s / board.square_m
    c = m + s - 0.5
    M = np.array([[k, 0.0, c], [0.0, k, c], [0.0, 0.0, 1.0]])
    return tex, M
