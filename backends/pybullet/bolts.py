"""Procedural hex bolts (ISO 4017-like) for the simulated cell: five categories, M4 to M12.

Each bolt is a hexagonal head plus a shank whose visual mesh carries thread
ridges (a helix approximated by rings of alternating radius), so that it
looks like a bolt to a camera. Its collision shape is a compound of a convex
hexagonal prism and a cylinder, which keeps the physics cheap and stable.
Geometry is in metres; the bolt frame has z along the axis, the head's
bearing face at z = 0 and the shank towards +z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STEEL_DENSITY = 7850.0  # kg/m³


@dataclass(frozen=True)
class BoltCategory:
    name: str
    diameter_m: float  # shank (nominal thread) diameter d
    length_m: float  # shank length L
    head_af_m: float  # head width across flats s
    head_height_m: float  # head height k

    @property
    def head_ac_m(self) -> float:
        """Head width across corners."""
        return self.head_af_m / math.cos(math.pi / 6)

    @property
    def mass_kg(self) -> float:
        shank = math.pi * (self.diameter_m / 2) ** 2 * self.length_m
        head = 3 * math.sqrt(3) / 2 * (self.head_ac_m / 2) ** 2 * self.head_height_m
        return STEEL_DENSITY * (shank + head)

    @property
    def total_length_m(self) -> float:
        return self.length_m + self.head_height_m


# The five categories of the cell (seed 001 uses five bolt specifications).
CATEGORIES: dict[str, BoltCategory] = {
    c.name: c
    for c in (
        BoltCategory("M4x20", 0.004, 0.020, 0.007, 0.0028),
        BoltCategory("M6x30", 0.006, 0.030, 0.010, 0.0040),
        BoltCategory("M8x40", 0.008, 0.040, 0.013, 0.0053),
        BoltCategory("M10x50", 0.010, 0.050, 0.016, 0.0064),
        BoltCategory("M12x60", 0.012, 0.060, 0.018, 0.0075),
    )
}


def _ring(radius: float, z: float, n: int, phase: float = 0.0) -> np.ndarray:
    a = phase + 2 * np.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)])


def _stitch(a0: int, b0: int, n: int) -> list[int]:
    """Triangles joining ring a (n vertices from a0) to ring b, outward facing."""
    tris = []
    for i in range(n):
        j = (i + 1) % n
        tris += [a0 + i, a0 + j, b0 + j, a0 + i, b0 + j, b0 + i]
    return tris


def _cap(centre: int, r0: int, n: int, up: bool) -> list[int]:
    tris = []
    for i in range(n):
        j = (i + 1) % n
        tris += [centre, r0 + i, r0 + j] if up else [centre, r0 + j, r0 + i]
    return tris


def visual_mesh(c: BoltCategory, segments: int = 24) -> tuple[np.ndarray, list[int]]:
    """Vertices (N, 3) and triangle indices of a threaded-looking bolt."""
    verts: list[np.ndarray] = []
    idx: list[int] = []

    def add(points: np.ndarray) -> int:
        start = sum(len(v) for v in verts)
        verts.append(points)
        return start

    # Hex head: two hexagon rings and caps.
    r_head = c.head_ac_m / 2
    h0 = add(_ring(r_head, -c.head_height_m, 6, math.pi / 6))
    h1 = add(_ring(r_head, 0.0, 6, math.pi / 6))
    bottom = add(np.array([[0.0, 0.0, -c.head_height_m]]))
    idx += _stitch(h0, h1, 6) + _cap(bottom, h0, 6, up=False)
    # Shank: rings alternating between the major and the minor thread radius.
    r = c.diameter_m / 2
    pitch = max(0.0007, 0.15 * c.diameter_m)
    n_rings = max(2, int(c.length_m / (pitch / 2)) + 1)
    zs = np.linspace(0.0, c.length_m, n_rings)
    prev = add(_ring(r, 0.0, segments))
    idx += _cap(add(np.array([[0.0, 0.0, 0.0]])), h1, 6, up=True)  # head top
    for k, z in enumerate(zs[1:], start=1):
        radius = r if k % 2 == 0 else r * 0.88
        ring = add(_ring(radius, float(z), segments, phase=0.3 * k))
        idx += _stitch(prev, ring, segments)
        prev = ring
    tip = add(np.array([[0.0, 0.0, c.length_m]]))
    idx += _cap(tip, prev, segments, up=True)
    return np.concatenate(verts), idx


def grasp_point_local(c: BoltCategory) -> np.ndarray:
    """The mid-shank grasp point in the bolt frame (seed 001 §3.2.2)."""
    return np.array([0.0, 0.0, c.length_m / 2])


def resting_height(c: BoltCategory, upright: bool) -> float:
    """Height of the bolt frame origin above the table when it rests (approximate;
    physics settles it)."""
    if upright:
        return c.head_height_m
    return c.head_ac_m / 2
