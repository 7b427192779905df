"""3D grasp candidates from 2D detections without depth: intersect the pixel ray with the table.

For a camera of known pose T_base_cam and intrinsics K, the pixel (u, v) lies
on the ray p(λ) = c + λ·R·K⁻¹·(u, v, 1)ᵀ (c the camera centre, R its
rotation). The grasp point is where that ray meets the horizontal plane at
`table_z + grasp_height`. Orientation comes from the box alone: its long side
gives ψ ∈ {0, π/2} (a coarse estimate; segmentation-based estimators recover ψ
exactly). Useful when the camera has no depth, and as a fallback.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field, StrictFloat

from pickfsm.params import CELL_M, Params
from pickfsm.types import Candidate, Detection, Frame


class TablePlaneParams(Params):
    table_z_m: StrictFloat = Field(0.0, ge=-CELL_M, le=CELL_M, description="table surface in the base frame")
    grasp_height_m: StrictFloat = Field(0.006, ge=0, le=CELL_M, description="grasp point above the table")


def pixel_ray(frame: Frame, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and unit direction (base frame) of the ray through pixel uv."""
    d_cam = np.linalg.solve(frame.K, np.array([uv[0], uv[1], 1.0]))
    R = frame.T_base_cam[:3, :3]
    d = R @ d_cam
    return frame.T_base_cam[:3, 3].copy(), d / np.linalg.norm(d)


def wrap_axis_angle(psi: float) -> float:
    """An undirected axis angle in (-π/2, π/2]."""
    psi = (psi + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if np.isclose(psi, -np.pi / 2) else psi)


def grasp_pose(position: np.ndarray, psi: float) -> np.ndarray:
    """Top-down grasp: tool z pointing down, turned by psi about the vertical."""
    c, s = np.cos(psi), np.sin(psi)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = position
    return T


class TablePlanePoseEstimator:
    def __init__(self, params: TablePlaneParams) -> None:
        self.plane_z = params.table_z_m + params.grasp_height_m

    def estimate(self, frame: Frame, detections: Sequence[Detection]) -> list[Candidate]:
        out = []
        for i, det in enumerate(detections):
            origin, direction = pixel_ray(frame, det.center)
            if abs(direction[2]) < 1e-6:
                continue  # the ray runs parallel to the table
            lam = (self.plane_z - origin[2]) / direction[2]
            if lam <= 0:
                continue  # the table is behind the camera
            p = origin + lam * direction
            axis = frame.T_base_cam[:3, :3] @ ([1.0, 0.0, 0.0] if det.box[2] >= det.box[3] else [0.0, 1.0, 0.0])
            psi = wrap_axis_angle(float(np.arctan2(axis[1], axis[0])))
            out.append(
                Candidate(
                    id=i,
                    detection=det,
                    position_base=p,
                    psi_rad=psi,
                    T_base_grasp=grasp_pose(p, psi),
                    category=det.label,
                )
            )
        return out
