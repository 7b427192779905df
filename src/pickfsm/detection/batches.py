"""Training and evaluation batches: images decoded once and kept letterboxed in memory, light
augmentation that keeps a bolt's size in the image (the category is told by its size), and
the YOLO target rows `[image index in batch, class, cx, cy, w, h]` normalised to the padded image."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from .data import DatasetError, Sample, capped, letterbox


@dataclass(frozen=True)
class Loaded:
    image: np.ndarray  # letterboxed, BGR uint8, (H, W, 3) with H and W multiples of 32
    boxes: np.ndarray  # (n, 4) cx, cy, w, h normalised to the letterboxed image
    classes: np.ndarray
    scale: float  # letterboxed pixels per original pixel
    original_size: tuple[int, int]  # (width, height) of the file's image


def load(samples: list[Sample], size: int, on_image: Callable[[], None] | None = None) -> list[Loaded]:
    """Every sample decoded and letterboxed to `size`; DatasetError naming every unreadable image."""
    out, unreadable = [], []
    for s in samples:
        img = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if img is None:
            unreadable.append(f"{s.image}: cannot be read as an image")
            continue
        boxed, scale, (nw, nh) = letterbox(img, size)
        ph, pw = boxed.shape[:2]
        b = s.boxes.copy()
        b[:, [0, 2]] *= nw / pw
        b[:, [1, 3]] *= nh / ph
        out.append(Loaded(boxed, b, s.classes, scale, (img.shape[1], img.shape[0])))
        if on_image is not None:
            on_image()
    if unreadable:
        raise DatasetError(capped(unreadable, "of this kind"))
    return out


def augment(item: Loaded, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Flips (left-right, up-down) and colour jitter (gain, gamma, HSV), as seen from above a table:
    a bolt's pixel size is kept. Returns (image, boxes)."""
    img, boxes = item.image, item.boxes.copy()
    if rng.random() < 0.5:
        img, boxes[:, 0] = img[:, ::-1], 1.0 - boxes[:, 0]
    if rng.random() < 0.5:
        img, boxes[:, 1] = img[::-1], 1.0 - boxes[:, 1]
    hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HSV).astype(np.float32)
    gains = rng.uniform([-0.015, 0.6, 0.6], [0.015, 1.4, 1.4])
    hsv[..., 0] = (hsv[..., 0] + gains[0] * 180) % 180
    hsv[..., 1:] *= gains[1:]
    img = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
    return img, boxes


def to_tensor(images: list[np.ndarray]) -> torch.Tensor:
    """BGR uint8 images of one shape → (B, 3, H, W) RGB float in 0..1."""
    batch = np.stack([im[..., ::-1] for im in images]).transpose(0, 3, 1, 2)
    return torch.from_numpy(np.ascontiguousarray(batch)).float().div_(255.0)


def targets(boxes: list[np.ndarray], classes: list[np.ndarray]) -> torch.Tensor:
    rows = [
        np.column_stack([np.full(len(c), i, dtype=np.float32), c.astype(np.float32), b])
        for i, (b, c) in enumerate(zip(boxes, classes, strict=True))
    ]
    return torch.from_numpy(np.concatenate(rows).reshape(-1, 6) if rows else np.zeros((0, 6), np.float32))


def batches(
    items: list[Loaded], batch_size: int, rng: np.random.Generator | None
) -> Iterator[tuple[torch.Tensor, torch.Tensor, list[int]]]:
    """(images, targets, item indices) batches of images of one shape; shuffled and augmented when
    `rng` is given (training), in order otherwise (evaluation)."""
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for i, it in enumerate(items):
        by_shape.setdefault(it.image.shape, []).append(i)
    chunks = []
    for idx in by_shape.values():
        order = list(rng.permutation(idx)) if rng is not None else idx
        chunks += [order[k : k + batch_size] for k in range(0, len(order), batch_size)]
    if rng is not None:
        chunks = [chunks[k] for k in rng.permutation(len(chunks))]
    for chunk in chunks:
        pairs = [augment(items[i], rng) if rng is not None else (items[i].image, items[i].boxes) for i in chunk]
        yield (
            to_tensor([p[0] for p in pairs]),
            targets([p[1] for p in pairs], [items[i].classes for i in chunk]),
            [int(i) for i in chunk],
        )
