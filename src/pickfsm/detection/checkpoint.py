"""Detector weights on disk: one torch file holding the model's configuration, its class names,
the input size it was trained at, the weights (the moving average) and, for a run that can be
resumed, the training state. Loaded with `weights_only=True` (no code runs from a file), its
format name and version checked."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pickfsm.safeio import write_atomic

from .model import Detector, ModelConfig

FORMAT = "pickfsm-detector"
VERSION = 1


class CheckpointError(ValueError):
    """A weights file that cannot be used; the message is one line naming it."""


@dataclass(frozen=True)
class Checkpoint:
    model_config: ModelConfig
    names: tuple[str, ...]
    imgsz: int
    state_dict: dict[str, torch.Tensor]
    meta: dict[str, Any]
    train: dict[str, Any]  # empty for weights that only run


def save_checkpoint(
    path: Path, model: nn.Module, meta: dict[str, Any], train: dict[str, Any] | None = None, half: bool = False
) -> None:
    """Write atomically (a temporary file, then a rename): a stop mid-write keeps the old file.
    `meta` holds `model_config` (a dict), `names`, `imgsz` and anything worth keeping."""
    weights = {k: (v.half() if half and v.dtype == torch.float32 else v) for k, v in model.state_dict().items()}
    data = {"format": FORMAT, "version": VERSION, "meta": meta, "state_dict": weights, "train": train or {}}
    buffer = io.BytesIO()
    torch.save(data, buffer)
    write_atomic(path, buffer.getvalue(), refuse_read_only=False)


def load_checkpoint(path: Path) -> Checkpoint:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such weights file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a file that is not its own
        raise CheckpointError(f"{path}: not a pickfsm detector weights file ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a pickfsm detector weights file")
    if data.get("version") != VERSION:
        raise CheckpointError(f"{path}: weights format version {data.get('version')}, this pickfsm reads {VERSION}")
    meta = data["meta"]
    try:
        cfg = ModelConfig(**meta["model_config"])
        names, imgsz = tuple(str(n) for n in meta["names"]), int(meta["imgsz"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: its model description is broken: {exc}") from None
    state = {k: v.float() if v.dtype == torch.float16 else v for k, v in data["state_dict"].items()}
    return Checkpoint(cfg, names, imgsz, state, meta, data.get("train") or {})


def build_model(ck: Checkpoint, path: Path) -> nn.Module:
    """The network of `ck` with its weights, in evaluation mode."""
    model = Detector(ck.model_config)
    try:
        model.load_state_dict(ck.state_dict)
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not fit the model it describes: {str(exc)[:200]}") from None
    return model.eval()
