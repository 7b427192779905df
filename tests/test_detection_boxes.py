"""Box geometry of the detector: IoU, GIoU, DIoU, CIoU, the seed's WD-IoU loss and ω, and greedy NMS."""

from __future__ import annotations

import math

import pytest
import torch

from pickfsm.detection.boxes import (
    IoUKind,
    batched_nms,
    bbox_iou,
    box_area,
    box_iou,
    nms,
    scale_weight,
    wd_iou_loss,
    xywh_to_xyxy,
    xyxy_to_xywh,
)


def t(*values: float) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


# Two 2×2 boxes overlapping in a 1×1 square.
A, B = t(0, 0, 2, 2), t(1, 1, 3, 3)
# intersection 1, union 4 + 4 − 1 = 7: IoU = 1/7
IOU_AB = 1 / 7
# enclosing box (0, 0, 3, 3): area C = 9, squared diagonal c² = 3² + 3² = 18
# centres (1, 1) and (2, 2): ρ² = 1² + 1² = 2
GIOU_AB = 1 / 7 - (9 - 7) / 9
DIOU_AB = 1 / 7 - 2 / 18


def test_xywh_round_trip() -> None:
    xywh = t(5, 6, 4, 2)
    assert xywh_to_xyxy(xywh).tolist() == [3, 5, 7, 7]
    assert xyxy_to_xywh(xywh_to_xyxy(xywh)).tolist() == [5, 6, 4, 2]
    assert box_area(t(3, 5, 7, 7)).item() == 8


@pytest.mark.parametrize(("kind", "expected"), [("iou", IOU_AB), ("giou", GIOU_AB), ("diou", DIOU_AB)])
def test_iou_variants_by_hand(kind: IoUKind, expected: float) -> None:
    assert bbox_iou(A, B, kind).item() == pytest.approx(expected, rel=1e-6)
    assert bbox_iou(B, A, kind).item() == pytest.approx(expected, rel=1e-6)


def test_ciou_equals_diou_for_equal_aspect_ratios() -> None:
    # Both boxes are squares: v = 4/π²·(atan 1 − atan 1)² = 0, so CIoU = DIoU.
    assert bbox_iou(A, B, "ciou").item() == pytest.approx(DIOU_AB, rel=1e-6)


def test_ciou_by_hand_with_an_aspect_penalty() -> None:
    pred, target = t(0, 0, 4, 2), t(0, 0, 2, 2)
    iou = 4 / 8  # intersection 2×2 = 4, union 8 + 4 − 4 = 8
    rho2 = 1.0  # centres (2, 1) and (1, 1)
    c2 = 4**2 + 2**2  # enclosing box (0, 0, 4, 2)
    v = 4 / math.pi**2 * (math.atan(2 / 2) - math.atan(4 / 2)) ** 2
    alpha = v / (1 - iou + v)
    expected = iou - rho2 / c2 - alpha * v
    assert bbox_iou(pred, target, "ciou").item() == pytest.approx(expected, rel=1e-6)
    assert bbox_iou(pred, target, "ciou").item() < bbox_iou(pred, target, "diou").item()


def test_identical_and_disjoint_boxes() -> None:
    for kind in ("iou", "giou", "diou", "ciou"):
        assert bbox_iou(A, A, kind).item() == pytest.approx(1.0, abs=1e-6)
    far = t(10, 0, 12, 2)
    assert bbox_iou(A, far).item() == 0.0
    # GIoU of disjoint boxes: enclosing (0, 0, 12, 2) area 24, union 8: 0 − 16/24
    assert bbox_iou(A, far, "giou").item() == pytest.approx(-16 / 24, rel=1e-6)


def test_scale_weight_by_hand_and_larger_for_smaller_boxes() -> None:
    # ω = 1 + μ·exp(−A/Ā): A = 4, Ā = 4, μ = 1 → 1 + e⁻¹; A = 1 → 1 + e^(−1/4)
    w = scale_weight(t(4.0, 1.0, 16.0), 4.0, 1.0)
    assert w.tolist() == pytest.approx([1 + math.exp(-1), 1 + math.exp(-0.25), 1 + math.exp(-4)], rel=1e-7)
    assert w[1] > w[0] > w[2]
    assert scale_weight(t(4.0), 4.0, 0.0).item() == 1.0


def test_wd_iou_loss_by_hand() -> None:
    # target B has area 4; Ā = 4, μ = 1 → ω = 1 + e⁻¹; L = 1 − 1/7 + ω·2/18
    expected = 1 - IOU_AB + (1 + math.exp(-1)) * 2 / 18
    assert wd_iou_loss(A, B, mean_area=4.0, mu=1.0).item() == pytest.approx(expected, rel=1e-6)
    # μ = 2, Ā = 8: ω = 1 + 2·exp(−1/2)
    expected = 1 - IOU_AB + (1 + 2 * math.exp(-0.5)) * 2 / 18
    assert wd_iou_loss(A, B, mean_area=8.0, mu=2.0).item() == pytest.approx(expected, rel=1e-6)


def test_wd_iou_with_mu_zero_is_exactly_the_diou_loss() -> None:
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(200, 2, generator=g) * 50
    pred = torch.cat((xy, xy + 1 + torch.rand(200, 2, generator=g) * 20), 1)
    xy = torch.rand(200, 2, generator=g) * 50
    target = torch.cat((xy, xy + 1 + torch.rand(200, 2, generator=g) * 20), 1)
    assert torch.equal(wd_iou_loss(pred, target, mean_area=100.0, mu=0.0), 1 - bbox_iou(pred, target, "diou"))


def test_wd_iou_penalises_a_small_targets_centre_offset_more() -> None:
    # The same relative offset (a quarter of the size) on a small and on a large box: the IoU and
    # ρ²/c² terms are scale-free and equal, so only ω differs, larger for the small one.
    small_t, large_t = t(0, 0, 4, 4), t(0, 0, 40, 40)
    small_p, large_p = t(1, 1, 5, 5), t(10, 10, 50, 50)
    small = wd_iou_loss(small_p, small_t, mean_area=400.0, mu=1.0)
    large = wd_iou_loss(large_p, large_t, mean_area=400.0, mu=1.0)
    assert 1 - bbox_iou(small_p, small_t, "diou") == pytest.approx((1 - bbox_iou(large_p, large_t, "diou")).item())
    assert small.item() > large.item()


def test_bbox_iou_broadcasts_and_box_iou_matches_it_pairwise() -> None:
    g = torch.Generator().manual_seed(1)
    xy = torch.rand(7, 2, generator=g) * 10
    a = torch.cat((xy, xy + torch.rand(7, 2, generator=g) * 10), 1)
    xy = torch.rand(5, 2, generator=g) * 10
    b = torch.cat((xy, xy + torch.rand(5, 2, generator=g) * 10), 1)
    pairwise = box_iou(a, b)
    assert pairwise.shape == (7, 5)
    for i in range(7):
        for j in range(5):
            assert pairwise[i, j].item() == pytest.approx(bbox_iou(a[i], b[j]).item(), abs=1e-6)
    assert (pairwise >= 0).all() and (pairwise <= 1).all() and (pairwise > 0).any()


def test_ciou_has_a_gradient_towards_the_target() -> None:
    target = t(0, 0, 2, 2)
    pred = t(1, 1, 3, 3).requires_grad_(True)
    (1 - bbox_iou(pred, target, "ciou")).backward()
    assert pred.grad is not None
    # Moving the box towards the target (down-left) lowers the loss: the gradient points up-right.
    assert (pred.grad > 0).all()


def test_nms_suppresses_overlaps_keeps_disjoint_and_orders_by_score() -> None:
    boxes = torch.tensor([[20, 20, 30, 30], [1, 1, 11, 11], [0, 0, 10, 10], [50, 50, 60, 60]], dtype=torch.float32)
    scores = torch.tensor([0.7, 0.8, 0.9, 0.75])
    # box 1 overlaps box 2 with IoU 81/119 ≈ 0.68 > 0.5 and scores lower: suppressed
    assert nms(boxes, scores, 0.5).tolist() == [2, 3, 0]
    # at a threshold above 0.68 nothing is suppressed
    assert nms(boxes, scores, 0.7).tolist() == [2, 1, 3, 0]


def test_nms_is_greedy_not_transitive() -> None:
    # a–b and b–c overlap with IoU 60/140 ≈ 0.43, a–c only 20/180 ≈ 0.11. a suppresses b at 0.4;
    # c is kept because the only box over the threshold with it (b) was itself suppressed.
    boxes = torch.tensor([[0, 0, 10, 10], [4, 0, 14, 10], [8, 0, 18, 10]], dtype=torch.float32)
    scores = torch.tensor([0.9, 0.8, 0.7])
    assert nms(boxes, scores, 0.4).tolist() == [0, 2]
    # the same with a disjoint box kept in between: the suppressed b must not suppress c later on
    boxes = torch.tensor([[0, 0, 10, 10], [4, 0, 14, 10], [30, 0, 40, 10], [8, 0, 18, 10]], dtype=torch.float32)
    scores = torch.tensor([0.9, 0.8, 0.7, 0.6])
    assert nms(boxes, scores, 0.4).tolist() == [0, 2, 3]


def test_nms_identical_boxes_equal_scores_keep_one() -> None:
    boxes = torch.tensor([[0, 0, 10, 10]] * 3, dtype=torch.float32)
    assert nms(boxes, torch.tensor([0.5, 0.5, 0.5]), 0.5).tolist() == [0]


def test_nms_empty() -> None:
    assert nms(torch.zeros(0, 4), torch.zeros(0), 0.5).tolist() == []
    assert batched_nms(torch.zeros(0, 4), torch.zeros(0), torch.zeros(0, dtype=torch.long), 0.5).tolist() == []


def test_batched_nms_keeps_overlapping_boxes_of_different_classes() -> None:
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10], [100, 100, 110, 110]], dtype=torch.float32)
    scores = torch.tensor([0.9, 0.8, 0.7, 0.6])
    classes = torch.tensor([0, 1, 0, 1])
    # 0 and 1 overlap but differ in class: both kept; 2 is class 0's duplicate of 0: suppressed
    assert batched_nms(boxes, scores, classes, 0.5).tolist() == [0, 1, 3]
    # class-agnostic NMS would drop 1 and 2
    assert nms(boxes, scores, 0.5).tolist() == [0, 3]


def test_nms_of_many_boxes_is_quick() -> None:
    import time

    g = torch.Generator().manual_seed(2)
    xy = torch.rand(2000, 2, generator=g) * 600
    boxes = torch.cat((xy, xy + 10 + torch.rand(2000, 2, generator=g) * 40), 1)
    scores = torch.rand(2000, generator=g)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # CPU time on one thread: wall time on a shared machine measures the neighbours
    try:
        start = time.thread_time()
        keep = nms(boxes, scores, 0.5)
        assert time.thread_time() - start < 0.5
    finally:
        torch.set_num_threads(threads)
    kept = boxes[keep]
    over = box_iou(kept, kept) > 0.5
    assert not (over & ~torch.eye(len(keep), dtype=torch.bool)).any()  # no two kept boxes overlap
    assert (scores[keep][:-1] >= scores[keep][1:]).all()
