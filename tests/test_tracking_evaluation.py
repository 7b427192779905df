"""The OTB toolkit: metrics against hand-computed values, reading OTB folders, clear errors, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pickfsm.tracking.cli import eval_tracking
from pickfsm.tracking.evaluation import (
    ERROR_THRESHOLDS,
    OVERLAP_THRESHOLDS,
    EvaluationError,
    evaluate,
    mean_cle,
    precision_curve,
    read_dataset,
    read_groundtruth,
    read_sequence,
    rect_overlap,
    repair_results,
    sequence_errors,
    success_curve,
)
from pickfsm.types import TrackResult


def test_overlap_is_otbs_pixel_count_iou() -> None:
    a = np.array([[1.0, 1.0, 10.0, 10.0]])
    b = np.array([[6.0, 1.0, 10.0, 10.0]])
    # OTB: right = x + w - 1, so the intersection is columns 6..10 (5 px) x rows 1..10 (10 px).
    assert rect_overlap(a, b)[0] == pytest.approx(50 / 150)
    assert rect_overlap(a, a)[0] == pytest.approx(1.0)
    assert rect_overlap(a, np.array([[11.0, 1.0, 5.0, 5.0]]))[0] == 0.0
    # Touching by one pixel column counts one column (pixel-count convention).
    assert rect_overlap(a, np.array([[10.0, 1.0, 10.0, 10.0]]))[0] == pytest.approx(10 / 190)


def test_metrics_match_hand_computed_values_on_a_tiny_sequence() -> None:
    gt = np.array(
        [
            [1, 1, 10, 10],  # frame 1: the tracker is set to it
            [1, 1, 10, 10],  # exact: IoU 1, error 0
            [6, 1, 10, 10],  # the target moved 5 px, the tracker did not: IoU 50/150, error 5
            [1, 1, 10, 10],  # tracker gives nothing: takes its frame-3 box (x 1): IoU 1, error 0
            [0, 0, 0, 0],  # invalid ground truth: overlap -1, error -1
        ],
        dtype=float,
    )
    res = np.array(
        [
            [100, 100, 5, 5],  # ignored: OTB puts the ground truth in frame 1
            [1, 1, 10, 10],
            [1, 1, 10, 10],
            [np.nan] * 4,
            [30, 30, 10, 10],
        ],
        dtype=float,
    )
    e = sequence_errors(res, gt)
    third = 50 / 150
    assert e.overlap == pytest.approx([1.0, 1.0, third, 1.0, -1.0])
    assert e.centre_error == pytest.approx([0.0, 0.0, 5.0, 0.0, -1.0])
    assert list(e.valid) == [True, True, True, True, False]
    s = success_curve(e)
    assert len(s) == 21 and list(OVERLAP_THRESHOLDS[[0, 6, 7, 10, 20]]) == pytest.approx([0, 0.3, 0.35, 0.5, 1])
    # IoU > t: frames 1, 2, 4 until t = 1 (where none is strictly greater), frame 3 while t < 1/3;
    # the invalid frame never. Five frames in the count.
    assert s[0] == pytest.approx(4 / 5)
    assert s[6] == pytest.approx(4 / 5)  # t = 0.30 < 1/3
    assert s[7] == pytest.approx(3 / 5)  # t = 0.35
    assert s[10] == pytest.approx(3 / 5)  # OP at t0 = 0.5
    assert s[20] == 0.0
    auc = s.mean()
    assert auc == pytest.approx((7 * 4 / 5 + 13 * 3 / 5 + 0) / 21)
    p = precision_curve(e)
    assert len(p) == 51 and ERROR_THRESHOLDS[20] == 20
    # Error <= t: frames 1, 2, 4 and the invalid frame (-1) at t = 0; all five from t = 5.
    assert p[0] == pytest.approx(4 / 5) and p[4] == pytest.approx(4 / 5)
    assert p[5] == pytest.approx(1.0) and p[20] == pytest.approx(1.0)
    # CLE over the frames with valid ground truth.
    assert mean_cle(e) == pytest.approx((0 + 0 + 5 + 0) / 4)


def test_missing_boxes_take_the_previous_one_unless_the_ground_truth_is_nan() -> None:
    gt = np.array([[1, 1, 4, 4], [1, 1, 4, 4], [np.nan] * 4, [1, 1, 4, 4]], dtype=float)
    res = np.array([[1, 1, 4, 4], [2, 2, 4, 4], [np.nan] * 4, [3, 3, 0, 4]], dtype=float)
    out = repair_results(res, gt)
    assert np.isnan(out[2]).all()  # ground truth NaN: left alone
    assert np.isnan(out[3]).all()  # w <= 0 takes the previous row, itself NaN
    out2 = repair_results(np.array([[1, 1, 4, 4], [2, 2, 4, 4], [5, 5, -1, 4]], float), gt[[0, 1, 3]])
    assert list(out2[2]) == [2, 2, 4, 4]


def test_boundary_boxes_are_valid_in_otb_coordinates(tmp_path: Path) -> None:
    """A box touching the top-left image corner is x = y = 1 in OTB files: valid."""
    seq = write_sequence(tmp_path / "edge", [(1, 1, 20, 20)] * 3)
    s = read_sequence(seq)
    assert s.box(0) == (0.0, 0.0, 20.0, 20.0)

    class Still:
        def init(self, rgb, box):  # type: ignore[no-untyped-def]
            self.box = box

        def update(self, rgb):  # type: ignore[no-untyped-def]
            return TrackResult(self.box, 10.0)

    r = evaluate([s], {"still": Still}, runs=1)
    m = r.trackers["still"].sequences["edge"]
    assert m.op50 == 1.0 and m.cle == 0.0


def write_sequence(
    folder: Path, boxes: list[tuple[float, ...]], size: tuple[int, int] = (64, 48), sep: str = ","
) -> Path:
    (folder / "img").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(len(boxes)):
        img = (rng.random((size[1], size[0], 3)) * 255).astype(np.uint8)
        cv2.imwrite(str(folder / "img" / f"{i + 1:04d}.jpg"), img)
    (folder / "groundtruth_rect.txt").write_text("\n".join(sep.join(str(v) for v in b) for b in boxes) + "\n")
    return folder


def test_groundtruth_separators_commas_tabs_spaces(tmp_path: Path) -> None:
    p = tmp_path / "gt.txt"
    p.write_text("1,2,3,4\n5\t6\t7\t8\n9 10  11 12\n\n13, 14, 15, 16\n")
    assert read_groundtruth(p).tolist() == [[1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12], [13, 14, 15, 16]]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: (d / "groundtruth_rect.txt").unlink(), "no ground truth"),
        (lambda d: (d / "groundtruth_rect.txt").write_text("1,1,5,5\n1,1,5,5\n"), "3 frames in img/ but 2 boxes"),
        (lambda d: (d / "img" / "0002.jpg").write_bytes(b"not an image"), "0002.jpg: cannot be read as an image"),
        (lambda d: (d / "groundtruth_rect.txt").write_text("1,1,5\n1,1,5,5\n1,1,5,5\n"), ":1: expected 4 numbers"),
        (lambda d: (d / "groundtruth_rect.txt").write_text("1,1,5,5\n1,x,5,5\n1,1,5,5\n"), ":2: not a number"),
        (lambda d: (d / "groundtruth_rect.txt").write_text("0,0,0,0\n1,1,5,5\n1,1,5,5\n"), "first box must be valid"),
        (lambda d: [p.unlink() for p in (d / "img").iterdir()], "no frames"),
    ],
)
def test_bad_sequence_folders_give_clear_errors(tmp_path: Path, make, message: str) -> None:  # type: ignore[no-untyped-def]
    d = write_sequence(tmp_path / "seq", [(1, 1, 5, 5)] * 3)
    make(d)
    with pytest.raises(EvaluationError, match=message.replace("(", r"\(")):
        read_sequence(d)


def test_dataset_reading(tmp_path: Path) -> None:
    write_sequence(tmp_path / "a", [(1, 1, 5, 5)] * 2)
    write_sequence(tmp_path / "b", [(1, 1, 5, 5)] * 3, sep="\t")
    (tmp_path / "notes").mkdir()
    assert [s.name for s in read_dataset(tmp_path)] == ["a", "b"]
    assert [s.name for s in read_dataset(tmp_path / "a")] == ["a"]
    assert [s.name for s in read_dataset(tmp_path, ["b"])] == ["b"]
    with pytest.raises(EvaluationError, match="no sequence zz"):
        read_dataset(tmp_path, ["zz"])
    with pytest.raises(EvaluationError, match="no sequences"):
        read_dataset(tmp_path / "notes")


def _moving_square_sequence(folder: Path, n: int = 12) -> Path:
    (folder / "img").mkdir(parents=True)
    rng = np.random.default_rng(4)
    tex = cv2.GaussianBlur((rng.random((40, 40)) * 255).astype(np.float32), (0, 0), 1.5)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    rows = []
    for i in range(n):
        img = np.full((240, 320), 90, np.uint8)
        x, y = 100 + 3 * i, 80 + i
        img[y : y + 40, x : x + 40] = tex
        cv2.imwrite(str(folder / "img" / f"{i + 1:04d}.png"), img)
        rows.append(f"{x + 1},{y + 1},40,40")
    (folder / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return folder


def test_cli_writes_summary_table_and_plots(tmp_path: Path) -> None:
    data = tmp_path / "data"
    _moving_square_sequence(data / "square")
    _moving_square_sequence(data / "square2", n=8)
    out = tmp_path / "out"
    res = CliRunner().invoke(eval_tracking, [str(data), "--trackers", "dcf,partcf", "--out", str(out), "--runs", "2"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"trackers"}
    for name in ("dcf", "partcf"):
        entry = summary["trackers"][name]
        assert set(entry) == {
            "op50",
            "cle",
            "precision20",
            "auc",
            "fps",
            "sequences",
            "failed_updates",
            "failed_inits",
            "notes",
        }
        assert entry["failed_updates"] == 0 and entry["failed_inits"] == 0 and entry["notes"] == []
        assert set(entry["sequences"]) == {"square", "square2"}
        assert set(entry["sequences"]["square"]) == {"op50", "cle", "precision20", "auc", "fps"}
        assert entry["op50"] == 1.0 and entry["cle"] < 2.0 and 0 <= entry["auc"] <= 1
    for f in ("results.md", "precision.png", "success.png", "results/partcf/square.txt"):
        assert (out / f).is_file()
    assert cv2.imread(str(out / "success.png")).shape == (480, 640, 3)
    assert "| partcf |" in (out / "results.md").read_text()
    first = (out / "results" / "partcf" / "square.txt").read_text().splitlines()[0]
    assert first.startswith("101.00,81.00,40.00,40.00")  # 1-based again on the way out


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing_dir", "--out", "o"], "no such folder"),
        (["DATA", "--trackers", "nosuch", "--out", "o"], "unknown tracker 'nosuch'"),
        (["DATA", "--trackers", ",", "--out", "o"], "give at least one tracker"),
        (["BAD", "--out", "o"], "no ground truth"),
    ],
)
def test_cli_bad_input_is_one_error_line_and_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    data = _moving_square_sequence(tmp_path / "data" / "sq", n=3).parent
    bad = write_sequence(tmp_path / "bad" / "s", [(1, 1, 5, 5)] * 2)
    (bad / "groundtruth_rect.txt").unlink()
    subst = {
        "DATA": str(data),
        "BAD": str(bad.parent),
        "o": str(tmp_path / "o"),
        "missing_dir": str(tmp_path / "missing"),
    }
    res = CliRunner().invoke(eval_tracking, [subst.get(a, a) for a in args])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], res.output
    assert "Traceback" not in res.output


def test_dataset_cli_bad_cell_is_one_error_line(tmp_path: Path) -> None:
    from pickfsm.datasets.cli import dataset

    res = CliRunner().invoke(
        dataset, ["tracking", "--out", str(tmp_path / "d"), "--sequences", "1", "--cell", str(tmp_path / "nope.yaml")]
    )
    assert res.exit_code == 2
    assert res.output.strip() == f"error: --cell {tmp_path / 'nope.yaml'}: no such file"
    (tmp_path / "f").write_text("x")
    res = CliRunner().invoke(dataset, ["tracking", "--out", str(tmp_path / "f"), "--sequences", "1"])
    assert res.exit_code == 2 and "is not a folder" in res.output


def test_repeated_runs_give_a_seeded_tracker_another_seed_each_run(tmp_path: Path) -> None:
    from pickfsm.tracking import make_tracker_factory

    s = read_sequence(write_sequence(tmp_path / "seq", [(10, 10, 20, 16)] * 3))
    make = make_tracker_factory("partcf", {"seed": 5})
    seeds = []

    def recording(run: int = 0):  # type: ignore[no-untyped-def]
        t = make(run=run)
        seeds.append(t.p.seed)
        return t

    evaluate([s], {"partcf": recording}, runs=3)
    assert seeds == [5, 6, 7]

    # A factory that takes no run index (a tracker class) is still called as before.
    class Still:
        def init(self, rgb, box):  # type: ignore[no-untyped-def]
            self.box = box

        def update(self, rgb):  # type: ignore[no-untyped-def]
            return TrackResult(self.box, 10.0)

    assert evaluate([s], {"still": Still}, runs=2).trackers["still"].sequences["seq"].op50 == 1.0
