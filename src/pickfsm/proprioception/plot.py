"""The proprioception plot of seed 000 Figure 10: P1, P2, x_f and F_g over time.

Four stacked panels on one time axis: the bellows pressures P1 and P2 (kPa),
the finger position x_f (mm), the fingertip force F_g (N) with the contact
threshold σ, the contact and contact-loss events, and a strip naming the
state that was active, whose colour also shades the panels behind the
curves. Drawn with matplotlib when it is installed, else with OpenCV (the
same layout, into a PNG).

    log = load_proprio_log("run.npz")
    plot_proprio(log, "run.png")                       # whole log
    plot_proprio(log, "grasp.png", t_range=(12.0, 15.0))

F_g is the one the estimator reported at each sample during the run; a log
without it (free motions from `pickfsm calibrate contact --save-log`) is
replayed through an estimator first (`estimator=`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickfsm.proprioception.recording import ProprioLog

# Transitions worth a line on the force panel: event -> colour (RGB) and short label.
EVENT_STYLE: dict[str, tuple[tuple[int, int, int], str]] = {
    "contact": ((0, 150, 60), "contact"),
    "contact_lost": ((210, 30, 30), "contact lost"),
    "grasp_failed": ((210, 30, 30), "grasp failed"),
    "verified": ((40, 90, 200), "verified"),
    "released": ((120, 60, 170), "released"),
}
STATE_PALETTE = [
    (255, 224, 178),
    (200, 230, 201),
    (187, 222, 251),
    (248, 187, 208),
    (225, 190, 231),
    (255, 249, 196),
    (178, 235, 242),
    (215, 204, 200),
    (220, 237, 200),
    (255, 205, 210),
    (197, 202, 233),
    (240, 244, 195),
    (255, 224, 130),
    (179, 229, 252),
    (209, 196, 233),
    (255, 171, 145),
]
P1_RGB, P2_RGB, X_RGB, F_RGB, SIGMA_RGB = (31, 119, 180), (255, 127, 14), (44, 160, 44), (20, 20, 20), (214, 39, 40)


class PlotError(ValueError):
    """Nothing to draw, or a bad request; the message says why."""


@dataclass
class PlotData:
    """What the figure shows, in plot units (s, kPa, mm, N)."""

    t: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    x_mm: np.ndarray
    f: np.ndarray
    sigma_n: float | None
    states: list[tuple[float, float, str]] = field(default_factory=list)  # (start, end, name)
    events: list[tuple[float, str]] = field(default_factory=list)  # transitions: (t, event)
    contact_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per-tick contact onsets
    loss_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per-sample eq. 12 (or per-tick) losses
    title: str = ""


def replay_forces(log: ProprioLog, estimator: str = "momentum_observer") -> np.ndarray:
    """F_g at every sample by feeding the log's batches to an estimator (model from the log's meta)."""
    from pickfsm.proprioception.calibrate import estimator_forces, estimator_params, make_estimator
    from pickfsm.proprioception.gripper_model import GripperModel

    gripper = log.meta.get("gripper")
    model = GripperModel(**gripper) if isinstance(gripper, dict) else GripperModel()
    values = dict(log.meta.get("estimator_params") or {})
    for key in ("sigma_n", "delta_n", "k"):
        if key in log.meta:
            values.setdefault(key, log.meta[key])
    return estimator_forces(make_estimator(estimator, estimator_params(estimator, values), model), log)


def plot_data(
    log: ProprioLog,
    t_range: tuple[float | None, float | None] | None = None,
    *,
    estimator: str | None = None,
    title: str | None = None,
) -> PlotData:
    """The series, events and state segments of the log, cut to t_range."""
    if len(log) == 0:
        raise PlotError("the log holds no samples")
    t = np.asarray(log.stamp, dtype=float)
    f = np.asarray(log.f_g_n, dtype=float)
    if estimator is not None or not np.isfinite(f).any():
        f = replay_forces(log, estimator or "momentum_observer")
    lo = -math.inf if t_range is None or t_range[0] is None else float(t_range[0])
    hi = math.inf if t_range is None or t_range[1] is None else float(t_range[1])
    keep = np.isfinite(t) & (t >= lo) & (t <= hi)
    if not keep.any():
        raise PlotError(
            f"no samples between {lo:g} and {hi:g} s (the log spans {np.nanmin(t):.3f} to {np.nanmax(t):.3f} s)"
        )
    sigma = log.meta.get("sigma_n")
    k = int(log.meta.get("k", 3))
    delta = log.meta.get("delta_n")
    # eq. 12 at each sample, over the valid force samples in order (as the estimator decided it)
    loss = np.zeros(0)
    finite = np.flatnonzero(np.isfinite(f))
    if delta is not None and len(finite) > k:
        fv = f[finite]
        hit = finite[k:][(fv[k:] - fv[:-k]) < -float(delta)]
        loss = t[hit]
    elif "contact_lost" in log.contact and len(log.tick_t):
        loss = log.tick_t[np.asarray(log.contact["contact_lost"], dtype=bool)]
    contact_t = np.zeros(0)
    if "contact" in log.contact and len(log.tick_t):
        c = np.asarray(log.contact["contact"], dtype=bool)
        rises = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
        contact_t = log.tick_t[rises]
    states: list[tuple[float, float, str]] = []
    names = log.tick_states()
    start = float(t[0])
    for i, name in enumerate(names):
        end = float(log.tick_t[i])
        if states and states[-1][2] == name:
            states[-1] = (states[-1][0], end, name)
        else:
            states.append((start, end, name))
        start = end
    states = [(max(a, lo), min(b, hi), n) for a, b, n in states if b > lo and a < hi and n]
    events = []
    tr = log.transitions
    if "t" in tr and "event" in tr:
        events = [
            (float(tt), str(ev))
            for tt, ev in zip(tr["t"], tr["event"], strict=False)
            if lo <= tt <= hi and ev in EVENT_STYLE
        ]
    within = lambda a: a[(a >= lo) & (a <= hi)]  # noqa: E731
    meta_title = log.meta.get("mission") or log.meta.get("kind") or ""
    return PlotData(
        t=t[keep],
        p1=np.asarray(log.p1_kpa)[keep],
        p2=np.asarray(log.p2_kpa)[keep],
        x_mm=1e3 * np.asarray(log.x_f_m)[keep],
        f=f[keep],
        sigma_n=float(sigma) if sigma is not None else None,
        states=states,
        events=events,
        contact_t=within(contact_t),
        loss_t=within(np.asarray(loss, dtype=float)),
        title=title if title is not None else str(meta_title),
    )


def plot_proprio(
    log: ProprioLog,
    out: str | Path,
    *,
    t_range: tuple[float | None, float | None] | None = None,
    estimator: str | None = None,
    title: str | None = None,
    renderer: str = "auto",
    size: tuple[int, int] = (1400, 1000),
) -> Path:
    """Draw the log into `out` (PNG; matplotlib also writes .pdf/.svg). Returns the path."""
    data = plot_data(log, t_range, estimator=estimator, title=title)
    out = Path(out)
    if renderer not in ("auto", "matplotlib", "opencv"):
        raise PlotError(f"renderer {renderer!r}: choose auto, matplotlib or opencv")
    if renderer in ("auto", "matplotlib"):
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            if renderer == "matplotlib":
                raise PlotError("matplotlib is not installed (use the opencv renderer)") from None
        else:
            _draw_matplotlib(data, out, size)
            return out
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise PlotError(f"{out}: the OpenCV renderer writes .png or .jpg")
    image = render_opencv(data, size)
    import cv2

    if not cv2.imwrite(str(out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise PlotError(f"{out}: cannot write the image")
    return out


# ----------------------------------------------------------------------- shared helpers


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.zeros(0)
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return np.arange(first, hi + step * 1e-6, step)


def _limits(*series: np.ndarray, extra: tuple[float, ...] = ()) -> tuple[float, float]:
    vals = [s[np.isfinite(s)] for s in series]
    vals = [v for v in vals if len(v)]
    lo = min([float(v.min()) for v in vals] + list(extra)) if vals or extra else 0.0
    hi = max([float(v.max()) for v in vals] + list(extra)) if vals or extra else 1.0
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.06 * (hi - lo)
    return lo - pad, hi + pad


def _state_colours(data: PlotData) -> dict[str, tuple[int, int, int]]:
    out: dict[str, tuple[int, int, int]] = {}
    for _, _, name in data.states:
        if name not in out:
            out[name] = STATE_PALETTE[len(out) % len(STATE_PALETTE)]
    return out


def _fmt(v: float) -> str:
    return f"{v:.10g}" if abs(v) >= 1e-9 else "0"


# ----------------------------------------------------------------------- OpenCV renderer


def _envelope(t: np.ndarray, y: np.ndarray, x0: int, x1: int, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-column min/max of y (so spikes survive), as a polyline's x and y."""
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if len(t) == 0:
        return np.zeros(0), np.zeros(0)
    px = x0 + (t - t0) / max(t1 - t0, 1e-12) * (x1 - x0)
    if len(t) <= 2 * (x1 - x0):
        return px, y
    col = np.floor(px).astype(int)
    starts = np.flatnonzero(np.concatenate([[True], col[1:] != col[:-1]]))
    lo = np.minimum.reduceat(y, starts)
    hi = np.maximum.reduceat(y, starts)
    xs = np.repeat(col[starts].astype(float), 2)
    ys = np.empty(2 * len(starts))
    ys[0::2], ys[1::2] = lo, hi
    return xs, ys


def render_opencv(data: PlotData, size: tuple[int, int] = (1400, 1000)) -> np.ndarray:  # noqa: C901 - issue 15: the second renderer is to go (one plot model, matplotlib)
    """The figure as an HxWx3 uint8 RGB image."""
    import cv2

    W, H = size
    img = np.full((H, W, 3), 255, dtype=np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = max(0.4, W / 2800)
    thick = 1
    left, right, top = int(0.085 * W), int(0.02 * W), int(0.06 * H)
    strip_h = int(0.045 * H)
    bottom = int(0.1 * H)
    gap = int(0.018 * H)
    n_panels = 3
    panel_h = (H - top - bottom - strip_h - gap * n_panels) // n_panels
    x0, x1 = left, W - right
    t0, t1 = float(data.t[0]), float(data.t[-1])
    if t1 - t0 < 1e-9:
        t1 = t0 + 1e-3
    colours = _state_colours(data)

    def tx(tt: float) -> int:
        return int(round(x0 + (tt - t0) / (t1 - t0) * (x1 - x0)))

    def text(s: str, org: tuple[int, int], colour=(0, 0, 0), sc: float = scale, anchor: str = "left") -> None:
        s = s.encode("ascii", "replace").decode()
        (tw, th), _ = cv2.getTextSize(s, font, sc, thick)
        x, y = org
        if anchor == "right":
            x -= tw
        elif anchor == "center":
            x -= tw // 2
        cv2.putText(img, s, (x, y + th // 2), font, sc, colour, thick, cv2.LINE_AA)

    if data.title:
        text(data.title, (W // 2, top // 2), sc=scale * 1.3, anchor="center")
    panels = [
        ("pressure (kPa)", [(data.p1, P1_RGB, "P1"), (data.p2, P2_RGB, "P2")], ()),
        ("x_f (mm)", [(data.x_mm, X_RGB, "x_f")], ()),
        ("F_g (N)", [(data.f, F_RGB, "F_g")], (data.sigma_n,) if data.sigma_n is not None else ()),
    ]
    y_top = top
    for title, curves, extra in panels:
        y_bot = y_top + panel_h
        for a, b, name in data.states:  # state shading behind the curves
            c = tuple(int(0.55 * v + 0.45 * 255) for v in colours[name])
            cv2.rectangle(img, (tx(a), y_top), (tx(b), y_bot), c, -1)
        lo, hi = _limits(*[c[0] for c in curves], extra=extra)

        def ty(v: np.ndarray | float, lo: float = lo, hi: float = hi, y_top: int = y_top, y_bot: int = y_bot) -> Any:
            return y_bot - (np.asarray(v) - lo) / (hi - lo) * (y_bot - y_top)

        for v in nice_ticks(lo, hi):
            yy = int(round(float(ty(v))))
            cv2.line(img, (x0, yy), (x1, yy), (225, 225, 225), 1)
            text(_fmt(float(v)), (x0 - 6, yy), (60, 60, 60), anchor="right")
        for tt in nice_ticks(t0, t1, 8):
            cv2.line(img, (tx(tt), y_top), (tx(tt), y_bot), (235, 235, 235), 1)
        if extra:  # σ
            yy = int(round(float(ty(extra[0]))))
            for xd in range(x0, x1, 14):  # dashed
                cv2.line(img, (xd, yy), (min(xd + 8, x1), yy), SIGMA_RGB, 1, cv2.LINE_AA)
            text(f"sigma = {extra[0]:g} N", (x1 - 4, yy - int(10 * scale * 2)), SIGMA_RGB, anchor="right")
        for series, colour, _ in curves:
            xs, ys = _envelope(data.t, series, x0, x1, t0, t1)
            if len(xs) >= 2:
                pts = np.column_stack([xs, ty(ys)]).round().astype(np.int32)
                cv2.polylines(img, [pts], False, colour, 1 if len(xs) > 2 * (x1 - x0) else 2, cv2.LINE_AA)
        if title.startswith("F_g"):
            label_ends: list[int] = []  # right end of the labels on each line, to stack close ones
            for tt, ev in data.events:
                colour, label = EVENT_STYLE[ev]
                xx = tx(tt)
                for yd in range(y_top, y_bot, 10):  # dashed
                    cv2.line(img, (xx, yd), (xx, min(yd + 5, y_bot)), colour, 1)
                width = int(cv2.getTextSize(label, font, scale * 0.85, thick)[0][0])
                row = next((i for i, end in enumerate(label_ends) if end < xx), len(label_ends))
                if row == len(label_ends):
                    label_ends.append(0)
                label_ends[row] = xx + 3 + width + 4
                text(label, (xx + 3, y_top + 10 + row * int(18 * scale * 2)), colour, sc=scale * 0.85)
            for tt in data.contact_t:
                cv2.drawMarker(img, (tx(tt), y_bot - 8), (0, 150, 60), cv2.MARKER_TRIANGLE_UP, 12, 2)
            for tt in data.loss_t:
                cv2.drawMarker(img, (tx(tt), y_top + 24), (210, 30, 30), cv2.MARKER_TRIANGLE_DOWN, 10, 2)
        cv2.rectangle(img, (x0, y_top), (x1, y_bot), (0, 0, 0), 1)
        # the panel's name and its legend, top left inside the panel
        legend_x = x0 + 8
        text(title, (legend_x, y_top + 12), (0, 0, 0))
        legend_x += int(cv2.getTextSize(title, font, scale, thick)[0][0]) + 16
        if len(curves) > 1:
            for _, colour, name in curves:
                cv2.line(img, (legend_x, y_top + 12), (legend_x + 18, y_top + 12), colour, 2)
                text(name, (legend_x + 22, y_top + 12), colour)
                legend_x += 22 + int(cv2.getTextSize(name, font, scale, thick)[0][0]) + 14
        y_top = y_bot + gap
    # the state strip
    y_bot = y_top + strip_h
    for a, b, name in data.states:
        cv2.rectangle(img, (tx(a), y_top), (tx(b), y_bot), colours[name], -1)
        (tw, _), _ = cv2.getTextSize(name, font, scale * 0.8, thick)
        if tx(b) - tx(a) > tw + 6:
            text(name, ((tx(a) + tx(b)) // 2, (y_top + y_bot) // 2), (40, 40, 40), sc=scale * 0.8, anchor="center")
    cv2.rectangle(img, (x0, y_top), (x1, y_bot), (0, 0, 0), 1)
    text("state", (x0 - 6, (y_top + y_bot) // 2), (60, 60, 60), anchor="right")
    for tt in nice_ticks(t0, t1, 8):
        cv2.line(img, (tx(tt), y_bot), (tx(tt), y_bot + 5), (0, 0, 0), 1)
        text(_fmt(round(float(tt), 6)), (tx(tt), y_bot + 16), (60, 60, 60), anchor="center")
    text("time (s)", ((x0 + x1) // 2, y_bot + 38), anchor="center")
    # legend of the states and markers, bottom row
    lx, ly = x0, H - int(0.03 * H)
    for name, colour in colours.items():
        cv2.rectangle(img, (lx, ly - 7), (lx + 14, ly + 7), colour, -1)
        text(name, (lx + 18, ly), (40, 40, 40), sc=scale * 0.85)
        lx += 18 + int(cv2.getTextSize(name, font, scale * 0.85, thick)[0][0]) + 16
        if lx > x1 - 250:
            lx, ly = x0, ly - 20
    cv2.drawMarker(img, (x1 - 230, H - int(0.03 * H)), (0, 150, 60), cv2.MARKER_TRIANGLE_UP, 12, 2)
    text("contact (eq. 11)", (x1 - 220, H - int(0.03 * H)), sc=scale * 0.85)
    cv2.drawMarker(img, (x1 - 110, H - int(0.03 * H)), (210, 30, 30), cv2.MARKER_TRIANGLE_DOWN, 10, 2)
    text("loss (eq. 12)", (x1 - 100, H - int(0.03 * H)), sc=scale * 0.85)
    return img


# ----------------------------------------------------------------------- matplotlib renderer


def _draw_matplotlib(data: PlotData, out: Path, size: tuple[int, int]) -> None:  # pragma: no cover - optional
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    rgb = lambda c: tuple(v / 255 for v in c)  # noqa: E731
    colours = _state_colours(data)
    fig, axes = plt.subplots(
        4, 1, sharex=True, figsize=(size[0] / 100, size[1] / 100), gridspec_kw={"height_ratios": [3, 3, 3, 0.6]}
    )
    ax_p, ax_x, ax_f, ax_s = axes
    for ax in (ax_p, ax_x, ax_f):
        for a, b, name in data.states:
            ax.axvspan(a, b, color=rgb(colours[name]), alpha=0.45, lw=0)
        ax.grid(True, color="0.9")
    ax_p.plot(data.t, data.p1, color=rgb(P1_RGB), lw=1, label="$P_1$")
    ax_p.plot(data.t, data.p2, color=rgb(P2_RGB), lw=1, label="$P_2$")
    ax_p.set_ylabel("pressure (kPa)")
    ax_p.legend(loc="upper left")
    ax_x.plot(data.t, data.x_mm, color=rgb(X_RGB), lw=1)
    ax_x.set_ylabel("$x_f$ (mm)")
    ax_f.plot(data.t, data.f, color=rgb(F_RGB), lw=1, label="$F_g$")
    if data.sigma_n is not None:
        ax_f.axhline(data.sigma_n, color=rgb(SIGMA_RGB), ls="--", lw=1, label=f"σ = {data.sigma_n:g} N")
    for tt, ev in data.events:
        colour, label = EVENT_STYLE[ev]
        ax_f.axvline(tt, color=rgb(colour), ls=":", lw=1)
        ax_f.annotate(
            label,
            (tt, 1.0),
            xycoords=("data", "axes fraction"),
            color=rgb(colour),
            fontsize=8,
            rotation=90,
            va="top",
            ha="right",
        )
    if len(data.contact_t):
        ax_f.plot(
            data.contact_t,
            np.full(len(data.contact_t), np.nanmin(data.f)),
            "^",
            color=rgb((0, 150, 60)),
            label="contact (eq. 11)",
        )
    if len(data.loss_t):
        ax_f.plot(
            data.loss_t,
            np.full(len(data.loss_t), np.nanmax(data.f)),
            "v",
            color=rgb((210, 30, 30)),
            label="contact loss (eq. 12)",
        )
    ax_f.set_ylabel("$F_g$ (N)")
    ax_f.legend(loc="upper left", fontsize=8)
    for a, b, name in data.states:
        ax_s.axvspan(a, b, color=rgb(colours[name]), lw=0)
    ax_s.set_yticks([])
    ax_s.set_xlabel("time (s)")
    ax_s.legend(
        handles=[Patch(color=rgb(c), label=n) for n, c in colours.items()],
        loc="upper center",
        bbox_to_anchor=(0.5, -1.2),
        ncol=min(6, max(1, len(colours))),
        fontsize=8,
        frameon=False,
    )
    if data.title:
        fig.suptitle(data.title)
    ax_s.set_xlim(float(data.t[0]), float(data.t[-1]))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
