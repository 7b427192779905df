"""The shank's axis from the side of it the camera sees: circle fits of known radius."""

from __future__ import annotations

import numpy as np

from pickfsm.perception.shank_fit import circle_of_radius, upright_axis_xy


def arc(centre: tuple[float, float], r: float, a0: float, a1: float, n: int = 60) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)])


def test_a_half_circle_seen_from_one_side_gives_its_centre_not_its_mean() -> None:
    points = arc((0.5, 0.02), 0.004, np.pi / 2, 3 * np.pi / 2)  # the near half only
    rng = np.random.default_rng(0)
    noisy = points + rng.normal(0, 0.0002, points.shape)
    start = noisy.mean(axis=0)  # leans towards the seen side by ~2.5 mm
    assert np.linalg.norm(start - [0.5, 0.02]) > 0.002
    assert np.linalg.norm(circle_of_radius(noisy, 0.004, start) - [0.5, 0.02]) < 0.0003


def test_a_neighbour_touching_the_shank_does_not_pull_the_circle() -> None:
    own = arc((0.5, 0.02), 0.004, np.pi / 2, 3 * np.pi / 2)
    neighbour = arc((0.5 - 0.0085, 0.02), 0.004, -np.pi / 2, np.pi / 2, 40)  # 0.5 mm apart
    c = circle_of_radius(np.vstack([own, neighbour]), 0.004, np.array([0.499, 0.02]))
    assert np.linalg.norm(c - [0.5, 0.02]) < 0.0005


def test_too_few_points_or_a_fit_that_runs_off_keep_the_start() -> None:
    start = np.array([0.5, 0.0])
    assert np.array_equal(circle_of_radius(arc((0.5, 0.0), 0.004, 0, 1, 5), 0.004, start), start)
    # Points of a circle 10 mm away: a fit would move more than a radius, so it is refused.
    far = arc((0.51, 0.0), 0.004, 0, 2 * np.pi)
    assert np.array_equal(circle_of_radius(far, 0.004, start), start)


def test_a_standing_shank_is_found_from_its_wall_and_top() -> None:
    # A vertical shank 8 mm wide, 40 mm tall, seen from −x: its top face and its near wall.
    rng = np.random.default_rng(1)
    top = np.column_stack([0.45 + rng.uniform(-0.004, 0.004, 200), -0.05 + rng.uniform(-0.004, 0.004, 200)])
    top = top[np.linalg.norm(top - [0.45, -0.05], axis=1) <= 0.004]
    wall_xy = arc((0.45, -0.05), 0.004, np.pi / 2, 3 * np.pi / 2, 40)
    wall = np.column_stack([np.repeat(wall_xy, 8, axis=0), np.tile(np.linspace(0.015, 0.038, 8), 40)])
    points = np.vstack([np.column_stack([top, np.full(len(top), 0.040)]), wall])
    xy = upright_axis_xy(points, 0.0, 0.040, 0.008)
    assert np.linalg.norm(xy - [0.45, -0.05]) < 0.0003
