"""A discriminative correlation filter (MOSSE / DCF family), learned in closed form in the Fourier domain.

Seed 000 §3.2, eq. 5–7, after Bolme et al. (CVPR 2010): the filter H minimises
Σ_i |F̄_i H − G_i|² over the training patches F_i (all circular shifts of the
patch around the target, implicitly), whose closed form is element-wise,

    H^l = Σ_i Ḡ_i F_i^l / (Σ_i Σ_k F̄_i^k F_i^k + λ),

with one numerator per feature channel l and a denominator shared by the
channels (the multi-channel form of Danelljan et al., 2014). Online, the
numerator and denominator are running averages with learning rate η, so the
filter adapts as the target's appearance changes. A patch is the log of the
grey levels, normalised to zero mean and unit norm and multiplied by a
cosine window, as in MOSSE; the desired output G is a Gaussian peak at the
target centre (at index 0 of the circular response).

Confidence is the Peak-to-Sidelobe Ratio of Bolme et al.: (peak − μ)/σ over
the sidelobe, i.e. every response pixel *except* an 11×11 window around the
peak (OpenCV's MOSSE computes it over the whole map, without the window).
Typical values: 20–60 for a good track, below ~7 for occlusion or failure.

`CorrelationFilter` is the building block (one filter in a fixed template
grid, sampled from the image at any centre and scale); `DCFTracker` is the
plain single-filter tracker registered as `dcf`, with a small multi-scale
search. The part-based tracker (`partcf`) uses many of these filters.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
from pydantic import Field, StrictFloat, StrictInt

from pickfsm.params import Params
from pickfsm.types import Box, TrackResult

PSR_EXCLUSION = 11  # the sidelobe excludes an 11×11 window around the peak (Bolme et al. 2010)


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """float32 grey levels of an HxWx3 RGB (or already grey) uint8 image."""
    if rgb.ndim == 3:
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return rgb.astype(np.float32, copy=False)


def psr(response: np.ndarray, peak: tuple[int, int] | None = None, exclude: int = PSR_EXCLUSION) -> float:
    """Peak-to-Sidelobe Ratio of a (circular) correlation response.

    The sidelobe is the whole map less an `exclude`×`exclude` window centred on
    the peak, wrapped around the borders as the response is circular.
    """
    H, W = response.shape
    if peak is None:
        idx = int(np.argmax(response))
        peak = (idx // W, idx % W)
    py, px = peak
    r = exclude // 2
    ys = np.arange(py - r, py + r + 1) % H if exclude < H else np.arange(H)
    xs = np.arange(px - r, px + r + 1) % W if exclude < W else np.arange(W)
    ys, xs = np.unique(ys), np.unique(xs)
    win = response[np.ix_(ys, xs)]
    n = response.size - win.size
    if n < 2:
        return 0.0
    s1 = float(response.sum(dtype=np.float64)) - float(win.sum(dtype=np.float64))
    s2 = float(np.square(response, dtype=np.float64).sum()) - float(np.square(win, dtype=np.float64).sum())
    mean = s1 / n
    var = max(s2 / n - mean * mean, 0.0)
    std = np.sqrt(var)
    return float((response[py, px] - mean) / std) if std > 1e-12 else 0.0


def _cosine_window(h: int, w: int) -> np.ndarray:
    return np.outer(np.hanning(h + 2)[1:-1], np.hanning(w + 2)[1:-1]).astype(np.float32)


def _gaussian_label(h: int, w: int, sigma: float) -> np.ndarray:
    """A Gaussian peak at index (0, 0) of a circular h×w grid."""
    ys = np.fft.fftfreq(h, 1.0 / h).astype(np.float32)  # 0, 1, ..., -1
    xs = np.fft.fftfreq(w, 1.0 / w).astype(np.float32)
    d2 = ys[:, None] ** 2 + xs[None, :] ** 2
    return np.exp(-0.5 * d2 / (sigma * sigma)).astype(np.float32)


def analyse(responses: np.ndarray, exclude: int = PSR_EXCLUSION) -> tuple[np.ndarray, ...]:
    """Peak displacement (dx, dy, sub-pixel, in grid px, circular), peak value and PSR of a
    batch of (N, H, W) responses, vectorised over the batch."""
    N, H, W = responses.shape
    flat = responses.reshape(N, -1)
    idx = flat.argmax(axis=1)
    py, px = idx // W, idx % W
    n = np.arange(N)
    peak = flat[n, idx].astype(np.float64)
    up, down = responses[n, (py - 1) % H, px], responses[n, (py + 1) % H, px]
    left, right = responses[n, py, (px - 1) % W], responses[n, py, (px + 1) % W]

    def sub(a: np.ndarray, c: np.ndarray, b: np.ndarray) -> np.ndarray:
        den = a - 2.0 * c + b
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(np.abs(den) > 1e-12, 0.5 * (a - b) / den, 0.0)
        return np.clip(off, -0.5, 0.5)

    sy, sx = sub(up, peak, down), sub(left, peak, right)
    dy = np.where(py <= H // 2, py, py - H) + sy
    dx = np.where(px <= W // 2, px, px - W) + sx
    # PSR: the sidelobe is the map less the (wrapped) exclusion window around the peak.
    r = exclude // 2
    ry = min(exclude, H)
    rx = min(exclude, W)
    rows = (py[:, None] + np.arange(-r, -r + ry)[None, :]) % H
    cols = (px[:, None] + np.arange(-r, -r + rx)[None, :]) % W
    win = responses[n[:, None, None], rows[:, :, None], cols[:, None, :]].astype(np.float64)
    count = H * W - ry * rx
    total = flat.sum(axis=1, dtype=np.float64) - win.sum(axis=(1, 2))
    total2 = np.square(flat, dtype=np.float64).sum(axis=1) - np.square(win).sum(axis=(1, 2))
    if count < 2:
        return dx, dy, peak, np.zeros(N)
    mean = total / count
    std = np.sqrt(np.maximum(total2 / count - mean * mean, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(std > 1e-12, (peak - mean) / std, 0.0)
    return dx, dy, peak, ratio


class ResponsePeak:
    """The peak of one filter's response to one patch: where the filter found its target (dx, dy:
    template pixels from the patch centre), the peak's value and its PSR."""

    __slots__ = ("dx", "dy", "peak", "psr")

    def __init__(self, dx: float, dy: float, peak: float, psr_value: float) -> None:
        self.dx, self.dy, self.peak, self.psr = dx, dy, peak, psr_value


def features_spectrum(patches: np.ndarray, window: np.ndarray, features: str) -> np.ndarray:
    """FFT of the windowed, normalised features of (N, th, tw) patches: (N, C, th, tw // 2 + 1)
    complex (the half spectrum of real signals: every product the filters take of two such
    spectra is again one, so nothing is lost and the transforms cost about a third).

    MOSSE's preprocessing: log of the grey levels, zero mean, unit norm, cosine window;
    `grey_grad` adds the x and y gradients of the log image as two more channels."""
    x = np.log1p(patches)
    if features == "grey_grad":
        gx = np.zeros_like(x)
        gy = np.zeros_like(x)
        gx[:, :, 1:-1] = 0.5 * (x[:, :, 2:] - x[:, :, :-2])
        gy[:, 1:-1, :] = 0.5 * (x[:, 2:, :] - x[:, :-2, :])
        stack = np.stack([x, gx, gy], axis=1)
    else:
        stack = x[:, None]
    stack = stack - stack.mean(axis=(2, 3), keepdims=True)
    norm = np.sqrt(np.square(stack).sum(axis=(2, 3), keepdims=True)) + 1e-5
    return np.fft.rfft2(stack / norm * window)


class FilterBank:
    """n correlation filters sharing one th×tw template grid, learned and applied in one batch.

    Each filter is sampled from the image around a centre (image pixels) at a
    scale (image pixels per template pixel), so a filter follows its target
    across scales without being resized.
    """

    def __init__(
        self,
        n: int,
        template_hw: tuple[int, int],
        sigma: float,
        lam: float = 1e-2,
        features: Literal["grey", "grey_grad"] = "grey",
    ) -> None:
        self.n = n
        self.th, self.tw = template_hw
        self.window = _cosine_window(self.th, self.tw)
        self.G = np.fft.rfft2(_gaussian_label(self.th, self.tw, sigma)).astype(np.complex64)
        self.lam = lam
        self.features = features
        self.A: np.ndarray | None = None  # numerators (n, C, th, tw // 2 + 1): half spectra
        self.B: np.ndarray | None = None  # shared denominators (n, th, tw // 2 + 1)
        self._Hc: np.ndarray | None = None  # conj(H) = conj(A) / (B + λ), cached

    def sample(self, grey: np.ndarray, centres: np.ndarray, scales: np.ndarray, angle: float = 0.0) -> np.ndarray:
        """(M, th, tw) patches centred on `centres` (M, 2) at `scales` (M,) image px per grid px,
        the grid turned by `angle` (rad) in the image."""
        out = np.empty((len(centres), self.th, self.tw), np.float32)
        ox, oy = (self.tw - 1) / 2.0, (self.th - 1) / 2.0
        ca, sa = np.cos(angle), np.sin(angle)
        for i, ((cx, cy), s) in enumerate(zip(centres, scales, strict=False)):
            a, b = s * ca, s * sa
            M = np.array([[a, -b, cx - a * ox + b * oy], [b, a, cy - b * ox - a * oy]])
            out[i] = cv2.warpAffine(
                grey,
                M,
                (self.tw, self.th),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REPLICATE,
            )
        return out

    def spectra(self, patches: np.ndarray) -> np.ndarray:
        return features_spectrum(patches, self.window, self.features)

    def train(self, spectra: np.ndarray, which: np.ndarray, rate: float | None = None) -> None:
        """Eq. 7 from spectra (M, C, th, tw) of filters `which` (M,); `rate` blends into the current
        filters (online update). Several spectra of one filter are averaged."""
        which = np.asarray(which)
        C = spectra.shape[1]
        if self.A is None:
            self.A = np.zeros((self.n, C) + spectra.shape[2:], np.complex64)
            self.B = np.zeros((self.n,) + spectra.shape[2:], np.float32)
        assert self.B is not None
        A_new = np.conj(self.G)[None, None] * spectra
        B_new = (spectra * np.conj(spectra)).real.sum(axis=1)
        for j in np.unique(which):
            sel = which == j
            a, b = A_new[sel].mean(axis=0), B_new[sel].mean(axis=0)
            if rate is None:
                self.A[j], self.B[j] = a, b
            else:
                self.A[j] = (1.0 - rate) * self.A[j] + rate * a
                self.B[j] = (1.0 - rate) * self.B[j] + rate * b
        self._Hc = None

    @property
    def trained(self) -> bool:
        return self.A is not None

    def respond(self, Z: np.ndarray, which: np.ndarray) -> np.ndarray:
        """(M, th, tw) spatial responses of filters `which` (M,) to patch spectra Z (M, C, th, tw)."""
        assert self.A is not None and self.B is not None
        if self._Hc is None:
            self._Hc = (np.conj(self.A) / (self.B + self.lam)[:, None]).astype(np.complex64)
        return np.fft.irfft2((self._Hc[which] * Z).sum(axis=1), s=(self.th, self.tw)).astype(np.float32)

    def detect(
        self, grey: np.ndarray, centres: np.ndarray, scales: np.ndarray, which: np.ndarray, angle: float = 0.0
    ) -> tuple[np.ndarray, ...]:
        """Sample, respond, analyse: (dx, dy, peak, psr) arrays, displacements in grid px."""
        Z = self.spectra(self.sample(grey, centres, scales, angle))
        return analyse(self.respond(Z, np.asarray(which)))


class CorrelationFilter:
    """One correlation filter on a th×tw grid (a bank of one), with single-patch helpers."""

    def __init__(
        self,
        template_hw: tuple[int, int],
        sigma: float,
        lam: float = 1e-2,
        features: Literal["grey", "grey_grad"] = "grey",
    ) -> None:
        self.bank = FilterBank(1, template_hw, sigma, lam, features)
        self.th, self.tw = template_hw

    def sample(self, grey: np.ndarray, cx: float, cy: float, scale: float, M: np.ndarray | None = None) -> np.ndarray:
        """The th×tw patch centred on (cx, cy) at `scale` image px per template px (borders replicated)."""
        if M is None:
            return self.bank.sample(grey, np.array([[cx, cy]]), np.array([scale]))[0]
        return cv2.warpAffine(
            grey, M, (self.tw, self.th), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE
        )

    def spectrum(self, patch: np.ndarray) -> np.ndarray:
        """(C, th, tw) spectrum of one patch."""
        return self.bank.spectra(patch[None])[0]

    def train(self, spectra: list[np.ndarray], rate: float | None = None) -> None:
        self.bank.train(np.stack(spectra), np.zeros(len(spectra), int), rate)

    @property
    def trained(self) -> bool:
        return self.bank.trained

    def respond(self, Z: np.ndarray) -> np.ndarray:
        return self.bank.respond(Z[None], np.zeros(1, int))[0]

    def detect(self, Z: np.ndarray) -> ResponsePeak:
        dx, dy, peak, ratio = analyse(self.respond(Z)[None])
        return ResponsePeak(float(dx[0]), float(dy[0]), float(peak[0]), float(ratio[0]))


def perturbed_spectra(
    f: CorrelationFilter, grey: np.ndarray, cx: float, cy: float, scale: float, count: int, rng: np.random.Generator
) -> list[np.ndarray]:
    """The initial patch plus `count` small random rotations and scalings of it (Bolme's initialisation)."""
    out = [f.spectrum(f.sample(grey, cx, cy, scale))]
    for _ in range(count):
        a = rng.uniform(-0.15, 0.15)
        s = scale * rng.uniform(0.93, 1.07)
        c, si = np.cos(a) * s, np.sin(a) * s
        ox, oy = (f.tw - 1) / 2.0, (f.th - 1) / 2.0
        M = np.array([[c, -si, cx - c * ox + si * oy], [si, c, cy - si * ox - c * oy]])
        out.append(f.spectrum(f.sample(grey, cx, cy, scale, M)))
    return out


def template_shape(w: float, h: float, padding: float, template_px: int) -> tuple[tuple[int, int], float]:
    """Template grid (th, tw) for a w×h target padded by `padding`, longest side `template_px`; and the
    image-px-per-template-px scale."""
    pw, ph = w * (1.0 + padding), h * (1.0 + padding)
    scale = max(pw, ph) / template_px
    tw = int(max(8, min(template_px, round(pw / scale))))
    th = int(max(8, min(template_px, round(ph / scale))))
    # Even sizes keep the centre convention simple and FFTs fast.
    return (th + th % 2, tw + tw % 2), float(scale)


# ----------------------------------------------------------------------- the plain tracker


# Shared by the DCF trackers. PSR values: 20-60 on a good track, below ~7 when occluded; a
# threshold above 100 is never reached. λ regularises the float32 denominator B + λ (B ≈ 1 per
# bin on average, the patches having unit norm): below ~1e-38 it is 0 there and empty bins
# divide by 0, below 1e-8 it is lost in B's rounding; above 100 it swamps B everywhere (the
# filter is then a plain template correlation).
MAX_PSR = 100.0
MIN_LAMBDA, MAX_LAMBDA = 1e-8, 100.0
MAX_PADDING = 10.0  # context around a target, in target sizes (the grid is template_px whatever it is)
MAX_SIGMA_FACTOR = 10.0  # σ of the label in target sizes: wider is a flat label
MAX_PERTURBATIONS = 64  # warped training copies, an FFT each at init (per filter)
MAX_SEED = 2**32 - 1


class DCFParams(Params):
    padding: StrictFloat = Field(
        1.5, ge=0, le=MAX_PADDING, description="context around the target: window = (1 + padding) × box"
    )
    template_px: StrictInt = Field(64, ge=16, le=256, description="longest side of the filter's grid")
    sigma_factor: StrictFloat = Field(
        0.1, gt=0, le=MAX_SIGMA_FACTOR, description="σ of the desired peak, × sqrt(target area) in grid px"
    )
    lam: StrictFloat = Field(1e-2, ge=MIN_LAMBDA, le=MAX_LAMBDA, description="regulariser λ")
    learning_rate: StrictFloat = Field(0.1, ge=0, le=1, description="η of the online update (0: never updated)")
    features: Literal["grey", "grey_grad"] = "grey"
    scale_step: StrictFloat = Field(
        1.04, ge=1.0, le=2.0, description="multi-scale search: scales step^-1, 1, step (1: none)"
    )
    psr_update: StrictFloat = Field(7.0, ge=0, le=MAX_PSR, description="update the model only at or above this PSR")
    psr_occluded: StrictFloat = Field(
        5.0, ge=0, le=MAX_PSR, description="below this PSR the target is occluded (box held)"
    )
    lost_after: StrictInt = Field(10, ge=1, le=10_000, description="occluded frames in a row before the target is lost")
    init_perturbations: StrictInt = Field(
        8, ge=0, le=MAX_PERTURBATIONS, description="warped copies of the first patch for training"
    )
    seed: StrictInt = Field(0, ge=0, le=MAX_SEED, description="of the training perturbations")


class DCFTracker:
    """The plain correlation-filter tracker: one filter over the whole target, PSR, multi-scale search."""

    def __init__(self, params: DCFParams | None = None) -> None:
        self.p = params or DCFParams()
        self.filter: CorrelationFilter | None = None
        self._c = np.zeros(2)
        self._size = np.zeros(2)  # target w, h at scale 1
        self._scale = 1.0  # current target scale (relative to the initial box)
        self._grid_scale = 1.0  # image px per template px at scale 1
        self._bad = 0
        self._shape = (0, 0)

    def init(self, rgb: np.ndarray, box: Box) -> None:
        x, y, w, h = (float(v) for v in box)
        w, h = max(w, 2.0), max(h, 2.0)
        grey = to_grey(rgb)
        self._shape = grey.shape
        (th, tw), gs = template_shape(w, h, self.p.padding, self.p.template_px)
        sigma = self.p.sigma_factor * np.sqrt((w / gs) * (h / gs))
        self.filter = CorrelationFilter((th, tw), max(sigma, 0.75), self.p.lam, self.p.features)
        self._c = np.array([x + w / 2.0, y + h / 2.0])
        self._size = np.array([w, h])
        self._scale, self._grid_scale, self._bad = 1.0, gs, 0
        rng = np.random.default_rng(self.p.seed)
        self.filter.train(
            perturbed_spectra(self.filter, grey, self._c[0], self._c[1], gs, self.p.init_perturbations, rng)
        )

    def box(self) -> Box:
        w, h = self._size * self._scale
        return (float(self._c[0] - w / 2), float(self._c[1] - h / 2), float(w), float(h))

    def update(self, rgb: np.ndarray) -> TrackResult:
        f = self.filter
        if f is None:
            raise RuntimeError("tracker used before init()")
        grey = to_grey(rgb)
        step = self.p.scale_step
        factors = (1.0,) if step <= 1.0 else (1.0 / step, 1.0, step)
        best: tuple[float, float, ResponsePeak] | None = None
        for k in factors:
            s = self._grid_scale * self._scale * k
            found = f.detect(f.spectrum(f.sample(grey, self._c[0], self._c[1], s)))
            score = found.peak * (1.0 if k == 1.0 else 0.99)
            if best is None or score > best[0]:
                best = (score, k, found)
        assert best is not None
        _, k, found = best
        if found.psr < self.p.psr_occluded:
            self._bad += 1
            # The plain filter still follows its peak (MOSSE does); it only stops learning.
            self._move(found, k)
            return TrackResult(self.box(), found.psr, occluded=True, lost=self._bad >= self.p.lost_after)
        self._bad = 0
        self._move(found, k)
        if found.psr >= self.p.psr_update and self.p.learning_rate > 0:
            s = self._grid_scale * self._scale
            f.train([f.spectrum(f.sample(grey, self._c[0], self._c[1], s))], self.p.learning_rate)
        return TrackResult(self.box(), found.psr)

    def _move(self, found: ResponsePeak, k: float) -> None:
        s = self._grid_scale * self._scale * k
        self._c = self._c + np.array([found.dx, found.dy]) * s
        self._scale *= k
        H, W = self._shape
        self._c = np.clip(self._c, [0.0, 0.0], [W - 1.0, H - 1.0])
