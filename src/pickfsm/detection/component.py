"""The learned detector as a mission component (`components.detector: {name: boltlite}`).

It sees only the frame's RGB image. The weights default to the ones shipped in the package (five
synthetic bolt categories); a user's own (`pickfsm train detector`) are named with `weights:`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from pickfsm.types import Detection, Frame

from .checkpoint import build_model, load_checkpoint
from .data import letterbox
from .params import LearnedDetectorParams
from .predict import Decoder, select
from .weights import shipped_weights


def _runtime(asked: str) -> str:
    if asked != "auto":
        return asked
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return "torch"
    return "onnxruntime"


class LearnedDetector:
    """Boxes, categories and scores from the network; nothing but the RGB image is used."""

    def __init__(self, params: LearnedDetectorParams, weights: Path | None = None) -> None:
        path = weights or (Path(params.weights) if params.weights else shipped_weights())
        ck = load_checkpoint(path)
        self.model = build_model(ck, path)
        self.names, self.imgsz, self.p = ck.names, ck.imgsz, params
        self.decoder = Decoder(ck.model_config.nc, ck.model_config.reg_max)
        self.runtime = _runtime(params.runtime)
        self._onnx: dict[tuple[int, int], Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]] = {}

    def _run(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.runtime == "torch":
            torch.set_num_threads(self.p.threads)
            return self.decoder(self.model(x))
        shape = (int(x.shape[2]), int(x.shape[3]))
        if shape not in self._onnx:  # exported once per input shape (the camera's), in memory
            from .export import OnnxRunner, onnx_bytes

            self._onnx[shape] = OnnxRunner(onnx_bytes(self.model, self.decoder, shape), self.p.threads)
        return self._onnx[shape](x)

    @torch.no_grad()
    def detect(self, frame: Frame) -> list[Detection]:
        boxed, scale, _ = letterbox(np.ascontiguousarray(frame.rgb), self.imgsz)  # RGB, as in training
        x = torch.from_numpy(np.ascontiguousarray(boxed.transpose(2, 0, 1))).float().div_(255.0)[None]
        boxes, probs = self._run(x)
        ((bx, sc, cl),) = select(boxes, probs, self.p.conf, self.p.iou, self.p.max_det)
        out = []
        for b, s, c in zip((bx / scale).tolist(), sc.tolist(), cl.tolist(), strict=True):
            x0, y0 = max(b[0], 0.0), max(b[1], 0.0)
            x1, y1 = min(b[2], float(frame.width)), min(b[3], float(frame.height))
            if x1 > x0 and y1 > y0:
                out.append(Detection(self.names[c], float(s), (x0, y0, x1 - x0, y1 - y0), class_id=int(c)))
        return out
