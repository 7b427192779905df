"""Where a tracked target should appear: a 3D anchor from a box, and the gap to it in metres.

The camera moves with the hand, so a tracked box is compared with where the target *should*
appear now: the anchor is the point on the ray through the initial box's centre closest to
the target's grasp point; each frame it is projected through that frame's camera pose.
"""

from __future__ import annotations

import numpy as np

from pickfsm.perception.table_plane import pixel_ray
from pickfsm.types import Box, Frame, box_center


def anchor_point(frame: Frame, box: Box, near: np.ndarray) -> np.ndarray:
    """The point on the ray through the box centre closest to `near` (base frame)."""
    origin, direction = pixel_ray(frame, box_center(box))
    return origin + max(0.0, float((near - origin) @ direction)) * direction


def displacement_m(frame: Frame, p_base: np.ndarray, box: Box) -> float | None:
    """How far (m, at the point's depth) the box centre is from `p_base` projected into the frame."""
    expected = frame.project(p_base)
    if expected is None:
        return None
    T_cam_base = np.linalg.inv(frame.T_base_cam)
    depth = float((T_cam_base[:3, :3] @ p_base + T_cam_base[:3, 3])[2])
    gap_px = float(np.linalg.norm(box_center(box) - expected))
    return gap_px * depth / float(frame.K[0, 0])
