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
  every centre-error threshold, and it stays in the frame count.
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
"""

from __future__ import annotations

import inspect
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

OVERLAP_THRESHOLDS = np.linspace(0.0, 1.0, 21)
ERROR_THRESHOLDS = np.arange(0, 51, dtype=float)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
_SPLIT = re.compile(r"[,\t ]+")


class EvaluationError(ValueError):
    """A sequence folder or result that cannot be evaluated; the message says which and why."""


# ----------------------------------------------------------------------- reading OTB folders


def read_groundtruth(path: Path) -> np.ndarray:
    """(N, 4) float boxes of an OTB ground-truth file, as written (1-based)."""
    if not path.is_file():
        raise EvaluationError(f"{path}: no ground truth (groundtruth_rect.txt is missing)")
    rows = []
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise EvaluationError(f"{path}: cannot be read: {exc.strerror}") from None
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
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_sequence(folder: Path) -> OTBSequence:
    if not folder.is_dir():
        raise EvaluationError(f"{folder}: no such sequence folder")
    img_dir = folder / "img"
    if not img_dir.is_dir():
        raise EvaluationError(f"{folder}: no img/ folder of frames")
    frames = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not frames:
        raise EvaluationError(f"{img_dir}: no frames (.jpg or .png)")
    gt = read_groundtruth(folder / "groundtruth_rect.txt")
    if len(gt) != len(frames):
        raise EvaluationError(
            f"{folder.name}: {len(frames)} frames in img/ but {len(gt)} boxes in groundtruth_rect.txt"
        )
    g0 = gt[0]
    if not np.all(np.isfinite(g0)) or g0[2] <= 0 or g0[3] <= 0:
        raise EvaluationError(f"{folder / 'groundtruth_rect.txt'}:1: the first box must be valid to start from")
    for p in frames:
        if not cv2.haveImageReader(str(p)):
            raise EvaluationError(f"{p}: cannot be read as an image")
    return OTBSequence(folder.name, frames, gt)


def read_dataset(folder: Path, only: Sequence[str] | None = None) -> list[OTBSequence]:
    """Every sequence under `folder` (or `folder` itself when it is one sequence)."""
    if not folder.is_dir():
        raise EvaluationError(f"{folder}: no such folder")
    if (folder / "img").is_dir() or (folder / "groundtruth_rect.txt").exists():
        seqs = [read_sequence(folder)]
    else:
        dirs = sorted(d for d in folder.iterdir() if d.is_dir() and ((d / "img").exists() or
                                                                     (d / "groundtruth_rect.txt").exists()))  # fmt: skip
        if not dirs:
            raise EvaluationError(f"{folder}: no sequences (folders with img/ and groundtruth_rect.txt)")
        seqs = [read_sequence(d) for d in dirs]
    if only:
        names = {s.name for s in seqs}
        unknown = [n for n in only if n not in names]
        if unknown:
            raise EvaluationError(f"--sequences: no sequence {', '.join(unknown)} in {folder}")
        seqs = [s for s in seqs if s.name in set(only)]
    return seqs


def to_otb(boxes: np.ndarray) -> np.ndarray:
    """0-based boxes (N, 4) to OTB's 1-based convention (NaN rows stay NaN)."""
    out = np.array(boxes, dtype=float, copy=True)
    out[:, :2] += 1.0
    return out


def write_boxes(path: Path, boxes: np.ndarray) -> None:
    """Boxes (0-based, NaN rows for none) as an OTB result file (1-based)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for x, y, w, h in boxes:
        lines.append("NaN,NaN,NaN,NaN" if not np.isfinite(x) else f"{x + 1:.2f},{y + 1:.2f},{w:.2f},{h:.2f}")
    path.write_text("\n".join(lines) + "\n")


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
    """OTB's handling of missing boxes: the previous box; frame 1 is the ground truth."""
    res = np.array(results, dtype=float, copy=True)
    for i in range(1, len(res)):
        r = res[i]
        bad = bool(np.all(np.isnan(r))) or bool(r[2] <= 0) or bool(r[3] <= 0)
        if bad and not np.any(np.isnan(groundtruth[i])):
            res[i] = res[i - 1]
    res[0] = groundtruth[0]
    return res


@dataclass
class SequenceErrors:
    overlap: np.ndarray  # (N,), −1 where the ground truth is invalid
    centre_error: np.ndarray  # (N,), −1 where the ground truth is invalid
    valid: np.ndarray  # (N,) bool


def sequence_errors(results: np.ndarray, groundtruth: np.ndarray) -> SequenceErrors:
    """OTB's calcSeqErrRobust; both in OTB's 1-based convention (its validity test x, y, w, h > 0
    is stated there: a box touching the image's left or top edge has x or y = 1)."""
    gt = np.asarray(groundtruth, dtype=float)
    if len(results) != len(gt):
        raise EvaluationError(f"{len(results)} result boxes for {len(gt)} ground-truth boxes")
    res = repair_results(results, gt)
    c_gt = gt[:, :2] + (gt[:, 2:] - 1) / 2
    c = res[:, :2] + (res[:, 2:] - 1) / 2
    err = np.sqrt(((c - c_gt) ** 2).sum(axis=1))
    with np.errstate(invalid="ignore"):
        valid = np.all(gt > 0, axis=1)  # NaN compares False: invalid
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

    def as_json(self) -> dict[str, float]:
        def num(v: float) -> float | None:
            return None if not math.isfinite(v) else round(float(v), 6)

        return {"op50": num(self.op50), "cle": num(self.cle), "precision20": num(self.precision20),  # type: ignore[dict-item]
                "auc": num(self.auc), "fps": num(self.fps)}  # fmt: skip


@dataclass
class TrackerResult:
    name: str
    sequences: dict[str, Scores]
    boxes: dict[str, np.ndarray]  # first run's boxes per sequence (0-based, NaN for none)
    frames: int = 0
    seconds: float = 0.0

    @property
    def mean(self) -> Scores:
        s = list(self.sequences.values())
        fps = self.frames / self.seconds if self.seconds > 0 else float("inf")
        cles = [x.cle for x in s if math.isfinite(x.cle)]
        return Scores(np.mean([x.success for x in s], axis=0), np.mean([x.precision for x in s], axis=0),
                      float(np.mean(cles)) if cles else float("nan"), fps)  # fmt: skip


@dataclass
class EvaluationResult:
    trackers: dict[str, TrackerResult] = field(default_factory=dict)
    runs: int = 1

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, tr in self.trackers.items():
            entry: dict[str, Any] = tr.mean.as_json()
            entry["sequences"] = {seq: sc.as_json() for seq, sc in tr.sequences.items()}
            out[name] = entry
        return {"trackers": out}

    def markdown_table(self) -> str:
        lines = ["| tracker | OP@0.5 (%) | CLE (px) | precision@20 (%) | AUC (%) | FPS |",
                 "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
        for name, tr in self.trackers.items():
            m = tr.mean
            lines.append(f"| {name} | {100 * m.op50:.1f} | {m.cle:.1f} | {100 * m.precision20:.1f} | "
                         f"{100 * m.auc:.1f} | {m.fps:.0f} |")  # fmt: skip
        return "\n".join(lines)

    def markdown(self) -> str:
        names = list(self.trackers)
        seqs = list(next(iter(self.trackers.values())).sequences) if names else []
        out = [f"# One-pass evaluation ({len(seqs)} sequences, {self.runs} run(s) each)", "",
               self.markdown_table(), "", "## Per sequence: OP@0.5 (%) / CLE (px)", "",
               "| sequence | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]  # fmt: skip
        for s in seqs:
            cells = [f"{100 * self.trackers[n].sequences[s].op50:.0f} / {self.trackers[n].sequences[s].cle:.1f}"
                     for n in names]  # fmt: skip
            out.append(f"| {s} | " + " | ".join(cells) + " |")
        out += ["", "Protocol: OTB one-pass evaluation (see pickfsm.tracking.evaluation): precision at 20 px "
                "over centre-error thresholds 0-50 px; success = IoU > t for t = 0, 0.05, ..., 1; AUC = mean "
                "of the 21 success points; OP@0.5 = success at 0.5; curves averaged per sequence, then over "
                "sequences."]  # fmt: skip
        return "\n".join(out) + "\n"


# ----------------------------------------------------------------------- running trackers


def run_tracker(tracker: Any, seq: OTBSequence) -> tuple[np.ndarray, float]:
    """One pass over a sequence: (N, 4) boxes (0-based, NaN where none) and the tracker's seconds."""
    n = len(seq)
    boxes = np.full((n, 4), np.nan)
    first = seq.image(0)
    t0 = time.perf_counter()
    tracker.init(first, seq.box(0))
    spent = time.perf_counter() - t0
    boxes[0] = seq.box(0)
    for i in range(1, n):
        img = seq.image(i)
        t0 = time.perf_counter()
        res = tracker.update(img)
        spent += time.perf_counter() - t0
        if res.box is not None:
            boxes[i] = res.box
    return boxes, spent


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
                boxes, spent = run_tracker(_make(make, r), seq)
                if r == 0:
                    tr.boxes[seq.name] = boxes
                e = sequence_errors(to_otb(boxes), gt)
                succ.append(success_curve(e))
                prec.append(precision_curve(e))
                cles.append(mean_cle(e))
                frames += len(seq)
                seconds += spent
                if on_run is not None:
                    on_run(name, seq.name)
            fps = frames / seconds if seconds > 0 else float("inf")
            tr.sequences[seq.name] = Scores(np.mean(succ, axis=0), np.mean(prec, axis=0), float(np.mean(cles)), fps)
            tr.frames += frames
            tr.seconds += seconds
        result.trackers[name] = tr
    return result


# ----------------------------------------------------------------------- the report


def write_report(result: EvaluationResult, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out_dir / "summary.json"
    p.write_text(json.dumps(result.summary(), indent=2) + "\n")
    paths.append(p)
    p = out_dir / "results.md"
    p.write_text(result.markdown())
    paths.append(p)
    for name, tr in result.trackers.items():
        for seq, boxes in tr.boxes.items():
            write_boxes(out_dir / "results" / name / f"{seq}.txt", boxes)
    curves = {n: t.mean for n, t in result.trackers.items()}
    n_seq = len(next(iter(result.trackers.values())).sequences) if result.trackers else 0
    p = out_dir / "precision.png"
    plot_curves(p, ERROR_THRESHOLDS, {f"{n} [{100 * m.precision20:.1f}]": m.precision for n, m in curves.items()},
                f"Precision plots of OPE ({n_seq} sequences)", "Location error threshold (px)", "Precision")  # fmt: skip
    paths.append(p)
    p = out_dir / "success.png"
    plot_curves(p, OVERLAP_THRESHOLDS, {f"{n} [{100 * m.auc:.1f}]": m.success for n, m in curves.items()},
                f"Success plots of OPE ({n_seq} sequences)", "Overlap threshold", "Success rate")  # fmt: skip
    paths.append(p)
    return paths


COLOURS = [(0, 0, 220), (220, 0, 0), (0, 160, 0), (0, 140, 230), (160, 0, 160), (120, 120, 0), (60, 60, 60),
           (0, 200, 200), (200, 100, 0), (130, 0, 255), (0, 90, 140), (180, 180, 180)]  # BGR  # fmt: skip


def plot_curves(path: Path, x: np.ndarray, curves: dict[str, np.ndarray], title: str, xlabel: str, ylabel: str) -> None:
    """A PNG line plot: matplotlib when it is installed, OpenCV drawing otherwise."""
    order = sorted(curves, key=lambda k: -float(np.mean(curves[k])))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        _plot_opencv(path, x, {k: curves[k] for k in order}, title, xlabel, ylabel)
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    for i, k in enumerate(order):
        b, g, r = COLOURS[i % len(COLOURS)]
        ax.plot(x, curves[k], color=(r / 255, g / 255, b / 255), lw=2, label=k)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel, ylim=(0, 1), xlim=(x[0], x[-1]))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if x[-1] > 1 else "lower left")
    fig.savefig(path)
    plt.close(fig)


def _plot_opencv(path: Path, x: np.ndarray, curves: dict[str, np.ndarray], title: str, xlabel: str, ylabel: str) -> None:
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
    for i, (name, y) in enumerate(curves.items()):
        colour = COLOURS[i % len(COLOURS)]
        pts = np.array([to_px(float(a), float(b)) for a, b in zip(x, y)], np.int32)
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
    cv2.imwrite(str(path), img)
