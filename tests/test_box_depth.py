"""From a detector's box to a grasp point: back-projection, ψ, placement, and depth holes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pickfsm.perception.box_depth import BoxDepthParams, BoxDepthPoseEstimator
from pickfsm.types import Detection, Frame

K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
CAM_Z = 0.5
# The camera 0.5 m above (0.5, 0, 0), looking straight down: x_cam = x_base, y_cam = -y_base.
T_BASE_CAM = np.array([[1.0, 0, 0, 0.5], [0, -1.0, 0, 0.0], [0, 0, -1.0, CAM_Z], [0, 0, 0, 1.0]])


def plane_xy(z: float) -> np.ndarray:
    """The point (x, y) of the plane at height z that every pixel sees, (480, 640, 2)."""
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    xc, yc = (u - K[0, 2]) / K[0, 0] * (CAM_Z - z), (v - K[1, 2]) / K[1, 1] * (CAM_Z - z)
    return np.stack([0.5 + xc, -yc], axis=-1)


def lying_bolt_frame(centre: tuple[float, float], psi: float, length: float, width: float, height: float):
    """A frame of a flat table with one box-shaped bolt on it (its top face seen); its mask and box."""
    xy = plane_xy(height) - np.array(centre)
    along = xy[..., 0] * math.cos(psi) + xy[..., 1] * math.sin(psi)
    across = -xy[..., 0] * math.sin(psi) + xy[..., 1] * math.cos(psi)
    mask = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
    depth = np.full((480, 640), CAM_Z, np.float32)
    depth[mask] = CAM_Z - height
    rgb = np.full((480, 640, 3), 90, np.uint8)
    rgb[mask] = (200, 200, 205)
    ys, xs = np.nonzero(mask)
    box = (float(xs.min()) - 1, float(ys.min()) - 1, float(xs.max() - xs.min()) + 3, float(ys.max() - ys.min()) + 3)
    return rgb, depth, mask, box


def frame(rgb: np.ndarray, depth: np.ndarray) -> Frame:
    return Frame(rgb=rgb, depth=depth, K=K, T_base_cam=T_BASE_CAM, stamp=0.0)


M8_LYING = dict(length=0.0453, width=0.015, height=0.013)  # M8x40 lying: L + k long, s high


def bolt_frame(head_xy: tuple[float, float], psi: float, d: float, length: float, k: float, s: float):
    """A frame of a lying bolt seen from straight above: a head k long and s wide and high, and a
    cylindrical shank of diameter d and `length` with its axis at s/2, along ψ from the head's
    bearing face at `head_xy`; and its box."""
    u = np.array([math.cos(psi), math.sin(psi)])
    height = np.zeros((480, 640))
    for _ in range(3):  # each pixel's ray meets the surface where its height is: refine twice
        xy = plane_xy_each(height) - np.array(head_xy)
        along, across = xy @ u, xy @ np.array([-u[1], u[0]])
        head = (along >= -k) & (along <= 0.0) & (np.abs(across) <= s / 2)
        shank = (along > 0.0) & (along <= length) & (np.abs(across) < d / 2)
        height = np.where(head, s, 0.0)
        height = np.where(shank, s / 2 + np.sqrt(np.maximum(d * d / 4 - across**2, 0.0)), height)
    mask = height > 0
    depth = (CAM_Z - height).astype(np.float32)
    rgb = np.full((480, 640, 3), 90, np.uint8)
    rgb[mask] = (200, 200, 205)
    ys, xs = np.nonzero(mask)
    box = (float(xs.min()) - 1, float(ys.min()) - 1, float(xs.max() - xs.min()) + 3, float(ys.max() - ys.min()) + 3)
    return rgb, depth, box


def plane_xy_each(z: np.ndarray) -> np.ndarray:
    """The point (x, y) each pixel sees at its own height z (480, 640)."""
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    xc, yc = (u - K[0, 2]) / K[0, 0] * (CAM_Z - z), (v - K[1, 2]) / K[1, 1] * (CAM_Z - z)
    return np.stack([0.5 + xc, -yc], axis=-1)


M8 = dict(d=0.008, length=0.040, k=0.0053, s=0.013)


@pytest.mark.parametrize("psi", [0.5, -2.2])
def test_a_lying_bolt_back_projects_to_its_mid_shank_point_and_axis(psi: float) -> None:
    # The head towards −ψ or +ψ in the image: the grasp point is mid-shank either way, k/2 off
    # the footprint's centre away from the head, at the shank's axis height.
    head = np.array([0.50, 0.02])
    u = np.array([math.cos(psi), math.sin(psi)])
    mid_shank = head + 0.020 * u
    rgb, depth, box = bolt_frame(tuple(head), psi, **M8)
    est = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False))
    (c,) = est.estimate(frame(rgb, depth), [Detection("M8x40", 0.9, box)])
    assert not c.upright and c.category == "M8x40"
    assert np.linalg.norm(c.position_base[:2] - mid_shank) < 0.001
    assert c.position_base[2] == pytest.approx(0.013 / 2, abs=0.0008)
    # ψ is the minimum-area rectangle's (seed 001 §3.2.2): around a headed footprint it may lean
    # by up to the head's overhang over the length, atan(((s − d)/2) / (L + k)) = 3.2° here.
    lean = math.atan((0.013 - 0.008) / 2 / 0.0453)
    assert abs(math.remainder(c.psi_rad - psi, math.pi)) < lean + math.radians(1)
    assert c.size_m[0] == pytest.approx(0.0453, abs=0.002)
    # The second point of a two-point grasp lies on the axis.
    p2 = c.axis_point(0.01)
    assert min(np.linalg.norm(p2[:2] - (mid_shank + sign * 0.01 * u)) for sign in (1, -1)) < 0.0015


def test_a_lying_part_whose_ends_look_alike_is_grasped_at_its_centre() -> None:
    # A box-shaped part labelled M8x40: no taller end, so no head to shift away from.
    rgb, depth, _, box = lying_bolt_frame((0.52, 0.03), 0.5, **M8_LYING)
    (c,) = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False)).estimate(
        frame(rgb, depth), [Detection("M8x40", 0.9, box)]
    )
    assert np.linalg.norm(c.position_base[:2] - [0.52, 0.03]) < 0.001


def test_an_upright_bolt_is_told_from_a_lying_one_by_its_height() -> None:
    # An M8x40 standing on its head: a small footprint, 45 mm tall.
    rgb, depth, _, box = lying_bolt_frame((0.48, -0.02), 0.0, length=0.015, width=0.015, height=0.0453)
    (c,) = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False)).estimate(
        frame(rgb, depth), [Detection("M8x40", 0.9, box)]
    )
    assert c.upright and c.psi_rad == 0.0
    assert np.linalg.norm(c.position_base[:2] - [0.48, -0.02]) < 0.0015
    assert 0.01 < c.position_base[2] < 0.0453


def test_a_box_whose_depth_is_all_holes_gives_no_point_and_says_why() -> None:
    rgb, depth, mask, box = lying_bolt_frame((0.52, 0.03), 0.5, **M8_LYING)
    depth[mask] = np.nan  # specular metal: the stereo camera measured nothing on the bolt
    est = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False))
    assert est.estimate(frame(rgb, depth), [Detection("M8x40", 0.9, box)]) == []
    ((det, why),) = est.rejections
    assert det.label == "M8x40" and why == "no valid depth"


@pytest.mark.parametrize("holes", [0.3, 0.7, 0.9])
def test_depth_holes_never_move_the_point(holes: float) -> None:
    rgb, depth, mask, box = lying_bolt_frame((0.52, 0.03), -0.8, **M8_LYING)
    rng = np.random.default_rng(1)
    ys, xs = np.nonzero(mask)
    drop = rng.random(len(ys)) < holes
    depth[ys[drop], xs[drop]] = np.nan
    est = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False))
    found = est.estimate(frame(rgb, depth), [Detection("M8x40", 0.9, box)])
    for c in found:  # a point, if any, is where the bolt is
        assert np.linalg.norm(c.position_base[:2] - [0.52, 0.03]) < 0.003
        assert 0 < c.position_base[2] < 0.013
    assert found or est.rejections


def test_a_neighbour_reaching_into_the_box_is_not_the_bolt() -> None:
    rgb, depth, _, box = lying_bolt_frame((0.52, 0.03), 0.0, **M8_LYING)
    rgb2, depth2, mask2, _ = lying_bolt_frame((0.52, 0.052), 0.0, length=0.02, width=0.006, height=0.006)
    depth[mask2], rgb[mask2] = depth2[mask2], rgb2[mask2]  # a small bolt 4 mm beside it, apart
    (c,) = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False)).estimate(
        frame(rgb, depth), [Detection("M8x40", 0.9, (box[0], box[1] - 12, box[2], box[3] + 12))]
    )
    assert np.linalg.norm(c.position_base[:2] - [0.52, 0.03]) < 0.0015


def test_a_label_that_depth_contradicts_is_overruled_by_the_metric_size() -> None:
    # Seen from nearer than in training, an M4x20 looks like an M8x40 in the image; its depth says
    # 22.8 mm long and 7 mm high, which only M4x20 fits.
    rgb, depth, _, box = lying_bolt_frame((0.52, 0.03), 0.3, length=0.0228, width=0.0081, height=0.007)
    (c,) = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False)).estimate(
        frame(rgb, depth), [Detection("M8x40", 0.9, box)]
    )
    assert c.category == "M4x20" and c.detection.label == "M8x40"
    # A label the sizes agree with is kept.
    rgb, depth, _, box = lying_bolt_frame((0.52, 0.03), 0.3, **M8_LYING)
    (c,) = BoxDepthPoseEstimator(BoxDepthParams(self_filter=False)).estimate(
        frame(rgb, depth), [Detection("M8x40", 0.9, box)]
    )
    assert c.category == "M8x40"
