"""Read the camera intrinsics from a cell config; write `camera.T_flange_cam` back into it.

The write keeps the rest of the file as it was, comments included: the
`T_flange_cam:` block under the top-level `camera:` block is replaced in the
text (or added at the end of that block), and the result is checked by
parsing it with `yaml.safe_load` and comparing it with the intended data.
When the file's layout is not one this edit understands (flow-style
`camera: {...}`, anchors, ...), it falls back to `yaml.safe_dump` of the whole
file, which keeps every value but drops the comments; the caller is told which.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from pickfsm.config import CameraConfig, ConfigError, format_errors, read_yaml
from pickfsm.safeio import FileProblem, describe_os_error, read_input, write_atomic
from pickfsm.types import CameraIntrinsics
from pickfsm.yamledit import top_level_block
from pickfsm.yamlfile import YamlProblem, load_yaml


class CellFileError(ValueError):
    """A cell file that cannot be read or written; one line per problem."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("\n".join(problems))


def _load(path: Path) -> dict[str, Any]:
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise CellFileError(exc.problems) from None
    if not isinstance(data, dict):
        raise CellFileError([f"{path}: a cell config must be a mapping of keys"])
    return data


def read_intrinsics(path: str | Path) -> CameraIntrinsics:
    """The `camera:` section's width, height, fx, fy, cx, cy (validated like the cell schema)."""
    path = Path(path)
    data = _load(path)
    camera = data.get("camera")
    if not isinstance(camera, dict):
        raise CellFileError([f"{path}: camera: missing (needs fx, fy, cx, cy)"])
    try:
        cfg = CameraConfig.model_validate(camera)
    except ValidationError as exc:
        raise CellFileError([f"{path}: {line}" for line in format_errors(exc, CameraConfig, prefix="camera")]) from None
    return CameraIntrinsics(cfg.width, cfg.height, cfg.fx, cfg.fy, cfg.cx, cfg.cy)


def read_T_flange_cam(path: str | Path) -> np.ndarray:
    data = _load(Path(path))
    return np.asarray(data["camera"]["T_flange_cam"], dtype=np.float64)


def _matrix_rows(T: np.ndarray) -> list[list[float]]:
    return [[float(f"{v:.12g}") + 0.0 for v in row] for row in np.asarray(T, dtype=np.float64)]


def write_T_flange_cam(path: str | Path, T: np.ndarray) -> bool:
    """Set camera.T_flange_cam in the cell file at `path`. True when comments were kept."""
    path = Path(path)
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CellFileError([f"T_flange_cam must be a finite 4x4 matrix, got shape {T.shape}"])
    data = _load(path)
    camera = data.get("camera", {})
    if camera is None:
        camera = {}
    if not isinstance(camera, dict):
        raise CellFileError([f"{path}: camera: must be a mapping"])
    rows = _matrix_rows(T)
    wanted = copy.deepcopy(data)
    wanted.setdefault("camera", {})
    if wanted["camera"] is None:
        wanted["camera"] = {}
    wanted["camera"]["T_flange_cam"] = rows
    try:
        text = read_input(path).decode("utf-8")
    except FileProblem as exc:
        raise CellFileError([str(exc)]) from None
    edited = _edit_text(text, rows)
    kept = False
    if edited is not None:
        try:
            kept = load_yaml(edited) == wanted
        except YamlProblem:
            kept = False
    if edited is None or not kept:  # (kept implies edited is not None)
        edited = yaml.safe_dump(wanted, sort_keys=False, default_flow_style=None)
    try:
        write_atomic(path, edited)
    except FileProblem as exc:
        raise CellFileError([f"--write: {exc}"]) from None
    except OSError as exc:
        raise CellFileError([f"--write {path}: not written: {describe_os_error(exc)}"]) from None
    return kept


def _edit_text(text: str, rows: list[list[float]]) -> str | None:
    b = top_level_block(text, "camera")
    if b is None:
        return None
    lines, newline, body, child, indent = b.lines, b.newline, b.body, b.child, b.indent
    pad = " " * child
    block = [f"{pad}T_flange_cam:{newline}"] + [
        f"{pad}  - {yaml.safe_dump(row, default_flow_style=True).strip()}{newline}" for row in rows
    ]
    key = b.child_key("T_flange_cam")
    if key is None:
        at = body[-1] + 1
        return (
            "".join(lines[:at])
            + ("" if lines[body[-1]].endswith(("\n", "\r")) else newline)
            + "".join(block)
            + "".join(lines[at:])
        )
    end = key
    for i in body:
        if i <= key:
            continue
        sequence_item = indent(i) == child and lines[i].lstrip().startswith("- ")
        if indent(i) > child or sequence_item:
            end = i
        else:
            break
    return "".join(lines[:key]) + "".join(block) + "".join(lines[end + 1 :])
