"""The detector's training targets and loss: task-aligned assignment, anchors, DFL and `DetectionLoss`."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Literal

import pytest
import torch

from pickfsm.detection.assign import Assignment, TaskAlignedAssigner, _widened
from pickfsm.detection.boxes import bbox_iou
from pickfsm.detection.loss import (
    DetectionLoss,
    DFLDecode,
    bbox_to_dist,
    dist_to_bbox,
    distribution_focal_loss,
    make_anchors,
    padded_targets,
)

# --- the assigner ---------------------------------------------------------------------------------

GT0 = [0.0, 0.0, 40.0, 40.0]
GT1 = [20.0, 20.0, 60.0, 60.0]


def assign(
    assigner: TaskAlignedAssigner,
    scores: Sequence[Sequence[float]],
    boxes: Sequence[Sequence[float]],
    points: Sequence[Sequence[float]],
    gts: Sequence[Sequence[float]],
    labels: Sequence[int],
) -> Assignment:
    """One image: the assigner on plain lists."""
    g = len(gts)
    return assigner(
        torch.tensor([scores]),
        torch.tensor([boxes]),
        torch.tensor(points),
        torch.tensor(labels, dtype=torch.long).reshape(1, g, 1),
        torch.tensor(gts).reshape(1, g, 4),
        torch.ones(1, g, 1),
    )


def test_assigner_picks_the_top_k_aligned_anchors_inside_the_gt() -> None:
    # Anchors 0..3 lie inside GT0, 4 and 5 outside. Every prediction is GT0 itself (u = 1), so the
    # alignment t = s^0.5 ranks by the class-0 score: of the inside anchors, 1 (0.9) and 2 (0.6) are the
    # top 2. The outside anchors score highest (0.99) and must not be picked; the class-1 scores (0.95)
    # must not be read for a class-0 gt.
    points = [[5, 5], [15, 15], [25, 25], [35, 35], [50, 50], [45, 20]]
    class0 = [0.2, 0.9, 0.6, 0.3, 0.99, 0.99]
    out = assign(TaskAlignedAssigner(topk=2), [[s, 0.95] for s in class0], [GT0] * 6, points, [GT0], [0])
    assert out.fg_mask[0].tolist() == [False, True, True, False, False, False]
    assert out.gt_index[0].tolist() == [-1, 0, 0, -1, -1, -1]
    assert out.labels[0].tolist() == [2, 0, 0, 2, 2, 2]  # background is class C = 2
    assert out.bboxes[0, 1].tolist() == GT0 and out.bboxes[0, 2].tolist() == GT0
    assert out.bboxes[0, 0].tolist() == [0, 0, 0, 0]
    # t̂ = t · max_u / max_t: the best anchor gets max_u = 1, the other sqrt(0.6)/sqrt(0.9)
    assert out.scores[0, 1].tolist() == pytest.approx([1.0, 0.0], abs=1e-6)
    assert out.scores[0, 2].tolist() == pytest.approx([math.sqrt(0.6 / 0.9), 0.0], abs=1e-6)
    assert out.scores[0, [0, 3, 4, 5]].abs().sum().item() == 0.0


def test_a_box_thinner_than_the_stride_still_gets_an_anchor() -> None:
    # A 3 px wide box between two anchor columns (x = 4 and 12, stride 8): no centre lies inside it,
    # so unwidened it would never be a training target; widened to 8 px about its centre (x 3..11)
    # it holds the column at x = 4.
    thin = [5.5, 0.0, 8.5, 24.0]
    points = [[4, 4], [12, 4], [4, 12], [12, 12], [4, 20], [12, 20]]
    scores = [[0.5]] * 6
    out = assign(TaskAlignedAssigner(topk=10, min_size=0.0), scores, [thin] * 6, points, [thin], [0])
    assert not out.fg_mask.any()
    out = assign(TaskAlignedAssigner(topk=10), scores, [thin] * 6, points, [thin], [0])
    assert out.fg_mask[0].tolist() == [True, False, True, False, True, False]
    # Only the candidate test is widened: the targets are the box itself, and a wide box is unchanged.
    assert out.bboxes[0, 0].tolist() == thin
    assert _widened(torch.tensor([GT0]), 8.0).tolist() == [GT0]


def test_assigner_takes_every_candidate_when_k_exceeds_them() -> None:
    points = [[5, 5], [15, 15], [25, 25], [35, 35], [50, 50], [45, 20]]
    out = assign(TaskAlignedAssigner(topk=10), [[0.5, 0.5]] * 6, [GT0] * 6, points, [GT0], [0])
    assert out.fg_mask[0].tolist() == [True, True, True, True, False, False]


def test_assigner_never_lets_an_outside_anchor_take_a_top_k_place() -> None:
    # No prediction overlaps the gt (u = 0), so every alignment is 0, inside or out. The top 4 must
    # still be the four inside anchors, not any of the 20 outside ones (a top-k over tied zeros picks
    # in an order torch leaves unspecified).
    points = [[5, 5], [15, 15], [25, 25], [35, 35]] + [[50 + 3 * i, 50] for i in range(20)]
    far = [100.0, 100.0, 110.0, 110.0]
    out = assign(TaskAlignedAssigner(topk=4), [[0.5, 0.5]] * 24, [far] * 24, points, [GT0], [0])
    assert out.fg_mask[0].tolist() == [True] * 4 + [False] * 20
    assert out.scores.abs().sum().item() == 0.0  # t = 0: positives, but with no score to learn


def test_assigner_gives_an_anchor_in_two_gts_to_the_higher_iou_one() -> None:
    # Anchors 1 and 3 lie inside both GT0 and GT1 (their overlap is 20..40). Anchor 1 predicts
    # (21, 21, 59, 59): IoU 38²/40² ≈ 0.90 with GT1, 19²/(1600 + 1444 − 361) ≈ 0.13 with GT0.
    # Anchor 3 predicts (1, 1, 39, 39): the other way round. With topk = 10 both gts choose both.
    points = [[10, 10], [30, 30], [50, 50], [32, 32]]
    boxes = [GT0, [21.0, 21.0, 59.0, 59.0], GT1, [1.0, 1.0, 39.0, 39.0]]
    kinds: tuple[Literal["iou", "ciou"], ...] = ("iou", "ciou")
    for kind in kinds:
        assigner = TaskAlignedAssigner(topk=10, iou_kind=kind)
        out = assign(assigner, [[0.5, 0.5]] * 4, boxes, points, [GT0, GT1], [0, 1])
        assert out.fg_mask[0].tolist() == [True, True, True, True]
        assert out.gt_index[0].tolist() == [0, 1, 1, 0]
        assert out.labels[0].tolist() == [0, 1, 1, 0]
        assert out.bboxes[0, 1].tolist() == GT1 and out.bboxes[0, 3].tolist() == GT0
        # the soft target sits at the assigned gt's class only
        assert out.scores[0, 1, 0].item() == 0.0 and out.scores[0, 1, 1].item() > 0.0
        assert out.scores[0, 3, 1].item() == 0.0 and out.scores[0, 3, 0].item() > 0.0


def test_assigner_prefers_the_better_box_at_equal_scores() -> None:
    # Equal scores: the alignment ranks by u^6. Anchor 0 predicts the gt exactly, anchor 1 a box
    # shifted by 10 px (IoU 30·40/(1600+1600−1200) = 0.6), anchor 2 by 20 px (IoU 1/3): top 1 is anchor 0.
    points = [[20, 20], [15, 20], [25, 20]]
    boxes = [GT0, [10.0, 0.0, 50.0, 40.0], [20.0, 0.0, 60.0, 40.0]]
    out = assign(TaskAlignedAssigner(topk=1, iou_kind="iou"), [[0.5]] * 3, boxes, points, [GT0], [0])
    assert out.fg_mask[0].tolist() == [True, False, False]
    out = assign(TaskAlignedAssigner(topk=2, iou_kind="iou"), [[0.5]] * 3, boxes, points, [GT0], [0])
    assert out.fg_mask[0].tolist() == [True, True, False]
    # t̂ of anchor 1: t₁/t₀ · max_u = (0.6^6 / 1) · 1
    assert out.scores[0, 1, 0].item() == pytest.approx(0.6**6, rel=1e-4)
    # without the exact anchor the gt's best overlap is 0.6: the best anchor's t̂ is 0.6, not 1, and
    # the other's (t₂/t₁)·0.6 = ((1/3)/0.6)^6 · 0.6
    out = assign(TaskAlignedAssigner(topk=2, iou_kind="iou"), [[0.5]] * 2, boxes[1:], points[1:], [GT0], [0])
    assert out.scores[0, :, 0].tolist() == pytest.approx([0.6, (1 / 3 / 0.6) ** 6 * 0.6], rel=1e-4)


def test_assigner_without_gts_is_all_background() -> None:
    b, a, c = 2, 5, 3
    scores, boxes, points = torch.rand(b, a, c), torch.rand(b, a, 4) * 10, torch.rand(a, 2) * 10
    empty = TaskAlignedAssigner()(
        scores, boxes, points, torch.zeros(b, 0, 1, dtype=torch.long), torch.zeros(b, 0, 4), torch.zeros(b, 0, 1)
    )
    assert not empty.fg_mask.any() and empty.scores.abs().sum() == 0
    assert (empty.labels == c).all() and (empty.gt_index == -1).all() and empty.bboxes.shape == (b, a, 4)
    # gts that are all padding (mask 0) are ignored, even when anchors lie inside them
    padded = TaskAlignedAssigner()(
        scores,
        boxes,
        points,
        torch.zeros(b, 2, 1, dtype=torch.long),
        torch.tensor([[0, 0, 10, 10.0]]).expand(b, 2, 4),
        torch.zeros(b, 2, 1),
    )
    assert not padded.fg_mask.any() and padded.scores.abs().sum() == 0


# --- anchors, distances, DFL ----------------------------------------------------------------------


def test_make_anchors_counts_positions_and_strides() -> None:
    points, strides = make_anchors([(2, 3), (1, 1)], [8, 16])
    assert points.shape == (7, 2) and strides.shape == (7, 1)
    # level 0, row-major: (col + 0.5)·8, (row + 0.5)·8
    assert points[:6].tolist() == [[4, 4], [12, 4], [20, 4], [4, 12], [12, 12], [20, 12]]
    assert points[6].tolist() == [8, 8]  # level 1: (0.5·16, 0.5·16)
    assert strides[:, 0].tolist() == [8] * 6 + [16]
    points, _ = make_anchors([(40, 40), (20, 20), (10, 10)], [8, 16, 32])
    assert points.shape == (2100, 2)
    # every level tiles a 320×320 image: its last anchor is half a stride from the corner
    assert points[1599].tolist() == [316, 316] and points[1999].tolist() == [312, 312]
    assert points[2099].tolist() == [304, 304]


def test_dist_and_bbox_round_trip_and_clamp() -> None:
    g = torch.Generator().manual_seed(0)
    points = torch.rand(50, 2, generator=g) * 100
    dist = torch.rand(50, 4, generator=g) * 14.9
    boxes = dist_to_bbox(dist, points)
    assert (boxes[:, 0] <= points[:, 0]).all() and (boxes[:, 3] >= points[:, 1]).all()
    assert torch.allclose(bbox_to_dist(points, boxes, reg_max=16), dist, atol=1e-4)
    # distances clamp to [0, reg_max − 1 − 0.01]: a box edge past 15 bins, an anchor outside its box
    far = bbox_to_dist(torch.tensor([[0.0, 0.0]]), torch.tensor([[-20.0, 1.0, 3.0, 30.0]]), reg_max=16)
    assert far[0].tolist() == pytest.approx([14.99, 0.0, 3.0, 14.99])


def test_dfl_decode_of_a_one_hot_distribution_is_the_bin_index() -> None:
    reg_max, anchors = 16, 3
    bins = torch.tensor([[0, 5, 15, 7], [3, 3, 3, 3], [15, 0, 1, 14]])  # (A, 4) the hot bin per side
    logits = torch.full((1, 4, reg_max, anchors), -50.0)
    for a in range(anchors):
        for side in range(4):
            logits[0, side, bins[a, side], a] = 50.0
    decode = DFLDecode(reg_max)
    out = decode(logits.reshape(1, 4 * reg_max, anchors))
    assert out.shape == (1, anchors, 4)
    assert torch.allclose(out[0], bins.float(), atol=1e-5)
    # equal logits on bins 2 and 3 only: the expectation is 2.5
    two = torch.full((1, 4 * reg_max, 1), -50.0)
    two[0, [2, 3]] = 0.0
    assert decode(two)[0, 0, 0].item() == pytest.approx(2.5, abs=1e-5)
    assert list(decode.parameters()) == [] and decode.state_dict() == {}


def test_dfl_loss_is_least_on_the_right_two_bins() -> None:
    reg_max, y = 16, 3.3  # y between bins 3 and 4: weights 0.7 and 0.3
    target = torch.full((1, 4), y)

    def loss(probs: dict[int, float]) -> torch.Tensor:
        logits = torch.full((1, 4, reg_max), -30.0)
        for b, p in probs.items():
            logits[..., b] = math.log(p)
        return distribution_focal_loss(logits.requires_grad_(True), target)

    best = loss({3: 0.7, 4: 0.3})
    # −(0.7 ln 0.7 + 0.3 ln 0.3), the entropy of the target two-bin distribution
    assert best.item() == pytest.approx(-(0.7 * math.log(0.7) + 0.3 * math.log(0.3)), rel=1e-5)
    for other in ({3: 0.5, 4: 0.5}, {3: 1.0}, {4: 1.0}, {2: 0.3, 3: 0.7}, {3: 0.6, 4: 0.3, 5: 0.1}):
        assert loss(other).item() > best.item() + 1e-3
    # and it is the minimum: the gradient there is zero
    logits = torch.full((1, 4, reg_max), -30.0)
    logits[..., 3], logits[..., 4] = math.log(0.7), math.log(0.3)
    logits.requires_grad_(True)
    distribution_focal_loss(logits, target).sum().backward()
    assert logits.grad is not None and logits.grad.abs().max().item() < 1e-6
    # an integer target puts all the weight on its bin
    one = torch.full((1, 4, reg_max), -30.0)
    one[..., 15] = 0.0
    assert distribution_focal_loss(one, torch.full((1, 4), 15.0)).item() == pytest.approx(0.0, abs=1e-6)


# --- DetectionLoss --------------------------------------------------------------------------------

NC, REG = 3, 16


def random_preds(batch: int, size: tuple[int, int], seed: int = 0, scale: float = 1.0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(batch, 4 * REG + NC, size[0] // s, size[1] // s, generator=g) * scale for s in (8, 16, 32)]


TARGETS = torch.tensor(
    [
        [0, 1, 0.5, 0.5, 0.3, 0.4],
        [0, 2, 0.2, 0.3, 0.1, 0.15],
        [1, 0, 0.7, 0.6, 0.2, 0.5],
    ]
)


def test_padded_targets_in_pixels() -> None:
    labels, boxes, mask = padded_targets(TARGETS[[2, 0, 1]], 3, (64, 96))
    assert labels.shape == (3, 2, 1) and boxes.shape == (3, 2, 4) and mask.shape == (3, 2, 1)
    assert mask[:, :, 0].tolist() == [[True, True], [True, False], [False, False]]
    assert labels[0, :, 0].tolist() == [1, 2] and labels[1, 0, 0].item() == 0
    # image 0's first box: centre (0.5·96, 0.5·64) = (48, 32), size (0.3·96, 0.4·64) = (28.8, 25.6)
    assert boxes[0, 0].tolist() == pytest.approx([33.6, 19.2, 62.4, 44.8], rel=1e-6)
    with pytest.raises(ValueError, match="batch indices"):
        padded_targets(TARGETS, 1, (64, 96))


def test_loss_on_random_predictions_is_finite_with_gradients() -> None:
    preds = [p.requires_grad_(True) for p in random_preds(2, (64, 96))]
    total, items = DetectionLoss(NC)(preds, TARGETS, (64, 96))
    assert total.shape == () and items.shape == (3,) and not items.requires_grad
    assert torch.isfinite(total) and (items > 0).all()
    assert total.item() == pytest.approx(items.sum().item() * 2, rel=1e-6)
    total.backward()
    for p in preds:
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0


def test_loss_without_targets_is_classification_only() -> None:
    preds = [p.requires_grad_(True) for p in random_preds(2, (64, 64))]
    total, items = DetectionLoss(NC)(preds, torch.zeros(0, 6), (64, 64))
    box, cls, dfl = items.tolist()
    assert box == 0.0 and dfl == 0.0 and cls > 0.0
    total.backward()
    assert preds[0].grad is not None and preds[0].grad[:, 4 * REG :].abs().sum() > 0
    assert preds[0].grad[:, : 4 * REG].abs().sum() == 0  # no box target, no box gradient


def test_loss_terms_follow_the_documented_normalisation() -> None:
    # Box logits hot at bin 2 on every side: each anchor predicts a box 2 strides out on each side,
    # so the level-0 anchors at (20, 20) and (44, 44) predict the two 32×32 targets exactly (u = 1)
    # and the target scores sum above 1: the normalisation by their sum is visible.
    preds = random_preds(1, (64, 64), seed=4, scale=0.1)
    for p in preds:
        p[:, : 4 * REG] = 0.0
        p[:, [2, REG + 2, 2 * REG + 2, 3 * REG + 2]] = 20.0
    targets = torch.tensor([[0, 0, 20 / 64, 20 / 64, 0.5, 0.5], [0, 1, 44 / 64, 44 / 64, 0.5, 0.5]])
    total, items = DetectionLoss(NC)(preds, targets, (64, 64))
    # the same terms composed from the parts
    flat = torch.cat([p.flatten(2) for p in preds], 2)
    points, strides = make_anchors([(8, 8), (4, 4), (2, 2)], [8, 16, 32])
    boxes = dist_to_bbox(DFLDecode(REG)(flat[:, : 4 * REG]) * strides, points)
    cls = flat[:, 4 * REG :].transpose(1, 2)
    a = TaskAlignedAssigner()(cls.sigmoid(), boxes, points, *padded_targets(targets, 1, (64, 64)))
    norm = a.scores.sum()
    assert norm.item() > 1.5
    bce = torch.nn.functional.binary_cross_entropy_with_logits(cls, a.scores, reduction="sum")
    fg, weight = a.fg_mask, a.scores.sum(-1)[a.fg_mask]
    box = ((1 - bbox_iou(boxes[fg], a.bboxes[fg], "ciou")) * weight).sum()
    assert items[1].item() == pytest.approx(0.5 * bce.item() / norm.item(), rel=1e-5)
    assert items[0].item() == pytest.approx(7.5 * box.item() / norm.item(), rel=1e-5)
    assert total.item() == pytest.approx(items.sum().item(), rel=1e-6)  # batch size 1


def test_a_few_adam_steps_fit_one_target() -> None:
    preds = [p.requires_grad_(True) for p in random_preds(1, (64, 64), seed=3, scale=0.1)]
    target = torch.tensor([[0, 1, 0.45, 0.55, 0.3, 0.2]])
    loss_fn = DetectionLoss(NC)
    opt = torch.optim.Adam(preds, lr=0.05)
    first = None
    for _ in range(50):
        opt.zero_grad()
        total, _ = loss_fn(preds, target, (64, 64))
        first = total.item() if first is None else first
        total.backward()
        opt.step()
    last, _ = loss_fn(preds, target, (64, 64))
    assert first is not None and last.item() < 0.3 * first
    # and the network's output now means the target: its most confident anchor says class 1, and
    # its decoded box overlaps the target box (xyxy (19.2, 28.8, 38.4, 41.6) px) well
    with torch.no_grad():
        flat = torch.cat([p.flatten(2) for p in preds], 2)[0]  # (4·reg_max + nc, A)
        points, strides = make_anchors([(8, 8), (4, 4), (2, 2)], [8, 16, 32])
        boxes = dist_to_bbox(DFLDecode(REG)(flat[None, : 4 * REG])[0] * strides, points)
        score, cls = flat[4 * REG :].sigmoid().max(0)
        best = int(score.argmax())
        assert int(cls[best]) == 1
        assert bbox_iou(boxes[best], torch.tensor([19.2, 28.8, 38.4, 41.6])).item() > 0.6


def test_wdiou_with_mu_zero_equals_diou() -> None:
    preds = random_preds(2, (64, 96), seed=1)
    diou = DetectionLoss(NC, box_loss="diou")(preds, TARGETS, (64, 96))
    wd0 = DetectionLoss(NC, box_loss="wdiou", mu=0.0, mean_area=500.0)(preds, TARGETS, (64, 96))
    assert torch.equal(diou[0], wd0[0]) and torch.equal(diou[1], wd0[1])
    # with μ > 0, ω > 1 raises the box term only
    wd = DetectionLoss(NC, box_loss="wdiou", mu=1.0, mean_area=500.0)(preds, TARGETS, (64, 96))
    assert wd[1][0] > diou[1][0] and wd[1][1] == diou[1][1] and wd[1][2] == diou[1][2]


def test_wdiou_without_mean_area_uses_the_batch_mean() -> None:
    preds = random_preds(2, (64, 96), seed=2)
    _, boxes, mask = padded_targets(TARGETS, 2, (64, 96))
    wh = boxes[..., 2:] - boxes[..., :2]
    batch_mean = (wh[..., 0] * wh[..., 1])[mask[..., 0]].mean().item()
    implicit = DetectionLoss(NC, box_loss="wdiou")(preds, TARGETS, (64, 96))[1]
    explicit = DetectionLoss(NC, box_loss="wdiou", mean_area=batch_mean)(preds, TARGETS, (64, 96))[1]
    other = DetectionLoss(NC, box_loss="wdiou", mean_area=batch_mean * 10)(preds, TARGETS, (64, 96))[1]
    assert torch.allclose(implicit, explicit, rtol=1e-6)
    assert other[0] > explicit[0]  # a larger Ā makes every box relatively smaller: larger ω


def test_loss_rejects_wrong_shapes() -> None:
    loss_fn = DetectionLoss(NC)
    with pytest.raises(ValueError, match="levels"):
        loss_fn(random_preds(1, (64, 64))[:2], TARGETS[:1], (64, 64))
    with pytest.raises(ValueError, match="4 x reg_max"):
        loss_fn([p[:, 1:] for p in random_preds(1, (64, 64))], TARGETS[:1], (64, 64))
    with pytest.raises(ValueError, match="target classes"):
        loss_fn(random_preds(1, (64, 64)), torch.tensor([[0, NC, 0.5, 0.5, 0.2, 0.2]]), (64, 64))
    with pytest.raises(ValueError, match="unknown box loss"):
        DetectionLoss(NC, box_loss="giou")  # type: ignore[arg-type]


def test_loss_of_a_batch_of_eight_at_320_is_fast() -> None:
    # The CPU time of this thread on one torch thread: wall time on a shared 2-core machine under
    # `nice` measures the neighbours (two torch threads, one of them starved, ran 20× slower there).
    torch.manual_seed(0)
    preds = [torch.randn(8, 4 * REG + 5, n, n, requires_grad=True) for n in (40, 20, 10)]
    centres, sizes = 0.1 + 0.8 * torch.rand(80, 2), 0.02 + 0.15 * torch.rand(80, 2)
    image = torch.arange(80) // 10  # 10 boxes in each of the 8 images
    targets = torch.cat((image[:, None].float(), (torch.arange(80) % 5)[:, None].float(), centres, sizes), 1)
    loss_fn = DetectionLoss(5, box_loss="wdiou", mean_area=300.0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        loss_fn(preds, targets, (320, 320))  # warm-up
        best = math.inf
        for _ in range(3):
            start = time.thread_time()
            total, _ = loss_fn(preds, targets, (320, 320))
            best = min(best, time.thread_time() - start)
    finally:
        torch.set_num_threads(threads)
    assert torch.isfinite(total)
    assert best < 0.2
