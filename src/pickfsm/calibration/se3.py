"""Rigid transforms for calibration: SO(3) exp/log, 4x4 helpers, quaternions, pose errors.

`T_a_b` is the pose of frame b in frame a (`p_a = T_a_b @ p_b`). Rotation
vectors are axis * angle in radians. Quaternions are (x, y, z, w), the ROS
order, unless a name says otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

_SMALL = 1e-12


def skew(w: np.ndarray) -> np.ndarray:
    x, y, z = w
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(w: ArrayLike) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    w = np.asarray(w, dtype=np.float64)
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-8:  # second-order Taylor: exact to double precision here
        return np.eye(3) + W + 0.5 * (W @ W)
    return np.eye(3) + (np.sin(theta) / theta) * W + ((1.0 - np.cos(theta)) / theta**2) * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix, accurate near 0 and near pi."""
    R = np.asarray(R, dtype=np.float64)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = float(np.linalg.norm(v))  # sin(theta)
    c = 0.5 * (float(np.trace(R)) - 1.0)  # cos(theta)
    theta = float(np.arctan2(s, c))
    if s > 1e-6:
        return v * (theta / s)
    if c > 0:  # theta ~ 0
        return v
    # theta ~ pi: the axis is the dominant column of (R + I) / 2 = a a^T.
    B = 0.5 * (R + np.eye(3))
    k = int(np.argmax(np.diag(B)))
    axis = B[:, k] / np.sqrt(max(B[k, k], _SMALL))
    if np.dot(axis, v) < 0:
        axis = -axis
    return axis * theta


def rotation_angle(R: np.ndarray) -> float:
    """Rotation angle (rad) of a rotation matrix, accurate for small angles."""
    return float(np.linalg.norm(so3_log(R)))


def make_T(R: np.ndarray, t: ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of one (4, 4) or a stack (..., 4, 4) of rigid transforms."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def project_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest to M (Frobenius), via SVD."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def mean_pose(Ts: np.ndarray) -> np.ndarray:
    """Chordal mean of a stack of poses: projected mean rotation, mean translation."""
    Ts = np.asarray(Ts, dtype=np.float64)
    return make_T(project_rotation(Ts[:, :3, :3].sum(axis=0)), Ts[:, :3, 3].mean(axis=0))


def quat_xyzw_to_R(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) with w >= 0."""
    w = so3_log(R)
    theta = float(np.linalg.norm(w))
    if theta < _SMALL:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = w / theta
    q = np.concatenate([axis * np.sin(theta / 2), [np.cos(theta / 2)]])
    return q if q[3] >= 0 else -q


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Rotation error (deg) and translation error (mm) of an estimate against the truth."""
    rot = np.degrees(rotation_angle(T_est[:3, :3].T @ T_true[:3, :3]))
    trans = 1000.0 * float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    return float(rot), trans


def random_rotation(rng: np.random.Generator, sigma_rad: float) -> np.ndarray:
    """A small random rotation: rotation vector with i.i.d. N(0, sigma) components."""
    return so3_exp(rng.normal(0.0, sigma_rad, size=3))


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation of a camera at `position` whose optical axis (z) points at `target`.

    Image x is chosen perpendicular to z and to `up` (image y points roughly
    along -up), the usual camera convention (x right, y down, z forward).
    """
    z = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the optical axis is parallel to `up`")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
