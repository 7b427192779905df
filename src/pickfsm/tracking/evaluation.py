"""OTB-style one-pass evaluation (OPE) of trackers (seed 000 §4.2; Wu et al. 2013; Danelljan et al. 2014).

Data: a folder of sequences in the OTB layout, `SEQ/img/0001.jpg …` (jpg or
png, in name order) and `SEQ/groundtruth_rect.txt`, one `x,y,w,h` per frame
separated by commas, tabs or spaces, in OTB's 1-based pixel convention. The
boxes are converted to pickfsm's 0-based convention when read (x − 1, y − 1)
and back when written; every metric below is invariant to that shift.

Protocol, as the OTB toolkit computes it (`calcSeqErrRobust.m`, `calcRectInt.m`,
`perfPlot.m`):

- One pass: the tracker is initialised on frame 1 with its ground-truth box
  and run over the remaining frames; frame 1 counts with the ground-truth box.
- A frame where the tracker gives no box (NaN) or a box with w ≤ 0 or h ≤ 0
  takes the tracker's box of the previous frame (unless that frame's ground
  truth is NaN).
- Centres are x + (w − 1)/2, y + (h − 1)/2; the overlap is OTB's pixel-count
  IoU: intersection max(0, min(r₁, r₂) − max(l₁, l₂) + 1) per axis, with
  r = x + w − 1, over the union w₁h₁ + w₂h₂ − intersection.
- A ground-truth row with any of x, y, w, h ≤ 0 or NaN is invalid: its overlap
  is −1 and its centre error is −1. So, as in the OTB toolkit, such a frame
  counts as a *failure* at every overlap threshold and as a *success* at
  every centre-error threshold, and it stays in the frame count. Beyond OTB,
  a row with ±inf or a value over `ABSURD_FACTOR` (100) times the image size
  (x or w over 100 widths, y or h over 100 heights) is invalid the same way,
  so no metric is ever NaN or infinite.
- Precision curve: the share of frames with centre error ≤ t for t = 0, 1, …,
  50 px; `precision20` is its value at 20 px.
- Success curve: the share of frames with overlap strictly greater than t for
  t = 0, 0.05, …, 1 (21 points); `auc` is the mean of those 21 points and
  `op50` (overlap precision at t₀ = 0.5, the seed's OP) is the value at 0.5.
- `cle` (centre location error, the seed's CLE) is the mean centre error over
  the frames with valid ground truth.
- Curves are computed per sequence (averaged over the runs when `runs` > 1;
  a tracker with a random initialisation gets another seed in each run),
  then averaged over the sequences; `cle` likewise. `fps` is frames over the
  tracker's own time (init and updates, not image decoding), over all runs.

Checked before any tracker runs (`read_sequence`; each problem is an
`EvaluationError`, one line naming the file and, for ground truth, the row):

- the ground truth is a regular file (never a FIFO or a device, which would
  block) of at most `MAX_GROUNDTRUTH_BYTES`, UTF-8 text, 4 numbers a row, one
  row per frame;
- every frame's size, read from its header (PNG, JPEG, BMP; other files are
  decoded), equals the first frame's; a frame that cannot be read is named;
- the first box, which every tracker starts from, is finite, has at least
  `MIN_FIRST_BOX_SIDE` × `MIN_FIRST_BOX_SIDE` px (5: OpenCV's MIL and
  Boosting never return from a 4×4 box) inside the first frame, and at least
  `MIN_FIRST_BOX_INSIDE` (half) of its area inside it, which also refuses a
  box absurdly larger than the image.

A frame whose header passed but which cannot be decoded in the run stops the
evaluation with an EvaluationError naming it.

Trackers are guarded (`run_tracker`): an update that raises or gives a box
that is not 4 finite numbers with w, h > 0 within `ABSURD_FACTOR` times the
image is "no box" for that frame (OTB then takes the previous box) and is
counted as a failed update; an init (or the tracker's construction) that
raises leaves the run with no box after frame 1 and is counted as a failed
init. Both are in `summary.json` (`failed_updates`, `failed_inits`, `notes`)
and in `results.md`. A tracker that never returns cannot be stopped from
here: the checks above and the clipping of OpenCV's init boxes
(`opencv_peers`) keep the degenerate boxes known to hang them away.
"""

from __future__ import annotations

import functools
import inspect
import io
import json
import math
import re
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickfsm.safeio import FileProblem, describe_os_error, read_input, write_atomic

from .opencv_peers import MIN_SIDE

OVERLAP_THRESHOLDS = np.linspace(0.0, 1.0, 21)
ERROR_THRESHOLDS = np.arange(0, 51, dtype=float)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
_SPLIT = re.compile(r"[,\t ]+")

# The first box's least width and height inside the image: OpenCV's MIL and Boosting never
# return from init on 4x4 px, CSRT and MOSSE assert on 1x1; every tracker here survives 5x5.
MIN_FIRST_BOX_SIDE = MIN_SIDE
# The least share of the first box's area inside the first frame: a tracker starts from what
# it sees, and a target mostly outside the image (or a box far larger than it) is no start.
MIN_FIRST_BOX_INSIDE = 0.5
# A box coordinate or size beyond this many image sizes is no box (ground truth or tracker).
ABSURD_FACTOR = 100.0
# OTB's longest sequences have a few thousand rows of ~20 bytes; this leaves 50x room.
MAX_GROUNDTRUTH_BYTES = 4 * 1024 * 1024


class EvaluationError(ValueError):
    """A sequence folder or result that cannot be evaluated; the message says which and why."""


class ReportError(EvaluationError):
    """The report could not be written whole; `written` are the files complete before it failed."""

    def __init__(self, message: str, written: list[Path]) -> None:
        super().__init__(message)
        self.written = written


# ----------------------------------------------------------------------- reading OTB folders


def read_groundtruth(path: Path) -> np.ndarray:
    """(N, 4) float boxes of an OTB ground-truth file, as written (1-based)."""
    if not path.exists() and not path.is_symlink():
        raise EvaluationError(f"{path}: no ground truth (groundtruth_rect.txt is missing)")
    try:  # only a regular file of bounded size: a FIFO or a device would block or never end
        data = read_input(path, max_bytes=MAX_GROUNDTRUTH_BYTES)
    except FileProblem as exc:
        raise EvaluationError(str(exc)) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise EvaluationError(
            f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "expected rows of x,y,w,h numbers"
        ) from None
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        parts = [p for p in _SPLIT.split(line) if p]
        if len(parts) != 4:
            raise EvaluationError(f"{path}:{n}: expected 4 numbers x,y,w,h, got {len(parts)}: {line[:60]!r}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise EvaluationError(f"{path}:{n}: not a number in {line[:60]!r}") from None
    if not rows:
        raise EvaluationError(f"{path}: no boxes in the ground truth")
    return np.array(rows, dtype=float)


@dataclass
class OTBSequence:
    name: str
    frames: list[Path]
    groundtruth: np.ndarray  # (N, 4), 1-based OTB boxes as in the file
    size: tuple[int, int] | None = None  # (width, height) of every frame; None: not checked

    def __len__(self) -> int:
        return len(self.frames)

    def box(self, i: int) -> tuple[float, float, float, float]:
        """Frame i's ground truth in pickfsm's 0-based convention."""
        x, y, w, h = self.groundtruth[i]
        return (float(x - 1.0), float(y - 1.0), float(w), float(h))

    def image(self, i: int) -> np.ndarray:
        """Frame i as HxWx3 uint8 RGB."""
        img = cv2.imread(str(self.frames[i]), cv2.IMREAD_COLOR)
        if img is None:
            raise EvaluationError(f"{self.frames[i]}: cannot be read as an image")
        if self.size is not None and (img.shape[1], img.shape[0]) != self.size:
            raise EvaluationError(
                f"{self.frames[i]}: decoded as {img.shape[1]}x{img.shape[0]} px, "
                f"but the sequence's frames are {self.size[0]}x{self.size[1]} px"
            )
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def rows_invalid_beyond_otb(self) -> list[int]:
        """1-based ground-truth rows that OTB would score but the extended rule makes invalid (inf, absurd)."""
        with np.errstate(invalid="ignore"):
            otb_valid = np.all(self.groundtruth > 0, axis=1)
        return [int(i) + 1 for i in np.flatnonzero(otb_valid & ~valid_rows(self.groundtruth, self.size))]


def read_sequence(folder: Path) -> OTBSequence:
    if not folder.is_dir():
        raise EvaluationError(f"{folder}: no such sequence folder")
    img_dir = folder / "img"
    if not img_dir.is_dir():
        raise EvaluationError(f"{folder}: no img/ folder of frames")
    frames = sorted(p for p in _entries(img_dir) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not frames:
        raise EvaluationError(f"{img_dir}: no frames (.jpg or .png)")
    gt_path = folder / "groundtruth_rect.txt"
    gt = read_groundtruth(gt_path)
    if len(gt) != len(frames):
        raise EvaluationError(
            f"{folder.name}: {len(frames)} frames in img/ but {len(gt)} boxes in groundtruth_rect.txt"
        )
    size = check_frame_sizes(frames)
    problem = first_box_problem(gt[0], size)
    if problem:
        raise EvaluationError(f"{gt_path}:1: the first box must be valid to start from: {problem}")
    return OTBSequence(folder.name, frames, gt, size)


def _entries(folder: Path) -> list[Path]:
    try:
        return list(folder.iterdir())
    except OSError as exc:
        raise EvaluationError(f"{folder}: cannot be read: {describe_os_error(exc)}") from None


def check_frame_sizes(frames: list[Path]) -> tuple[int, int]:
    """The frames' common (width, height), from their headers; refuses frames of another size
    (a tracker's state is sized to the first frame) and frames that are no image."""
    first = header_size(frames[0])
    for p in frames[1:]:
        size = header_size(p)
        if size != first:
            raise EvaluationError(
                f"{p}: {size[0]}x{size[1]} px, but the first frame {frames[0].name} is "
                f"{first[0]}x{first[1]} px; all frames of a sequence must be the same size"
            )
    # The size the trackers will see: OpenCV applies a JPEG's EXIF orientation when decoding.
    img = cv2.imread(str(frames[0]), cv2.IMREAD_COLOR)
    if img is None:
        raise EvaluationError(f"{frames[0]}: cannot be read as an image")
    return img.shape[1], img.shape[0]


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (SOF0-SOF15 but DHT C4, JPG C8 and DAC CC), which hold the size.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def header_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file, from its header for PNG, JPEG and BMP (no decoding),
    by decoding otherwise. Raises EvaluationError when it is no image."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
            size = _jpeg_size(fh) if head.startswith(b"\xff\xd8") else _png_or_bmp_size(head)
    except OSError as exc:
        raise EvaluationError(f"{path}: cannot be read: {describe_os_error(exc)}") from None
    if size is None or min(size) <= 0:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR) if cv2.haveImageReader(str(path)) else None
        if img is None:
            raise EvaluationError(f"{path}: cannot be read as an image")
        size = (img.shape[1], img.shape[0])
    return size


def _png_or_bmp_size(head: bytes) -> tuple[int, int] | None:
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return w, h
    if head.startswith(b"BM") and len(head) == 26 and struct.unpack("<I", head[14:18])[0] >= 40:
        w, h = struct.unpack("<ii", head[18:26])
        return w, abs(h)  # a negative height: rows stored top-down
    return None


def _jpeg_size(fh: Any) -> tuple[int, int] | None:
    """Walk the JPEG's marker segments to its start-of-frame; None if the file ends or breaks first."""
    fh.seek(2)
    for _ in range(10_000):  # a bound, so that no broken file can keep us here
        if fh.read(1) != b"\xff":
            return None
        marker = fh.read(1)
        while marker == b"\xff":  # fill bytes before the marker
            marker = fh.read(1)
        if not marker or marker[0] == 0xD9:  # the end of the image before any frame header
            return None
        if marker[0] == 0x01 or 0xD0 <= marker[0] <= 0xD8:  # markers without a length field
            continue
        seg = fh.read(7)
        if len(seg) < 2:
            return None
        if marker[0] in _JPEG_SOF:
            if len(seg) < 7:
                return None
            h, w = struct.unpack(">HH", seg[3:7])
            return w, h
        length = struct.unpack(">H", seg[:2])[0]
        if length < 2:
            return None
        fh.seek(length - 2 - (len(seg) - 2), 1)
    return None


def first_box_problem(row: np.ndarray, size: tuple[int, int]) -> str | None:
    """Why the first ground-truth row (1-based OTB) cannot start a tracker, or None."""
    width, height = size
    x, y, w, h = (float(v) for v in row)
    shown = ",".join(f"{v:g}" for v in row)
    need = f"trackers need at least {MIN_FIRST_BOX_SIDE}x{MIN_FIRST_BOX_SIDE} px"
    if not all(math.isfinite(v) for v in (x, y, w, h)):
        return f"{shown} is not finite"
    if w < MIN_FIRST_BOX_SIDE or h < MIN_FIRST_BOX_SIDE:
        return f"{shown} is {w:g}x{h:g} px; {need}"
    # The part inside the image, in 0-based pixel coordinates (OTB's x, y are 1-based).
    iw = max(0.0, min(x - 1 + w, width) - max(x - 1, 0.0))
    ih = max(0.0, min(y - 1 + h, height) - max(y - 1, 0.0))
    where = f"{shown} ({w:g}x{h:g} px) in the {width}x{height} px first frame"
    if iw < MIN_FIRST_BOX_SIDE or ih < MIN_FIRST_BOX_SIDE:
        return f"{where} has {iw:g}x{ih:g} px inside it; {need}"
    share = iw * ih / (w * h)
    if share < MIN_FIRST_BOX_INSIDE:
        need_pct = 100 * MIN_FIRST_BOX_INSIDE
        return f"{where} has only {100 * share:.0f}% of its area inside it; at least {need_pct:.0f}% must be"
    return None


def read_dataset(folder: Path, only: Sequence[str] | None = None) -> list[OTBSequence]:
    """Every sequence under `folder` (or `folder` itself when it is one sequence)."""
    if not folder.exists():
        raise EvaluationError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise EvaluationError(f"{folder}: not a folder; give the folder of OTB sequences")
    if (folder / "img").is_dir() or (folder / "groundtruth_rect.txt").exists():
        dirs = [folder]
    else:
        dirs = sorted(
            d
            for d in _entries(folder)
            if d.is_dir() and ((d / "img").exists() or (d / "groundtruth_rect.txt").exists())
        )
        if not dirs:
            raise EvaluationError(f"{folder}: no sequences (folders with img/ and groundtruth_rect.txt)")
    if only:  # only the chosen sequences are read (and checked)
        unknown = [n for n in only if n not in {d.name for d in dirs}]
        if unknown:
            raise EvaluationError(f"--sequences: no sequence {', '.join(unknown)} in {folder}")
        dirs = [d for d in dirs if d.name in set(only)]
    return [read_sequence(d) for d in dirs]


def to_otb(boxes: np.ndarray) -> np.ndarray:
    """0-based boxes (N, 4) to OTB's 1-based convention (NaN rows stay NaN)."""
    out = np.array(boxes, dtype=float, copy=True)
    out[:, :2] += 1.0
    return out


def boxes_text(boxes: np.ndarray) -> str:
    """Boxes (0-based, NaN rows for none) as the text of an OTB result file (1-based)."""
    lines = []
    for x, y, w, h in boxes:
        lines.append("NaN,NaN,NaN,NaN" if not np.isfinite(x) else f"{x + 1:.2f},{y + 1:.2f},{w:.2f},{h:.2f}")
    return "\n".join(lines) + "\n"


def write_boxes(path: Path, boxes: np.ndarray) -> None:
    """Boxes (0-based, NaN rows for none) as an OTB result file (1-based), written whole."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, boxes_text(boxes))


# ----------------------------------------------------------------------- the OTB metrics


def rect_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """OTB's calcRectInt: pixel-count IoU of (N, 4) x, y, w, h boxes."""
    ra, rb = a[:, 0] + a[:, 2] - 1, b[:, 0] + b[:, 2] - 1
    ta, tb = a[:, 1] + a[:, 3] - 1, b[:, 1] + b[:, 3] - 1
    iw = np.maximum(0.0, np.minimum(ra, rb) - np.maximum(a[:, 0], b[:, 0]) + 1)
    ih = np.maximum(0.0, np.minimum(ta, tb) - np.maximum(a[:, 1], b[:, 1]) + 1)
    inter = iw * ih
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def repair_results(results: np.ndarray, groundtruth: np.ndarray) -> np.ndarray:
    """OTB's handling of missing boxes: the previous box; frame 1 is the ground truth.
    A box with a NaN or ±inf anywhere is missing too (OTB looks at NaN rows only)."""
    res = np.array(results, dtype=float, copy=True)
    for i in range(1, len(res)):
        r = res[i]
        bad = not bool(np.all(np.isfinite(r))) or bool(r[2] <= 0) or bool(r[3] <= 0)
        if bad and not np.any(np.isnan(groundtruth[i])):
            res[i] = res[i - 1]
    res[0] = groundtruth[0]
    return res


@dataclass
class SequenceErrors:
    overlap: np.ndarray  # (N,), −1 where the ground truth is invalid
    centre_error: np.ndarray  # (N,), −1 where the ground truth is invalid
    valid: np.ndarray  # (N,) bool


def valid_rows(groundtruth: np.ndarray, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """(N,) bool: OTB's valid rows (x, y, w, h all > 0; NaN compares False), less the rows with
    ±inf and, given the image's (width, height), values beyond ABSURD_FACTOR times it."""
    gt = np.asarray(groundtruth, dtype=float)
    with np.errstate(invalid="ignore"):
        valid = np.all(gt > 0, axis=1) & np.all(np.isfinite(gt), axis=1)
        if image_size is not None:
            w, h = image_size
            valid &= np.all(gt <= ABSURD_FACTOR * np.array([w, h, w, h], dtype=float), axis=1)
    return valid


def sequence_errors(
    results: np.ndarray, groundtruth: np.ndarray, image_size: tuple[int, int] | None = None
) -> SequenceErrors:
    """OTB's calcSeqErrRobust; both in OTB's 1-based convention (its validity test x, y, w, h > 0
    is stated there: a box touching the image's left or top edge has x or y = 1). With the
    image's (width, height), absurd ground-truth rows are invalid too (`valid_rows`)."""
    gt = np.asarray(groundtruth, dtype=float)
    if len(results) != len(gt):
        raise EvaluationError(f"{len(results)} result boxes for {len(gt)} ground-truth boxes")
    res = repair_results(results, gt)
    valid = valid_rows(gt, image_size)
    with np.errstate(invalid="ignore", over="ignore"):  # inf rows are invalid; their errors are dropped below
        c_gt = gt[:, :2] + (gt[:, 2:] - 1) / 2
        c = res[:, :2] + (res[:, 2:] - 1) / 2
        err = np.sqrt(((c - c_gt) ** 2).sum(axis=1))
    overlap = -np.ones(len(gt))
    overlap[valid] = rect_overlap(res[valid], gt[valid])
    err = np.where(valid, err, -1.0)
    # A box that stayed NaN (the tracker never gave one) is a failure everywhere.
    overlap = np.where(np.isnan(overlap), 0.0, overlap)
    err = np.where(np.isnan(err), np.inf, err)
    return SequenceErrors(overlap, err, valid)


def success_curve(e: SequenceErrors) -> np.ndarray:
    n = len(e.overlap)
    return np.array([(e.overlap > t).sum() / n for t in OVERLAP_THRESHOLDS])


def precision_curve(e: SequenceErrors) -> np.ndarray:
    n = len(e.centre_error)
    return np.array([(e.centre_error <= t).sum() / n for t in ERROR_THRESHOLDS])


def mean_cle(e: SequenceErrors) -> float:
    v = e.centre_error[e.valid]
    return float(v.mean()) if len(v) else float("nan")


@dataclass
class Scores:
    """Per-sequence (or mean) scores and curves of one tracker."""

    success: np.ndarray
    precision: np.ndarray
    cle: float
    fps: float

    @property
    def op50(self) -> float:
        return float(self.success[10])

    @property
    def auc(self) -> float:
        return float(self.success.mean())

    @property
    def precision20(self) -> float:
        return float(self.precision[20])

    def as_json(self) -> dict[str, float | None]:
        def num(v: float) -> float | None:
            return None if not math.isfinite(v) else round(float(v), 6)

        return {
            "op50": num(self.op50),
            "cle": num(self.cle),
            "precision20": num(self.precision20),
            "auc": num(self.auc),
            "fps": num(self.fps),
        }


@dataclass
class TrackerResult:
    name: str
    sequences: dict[str, Scores]
    boxes: dict[str, np.ndarray]  # first run's boxes per sequence (0-based, NaN for none)
    frames: int = 0
    seconds: float = 0.0
    failed_updates: int = 0  # updates that raised or gave no usable box, over all runs
    failed_inits: int = 0  # runs whose init raised
    notes: list[str] = field(default_factory=list)  # what failed where, one line each

    def failure_line(self) -> str | None:
        """One line on this tracker's failures, or None when it had none."""
        if not self.failed_updates and not self.failed_inits:
            return None
        return (
            f"{self.name}: failed updates: {self.failed_updates}, failed inits: {self.failed_inits} "
            f"({'; '.join(self.notes[:3])}{'; ...' if len(self.notes) > 3 else ''})"
        )

    @property
    def mean(self) -> Scores:
        s = list(self.sequences.values())
        fps = self.frames / self.seconds if self.seconds > 0 else float("inf")
        cles = [x.cle for x in s if math.isfinite(x.cle)]
        return Scores(
            np.mean([x.success for x in s], axis=0),
            np.mean([x.precision for x in s], axis=0),
            float(np.mean(cles)) if cles else float("nan"),
            fps,
        )


@dataclass
class EvaluationResult:
    trackers: dict[str, TrackerResult] = field(default_factory=dict)
    runs: int = 1

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, tr in self.trackers.items():
            entry: dict[str, Any] = tr.mean.as_json()
            entry["failed_updates"] = tr.failed_updates
            entry["failed_inits"] = tr.failed_inits
            entry["notes"] = list(tr.notes)
            entry["sequences"] = {seq: sc.as_json() for seq, sc in tr.sequences.items()}
            out[name] = entry
        return {"trackers": out}

    def markdown_table(self) -> str:
        lines = [
            "| tracker | OP@0.5 (%) | CLE (px) | precision@20 (%) | AUC (%) | FPS |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for name, tr in self.trackers.items():
            m = tr.mean
            lines.append(
                f"| {name} | {100 * m.op50:.1f} | {m.cle:.1f} | {100 * m.precision20:.1f} | "
                f"{100 * m.auc:.1f} | {m.fps:.0f} |"
            )
        return "\n".join(lines)

    def markdown(self) -> str:
        names = list(self.trackers)
        seqs = list(next(iter(self.trackers.values())).sequences) if names else []
        out = [
            f"# One-pass evaluation ({len(seqs)} sequences, {self.runs} run(s) each)",
            "",
            self.markdown_table(),
            "",
            "## Per sequence: OP@0.5 (%) / CLE (px)",
            "",
            "| sequence | " + " | ".join(names) + " |",
            "|---|" + "---:|" * len(names),
        ]
        for s in seqs:
            cells = [
                f"{100 * self.trackers[n].sequences[s].op50:.0f} / {self.trackers[n].sequences[s].cle:.1f}"
                for n in names
            ]
            out.append(f"| {s} | " + " | ".join(cells) + " |")
        failed = [tr for tr in self.trackers.values() if tr.failed_updates or tr.failed_inits]
        if failed:
            out += ["", "## Tracker failures (no box for those frames; OTB takes the previous box)", ""]
            for tr in failed:
                out.append(f"- {tr.name}: failed updates: {tr.failed_updates}, failed inits: {tr.failed_inits}")
                out += [f"  - {note}" for note in tr.notes]
        out += [
            "",
            "Protocol: OTB one-pass evaluation (see pickfsm.tracking.evaluation): precision at 20 px "
            "over centre-error thresholds 0-50 px; success = IoU > t for t = 0, 0.05, ..., 1; AUC = mean "
            "of the 21 success points; OP@0.5 = success at 0.5; curves averaged per sequence, then over "
            "sequences.",
        ]
        return "\n".join(out) + "\n"


# ----------------------------------------------------------------------- running trackers


@dataclass
class TrackerRun:
    """One pass of one tracker over one sequence."""

    boxes: np.ndarray  # (N, 4) 0-based, NaN where the tracker gave no (usable) box
    seconds: float  # the tracker's own time: init and updates
    frames: int  # frames handed to the tracker (1 when its init failed)
    init_error: str | None = None  # why init (or making the tracker) raised
    failed_updates: int = 0
    first_failed_update: str | None = None  # "frame K: why"


def run_tracker(make: Callable[[], Any], seq: OTBSequence) -> TrackerRun:
    """One guarded pass over a sequence with the tracker `make()` builds: whatever the tracker
    does wrong on a frame is no box there, and counted; an init that raises ends the run."""
    n = len(seq)
    boxes = np.full((n, 4), np.nan)
    boxes[0] = seq.box(0)
    first = seq.image(0)
    t0 = time.perf_counter()
    try:
        tracker = make()
        tracker.init(first, seq.box(0))
    except Exception as exc:  # noqa: BLE001 - any tracker error is that tracker's failure, not ours
        return TrackerRun(boxes, time.perf_counter() - t0, 1, init_error=describe_error(exc))
    spent = time.perf_counter() - t0
    run = TrackerRun(boxes, 0.0, n)
    for i in range(1, n):
        img = seq.image(i)
        t0 = time.perf_counter()
        try:
            box = usable_box(tracker.update(img), seq.size or (img.shape[1], img.shape[0]))
        except Exception as exc:  # noqa: BLE001 - as above
            run.failed_updates += 1
            run.first_failed_update = run.first_failed_update or f"frame {i + 1}: {describe_error(exc)}"
            box = None
        spent += time.perf_counter() - t0
        if box is not None:
            boxes[i] = box
    run.seconds = spent
    return run


def usable_box(result: Any, image_size: tuple[int, int]) -> np.ndarray | None:
    """The box of a tracker's TrackResult; None when the tracker says it has none. Raises
    ValueError for a box that is not 4 finite numbers with w, h > 0 within ABSURD_FACTOR
    image sizes (a tracker gone wrong: counted as a failed update)."""
    if result.box is None:
        return None
    try:
        box = np.asarray(result.box, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"a box that is not numbers: {result.box!r:.60}") from None
    if box.shape != (4,):
        raise ValueError(f"a box of shape {box.shape}, not 4 numbers x, y, w, h")
    if not np.all(np.isfinite(box)):
        raise ValueError(f"a box that is not finite: {box.tolist()}")
    if box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"a box with w or h <= 0: {box.tolist()}")
    w, h = image_size
    if np.any(np.abs(box) > ABSURD_FACTOR * np.array([w, h, w, h], dtype=float)):
        raise ValueError(f"a box beyond {ABSURD_FACTOR:g}x the {w}x{h} image: {box.tolist()}")
    return box


def describe_error(exc: BaseException) -> str:
    """`TypeName: message` on one short line (OpenCV's messages span lines; its type is cv2.error)."""
    kind = type(exc).__name__
    if type(exc).__module__ not in ("builtins", "__main__"):
        kind = f"{type(exc).__module__.split('.')[0]}.{kind}"
    text = " ".join(str(exc).split())
    return f"{kind}: {text}"[:200] if text else kind


def _make(make: Callable[..., Any], run: int) -> Any:
    """A fresh tracker for run `run`: a factory that takes the run index (`make_tracker_factory`'s:
    stochastic trackers get another seed per run) gets it."""
    try:
        takes_run = "run" in inspect.signature(make).parameters
    except (TypeError, ValueError):
        takes_run = False
    return make(run=run) if takes_run else make()


def evaluate(
    sequences: Sequence[OTBSequence],
    factories: dict[str, Callable[..., Any]],
    runs: int = 1,
    on_run: Callable[[str, str], None] | None = None,
) -> EvaluationResult:
    if not sequences:
        raise EvaluationError("no sequences to evaluate")
    result = EvaluationResult(runs=runs)
    for name, make in factories.items():
        tr = TrackerResult(name, {}, {})
        for seq in sequences:
            gt = seq.groundtruth  # OTB's 1-based convention: its validity rule (x, y > 0) is stated there
            succ, prec, cles = [], [], []
            frames, seconds = 0, 0.0
            for r in range(runs):
                run = run_tracker(functools.partial(_make, make, r), seq)
                if r == 0:
                    tr.boxes[seq.name] = run.boxes
                e = sequence_errors(to_otb(run.boxes), gt, seq.size)
                succ.append(success_curve(e))
                prec.append(precision_curve(e))
                cles.append(mean_cle(e))
                frames += run.frames
                seconds += run.seconds
                _count_failures(tr, run, seq.name + (f" run {r + 1}" if runs > 1 else ""))
                if on_run is not None:
                    on_run(name, seq.name)
            fps = frames / seconds if seconds > 0 else float("inf")
            tr.sequences[seq.name] = Scores(np.mean(succ, axis=0), np.mean(prec, axis=0), float(np.mean(cles)), fps)
            tr.frames += frames
            tr.seconds += seconds
        result.trackers[name] = tr
    return result


def _count_failures(tr: TrackerResult, run: TrackerRun, where: str) -> None:
    if run.init_error is not None:
        tr.failed_inits += 1
        tr.notes.append(f"{where}: init failed, no box after frame 1: {run.init_error}")
    if run.failed_updates:
        tr.failed_updates += run.failed_updates
        tr.notes.append(f"{where}: {run.failed_updates} failed update(s), the first at {run.first_failed_update}")


# ----------------------------------------------------------------------- the report


def write_report(result: EvaluationResult, out_dir: Path) -> list[Path]:
    """summary.json, results.md, the box files and the plots, most valuable first, each written
    whole (`write_atomic`). Returns the report's main files; raises ReportError naming the
    file that could not be written and carrying those that were."""
    written: list[Path] = []

    def put(path: Path, data: str | bytes) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, data)
        except FileProblem as exc:
            raise ReportError(str(exc), written) from None
        except OSError as exc:  # a full disk, a permission, a file where a folder should be
            raise ReportError(f"{path}: cannot be written: {describe_os_error(exc)}", written) from None
        written.append(path)

    put(out_dir / "summary.json", json.dumps(result.summary(), indent=2) + "\n")
    put(out_dir / "results.md", result.markdown())
    for name, tr in result.trackers.items():
        for seq, boxes in tr.boxes.items():
            put(out_dir / "results" / name / f"{seq}.txt", boxes_text(boxes))
    curves = {n: t.mean for n, t in result.trackers.items()}
    n_seq = len(next(iter(result.trackers.values())).sequences) if result.trackers else 0
    put(
        out_dir / "precision.png",
        plot_png(
            ERROR_THRESHOLDS,
            {f"{n} [{100 * m.precision20:.1f}]": m.precision for n, m in curves.items()},
            f"Precision plots of OPE ({n_seq} sequences)",
            "Location error threshold (px)",
            "Precision",
        ),
    )
    put(
        out_dir / "success.png",
        plot_png(
            OVERLAP_THRESHOLDS,
            {f"{n} [{100 * m.auc:.1f}]": m.success for n, m in curves.items()},
            f"Success plots of OPE ({n_seq} sequences)",
            "Overlap threshold",
            "Success rate",
        ),
    )
    return [p for p in written if p.parent == out_dir]


COLOURS = [
    (0, 0, 220),
    (220, 0, 0),
    (0, 160, 0),
    (0, 140, 230),
    (160, 0, 160),
    (120, 120, 0),
    (60, 60, 60),
    (0, 200, 200),
    (200, 100, 0),
    (130, 0, 255),
    (0, 90, 140),
    (180, 180, 180),
]  # BGR


def plot_png(x: np.ndarray, curves: dict[str, np.ndarray], title: str, xlabel: str, ylabel: str) -> bytes:
    """A line plot as PNG bytes (written by the caller, whole): matplotlib when it is installed,
    OpenCV drawing otherwise."""
    order = sorted(curves, key=lambda k: -float(np.mean(curves[k])))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return _plot_opencv(x, {k: curves[k] for k in order}, title, xlabel, ylabel)
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    for i, k in enumerate(order):
        b, g, r = COLOURS[i % len(COLOURS)]
        ax.plot(x, curves[k], color=(r / 255, g / 255, b / 255), lw=2, label=k)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel, ylim=(0, 1), xlim=(x[0], x[-1]))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if x[-1] > 1 else "lower left")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _plot_opencv(x: np.ndarray, curves: dict[str, np.ndarray], title: str, xlabel: str, ylabel: str) -> bytes:
    W, H = 640, 480
    left, right, top, bottom = 70, 20, 40, 60
    img = np.full((H, W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    pw, ph = W - left - right, H - top - bottom

    def to_px(xv: float, yv: float) -> tuple[int, int]:
        u = left + (xv - x[0]) / (x[-1] - x[0]) * pw
        v = top + (1.0 - yv) * ph
        return int(round(u)), int(round(v))

    for k in range(11):
        yv = k / 10
        _, v = to_px(x[0], yv)
        cv2.line(img, (left, v), (left + pw, v), (225, 225, 225), 1)
        cv2.putText(img, f"{yv:.1f}", (left - 38, v + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        xv = x[0] + (x[-1] - x[0]) * k / 10
        u, _ = to_px(xv, 0)
        cv2.line(img, (u, top), (u, top + ph), (225, 225, 225), 1)
        label = f"{xv:.0f}" if x[-1] > 1 else f"{xv:.1f}"
        cv2.putText(img, label, (u - 10, top + ph + 20), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (left + pw, top + ph), (0, 0, 0), 1)
    (tw, _), _ = cv2.getTextSize(title, font, 0.6, 1)
    cv2.putText(img, title, ((W - tw) // 2, 25), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    (tw, _), _ = cv2.getTextSize(xlabel, font, 0.5, 1)
    cv2.putText(img, xlabel, (left + (pw - tw) // 2, H - 15), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    ylab = np.full((30, ph, 3), 255, np.uint8)
    (tw, _), _ = cv2.getTextSize(ylabel, font, 0.5, 1)
    cv2.putText(ylab, ylabel, ((ph - tw) // 2, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    img[top : top + ph, 2:32] = cv2.rotate(ylab, cv2.ROTATE_90_COUNTERCLOCKWISE)
    for i, y in enumerate(curves.values()):
        colour = COLOURS[i % len(COLOURS)]
        pts = np.array([to_px(float(a), float(b)) for a, b in zip(x, y, strict=False)], np.int32)
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
    # Legend, best first, in the corner the curves leave free.
    lx = left + pw - 190 if x[-1] > 1 else left + 10
    ly = top + ph - 20 * len(curves) - 10
    cv2.rectangle(img, (lx - 5, ly - 6), (lx + 180, ly + 20 * len(curves) + 2), (255, 255, 255), -1)
    cv2.rectangle(img, (lx - 5, ly - 6), (lx + 180, ly + 20 * len(curves) + 2), (160, 160, 160), 1)
    for i, name in enumerate(curves):
        colour = COLOURS[i % len(COLOURS)]
        yy = ly + 20 * i + 10
        cv2.line(img, (lx, yy - 4), (lx + 25, yy - 4), colour, 2, cv2.LINE_AA)
        cv2.putText(img, name, (lx + 32, yy), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise EvaluationError("the plot could not be encoded as PNG")
    return png.tobytes()
