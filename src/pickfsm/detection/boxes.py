"""Box geometry for the detector, all torch and vectorised.

IoU and its penalised variants: GIoU (Rezatofighi et al. 2019), DIoU and CIoU (Zheng et al. 2020), the
seed's scale-weighted WD-IoU loss (seed 001 §3.1.4), and greedy non-maximum suppression. Boxes are
`(x1, y1, x2, y2)` ("xyxy") unless a name says `xywh` (centre x, centre y, width, height).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import torch
from torch import Tensor

IoUKind = Literal["iou", "giou", "diou", "ciou"]

__all__ = [
    "IoUKind",
    "xywh_to_xyxy",
    "xyxy_to_xywh",
    "box_area",
    "box_iou",
    "bbox_iou",
    "scale_weight",
    "wd_iou_loss",
    "nms",
    "batched_nms",
]


def xywh_to_xyxy(b: Tensor) -> Tensor:
    """`(cx, cy, w, h)` to `(x1, y1, x2, y2)` over the last dimension."""
    c, half = b[..., :2], b[..., 2:4] / 2
    return torch.cat((c - half, c + half), dim=-1)


def xyxy_to_xywh(b: Tensor) -> Tensor:
    """`(x1, y1, x2, y2)` to `(cx, cy, w, h)` over the last dimension."""
    lo, hi = b[..., :2], b[..., 2:4]
    return torch.cat(((lo + hi) / 2, hi - lo), dim=-1)


def box_area(b: Tensor) -> Tensor:
    """The area of xyxy boxes (`...`); an inverted box counts as empty."""
    return (b[..., 2] - b[..., 0]).clamp(min=0) * (b[..., 3] - b[..., 1]).clamp(min=0)


def box_iou(a: Tensor, b: Tensor, eps: float = 1e-7) -> Tensor:
    """Pairwise IoU `(N, M)` of xyxy boxes `a (N, 4)` and `b (M, 4)`."""
    return bbox_iou(a[:, None, :], b[None, :, :], "iou", eps)


class _Terms(NamedTuple):
    """What every IoU variant is built from, for one broadcast pair of boxes."""

    iou: Tensor
    union: Tensor
    cw: Tensor  # enclosing box width
    ch: Tensor  # enclosing box height
    rho2: Tensor  # squared distance between the centres
    pw: Tensor
    ph: Tensor
    tw: Tensor
    th: Tensor


def _terms(pred: Tensor, target: Tensor, eps: float) -> _Terms:
    px1, py1, px2, py2 = pred.unbind(-1)
    tx1, ty1, tx2, ty2 = target.unbind(-1)
    pw, ph, tw, th = px2 - px1, py2 - py1, tx2 - tx1, ty2 - ty1
    inter = (torch.minimum(px2, tx2) - torch.maximum(px1, tx1)).clamp(min=0) * (
        torch.minimum(py2, ty2) - torch.maximum(py1, ty1)
    ).clamp(min=0)
    union = pw * ph + tw * th - inter + eps
    cw = torch.maximum(px2, tx2) - torch.minimum(px1, tx1)
    ch = torch.maximum(py2, ty2) - torch.minimum(py1, ty1)
    rho2 = ((px1 + px2 - tx1 - tx2) ** 2 + (py1 + py2 - ty1 - ty2) ** 2) / 4
    return _Terms(inter / union, union, cw, ch, rho2, pw, ph, tw, th)


def _distance_penalty(t: _Terms, eps: float) -> Tensor:
    """DIoU's ρ²/c²: the centre distance over the enclosing box's squared diagonal."""
    return t.rho2 / (t.cw**2 + t.ch**2 + eps)


def bbox_iou(pred: Tensor, target: Tensor, kind: IoUKind = "iou", eps: float = 1e-7) -> Tensor:
    """Elementwise IoU-like quantity of broadcastable xyxy boxes `(..., 4)`: IoU minus the variant's penalties.

    GIoU = IoU − (C − U)/C, DIoU = IoU − ρ²/c², CIoU = IoU − ρ²/c² − αv with
    v = 4/π²·(atan(w_gt/h_gt) − atan(w/h))² and α = v/(1 − IoU + v). α is a trade-off weight, held
    constant in the gradient as in Zheng et al.'s implementation.
    """
    t = _terms(pred, target, eps)
    if kind == "iou":
        return t.iou
    if kind == "giou":
        c_area = t.cw * t.ch + eps
        return t.iou - (c_area - t.union) / c_area
    if kind == "diou":
        return t.iou - _distance_penalty(t, eps)
    if kind == "ciou":
        v = (4 / math.pi**2) * (torch.atan(t.tw / (t.th + eps)) - torch.atan(t.pw / (t.ph + eps))) ** 2
        with torch.no_grad():
            alpha = v / (v - t.iou + (1 + eps))
        return t.iou - (_distance_penalty(t, eps) + alpha * v)
    raise ValueError(f"unknown IoU kind {kind!r}: expected iou, giou, diou or ciou")


def scale_weight(area: Tensor, mean_area: float | Tensor, mu: float, eps: float = 1e-9) -> Tensor:
    """WD-IoU's scale-aware weight ω_i = 1 + μ·exp(−A_i/(Ā + ε)): larger for boxes smaller than the mean Ā."""
    return 1 + mu * torch.exp(-area / (mean_area + eps))


def wd_iou_loss(pred: Tensor, target: Tensor, mean_area: float | Tensor, mu: float, eps: float = 1e-7) -> Tensor:
    """The seed's WD-IoU loss L = 1 − IoU + ω·ρ²(b, b_gt)/c², elementwise over `(..., 4)` xyxy boxes.

    ω comes from the *target* box's area (`scale_weight`), `mean_area` in the same units squared. With
    `mu=0`, ω is exactly 1 and the loss is bit-for-bit `1 − bbox_iou(pred, target, "diou")`.
    """
    t = _terms(pred, target, eps)
    omega = scale_weight(box_area(target), mean_area, mu)
    return 1 - (t.iou - omega * _distance_penalty(t, eps))


def nms(boxes: Tensor, scores: Tensor, iou_threshold: float) -> Tensor:
    """Greedy non-maximum suppression: the kept indices into `boxes (N, 4)`, by decreasing score.

    A box is dropped when its IoU with a *kept* higher-scoring box exceeds `iou_threshold`; equal
    scores keep the lower index first. The pairwise IoU matrix is computed once (O(N²) memory: cap
    the candidates first, e.g. by a confidence threshold and a top-k); the greedy pass then costs one
    boolean row operation per kept box.
    """
    if boxes.shape[0] == 0:
        return torch.empty(0, dtype=torch.long, device=boxes.device)
    order = torch.argsort(scores, descending=True, stable=True)
    sorted_boxes = boxes[order]
    over = (box_iou(sorted_boxes, sorted_boxes) > iou_threshold).cpu().numpy()
    alive = np.ones(len(order), dtype=bool)
    keep: list[int] = []
    for i in range(len(order)):
        if alive[i]:
            keep.append(i)
            alive &= ~over[i]
    return order[torch.tensor(keep, dtype=torch.long, device=boxes.device)]


def batched_nms(boxes: Tensor, scores: Tensor, classes: Tensor, iou_threshold: float) -> Tensor:
    """Class-aware NMS: boxes of different classes never suppress each other.

    Each class's boxes are shifted by `class × (largest coordinate span + 1)` so that no two classes
    overlap, then one `nms` runs over all of them.
    """
    if boxes.shape[0] == 0:
        return torch.empty(0, dtype=torch.long, device=boxes.device)
    span = boxes.max() - boxes.min() + 1
    shifted = boxes - boxes.min() + (classes.to(boxes.dtype) * span)[:, None]
    return nms(shifted, scores, iou_threshold)
