"""Recorded flange poses T_base_flange, one per calibration station, from YAML, JSON or CSV.

YAML / JSON: a list of poses, or a mapping `{unit: m | mm, poses: [...]}`
(`unit` scales the translations; default metres). Each pose is either

    [[r00, r01, r02, x], [r10, r11, r12, y], [r20, r21, r22, z], [0, 0, 0, 1]]
    {xyz: [x, y, z], quat_xyzw: [qx, qy, qz, qw]}      (ROS order)
    {xyz: [x, y, z], quat_wxyz: [qw, qx, qy, qz]}

CSV: a header naming the columns `x, y, z, qx, qy, qz, qw` (any order, other
columns ignored) or `m00 ... m33` (a row-major 4x4), one station per row; or
no header and 7 numbers (x y z qx qy qz qw) or 16 numbers (row-major 4x4)
per row. Quaternions must be unit length within 1 % (they are then
normalised); rotation matrices orthonormal within 1e-4.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pickfsm.calibration.se3 import make_T, project_rotation, quat_xyzw_to_R

UNITS = {"m": 1.0, "mm": 0.001}
QUAT_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
MATRIX_COLUMNS = tuple(f"m{i}{j}" for i in range(4) for j in range(4))


class PoseFileError(ValueError):
    """A pose file that cannot be used; the message names the file and the pose."""


def read_flange_poses(path: str | Path, unit: str | None = None) -> np.ndarray:
    """(N, 4, 4) T_base_flange in metres. `unit` overrides the file's `unit` (default m)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PoseFileError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise PoseFileError(f"{path}: cannot read: {exc}") from None
    if unit is not None and unit not in UNITS:
        raise PoseFileError(f"unit {unit!r}: one of {', '.join(UNITS)}")
    if path.suffix.lower() == ".csv":
        poses, file_unit = _from_csv(path, text), None
    else:
        poses, file_unit = _from_tree(path, text)
    scale = UNITS[unit or file_unit or "m"]
    poses[:, :3, 3] *= scale
    if len(poses) == 0:
        raise PoseFileError(f"{path}: no poses")
    return poses


def _from_tree(path: Path, text: str) -> tuple[np.ndarray, str | None]:
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise PoseFileError(
            f"{path}: not valid {'JSON' if path.suffix.lower() == '.json' else 'YAML'}: {str(exc).splitlines()[0]}"
        ) from None
    unit = None
    if isinstance(data, dict):
        extra = set(data) - {"unit", "poses"}
        if extra:
            raise PoseFileError(f"{path}: unknown key(s) {sorted(extra)}; expected 'poses' and optional 'unit'")
        unit = data.get("unit")
        if unit is not None and unit not in UNITS:
            raise PoseFileError(f"{path}: unit {unit!r}: one of {', '.join(UNITS)}")
        data = data.get("poses")
    if not isinstance(data, list):
        raise PoseFileError(f"{path}: expected a list of poses (or a mapping with 'poses:')")
    return np.stack([_pose(path, j, item) for j, item in enumerate(data)]) if data else np.zeros((0, 4, 4)), unit


def _numbers(path: Path, j: int, what: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PoseFileError(f"{path}: pose {j}: {what} must be numbers, got {value!r}") from None
    if arr.shape != shape:
        raise PoseFileError(f"{path}: pose {j}: {what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PoseFileError(f"{path}: pose {j}: {what} contains NaN or inf")
    return arr


def _from_quaternion(path: Path, j: int, xyz: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q_xyzw))
    if abs(norm - 1.0) > 0.01:
        raise PoseFileError(
            f"{path}: pose {j}: quaternion norm {norm:.4g} is not 1 (wrong column order, or a rotation vector?)"
        )
    return make_T(quat_xyzw_to_R(q_xyzw), xyz)


def _from_matrix(path: Path, j: int, M: np.ndarray) -> np.ndarray:
    R = M[:3, :3]
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > 1e-4 or np.linalg.det(R) <= 0:
        raise PoseFileError(f"{path}: pose {j}: the 3x3 block is not a rotation (|RᵀR − I| = {err:.2g})")
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise PoseFileError(f"{path}: pose {j}: the last row must be [0, 0, 0, 1]")
    return make_T(project_rotation(R), M[:3, 3])


def _pose(path: Path, j: int, item: Any) -> np.ndarray:
    if isinstance(item, dict):
        keys = set(item)
        quat_keys = keys & {"quat_xyzw", "quat_wxyz"}
        if "xyz" not in keys or len(quat_keys) != 1 or keys - {"xyz", "quat_xyzw", "quat_wxyz"}:
            raise PoseFileError(
                f"{path}: pose {j}: expected keys xyz and one of quat_xyzw / quat_wxyz, got {sorted(keys)}"
            )
        xyz = _numbers(path, j, "xyz", item["xyz"], (3,))
        (qkey,) = quat_keys
        q = _numbers(path, j, qkey, item[qkey], (4,))
        if qkey == "quat_wxyz":
            q = np.roll(q, -1)
        return _from_quaternion(path, j, xyz, q)
    return _from_matrix(path, j, _numbers(path, j, "the matrix", item, (4, 4)))


def _from_csv(path: Path, text: str) -> np.ndarray:
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    rows = [r for r in rows if not r[0].lstrip().startswith("#")]
    if not rows:
        return np.zeros((0, 4, 4))
    header = [c.strip().lower() for c in rows[0]]
    if any(not _is_number(c) for c in header):
        body = rows[1:]
        if set(QUAT_COLUMNS) <= set(header):
            cols, kind = [header.index(c) for c in QUAT_COLUMNS], "quat"
        elif set(MATRIX_COLUMNS) <= set(header):
            cols, kind = [header.index(c) for c in MATRIX_COLUMNS], "matrix"
        else:
            raise PoseFileError(f"{path}: header {header} must name columns {', '.join(QUAT_COLUMNS)} or m00 ... m33")
    else:
        body = rows
        width = len(rows[0])
        if width not in (7, 16):
            raise PoseFileError(f"{path}: rows of {width} numbers: expected 7 (x y z qx qy qz qw) or 16 (4x4)")
        cols, kind = list(range(width)), "quat" if width == 7 else "matrix"
    poses = []
    for j, row in enumerate(body):
        try:
            values = np.array([float(row[c]) for c in cols])
        except (IndexError, ValueError):
            raise PoseFileError(f"{path}: pose {j}: expected numbers in columns {cols}, got {row}") from None
        if not np.all(np.isfinite(values)):
            raise PoseFileError(f"{path}: pose {j}: contains NaN or inf")
        if kind == "quat":
            poses.append(_from_quaternion(path, j, values[:3], values[3:]))
        else:
            poses.append(_from_matrix(path, j, values.reshape(4, 4)))
    return np.stack(poses) if poses else np.zeros((0, 4, 4))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def write_flange_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write poses as YAML 4x4 lists (metres), the first format above."""
    data = {"unit": "m", "poses": [[[float(f"{v:.12g}") for v in row] for row in T] for T in poses]}
    Path(path).write_text(yaml.safe_dump(data, default_flow_style=None, sort_keys=False), encoding="utf-8")
