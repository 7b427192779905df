"""The detector's training loss: anchors, the DFL box distribution, and the YOLOv8-style objective.

The head predicts, at every anchor of every level, `4 × reg_max` box-distribution logits (for each
side left, top, right, bottom, a distribution over the distances 0 … reg_max − 1 in stride units,
GFL's Distribution Focal Loss, Li et al. 2020) and `nc` class logits. `DetectionLoss` assigns targets
with `TaskAlignedAssigner` and sums BCE classification, an IoU-family box loss (CIoU, DIoU or the
seed's WD-IoU, seed 001 §3.1.4) and DFL.

Units: anchor points and boxes are in input-image pixels; the distances the head predicts (and the
DFL targets) are in stride units of their level, so the same `reg_max` bins cover small boxes at
stride 8 and large ones at stride 32.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .assign import Assignment, TaskAlignedAssigner
from .boxes import bbox_iou, box_area, wd_iou_loss, xywh_to_xyxy

BoxLoss = Literal["ciou", "diou", "wdiou"]

__all__ = [
    "BoxLoss",
    "make_anchors",
    "dist_to_bbox",
    "bbox_to_dist",
    "DFLDecode",
    "distribution_focal_loss",
    "DetectionLoss",
    "padded_targets",
]


def make_anchors(
    feature_sizes: Sequence[tuple[int, int]],
    strides: Sequence[int],
    offset: float = 0.5,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[Tensor, Tensor]:
    """Anchor centres of every level, in **pixels**, and each anchor's stride.

    Returns `anchor_points (A, 2)` as `(x, y) = ((col + offset)·stride, (row + offset)·stride)` and
    `stride_tensor (A, 1)`, levels in order and each level row-major, which is the order of
    `torch.cat([p.flatten(2) for p in preds], 2)` over `(B, C, H_l, W_l)` outputs. Pixels, so that the
    assigner and the IoU losses compare them with pixel boxes directly; divide by `stride_tensor` for
    grid units.
    """
    points, stride_rows = [], []
    for (h, w), s in zip(feature_sizes, strides, strict=True):
        ys = (torch.arange(h, device=device, dtype=dtype) + offset) * s
        xs = (torch.arange(w, device=device, dtype=dtype) + offset) * s
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")
        points.append(torch.stack((gx, gy), dim=-1).reshape(-1, 2))
        stride_rows.append(torch.full((h * w, 1), float(s), device=device, dtype=dtype))
    return torch.cat(points), torch.cat(stride_rows)


def dist_to_bbox(distance: Tensor, anchor_points: Tensor) -> Tensor:
    """Distances `(..., 4)` (left, top, right, bottom) from broadcastable `anchor_points (..., 2)` to xyxy boxes."""
    lt, rb = distance.chunk(2, dim=-1)
    return torch.cat((anchor_points - lt, anchor_points + rb), dim=-1)


def bbox_to_dist(anchor_points: Tensor, bbox: Tensor, reg_max: int) -> Tensor:
    """xyxy boxes to (left, top, right, bottom) distances from the anchors, clamped to [0, reg_max − 1 − 0.01].

    `reg_max` is the number of bins, as everywhere in this module: the top bin is reg_max − 1, and the
    clamp leaves DFL a right neighbour bin for every target. Pass anchors and boxes divided by the
    stride to get the distances in stride units, as the loss does.
    """
    x1y1, x2y2 = bbox.chunk(2, dim=-1)
    return torch.cat((anchor_points - x1y1, x2y2 - anchor_points), dim=-1).clamp(0, reg_max - 1 - 0.01)


class DFLDecode(nn.Module):
    """The head's box logits `(B, 4·reg_max, A)` to expected distances `(B, A, 4)` (stride units).

    Softmax over each side's `reg_max` bins, then the expectation Σ i·p_i, a matmul with a fixed
    `arange` buffer (not a parameter, not saved in the state dict). The channels are side-major:
    channel `side · reg_max + bin`.
    """

    bins: Tensor

    def __init__(self, reg_max: int = 16) -> None:
        super().__init__()
        self.reg_max = reg_max
        self.register_buffer("bins", torch.arange(reg_max, dtype=torch.float32), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        batch, channels, anchors = x.shape
        if channels != 4 * self.reg_max:
            raise ValueError(f"expected {4 * self.reg_max} box channels (4 x reg_max), got {channels}")
        prob = x.view(batch, 4, self.reg_max, anchors).transpose(2, 3).softmax(-1)  # (B, 4, A, reg_max)
        return (prob @ self.bins.to(prob.dtype)).transpose(1, 2)


def distribution_focal_loss(pred_dist: Tensor, target: Tensor) -> Tensor:
    """GFL's Distribution Focal Loss per anchor `(N,)`, the mean over its 4 sides.

    `pred_dist (N, 4, reg_max)` logits, `target (N, 4)` continuous distances in bins within
    [0, reg_max − 1]. For y between bins i and i + 1: DFL = −((i + 1 − y)·log p_i + (y − i)·log p_{i+1}),
    a cross-entropy to the two nearest bins weighted by closeness; it is least when the distribution
    puts exactly those weights on them, so its expectation is y.
    """
    left = target.long()
    right = (left + 1).clamp(max=pred_dist.shape[-1] - 1)  # y = reg_max − 1 exactly: the right weight is 0
    w_left = (left + 1).to(target.dtype) - target
    logp = pred_dist.log_softmax(-1)
    loss = -(
        logp.gather(-1, left[..., None]).squeeze(-1) * w_left
        + logp.gather(-1, right[..., None]).squeeze(-1) * (1 - w_left)
    )
    return loss.mean(-1)


class DetectionLoss:
    """The YOLOv8-style loss: BCE classification + an IoU-family box loss + DFL, over task-aligned targets.

    Normalisation: every term is a sum over anchors divided by `max(Σ target scores, 1)` over the
    batch (the assigner's soft scores, so a poorly aligned positive counts less); the box and DFL terms
    weight each foreground anchor by its target-score sum. `__call__` returns
    `total = (box_gain·box + cls_gain·cls + dfl_gain·dfl) × batch size` (YOLOv8's scale, so the
    gradient does not shrink with the batch) and `items`, the detached weighted terms `[box, cls, dfl]`
    (`total == items.sum() × B`).

    `box_loss`: "ciou", "diou" or "wdiou" (the seed's WD-IoU, eq. L_WDIoU). For "wdiou", ω uses
    `mean_area`, the mean ground-truth box area of the training set in pixels² at this image size;
    when it is None, the mean area of the batch's ground-truth boxes stands in (a noisier estimate
    that changes from batch to batch).
    """

    def __init__(
        self,
        nc: int,
        strides: Sequence[int] = (8, 16, 32),
        reg_max: int = 16,
        box_loss: BoxLoss = "ciou",
        mu: float = 1.0,
        mean_area: float | None = None,
        box_gain: float = 7.5,
        cls_gain: float = 0.5,
        dfl_gain: float = 1.5,
        assigner: TaskAlignedAssigner | None = None,
    ) -> None:
        if box_loss not in ("ciou", "diou", "wdiou"):
            raise ValueError(f"unknown box loss {box_loss!r}: expected ciou, diou or wdiou")
        self.nc, self.strides, self.reg_max = nc, tuple(strides), reg_max
        self.box_loss, self.mu, self.mean_area = box_loss, mu, mean_area
        self.box_gain, self.cls_gain, self.dfl_gain = box_gain, cls_gain, dfl_gain
        self.assigner = assigner if assigner is not None else TaskAlignedAssigner()
        self._anchor_cache: dict[tuple[object, ...], tuple[Tensor, Tensor]] = {}

    def __call__(self, preds: list[Tensor], targets: Tensor, image_size: tuple[int, int]) -> tuple[Tensor, Tensor]:
        """The loss of per-level raw outputs `(B, 4·reg_max + nc, H_l, W_l)` against `targets (N, 6)`.

        Target rows are `[batch_index, class, cx, cy, w, h]`, the box normalised to 0..1 of the input
        image of `image_size = (H, W)` pixels.
        """
        x, anchors, stride = self._flatten(preds)
        batch, _, count = x.shape
        box_logits, cls_logits = x.split((4 * self.reg_max, self.nc), dim=1)
        pred_dist = box_logits.reshape(batch, 4, self.reg_max, count).permute(0, 3, 1, 2)  # (B, A, 4, reg_max)
        bins = torch.arange(self.reg_max, device=x.device, dtype=x.dtype)
        pd_bboxes = dist_to_bbox((pred_dist.softmax(-1) @ bins) * stride, anchors)  # (B, A, 4) pixels
        cls_logits = cls_logits.transpose(1, 2)  # (B, A, nc)
        gt_labels, gt_bboxes, mask_gt = padded_targets(targets, batch, image_size, x.dtype)
        if gt_labels.numel() and (int(gt_labels.min()) < 0 or int(gt_labels.max()) >= self.nc):
            raise ValueError(f"target classes must lie in [0, {self.nc}), got {gt_labels.min()}..{gt_labels.max()}")
        assigned = self.assigner(
            cls_logits.detach().sigmoid(), pd_bboxes.detach(), anchors, gt_labels, gt_bboxes, mask_gt
        )
        norm = assigned.scores.sum().clamp(min=1)
        cls = F.binary_cross_entropy_with_logits(cls_logits, assigned.scores, reduction="sum") / norm
        box, dfl = self._box_terms(pred_dist, pd_bboxes, anchors, stride, assigned, gt_bboxes[mask_gt[..., 0]])
        items = torch.stack((box / norm * self.box_gain, cls * self.cls_gain, dfl / norm * self.dfl_gain))
        return items.sum() * batch, items.detach()

    def _flatten(self, preds: list[Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """All levels as `(B, 4·reg_max + nc, A)` with their anchors and strides (cached per shape)."""
        if len(preds) != len(self.strides):
            raise ValueError(f"expected {len(self.strides)} levels (strides {self.strides}), got {len(preds)}")
        channels = 4 * self.reg_max + self.nc
        for p in preds:
            if p.ndim != 4 or p.shape[1] != channels:
                raise ValueError(f"each level must be (B, {channels}, H, W) (4 x reg_max + nc), got {tuple(p.shape)}")
        sizes = tuple((int(p.shape[2]), int(p.shape[3])) for p in preds)
        key = (sizes, preds[0].device, preds[0].dtype)
        if key not in self._anchor_cache:
            self._anchor_cache[key] = make_anchors(sizes, self.strides, device=preds[0].device, dtype=preds[0].dtype)
        anchors, stride = self._anchor_cache[key]
        return torch.cat([p.flatten(2) for p in preds], dim=2), anchors, stride

    def _box_terms(
        self, pred_dist: Tensor, pd_bboxes: Tensor, anchors: Tensor, stride: Tensor, assigned: Assignment, gts: Tensor
    ) -> tuple[Tensor, Tensor]:
        """The un-normalised box and DFL sums over foreground anchors, each weighted by its target-score sum."""
        fg = assigned.fg_mask
        if not bool(fg.any()):
            zero = pd_bboxes.new_zeros(())
            return zero, zero
        weight = assigned.scores.sum(-1)[fg]
        pred, target = pd_bboxes[fg], assigned.bboxes[fg]
        box = (self._box_loss(pred, target, gts) * weight).sum()
        anchor_stride = stride.expand(fg.shape[0], -1, -1)[fg]  # (N_fg, 1)
        anchor_xy = anchors.expand(fg.shape[0], -1, -1)[fg]
        target_dist = bbox_to_dist(anchor_xy / anchor_stride, target / anchor_stride, self.reg_max)
        dfl = (distribution_focal_loss(pred_dist[fg], target_dist) * weight).sum()
        return box, dfl

    def _box_loss(self, pred: Tensor, target: Tensor, gts: Tensor) -> Tensor:
        if self.box_loss == "wdiou":
            mean_area = self.mean_area if self.mean_area is not None else box_area(gts).mean()
            return wd_iou_loss(pred, target, mean_area, self.mu)
        return 1 - bbox_iou(pred, target, self.box_loss)


def padded_targets(
    targets: Tensor, batch: int, image_size: tuple[int, int], dtype: torch.dtype = torch.float32
) -> tuple[Tensor, Tensor, Tensor]:
    """`(N, 6)` rows `[batch_index, class, cx, cy, w, h]` (normalised) to per-image padded gts in pixels.

    Returns `gt_labels (B, G, 1)` long, `gt_bboxes (B, G, 4)` xyxy pixels and `mask_gt (B, G, 1)` bool,
    G the largest count of boxes in one image (0 when there are none); rows keep their order per image.
    """
    if targets.ndim != 2 or targets.shape[1] != 6:
        raise ValueError(f"targets must be (N, 6) [batch_index, class, cx, cy, w, h], got {tuple(targets.shape)}")
    device = targets.device
    image = targets[:, 0].long()
    if targets.shape[0] and (int(image.min()) < 0 or int(image.max()) >= batch):
        raise ValueError(f"target batch indices must lie in [0, {batch}), got {image.min()}..{image.max()}")
    counts = torch.bincount(image, minlength=batch)
    slots = int(counts.max()) if targets.shape[0] else 0
    order = torch.argsort(image, stable=True)
    image = image[order]
    slot = torch.arange(len(order), device=device) - (torch.cumsum(counts, 0) - counts)[image]
    h, w = image_size
    scale = torch.tensor([w, h, w, h], device=device, dtype=dtype)
    gt_bboxes = torch.zeros(batch, slots, 4, device=device, dtype=dtype)
    gt_bboxes[image, slot] = xywh_to_xyxy(targets[order, 2:6].to(dtype) * scale)
    gt_labels = torch.zeros(batch, slots, 1, device=device, dtype=torch.long)
    gt_labels[image, slot, 0] = targets[order, 1].long()
    mask_gt = torch.zeros(batch, slots, 1, device=device, dtype=torch.bool)
    mask_gt[image, slot] = True
    return gt_labels, gt_bboxes, mask_gt
