"""YOLO-format datasets: `data.yaml`, `images/<split>/*.jpg` and `labels/<split>/*.txt`.

Any YOLO dataset reads here (ours from `pickfsm dataset bolts`, a user's own photos): `data.yaml`
names the split folders (relative to its `path:`, or to the file's folder) and the classes
(`names:` as a list or a {id: name} mapping, `nc:` optional). A label file holds one
`class cx cy w h` row per box, normalised to 0..1; an image without a label file is refused (a
background image has an empty one). Everything is checked before training starts: each problem is
one line naming the file (and the row), never a crash mid-epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pickfsm.config import ConfigError, read_yaml

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
EDGE_TOLERANCE = 0.01  # box edges this far outside 0..1 are clipped, as YOLO tools do; further is an error
MAX_PROBLEMS = 20  # shown, then counted


class DatasetError(ValueError):
    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


@dataclass(frozen=True)
class DataSpec:
    root: Path
    splits: dict[str, tuple[Path, ...]]  # split name -> its images folders
    names: tuple[str, ...]


@dataclass(frozen=True)
class Sample:
    image: Path
    boxes: np.ndarray  # (n, 4) cx, cy, w, h normalised
    classes: np.ndarray  # (n,) int


def read_data_yaml(path: Path) -> DataSpec:
    """The dataset that `path` (a YOLO data.yaml) describes; DatasetError if it cannot be used."""
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        raise DatasetError(exc.problems) from None
    if not isinstance(data, dict):
        raise DatasetError([f"{path}: expected a mapping with train, val and names"])
    names = _names(path, data)
    base = path.parent / str(data.get("path") or ".")
    splits = {}
    for split in ("train", "val", "test"):
        value = data.get(split)
        if value:  # one folder, or a list of them (as YOLO tools take)
            folders = value if isinstance(value, list) else [value]
            splits[split] = tuple((base / str(f)).resolve() for f in folders)
    if "train" not in splits and "val" not in splits and "test" not in splits:
        raise DatasetError([f"{path}: names no split (train, val or test)"])
    return DataSpec(base.resolve(), splits, names)


def _names(path: Path, data: dict) -> tuple[str, ...]:
    raw = data.get("names")
    if isinstance(raw, dict) and sorted(raw) == list(range(len(raw))):
        names = tuple(str(raw[i]) for i in range(len(raw)))
    elif isinstance(raw, list) and raw:
        names = tuple(str(n) for n in raw)
    else:
        raise DatasetError([f"{path}: names: expected a list of class names or a mapping 0..nc-1 -> name"])
    nc = data.get("nc", len(names))
    if nc != len(names):
        raise DatasetError([f"{path}: nc is {nc} but names lists {len(names)} classes"])
    return names


def label_path(image: Path) -> Path:
    """YOLO's rule: the last `images` folder of the path becomes `labels`, the suffix `.txt`."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            break
    return Path(*parts).with_suffix(".txt")


def read_split(spec: DataSpec, split: str, *, check_images: bool = True) -> list[Sample]:
    """Every image of `split` with its boxes, checked; DatasetError listing what is wrong."""
    folders = spec.splits.get(split)
    if folders is None:
        raise DatasetError([f"{spec.root}: the dataset has no {split!r} split"])
    images = []
    for folder in folders:
        if not folder.is_dir():
            raise DatasetError([f"{folder}: the {split} images folder does not exist"])
        images += sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not images:
        raise DatasetError([f"{', '.join(map(str, folders))}: the {split} split is empty (no images)"])
    problems: list[str] = []
    samples = []
    for image in images:
        sample = _read_sample(image, len(spec.names), problems, check_images)
        if sample is not None:
            samples.append(sample)
    if problems:
        raise DatasetError(capped(problems, f"in the {split} split"))
    return samples


def capped(problems: list[str], where: str) -> list[str]:
    """The first `MAX_PROBLEMS` problems, and how many more there are."""
    more = len(problems) - MAX_PROBLEMS
    return problems[:MAX_PROBLEMS] + ([f"... and {more} more problems {where}"] if more > 0 else [])


def _read_sample(image: Path, nc: int, problems: list[str], check_image: bool) -> Sample | None:
    labels = label_path(image)
    if not labels.is_file():
        problems.append(f"{labels}: no label file for {image.name} (a background image needs an empty one)")
        return None
    if check_image and cv2.imread(str(image), cv2.IMREAD_REDUCED_COLOR_8) is None:
        problems.append(f"{image}: cannot be read as an image")
        return None
    before = len(problems)
    rows = [_parse_row(labels, n, line, nc, problems) for n, line in enumerate(_lines(labels, problems), 1)]
    if len(problems) > before:
        return None
    kept = [r for r in rows if r is not None]
    boxes = np.array([r[1:] for r in kept], dtype=np.float32).reshape(-1, 4)
    return Sample(image, boxes, np.array([r[0] for r in kept], dtype=np.int64))


def _lines(labels: Path, problems: list[str]) -> list[str]:
    try:
        return labels.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        problems.append(f"{labels}: cannot be read: {exc}")
        return []


def _parse_row(
    labels: Path, n: int, line: str, nc: int, problems: list[str]
) -> tuple[int, float, float, float, float] | None:
    """(class, cx, cy, w, h) of one label row, the box clipped to the image; None for a blank row."""
    fields = line.split()
    if not fields:
        return None
    where = f"{labels}:{n}"
    try:
        values = [float(f) for f in fields]
    except ValueError:
        problems.append(f"{where}: expected 'class cx cy w h' numbers, got {line.strip()[:60]!r}")
        return None
    if len(values) != 5 or not all(math.isfinite(v) for v in values):
        problems.append(f"{where}: expected 5 finite numbers 'class cx cy w h', got {line.strip()[:60]!r}")
        return None
    cls, cx, cy, w, h = values
    if cls != int(cls) or not 0 <= cls < nc:
        problems.append(f"{where}: class {fields[0]} is not one of 0..{nc - 1} (data.yaml names {nc})")
        return None
    x0, y0, x1, y1 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
    if w <= 0 or h <= 0 or min(x0, y0) < -EDGE_TOLERANCE or max(x1, y1) > 1 + EDGE_TOLERANCE:
        problems.append(f"{where}: box {cx:g} {cy:g} {w:g} {h:g} is empty or outside the image (0..1)")
        return None
    x0, y0, x1, y1 = max(x0, 0.0), max(y0, 0.0), min(x1, 1.0), min(y1, 1.0)
    return (int(cls), (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0)


def letterbox(image: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """`image` scaled so its long side is `size`, padded (grey, bottom/right) to multiples of 32.
    Returns (the padded image, the scale, the (width, height) of the scaled image inside it)."""
    h, w = image.shape[:2]
    scale = size / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    pw, ph = math.ceil(nw / 32) * 32, math.ceil(nh / 32) * 32
    out = np.full((ph, pw, 3), 114, dtype=np.uint8)
    out[:nh, :nw] = resized
    return out, scale, (nw, nh)
