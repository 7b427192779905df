"""The learned bolt detector (seed 001 §3.1): a YOLOv8n-style network in torch, its training and evaluation.

Modules: `model` (the network and its BoltLite switches), `boxes` (IoU family, WD-IoU, NMS),
`assign` (task-aligned assignment), `loss` (anchors, DFL, the training objective), `data` (YOLO
datasets, checked), `batches` (in-memory batches and augmentation), `train`, `predict` (decoding),
`metrics` (COCO mAP by pycocotools), `evaluate`, `checkpoint` (weights files), `component` (the
mission's `detector`), `cli` (`pickfsm train detector`, `pickfsm eval detector`). Importing the
package loads nothing heavy: torch loads when a detector is built or trained.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pickfsm.build import BuildContext
    from pickfsm.registry import Registry

    from .component import LearnedDetector
    from .params import LearnedDetectorParams


def _learned_detector(params: LearnedDetectorParams, build: BuildContext) -> LearnedDetector:
    from .component import LearnedDetector  # torch loads here, when a mission asks for it

    return LearnedDetector(params)


def register(registry: Registry) -> None:
    """The learned detector (the `pickfsm` entry point `detection`)."""
    from .params import LearnedDetectorParams

    registry.add(
        "detector",
        "boltlite",
        _learned_detector,
        LearnedDetectorParams,
        "YOLOv8n-BoltLite (seed 001 §3.1) in torch; shipped weights for the five bolt categories",
    )
