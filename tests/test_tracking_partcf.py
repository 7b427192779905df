"""The part-based tracker keeps a target that is 60% covered, where the plain filter drifts;
it coasts through full occlusion, re-acquires, follows an approaching (growing) target, and
re-measures the target's outline as perspective changes its shape."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from pickfsm.tracking.dcf import DCFTracker
from pickfsm.tracking.partcf import PartCFParams, PartCFTracker
from pickfsm.types import TrackResult

H, W = 480, 640


def _texture(seed: int, h: int, w: int, blur: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur((rng.random((h, w)) * 255).astype(np.float32), (0, 0), blur)
    return cv2.normalize(t, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)


TARGET = _texture(1, 80, 80)
OCCLUDER = _texture(2, 200, 140, blur=2.5)
BACKGROUND = cv2.GaussianBlur(_texture(3, H, W, blur=6.0), (0, 0), 3) // 3 + 60


def scene(x: float, y: float, cover: float = 0.0, scale: float = 1.0, occluder_x: float | None = None) -> np.ndarray:
    """The target's top-left at (x, y); a textured occluder, standing still, hides the share `cover`
    of the target's width from the left (its edge fixed where the target was when the cover began)."""
    img = BACKGROUND.copy()
    t = TARGET if scale == 1.0 else cv2.resize(TARGET, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    xi, yi = int(round(x)), int(round(y))
    img[yi : yi + t.shape[0], xi : xi + t.shape[1]] = t
    if cover > 0:
        edge = int(round((occluder_x if occluder_x is not None else x) + cover * t.shape[1]))
        img[yi - 60 : yi - 60 + OCCLUDER.shape[0], edge - OCCLUDER.shape[1] : edge] = OCCLUDER
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)


def centre_error(res: TrackResult, x: float, y: float, size: float = 80.0) -> float:
    assert res.box is not None
    bx, by, bw, bh = res.box
    return float(np.hypot(bx + bw / 2 - (x + size / 2), by + bh / 2 - (y + size / 2)))


def run_cover(tracker) -> list[float]:  # type: ignore[no-untyped-def]
    """The target drifts right by 3 px a frame. From frame 5 to 14 an object covers 60% of it and
    moves with it (as the gripper does in the eye-in-hand view); then the object stops and the
    target moves out from under it."""
    x0, y0 = 200.0, 200.0
    tracker.init(scene(x0, y0), (x0, y0, 80.0, 80.0))
    errors = []
    for i in range(1, 36):
        x = x0 + 3.0 * i
        if i < 5:
            img = scene(x, y0)
        elif i < 15:
            img = scene(x, y0, cover=0.6)
        else:
            img = scene(x, y0, cover=0.6, occluder_x=x0 + 3.0 * 14)
        errors.append(centre_error(tracker.update(img), x, y0))
    return errors


def test_part_based_keeps_a_target_60_percent_covered_where_the_plain_filter_drifts() -> None:
    ours = run_cover(PartCFTracker())
    plain = run_cover(DCFTracker())
    assert max(ours) < 8.0, ours
    assert max(plain) > 20.0, plain


def test_covered_parts_are_flagged_and_not_learned() -> None:
    t = PartCFTracker()
    x0, y0 = 260.0, 200.0
    t.init(scene(x0, y0), (x0, y0, 80.0, 80.0))
    for i in range(1, 4):
        t.update(scene(x0 + 2 * i, y0))
    assert t.state.reliable_share == 1.0
    A_before = t.state.parts.A.copy()  # type: ignore[union-attr]
    res = t.update(scene(x0 + 8, y0, cover=0.6))
    rows, cols = t.p.grid
    share = t.state.reliable[: rows * cols].reshape(rows, cols)
    assert not share[:, 0].any(), "the covered left column must be unreliable"
    assert share[:, -1].all(), "the visible right column stays reliable"
    # The covered parts' filters did not learn from the occluder.
    covered = np.nonzero(~t.state.reliable[: rows * cols])[0]
    assert np.array_equal(t.state.parts.A[covered], A_before[covered])  # type: ignore[index]
    assert res.box is not None and centre_error(res, x0 + 8, y0) < 5.0


def test_full_occlusion_is_hallucinated_then_reacquired() -> None:
    t = PartCFTracker(PartCFParams(lost_after=6))
    x0, y0 = 200.0, 200.0
    t.init(scene(x0, y0), (x0, y0, 80.0, 80.0))
    flags = []
    for i in range(1, 31):
        x = x0 + 3.0 * i
        hidden = 10 <= i < 18
        img = scene(x, y0, cover=1.6) if hidden else scene(x, y0)
        res = t.update(img)
        flags.append((i, res.occluded, res.lost))
        if hidden:
            assert res.occluded and res.box is not None
            # Coasting on the motion: it stays near the hidden target.
            assert centre_error(res, x, y0) < 25.0
        elif i >= 20:
            assert not res.occluded and not res.lost, flags
            assert centre_error(res, x, y0) < 5.0
    assert any(lost for _, _, lost in flags), "eight hidden frames exceed lost_after=6"


def test_follows_an_approaching_target_that_grows_4x() -> None:
    t = PartCFTracker()
    cx, cy = 320.0, 240.0
    s0 = 0.5
    t.init(scene(cx - 40 * s0, cy - 40 * s0, scale=s0), (cx - 40 * s0, cy - 40 * s0, 80 * s0, 80 * s0))
    for i in range(1, 26):
        s = s0 * 4.0 ** (i / 25)  # 4x in 25 frames (10 Hz, the mission's approach)
        cy_i = cy - 1.5 * i
        res = t.update(scene(cx - 40 * s, cy_i - 40 * s, scale=s))
        assert res.box is not None
        assert res.box[2] / (80 * s) > 0.85 and res.box[2] / (80 * s) < 1.15, (i, res.box, 80 * s)
        assert centre_error(res, cx - 40 * s, cy_i - 40 * s, 80 * s) < 0.08 * 80 * s + 2


def test_target_leaving_the_image_is_lost() -> None:
    t = PartCFTracker()
    t.init(scene(500, 200), (500.0, 200.0, 80.0, 80.0))
    res = None
    for i in range(1, 40):
        x = 500.0 + 12 * i
        img = scene(min(x, W - 80), 200) if x < W - 80 else cv2.cvtColor(BACKGROUND, cv2.COLOR_GRAY2RGB)
        res = t.update(img)
    assert res is not None and res.lost


def _stretch_run(params: PartCFParams) -> list[float]:
    """A bright target on the table stretches to 2.5x its height in 20 frames while its width stays
    (perspective as the camera comes over a lying part): the IoU of the reported box per frame."""
    target = _texture(4, 60, 60, blur=3.0) // 3 + 160
    cx, cy = 320.0, 240.0
    ious = []

    def frame(k: float) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        t = cv2.resize(target, (60, int(round(60 * k))), interpolation=cv2.INTER_LINEAR)
        img = BACKGROUND.copy()
        x, y = int(cx - 30), int(round(cy - t.shape[0] / 2))
        img[y : y + t.shape[0], x : x + 60] = t
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), (float(x), float(y), 60.0, float(t.shape[0]))

    img, box = frame(1.0)
    tr = PartCFTracker(params)
    tr.init(img, box)
    for i in range(1, 21):
        img, box = frame(2.5 ** (i / 20))
        res = tr.update(img)
        assert res.box is not None
        (x, y, w, h), (gx, gy, gw, gh) = res.box, box
        ix = max(0.0, min(x + w, gx + gw) - max(x, gx))
        iy = max(0.0, min(y + h, gy + gh) - max(y, gy))
        ious.append(ix * iy / (w * h + gw * gh - ix * iy))
    return ious


def test_outline_is_re_measured_as_perspective_changes_the_targets_shape() -> None:
    ours = _stretch_run(PartCFParams())
    assert np.mean(ours[-5:]) > 0.9 and min(ours) > 0.75, ours
    # The outline of the first frame, carried by the tracked pose, falls behind.
    frozen = _stretch_run(PartCFParams(outline_refresh=False))
    assert np.mean(ours[-5:]) > np.mean(frozen[-5:]) + 0.1, (ours, frozen)


def _squeezed_out(
    params: PartCFParams, run_off: float = 1.0, forget_seen: bool = False, turn_deg: float = 0.0, frames: int = 5
) -> list[float]:
    """The target is hidden under an object for 15 frames, then shows up 200 px away at 0.6 of its
    size (squeezed out of the fingers while the arm lifts), turned by `turn_deg` (clockwise on the
    screen); the old place stays covered. The centre errors of the `frames` frames after it shows
    up. `run_off` multiplies the tracked scale while hidden (as a re-acquisition on the gripper at
    a wrong scale does); `forget_seen` drops the scale the target had when last seen well."""
    t = PartCFTracker(params)
    x0, y0 = 160.0, 160.0
    t.init(scene(x0, y0), (x0, y0, 80.0, 80.0))
    covered = scene(x0, y0, cover=1.6)
    for _i in range(1, 4):
        t.update(scene(x0, y0))
    for _i in range(15):
        t.update(covered)
    st = t.state
    st.pose = replace(st.pose, axes=st.pose.axes * run_off)
    if forget_seen:
        st.seen_axes = st.pose.axes.copy()
    small = cv2.resize(TARGET, None, fx=0.6, fy=0.6, interpolation=cv2.INTER_AREA)
    nx, ny = 400, 300
    img = cv2.cvtColor(covered, cv2.COLOR_RGB2GRAY)
    # The target turned about its centre, pasted over the background (its corners turn out of its box).
    pad = 16
    turn = cv2.getRotationMatrix2D((23.5 + pad, 23.5 + pad), -turn_deg, 1.0)
    canvas = np.zeros((48 + 2 * pad, 48 + 2 * pad), np.uint8)
    canvas[pad:-pad, pad:-pad] = small
    turned = cv2.warpAffine(canvas, turn, canvas.shape[::-1], flags=cv2.INTER_LINEAR)
    inside = cv2.warpAffine(np.pad(np.ones_like(small), pad), turn, canvas.shape[::-1], flags=cv2.INTER_NEAREST) > 0
    region = img[ny - pad : ny + 48 + pad, nx - pad : nx + 48 + pad]
    region[inside] = turned[inside]
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    errors = []
    for _ in range(frames):
        res = t.update(img)
        errors.append(centre_error(res, nx, ny, 48.0) if res.box is not None else float("inf"))
    return errors


def test_a_lost_target_is_found_again_anywhere_in_the_image() -> None:
    found = _squeezed_out(PartCFParams())
    assert found[-1] < 5.0, found
    # Around its last place only, the tracker never sees it again.
    local = _squeezed_out(PartCFParams(image_search=False))
    assert min(local) > 50.0, local


def test_a_lost_target_is_searched_for_at_the_scale_it_was_last_seen_at() -> None:
    # The tracked scale ran off 3x while the target was hidden: the search from the scale it had
    # when last seen well still finds it; from the run-off scale alone it does not.
    found = _squeezed_out(PartCFParams(), run_off=3.0)
    assert found[-1] < 5.0, found
    lost = _squeezed_out(PartCFParams(), run_off=3.0, forget_seen=True)
    assert min(lost) > 50.0, lost


def test_a_lost_target_that_turned_is_searched_for_turned() -> None:
    # It shows up turned by 30°: the search tries the tracked rotation and, in turn, -30° and
    # +30° from it (every fourth frame: the first search after it shows up is at -30°, the next at +30°).
    found = _squeezed_out(PartCFParams(), turn_deg=30.0, frames=12)
    assert found[-1] < 5.0, found
    assert min(_squeezed_out(PartCFParams(search_turns_deg=()), turn_deg=30.0, frames=12)) > 50.0


def test_search_with_a_target_larger_than_the_image_does_not_fail() -> None:
    from pickfsm.tracking.dcf import to_grey

    t = PartCFTracker()
    t.init(scene(160.0, 160.0), (160.0, 160.0, 80.0, 80.0))
    grey = to_grey(scene(160.0, 160.0, cover=1.6))
    # Windows far larger than the image at every search scale (a run-off scale): the lattice keeps
    # one, at the image's centre (it was empty, and the search raised).
    found = t._search_image(grey, replace(t.state.pose, axes=np.full(2, 500.0)))
    assert found is None or np.isfinite(found.centre).all()


def test_outline_measured_up_to_the_image_border_keeps_the_prediction_beyond_it() -> None:
    from pickfsm.tracking.partcf import measured_outline

    img = np.full((H, W, 3), 60, np.uint8)
    img[200:300, 0:90] = 200  # a bright part cut by the left border: it spans x = -40 .. 90
    predicted = np.array([[-40.0, 195.0], [85.0, 195.0], [85.0, 305.0], [-40.0, 305.0]])  # a little off
    hull = measured_outline(img, predicted, max_change=1.2)
    assert hull is not None
    inside = hull[hull[:, 0] > 1]
    lo, hi = inside.min(axis=0), inside.max(axis=0)
    # Measured where it is seen (the prediction said x = 85, y = 195 .. 305) ...
    assert abs(hi[0] - 90) <= 1 and abs(lo[1] - 200) <= 1 and abs(hi[1] - 300) <= 1, hull
    assert hull[:, 0].min() == -40.0, "... and the predicted outline kept beyond the border"
    # Something else touching the part inside the image: no measurement.
    img[250:260, 90:400] = 200
    assert measured_outline(img, predicted, max_change=1.2) is None
