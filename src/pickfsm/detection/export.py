"""The detector as ONNX (network and box decoding; NMS stays in Python), and running it with
onnxruntime, which is faster than eager torch on the CPU (BoltLite at 320×256, one thread, on this
2-core machine: about 28 ms against 52 ms).

The exported graph takes `images` (1, 3, H, W) RGB in 0..1 and gives `boxes` (1, A, 4) x0 y0 x1 y1 in
input pixels and `probs` (1, A, nc); H and W are fixed at export (the letterboxed size of the cell's
camera image at the weights' input size)."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from .predict import Decoder


class _Exported(nn.Module):
    def __init__(self, model: nn.Module, decoder: Decoder) -> None:
        super().__init__()
        self.model, self.decoder = model, decoder

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        boxes, probs = self.decoder(self.model(x))
        return boxes, probs


def onnx_bytes(model: nn.Module, decoder: Decoder, shape: tuple[int, int]) -> bytes:
    """The ONNX model of network + decoder for inputs of `shape` (H, W)."""
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's notes on shape checks it folds into constants
        torch.onnx.export(
            _Exported(model, decoder).eval(),
            (torch.zeros(1, 3, *shape),),
            buf,  # type: ignore[arg-type]  # the TorchScript exporter writes to a file object too
            input_names=["images"],
            output_names=["boxes", "probs"],
            opset_version=17,
            dynamo=False,
        )
    return buf.getvalue()


def export_onnx(model: nn.Module, decoder: Decoder, shape: tuple[int, int], path: Path) -> None:
    from pickfsm.safeio import write_atomic

    write_atomic(path, onnx_bytes(model, decoder, shape))


class OnnxRunner:
    """network + decoder through onnxruntime, on `threads` CPU threads."""

    def __init__(self, model_bytes: bytes, threads: int) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
        self.session = ort.InferenceSession(model_bytes, opts, providers=["CPUExecutionProvider"])

    def __call__(self, x: Tensor) -> tuple[Tensor, Tensor]:
        boxes, probs = self.session.run(None, {"images": np.ascontiguousarray(x.numpy(), dtype=np.float32)})
        return torch.from_numpy(boxes), torch.from_numpy(probs)
