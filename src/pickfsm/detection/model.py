"""A YOLOv8n-style one-stage anchor-free detector, and the four BoltLite changes as switches.

The network (Jocher et al.'s YOLOv8 layout at width 0.25 / depth 0.33, written here from the
published architecture) is a C2f backbone with SPPF, a PAN neck and a decoupled head whose box
branch predicts a distribution over `reg_max` distances per side (DFL). `ModelConfig` switches on
seed 001's changes one by one, so the same code builds plain YOLOv8n, BoltLite and every
single-module ablation of Table 3:

- `e_c2f`: the 3×3 convolutions inside every C2f bottleneck become grouped depthwise-separable
  convolutions (a depthwise 3×3, then a grouped pointwise 1×1) — §3.1.2;
- `lca`: channel attention after every backbone C2f, w_c = σ(mean over H×W of F_c), no FC
  layers and no parameters — §3.1.3;
- `sa_pan`: every fusion in the neck weights its inputs by softmax-normalised learnable scale
  coefficients (α, β, γ with α + β + γ = 1) before concatenating them — §3.1.3;
- `wd_iou`: the box regression loss is WD-IoU instead of CIoU (a loss setting, read by training).
"""

from __future__ import annotations

import math

import torch
from pydantic import Field, StrictBool, StrictFloat, StrictInt
from torch import Tensor, nn

from pickfsm.params import Params

STRIDES = (8, 16, 32)


class ModelConfig(Params):
    """What network to build and how its box loss is computed (a model file, `configs/detector/`)."""

    nc: StrictInt = Field(5, ge=1, le=1000, description="number of classes")
    width: tuple[int, ...] = Field(
        (16, 32, 64, 128, 256), min_length=5, max_length=5, description="channels at strides 2, 4, 8, 16, 32"
    )
    depth: tuple[int, ...] = Field(
        (1, 2, 2, 1), min_length=4, max_length=4, description="bottlenecks in the backbone's C2f at strides 4..32"
    )
    reg_max: StrictInt = Field(16, ge=2, le=64, description="DFL bins per box side")
    e_c2f: StrictBool = False
    pointwise_groups: StrictInt = Field(2, ge=1, le=16, description="groups of E-C2f's pointwise convolution")
    lca: StrictBool = False
    sa_pan: StrictBool = False
    wd_iou: StrictBool = False
    wd_iou_mu: StrictFloat = Field(1.0, ge=0, le=100, description="μ of the scale weight ω (WD-IoU)")


def boltlite(nc: int = 5) -> ModelConfig:
    return ModelConfig(nc=nc, e_c2f=True, lca=True, sa_pan=True, wd_iou=True)


class Conv(nn.Sequential):
    """Convolution, batch norm, SiLU."""

    def __init__(self, c_in: int, c_out: int, k: int = 1, s: int = 1, groups: int = 1) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, k, s, k // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03),
            nn.SiLU(inplace=True),
        )


class SeparableConv(nn.Sequential):
    """E-C2f's grouped depthwise-separable 3×3: depthwise, then a grouped pointwise convolution."""

    def __init__(self, c_in: int, c_out: int, groups: int) -> None:
        g = groups if c_in % groups == 0 and c_out % groups == 0 else 1
        super().__init__(Conv(c_in, c_in, 3, groups=c_in), Conv(c_in, c_out, 1, groups=g))


class Bottleneck(nn.Module):
    def __init__(self, c: int, shortcut: bool, separable_groups: int | None) -> None:
        super().__init__()

        def conv3() -> nn.Module:
            return Conv(c, c, 3) if separable_groups is None else SeparableConv(c, c, separable_groups)

        self.cv1, self.cv2 = conv3(), conv3()
        self.add = shortcut

    def forward(self, x: Tensor) -> Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C2f(nn.Module):
    """CSP bottleneck with two convolutions: split, n bottlenecks, concatenate every stage, fuse."""

    def __init__(self, c_in: int, c_out: int, n: int, shortcut: bool, separable_groups: int | None) -> None:
        super().__init__()
        self.c = c_out // 2
        self.cv1 = Conv(c_in, 2 * self.c, 1)
        self.cv2 = Conv((2 + n) * self.c, c_out, 1)
        self.m = nn.ModuleList(Bottleneck(self.c, shortcut, separable_groups) for _ in range(n))

    def forward(self, x: Tensor) -> Tensor:
        y = list(self.cv1(x).chunk(2, 1))
        for m in self.m:
            y.append(m(y[-1]))
        return self.cv2(torch.cat(y, 1))


class ChannelAttention(nn.Module):
    """LCA: w_c = σ(s_c), s_c the mean of channel c over the map; F'_c = w_c · F_c. No parameters."""

    def forward(self, x: Tensor) -> Tensor:
        return x * torch.sigmoid(x.mean(dim=(2, 3), keepdim=True))


class SPPF(nn.Module):
    """Spatial pyramid pooling (fast): three chained 5×5 max-pools, concatenated."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        c = c_in // 2
        self.cv1, self.cv2 = Conv(c_in, c, 1), Conv(4 * c, c_out, 1)
        self.pool = nn.MaxPool2d(5, 1, 2)

    def forward(self, x: Tensor) -> Tensor:
        y = [self.cv1(x)]
        for _ in range(3):
            y.append(self.pool(y[-1]))
        return self.cv2(torch.cat(y, 1))


class Fuse(nn.Module):
    """The neck's fusion of two maps of one size: concatenated, or (SA-PAN) first weighted by
    softmax-normalised learnable scale coefficients, so the branches' shares sum to one."""

    def __init__(self, weighted: bool) -> None:
        super().__init__()
        self.delta = nn.Parameter(torch.zeros(2)) if weighted else None

    def forward(self, a: Tensor, b: Tensor) -> Tensor:
        if self.delta is None:
            return torch.cat((a, b), 1)
        w = torch.softmax(self.delta, 0) * 2.0  # ×2: equal shares leave the maps as they were
        return torch.cat((a * w[0], b * w[1]), 1)

    def shares(self) -> list[float] | None:
        return None if self.delta is None else torch.softmax(self.delta.detach(), 0).tolist()


class Backbone(nn.Module):
    """Strides 2..32: a strided 3×3 convolution then a C2f per stage (LCA after each C2f), SPPF last.
    Returns the maps at strides 8, 16 and 32."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        w, groups = cfg.width, (cfg.pointwise_groups if cfg.e_c2f else None)
        self.stem = Conv(3, w[0], 3, 2)
        stages = []
        for i, n in enumerate(cfg.depth):
            layers: list[nn.Module] = [Conv(w[i], w[i + 1], 3, 2), C2f(w[i + 1], w[i + 1], n, True, groups)]
            if cfg.lca:
                layers.append(ChannelAttention())
            stages.append(nn.Sequential(*layers))
        self.stages = nn.ModuleList(stages)
        self.sppf = SPPF(w[4], w[4])

    def forward(self, x: Tensor) -> list[Tensor]:
        x = self.stem(x)
        out = []
        for stage in self.stages:
            x = stage(x)
            out.append(x)
        return [out[1], out[2], self.sppf(out[3])]


class Neck(nn.Module):
    """PAN: top-down (upsample, fuse, C2f) to stride 8, then bottom-up (strided conv, fuse, C2f)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        c3, c4, c5 = cfg.width[2:]
        groups = cfg.pointwise_groups if cfg.e_c2f else None
        self.up = nn.Upsample(scale_factor=2.0, mode="nearest")
        self.fuse = nn.ModuleList(Fuse(cfg.sa_pan) for _ in range(4))
        self.td4 = C2f(c5 + c4, c4, 1, False, groups)
        self.td3 = C2f(c4 + c3, c3, 1, False, groups)
        self.down3, self.bu4 = Conv(c3, c3, 3, 2), C2f(c3 + c4, c4, 1, False, groups)
        self.down4, self.bu5 = Conv(c4, c4, 3, 2), C2f(c4 + c5, c5, 1, False, groups)

    def forward(self, feats: list[Tensor]) -> list[Tensor]:
        p3, p4, p5 = feats
        t4 = self.td4(self.fuse[0](self.up(p5), p4))
        n3 = self.td3(self.fuse[1](self.up(t4), p3))
        n4 = self.bu4(self.fuse[2](self.down3(n3), t4))
        n5 = self.bu5(self.fuse[3](self.down4(n4), p5))
        return [n3, n4, n5]


class Head(nn.Module):
    """Decoupled head per level: two 3×3 convolutions then 4·reg_max box-distribution logits, and
    two 3×3 convolutions then nc class logits. Output per level: (B, 4·reg_max + nc, H, W)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        chans = cfg.width[2:]
        c_box = max(16, chans[0] // 4, 4 * cfg.reg_max)
        c_cls = max(chans[0], min(cfg.nc, 100))
        self.box = nn.ModuleList(
            nn.Sequential(Conv(c, c_box, 3), Conv(c_box, c_box, 3), nn.Conv2d(c_box, 4 * cfg.reg_max, 1)) for c in chans
        )
        self.cls = nn.ModuleList(
            nn.Sequential(Conv(c, c_cls, 3), Conv(c_cls, c_cls, 3), nn.Conv2d(c_cls, cfg.nc, 1)) for c in chans
        )
        self._init_bias(cfg.nc)

    def _init_bias(self, nc: int, image_size: int = 640) -> None:
        """Start from a prior: box logits at 1, class logits at ~5 objects per 640² image."""
        for box, cls, stride in zip(self.box, self.cls, STRIDES, strict=True):
            last_box, last_cls = list(box.children())[-1], list(cls.children())[-1]
            assert isinstance(last_box, nn.Conv2d) and isinstance(last_cls, nn.Conv2d)
            assert last_box.bias is not None and last_cls.bias is not None
            nn.init.constant_(last_box.bias, 1.0)
            nn.init.constant_(last_cls.bias, math.log(5 / nc / (image_size / stride) ** 2))

    def forward(self, feats: list[Tensor]) -> list[Tensor]:
        return [torch.cat((b(x), c(x)), 1) for x, b, c in zip(feats, self.box, self.cls, strict=True)]


class Detector(nn.Module):
    """The whole network: image (B, 3, H, W) in 0..1, H and W multiples of 32 → raw per-level maps."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone, self.neck, self.head = Backbone(cfg), Neck(cfg), Head(cfg)

    def forward(self, x: Tensor) -> list[Tensor]:
        out: list[Tensor] = self.head(self.neck(self.backbone(x)))
        return out


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
