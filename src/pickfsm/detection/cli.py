"""The detector's commands, as a YOLO user knows them, mounted on `pickfsm`:

    pickfsm train detector --data DIR/data.yaml [--config configs/detector/boltlite.yaml]
                           [--epochs N] [--imgsz 320] [--batch 16] [--out runs/detector] [--resume]
    pickfsm eval detector --data DIR/data.yaml [--weights W] [--split test] [--json FILE]
    pickfsm export detector [--weights W] --format onnx [--out FILE] [--shape 256x320]

A broken dataset (a missing label file, a box outside the image, a class id beyond `names`, an
unreadable image, an empty split) is one `error:` line per problem naming the file and row, exit 2,
before any training starts. Ctrl-C or SIGTERM stops training between two checkpoints: the last
finished epoch is kept, and `--resume` goes on from it (exit 128 + the signal).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
import numpy as np

from pickfsm.cliutil import Progress, fail, output_folder_problem, problem
from pickfsm.signals import Interrupted

if TYPE_CHECKING:
    from .batches import Loaded
    from .checkpoint import Checkpoint
    from .model import ModelConfig
    from .train import EpochResult


def _model_config(path: Path | None, nc: int) -> ModelConfig:
    """The model file (default: BoltLite), its `nc` checked against the dataset's classes."""
    from pickfsm.config import ConfigError, format_errors, read_yaml

    from .model import ModelConfig, boltlite

    if path is None:
        return boltlite(nc)
    try:
        data = read_yaml(path)
    except ConfigError as exc:
        fail(exc.problems)
    if not isinstance(data, dict):
        fail(f"--config {path}: expected a mapping of ModelConfig fields")
    data.setdefault("nc", nc)
    from pydantic import ValidationError

    try:
        cfg = ModelConfig(**data)
    except ValidationError as exc:
        fail(format_errors(exc, ModelConfig, prefix=f"{path}: "))
    if cfg.nc != nc:
        fail(f"--config {path}: nc is {cfg.nc} but the dataset names {nc} classes")
    return cfg


def _load_split(data_yaml: Path, split: str, imgsz: int) -> tuple[tuple[str, ...], list[Loaded]]:
    from .batches import load
    from .data import DatasetError, read_data_yaml, read_split

    try:
        spec = read_data_yaml(data_yaml)
        samples = read_split(spec, split, check_images=False)  # `load` decodes, and so checks, each image
        prog = Progress(len(samples), f"loading {split}")
        with prog.run():
            items = load(samples, imgsz, on_image=prog.advance)
    except DatasetError as exc:
        fail(exc.problems)
    return spec.names, items


def _say_epoch(result: EpochResult, epochs: int) -> None:
    m = result.metrics
    box, cls, dfl = result.loss
    val = f"val mAP50 {m['map50']:.4f} mAP50-95 {m['map50_95']:.4f}" if m else "no val split"
    best = " (best)" if result.best else ""
    click.echo(
        f"epoch {result.epoch}/{epochs}: loss box {box:.3f} cls {cls:.3f} dfl {dfl:.3f}; {val}; "
        f"{result.seconds:.0f} s{best}"
    )


@click.command("detector")
@click.option("--data", "data_yaml", required=True, type=click.Path(path_type=Path), help="YOLO data.yaml")
@click.option("--config", "config_path", type=click.Path(path_type=Path), help="model file (default: BoltLite)")
@click.option("--epochs", type=click.IntRange(1, 10000), default=None, help="[default: 30, or the resumed run's]")
@click.option("--imgsz", type=click.IntRange(64, 2048), default=320, show_default=True, help="long side, pixels")
@click.option("--batch", type=click.IntRange(1, 1024), default=16, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=click.IntRange(1, 256), default=2, show_default=True, help="torch CPU threads")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("runs/detector"), show_default=True)
@click.option("--resume", is_flag=True, help="go on from OUT/last.pt")
@click.option(
    "--weights",
    "start_weights",
    type=click.Path(path_type=Path),
    default=None,
    help="start from these weights (fine-tuning: their model, a new schedule)",
)
def train_detector(
    data_yaml: Path,
    config_path: Path | None,
    epochs: int | None,
    imgsz: int,
    batch: int,
    seed: int,
    threads: int,
    out_dir: Path,
    resume: bool,
    start_weights: Path | None,
) -> None:
    """Train the bolt detector on a YOLO dataset; checkpoints OUT/last.pt and OUT/best.pt each epoch."""
    from .train import TrainData, train

    if imgsz % 32:
        fail(problem("expected", option="--imgsz", value=imgsz, what="a multiple of 32"))
    start = _start_weights(start_weights, resume, config_path)  # before the data: a bad file fails at once
    cfg, model_cfg = _train_settings(out_dir, resume, epochs, imgsz, batch, seed, threads)
    if start_weights is not None:
        cfg = cfg.model_copy(update={"start_weights": str(start_weights.resolve())})
    folder = output_folder_problem("--out", out_dir)
    if folder:
        fail(folder)
    names, train_items = _load_split(data_yaml, "train", cfg.imgsz)
    _, val_items = _load_split(data_yaml, "val", cfg.imgsz)
    model_cfg = model_cfg or _start_model_config(start, start_weights, names) or _model_config(config_path, len(names))
    out_dir.mkdir(parents=True, exist_ok=True)
    prog = Progress(cfg.epochs, "epochs")

    def on_epoch(result: EpochResult) -> None:
        _say_epoch(result, cfg.epochs)
        prog.advance(f"{result.epoch}")

    try:
        with prog.run():
            state = train(
                TrainData(names, train_items, val_items),
                model_cfg,
                cfg,
                out_dir,
                resume=resume,
                on_epoch=on_epoch,
            )
    except (KeyboardInterrupt, Interrupted) as exc:
        code = exc.exit_code if isinstance(exc, Interrupted) else 130
        click.echo(f"stopped: the last finished epoch is in {out_dir / 'last.pt'}; --resume goes on from it", err=True)
        raise click.exceptions.Exit(code) from None
    click.echo(f"done: {state.epoch} epochs; weights {out_dir / 'best.pt'} (best val mAP50-95), {out_dir / 'last.pt'}")


def _start_weights(start_weights: Path | None, resume: bool, config_path: Path | None) -> Checkpoint | None:
    """The weights to fine-tune from, read (None without --weights)."""
    from .checkpoint import CheckpointError, load_checkpoint

    if start_weights is None:
        return None
    why = "fine-tuning starts a run from weights; a resumed run goes on from its own"
    if resume:
        fail(problem("exclusive", option="--weights", other="--resume", why=why))
    if config_path is not None:
        fail(problem("exclusive", option="--weights", other="--config", why="the model is the weights' own"))
    try:
        return load_checkpoint(start_weights)
    except CheckpointError as exc:
        fail(f"--weights: {exc}")


def _start_model_config(start: Checkpoint | None, path: Path | None, names: tuple[str, ...]) -> ModelConfig | None:
    """The model of the weights to fine-tune, checked against the dataset's classes."""
    if start is None:
        return None
    if start.names != names:
        fail(f"--weights {path}: its classes {list(start.names)} are not the dataset's {list(names)}")
    return start.model_config


def _train_settings(
    out_dir: Path, resume: bool, epochs: int | None, imgsz: int, batch: int, seed: int, threads: int
) -> tuple[Any, ModelConfig | None]:
    """(the training settings, the model's when resuming): a resumed run keeps its own settings,
    but may be given more epochs."""
    from .checkpoint import CheckpointError, load_checkpoint
    from .train import TrainConfig

    if not resume:
        return TrainConfig(epochs=epochs or 30, batch=batch, imgsz=imgsz, seed=seed, threads=threads), None
    try:
        ck = load_checkpoint(out_dir / "last.pt")
    except CheckpointError as exc:
        fail(f"--resume: {exc}")
    if not ck.train:
        fail(f"--resume: {out_dir / 'last.pt'} holds weights only, not a training run")
    saved = TrainConfig(**ck.meta["train_config"])
    cfg = saved.model_copy(update={"epochs": epochs or saved.epochs, "threads": threads})
    if ck.train["epoch"] >= cfg.epochs:
        fail(f"--resume: the run has done its {cfg.epochs} epochs; give more with --epochs")
    return cfg, ck.model_config


@click.command("detector")
@click.option("--data", "data_yaml", required=True, type=click.Path(path_type=Path), help="YOLO data.yaml")
@click.option("--weights", type=click.Path(path_type=Path), default=None, help="[default: the shipped weights]")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="test", show_default=True)
@click.option("--batch", type=click.IntRange(1, 1024), default=16, show_default=True)
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None, help="write the figures here")
def eval_detector(data_yaml: Path, weights: Path | None, split: str, batch: int, json_path: Path | None) -> None:
    """Score detector weights on a YOLO split: COCO mAP50 and mAP50-95, precision, recall, params, FPS."""
    from pickfsm.safeio import FileProblem, check_output, write_atomic

    from .checkpoint import CheckpointError, build_model, load_checkpoint
    from .evaluate import detect_items, frames_per_second, model_summary, truth_of
    from .metrics import coco_metrics
    from .predict import Decoder
    from .weights import shipped_weights

    path = weights or shipped_weights()
    try:
        if json_path is not None:
            check_output(json_path, "--json")
        ck = load_checkpoint(path)
        model = build_model(ck, path)
    except (FileProblem, CheckpointError) as exc:
        fail(str(exc))
    names, items = _load_split(data_yaml, split, ck.imgsz)
    if len(names) != len(ck.names):
        fail(f"--data {data_yaml}: names {len(names)} classes, the weights {len(ck.names)}")
    decoder = Decoder(ck.model_config.nc, ck.model_config.reg_max)
    prog = Progress(len(items), f"detecting {split}")
    with prog.run():
        dets = detect_items(model, decoder, items, batch=batch, on_batch=prog.advance_by)
    shape = items[0].image.shape[:2]
    figures = {
        **coco_metrics(truth_of(items), dets, len(names)),
        **model_summary(model),
        "fps": frames_per_second(model, (int(shape[0]), int(shape[1]))),
        "images": len(items),
        "imgsz": ck.imgsz,
        "weights": str(path),
        "split": split,
    }
    for key in ("map50", "map50_95", "precision", "recall", "params", "fps"):
        value = figures[key]
        click.echo(f"{key:10s} {int(value)}" if key == "params" else f"{key:10s} {value:.4f}")
    if json_path is not None:
        write_atomic(json_path, json.dumps(figures, indent=2) + "\n")


@click.command("detector")
@click.option("--weights", type=click.Path(path_type=Path), default=None, help="[default: the shipped weights]")
@click.option("--format", "fmt", type=click.Choice(["onnx"]), default="onnx", show_default=True)
@click.option("--out", "out_path", type=click.Path(path_type=Path), default=None, help="[default: WEIGHTS.onnx]")
@click.option("--shape", default=None, help="input HxW [default: the cell camera's 640x480 letterboxed]")
def export_detector(weights: Path | None, fmt: str, out_path: Path | None, shape: str | None) -> None:
    """Export detector weights (network and box decoding) to ONNX, for onnxruntime or OpenCV DNN."""
    from pickfsm.safeio import FileProblem, check_output

    from .checkpoint import CheckpointError, build_model, load_checkpoint
    from .data import letterbox
    from .export import export_onnx
    from .predict import Decoder
    from .weights import shipped_weights

    path = weights or shipped_weights()
    out = out_path or Path(path.with_suffix(".onnx").name if weights is None else path.with_suffix(".onnx"))
    try:
        check_output(out, "--out")
        ck = load_checkpoint(path)
        model = build_model(ck, path)
    except (FileProblem, CheckpointError) as exc:
        fail(str(exc))
    size = _shape(shape) if shape else letterbox(np.zeros((480, 640, 3), np.uint8), ck.imgsz)[0].shape[:2]
    export_onnx(model, Decoder(ck.model_config.nc, ck.model_config.reg_max), (int(size[0]), int(size[1])), out)
    click.echo(f"wrote {out} (input images 1x3x{size[0]}x{size[1]} RGB 0..1; outputs boxes, probs)")


def _shape(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        fail(problem("expected", option="--shape", value=text, what="HxW, e.g. 256x320"))
    if h % 32 or w % 32 or not (32 <= h <= 4096 and 32 <= w <= 4096):
        fail(problem("expected", option="--shape", value=text, what="H and W multiples of 32 from 32 to 4096"))
    return h, w
