"""`pickfsm eval-tracking` on broken datasets: one error line and exit 2 before any tracker runs,
or a guarded evaluation that counts what a tracker did wrong; never a crash, a hang or a NaN.

Every sequence here is made on the spot: a few 64x48 frames of a textured square."""

from __future__ import annotations

import errno
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pickfsm.cli import main
from pickfsm.tracking import evaluation, make_tracker_factory
from pickfsm.tracking.evaluation import (
    OTBSequence,
    evaluate,
    header_size,
    read_sequence,
    sequence_errors,
)
from pickfsm.tracking.opencv_peers import OpenCVTracker
from pickfsm.types import TrackResult

W, H = 64, 48
GOOD = (21, 15, 16, 16)  # OTB 1-based x, y, w, h, well inside a 64x48 frame


def make_sequence(
    folder: Path,
    rows: list[tuple[float, ...]] | None = None,
    n: int = 5,
    sizes: dict[int, tuple[int, int]] | None = None,
) -> Path:
    """An OTB folder of n PNG frames (a textured square drifting right) and its ground truth;
    `rows` replaces the ground truth, `sizes` gives frame i (0-based) another (width, height)."""
    (folder / "img").mkdir(parents=True)
    rng = np.random.default_rng(1)
    tex = (rng.random((16, 16, 3)) * 255).astype(np.uint8)
    gt = []
    for i in range(n):
        w, h = (sizes or {}).get(i, (W, H))
        img = np.full((h, w, 3), 80, np.uint8)
        x = 20 + i
        img[14:30, x : x + 16] = tex
        cv2.imwrite(str(folder / "img" / f"{i + 1:04d}.png"), img)
        gt.append((x + 1, 15, 16, 16))
    rows = rows if rows is not None else gt
    (folder / "groundtruth_rect.txt").write_text("\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return folder


def run_cli(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(main, ["eval-tracking", *args])
    return res.exit_code, res.output


def assert_one_error(code: int, output: str, message: str) -> None:
    lines = [ln for ln in output.splitlines() if ln.strip()]
    assert code == 2, output
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], output
    assert "Traceback" not in output


def run_subprocess(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """The CLI in its own process: a tracker that hangs fails the test instead of hanging it."""
    return subprocess.run(
        [sys.executable, "-m", "pickfsm.cli", "eval-tracking", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


# ----------------------------------------------------------------------- the first box


@pytest.mark.parametrize(
    "first, message",
    [
        ((21, 15, math.inf, 16), "is not finite"),
        ((21, math.nan, 16, 16), "is not finite"),
        ((21, 15, 1, 1), "is 1x1 px; trackers need at least 5x5 px"),
        ((21, 15, 4, 4), "is 4x4 px; trackers need at least 5x5 px"),
        ((56, 15, 30, 30), "has only 30% of its area inside it"),  # partly outside: 9x30 px of 30x30
        ((200, 200, 10, 10), "has 0x0 px inside it"),  # outside the image entirely
        ((-2, -2, 6, 6), "has 3x3 px inside it"),
        ((1, 1, 1e12, 1e12), "has only 0% of its area inside it"),  # the "8 TiB" box
    ],
)
def test_a_first_box_no_tracker_can_start_from_is_refused_naming_file_and_row(
    tmp_path: Path, first: tuple[float, ...], message: str
) -> None:
    seq = make_sequence(tmp_path / "data" / "seq")
    rows = (seq / "groundtruth_rect.txt").read_text().splitlines()
    rows[0] = ",".join(str(v) for v in first)
    (seq / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "seq/groundtruth_rect.txt:1: the first box must be valid to start from")
    assert message in out
    assert not (tmp_path / "o").exists()  # nothing made before the data was checked


def test_a_first_box_partly_outside_but_mostly_inside_is_accepted(tmp_path: Path) -> None:
    seq = read_sequence(make_sequence(tmp_path / "s", [(-3, 15, 16, 16)] + [GOOD] * 4))  # 13 of 16 columns in
    assert seq.size == (W, H) and seq.box(0) == (-4.0, 14.0, 16.0, 16.0)


# ----------------------------------------------------------------------- frames and ground-truth files


def test_a_frame_of_another_size_is_refused_before_any_tracker_runs(tmp_path: Path) -> None:
    make_sequence(tmp_path / "data" / "seq", sizes={3: (80, 48)})
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "0004.png: 80x48 px, but the first frame 0001.png is 64x48 px")


def test_an_unreadable_frame_in_the_middle_is_refused_before_any_tracker_runs(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path / "data" / "seq")
    (seq / "img" / "0003.png").write_bytes(b"\x00garbage, not an image")
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "0003.png: cannot be read as an image")


def test_a_frame_whose_body_is_broken_stops_the_run_with_one_line(tmp_path: Path) -> None:
    """Its header passes the cheap check; decoding it in the run fails: one line naming it."""
    seq = make_sequence(tmp_path / "data" / "seq")
    frame = seq / "img" / "0004.png"
    frame.write_bytes(frame.read_bytes()[:40])  # signature and IHDR intact, image data gone
    assert header_size(frame) == (W, H)
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "0004.png: cannot be read as an image")


def test_a_wrong_row_count_is_refused(tmp_path: Path) -> None:
    make_sequence(tmp_path / "data" / "seq", [GOOD] * 4)
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "seq: 5 frames in img/ but 4 boxes in groundtruth_rect.txt")


def test_undecodable_ground_truth_text_is_refused(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path / "data" / "seq")
    (seq / "groundtruth_rect.txt").write_bytes(b"21,15,16,16\n\xff\xfe\x00\x81garbage\n")
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "groundtruth_rect.txt: not UTF-8 text (byte 0xff at offset 12)")


def test_a_huge_ground_truth_file_is_refused_unread(tmp_path: Path) -> None:
    seq = make_sequence(tmp_path / "data" / "seq")
    with open(seq / "groundtruth_rect.txt", "r+b") as fh:
        fh.truncate(evaluation.MAX_GROUNDTRUTH_BYTES + 1)  # sparse: no disk used
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, "files over 4 MiB are refused")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_ground_truth_that_is_a_fifo_or_a_device_is_refused_without_blocking(tmp_path: Path, kind: str) -> None:
    seq = make_sequence(tmp_path / "data" / "seq")
    gt = seq / "groundtruth_rect.txt"
    gt.unlink()
    if kind == "fifo":
        os.mkfifo(gt)  # opening it to read would wait for a writer forever
    else:
        gt.symlink_to("/dev/zero")  # reading it would never end
    res = run_subprocess(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "o"))
    expected = "a FIFO (named pipe), not a regular file" if kind == "fifo" else "a device, not a regular file"
    assert_one_error(res.returncode, res.stdout + res.stderr, expected)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: None, "missing: no such folder"),
        (lambda d: d.write_text("not a folder"), "not a folder; give the folder of OTB sequences"),
        (lambda d: d.mkdir(), "no sequences (folders with img/ and groundtruth_rect.txt)"),
    ],
)
def test_the_dataset_argument_must_be_a_folder_of_sequences(tmp_path: Path, make, message: str) -> None:  # type: ignore[no-untyped-def]
    make(tmp_path / "missing")
    code, out = run_cli(str(tmp_path / "missing"), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert_one_error(code, out, message)


# ----------------------------------------------------------------------- --out and the report


def test_out_naming_an_existing_file_is_refused_before_any_tracker_runs(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    make_sequence(tmp_path / "data" / "seq")
    (tmp_path / "report").write_text("keep me")

    def no_evaluation(*a, **k):  # type: ignore[no-untyped-def]
        raise AssertionError("a tracker ran before --out was checked")

    monkeypatch.setattr(evaluation, "evaluate", no_evaluation)
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "report"))
    assert_one_error(code, out, "report: exists and is not a folder")
    assert (tmp_path / "report").read_text() == "keep me"


def test_out_in_a_missing_folder_is_refused(tmp_path: Path) -> None:
    make_sequence(tmp_path / "data" / "seq")
    code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "no" / "o"))
    assert_one_error(code, out, f"the folder {tmp_path / 'no'} does not exist")


def test_out_in_a_read_only_folder_is_refused(tmp_path: Path) -> None:
    make_sequence(tmp_path / "data" / "seq")
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    try:
        code, out = run_cli(str(tmp_path / "data"), "--trackers", "template", "--out", str(tmp_path / "ro" / "o"))
    finally:
        (tmp_path / "ro").chmod(0o755)
    assert_one_error(code, out, "is not writable")


@pytest.mark.parametrize(
    "error, reason",
    [
        (OSError(errno.ENOSPC, "No space left on device"), "no space left on the device"),
        (PermissionError(errno.EACCES, "Permission denied"), "Permission denied"),
    ],
)
def test_a_report_that_cannot_be_written_says_what_was_written_already(
    tmp_path: Path,
    monkeypatch,
    error: OSError,
    reason: str,  # type: ignore[no-untyped-def]
) -> None:
    make_sequence(tmp_path / "data" / "seq")
    real_write = evaluation.write_atomic

    def write_until_results_md(path, data):  # type: ignore[no-untyped-def]
        if Path(path).name == "results.md":
            raise error
        real_write(path, data)

    monkeypatch.setattr(evaluation, "write_atomic", write_until_results_md)
    out_dir = tmp_path / "o"
    res = CliRunner().invoke(
        main, ["eval-tracking", str(tmp_path / "data"), "--trackers", "template", "--out", str(out_dir)]
    )
    assert res.exit_code == 2 and "Traceback" not in res.output
    errors = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(errors) == 1, res.output
    assert errors[0].startswith(f"error: --out: {out_dir / 'results.md'}: cannot be written: {reason}")
    assert errors[0].endswith("written already: summary.json")
    assert "| template |" in res.stdout  # the scores were shown before the report failed
    assert json.loads((out_dir / "summary.json").read_text())["trackers"]["template"]["op50"] is not None


# ----------------------------------------------------------------------- guarded trackers


class Follower:
    """Gives the sequence's ground truth (0-based) on every frame; subclasses misbehave."""

    def __init__(self, seq: OTBSequence) -> None:
        self.seq, self.frame = seq, 0

    def init(self, rgb: np.ndarray, box: tuple[float, ...]) -> None:
        self.frame = 0

    def update(self, rgb: np.ndarray) -> TrackResult:
        self.frame += 1
        return TrackResult(self.seq.box(self.frame), 10.0)


class RaisesOnFrame3(Follower):
    def update(self, rgb: np.ndarray) -> TrackResult:
        res = super().update(rgb)
        if self.frame == 2:  # 0-based: OTB's frame 3
            raise RuntimeError("boom")
        return res


class NonFiniteBoxes(Follower):
    def update(self, rgb: np.ndarray) -> TrackResult:
        super().update(rgb)
        return TrackResult((math.nan, math.inf, 16.0, -math.inf) if self.frame % 2 else (math.inf,) * 4, 1.0)


class BadShapesAndSizes(Follower):
    def update(self, rgb: np.ndarray) -> TrackResult | tuple[float, ...]:
        super().update(rgb)
        return {
            1: TrackResult((1.0, 2.0, 3.0), 1.0),  # type: ignore[arg-type]
            2: TrackResult((20.0, 14.0, -16.0, 16.0), 1.0),
            3: TrackResult((1e9, 14.0, 16.0, 16.0), 1.0),
            4: (20.0, 14.0, 16.0, 16.0),
        }[self.frame]


class InitRaises(Follower):
    def init(self, rgb: np.ndarray, box: tuple[float, ...]) -> None:
        raise ValueError("cannot start")


class Lost(Follower):
    def update(self, rgb: np.ndarray) -> TrackResult:
        return TrackResult(None, math.nan, lost=True)


@pytest.fixture
def seq(tmp_path: Path) -> OTBSequence:
    return read_sequence(make_sequence(tmp_path / "s"))


def test_a_tracker_raising_on_frame_3_has_no_box_there_and_is_counted(seq: OTBSequence) -> None:
    r = evaluate([seq], {"follower": lambda: Follower(seq), "raiser": lambda: RaisesOnFrame3(seq)})
    tr = r.trackers["raiser"]
    assert tr.failed_updates == 1 and tr.failed_inits == 0
    assert tr.notes == ["s: 1 failed update(s), the first at frame 3: RuntimeError: boom"]
    assert np.isnan(tr.boxes["s"][2]).all() and np.isfinite(tr.boxes["s"][3]).all()
    # OTB takes frame 2's box for frame 3: the target moved 1 px, so that frame's error is 1 px.
    assert tr.sequences["s"].cle == pytest.approx(1 / 5)
    assert r.trackers["follower"].sequences["s"].cle == 0.0 and r.trackers["follower"].failed_updates == 0
    summary = r.summary()["trackers"]["raiser"]
    assert summary["failed_updates"] == 1 and summary["notes"] == tr.notes
    assert "## Tracker failures" in r.markdown() and "- raiser: failed updates: 1, failed inits: 0" in r.markdown()


@pytest.mark.parametrize("tracker", [NonFiniteBoxes, BadShapesAndSizes])
def test_unusable_boxes_are_no_box_and_counted_and_the_metrics_stay_finite(seq: OTBSequence, tracker) -> None:  # type: ignore[no-untyped-def]
    tr = evaluate([seq], {"bad": lambda: tracker(seq)}).trackers["bad"]
    assert tr.failed_updates == 4 and tr.failed_inits == 0
    assert np.isnan(tr.boxes["s"][1:]).all()
    m = tr.sequences["s"]
    assert all(math.isfinite(v) for v in (m.cle, m.op50, m.auc, m.precision20)), m
    assert m.cle == pytest.approx((1 + 2 + 3 + 4) / 5)  # stays on the first box while the target drifts


def test_a_tracker_whose_init_raises_is_marked_failed_not_a_crash(seq: OTBSequence) -> None:
    def factory_raises() -> Follower:
        raise RuntimeError("no such model file")

    r = evaluate([seq], {"init": lambda: InitRaises(seq), "factory": factory_raises}, runs=2)
    for name, why in (("init", "ValueError: cannot start"), ("factory", "RuntimeError: no such model file")):
        tr = r.trackers[name]
        assert tr.failed_inits == 2 and tr.failed_updates == 0
        assert tr.notes[0] == f"s run 1: init failed, no box after frame 1: {why}"
        assert np.isnan(tr.boxes["s"][1:]).all()
        assert math.isfinite(tr.sequences["s"].cle)


def test_a_tracker_that_says_it_lost_the_target_is_no_failure(seq: OTBSequence) -> None:
    tr = evaluate([seq], {"lost": lambda: Lost(seq)}).trackers["lost"]
    assert tr.failed_updates == 0 and tr.failed_inits == 0 and tr.notes == []


def test_the_cli_reports_failed_updates(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pickfsm.tracking

    data = tmp_path / "data"
    seq = read_sequence(make_sequence(data / "seq"))
    monkeypatch.setattr(pickfsm.tracking, "make_tracker_factory", lambda name: lambda: RaisesOnFrame3(seq))
    code, out = run_cli(str(data), "--trackers", "raiser", "--out", str(tmp_path / "o"))
    assert code == 0, out
    assert (
        "raiser: failed updates: 1, failed inits: 0 (seq: 1 failed update(s), the first at frame 3: "
        "RuntimeError: boom)" in out
    )
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())["trackers"]["raiser"]
    assert summary["failed_updates"] == 1 and summary["failed_inits"] == 0
    assert "- raiser: failed updates: 1, failed inits: 0" in (tmp_path / "o" / "results.md").read_text()


# ----------------------------------------------------------------------- ground-truth rows


def test_an_inf_row_is_an_invalid_frame_and_cle_stays_finite(tmp_path: Path) -> None:
    rows = [(21, 15, 16, 16), (22, 15, 16, 16), (math.inf, 15, 16, 16), (24, 15, 1e9, 16), (25, 15, 16, 16)]
    data = tmp_path / "data"
    s = read_sequence(make_sequence(data / "seq", rows))
    assert s.rows_invalid_beyond_otb() == [3, 4]
    r = evaluate([s], {"follower": lambda: Follower(s), "template": make_tracker_factory("template")})
    for tr in r.trackers.values():
        assert math.isfinite(tr.sequences["seq"].cle), tr.name
    e = sequence_errors(np.array(rows, float), np.array(rows, float), (W, H))
    assert list(e.overlap[2:4]) == [-1.0, -1.0] and list(e.centre_error[2:4]) == [-1.0, -1.0]
    assert list(e.valid) == [True, True, False, False, True]
    code, out = run_cli(str(data), "--trackers", "template", "--out", str(tmp_path / "o"))
    assert code == 0, out
    assert "note: seq/groundtruth_rect.txt: row(s) 3, 4 infinite or beyond 100x the image" in out
    cle = json.loads((tmp_path / "o" / "summary.json").read_text())["trackers"]["template"]["cle"]
    assert cle is not None and math.isfinite(cle)


def test_frame_sizes_come_from_the_headers_of_png_jpeg_and_bmp(tmp_path: Path) -> None:
    for ext in ("png", "jpg", "bmp"):
        p = tmp_path / f"f.{ext}"
        cv2.imwrite(str(p), np.zeros((37, 53, 3), np.uint8))
        assert header_size(p) == (53, 37), ext


# ----------------------------------------------------------------------- OpenCV's trackers


def _mil_cli(tmp_path: Path, first: tuple[float, ...]) -> subprocess.CompletedProcess[str]:
    make_sequence(tmp_path / "data" / "seq", [first] + [GOOD] * 4)
    return run_subprocess(str(tmp_path / "data"), "--trackers", "mil", "--out", str(tmp_path / "o"))


def test_mil_with_a_first_box_partly_outside_the_image_runs(tmp_path: Path) -> None:
    res = _mil_cli(tmp_path, (52, 20, 20, 20))  # 13 of 20 columns inside
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["trackers"]["mil"]["failed_inits"] == 0


def test_mil_with_a_1x1_first_box_is_refused_not_hung(tmp_path: Path) -> None:
    res = _mil_cli(tmp_path, (21, 15, 1, 1))
    assert_one_error(res.returncode, res.stdout + res.stderr, "is 1x1 px; trackers need at least 5x5 px")


GUARD_SCRIPT = """
import sys
import numpy as np
from pickfsm.tracking.opencv_peers import OpenCVTracker
img = np.zeros((48, 64, 3), np.uint8)
img[10:30, 20:40] = 200
for box in [(10, 10, 1, 1), (10, 10, 4, 4), (100, 100, 10, 10), (float("nan"), 1, 5, 5), (-1e308, 0, 1e308, 1e308)]:
    try:
        OpenCVTracker(sys.argv[1]).init(img, box)
    except ValueError as exc:
        print("refused", exc)
t = OpenCVTracker(sys.argv[1])
t.init(img, (50, 20, 30, 20))  # partly outside: given as (50, 20, 14, 20)
print("partly outside", t.update(img).box is not None or "lost")
"""


def _peer_guard(name: str) -> list[str]:
    res = subprocess.run([sys.executable, "-c", GUARD_SCRIPT, name], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return res.stdout.splitlines()


@pytest.mark.parametrize("name", ["mil", "csrt", "kcf"])
def test_opencv_peers_refuse_degenerate_init_boxes_instead_of_hanging(name: str) -> None:
    if name != "mil" and not hasattr(cv2, "TrackerCSRT_create"):
        # Without the `peers` extra the tracker is refused by name, with what to install.
        with pytest.raises(LookupError, match="install opencv-contrib-python-headless"):
            OpenCVTracker(name)
        return
    lines = _peer_guard(name)
    assert lines[:5] == [
        "refused box 10,10,1,1 leaves 1x1 px inside the 64x48 image; OpenCV's trackers need at least 5x5 px",
        "refused box 10,10,4,4 leaves 4x4 px inside the 64x48 image; OpenCV's trackers need at least 5x5 px",
        "refused box 100,100,10,10 leaves 0x0 px inside the 64x48 image; OpenCV's trackers need at least 5x5 px",
        "refused box nan,1,5,5 is not finite",
        "refused box -1e+308,0,1e+308,1e+308 leaves 0x48 px inside the 64x48 image; "
        "OpenCV's trackers need at least 5x5 px",
    ]
    assert lines[5].startswith("partly outside")


def test_mil_on_an_unchecked_1x1_first_box_is_a_failed_init_not_a_hang(tmp_path: Path) -> None:
    """evaluate() on a sequence that skipped read_sequence's checks: the peer's own guard holds."""
    script = f"""
import numpy as np
from pathlib import Path
from pickfsm.tracking import make_tracker_factory
from pickfsm.tracking.evaluation import OTBSequence, evaluate
frames = sorted(Path({str(make_sequence(tmp_path / "s") / "img")!r}).iterdir())
seq = OTBSequence("s", frames, np.array([[21, 15, 1, 1]] + [[21, 15, 16, 16]] * 4, float), (64, 48))
tr = evaluate([seq], {{"mil": make_tracker_factory("mil")}}).trackers["mil"]
print(tr.failed_inits, tr.notes[0])
"""
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("1 s: init failed, no box after frame 1: ValueError: box 20,14,1,1 leaves 1x1 px")
