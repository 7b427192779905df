"""Training: SGD with warm-up and a linear decay (seed 001 §4.1: lr 0.01, momentum 0.937, weight
decay 0.0005), an exponential moving average of the weights (what is evaluated and saved), the
val mAP after every epoch, and a checkpoint after every epoch, so a stopped run resumes where the
last finished epoch left it."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import Field, StrictFloat, StrictInt
from torch import nn

from pickfsm.params import Params

from .batches import Loaded, batches
from .checkpoint import load_checkpoint, save_checkpoint
from .loss import DetectionLoss
from .model import STRIDES, Detector, ModelConfig


class TrainConfig(Params):
    epochs: StrictInt = Field(30, ge=1, le=10000)
    batch: StrictInt = Field(16, ge=1, le=1024)
    imgsz: StrictInt = Field(320, ge=64, le=2048, multiple_of=32, description="long side of the network input")
    lr0: StrictFloat = Field(0.01, gt=0, le=1)
    lrf: StrictFloat = Field(0.01, gt=0, le=1, description="final learning rate as a fraction of lr0")
    momentum: StrictFloat = Field(0.937, ge=0, lt=1)
    weight_decay: StrictFloat = Field(0.0005, ge=0, le=0.1)
    warmup_epochs: StrictFloat = Field(1.0, ge=0, le=100)
    ema_decay: StrictFloat = Field(0.9999, gt=0, lt=1)
    seed: StrictInt = 0
    threads: StrictInt = Field(2, ge=1, le=256, description="torch CPU threads")
    start_weights: str | None = Field(None, description="weights the run started from (fine-tuning), else none")


class EMA:
    """Moving average of the weights; the decay ramps up over the first ~2000 steps."""

    def __init__(self, model: nn.Module, decay: float, updates: int = 0) -> None:
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.decay, self.updates = decay, updates

    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / 2000))
        with torch.no_grad():
            live = model.state_dict()
            for k, v in self.model.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(live[k].detach(), alpha=1 - d)
                else:
                    v.copy_(live[k])


@dataclass
class EpochResult:
    epoch: int
    loss: list[float]  # box, cls, dfl
    metrics: dict[str, float]
    seconds: float
    best: bool = False


@dataclass
class TrainState:
    model: Detector
    ema: EMA
    optimizer: torch.optim.SGD
    epoch: int = 0  # epochs finished
    best_map: float = -1.0
    history: list[dict[str, Any]] = field(default_factory=list)


def _optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.SGD:
    """Weight decay on the convolution weights only (not on batch norm or biases or SA-PAN's δ)."""
    decay: list[nn.Parameter] = []
    other: list[nn.Parameter] = []
    for name, p in model.named_parameters():
        (decay if p.ndim > 1 and name.endswith("weight") else other).append(p)
    return torch.optim.SGD(
        [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": other, "weight_decay": 0.0}],
        lr=cfg.lr0,
        momentum=cfg.momentum,
        nesterov=True,
    )


def _learning_rate(cfg: TrainConfig, step: int, steps_per_epoch: int) -> tuple[float, float]:
    """(learning rate, momentum) at `step`: linear warm-up, then linear decay to lr0·lrf."""
    epoch = step / steps_per_epoch
    lr = cfg.lr0 * ((1 - epoch / cfg.epochs) * (1 - cfg.lrf) + cfg.lrf)
    warm = cfg.warmup_epochs * steps_per_epoch
    if step < warm:
        f = step / warm
        return lr * f, 0.8 + (cfg.momentum - 0.8) * f
    return lr, cfg.momentum


def mean_box_area(items: list[Loaded]) -> float:
    """Ā of WD-IoU: the mean ground-truth box area of the training set, in network-input pixels²."""
    areas = [it.boxes[:, 2] * it.boxes[:, 3] * it.image.shape[0] * it.image.shape[1] for it in items]
    flat = np.concatenate(areas) if areas else np.zeros(0)
    return float(flat.mean()) if flat.size else 1.0


def make_loss(model_cfg: ModelConfig, mean_area: float) -> DetectionLoss:
    return DetectionLoss(
        model_cfg.nc,
        strides=STRIDES,
        reg_max=model_cfg.reg_max,
        box_loss="wdiou" if model_cfg.wd_iou else "ciou",
        mu=model_cfg.wd_iou_mu,
        mean_area=mean_area,
    )


def new_state(model_cfg: ModelConfig, cfg: TrainConfig, start: dict[str, torch.Tensor] | None = None) -> TrainState:
    """A fresh run; from `start`'s weights (fine-tuning, a new schedule) when given."""
    torch.manual_seed(cfg.seed)
    model = Detector(model_cfg)
    if start is not None:
        model.load_state_dict(start)  # copies into the model's float32 tensors (shipped weights are fp16)
    return TrainState(model, EMA(model, cfg.ema_decay), _optimizer(model, cfg))


def resume_state(path: Path, cfg: TrainConfig) -> TrainState:
    ck = load_checkpoint(path)
    model = Detector(ck.model_config)
    model.load_state_dict(ck.train["model"])
    state = TrainState(model, EMA(model, cfg.ema_decay, ck.train["ema_updates"]), _optimizer(model, cfg))
    state.ema.model.load_state_dict(ck.state_dict)
    state.optimizer.load_state_dict(ck.train["optimizer"])
    state.epoch, state.best_map, state.history = ck.train["epoch"], ck.train["best_map"], ck.train["history"]
    return state


def train_epoch(
    state: TrainState,
    items: list[Loaded],
    loss_fn: DetectionLoss,
    cfg: TrainConfig,
    on_step: Callable[[int, int, list[float]], None] | None = None,
) -> list[float]:
    """One pass over the training items; returns the mean loss items (box, cls, dfl)."""
    model, opt = state.model.train(), state.optimizer
    rng = np.random.default_rng([cfg.seed, state.epoch])
    steps = math.ceil(len(items) / cfg.batch)
    totals = np.zeros(3)
    for i, (images, targets, _) in enumerate(batches(items, cfg.batch, rng)):
        lr, momentum = _learning_rate(cfg, state.epoch * steps + i, steps)
        for group in opt.param_groups:
            group["lr"], group["momentum"] = lr, momentum
        loss, parts = loss_fn(model(images), targets, (images.shape[2], images.shape[3]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        state.ema.update(model)
        totals += parts.numpy()
        if on_step is not None:
            on_step(i + 1, steps, (totals / (i + 1)).tolist())
    return (totals / max(steps, 1)).tolist()


def checkpoint_train_part(state: TrainState) -> dict[str, Any]:
    return {
        "model": state.model.state_dict(),
        "ema_updates": state.ema.updates,
        "optimizer": state.optimizer.state_dict(),
        "epoch": state.epoch,
        "best_map": state.best_map,
        "history": state.history,
    }


def finish_epoch(
    state: TrainState, out_dir: Path, loss: list[float], metrics: dict[str, float], started: float, meta: dict
) -> EpochResult:
    """Record the epoch, write last.pt (and best.pt when val mAP@0.5:0.95 improved)."""
    state.epoch += 1
    result = EpochResult(state.epoch, loss, metrics, time.perf_counter() - started)
    score = metrics.get("map50_95", -1.0)
    if score > state.best_map:
        state.best_map, result.best = score, True
    state.history.append({"epoch": state.epoch, "loss": loss, **metrics, "seconds": result.seconds})
    save_checkpoint(out_dir / "last.pt", state.ema.model, meta, checkpoint_train_part(state))
    if result.best:
        save_checkpoint(out_dir / "best.pt", state.ema.model, meta)
    return result


@dataclass(frozen=True)
class TrainData:
    names: tuple[str, ...]
    train: list[Loaded]
    val: list[Loaded]


def train(
    data: TrainData,
    model_cfg: ModelConfig,
    cfg: TrainConfig,
    out_dir: Path,
    resume: bool = False,
    on_epoch: Callable[[EpochResult], None] | None = None,
    on_step: Callable[[int, int, list[float]], None] | None = None,
) -> TrainState:
    """Train until `cfg.epochs` epochs are done (from `out_dir/last.pt` when resuming, from
    `cfg.start_weights` when fine-tuning), evaluating on val and checkpointing after each epoch."""
    from .evaluate import evaluate_items
    from .predict import Decoder

    torch.set_num_threads(cfg.threads)
    start = load_checkpoint(Path(cfg.start_weights)).state_dict if cfg.start_weights and not resume else None
    state = resume_state(out_dir / "last.pt", cfg) if resume else new_state(model_cfg, cfg, start)
    model_cfg = state.model.cfg
    area = mean_box_area(data.train)
    loss_fn, decoder = make_loss(model_cfg, area), Decoder(model_cfg.nc, model_cfg.reg_max)
    meta = {
        "model_config": model_cfg.model_dump(mode="json"),
        "names": list(data.names),
        "imgsz": cfg.imgsz,
        "mean_area": area,
        "train_config": cfg.model_dump(mode="json"),
    }
    while state.epoch < cfg.epochs:
        started = time.perf_counter()
        loss = train_epoch(state, data.train, loss_fn, cfg, on_step)
        metrics = evaluate_items(state.ema.model, decoder, data.val, model_cfg.nc) if data.val else {}
        result = finish_epoch(state, out_dir, loss, metrics, started, meta)
        if on_epoch is not None:
            on_epoch(result)
    return state
