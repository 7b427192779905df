"""Where a bolt's shank axis is, from the depth points a camera sees of it (seed 001 §3.2.2's
mid-shank grasp point).

A camera sees only the side of a shank that faces it, so the mean, or the footprint, of its
points lies towards the camera, by up to a radius: about a millimetre for these bolts, as much as
the grasp-point error allowed. The shank's diameter is known once the category is, so the axis is
found by fitting a circle of that radius to the visible surface: across the shank of a lying bolt
(lateral offset and height, near the grasp point), or around the side wall of a standing one.
"""

from __future__ import annotations

import math

import numpy as np

MIN_POINTS = 8  # fewer surface points than this: keep the starting guess
# Points farther than this from the circle do not pull it: about 3σ of the stereo depth noise
# at the survey range (σ_z = k·z², 0.65 mm at 0.5 m), so a touching neighbour's or a part's
# surface in the same region is left out.
OUTLIER_M = 0.002


def circle_of_radius(points: np.ndarray, radius: float, start: np.ndarray, iterations: int = 15) -> np.ndarray:
    """The centre of the circle of `radius` nearest to the 2D `points` (N, 2), least squares on
    |p − c| − r over the points within OUTLIER_M of the current circle, by Gauss-Newton from
    `start`. The start is kept where the fit would move more than a radius from it (the
    one-sided view shifts the start by less than that, so such a fit has found something else)
    or too few points are near the circle."""
    start = np.asarray(start, dtype=float)
    c = start.copy()
    if len(points) < MIN_POINTS:
        return c
    for _ in range(iterations):
        d = points - c
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        residual = dist - radius
        inlier = np.abs(residual) <= OUTLIER_M
        if inlier.sum() < MIN_POINTS:
            return start.copy()
        J = -d[inlier] / dist[inlier, None]  # ∂(|p − c| − r)/∂c
        step, *_ = np.linalg.lstsq(J, -residual[inlier], rcond=None)
        c = c + step
        if np.linalg.norm(c - start) > radius:
            return start.copy()
        if np.linalg.norm(step) < 1e-6:
            break
    return c


def lying_grasp(
    points: np.ndarray,
    table_z: float,
    centre_xy: np.ndarray,
    psi: float,
    sizes: tuple[float, float, float, float],
) -> np.ndarray:
    """Mid-shank of a lying bolt of `sizes` (shank d, length L, head height k, across flats s):
    along the axis, k/2 from the footprint's centre away from the head (the footprint spans head
    and shank; the head is its taller end, by (s − d)/2; where the two ends differ by less than
    half that, they are not told apart and the centre is kept); across it and in height, the
    centre of the shank's circle fitted to the points within a quarter-length of there (the shank
    slopes down to its tip: a short stretch is nearly level)."""
    shank_d, length, head_k, across_flats = sizes
    u = np.array([math.cos(psi), math.sin(psi)])
    n = np.array([-u[1], u[0]])
    rel = points[:, :2] - centre_xy
    t, s, h = rel @ u, rel @ n, points[:, 2] - table_z
    lo, hi = np.percentile(t, [20.0, 80.0])
    low_end, high_end = h[t <= lo], h[t >= hi]
    if len(low_end) < 3 or len(high_end) < 3:
        return np.array([*centre_xy, table_z + 0.5 * float(h.max())])
    taller = float(np.percentile(low_end, 90) - np.percentile(high_end, 90))
    to_tip = float(np.sign(taller)) if abs(taller) >= (across_flats - shank_d) / 4.0 else 0.0
    t_grasp = to_tip * head_k / 2.0
    near = np.abs(t - t_grasp) <= 0.25 * length
    if near.any():  # the shank's own stretch: within a diameter of the footprint's centre line
        near &= np.abs(s - np.median(s[near])) <= shank_d
    start = np.array([0.0, float(np.median(h[near])) - shank_d / 2.0 if near.any() else shank_d / 2.0])
    s_c, z_c = circle_of_radius(np.column_stack([s[near], h[near]]), shank_d / 2.0, start)
    xy = centre_xy + t_grasp * u + s_c * n
    return np.array([xy[0], xy[1], table_z + z_c])


def upright_axis_xy(points: np.ndarray, table_z: float, height: float, shank_d: float | None) -> np.ndarray:
    """Where a standing part's axis is: the mean of its highest fifth of points (its top, and the
    top of the side that faces the camera) and, for a bolt (its shank diameter known), from there
    the circle of that diameter fitted to its side wall between its head and its top."""
    h = points[:, 2] - table_z
    start = points[h >= np.percentile(h, 80), :2].mean(axis=0)
    if shank_d is None:
        return np.asarray(start)
    wall = points[(h >= 0.3 * height) & (h <= height - 0.003)]
    return circle_of_radius(wall[:, :2], shank_d / 2.0, start)
