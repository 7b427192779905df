"""The detector network: each BoltLite switch changes the built network as seed 001 describes it."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from pickfsm.detection.model import (
    ChannelAttention,
    Detector,
    Fuse,
    ModelConfig,
    SeparableConv,
    boltlite,
    parameter_count,
)


def count(model: nn.Module, kind: type) -> int:
    return sum(isinstance(m, kind) for m in model.modules())


def test_plain_network_is_yolov8n_sized() -> None:
    # YOLOv8n at 80 classes is reported with 3,157,200 parameters, 16 of them its DFL's fixed
    # arange weights (a buffer here, not a parameter): the layout here is the same network.
    assert parameter_count(Detector(ModelConfig(nc=80))) == 3_157_200 - 16
    plain = Detector(ModelConfig())
    print("plain YOLOv8n-style, 5 classes:", parameter_count(plain))
    assert count(plain, SeparableConv) == count(plain, ChannelAttention) == 0
    assert all(f.delta is None for f in plain.modules() if isinstance(f, Fuse))


def test_boltlite_is_smaller_and_every_switch_does_what_it_says() -> None:
    plain, lite = Detector(ModelConfig()), Detector(boltlite())
    print("BoltLite:", parameter_count(lite), "plain:", parameter_count(plain))
    assert parameter_count(lite) < parameter_count(plain) <= 3_020_000  # seed 001: at most 3.02 M
    assert count(Detector(ModelConfig(e_c2f=True)), SeparableConv) == 2 * (1 + 2 + 2 + 1 + 4)  # 2 per bottleneck
    assert count(Detector(ModelConfig(lca=True)), ChannelAttention) == 4  # after each backbone C2f
    sa = [f for f in Detector(ModelConfig(sa_pan=True)).modules() if isinstance(f, Fuse)]
    assert len(sa) == 4 and all(f.delta is not None for f in sa)
    # LCA has no parameters; SA-PAN adds two per fusion.
    assert parameter_count(Detector(ModelConfig(lca=True))) == parameter_count(plain)
    assert parameter_count(Detector(ModelConfig(sa_pan=True))) == parameter_count(plain) + 8


@pytest.mark.parametrize("name", ["e_c2f", "lca", "sa_pan", "wd_iou"])
def test_each_ablation_removes_one_module(name: str) -> None:
    ablated = boltlite().model_copy(update={name: False})
    assert [k for k in ("e_c2f", "lca", "sa_pan", "wd_iou") if not getattr(ablated, k)] == [name]
    out = Detector(ablated)(torch.rand(1, 3, 64, 96))
    assert [tuple(o.shape) for o in out] == [(1, 69, 8, 12), (1, 69, 4, 6), (1, 69, 2, 3)]


def test_channel_attention_is_the_sigmoid_of_the_channel_mean() -> None:
    x = torch.tensor([[[[1.0, 3.0]], [[-2.0, 0.0]]]])  # channel means 2 and -1
    expected = x * torch.sigmoid(torch.tensor([2.0, -1.0])).view(1, 2, 1, 1)
    assert torch.allclose(ChannelAttention()(x), expected)


def test_sa_pan_shares_are_softmax_normalised_and_learnable() -> None:
    fuse = Fuse(weighted=True)
    assert fuse.shares() == pytest.approx([0.5, 0.5])
    a, b = torch.ones(1, 1, 2, 2), torch.ones(1, 1, 2, 2)
    assert torch.equal(fuse(a, b), torch.ones(1, 2, 2, 2))  # equal shares leave the maps as they are
    with torch.no_grad():
        assert fuse.delta is not None
        fuse.delta.copy_(torch.tensor([1.0, 0.0]))
    shares = fuse.shares()
    assert shares is not None and sum(shares) == pytest.approx(1.0) and shares[0] > shares[1]
