"""YOLO datasets: read as any YOLO tool reads them, every broken file named with its row, exit 2."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from pickfsm.cli import main
from pickfsm.detection.batches import load
from pickfsm.detection.checkpoint import CheckpointError, build_model, load_checkpoint, save_checkpoint
from pickfsm.detection.data import DatasetError, label_path, read_data_yaml, read_split
from pickfsm.detection.metrics import ImageDetections, ImageTruth, coco_metrics
from pickfsm.detection.model import Detector, ModelConfig
from pickfsm.detection.train import TrainConfig, make_loss, mean_box_area, new_state, train_epoch


def make_dataset(root: Path, rows: dict[str, list[str]], names: str = "[a, b]", split: str = "train") -> Path:
    """Images 64x48 with one bright rectangle per row (so a box has something to find)."""
    (root / "images" / split).mkdir(parents=True, exist_ok=True)
    (root / "labels" / split).mkdir(parents=True, exist_ok=True)
    for name, lines in rows.items():
        img = np.full((48, 64, 3), 40, np.uint8)
        for line in lines:
            parts = line.split()
            if len(parts) == 5 and "nan" not in line:
                cx, cy, w, h = (float(v) for v in parts[1:])
                x0, y0 = int((cx - w / 2) * 64), int((cy - h / 2) * 48)
                cv2.rectangle(img, (x0, y0), (int(x0 + w * 64), int(y0 + h * 48)), (220, 220, 220), -1)
        cv2.imwrite(str(root / "images" / split / f"{name}.jpg"), img)
        (root / "labels" / split / f"{name}.txt").write_text("".join(f"{ln}\n" for ln in lines))
    data = root / "data.yaml"
    data.write_text(f"path: .\ntrain: images/train\nval: images/train\nnames: {names}\n")
    return data


def problems(data: Path, split: str = "train") -> list[str]:
    with pytest.raises(DatasetError) as exc:
        read_split(read_data_yaml(data), split)
    return exc.value.problems


def test_a_good_dataset_reads_with_its_boxes(tmp_path: Path) -> None:
    data = make_dataset(tmp_path, {"x": ["0 0.5 0.5 0.25 0.5", "1 0.2 0.3 0.1 0.1"], "empty": []})
    spec = read_data_yaml(data)
    assert spec.names == ("a", "b")
    samples = {s.image.stem: s for s in read_split(spec, "train")}
    assert samples["empty"].boxes.shape == (0, 4)
    assert samples["x"].classes.tolist() == [0, 1]
    assert np.allclose(samples["x"].boxes[0], [0.5, 0.5, 0.25, 0.5])


def test_yolo_label_path_rule() -> None:
    assert label_path(Path("/d/images/train/a.b.jpg")) == Path("/d/labels/train/a.b.txt")


@pytest.mark.parametrize(
    "row, message",
    [
        ("2 0.5 0.5 0.1 0.1", "x.txt:2: class 2 is not one of 0..1"),
        ("0 0.95 0.5 0.2 0.1", "x.txt:2: box 0.95 0.5 0.2 0.1 is empty or outside the image"),
        ("0 0.5 0.5 0.1", "x.txt:2: expected 5 finite numbers"),
        ("0 0.5 nan 0.1 0.1", "x.txt:2: expected 5 finite numbers"),
        ("zero 0.5 0.5 0.1 0.1", "x.txt:2: expected 'class cx cy w h' numbers"),
    ],
)
def test_a_broken_row_is_one_line_naming_file_and_row(tmp_path: Path, row: str, message: str) -> None:
    data = make_dataset(tmp_path, {"x": ["0 0.5 0.5 0.1 0.1", row]})
    (found,) = problems(data)
    assert message in found and str(tmp_path / "labels" / "train") in found


def test_missing_label_unreadable_image_and_empty_split_are_named(tmp_path: Path) -> None:
    data = make_dataset(tmp_path, {"x": ["0 0.5 0.5 0.1 0.1"], "y": []})
    (tmp_path / "labels" / "train" / "y.txt").unlink()
    (tmp_path / "images" / "train" / "z.jpg").write_bytes(b"not a jpeg")
    (tmp_path / "labels" / "train" / "z.txt").write_text("")
    found = problems(data)
    assert any("y.txt: no label file for y.jpg" in p for p in found)
    assert any("z.jpg: cannot be read as an image" in p for p in found)
    (tmp_path / "images" / "val").mkdir()
    data.write_text("train: images/train\nval: images/val\nnames: [a, b]\n")
    assert problems(data, "val") == [f"{tmp_path / 'images' / 'val'}: the val split is empty (no images)"]


def test_a_broken_data_yaml_is_one_line(tmp_path: Path) -> None:
    data = tmp_path / "data.yaml"
    data.write_text("train: images/train\nnames: [a, b]\nnc: 3\n")
    with pytest.raises(DatasetError, match="nc is 3 but names lists 2 classes"):
        read_data_yaml(data)
    data.write_text("train: [unclosed\n")
    with pytest.raises(DatasetError, match="data.yaml"):
        read_data_yaml(data)


def test_train_command_refuses_a_broken_dataset_before_training(tmp_path: Path) -> None:
    data = make_dataset(tmp_path, {"x": ["0 0.5 0.5 0.1 0.1", "5 0.5 0.5 0.1 0.1"]})
    res = CliRunner().invoke(main, ["train", "detector", "--data", str(data), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "x.txt:2: class 5" in lines[0], res.output
    assert not (tmp_path / "run").exists()


def test_coco_metrics_known_answer() -> None:
    # Class 0: its one box found exactly (AP 1); class 1: its box missed (AP 0): mAP 0.5.
    truth = [ImageTruth(100, 100, np.array([[10, 10, 30, 30], [50, 50, 90, 70]], float), np.array([0, 1]))]
    dets = [ImageDetections(np.array([[10, 10, 30, 30], [0, 0, 5, 5]], float), np.array([0.9, 0.8]), np.array([0, 1]))]
    m = coco_metrics(truth, dets, nc=2)
    assert m["map50"] == pytest.approx(0.5) and m["map50_95"] == pytest.approx(0.5)
    assert m["precision"] == pytest.approx(0.5) and m["recall"] == pytest.approx(0.5)
    # A detection under the confidence threshold counts for mAP, not for precision and recall.
    dets = [ImageDetections(np.array([[10, 10, 30, 30]], float), np.array([0.1]), np.array([0]))]
    m = coco_metrics(truth, dets, nc=2)
    assert m["map50"] == pytest.approx(0.5) and m["recall"] == 0.0


def test_training_lowers_the_loss_on_a_handful_of_images(tmp_path: Path) -> None:
    rows = {f"i{k}": [f"{k % 2} {0.3 + 0.05 * k} 0.5 0.25 0.4"] for k in range(4)}
    data = make_dataset(tmp_path, rows)
    items = load(read_split(read_data_yaml(data), "train"), 64)
    cfg = TrainConfig(epochs=30, batch=4, imgsz=64, warmup_epochs=0.0, lr0=0.02)
    mc = ModelConfig(nc=2, width=(8, 16, 32, 64, 128), depth=(1, 1, 1, 1), wd_iou=True)
    state = new_state(mc, cfg)
    loss_fn = make_loss(mc, mean_box_area(items))
    first = sum(train_epoch(state, items, loss_fn, cfg))
    for _ in range(20):
        state.epoch += 1
        last = sum(train_epoch(state, items, loss_fn, cfg))
    assert last < 0.7 * first, (first, last)


def test_weights_round_trip_and_a_foreign_file_is_refused(tmp_path: Path) -> None:
    cfg = ModelConfig(nc=2, width=(8, 16, 32, 64, 128), depth=(1, 1, 1, 1))
    model = Detector(cfg).eval()
    path = tmp_path / "w.pt"
    save_checkpoint(path, model, {"model_config": cfg.model_dump(mode="json"), "names": ["a", "b"], "imgsz": 64})
    ck = load_checkpoint(path)
    again = build_model(ck, path)
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert all(torch.allclose(a, b) for a, b in zip(model(x), again(x), strict=True))
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a pickfsm detector weights file"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="no such weights file"):
        load_checkpoint(tmp_path / "absent.pt")


def test_a_stopped_training_resumes_from_its_last_finished_epoch(tmp_path: Path) -> None:
    from pickfsm.detection.train import TrainData, train

    data = make_dataset(tmp_path / "d", {f"i{k}": [f"{k % 2} 0.5 0.5 0.3 0.4"] for k in range(4)})
    items = load(read_split(read_data_yaml(data), "train"), 64)
    cfg = TrainConfig(epochs=3, batch=4, imgsz=64, threads=1)
    mc = ModelConfig(nc=2, width=(8, 16, 32, 64, 128), depth=(1, 1, 1, 1))
    out = tmp_path / "run"
    out.mkdir()

    def stop_after_first(result: object) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(TrainData(("a", "b"), items, items), mc, cfg, out, on_epoch=stop_after_first)
    ck = load_checkpoint(out / "last.pt")
    assert ck.train["epoch"] == 1 and len(ck.train["history"]) == 1 and (out / "best.pt").is_file()
    state = train(TrainData(("a", "b"), items, items), mc, cfg, out, resume=True)
    assert state.epoch == 3 and [h["epoch"] for h in state.history] == [1, 2, 3]
    assert load_checkpoint(out / "last.pt").train["epoch"] == 3


def test_fine_tuning_starts_from_the_given_weights(tmp_path: Path) -> None:
    from pickfsm.detection.train import TrainData, train

    data = make_dataset(tmp_path / "d", {f"i{k}": [f"{k % 2} 0.5 0.5 0.3 0.4"] for k in range(4)})
    items = load(read_split(read_data_yaml(data), "train"), 64)
    mc = ModelConfig(nc=2, width=(8, 16, 32, 64, 128), depth=(1, 1, 1, 1))
    first, tuned = tmp_path / "first", tmp_path / "tuned"
    first.mkdir(), tuned.mkdir()
    train(TrainData(("a", "b"), items, items), mc, TrainConfig(epochs=2, batch=4, imgsz=64, threads=1), first)
    start = load_checkpoint(first / "best.pt")
    # A learning rate too small to move anything: the tuned run's weights are the start's, not a fresh net's.
    cfg = TrainConfig(epochs=1, batch=4, imgsz=64, threads=1, lr0=1e-9, start_weights=str(first / "best.pt"))
    train(TrainData(("a", "b"), items, items), mc, cfg, tuned)
    got = load_checkpoint(tuned / "last.pt")
    assert got.meta["train_config"]["start_weights"] == str(first / "best.pt")
    fresh = dict(Detector(mc).named_parameters())
    weights = [k for k, v in fresh.items() if v.ndim == 4]  # every convolution's kernel
    assert len(weights) > 20
    for k in weights:
        assert torch.allclose(got.state_dict[k], start.state_dict[k], atol=1e-5), k
    assert not all(torch.allclose(fresh[k], start.state_dict[k], atol=1e-3) for k in weights)


def test_train_command_refuses_weights_with_resume_or_config(tmp_path: Path) -> None:
    data = make_dataset(tmp_path, {"x": ["0 0.5 0.5 0.1 0.1"]})
    args = ["train", "detector", "--data", str(data), "--weights", str(tmp_path / "w.pt")]
    for extra, other in (["--resume"], "--resume"), (["--config", "configs/detector/boltlite.yaml"], "--config"):
        res = CliRunner().invoke(main, [*args, *extra])
        assert res.exit_code == 2 and f"--weights and {other}: give one of the two" in res.output, res.output
    res = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "--weights: " in res.output and "no such weights file" in res.output, res.output
