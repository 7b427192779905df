"""Seed 001 Tables 1–3 on our synthetic bolts: plain YOLOv8n-style vs BoltLite and each
single-module ablation, on the controlled and the challenging test sets, with the depth
segmentation baseline scored on the same images.

Per model: COCO mAP@0.5 and mAP@0.5:0.95 (pycocotools), parameters, and frames per second at batch
1 on one CPU thread, at 320 and 640 (the long side; the network's input is the letterboxed
640×480 camera image), in torch and through onnxruntime. The last lines compare BoltLite with the
plain model (the peer run side by side) and check the issue's goals.

    pickfsm dataset bolts --split controlled --n 300 --seed 41 --out out/det2/controlled_test
    pickfsm dataset bolts --split challenging --n 800 --seed 42 --out out/det2/challenging_test
    python benchmarks/detector.py [--runs runs] [--controlled out/det2/controlled_test]
                                  [--challenging out/det2/challenging_test] [--json out/det2/table.json]

A model is read from RUNS/NAME/best.pt, NAME one of the files in configs/detector/ (train it with
`pickfsm train detector --data ... --config configs/detector/NAME.yaml --out runs/NAME`); a model
not trained yet is listed as such. Every image of a test set is scored (its three subsets).

Trainings take the better part of an hour each on a 2-core CPU, and runs/ is not kept, so a
table can be built over several sessions: `--stored FILE` (an earlier `--json` output) fills the
rows of models not trained here, marked "(stored)" (their FPS is of the machine that measured
them). benchmarks/results/detector_e10.json holds the rows measured so far for the 10-epoch
schedule of the README (imgsz 320, batch 16, seed 0, the README's datasets).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pickfsm.detection.batches import Loaded, load
from pickfsm.detection.checkpoint import build_model, load_checkpoint
from pickfsm.detection.data import DataSpec, Sample, read_split
from pickfsm.detection.evaluate import detect_items, frames_per_second, truth_of
from pickfsm.detection.export import OnnxRunner, onnx_bytes
from pickfsm.detection.metrics import ImageDetections, coco_metrics
from pickfsm.detection.model import parameter_count
from pickfsm.detection.predict import Decoder

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("yolov8n", "boltlite", "boltlite_no_e_c2f", "boltlite_no_lca", "boltlite_no_sa_pan", "boltlite_no_wd_iou")
NAMES = ("M4x20", "M6x30", "M8x40", "M10x50", "M12x60")
SHAPES = {320: (256, 320), 640: (480, 640)}  # 640x480 letterboxed to the long side, padded to /32


def test_samples(folder: Path) -> list[Sample]:
    """Every image of a test set (its three subsets), checked."""
    spec = DataSpec(folder, {"test": tuple(folder / "images" / s for s in ("train", "val", "test"))}, NAMES)
    return read_split(spec, "test", check_images=False)  # `load` decodes and checks each image


def test_items(folder: Path, imgsz: int) -> list[Loaded]:
    return load(test_samples(folder), imgsz)


def onnx_fps(model: torch.nn.Module, decoder: Decoder, shape: tuple[int, int], runs: int = 50) -> float:
    run = OnnxRunner(onnx_bytes(model, decoder, shape), threads=1)
    x = torch.rand(1, 3, *shape)
    for _ in range(10):
        run(x)
    t = time.perf_counter()
    for _ in range(runs):
        run(x)
    return runs / (time.perf_counter() - t)


def score_model(path: Path, sets: dict[str, Path]) -> dict[str, Any]:
    ck = load_checkpoint(path)
    model, decoder = build_model(ck, path), Decoder(ck.model_config.nc, ck.model_config.reg_max)
    row: dict[str, Any] = {"params": parameter_count(model)}
    for name, folder in sets.items():
        items = test_items(folder, ck.imgsz)
        m = coco_metrics(truth_of(items), detect_items(model, decoder, items), len(NAMES))
        row[name] = m
    for size, shape in SHAPES.items():
        row[f"fps_torch_{size}"] = frames_per_second(model, shape)
        row[f"fps_onnx_{size}"] = onnx_fps(model, decoder, shape)
    return row


def baseline_row(sets: dict[str, Path]) -> dict[str, Any] | None:
    """The depth segmentation detector on the same images (their depth and robot state), or None
    for a dataset written without depth."""
    from pickfsm.datasets.bolts import read_frame
    from pickfsm.perception.depth_segmentation import DepthSegmentationDetector, DepthSegmentationParams

    detector = DepthSegmentationDetector(DepthSegmentationParams())
    row: dict[str, Any] = {"params": 0}
    for name, folder in sets.items():
        if not (folder / "depth").is_dir():
            return None
        samples = test_samples(folder)
        items = load(samples, 640)
        dets = [_baseline_detections(detector, read_frame(folder, s.image.parent.name, s.image.stem)) for s in samples]
        row[name] = coco_metrics(truth_of(items), dets, len(NAMES))
    return row


def _baseline_detections(detector: Any, frame: Any) -> ImageDetections:
    found = detector.detect(frame)
    boxes = np.array([[d.box[0], d.box[1], d.box[0] + d.box[2], d.box[1] + d.box[3]] for d in found])
    classes = np.array([NAMES.index(d.label) for d in found])
    return ImageDetections(boxes.reshape(-1, 4), np.array([d.score for d in found]), classes)


def with_stored(rows: dict[str, dict[str, Any] | None], stored: dict[str, Any]) -> dict[str, dict[str, Any] | None]:
    """`rows`, each missing one taken from `stored` (and named so)."""
    out: dict[str, dict[str, Any] | None] = {}
    for name, row in rows.items():
        if row is None and stored.get(name) is not None:
            out[f"{name} (stored)"] = stored[name]
        else:
            out[name] = row
    return out


def print_table(rows: dict[str, dict[str, Any] | None]) -> None:
    head = "| model | controlled mAP50 | mAP50-95 | challenging mAP50 | mAP50-95 | params (M) |"
    head += " FPS torch 320 | ONNX 320 | torch 640 | ONNX 640 |"
    print(head)
    print("|---|" + "---:|" * 9)
    for name, r in rows.items():
        if r is None:
            print(f"| {name} | not trained (or no depth in the test sets) |" + " |" * 8)
            continue
        c, h = r["controlled"], r["challenging"]
        fps = [r.get(k) for k in ("fps_torch_320", "fps_onnx_320", "fps_torch_640", "fps_onnx_640")]
        cells = " | ".join("-" if f is None else f"{f:.0f}" for f in fps)
        print(
            f"| {name} | {100 * c['map50']:.2f} | {100 * c['map50_95']:.2f} | {100 * h['map50']:.2f} | "
            f"{100 * h['map50_95']:.2f} | {r['params'] / 1e6:.2f} | {cells} |"
        )


def _best_fps(row: dict[str, Any]) -> float:
    return float(max(row["fps_torch_320"], row["fps_onnx_320"]))


def print_goals(rows: dict[str, dict[str, Any] | None]) -> None:
    lite = rows.get("boltlite") or rows.get("boltlite (stored)")
    plain = rows.get("yolov8n") or rows.get("yolov8n (stored)")
    if lite is None:
        return
    goals = [
        ("BoltLite mAP@0.5 controlled >= 99.6 %", lite["controlled"]["map50"] >= 0.996),
        ("BoltLite mAP@0.5 challenging >= 94.6 %", lite["challenging"]["map50"] >= 0.946),
        ("BoltLite <= 3.02 M parameters", lite["params"] <= 3.02e6),
        (
            "BoltLite >= 30 FPS at 320 on one CPU thread (best runtime)",
            max(lite["fps_torch_320"], lite["fps_onnx_320"]) >= 30,
        ),
    ]
    if plain is not None:
        goals.append(
            (
                "BoltLite ahead of plain YOLOv8n on challenging",
                lite["challenging"]["map50"] > plain["challenging"]["map50"],
            )
        )
        ratio = max(lite["fps_onnx_320"], lite["fps_torch_320"]) / max(plain["fps_onnx_320"], plain["fps_torch_320"])
        print(f"ratio FPS at 320 BoltLite/YOLOv8n: {ratio:.2f}")
    for text, ok in goals:
        print(f"{'PASS' if ok else 'FAIL'}  {text}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=ROOT / "runs")
    ap.add_argument("--controlled", type=Path, default=ROOT / "out" / "det2" / "controlled_test")
    ap.add_argument("--challenging", type=Path, default=ROOT / "out" / "det2" / "challenging_test")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--stored", type=Path, default=None, help="an earlier --json: rows for models not trained here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sets = {"controlled": args.controlled, "challenging": args.challenging}
    rows: dict[str, dict[str, Any] | None] = {}
    for name in MODELS:
        path = args.runs / name / "best.pt"
        rows[name] = score_model(path, sets) if path.is_file() else None
    rows["depth_segmentation (baseline)"] = baseline_row(sets)
    if args.stored is not None:
        rows = with_stored(rows, json.loads(args.stored.read_text()))
    print_table(rows)
    print_goals(rows)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
