"""The table top drawn by arithmetic instead of by the renderer: the same image, in less time.

pybullet's TinyRenderer shades every pixel of every triangle that covers it, and the
table top covers nearly the whole eye-in-hand view: it is more than half of a frame's
rendering time (35 of 57 ms at 640x480 from the survey pose). Yet a flat, untextured
top lit by the renderer's directional light without shadows has one colour everywhere
(its shader uses no view direction), its depth is a plane, and its segmentation id is
one body. So the frame is rendered with the table hidden (a shape of alpha 0 is
skipped) and the top is filled in where the renderer saw nothing or saw a surface
farther than the top (what its z-buffer would have hidden: the few tenths of a
millimetre by which a resting part sinks into the table).

This holds only where every pixel's ray meets the top: the view's four corners must
land on it (the footprint is then inside it, and the table's sides and the floor are
out of view). Elsewhere, and with shadows, other lights, textures or the GUI, the
world renders the table as usual. `tests/test_pybullet_camera.py` checks the two
against each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import RenderedView, render
from .quiet import pb

# A probe camera this far above the middle of the top, looking straight down, sees only table.
PROBE_HEIGHT_M = 0.3
PROBE_PX = 8


@dataclass(frozen=True)
class PlainTable:
    """The table top (z = `top_z_m`, the rectangle `x_m` × `y_m` in the base frame), the colour the
    renderer gives it and its segmentation id."""

    body: int
    rgba: tuple[float, float, float, float]
    top_z_m: float
    x_m: tuple[float, float]
    y_m: tuple[float, float]
    rgb: np.ndarray  # (3,) uint8
    seg_id: int


def probe_table(
    client: int,
    body: int,
    rgba: tuple[float, float, float, float],
    top_z_m: float,
    x_m: tuple[float, float],
    y_m: tuple[float, float],
    renderer: int,
) -> PlainTable | None:
    """The table as the renderer draws it, seen by a small probe camera; None where the probe does
    not see one even colour of it (then the table is always rendered)."""
    K = np.array([[PROBE_PX, 0.0, (PROBE_PX - 1) / 2], [0.0, PROBE_PX, (PROBE_PX - 1) / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical z down
    T[:3, 3] = [(x_m[0] + x_m[1]) / 2, (y_m[0] + y_m[1]) / 2, top_z_m + PROBE_HEIGHT_M]
    view = render(client, K, (PROBE_PX, PROBE_PX), T, renderer, False)
    colours = np.unique(view.rgb.reshape(-1, 3), axis=0)
    ids = np.unique(view.seg)
    if len(colours) != 1 or len(ids) != 1:
        return None
    return PlainTable(body, rgba, top_z_m, x_m, y_m, colours[0].copy(), int(ids[0]))


class TableRenderer:
    """Renders the eye-in-hand camera (intrinsics K, `size`) with the table top filled in."""

    def __init__(self, client: int, K: np.ndarray, size: tuple[int, int], renderer: int, table: PlainTable) -> None:
        self.client, self.K, self.size, self.renderer, self.table = client, K, size, renderer, table
        w, h = size
        # Each pixel's ray in the optical frame, (x, y, 1): depth along the axis is the ray's scale.
        self._x = ((np.arange(w, dtype=np.float64) - K[0, 2]) / K[0, 0])[None, :]
        self._y = ((np.arange(h, dtype=np.float64) - K[1, 2]) / K[1, 1])[:, None]

    def sees_only_top(self, T_base_cam: np.ndarray) -> bool:
        """Whether every pixel's ray meets the table top (the view's corners land on it)."""
        w, h = self.size
        K, t = self.K, self.table
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
        rays = np.column_stack([(corners[:, 0] - K[0, 2]) / K[0, 0], (corners[:, 1] - K[1, 2]) / K[1, 1], np.ones(4)])
        R, c = T_base_cam[:3, :3], T_base_cam[:3, 3]
        down = rays @ R[2]
        if c[2] <= t.top_z_m or np.any(down >= 0):
            return False
        hits = c[:2] + (rays @ R[:2].T) * ((t.top_z_m - c[2]) / down)[:, None]
        return bool(
            np.all(
                (hits[:, 0] >= t.x_m[0])
                & (hits[:, 0] <= t.x_m[1])
                & (hits[:, 1] >= t.y_m[0])
                & (hits[:, 1] <= t.y_m[1])
            )
        )

    def render(self, T_base_cam: np.ndarray) -> RenderedView:
        """The frame with the table hidden from the renderer and drawn here (call only where
        `sees_only_top`)."""
        t, c = self.table, self.client
        pb.changeVisualShape(t.body, -1, rgbaColor=[*t.rgba[:3], 0.0], physicsClientId=c)
        try:
            view = render(c, self.K, self.size, T_base_cam, self.renderer, False)
        finally:
            pb.changeVisualShape(t.body, -1, rgbaColor=list(t.rgba), physicsClientId=c)
        R, z = T_base_cam[:3, :3], T_base_cam[2, 3]
        top = ((t.top_z_m - z) / (R[2, 0] * self._x + R[2, 1] * self._y + R[2, 2])).astype(np.float32)
        hidden = (view.seg < 0) | (view.depth_true > top)
        view.rgb[hidden] = t.rgb
        view.depth_true[hidden] = top[hidden]
        view.seg[hidden] = t.seg_id
        return view
