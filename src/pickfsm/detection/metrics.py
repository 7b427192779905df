"""COCO box metrics by the reference implementation (pycocotools), not by hand.

`map50` and `map50_95` are COCOeval's AP at IoU 0.5 and averaged over 0.5:0.95 (all areas, up
to 100 detections per image); `precision` and `recall` are counted at IoU 0.5 from COCOeval's own
matches, over the detections scoring at least `conf` (seed 001 §4.1: 0.25). All are fractions 0..1.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ImageTruth:
    width: int
    height: int
    boxes: np.ndarray  # (n, 4) x0, y0, x1, y1 pixels
    classes: np.ndarray


@dataclass(frozen=True)
class ImageDetections:
    boxes: np.ndarray  # (m, 4) x0, y0, x1, y1 pixels
    scores: np.ndarray
    classes: np.ndarray


def _coco_truth(truth: list[ImageTruth], nc: int) -> dict:
    images: list[dict] = []
    annotations: list[dict] = []
    for i, t in enumerate(truth):
        images.append({"id": i, "width": t.width, "height": t.height})
        for b, c in zip(t.boxes, t.classes, strict=True):
            w, h = float(b[2] - b[0]), float(b[3] - b[1])
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": i,
                    "category_id": int(c),
                    "bbox": [float(b[0]), float(b[1]), w, h],
                    "area": w * h,
                    "iscrowd": 0,
                }
            )
    return {"images": images, "annotations": annotations, "categories": [{"id": k} for k in range(nc)]}


def _coco_detections(dets: list[ImageDetections]) -> list[dict]:
    out = []
    for i, d in enumerate(dets):
        for b, s, c in zip(d.boxes, d.scores, d.classes, strict=True):
            bbox = [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])]
            out.append({"image_id": i, "category_id": int(c), "bbox": bbox, "score": float(s)})
    return out


def coco_metrics(truth: list[ImageTruth], dets: list[ImageDetections], nc: int, conf: float = 0.25) -> dict:
    """{map50, map50_95, precision, recall} of `dets` against `truth` (one entry per image each)."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO()
        gt.dataset = _coco_truth(truth, nc)
        gt.createIndex()
        found = _coco_detections(dets)
        if not found or not gt.dataset["annotations"]:
            return {"map50": 0.0, "map50_95": 0.0, "precision": 0.0, "recall": 0.0}
        ev = COCOeval(gt, gt.loadRes(found), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    precision, recall = _precision_recall(ev, conf)
    return {
        "map50": max(float(ev.stats[1]), 0.0),
        "map50_95": max(float(ev.stats[0]), 0.0),
        "precision": precision,
        "recall": recall,
    }


def _precision_recall(ev: Any, conf: float) -> tuple[float, float]:
    """At IoU 0.5: matched / kept detections and matched / ground-truth boxes, for scores ≥ conf.
    COCOeval matches greedily by score, so a detection's match does not depend on lower ones."""
    tp = fp = n_gt = 0
    for e in ev.evalImgs:
        if e is None or e["aRng"] != [0, 1e10]:  # the 'all' area range only
            continue
        keep = (np.asarray(e["dtScores"]) >= conf) & ~np.asarray(e["dtIgnore"][0], dtype=bool)
        matched = np.asarray(e["dtMatches"][0]) > 0
        tp += int((keep & matched).sum())
        fp += int((keep & ~matched).sum())
        n_gt += int((~np.asarray(e["gtIgnore"], dtype=bool)).sum())
    return (tp / (tp + fp) if tp + fp else 0.0), (tp / n_gt if n_gt else 0.0)
