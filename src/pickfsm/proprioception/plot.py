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

from pickfsm.proprioception.proprio_log import ProprioLog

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
CONTACT_RGB, LOSS_RGB = (0, 150, 60), (210, 30, 30)  # the contact (eq. 11) and loss (eq. 12) markers
Colours = dict[str, tuple[int, int, int]]  # state name -> RGB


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
    loss_t = _loss_times(log, t, f)
    contact_t = _contact_onsets(log)
    states = _state_segments(log, float(t[0]), lo, hi)
    events = _events(log, lo, hi)
    within = lambda a: a[(a >= lo) & (a <= hi)]  # noqa: E731
    sigma = log.meta.get("sigma_n")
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
        loss_t=within(np.asarray(loss_t, dtype=float)),
        title=title if title is not None else str(meta_title),
    )


def _loss_times(log: ProprioLog, t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Contact losses: eq. 12 at each sample, over the valid force samples in order (as the
    estimator decided it) when the log has δ, else the ticks the run flagged."""
    k = int(log.meta.get("k", 3))
    delta = log.meta.get("delta_n")
    finite = np.flatnonzero(np.isfinite(f))
    if delta is not None and len(finite) > k:
        fv = f[finite]
        hit = finite[k:][(fv[k:] - fv[:-k]) < -float(delta)]
        return t[hit]
    if "contact_lost" in log.contact and len(log.tick_t):
        return log.tick_t[np.asarray(log.contact["contact_lost"], dtype=bool)]
    return np.zeros(0)


def _contact_onsets(log: ProprioLog) -> np.ndarray:
    """The ticks where the run's contact flag rose."""
    if "contact" not in log.contact or not len(log.tick_t):
        return np.zeros(0)
    c = np.asarray(log.contact["contact"], dtype=bool)
    rises = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
    return log.tick_t[rises]


def _state_segments(log: ProprioLog, start: float, lo: float, hi: float) -> list[tuple[float, float, str]]:
    """(start, end, name) of each run of ticks in one state, from `start` on, cut to [lo, hi]."""
    states: list[tuple[float, float, str]] = []
    for i, name in enumerate(log.tick_states()):
        end = float(log.tick_t[i])
        if states and states[-1][2] == name:
            states[-1] = (states[-1][0], end, name)
        else:
            states.append((start, end, name))
        start = end
    return [(max(a, lo), min(b, hi), n) for a, b, n in states if b > lo and a < hi and n]


def _events(log: ProprioLog, lo: float, hi: float) -> list[tuple[float, str]]:
    """The transitions within [lo, hi] worth a line (EVENT_STYLE), as (t, event)."""
    tr = log.transitions
    if "t" not in tr or "event" not in tr:
        return []
    return [
        (float(tt), str(ev))
        for tt, ev in zip(tr["t"], tr["event"], strict=False)
        if lo <= tt <= hi and ev in EVENT_STYLE
    ]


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


@dataclass(frozen=True)
class Curve:
    values: np.ndarray
    rgb: tuple[int, int, int]
    label: str  # plain text (OpenCV's font)
    tex: str  # matplotlib's mathtext


@dataclass(frozen=True)
class Panel:
    """One of the stacked curve panels, as both renderers draw it."""

    label: str  # the quantity and unit, plain text
    tex_label: str
    curves: tuple[Curve, ...]
    sigma_n: float | None = None  # the contact threshold, drawn across the panel
    marks_events: bool = False  # the transitions and the contact and loss markers go here

    @property
    def extra(self) -> tuple[float, ...]:
        """Values the panel's range must include besides its curves."""
        return () if self.sigma_n is None else (self.sigma_n,)


def panels(data: PlotData) -> list[Panel]:
    """The curve panels, top to bottom: pressures, finger position, fingertip force."""
    return [
        Panel(
            "pressure (kPa)",
            "pressure (kPa)",
            (Curve(data.p1, P1_RGB, "P1", "$P_1$"), Curve(data.p2, P2_RGB, "P2", "$P_2$")),
        ),
        Panel("x_f (mm)", "$x_f$ (mm)", (Curve(data.x_mm, X_RGB, "x_f", "$x_f$"),)),
        Panel("F_g (N)", "$F_g$ (N)", (Curve(data.f, F_RGB, "F_g", "$F_g$"),), data.sigma_n, marks_events=True),
    ]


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


def _state_colours(data: PlotData) -> Colours:
    out: Colours = {}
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


@dataclass(frozen=True)
class _Layout:
    """Where the parts of a W x H figure go, in pixels: the three panels, then the state strip."""

    width: int
    height: int
    x0: int  # the plot area's left and right edges
    x1: int
    top: int  # the first panel's top
    panel_h: int
    gap: int
    strip_h: int
    scale: float  # of the text

    @classmethod
    def of(cls, size: tuple[int, int], n_panels: int = 3) -> _Layout:
        W, H = size
        left, right, top = int(0.085 * W), int(0.02 * W), int(0.06 * H)
        strip_h, bottom, gap = int(0.045 * H), int(0.1 * H), int(0.018 * H)
        panel_h = (H - top - bottom - strip_h - gap * n_panels) // n_panels
        return cls(W, H, left, W - right, top, panel_h, gap, strip_h, max(0.4, W / 2800))


class _Canvas:
    """The image being drawn, its layout, and the time axis (seconds to pixel columns)."""

    def __init__(self, data: PlotData, size: tuple[int, int]) -> None:
        import cv2

        self.cv2 = cv2
        self.font = cv2.FONT_HERSHEY_SIMPLEX
        self.layout = _Layout.of(size)
        self.img = np.full((size[1], size[0], 3), 255, dtype=np.uint8)
        self.t0, self.t1 = float(data.t[0]), float(data.t[-1])
        if self.t1 - self.t0 < 1e-9:
            self.t1 = self.t0 + 1e-3

    def tx(self, tt: float) -> int:
        lay = self.layout
        return int(round(lay.x0 + (tt - self.t0) / (self.t1 - self.t0) * (lay.x1 - lay.x0)))

    def text_width(self, s: str, sc: float | None = None) -> int:
        return int(self.cv2.getTextSize(s, self.font, self.layout.scale if sc is None else sc, 1)[0][0])

    def text(
        self,
        s: str,
        org: tuple[int, int],
        colour: tuple[int, int, int] = (0, 0, 0),
        sc: float | None = None,
        anchor: str = "left",
    ) -> None:
        """`s` (in ASCII) at `org`, centred on it vertically; anchored there by its left, right or centre."""
        sc = self.layout.scale if sc is None else sc
        s = s.encode("ascii", "replace").decode()
        (tw, th), _ = self.cv2.getTextSize(s, self.font, sc, 1)
        x, y = org
        if anchor == "right":
            x -= tw
        elif anchor == "center":
            x -= tw // 2
        self.cv2.putText(self.img, s, (x, y + th // 2), self.font, sc, colour, 1, self.cv2.LINE_AA)


@dataclass(frozen=True)
class _Box:
    """A panel's pixel rows and the values they span."""

    y_top: int
    y_bot: int
    lo: float
    hi: float

    def y(self, v: np.ndarray | float) -> Any:
        return self.y_bot - (np.asarray(v) - self.lo) / (self.hi - self.lo) * (self.y_bot - self.y_top)

    def row(self, v: float) -> int:
        return int(round(float(self.y(v))))


def render_opencv(data: PlotData, size: tuple[int, int] = (1400, 1000)) -> np.ndarray:
    """The figure as an HxWx3 uint8 RGB image."""
    canvas = _Canvas(data, size)
    lay = canvas.layout
    colours = _state_colours(data)
    if data.title:
        canvas.text(data.title, (lay.width // 2, lay.top // 2), sc=lay.scale * 1.3, anchor="center")
    y_top = lay.top
    for panel in panels(data):
        _cv_panel(canvas, panel, data, colours, y_top)
        y_top += lay.panel_h + lay.gap
    _cv_state_strip(canvas, data, colours, y_top)
    _cv_legend(canvas, colours)
    return canvas.img


def _cv_panel(canvas: _Canvas, panel: Panel, data: PlotData, colours: Colours, y_top: int) -> None:
    cv2, lay = canvas.cv2, canvas.layout
    y_bot = y_top + lay.panel_h
    for a, b, name in data.states:  # state shading behind the curves
        c = tuple(int(0.55 * v + 0.45 * 255) for v in colours[name])
        cv2.rectangle(canvas.img, (canvas.tx(a), y_top), (canvas.tx(b), y_bot), c, -1)
    box = _Box(y_top, y_bot, *_limits(*[c.values for c in panel.curves], extra=panel.extra))
    _cv_grid(canvas, box)
    if panel.sigma_n is not None:
        yy = box.row(panel.sigma_n)
        for xd in range(lay.x0, lay.x1, 14):  # dashed
            cv2.line(canvas.img, (xd, yy), (min(xd + 8, lay.x1), yy), SIGMA_RGB, 1, cv2.LINE_AA)
        label = f"sigma = {panel.sigma_n:g} N"
        canvas.text(label, (lay.x1 - 4, yy - int(10 * lay.scale * 2)), SIGMA_RGB, anchor="right")
    for curve in panel.curves:
        xs, ys = _envelope(data.t, curve.values, lay.x0, lay.x1, canvas.t0, canvas.t1)
        if len(xs) >= 2:
            pts = np.column_stack([xs, box.y(ys)]).round().astype(np.int32)
            cv2.polylines(canvas.img, [pts], False, curve.rgb, 1 if len(xs) > 2 * (lay.x1 - lay.x0) else 2, cv2.LINE_AA)
    if panel.marks_events:
        _cv_events(canvas, data, box)
    cv2.rectangle(canvas.img, (lay.x0, y_top), (lay.x1, y_bot), (0, 0, 0), 1)
    _cv_panel_legend(canvas, panel, y_top)


def _cv_grid(canvas: _Canvas, box: _Box) -> None:
    """Value ticks (labelled, on the left) and time ticks across the panel."""
    cv2, lay = canvas.cv2, canvas.layout
    for v in nice_ticks(box.lo, box.hi):
        yy = box.row(v)
        cv2.line(canvas.img, (lay.x0, yy), (lay.x1, yy), (225, 225, 225), 1)
        canvas.text(_fmt(float(v)), (lay.x0 - 6, yy), (60, 60, 60), anchor="right")
    for tt in nice_ticks(canvas.t0, canvas.t1, 8):
        cv2.line(canvas.img, (canvas.tx(tt), box.y_top), (canvas.tx(tt), box.y_bot), (235, 235, 235), 1)


def _cv_events(canvas: _Canvas, data: PlotData, box: _Box) -> None:
    """A dashed line and a label per transition (close labels stacked), the contact and loss markers."""
    cv2, sc = canvas.cv2, canvas.layout.scale
    label_ends: list[int] = []  # right end of the labels on each line, to stack close ones
    for tt, ev in data.events:
        colour, label = EVENT_STYLE[ev]
        xx = canvas.tx(tt)
        for yd in range(box.y_top, box.y_bot, 10):  # dashed
            cv2.line(canvas.img, (xx, yd), (xx, min(yd + 5, box.y_bot)), colour, 1)
        width = canvas.text_width(label, sc * 0.85)
        row = next((i for i, end in enumerate(label_ends) if end < xx), len(label_ends))
        if row == len(label_ends):
            label_ends.append(0)
        label_ends[row] = xx + 3 + width + 4
        canvas.text(label, (xx + 3, box.y_top + 10 + row * int(18 * sc * 2)), colour, sc=sc * 0.85)
    for tt in data.contact_t:
        cv2.drawMarker(canvas.img, (canvas.tx(tt), box.y_bot - 8), CONTACT_RGB, cv2.MARKER_TRIANGLE_UP, 12, 2)
    for tt in data.loss_t:
        cv2.drawMarker(canvas.img, (canvas.tx(tt), box.y_top + 24), LOSS_RGB, cv2.MARKER_TRIANGLE_DOWN, 10, 2)


def _cv_panel_legend(canvas: _Canvas, panel: Panel, y_top: int) -> None:
    """The panel's name, and with several curves a key to their colours, top left inside it."""
    x = canvas.layout.x0 + 8
    y = y_top + 12
    canvas.text(panel.label, (x, y), (0, 0, 0))
    x += canvas.text_width(panel.label) + 16
    if len(panel.curves) > 1:
        for curve in panel.curves:
            canvas.cv2.line(canvas.img, (x, y), (x + 18, y), curve.rgb, 2)
            canvas.text(curve.label, (x + 22, y), curve.rgb)
            x += 22 + canvas.text_width(curve.label) + 14


def _cv_state_strip(canvas: _Canvas, data: PlotData, colours: Colours, y_top: int) -> None:
    """The strip naming the active state, and the time axis under it."""
    cv2, lay = canvas.cv2, canvas.layout
    y_bot = y_top + lay.strip_h
    for a, b, name in data.states:
        xa, xb = canvas.tx(a), canvas.tx(b)
        cv2.rectangle(canvas.img, (xa, y_top), (xb, y_bot), colours[name], -1)
        if xb - xa > canvas.text_width(name, lay.scale * 0.8) + 6:
            canvas.text(name, ((xa + xb) // 2, (y_top + y_bot) // 2), (40, 40, 40), sc=lay.scale * 0.8, anchor="center")
    cv2.rectangle(canvas.img, (lay.x0, y_top), (lay.x1, y_bot), (0, 0, 0), 1)
    canvas.text("state", (lay.x0 - 6, (y_top + y_bot) // 2), (60, 60, 60), anchor="right")
    for tt in nice_ticks(canvas.t0, canvas.t1, 8):
        cv2.line(canvas.img, (canvas.tx(tt), y_bot), (canvas.tx(tt), y_bot + 5), (0, 0, 0), 1)
        canvas.text(_fmt(round(float(tt), 6)), (canvas.tx(tt), y_bot + 16), (60, 60, 60), anchor="center")
    canvas.text("time (s)", ((lay.x0 + lay.x1) // 2, y_bot + 38), anchor="center")


def _cv_legend(canvas: _Canvas, colours: Colours) -> None:
    """The bottom row: a swatch per state, then the contact and loss markers."""
    cv2, lay = canvas.cv2, canvas.layout
    sc = lay.scale * 0.85
    base = lay.height - int(0.03 * lay.height)
    lx, ly = lay.x0, base
    for name, colour in colours.items():
        cv2.rectangle(canvas.img, (lx, ly - 7), (lx + 14, ly + 7), colour, -1)
        canvas.text(name, (lx + 18, ly), (40, 40, 40), sc=sc)
        lx += 18 + canvas.text_width(name, sc) + 16
        if lx > lay.x1 - 250:
            lx, ly = lay.x0, ly - 20
    cv2.drawMarker(canvas.img, (lay.x1 - 230, base), CONTACT_RGB, cv2.MARKER_TRIANGLE_UP, 12, 2)
    canvas.text("contact (eq. 11)", (lay.x1 - 220, base), sc=sc)
    cv2.drawMarker(canvas.img, (lay.x1 - 110, base), LOSS_RGB, cv2.MARKER_TRIANGLE_DOWN, 10, 2)
    canvas.text("loss (eq. 12)", (lay.x1 - 100, base), sc=sc)


# ----------------------------------------------------------------------- matplotlib renderer


def _draw_matplotlib(data: PlotData, out: Path, size: tuple[int, int]) -> None:  # pragma: no cover - optional
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    colours = _state_colours(data)
    fig, axes = plt.subplots(
        4, 1, sharex=True, figsize=(size[0] / 100, size[1] / 100), gridspec_kw={"height_ratios": [3, 3, 3, 0.6]}
    )
    for ax, panel in zip(axes[:3], panels(data), strict=True):
        _mpl_panel(ax, panel, data, colours)
    _mpl_state_strip(axes[3], data, colours)
    if data.title:
        fig.suptitle(data.title)
    axes[3].set_xlim(float(data.t[0]), float(data.t[-1]))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:  # pragma: no cover - optional
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def _mpl_panel(ax: Any, panel: Panel, data: PlotData, colours: Colours) -> None:  # pragma: no cover - optional
    for a, b, name in data.states:
        ax.axvspan(a, b, color=_rgb(colours[name]), alpha=0.45, lw=0)
    ax.grid(True, color="0.9")
    for curve in panel.curves:
        ax.plot(data.t, curve.values, color=_rgb(curve.rgb), lw=1, label=curve.tex)
    if panel.sigma_n is not None:
        ax.axhline(panel.sigma_n, color=_rgb(SIGMA_RGB), ls="--", lw=1, label=f"σ = {panel.sigma_n:g} N")
    if panel.marks_events:
        _mpl_events(ax, data)
    ax.set_ylabel(panel.tex_label)
    if panel.marks_events:
        ax.legend(loc="upper left", fontsize=8)
    elif len(panel.curves) > 1:
        ax.legend(loc="upper left")


def _mpl_events(ax: Any, data: PlotData) -> None:  # pragma: no cover - optional
    """A dotted line and a label per transition; the contact and loss markers at the bottom and top."""
    for tt, ev in data.events:
        colour, label = EVENT_STYLE[ev]
        ax.axvline(tt, color=_rgb(colour), ls=":", lw=1)
        ax.annotate(
            label,
            (tt, 1.0),
            xycoords=("data", "axes fraction"),
            color=_rgb(colour),
            fontsize=8,
            rotation=90,
            va="top",
            ha="right",
        )
    if len(data.contact_t):
        at = np.full(len(data.contact_t), np.nanmin(data.f))
        ax.plot(data.contact_t, at, "^", color=_rgb(CONTACT_RGB), label="contact (eq. 11)")
    if len(data.loss_t):
        at = np.full(len(data.loss_t), np.nanmax(data.f))
        ax.plot(data.loss_t, at, "v", color=_rgb(LOSS_RGB), label="contact loss (eq. 12)")


def _mpl_state_strip(ax: Any, data: PlotData, colours: Colours) -> None:  # pragma: no cover - optional
    from matplotlib.patches import Patch

    for a, b, name in data.states:
        ax.axvspan(a, b, color=_rgb(colours[name]), lw=0)
    ax.set_yticks([])
    ax.set_xlabel("time (s)")
    ax.legend(
        handles=[Patch(color=_rgb(c), label=n) for n, c in colours.items()],
        loc="upper center",
        bbox_to_anchor=(0.5, -1.2),
        ncol=min(6, max(1, len(colours))),
        fontsize=8,
        frameon=False,
    )
