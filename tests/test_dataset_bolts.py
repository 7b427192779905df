"""`pickfsm dataset bolts`: the scene plan (pure, from the seed), the YOLO files a real render writes,
boxes that cover their bolts, the camera's depth and robot state beside them (`read_frame`), the
output folder rules and the option errors."""

from __future__ import annotations

import json
import math
import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from pickfsm.datasets import bolts as B
from pickfsm.datasets.cli import dataset

# ----------------------------------------------------------------------- the plan (no simulator)


def _subset_of_scene(scenes: list[B.ScenePlan]) -> dict[int, str]:
    return {s.scene: s.subset for s in scenes}


def test_the_plan_is_a_pure_function_of_the_seed() -> None:
    splits: tuple[B.Split, ...] = ("controlled", "challenging")
    for split in splits:
        a = B.plan_dataset(split, 60, 3)
        assert a == B.plan_dataset(split, 60, 3)
        assert a != B.plan_dataset(split, 60, 4)
        assert sum(len(s.views) for s in a) == 60
        assert [s.scene for s in a] == list(range(len(a)))


def test_whole_scenes_go_to_one_subset_in_the_shares_asked() -> None:
    scenes = B.plan_dataset("controlled", 1200, 11, val_fraction=0.15, test_fraction=0.15)
    assert all(1 <= len(s.views) <= B.VIEWS_PER_SCENE["controlled"] for s in scenes)
    images = Counter(s.subset for s in scenes for _ in s.views)
    assert set(images) == {"train", "val", "test"}
    for subset, share in (("val", 0.15), ("test", 0.15), ("train", 0.70)):
        assert abs(images[subset] / 1200 - share) < 0.02, images
    # Another seed moves whole scenes between the subsets, never part of one.
    other = _subset_of_scene(B.plan_dataset("controlled", 1200, 12))
    assert other != _subset_of_scene(scenes)
    # Tiny datasets: with three scenes or more, each share above zero gets a scene.
    assert sorted(B.assign_subsets(3, 0.15, 0.15, np.random.default_rng(0))) == ["test", "train", "val"]
    assert B.assign_subsets(4, 0.0, 0.0, np.random.default_rng(0)) == ["train"] * 4
    with pytest.raises(ValueError):
        B.assign_subsets(10, 0.6, 0.4, np.random.default_rng(0))


def test_controlled_is_balanced_apart_and_plain() -> None:
    scenes = B.plan_dataset("controlled", 500, 5)
    bolts = [b for s in scenes for v in s.views for b in v.bolts]
    counts = Counter(b.category for b in bolts)
    assert set(counts) == set(B.CLASSES)
    assert max(counts.values()) - min(counts.values()) <= 1
    assert 0.4 < sum(b.upright for b in bolts) / len(bolts) < 0.6
    for s in scenes:
        assert s.light is None and s.patch is None and not s.distractors and s.shine is None
        for v in s.views:
            assert 1 <= len(v.bolts) <= 4 and v.avoid_fingers and not v.clusters
            assert v.finger_opening_m is None and v.plate_cover is None and v.blur_px == 0
            assert v.jpeg_quality == B.CONTROLLED_JPEG and v.gain == v.gamma == 1.0
            assert B.CAMERA_HEIGHT_M[0] <= v.height_m <= B.CAMERA_HEIGHT_M[1]
            assert B.CAMERA_TILT_DEG[0] <= v.tilt_deg <= B.CAMERA_TILT_DEG[1]


def test_challenging_mixes_every_difficulty() -> None:
    scenes = B.plan_dataset("challenging", 800, 5)
    views = [v for s in scenes for v in s.views]
    share = {
        "clusters": np.mean([v.clusters for v in views]),
        "fingers": np.mean([v.finger_opening_m is not None for v in views]),
        "plate": np.mean([v.plate_cover is not None for v in views]),
        "blur": np.mean([v.blur_px > 0 for v in views]),
        "patch": np.mean([s.patch is not None for s in scenes]),
        "distractors": np.mean([bool(s.distractors) for s in scenes]),
        "reflective": np.mean([s.light is not None and s.light.specular >= 0.6 for s in scenes]),
        "shadows": np.mean([s.light is not None and s.light.shadows for s in scenes]),
    }
    expected = {
        "clusters": 0.6,
        "fingers": 0.35,
        "plate": 0.25,
        "blur": 0.4,
        "patch": 0.6,
        "distractors": 0.7,
        "reflective": 0.5,
        "shadows": 0.3,
    }
    for k, p in expected.items():
        assert abs(share[k] - p) < 0.12, (k, share[k])
    assert all(s.light is not None for s in scenes)
    assert all(2 <= len(v.bolts) <= 7 and 40 <= v.jpeg_quality <= 95 for v in views)
    assert all(v.blur_px == 0 or 3 <= v.blur_px <= 15 for v in views)
    assert {d.kind for s in scenes for d in s.distractors} == {"nut", "washer", "box", "pin"}
    # A scene's world holds enough bolts of each category for its busiest view.
    for s in scenes:
        pool = Counter(s.pool())
        for v in s.views:
            assert all(pool[c] >= k for c, k in Counter(b.category for b in v.bolts).items())


def test_image_effects_keep_the_image_and_follow_their_parameters() -> None:
    rng = np.random.default_rng(0)
    img = np.zeros((48, 64, 3), np.uint8)
    img[20:28, 30:34] = 200
    assert B.exposure(img, 1.0, 1.0) is img
    assert B.exposure(img, 0.5, 1.0)[24, 31, 0] == 100
    blurred = B.motion_blur(img, 9, 0.0)  # horizontal: spreads along the rows only
    assert blurred.shape == img.shape and blurred[24, 27, 0] > 0 and blurred[17, 31, 0] == 0
    noisy = B.sensor_noise(img, 5.0, rng)
    assert noisy.dtype == np.uint8 and 2.0 < np.std(noisy.astype(float) - img) < 8.0
    for kind in B.TEXTURES:
        tex = B.texture_image(kind, rng)
        assert tex.shape == (256, 256, 3) and tex.dtype == np.uint8 and tex.std() > 3


def test_label_rows_are_yolo_rows_of_the_labelled_bolts() -> None:
    bolts = [
        {"category": "M8x40", "labelled": True, "box_px": [10, 20, 29, 59]},
        {"category": "M4x20", "labelled": False, "box_px": [0, 0, 3, 3]},
    ]
    assert B.label_rows(bolts, (640, 480)) == ["2 0.031250 0.083333 0.031250 0.083333"]
    assert B.labelled(25, 0.3) and not B.labelled(24, 1.0) and not B.labelled(500, 0.29)


# ----------------------------------------------------------------------- a real render


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, B.DatasetInfo]]:
    out = {}
    runs: tuple[tuple[B.Split, int], ...] = (("controlled", 2), ("challenging", 3))
    for split, seed in runs:
        folder = tmp_path_factory.mktemp(split) / "set"
        out[split] = (folder, B.generate(folder, split, 6, seed))
    return out


def _rows(path: Path) -> list[list[float]]:
    return [[float(x) for x in line.split()] for line in path.read_text().splitlines()]


def _project(K: np.ndarray, T_base_cam: np.ndarray, p: np.ndarray) -> np.ndarray:
    pc = np.linalg.inv(T_base_cam) @ np.append(p, 1.0)
    return (K @ pc[:3])[:2] / pc[2]


@pytest.mark.parametrize("split", ["controlled", "challenging"])
def test_a_render_is_a_valid_yolo_dataset(rendered: dict[str, Any], split: str) -> None:
    folder, info = rendered[split]
    assert sorted(p.name for p in folder.iterdir()) == ["data.yaml", "depth", "images", "labels", "meta.json"]
    data = yaml.safe_load((folder / "data.yaml").read_text())
    assert data == {
        "path": ".",
        "train": "images/train",
        "val": "images/val",
        "test": "images/test",
        "nc": 5,
        "names": list(B.CLASSES),
    }
    images = sorted((folder / "images").glob("*/*.jpg"))
    assert len(images) == 6 == info.images
    boxes = 0
    for image in images:
        pixels = cv2.imread(str(image))
        assert pixels is not None and pixels.shape == (480, 640, 3)
        label = folder / "labels" / image.parent.name / f"{image.stem}.txt"
        for row in _rows(label):
            assert len(row) == 5 and row[0] in range(5)
            cx, cy, w, h = row[1:]
            assert 0 < w <= 1 and 0 < h <= 1
            assert 0 <= cx - w / 2 and cx + w / 2 <= 1 and 0 <= cy - h / 2 and cy + h / 2 <= 1
            boxes += 1
    assert boxes == info.boxes > 0
    assert len(list((folder / "labels").glob("*/*.txt"))) == 6


@pytest.mark.parametrize("split", ["controlled", "challenging"])
def test_each_box_covers_its_bolt(rendered: dict[str, Any], split: str) -> None:
    """Against the oracle's truth in meta.json: the bolt's mid-shank point, head and tip project
    inside its box wherever the bolt is in plain view; the rows are exactly the labelled bolts."""
    from pickfsm.backends.pybullet.bolts import CATEGORIES

    folder, _ = rendered[split]
    meta = json.loads((folder / "meta.json").read_text())
    K = np.array(meta["camera"]["K"])
    assert meta["split"] == split and meta["n"] == 6 and len(meta["images"]) == 6
    seen = 0
    for im in meta["images"]:
        T = np.array(im["camera"]["T_base_cam"])
        rows = _rows(folder / "labels" / im["subset"] / f"{im['name']}.txt")
        labelled = [b for b in im["bolts"] if b["labelled"]]
        assert [int(r[0]) for r in rows] == [B.CLASSES.index(b["category"]) for b in labelled]
        for row, b in zip(rows, labelled, strict=True):
            x0, y0, x1, y1 = b["box_px"]
            assert row[1] * 640 == pytest.approx((x0 + x1 + 1) / 2, abs=1e-3)
            assert row[3] * 640 == pytest.approx(x1 - x0 + 1, abs=1e-3)
            if b["visible_fraction"] < 0.95:
                continue  # a partly hidden bolt: its box is what shows of it
            cat = CATEGORIES[b["category"]]
            Tb = np.array(b["T_base_bolt"])
            for local in ((0, 0, cat.length_m / 2), (0, 0, -cat.head_height_m / 2), (0, 0, cat.length_m * 0.97)):
                u, v = _project(K, T, (Tb @ np.append(local, 1.0))[:3])
                assert x0 - 2.5 <= u <= x1 + 2.5 and y0 - 2.5 <= v <= y1 + 2.5, (im["name"], b, u, v)
            u, v = _project(K, T, np.array(b["position_m"]))
            assert x0 - 2.5 <= u <= x1 + 2.5 and y0 - 2.5 <= v <= y1 + 2.5
            # And the box is the bolt's size: no larger than its whole outline allows.
            length_px = K[0, 0] * cat.total_length_m / float(np.linalg.inv(T)[2] @ np.append(b["position_m"], 1))
            assert max(x1 - x0, y1 - y0) < 1.25 * length_px + 6
            seen += 1
        for b in im["bolts"]:
            assert b["labelled"] == (b["visible_px"] >= 25 and b["visible_fraction"] >= 0.3)
    assert seen >= 6


def test_the_camera_poses_are_over_the_table_looking_down(rendered: dict[str, Any]) -> None:
    for split in ("controlled", "challenging"):
        meta = json.loads((rendered[split][0] / "meta.json").read_text())
        for im in meta["images"]:
            T = np.array(im["camera"]["T_base_cam"])
            assert B.CAMERA_HEIGHT_M[0] - 0.02 <= T[2, 3] <= B.CAMERA_HEIGHT_M[1] + 0.02
            assert math.degrees(math.acos(-T[2, 2])) <= B.CAMERA_TILT_DEG[1] + 2
        scenes = {im["scene"]: im["subset"] for im in meta["images"]}
        for im in meta["images"]:
            assert scenes[im["scene"]] == im["subset"]
            assert (rendered[split][0] / "images" / im["subset"] / f"{im['name']}.jpg").is_file()


# ----------------------------------------------------------------------- depth and the frame


def _bolt_depth_range(b: dict[str, Any], T_cam_base: np.ndarray) -> tuple[float, float]:
    """The nearest and farthest depth (along the optical axis) of the bolt's surface, from the
    oracle's pose: head (a prism across corners) and shank (a cylinder) sampled."""
    from pickfsm.backends.pybullet.bolts import CATEGORIES

    cat = CATEGORIES[b["category"]]
    a = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    pts = [
        [r * math.cos(t), r * math.sin(t), z, 1.0]
        for z in np.linspace(-cat.head_height_m, cat.length_m, 16)
        for r in [cat.head_ac_m / 2 if z <= 0 else cat.diameter_m / 2]
        for t in a
    ]
    z = (T_cam_base @ np.array(b["T_base_bolt"]) @ np.array(pts).T)[2]
    return float(z.min()), float(z.max())


@pytest.mark.parametrize("split", ["controlled", "challenging"])
def test_every_image_has_the_cameras_depth(rendered: dict[str, Any], split: str) -> None:
    """A 16-bit PNG per image in 0.1 mm steps (0: no depth), decoded to metres with NaN where 0."""
    folder, _ = rendered[split]
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["depth"] == {"folder": "depth", "format": "png16", "unit_m": 1e-4, "no_depth": 0}
    images = sorted(p.relative_to(folder / "images").with_suffix("") for p in (folder / "images").glob("*/*.jpg"))
    depths = sorted(p.relative_to(folder / "depth").with_suffix("") for p in (folder / "depth").glob("*/*.png"))
    assert depths == images and len(images) == 6
    for rel in depths:
        data = (folder / "depth" / rel.with_suffix(".png")).read_bytes()
        z16 = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert z16.dtype == np.uint16 and z16.shape == (480, 640)
        assert 0.0 < np.mean(z16 == 0) < 0.5  # holes, but mostly depth
        ours, theirs = B.decode_depth_png(data, 1e-4), np.where(z16 == 0, np.nan, z16.astype(np.float32) * 1e-4)
        np.testing.assert_array_equal(ours, theirs)  # NaN where 0 in both


@pytest.mark.parametrize("split", ["controlled", "challenging"])
def test_read_frame_gives_back_what_the_camera_delivered(rendered: dict[str, Any], split: str) -> None:
    """The frame's parts are the files' and meta.json's; the depth at a plainly visible bolt's box
    centre lies on that bolt (its depth range from the oracle's pose); holes are NaN, more of them on
    the metal than on the table."""
    folder, _ = rendered[split]
    meta = json.loads((folder / "meta.json").read_text())
    near = checked = 0
    on_bolts, on_table = [], []
    for k, im in enumerate(meta["images"]):
        frame = B.read_frame(folder, im["subset"], im["name"])
        cam = im["camera"]
        bgr = cv2.imread(str(folder / "images" / im["subset"] / f"{im['name']}.jpg"))
        np.testing.assert_array_equal(frame.rgb, bgr[:, :, ::-1])
        np.testing.assert_array_equal(frame.K, np.array(meta["camera"]["K"]))
        np.testing.assert_array_equal(frame.T_base_cam, np.array(cam["T_base_cam"]))
        assert frame.T_base_tool is not None and frame.seq == k
        np.testing.assert_array_equal(frame.T_base_tool, np.array(cam["T_base_tool"]))
        assert frame.gripper_opening_m == pytest.approx(cam["finger_opening_m"], abs=1e-6)
        # The tool is below the camera on the hand, both over the table.
        assert 0.0 < frame.T_base_tool[2, 3] < frame.T_base_cam[2, 3]
        z16 = cv2.imread(str(folder / "depth" / im["subset"] / f"{im['name']}.png"), cv2.IMREAD_UNCHANGED)
        assert frame.depth is not None
        np.testing.assert_array_equal(np.isnan(frame.depth), z16 == 0)
        bolt_px = np.zeros(z16.shape, bool)
        T_cam_base = np.linalg.inv(frame.T_base_cam)
        for b in im["bolts"]:
            if not b["labelled"]:
                continue
            x0, y0, x1, y1 = b["box_px"]
            bolt_px[y0 : y1 + 1, x0 : x1 + 1] = True
            if b["visible_fraction"] < 0.95:
                continue
            cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
            window = frame.depth[cy - 2 : cy + 3, cx - 2 : cx + 3]
            if not np.isfinite(window).any():
                continue  # a hole in the metal: seen below
            lo, hi = _bolt_depth_range(b, T_cam_base)
            checked += 1
            near += lo - 0.003 <= float(np.nanmedian(window)) <= hi + 0.003
        on_bolts.append(np.isnan(frame.depth[bolt_px]).mean())
        on_table.append(np.isnan(frame.depth[~bolt_px]).mean())
    assert checked >= 5 and near >= 0.8 * checked, (near, checked)
    assert np.mean(on_bolts) > 2 * np.mean(on_table)


def test_depth_segmentation_finds_the_labelled_bolts_of_a_dataset_image(rendered: dict[str, Any]) -> None:
    """The depth baseline runs on a read_frame of a controlled image: its boxes cover most of the
    plainly visible bolts' labels (IoU > 0.5)."""
    from pickfsm.perception.depth_segmentation import DepthSegmentationDetector, DepthSegmentationParams, _iou

    folder, _ = rendered["controlled"]
    meta = json.loads((folder / "meta.json").read_text())
    detector = DepthSegmentationDetector(DepthSegmentationParams())
    found = total = 0
    for im in meta["images"]:
        boxes = [d.box for d in detector.detect(B.read_frame(folder, im["subset"], im["name"]))]
        for b in im["bolts"]:
            if b["labelled"] and b["visible_fraction"] >= 0.95:
                x0, y0, x1, y1 = b["box_px"]
                label = (float(x0), float(y0), float(x1 - x0 + 1), float(y1 - y0 + 1))
                total += 1
                found += max((_iou(label, box) for box in boxes), default=0.0) > 0.5
    # Not all: the baseline's self filter masks boxes round the fingers wider than the fingers.
    assert total >= 6 and found >= 0.7 * total, (found, total)


def test_read_frame_names_what_it_cannot_find(rendered: dict[str, Any], tmp_path: Path) -> None:
    folder, _ = rendered["controlled"]
    with pytest.raises(FileNotFoundError, match="lists no image train/nope"):
        B.read_frame(folder, "train", "nope")
    with pytest.raises(FileNotFoundError, match="no meta.json"):
        B.read_frame(tmp_path, "train", "s0000_v0")


def test_read_frame_of_a_dataset_made_before_depth(rendered: dict[str, Any], tmp_path: Path) -> None:
    """Without depth/ and the robot state in meta.json, the frame has neither (the RGB-only detector
    still runs on it)."""
    folder, _ = rendered["controlled"]
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    shutil.rmtree(old / "depth")
    meta = json.loads((old / "meta.json").read_text())
    del meta["depth"]
    for im in meta["images"]:
        for key in ("K", "T_base_tool", "gripper_opening_m"):
            del im["camera"][key]
    (old / "meta.json").write_text(json.dumps(meta))
    im = meta["images"][0]
    frame = B.read_frame(old, im["subset"], im["name"])
    assert frame.depth is None and frame.T_base_tool is None and frame.gripper_opening_m is None
    np.testing.assert_array_equal(frame.K, np.array(meta["camera"]["K"]))
    assert frame.rgb.shape == (480, 640, 3)


# ----------------------------------------------------------------------- the output folder


def test_an_interrupted_run_leaves_a_clear_state_and_is_not_overwritten_silently(tmp_path: Path) -> None:
    out = tmp_path / "set"

    def stop(_: B.ImageInfo) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        B.generate(out, "controlled", 2, 0, on_image=stop)
    assert [p.name for p in out.iterdir()] == [B.STAGING]
    assert "unfinished run" in (B.output_problem(out, False) or "")
    with pytest.raises(FileExistsError):
        B.generate(out, "controlled", 1, 0)
    info = B.generate(out, "controlled", 1, 0, overwrite=True)
    assert info.images == 1
    assert sorted(p.name for p in out.iterdir()) == ["data.yaml", "depth", "images", "labels", "meta.json"]
    assert "a bolts dataset" in (B.output_problem(out, False) or "")
    assert B.output_problem(out, True) is None
    (out / "notes.txt").write_text("mine")
    assert "'notes.txt'" in (B.output_problem(out, True) or "")


def _invoke(args: list[str]) -> Any:
    return CliRunner().invoke(dataset, ["bolts", *args])


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["--split", "hard", "--n", "5"], "error: --split 'hard': expected controlled or challenging"),
        (["--split", "controlled", "--n", "0"], "error: --n must be at least 1"),
        (
            ["--split", "controlled", "--n", "5", "--val-fraction", "1.5"],
            "error: --val-fraction 1.5: expected a share of the scenes, 0 to below 1",
        ),
        (
            ["--split", "controlled", "--n", "5", "--val-fraction", "0.5", "--test-fraction", "0.5"],
            "error: --val-fraction 0.5: expected a share that leaves scenes for training with --test-fraction 0.5 "
            "(a sum below 1)",
        ),
    ],
)
def test_bad_options_are_one_error_line(tmp_path: Path, args: list[str], line: str) -> None:
    res = _invoke([*args, "--out", str(tmp_path / "d")])
    assert res.exit_code == 2
    assert res.output.strip() == line
    assert not (tmp_path / "d").exists()


def test_bad_cell_and_output_folders_are_one_error_line(tmp_path: Path) -> None:
    res = _invoke(["--split", "controlled", "--n", "2", "--out", str(tmp_path / "d"), "--cell", str(tmp_path / "x")])
    assert res.exit_code == 2 and res.output.strip() == f"error: --cell {tmp_path / 'x'}: no such file"
    (tmp_path / "f").write_text("x")
    res = _invoke(["--split", "controlled", "--n", "2", "--out", str(tmp_path / "f")])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "is not a folder" in res.output
    taken = tmp_path / "taken"
    (taken / "images").mkdir(parents=True)
    (taken / "meta.json").write_text("{}")
    res = _invoke(["--split", "controlled", "--n", "2", "--out", str(taken)])
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert "holds a bolts dataset; give --overwrite to replace it" in res.output
    (taken / "mine.txt").write_text("x")
    res = _invoke(["--split", "controlled", "--n", "2", "--out", str(taken), "--overwrite"])
    assert res.exit_code == 2 and "'mine.txt'" in res.output and (taken / "mine.txt").exists()


def test_the_command_writes_the_dataset(tmp_path: Path) -> None:
    res = _invoke(["--split", "challenging", "--n", "2", "--out", str(tmp_path / "d"), "--seed", "9"])
    assert res.exit_code == 0, res.output
    assert "wrote 2 images" in res.output
    assert len(list((tmp_path / "d" / "images").glob("*/*.jpg"))) == 2
