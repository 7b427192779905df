"""The learned detector's mission parameters (apart from the network, so a registry loads no torch)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, StrictFloat, StrictInt

from pickfsm.params import Params


class LearnedDetectorParams(Params):
    weights: str | None = Field(None, description="weights file (default: the shipped BoltLite weights)")
    conf: StrictFloat = Field(0.25, ge=0, le=1, description="lowest score kept (seed 001 §4.1)")
    iou: StrictFloat = Field(0.7, gt=0, le=1, description="NMS IoU (seed 001 §4.1)")
    max_det: StrictInt = Field(100, ge=1, le=10000)
    threads: StrictInt = Field(1, ge=1, le=256, description="torch CPU threads for inference")
    runtime: Literal["auto", "torch", "onnxruntime"] = Field(
        "auto", description="auto: onnxruntime where it is installed (faster on the CPU), else torch"
    )
