"""Task-aligned label assignment (TOOD, Feng et al. 2021) for the anchor-free head.

Which anchors learn which ground-truth box: for each gt, the anchors whose centre lies inside it are
ranked by the alignment t = s^α · u^β (s the predicted score of the gt's class, u the overlap of the
predicted box with the gt), and its top-k become foreground. This is the seed's "positive samples
assigned according to the joint quality of classification confidence and localization consistency"
(seed 001 §3.1.4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from .boxes import bbox_iou

__all__ = ["Assignment", "TaskAlignedAssigner"]


@dataclass(frozen=True)
class Assignment:
    """The training targets of every anchor, for a batch of B images and A anchors over C classes."""

    labels: Tensor  # (B, A) long: the assigned gt's class; C (no class) for background anchors
    bboxes: Tensor  # (B, A, 4) the assigned gt's xyxy box; zeros for background anchors
    scores: Tensor  # (B, A, C) one-hot at the class, scaled by the normalised alignment t̂; zeros for background
    fg_mask: Tensor  # (B, A) bool: foreground anchors
    gt_index: Tensor  # (B, A) long: index of the assigned gt in its image's G slots; -1 for background


class TaskAlignedAssigner:
    """TOOD's task-aligned assigner, without parameters (it runs under `torch.no_grad()`).

    `iou_kind` is the overlap u in the alignment and in t̂: "ciou" (the default, as YOLOv8 does,
    clamped at 0) also rewards a well-centred prediction, which the seed's grasping needs; "iou" is
    TOOD's original. An anchor chosen by several gts goes to the one its prediction overlaps most
    (first such gt on a tie). Each foreground anchor's target score is t̂ = t · max_u / max_t, the
    maxima over that gt's foreground anchors, so the best-aligned anchor of a gt aims at the gt's best
    overlap rather than at 1.

    `min_size`: a box thinner than the finest stride may hold no anchor centre at all (a lying M4
    bolt is 3–4 px wide at 320 px, one in five of our boxes is under 8 px on a side) and would never
    be learned; for the candidate test only, each box is widened about its centre to at least
    `min_size` pixels a side (the finest stride, 8), which always holds a stride-8 anchor centre.
    """

    def __init__(
        self,
        topk: int = 10,
        alpha: float = 0.5,
        beta: float = 6.0,
        eps: float = 1e-9,
        iou_kind: Literal["iou", "ciou"] = "ciou",
        min_size: float = 8.0,
    ) -> None:
        if topk < 1:
            raise ValueError(f"topk must be at least 1, got {topk}")
        self.topk, self.alpha, self.beta, self.eps, self.iou_kind = topk, alpha, beta, eps, iou_kind
        self.min_size = min_size

    @torch.no_grad()
    def __call__(
        self,
        pd_scores: Tensor,
        pd_bboxes: Tensor,
        anchor_points: Tensor,
        gt_labels: Tensor,
        gt_bboxes: Tensor,
        mask_gt: Tensor,
    ) -> Assignment:
        """Assign `(B, A, C)` sigmoid scores and `(B, A, 4)` xyxy predictions (pixels) to `(B, G, ·)` gts.

        `anchor_points (A, 2)` are anchor centres in pixels, `gt_labels (B, G, 1)` classes,
        `gt_bboxes (B, G, 4)` xyxy pixels, `mask_gt (B, G, 1)` 1 for real boxes and 0 for padding.
        """
        batch, anchors, classes = pd_scores.shape
        if gt_bboxes.shape[1] == 0:
            return _background(batch, anchors, classes, pd_scores)
        labels = gt_labels.reshape(batch, -1).long().clamp(0, classes - 1)  # (B, G); padding may hold anything
        inside = _centres_inside(anchor_points, _widened(gt_bboxes, self.min_size), self.eps)
        inside &= mask_gt.reshape(batch, -1, 1).bool()
        overlap = bbox_iou(pd_bboxes[:, None, :, :], gt_bboxes[:, :, None, :], self.iou_kind).clamp(min=0)
        overlap = overlap * inside  # (B, G, A)
        score = pd_scores.transpose(1, 2).gather(1, labels[:, :, None].expand(-1, -1, anchors))  # (B, G, A)
        align = score.pow(self.alpha) * overlap.pow(self.beta) * inside
        chosen = self._top_candidates(align, inside)
        gt_index = _resolve(chosen, overlap)
        return self._targets(gt_index, labels, gt_bboxes, align, overlap, classes)

    def _top_candidates(self, align: Tensor, inside: Tensor) -> Tensor:
        """(B, G, A) bool: each gt's top-k anchors by alignment among those whose centre is inside it."""
        ranked = align.masked_fill(~inside, -1.0)  # an outside anchor never outranks an inside one
        top = ranked.topk(min(self.topk, ranked.shape[-1]), dim=-1).indices
        chosen = torch.zeros_like(inside).scatter_(-1, top, True)
        return chosen & inside

    def _targets(
        self, gt_index: Tensor, labels: Tensor, gt_bboxes: Tensor, align: Tensor, overlap: Tensor, classes: int
    ) -> Assignment:
        fg = gt_index >= 0
        idx = gt_index.clamp(min=0)
        target_labels = labels.gather(1, idx)
        target_boxes = gt_bboxes.gather(1, idx[..., None].expand(-1, -1, 4)) * fg[..., None]
        slots = torch.arange(gt_bboxes.shape[1], device=gt_index.device)
        positive = slots[None, :, None] == gt_index[:, None, :]  # (B, G, A): the final foreground per gt
        align, overlap = align * positive, overlap * positive
        max_align = align.amax(-1, keepdim=True)
        max_overlap = overlap.amax(-1, keepdim=True)
        norm = (align * max_overlap / (max_align + self.eps)).amax(1)  # (B, A)
        scores = F.one_hot(target_labels, classes).to(norm.dtype) * norm[..., None]
        return Assignment(
            labels=torch.where(fg, target_labels, classes),
            bboxes=target_boxes,
            scores=scores,
            fg_mask=fg,
            gt_index=gt_index,
        )


def _widened(boxes: Tensor, min_size: float) -> Tensor:
    """xyxy boxes widened about their centres to at least `min_size` on each side."""
    centre, half = (boxes[..., :2] + boxes[..., 2:]) / 2, (boxes[..., 2:] - boxes[..., :2]) / 2
    half = half.clamp(min=min_size / 2)
    return torch.cat((centre - half, centre + half), dim=-1)


def _centres_inside(anchor_points: Tensor, gt_bboxes: Tensor, eps: float) -> Tensor:
    """(B, G, A) bool: the anchor centre lies strictly inside the gt box."""
    xy = anchor_points[None, None]  # (1, 1, A, 2)
    box = gt_bboxes[:, :, None, :]  # (B, G, 1, 4)
    margins = torch.cat((xy - box[..., :2], box[..., 2:] - xy), dim=-1)
    return margins.amin(-1) > eps


def _resolve(chosen: Tensor, overlap: Tensor) -> Tensor:
    """(B, A) long: the gt of each anchor, the highest-overlap one of those that chose it; -1 if none did."""
    best = overlap.masked_fill(~chosen, -1.0).argmax(1)
    return torch.where(chosen.any(1), best, -1)


def _background(batch: int, anchors: int, classes: int, like: Tensor) -> Assignment:
    """Every anchor is background (no gt box in the batch)."""
    device = like.device
    return Assignment(
        labels=torch.full((batch, anchors), classes, dtype=torch.long, device=device),
        bboxes=like.new_zeros(batch, anchors, 4),
        scores=like.new_zeros(batch, anchors, classes),
        fg_mask=torch.zeros(batch, anchors, dtype=torch.bool, device=device),
        gt_index=torch.full((batch, anchors), -1, dtype=torch.long, device=device),
    )
