"""A detector scored on a split: COCO mAP (pycocotools), precision and recall, parameters, and
frames per second at batch 1 on one CPU thread (seed 001 §4.1's protocol, on the CPU)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from .batches import Loaded, batches
from .metrics import ImageDetections, ImageTruth, coco_metrics
from .model import parameter_count
from .predict import Decoder, select

EVAL_CONF = 0.001  # mAP is computed over (nearly) every detection, as COCO tools expect
EVAL_IOU = 0.7  # seed 001 §4.1's NMS IoU


def truth_of(items: list[Loaded]) -> list[ImageTruth]:
    """The labels in the original image's pixels (x0, y0, x1, y1)."""
    out = []
    for it in items:
        h, w = it.image.shape[:2]
        b = it.boxes * np.array([w, h, w, h], dtype=np.float32) / it.scale
        xyxy = np.column_stack(
            [b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2]
        )
        out.append(ImageTruth(it.original_size[0], it.original_size[1], xyxy.reshape(-1, 4), it.classes))
    return out


@torch.no_grad()
def detect_items(
    model: nn.Module,
    decoder: Decoder,
    items: list[Loaded],
    conf: float = EVAL_CONF,
    iou: float = EVAL_IOU,
    batch: int = 16,
    on_batch: Callable[[int], None] | None = None,
) -> list[ImageDetections]:
    """Every item's detections, in its original image's pixels."""
    model.eval()
    out: list[ImageDetections | None] = [None] * len(items)
    for images, _, index in batches(items, batch, None):
        boxes, probs = decoder(model(images))
        for i, (bx, sc, cl) in zip(index, select(boxes, probs, conf, iou), strict=True):
            out[i] = ImageDetections((bx / items[i].scale).numpy(), sc.numpy(), cl.numpy())
        if on_batch is not None:
            on_batch(len(index))
    return [d for d in out if d is not None]


def evaluate_items(model: nn.Module, decoder: Decoder, items: list[Loaded], nc: int) -> dict[str, float]:
    return coco_metrics(truth_of(items), detect_items(model, decoder, items), nc)


@torch.no_grad()
def frames_per_second(model: nn.Module, shape: tuple[int, int], warmup: int = 10, runs: int = 50) -> float:
    """Network forward passes per second at batch 1, one thread (the caller's threads restored)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        x = torch.rand(1, 3, *shape)
        model.eval()
        for _ in range(warmup):
            model(x)
        t = time.perf_counter()
        for _ in range(runs):
            model(x)
        return runs / (time.perf_counter() - t)
    finally:
        torch.set_num_threads(threads)


def model_summary(model: nn.Module) -> dict[str, float]:
    return {"params": float(parameter_count(model))}
