"""From the network's raw maps to boxes: DFL expectation per side, boxes around the anchor
centres, the best class per anchor, a confidence threshold and class-aware NMS."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .boxes import batched_nms
from .loss import DFLDecode, dist_to_bbox, make_anchors
from .model import STRIDES


class Decoder(nn.Module):
    """(B, 4·reg_max + nc, H, W) per level → boxes (B, A, 4) x0 y0 x1 y1 in input pixels and
    class probabilities (B, A, nc). Also what an exported ONNX model ends with."""

    def __init__(self, nc: int, reg_max: int) -> None:
        super().__init__()
        self.nc, self.reg_max = nc, reg_max
        self.dfl = DFLDecode(reg_max)

    def forward(self, maps: list[Tensor]) -> tuple[Tensor, Tensor]:
        b = maps[0].shape[0]
        flat = torch.cat([m.flatten(2) for m in maps], 2)  # (B, C, A)
        box_logits, cls_logits = flat.split((4 * self.reg_max, self.nc), 1)
        points, strides = make_anchors([(m.shape[2], m.shape[3]) for m in maps], list(STRIDES))
        dist = self.dfl(box_logits)  # (B, A, 4) in stride units
        boxes = dist_to_bbox(dist * strides.view(1, -1, 1), points.view(1, -1, 2).expand(b, -1, -1))
        return boxes, cls_logits.transpose(1, 2).sigmoid()


def select(
    boxes: Tensor, probs: Tensor, conf: float, iou: float, max_det: int = 300, pre_nms: int = 3000
) -> list[tuple[Tensor, Tensor, Tensor]]:
    """Per image (boxes, scores, classes) above `conf` after class-aware NMS at `iou`, best first."""
    out = []
    for bx, pr in zip(boxes, probs, strict=True):
        scores, classes = pr.max(1)
        keep = scores >= conf
        bx, scores, classes = bx[keep], scores[keep], classes[keep]
        if scores.numel() > pre_nms:
            top = scores.topk(pre_nms).indices
            bx, scores, classes = bx[top], scores[top], classes[top]
        kept = batched_nms(bx, scores, classes, iou)[:max_det]
        out.append((bx[kept], scores[kept], classes[kept]))
    return out
