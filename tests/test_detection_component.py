"""The learned detector as a mission component: registry, weights, runtimes, ONNX export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from pickfsm.cli import main
from pickfsm.detection.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from pickfsm.detection.component import LearnedDetector
from pickfsm.detection.export import OnnxRunner, onnx_bytes
from pickfsm.detection.model import Detector, ModelConfig
from pickfsm.detection.params import LearnedDetectorParams
from pickfsm.detection.predict import Decoder
from pickfsm.registry import load_registry
from pickfsm.types import Frame

SMALL = ModelConfig(nc=2, width=(8, 16, 32, 64, 128), depth=(1, 1, 1, 1), e_c2f=True, lca=True, sa_pan=True)


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = Detector(SMALL).eval()
    path = tmp_path_factory.mktemp("w") / "small.pt"
    meta = {"model_config": SMALL.model_dump(mode="json"), "names": ["a", "b"], "imgsz": 96}
    save_checkpoint(path, model, meta, half=True)
    return path


def frame() -> Frame:
    rgb = np.random.default_rng(0).integers(0, 255, (72, 96, 3), dtype=np.uint8)
    return Frame(rgb=rgb, depth=None, K=np.eye(3), T_base_cam=np.eye(4), stamp=0.0)


def test_the_detector_is_registered_and_refuses_unknown_keys() -> None:
    info = load_registry().get("detector", "boltlite")
    assert info.params().model_dump()["conf"] == 0.25
    with pytest.raises(ValueError):
        info.params(confidence=0.5)


@pytest.mark.parametrize("runtime", ["torch", "onnxruntime"])
def test_detections_are_boxes_inside_the_image_with_known_labels(weights: Path, runtime: str) -> None:
    det = LearnedDetector(LearnedDetectorParams(weights=str(weights), conf=0.0, runtime=runtime))  # type: ignore[arg-type]
    found = det.detect(frame())
    assert found, "at conf 0 an untrained network still gives boxes"
    for d in found:
        x, y, w, h = d.box
        assert 0 <= x and 0 <= y and w > 0 and h > 0 and x + w <= 96 + 1e-6 and y + h <= 72 + 1e-6
        assert d.label in ("a", "b") and d.class_id == ("a", "b").index(d.label) and 0 <= d.score <= 1


def test_onnx_runtime_gives_the_torch_answer(weights: Path) -> None:
    ck = load_checkpoint(weights)
    model = Detector(ck.model_config).eval()
    model.load_state_dict(ck.state_dict)
    decoder = Decoder(2, 16)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        boxes, probs = decoder(model(x))
    onnx_boxes, onnx_probs = OnnxRunner(onnx_bytes(model, decoder, (64, 96)), threads=1)(x)
    assert torch.allclose(onnx_boxes, boxes, atol=1e-3) and torch.allclose(onnx_probs, probs, atol=1e-5)


def test_half_precision_weights_load_as_float(weights: Path) -> None:
    ck = load_checkpoint(weights)
    assert all(v.dtype != torch.float16 for v in ck.state_dict.values())
    assert ck.names == ("a", "b") and ck.imgsz == 96 and ck.model_config == SMALL


def test_a_weights_file_of_another_format_version_is_refused(tmp_path: Path, weights: Path) -> None:
    data = torch.load(weights, weights_only=True)
    data["version"] = 99
    torch.save(data, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="format version 99"):
        load_checkpoint(tmp_path / "v99.pt")


def test_export_command_writes_an_onnx_file(weights: Path, tmp_path: Path) -> None:
    out = tmp_path / "d.onnx"
    res = CliRunner().invoke(main, ["export", "detector", "--weights", str(weights), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000 and "1x3x96x96" in res.output  # 640x480 to 96x72, padded to 96x96
    res = CliRunner().invoke(main, ["export", "detector", "--weights", str(weights), "--shape", "50x64"])
    assert res.exit_code == 2 and "multiples of 32" in res.output


def test_the_shipped_weights_load_for_the_five_bolt_categories() -> None:
    from pickfsm.detection.weights import shipped_weights

    path = shipped_weights()
    assert path.is_file() and path.stat().st_size < 8_000_000  # a few MB in the package
    ck = load_checkpoint(path)
    assert ck.names == ("M4x20", "M6x30", "M8x40", "M10x50", "M12x60") and ck.imgsz == 320
    assert ck.model_config.e_c2f and ck.model_config.lca and ck.model_config.sa_pan and ck.model_config.wd_iou
    assert not ck.train  # weights only, no optimiser state
    detector = LearnedDetector(LearnedDetectorParams(runtime="torch"))
    assert detector.detect(frame()) == [] or all(d.label in ck.names for d in detector.detect(frame()))
