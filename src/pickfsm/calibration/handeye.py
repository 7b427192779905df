"""Eye-in-hand calibration: solve A_ij X = X B_ij for X = T_flange_cam (seed 001 §3.2.1).

Inputs are the flange poses T_base_flange_j from the robot's kinematics and
the board poses T_cam_board_j from PnP. For poses i, j the paper's motions are
A_ij = T_base_flange_j⁻¹ T_base_flange_i and B_ij = T_cam_board_j T_cam_board_i⁻¹,
and A_ij X = X B_ij because the board is fixed in the base frame:
T_base_board = T_base_flange_j X T_cam_board_j for every j.

Closed-form solvers: OpenCV's `calibrateHandEye` (Tsai, Park, Horaud, Andreff,
Daniilidis), behind `solve_closed_form`.

Our refinement (method "refined", in `calibrate_handeye`) is a joint
nonlinear least-squares estimate of X and of the board pose in the base frame
Y = T_base_board. When the board corners are known (`BoardObservations`: the
normal case, from images or the synthetic generator) it minimises the
reprojection error of every corner in every image,

    pixel_jk = π(K · (T_base_flange_j · ΔT_j · X)⁻¹ · Y · q_k),

rather than an algebraic AX = XB residual over pose pairs, because

* the pixels are what was measured, with (nearly) isotropic, independent
  noise, so least squares on them is the maximum-likelihood estimate; a PnP
  pose is a derived quantity whose error is strongly anisotropic (depth is
  several times worse than lateral position) and correlated between rotation
  and translation, which pose-pair residuals weight wrongly;
* pose pairs reuse each image in N − 1 pairs (correlated residuals), and
  rotation against translation needs an arbitrary weight; reprojection
  has one natural unit, the pixel.

ΔT_j is a small correction of the recorded flange pose j, held near identity
by a Gaussian prior of the robot's noise (`NoiseModel`, default 0.01° /
0.05 mm per axis); pixel residuals are divided by the corner noise σ_px
(estimated from the PnP residuals unless given). This matters: with the
flange poses taken as exact, a 0.01° robot rotation error shifts the whole
image by 0.1 px, which a pixel-only objective explains by moving the camera
about the board, and X came out 25x worse than the closed forms on
robot-noise-only data; with the corrections it is the maximum-likelihood
estimate under both noises (12 + 6N parameters, Jacobian by coloured central
differences, 2·(12 + 6) residual evaluations per iteration).

Without corners (poses only) it minimises the 3-D distance between the
measured and predicted positions of points spanning the board in the camera
frame (the same AX = YB model, in metres, flange poses exact). Either way it
starts from the closed-form solution with the lowest value of the same
objective, uses a Huber loss against outlier corners, and accepts only steps
that lower the objective: the result is never worse than its initialisation
on what it minimises.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from pickfsm.calibration.board import (
    BoardDetectionError,
    Checkerboard,
    board_pose,
    detect_corners,
    read_gray,
    undistort_corners,
)
from pickfsm.calibration.lsq import GroupLoss, LsqResult, Segment, levenberg_marquardt
from pickfsm.calibration.se3 import inv_T, make_T, mean_pose, project_rotation, rotation_angle, so3_exp, so3_log

CLOSED_FORM: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
REFINED = "refined"
METHODS: tuple[str, ...] = (*CLOSED_FORM, REFINED)

Objective = Literal["auto", "reprojection", "poses"]


class HandEyeError(ValueError):
    """Inputs the calibration cannot use; each line of the message is one problem."""

    def __init__(self, problems: str | Sequence[str]) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


@dataclass(frozen=True)
class BoardObservations:
    """The board corners seen in every image, for the reprojection refinement.

    `image_points[j, k]` is corner `object_points[k]` in image j, in ideal
    (undistorted) pixels of the pinhole camera `K`.
    """

    object_points: np.ndarray  # (P, 3) board frame, metres
    image_points: np.ndarray  # (N, P, 2) pixels
    K: np.ndarray  # (3, 3)


@dataclass(frozen=True)
class Quality:
    """How well an estimate explains the data (no ground truth needed).

    reprojection_rms_px: RMS corner reprojection error with the board at Y (None without corners).
    board_scatter_mm: RMS distance of the board points, mapped into the base frame by each
        pose (T_base_flange_j X T_cam_board_j), from their mean: the calibration error a
        user can measure, in millimetres.
    axxb_rot_deg, axxb_trans_mm: RMS residual of A_ij X = X B_ij over consecutive pairs.
    """

    reprojection_rms_px: float | None
    board_scatter_mm: float
    axxb_rot_deg: float
    axxb_trans_mm: float


@dataclass(frozen=True)
class HandEyeEstimate:
    method: str
    T_flange_cam: np.ndarray
    T_base_board: np.ndarray
    objective: float  # the refinement's objective at this estimate (comparable across methods)
    quality: Quality


@dataclass(frozen=True)
class Refinement:
    objective: Literal["reprojection", "poses"]
    initial_method: str
    cost_initial: float
    cost: float
    iterations: int
    converged: bool
    reason: str
    pixel_sigma_px: float | None  # the corner noise it weighted by (None for the poses objective)
    robot_correction_rms_deg: float  # how far it moved the recorded flange poses
    robot_correction_rms_mm: float


@dataclass(frozen=True)
class HandEyeCalibration:
    estimates: dict[str, HandEyeEstimate]
    refinement: Refinement | None
    failures: dict[str, str] = field(default_factory=dict)  # method -> why it gave no result
    warnings: tuple[str, ...] = ()

    @property
    def best(self) -> HandEyeEstimate:
        """The refined estimate when there is one, else the closed form with the lowest objective."""
        if REFINED in self.estimates:
            return self.estimates[REFINED]
        return min(self.estimates.values(), key=lambda e: e.objective)


# ----------------------------------------------------------------------- input checks


def as_poses(name: str, poses: Iterable[np.ndarray] | np.ndarray, *, tol: float = 1e-4) -> np.ndarray:
    """A (N, 4, 4) float64 stack of rigid transforms, rotations re-orthonormalised.

    Raises HandEyeError naming `name` and the index of the first bad pose.
    """
    try:
        arr = np.asarray(list(poses) if not isinstance(poses, np.ndarray) else poses, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise HandEyeError(f"{name}: not an array of 4x4 poses ({exc})") from None
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise HandEyeError(f"{name}: expected N 4x4 poses, got an array of shape {arr.shape}")
    out = arr.copy()
    for j, T in enumerate(arr):
        if not np.all(np.isfinite(T)):
            raise HandEyeError(f"{name}[{j}]: contains NaN or inf")
        if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise HandEyeError(f"{name}[{j}]: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        err = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if err > tol or np.linalg.det(R) <= 0:
            raise HandEyeError(
                f"{name}[{j}]: the 3x3 block is not a rotation (|RᵀR − I| = {err:.2g}, det = {np.linalg.det(R):.3g})"
            )
        out[j, :3, :3] = project_rotation(R)
    return out


def _relative_motions(
    T_base_flange: np.ndarray, T_cam_board: np.ndarray, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    i, j = pairs[:, 0], pairs[:, 1]
    A = inv_T(T_base_flange[j]) @ T_base_flange[i]
    B = T_cam_board[j] @ inv_T(T_cam_board[i])
    return A, B


def _all_pairs(n: int, limit: int = 5000) -> np.ndarray:
    i, j = np.triu_indices(n, k=1)
    pairs = np.stack([i, j], axis=1)
    if len(pairs) > limit:  # many poses: a deterministic subset is plenty for the checks
        pairs = pairs[np.linspace(0, len(pairs) - 1, limit).astype(int)]
    return pairs


def check_inputs(
    T_base_flange: Iterable[np.ndarray] | np.ndarray,
    T_cam_board: Iterable[np.ndarray] | np.ndarray,
    *,
    min_rotation_deg: float = 2.0,
    min_axis_spread_deg: float = 5.0,
    max_angle_mismatch_deg: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Validated (N, 4, 4) stacks, or a HandEyeError saying what is wrong with the motion.

    Needs at least 3 poses, flange rotations of at least `min_rotation_deg`
    between some pairs, about axes at least `min_axis_spread_deg` apart (a
    single rotation axis leaves the translation along it unobservable), and
    flange and board motions that rotate by the same angle (a hand-eye
    invariant: a large median mismatch means the poses and images are not in
    the same order, or belong to different sessions).
    """
    A_all = as_poses("T_base_flange", T_base_flange)
    B_all = as_poses("T_cam_board", T_cam_board)
    if len(A_all) != len(B_all):
        raise HandEyeError(f"{len(A_all)} flange poses but {len(B_all)} board poses: one of each per station")
    if len(A_all) < 3:
        raise HandEyeError(f"{len(A_all)} poses: need at least 3 (two motions), better 15 or more")
    pairs = _all_pairs(len(A_all))
    A, B = _relative_motions(A_all, B_all, pairs)
    rv_a = np.array([so3_log(R) for R in A[:, :3, :3]])
    rv_b = np.array([so3_log(R) for R in B[:, :3, :3]])
    ang_a = np.linalg.norm(rv_a, axis=1)
    ang_b = np.linalg.norm(rv_b, axis=1)
    moving = ang_a >= np.radians(min_rotation_deg)
    if not np.any(moving):
        raise HandEyeError(
            f"degenerate motion: the flange barely rotates (largest relative rotation "
            f"{np.degrees(ang_a.max()):.2f}°, need ≥ {min_rotation_deg:g}°); "
            "pure translations cannot determine the camera's rotation — tilt the flange about two axes"
        )
    axes = rv_a[moving] / ang_a[moving, None]
    _, V = np.linalg.eigh(axes.T @ axes)
    dominant = V[:, -1]
    spread = float(np.degrees(np.max(np.arccos(np.clip(np.abs(axes @ dominant), 0.0, 1.0)))))
    if spread < min_axis_spread_deg:
        raise HandEyeError(
            f"degenerate motion: every flange rotation is about one axis (within {spread:.2f}°, "
            f"need ≥ {min_axis_spread_deg:g}°); the offset along that axis is unobservable — "
            "rotate about at least two different axes"
        )
    mismatch = np.abs(ang_a - ang_b)
    median = float(np.degrees(np.median(mismatch)))
    if median > max_angle_mismatch_deg:
        per_pose = [np.median(mismatch[(pairs[:, 0] == k) | (pairs[:, 1] == k)]) for k in range(len(A_all))]
        worst = int(np.argmax(per_pose))
        raise HandEyeError(
            f"flange and board motions disagree: median rotation-angle mismatch {median:.1f}° over pose pairs "
            f"(worst: pose {worst}); are the images in the same order as the poses, and the poses "
            "T_base_flange (not their inverses)?"
        )
    return A_all, B_all


# ----------------------------------------------------------------------- closed form


def solve_closed_form(T_base_flange: np.ndarray, T_cam_board: np.ndarray, method: str) -> np.ndarray:
    """X = T_flange_cam by one of OpenCV's `calibrateHandEye` methods (inputs already checked)."""
    if method not in CLOSED_FORM:
        raise HandEyeError(f"unknown method {method!r}; one of: {', '.join(CLOSED_FORM)}")
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in T_base_flange],
        [T[:3, 3].reshape(3, 1) for T in T_base_flange],
        [T[:3, :3] for T in T_cam_board],
        [T[:3, 3].reshape(3, 1) for T in T_cam_board],
        method=CLOSED_FORM[method],
    )
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    if R.shape != (3, 3) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise HandEyeError(f"{method}: OpenCV returned no finite solution")
    return make_T(project_rotation(R), t)


def board_in_base(T_base_flange: np.ndarray, T_cam_board: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Y = T_base_board implied by X: the chordal mean of T_base_flange_j X T_cam_board_j."""
    return mean_pose(T_base_flange @ X @ T_cam_board)


# ----------------------------------------------------------------------- objectives


@dataclass(frozen=True)
class NoiseModel:
    """The measurement noise the reprojection refinement weights its terms by.

    pixel_px: corner noise per coordinate; None estimates it from the
        per-image PnP residuals (which do not involve the robot).
    robot_rot_deg, robot_trans_mm: noise of the recorded flange poses (per
        axis, rotation in the flange frame, translation in the base frame).
        When > 0 the refinement estimates a small correction of every flange
        pose, held to these scales by a prior; 0 takes the poses as exact.
        Default: the ±0.05 mm repeatable arm of seed 001.
    """

    pixel_px: float | None = None
    robot_rot_deg: float = 0.01
    robot_trans_mm: float = 0.05

    def __post_init__(self) -> None:
        for name in ("pixel_px", "robot_rot_deg", "robot_trans_mm"):
            value = getattr(self, name)
            if value is not None and (not np.isfinite(value) or value < 0):
                raise HandEyeError(f"noise model: {name} = {value!r} must be a finite number >= 0")


def _virtual_points(scale_m: float) -> np.ndarray:
    h = scale_m / 2.0
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def _so3_exp_batch(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w, axis=1)
    W = np.zeros((len(w), 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(t) / t)
    b = np.where(small, 0.5, (1.0 - np.cos(t)) / t**2)
    return np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)


State = tuple[np.ndarray, np.ndarray, np.ndarray]  # X, Y, per-pose robot corrections (N, m)


def _project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    z = p[..., 2]
    z = np.where(z > 1e-9, z, np.nan)  # behind the camera: a non-finite cost, so rejected
    u = K[0, 0] * p[..., 0] / z + K[0, 1] * p[..., 1] / z + K[0, 2]
    v = K[1, 1] * p[..., 1] / z + K[1, 2]
    return np.stack([u, v], axis=-1)


class _Problem:
    """The refinement objective: a residual vector of the state (X, Y, corrections)."""

    def __init__(
        self,
        T_base_flange: np.ndarray,
        T_cam_board: np.ndarray,
        observations: BoardObservations | None,
        objective: Literal["reprojection", "poses"],
        points: np.ndarray,
        noise: NoiseModel,
        huber: float | None,
    ) -> None:
        self.T_base_flange = T_base_flange
        self.objective = objective
        n = len(T_base_flange)
        self.n = n
        if objective == "reprojection":
            assert observations is not None
            self.points = np.asarray(observations.object_points, dtype=np.float64)
            self.pixels = np.asarray(observations.image_points, dtype=np.float64)
            self.K = np.asarray(observations.K, dtype=np.float64)
            sigma = noise.pixel_px if noise.pixel_px is not None else self.pnp_sigma(T_cam_board)
            self.sigma_px = max(float(sigma), 0.01)
            self.sigma_rot = np.radians(noise.robot_rot_deg)
            self.sigma_trans = noise.robot_trans_mm / 1000.0
            p = len(self.points)
            segments = [Segment(n * p, 2, None if huber is None else huber / self.sigma_px)]
            row_pose = [np.repeat(np.arange(n), 2 * p)]
            for sigma_k in (self.sigma_rot, self.sigma_trans):
                if sigma_k > 0:
                    segments.append(Segment(n, 3, None))
                    row_pose.append(np.repeat(np.arange(n), 3))
            self.rot_free = self.sigma_rot > 0
            self.trans_free = self.sigma_trans > 0
        else:
            self.points = points
            self.measured = np.einsum("nij,pj->npi", T_cam_board[:, :3, :3], points) + T_cam_board[:, None, :3, 3]
            segments = [Segment(n * len(points), 3, huber)]
            row_pose = [np.repeat(np.arange(n), 3 * len(points))]
            self.rot_free = self.trans_free = False
        self.m = 3 * int(self.rot_free) + 3 * int(self.trans_free)  # corrections per pose
        self.n_params = 12 + self.n * self.m
        self.loss = GroupLoss(segments)
        self.row_pose = np.concatenate(row_pose)

    def pnp_sigma(self, T_cam_board: np.ndarray) -> float:
        p = np.einsum("nij,pj->npi", T_cam_board[:, :3, :3], self.points) + T_cam_board[:, None, :3, 3]
        r = _project(self.K, p) - self.pixels
        dof = max(r.size - 6 * len(T_cam_board), 1)
        return float(np.sqrt(np.nansum(r * r) / dof))

    def start(self, X: np.ndarray, Y: np.ndarray) -> State:
        return (X, Y, np.zeros((self.n, self.m)))

    def flange_poses(self, D: np.ndarray) -> np.ndarray:
        if self.m == 0:
            return self.T_base_flange
        T = self.T_base_flange.copy()
        at = 0
        if self.rot_free:
            T[:, :3, :3] = T[:, :3, :3] @ _so3_exp_batch(D[:, 0:3])
            at = 3
        if self.trans_free:
            T[:, :3, 3] = T[:, :3, 3] + D[:, at : at + 3]
        return T

    def residual(self, state: State) -> np.ndarray:
        X, Y, D = state
        C = inv_T(self.flange_poses(D) @ X) @ Y
        p = np.einsum("nij,pj->npi", C[:, :3, :3], self.points) + C[:, None, :3, 3]
        if self.objective == "poses":
            return (p - self.measured).ravel()
        parts = [((_project(self.K, p) - self.pixels) / self.sigma_px).ravel()]
        at = 0
        if self.rot_free:
            parts.append((D[:, 0:3] / self.sigma_rot).ravel())
            at = 3
        if self.trans_free:
            parts.append((D[:, at : at + 3] / self.sigma_trans).ravel())
        return np.concatenate(parts)

    def retract(self, state: State, delta: np.ndarray) -> State:
        X, Y, D = state
        X2 = make_T(X[:3, :3] @ so3_exp(delta[0:3]), X[:3, 3] + delta[3:6])
        Y2 = make_T(Y[:3, :3] @ so3_exp(delta[6:9]), Y[:3, 3] + delta[9:12])
        return X2, Y2, D + delta[12:].reshape(self.n, self.m)

    def jacobian(self, state: State, step: float = 1e-6) -> np.ndarray:
        """Central differences; the corrections of all poses are perturbed at once per
        component (pose j's correction moves only pose j's rows), 2·(12 + m) evaluations."""
        X, Y, D = state
        rows = self.loss.size
        J = np.zeros((rows, self.n_params))
        for k in range(12):
            d = np.zeros(self.n_params)
            d[k] = step
            J[:, k] = (self.residual(self.retract(state, d)) - self.residual(self.retract(state, -d))) / (2 * step)
        if self.m:
            own = self.row_pose[:, None] == np.arange(self.n)[None, :]  # (rows, N)
            for k in range(self.m):
                Dp, Dm = D.copy(), D.copy()
                Dp[:, k] += step
                Dm[:, k] -= step
                diff = (self.residual((X, Y, Dp)) - self.residual((X, Y, Dm))) / (2 * step)
                J[:, 12 + k :: self.m] = diff[:, None] * own
        return J

    def cost(self, state: State) -> float:
        return self.loss.cost(self.residual(state))


def quality(
    T_base_flange: np.ndarray,
    T_cam_board: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    observations: BoardObservations | None,
    points: np.ndarray,
) -> Quality:
    """Figures of merit of (X, Y) with the flange poses as recorded."""
    reproj = None
    if observations is not None:
        C = inv_T(T_base_flange @ X) @ Y
        p = np.einsum("nij,pj->npi", C[:, :3, :3], observations.object_points) + C[:, None, :3, 3]
        r = _project(np.asarray(observations.K, dtype=np.float64), p) - observations.image_points
        reproj = float(np.sqrt(np.mean(np.sum(r * r, axis=-1))))
    Yj = T_base_flange @ X @ T_cam_board
    pts = np.einsum("nij,pj->npi", Yj[:, :3, :3], points) + Yj[:, None, :3, 3]
    scatter = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=2)))) * 1000.0
    n = len(T_base_flange)
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    A, B = _relative_motions(T_base_flange, T_cam_board, pairs)
    L, Rr = A @ X, X @ B
    rot = [rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in zip(L, Rr, strict=True)]
    trans = np.linalg.norm(L[:, :3, 3] - Rr[:, :3, 3], axis=1)
    return Quality(
        reproj,
        scatter,
        float(np.degrees(np.sqrt(np.mean(np.square(rot))))),
        float(np.sqrt(np.mean(trans**2)) * 1000.0),
    )


# ----------------------------------------------------------------------- calibration


def calibrate_handeye(
    T_base_flange: Iterable[np.ndarray] | np.ndarray,
    T_cam_board: Iterable[np.ndarray] | np.ndarray,
    *,
    observations: BoardObservations | None = None,
    methods: Sequence[str] = METHODS,
    objective: Objective = "auto",
    noise: NoiseModel = NoiseModel(),
    huber: float | None = None,
    board: Checkerboard | None = None,
    max_iterations: int = 100,
) -> HandEyeCalibration:
    """Every requested method's X = T_flange_cam and the board pose in the base frame.

    `methods`: any of "tsai", "park", "horaud", "andreff", "daniilidis",
    "refined". The refinement starts from the closed-form result (all five are
    tried, requested or not) with the lowest objective. `objective`:
    "reprojection" (needs `observations`; weighted by `noise`, with a
    correction of every flange pose when the robot noise is > 0), "poses"
    (poses only, flange poses exact), or "auto" (reprojection when there are
    observations). `huber`: the Huber scale, pixels for reprojection (default
    3), metres for poses (default 0.005); 0 disables it. `board` gives the
    points spanning the board for the poses objective and the quality figures
    (default: a 0.1 m square).
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise HandEyeError(f"unknown method(s) {unknown or '(none)'}; choose from: {', '.join(METHODS)}")
    A, B = check_inputs(T_base_flange, T_cam_board)
    kind = _objective_kind(objective, observations, len(A))
    huber = _huber_scale(huber, kind)
    points = _board_points(observations, board)
    problem = _Problem(A, B, observations, kind, points, noise, huber if huber > 0 else None)

    def estimate(method: str, X: np.ndarray, Y: np.ndarray, cost: float | None = None) -> HandEyeEstimate:
        objective_value = problem.cost(problem.start(X, Y)) if cost is None else cost
        return HandEyeEstimate(method, X, Y, objective_value, quality(A, B, X, Y, observations, points))

    closed = [m for m in CLOSED_FORM if m in methods or REFINED in methods]
    results, failures = _closed_forms(A, B, closed, estimate)
    refinement = None
    if REFINED in methods:
        start = min(results.values(), key=lambda e: e.objective)
        refinement, lsq = _refine(problem, start, max_iterations)
        X, Y, _ = lsq.state
        results[REFINED] = estimate(REFINED, X, Y, lsq.cost)
    estimates = {m: results[m] for m in METHODS if m in methods and m in results}
    return HandEyeCalibration(estimates, refinement, failures, _warnings(estimates))


def _objective_kind(
    objective: Objective, observations: BoardObservations | None, n: int
) -> Literal["reprojection", "poses"]:
    """The objective to refine on ("auto": reprojection when there are corners), checked."""
    kind: Literal["reprojection", "poses"]
    if objective == "auto":
        kind = "reprojection" if observations is not None else "poses"
    elif objective in ("reprojection", "poses"):
        kind = objective
    else:
        raise HandEyeError(f"objective {objective!r}: one of auto, reprojection, poses")
    if kind == "reprojection":
        if observations is None:
            raise HandEyeError("the reprojection objective needs the board corners (observations)")
        _check_observations(observations, n)
    return kind


def _huber_scale(huber: float | None, kind: str) -> float:
    """The Huber scale in the objective's unit (pixels or metres); 0 disables it."""
    if huber is None:
        huber = 3.0 if kind == "reprojection" else 0.005
    if not np.isfinite(huber) or huber < 0:
        raise HandEyeError(f"huber {huber!r}: must be a finite number >= 0 (0 disables it)")
    return huber


def _board_points(observations: BoardObservations | None, board: Checkerboard | None) -> np.ndarray:
    """Points spanning the board: its corners, else the board's, else a 0.1 m square."""
    if observations is not None:
        return np.asarray(observations.object_points, dtype=np.float64)
    return board.object_points() if board is not None else _virtual_points(0.1)


def _closed_forms(
    A: np.ndarray, B: np.ndarray, methods: list[str], estimate: Callable[[str, np.ndarray, np.ndarray], HandEyeEstimate]
) -> tuple[dict[str, HandEyeEstimate], dict[str, str]]:
    """The estimate of each closed-form method, and why each one that failed gave none."""
    results: dict[str, HandEyeEstimate] = {}
    failures: dict[str, str] = {}
    for method in methods:
        try:
            X = solve_closed_form(A, B, method)
        except (cv2.error, HandEyeError) as exc:
            failures[method] = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            continue
        results[method] = estimate(method, X, board_in_base(A, B, X))
    if not results:
        raise HandEyeError([f"{m}: {why}" for m, why in failures.items()] or ["no closed-form method ran"])
    return results, failures


def _refine(problem: _Problem, start: HandEyeEstimate, max_iterations: int) -> tuple[Refinement, LsqResult[State]]:
    """Our refinement from `start`, and how far it moved the recorded flange poses."""
    lsq = levenberg_marquardt(
        problem.residual,
        problem.retract,
        problem.start(start.T_flange_cam, start.T_base_board),
        problem.n_params,
        problem.loss,
        jacobian=problem.jacobian,
        max_iterations=max_iterations,
    )
    A = problem.T_base_flange
    corr = problem.flange_poses(lsq.state[2])
    rot_rms = float(
        np.degrees(
            np.sqrt(np.mean([rotation_angle(a[:3, :3].T @ b[:3, :3]) ** 2 for a, b in zip(A, corr, strict=True)]))
        )
    )
    trans_rms = float(np.sqrt(np.mean(np.sum((A[:, :3, 3] - corr[:, :3, 3]) ** 2, axis=1))) * 1000.0)
    refinement = Refinement(
        problem.objective,
        start.method,
        lsq.cost_initial,
        lsq.cost,
        lsq.iterations,
        lsq.converged,
        lsq.reason,
        getattr(problem, "sigma_px", None),
        rot_rms,
        trans_rms,
    )
    return refinement, lsq


def _check_observations(obs: BoardObservations, n: int) -> None:
    pts = np.asarray(obs.object_points)
    pix = np.asarray(obs.image_points)
    K = np.asarray(obs.K)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise HandEyeError(f"observations: object_points must be (P >= 4, 3), got {pts.shape}")
    if pix.shape != (n, len(pts), 2):
        raise HandEyeError(f"observations: image_points must be ({n}, {len(pts)}, 2), got {pix.shape}")
    if not (np.all(np.isfinite(pix)) and np.all(np.isfinite(pts)) and np.all(np.isfinite(K))):
        raise HandEyeError("observations: contain NaN or inf")
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise HandEyeError(f"observations: K must be a 3x3 camera matrix with fx, fy > 0, got {K.tolist()}")


def _warnings(estimates: dict[str, HandEyeEstimate]) -> tuple[str, ...]:
    out = []
    for est in estimates.values():
        if est.quality.board_scatter_mm > 5.0:
            out.append(
                f"{est.method}: the board moves {est.quality.board_scatter_mm:.1f} mm RMS between poses "
                "in the base frame: check pose units (m) and the image order"
            )
    return tuple(out)


# ----------------------------------------------------------------------- from images


@dataclass(frozen=True)
class ImageObservations:
    T_cam_board: np.ndarray  # (N, 4, 4), one per kept image
    observations: BoardObservations
    kept: tuple[int, ...]  # indices of the images (and so of the poses) that were used
    skipped: tuple[str, ...]  # one line per image left out, with its reason


def observe_images(
    images: Sequence[np.ndarray | str],
    board: Checkerboard,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    *,
    skip_failed: bool = False,
) -> ImageObservations:
    """Detect the board and its pose in every image (arrays, or paths to read).

    Every image that fails gives one line naming it; they are raised together
    as a HandEyeError unless `skip_failed`, which leaves those images out.
    """
    from pathlib import Path

    K = np.asarray(K, dtype=np.float64)
    poses, pixels, kept, problems = [], [], [], []
    for j, image in enumerate(images):
        name = str(image) if isinstance(image, (str, Path)) else f"image {j}"
        try:
            gray = read_gray(Path(image)) if isinstance(image, (str, Path)) else image
            corners = detect_corners(gray, board, name)
            poses.append(board_pose(corners, board, K, dist, name))
            pixels.append(undistort_corners(corners, K, dist))
            kept.append(j)
        except BoardDetectionError as exc:
            problems.append(str(exc))
    if problems and not skip_failed:
        raise HandEyeError(problems)
    if not kept:
        raise HandEyeError(problems or ["no images"])
    obs = BoardObservations(board.object_points(), np.stack(pixels), K)
    return ImageObservations(np.stack(poses), obs, tuple(kept), tuple(problems))
