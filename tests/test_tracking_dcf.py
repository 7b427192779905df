"""The correlation filter (eq. 5-7) and its Peak-to-Sidelobe Ratio (Bolme et al., 11x11 exclusion)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pickfsm.tracking.dcf import PSR_EXCLUSION, CorrelationFilter, DCFParams, DCFTracker, psr, to_grey


def texture(h: int = 480, w: int = 640, seed: int = 0, blur: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur((rng.random((h, w)) * 255).astype(np.float32), (0, 0), blur)
    return cv2.normalize(t, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)


def rgb(grey: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)


@pytest.mark.parametrize("shift", [(5, -3), (-7, 4), (0, 9), (12, 0)])
def test_filter_recovers_a_known_shift_exactly(shift: tuple[int, int]) -> None:
    grey = texture().astype(np.float32)
    f = CorrelationFilter((64, 64), sigma=2.0)
    c = np.array([320.0, 240.0])
    f.train([f.spectrum(f.sample(grey, *c, 1.0))])
    # The same image, sampled with the window moved by -shift: the target sits at +shift in it.
    det = f.detect(f.spectrum(f.sample(grey, c[0] - shift[0], c[1] - shift[1], 1.0)))
    assert (round(det.dx), round(det.dy)) == shift
    # The integer peak is exact; the parabolic sub-pixel refinement stays within a quarter pixel.
    assert det.dx == pytest.approx(shift[0], abs=0.3) and det.dy == pytest.approx(shift[1], abs=0.3)


def test_tracker_follows_a_translating_texture_to_the_pixel() -> None:
    scene = texture(seed=3)
    t = DCFTracker(DCFParams(scale_step=1.0))
    t.init(rgb(scene), (280.0, 200.0, 80.0, 80.0))
    x = 0
    for step in (3, 4, -2, 5, 6, -4, 2):
        x += step
        res = t.update(rgb(np.roll(scene, x, axis=1)))
        assert res.box is not None
        assert res.box[0] == pytest.approx(280.0 + x, abs=0.3)
        assert res.box[1] == pytest.approx(200.0, abs=0.3)
        assert not res.occluded


def test_psr_excludes_an_11x11_window_around_the_peak() -> None:
    rng = np.random.default_rng(1)
    resp = rng.normal(0.0, 0.01, (64, 64)).astype(np.float32)
    resp[30, 40] = 1.0
    resp[26:35, 36:45] += 0.5  # a broad main lobe inside the window: not part of the sidelobe
    resp[30, 40] = 1.0
    side = np.ones((64, 64), bool)
    side[25:36, 35:46] = False  # 11x11 centred on (30, 40)
    expected = (1.0 - resp[side].mean()) / resp[side].std()
    assert PSR_EXCLUSION == 11
    assert psr(resp) == pytest.approx(expected, rel=1e-4)
    # Without the window the main lobe lands in the sidelobe and the ratio collapses.
    assert psr(resp, exclude=1) < 0.3 * psr(resp)


def test_psr_window_wraps_around_the_borders() -> None:
    resp = np.zeros((32, 32), np.float32)
    resp[0, 0] = 1.0
    resp[31, 31] = 0.7  # a wrapped neighbour of the peak: excluded
    resp[16, 16] = 0.3
    side = np.ones((32, 32), bool)
    rows = np.arange(-5, 6) % 32
    side[np.ix_(rows, rows)] = False
    expected = (1.0 - resp[side].mean()) / resp[side].std()
    assert psr(resp) == pytest.approx(expected, rel=1e-5)


def test_psr_drops_when_the_target_is_occluded() -> None:
    scene = texture(seed=5)
    t = DCFTracker()
    t.init(rgb(scene), (280.0, 200.0, 80.0, 80.0))
    clean = t.update(rgb(scene))
    covered = scene.copy()
    covered[190:290, 270:330] = 128  # 60% of the target (and its margin) behind a flat plate
    hidden = t.update(rgb(covered))
    assert clean.psr > 20
    assert hidden.psr < 0.5 * clean.psr


def test_to_grey_accepts_rgb_and_grey() -> None:
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 1] = 200
    assert to_grey(img).shape == (4, 5) and to_grey(img).dtype == np.float32
    assert to_grey(img[..., 1]).max() == 200


def test_update_before_init_raises() -> None:
    with pytest.raises(RuntimeError):
        DCFTracker().update(np.zeros((10, 10, 3), np.uint8))
