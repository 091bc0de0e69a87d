"""Report figures as base64 PNG strings, drawn with matplotlib's Agg renderer.

A report should cost about as much as parsing the log, and matplotlib spends most of its time
on Axes and Tick objects (about 15 ms per Axes and 2 ms per tick). So every figure here is
ONE full-figure Axes (axis off) on which the panels are laid out in pixel coordinates: frames,
grid lines and shaded spans are single collections, tick labels are plain texts, and long
series are reduced to a min/max envelope of at most ``MAX_POINTS`` points.
"""

from __future__ import annotations

import base64
import functools
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAX_POINTS = 1500
DPI = 72
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")
LEFT, RIGHT, TOP, BOTTOM, GAP = 62.0, 8.0, 8.0, 34.0, 10.0


def envelope(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a series to a min/max envelope of about ``n`` points (peaks kept)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size <= n:
        return t, y
    k = int(math.ceil(t.size / (n // 2)))
    m = (t.size // k) * k
    yb = y[:m].reshape(-1, k)
    tb = t[:m].reshape(-1, k)
    lo = np.argmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    rows = np.arange(yb.shape[0])
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return tt, yy


def _label(v: float, log: bool) -> str:
    if log:
        return f"{v:.0e}"
    return f"{float(np.round(v, 9)):g}"


def _nice_ticks(lo: float, hi: float, n: int) -> list[float]:
    from matplotlib.ticker import MaxNLocator

    if n < 1 or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return []
    return [float(v) for v in MaxNLocator(n).tick_values(lo, hi) if lo <= v <= hi]


@dataclass
class Panel:
    """One plot area of a :class:`Canvas`, with data limits and its own transforms."""

    canvas: Canvas
    rect: tuple[float, float, float, float]        # x0, y0, x1, y1 in px (y up)
    xlim: tuple[float, float]
    ylim: tuple[float, float] = (0.0, 1.0)
    logy: bool = False
    pending: list[tuple[np.ndarray, np.ndarray, dict]] = field(default_factory=list)

    def tx(self, x: np.ndarray) -> np.ndarray:
        x0, _, x1, _ = self.rect
        lo, hi = self.xlim
        return x0 + (np.asarray(x, dtype=float) - lo) / (hi - lo) * (x1 - x0)

    def ty(self, y: np.ndarray) -> np.ndarray:
        _, y0, _, y1 = self.rect
        lo, hi = self.ylim
        y = np.asarray(y, dtype=float)
        if self.logy:
            y, lo, hi = np.log10(np.maximum(y, 1e-300)), math.log10(lo), math.log10(hi)
        return y0 + (np.clip(y, lo, hi) - lo) / (hi - lo) * (y1 - y0)

    def line(self, x: np.ndarray, y: np.ndarray, color: str, lw: float = 0.8,
             step: bool = False) -> None:
        """Queue a line (drawn at :meth:`finish`, once the y limits are known)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if step and x.size:
            x = np.append(np.repeat(x, 2)[1:], self.xlim[1])
            y = np.repeat(y, 2)
        keep = (x >= self.xlim[0]) & (x <= self.xlim[1])
        if keep.sum() < x.size:
            # keep one sample beyond each end so lines reach the frame
            idx = np.nonzero(keep)[0]
            if idx.size:
                a, b = max(idx[0] - 1, 0), min(idx[-1] + 1, x.size - 1)
                x, y = x[a:b + 1], y[a:b + 1]
            else:
                return
            x = np.clip(x, *self.xlim)
        self.pending.append((x, y, {"color": color, "lw": lw}))

    def finish(self, ylim: tuple[float, float] | None = None, ny: int = 4) -> None:
        """Fix the y limits (from the data unless given) and draw lines, grid and labels."""
        if ylim is None:
            vals = [y[np.isfinite(y)] for _, y, _ in self.pending]
            vals = [v for v in vals if v.size]
            if vals:
                allv = np.concatenate(vals)
                if self.logy:
                    allv = allv[allv > 0]
                lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
            else:
                lo, hi = 0.0, 1.0
            if self.logy:
                lo, hi = 10 ** math.floor(math.log10(max(lo, 1e-300))), \
                    10 ** math.ceil(math.log10(max(hi, 1e-300)))
                if hi <= lo:
                    hi = lo * 10
            else:
                if hi - lo < 1e-12 * max(1.0, abs(hi)):
                    lo, hi = lo - 1.0, hi + 1.0
                pad = 0.06 * (hi - lo)
                lo, hi = lo - pad, hi + pad
            ylim = (lo, hi)
        self.ylim = ylim
        c = self.canvas
        for x, y, kw in self.pending:
            c.ax.plot(self.tx(x), self.ty(y), solid_joinstyle="round", **kw)
        self.pending.clear()
        x0, y0, x1, y1 = self.rect
        c.frame += [[(x0, y0), (x1, y0)], [(x1, y0), (x1, y1)], [(x1, y1), (x0, y1)],
                    [(x0, y1), (x0, y0)]]
        if self.logy:
            k0, k1 = math.ceil(math.log10(ylim[0])), math.floor(math.log10(ylim[1]))
            ys = [10.0 ** k for k in range(k0, k1 + 1)]
            ys = ys[::max(1, int(math.ceil(len(ys) / ny)))]
        else:
            ys = _nice_ticks(ylim[0], ylim[1], ny)
        for v in ys:
            py = float(self.ty(v))
            c.grid.append([(x0, py), (x1, py)])
            c.text_abs(x0 - 3, py, _label(v, self.logy), ha="right", va="center")

    def xgrid(self, xs: list[float], labels: bool) -> None:
        x0, y0, x1, y1 = self.rect
        for v in xs:
            px = float(self.tx(v))
            self.canvas.grid.append([(px, y0), (px, y1)])
            if labels:
                self.canvas.text_abs(px, y0 - 3, _label(v, False), ha="center", va="top")

    def span(self, a: float, b: float, color: str, alpha: float, y: tuple[float, float]
             | None = None) -> None:
        """A shaded interval over the panel height (or the fraction ``y`` of it)."""
        x0, y0, x1, y1 = self.rect
        a, b = max(a, self.xlim[0]), min(b, self.xlim[1])
        if b <= a:
            return
        pa, pb = float(self.tx(a)), float(self.tx(b))
        lo, hi = (y0, y1) if y is None else (y0 + y[0] * (y1 - y0), y0 + y[1] * (y1 - y0))
        self.canvas.spans.append(([(pa, lo), (pb, lo), (pb, hi), (pa, hi)], color, alpha))

    def ylabel(self, text: str) -> None:
        x0, y0, _, y1 = self.rect
        self.canvas.text_abs(x0 - 46, 0.5 * (y0 + y1), text, ha="center", va="center",
                             rotation=90, size=8)

    def legend(self, entries: list[tuple[str, str]]) -> None:
        """Entries ``(label, color)`` right-aligned along the panel's top edge."""
        _, _, x1, y1 = self.rect
        x = x1 - 6
        for label, color in reversed(entries):
            w = 5.2 * len(label) + 4
            self.canvas.text_abs(x, y1 - 7, label, ha="right", va="center")
            self.canvas.ax.plot([x - w - 14, x - w - 2], [y1 - 7, y1 - 7], color=color, lw=1.2)
            x -= w + 22


class Canvas:
    """One figure, one full-size Axes in pixel coordinates, holding several figure *blocks*
    stacked vertically; each block becomes its own PNG (one draw for all of them)."""

    def __init__(self, width_in: float, heights_px: list[int]) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.heights = [int(round(h)) for h in heights_px]
        total = sum(self.heights)
        self.fig = Figure(figsize=(width_in, total / DPI), dpi=DPI)
        FigureCanvasAgg(self.fig)
        self.W, self.total = int(round(width_in * DPI)), total
        self.ax = self.fig.add_axes((0, 0, 1, 1))
        self.ax.set_axis_off()
        self.ax.set_xlim(0, self.W)
        self.ax.set_ylim(0, total)
        self.frame: list = []
        self.grid: list = []
        self.spans: list = []
        self.texts: list = []
        self.begin(0)

    def begin(self, i: int) -> None:
        """Draw into block ``i`` from now on (coordinates 0..H within the block)."""
        self.y0 = float(self.total - sum(self.heights[: i + 1]))
        self.H = float(self.heights[i])

    def text(self, x: float, y: float, s: str, size: float = 7, **kw: Any) -> None:
        """Text at block coordinates."""
        self.text_abs(x, y + self.y0, s, size, **kw)

    def text_abs(self, x: float, y: float, s: str, size: float = 7, ha: str = "left",
                 va: str = "baseline", rotation: float = 0, color: str = "#222222") -> None:
        """Text at canvas coordinates (composited after the Agg draw, see :func:`_glyphs`)."""
        self.texts.append((x, y, s, size, ha, va, rotation, color))

    def rect(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, float,
                                                                         float]:
        """A block rectangle in canvas coordinates."""
        return (x0, y0 + self.y0, x1, y1 + self.y0)

    def stack(self, heights: list[float], xlim: tuple[float, float]) -> list[Panel]:
        """Panels above each other (heights in px, top first) sharing ``xlim``."""
        panels = []
        y = self.H - TOP
        for h in heights:
            panels.append(Panel(self, self.rect(LEFT, y - h, self.W - RIGHT, y), xlim))
            y -= h + GAP
        return panels

    def pngs(self) -> list[str]:
        """Draw once; one base64 PNG per block."""
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.colors import to_rgba
        from PIL import Image

        if self.spans:
            self.ax.add_collection(PolyCollection(
                [s[0] for s in self.spans], facecolors=[to_rgba(c, a) for _, c, a in self.spans],
                linewidths=0, zorder=0))
        if self.grid:
            self.ax.add_collection(LineCollection(self.grid, colors="#c8c8c8", linewidths=0.3,
                                                  zorder=0.5))
        if self.frame:
            self.ax.add_collection(LineCollection(self.frame, colors="#444444", linewidths=0.6,
                                                  zorder=3))
        self.fig.canvas.draw()
        rgba = np.array(self.fig.canvas.buffer_rgba())
        for item in self.texts:
            _blit_text(rgba, self.total, *item)
        out, row = [], 0
        for h in self.heights:
            buf = io.BytesIO()
            Image.fromarray(np.ascontiguousarray(rgba[row:row + h, :, :3])).save(
                buf, format="png", compress_level=1)
            out.append(base64.b64encode(buf.getvalue()).decode("ascii"))
            row += h
        return out


def _font():
    """matplotlib's default sans-serif face, from matplotlib's own font cache (which is
    cleared in a forked child: an FT2Font shares its file offset with the parent's)."""
    from matplotlib import font_manager

    return font_manager.get_font(font_manager.findfont(font_manager.FontProperties()))


@functools.lru_cache(maxsize=4096)
def _glyphs(s: str, size: float) -> np.ndarray:
    # the cache holds plain arrays, safe to inherit across fork
    """Anti-aliased coverage bitmap (uint8, rows top-down) of a string, via matplotlib's
    FreeType wrapper. Labels are rasterised once and composited with numpy: matplotlib's Text
    artists would cost about 1 ms each."""
    font = _font()
    font.set_size(size, DPI)
    font.set_text(s, 0.0)
    font.draw_glyphs_to_bitmap(antialiased=True)
    return np.asarray(font.get_image()).copy()


def _blit_text(rgba: np.ndarray, total_h: int, x: float, y: float, s: str, size: float,
               ha: str, va: str, rotation: float, color: str) -> None:
    """Alpha-composite a label into the RGBA image (``y`` up from the bottom, in px)."""
    from matplotlib.colors import to_rgb

    if not s:
        return
    bmp = _glyphs(s, float(size))
    if rotation:
        bmp = np.rot90(bmp, k=int(round(rotation / 90)) % 4)
    h, w = bmp.shape
    col = {"left": x, "center": x - w / 2, "right": x - w}.get(ha, x)
    top = total_h - y                                   # image row of y
    row = {"top": top, "center": top - h / 2, "bottom": top - h,
           "baseline": top - h}.get(va, top - h)
    r0, c0 = int(round(row)), int(round(col))
    r1, c1 = r0 + h, c0 + w
    H, W = rgba.shape[:2]
    br0, bc0 = max(0, -r0), max(0, -c0)
    r0, c0, r1, c1 = max(r0, 0), max(c0, 0), min(r1, H), min(c1, W)
    if r1 <= r0 or c1 <= c0:
        return
    a = bmp[br0:br0 + r1 - r0, bc0:bc0 + c1 - c0, None].astype(np.float32) / 255.0
    rgb = np.asarray(to_rgb(color), dtype=np.float32) * 255.0
    region = rgba[r0:r1, c0:c1, :3].astype(np.float32)
    rgba[r0:r1, c0:c1, :3] = (region * (1.0 - a) + rgb * a).astype(np.uint8)


def _x_range(*ts: np.ndarray) -> tuple[float, float]:
    lo = min((float(t[0]) for t in ts if len(t)), default=0.0)
    hi = max((float(t[-1]) for t in ts if len(t)), default=1.0)
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def _shade(panel: Panel, window) -> None:
    for a, b in window:
        panel.span(a, b, "#2ca02c", 0.08)


def _stack_height(heights: list[float]) -> float:
    return TOP + sum(heights) + GAP * (len(heights) - 1) + BOTTOM


def _tracking_heights(columns: tuple[str, ...], segments: dict | None) -> list[float]:
    return ([34.0] if segments is not None else []) + [96.0] * len(columns)


def tracking_height(series, columns, labels, unit_scale, unit, window, segments=None,
                    angle_wrap=(False, False, False)) -> float:
    """Height in px of :func:`tracking_draw`."""
    return _stack_height(_tracking_heights(columns, segments))


def tracking_draw(cv: Canvas, series: dict[str, Any], columns: tuple[str, ...],
                  labels: tuple[str, ...], unit_scale: float, unit: str, window,
                  segments: dict | None = None,
                  angle_wrap: tuple[bool, ...] = (False, False, False)) -> None:
    """Setpoint vs estimate per axis (optionally with a segmentation strip on top)."""
    n = len(columns)
    strip = segments is not None
    heights = _tracking_heights(columns, segments)
    t, est, spt, sp = series["t"], series["est"], series["sp_t"], series["sp"]
    xlim = _x_range(t, spt)
    panels = cv.stack(heights, xlim)
    xs = _nice_ticks(*xlim, 7)
    if strip:
        segment_strip(panels.pop(0), segments)
    for k, (p, lab) in enumerate(zip(panels, labels, strict=True)):
        ye = est[:, k]
        ys = sp[:, k]
        if angle_wrap[k]:
            ye = np.unwrap(ye)
            ys = np.full(sp.shape[0], np.nan)
            ok = np.isfinite(sp[:, k])
            if ok.any():
                ys[ok] = np.unwrap(sp[ok, k])
        te, ye = envelope(t, ye * unit_scale)
        p.line(te, ye, _COLORS[0])
        p.line(spt, ys * unit_scale, _COLORS[1], step=True)
        _shade(p, window)
        p.finish()
        p.xgrid(xs, labels=k == n - 1)
        p.ylabel(f"{lab} [{unit}]")
    panels[0].legend([("estimate", _COLORS[0]), ("setpoint", _COLORS[1])])
    cv.text(0.5 * (LEFT + cv.W - RIGHT), 4, "time [s]", size=8, ha="center", va="bottom")


def segment_strip(p: Panel, segments: dict) -> None:
    """Armed / in-air bars and flight-mode names in one thin panel."""
    for a, b in segments.get("armed", []):
        p.span(a, b, "#d62728", 0.6, y=(0.36, 0.64))
    for a, b in segments.get("in_air", []):
        p.span(a, b, "#1f77b4", 0.6, y=(0.04, 0.32))
    x0, y0, x1, y1 = p.rect
    c = p.canvas
    last_px = -1e9
    for md in segments.get("modes", []):
        a = max(md["start_s"], p.xlim[0])
        px = float(p.tx(a))
        c.grid.append([(px, y0), (px, y1)])
        if px - last_px > 40:             # skip names that would overlap
            c.text_abs(px + 2, y1 - 6, md["mode"], size=6, va="center", ha="left")
            last_px = px
    p.finish(ylim=(0.0, 1.0), ny=0)
    for frac, name in ((0.18, "in air"), (0.5, "armed"), (0.82, "mode")):
        c.text_abs(x0 - 3, y0 + frac * (y1 - y0), name, size=6, ha="right", va="center")


def outputs_height(series, window, groups) -> float:
    """Height in px of :func:`outputs_draw`."""
    return _stack_height([110.0] * len(groups))


def outputs_draw(cv: Canvas, series: dict[str, Any], window,
                 groups: list[tuple[str, list[int]]]) -> None:
    """PWM of every output channel, one panel per group (e.g. motors, servos)."""
    t, v, names = series["t"], series["v"], series["names"]
    heights = [110.0] * len(groups)
    xlim = _x_range(t)
    panels = cv.stack(heights, xlim)
    xs = _nice_ticks(*xlim, 7)
    for g, (p, (title, idx)) in enumerate(zip(panels, groups, strict=True)):
        for j, i in enumerate(idx):
            tt, yy = envelope(t, v[:, i])
            p.line(tt, yy, _COLORS[j % len(_COLORS)], lw=0.7)
        _shade(p, window)
        p.finish()
        p.xgrid(xs, labels=g == len(groups) - 1)
        p.ylabel(f"{title} [us]")
        p.legend([(names[i], _COLORS[j % len(_COLORS)]) for j, i in enumerate(idx)])
    cv.text(0.5 * (LEFT + cv.W - RIGHT), 4, "time [s]", size=8, ha="center", va="bottom")


def spectrum_height(psds) -> float:
    """Height in px of :func:`spectrum_draw`."""
    return 2.4 * DPI


def spectrum_draw(cv: Canvas, psds: list[tuple[str, dict[str, Any]]]) -> None:
    """Welch PSD per sensor (x, y, z), log scale, side by side."""
    n = len(psds)
    width = (cv.W - LEFT - RIGHT - (n - 1) * (LEFT + 4)) / n
    for k, (name, d) in enumerate(psds):
        f, pw = d["f"][1:], d["p"][1:]
        x0 = LEFT + k * (width + LEFT + 4)
        p = Panel(cv, cv.rect(x0, BOTTOM, x0 + width, cv.H - TOP),
                  (float(f[0]), float(f[-1])), logy=True)
        for j in range(3):
            p.line(f, np.maximum(pw[:, j], 1e-20), _COLORS[j], lw=0.7)
        p.finish()
        p.xgrid(_nice_ticks(float(f[0]), float(f[-1]), 5), labels=True)
        p.ylabel(f"{name} PSD [({d['unit']})²/Hz]")
        p.legend([("x", _COLORS[0]), ("y", _COLORS[1]), ("z", _COLORS[2])])
        cv.text(x0 + 0.5 * width, 4, "frequency [Hz]", size=8, ha="center", va="bottom")


def steps_height(t, y, steps, columns, max_steps: int = 6) -> float:
    """Height in px of :func:`steps_draw`."""
    nrow = int(math.ceil(len(steps[:max_steps]) / min(3, len(steps[:max_steps]))))
    return TOP + nrow * 100.0 + (nrow - 1) * (GAP + 24) + BOTTOM


def steps_draw(cv: Canvas, t: np.ndarray, y: np.ndarray, steps: list[dict[str, Any]],
               columns: tuple[str, ...], max_steps: int = 6) -> None:
    """Close-up of each detected step (response and reference), in degrees."""
    shown = steps[:max_steps]
    ncol = min(3, len(shown))
    ph = 100.0
    width = (cv.W - LEFT - RIGHT - (ncol - 1) * (LEFT + 4)) / ncol
    for i, st in enumerate(shown):
        r, c = divmod(i, ncol)
        x0 = LEFT + c * (width + LEFT + 4)
        top = cv.H - TOP - r * (ph + GAP + 24)
        t0 = st["t_step_s"]
        t1 = min(st["window_end_s"], t0 + 10.0)
        p = Panel(cv, cv.rect(x0, top - ph, x0 + width, top), (-0.5, t1 - t0))
        k = columns.index(st["signal"])
        w = (t >= t0 - 0.5) & (t <= t1)
        yy = np.degrees(np.unwrap(y[w, k])) if st["signal"] == "yaw" else np.degrees(y[w, k])
        if st["signal"] == "yaw" and yy.size:
            yy = yy + 360.0 * np.round((st["initial"] - yy[0]) / 360.0)
            ref = st["initial"] + ((st["reference"] - st["initial"] + 180.0) % 360.0 - 180.0)
        else:
            ref = st["reference"]
        p.line(t[w] - t0, yy, _COLORS[0])
        p.line(np.array([-0.5, 0.0]), np.array([st["initial"], ref]), _COLORS[1], step=True)
        p.finish()
        p.xgrid(_nice_ticks(-0.5, t1 - t0, 4), labels=True)
        p.ylabel(f"{st['signal']} [deg]")
        cv.text(x0 + 0.5 * width, top - ph - 20, "time from step [s]", size=7, ha="center",
                va="top")


def overlay_height(curves, labels, unit) -> float:
    """Height in px of :func:`overlay_draw`."""
    return _stack_height([96.0] * len(labels))


def overlay_draw(cv: Canvas, curves: list[tuple[str, np.ndarray, np.ndarray]],
                 labels: tuple[str, ...], unit: str) -> None:
    """Several logs' signals on common panels: ``curves`` are ``(name, t, values (n, k))``
    with ``t`` already aligned (e.g. from each log's first armed time)."""
    xlim = _x_range(*[c[1] for c in curves])
    panels = cv.stack([96.0] * len(labels), xlim)
    xs = _nice_ticks(*xlim, 7)
    for k, (p, lab) in enumerate(zip(panels, labels, strict=True)):
        for j, (_, t, v) in enumerate(curves):
            tt, yy = envelope(t, v[:, k])
            p.line(tt, yy, _COLORS[j % len(_COLORS)])
        p.finish()
        p.xgrid(xs, labels=k == len(labels) - 1)
        p.ylabel(f"{lab} [{unit}]")
    panels[0].legend([(name, _COLORS[j % len(_COLORS)]) for j, (name, _, _) in
                      enumerate(curves)])
    cv.text(0.5 * (LEFT + cv.W - RIGHT), 4, "time from the start of the analysis window [s]",
            size=8, ha="center", va="bottom")


#: figure kinds: name -> (height in px, draw into the current block)
FIGURES = {
    "tracking": (tracking_height, tracking_draw),
    "outputs": (outputs_height, outputs_draw),
    "spectrum": (spectrum_height, spectrum_draw),
    "steps": (steps_height, steps_draw),
    "overlay": (overlay_height, overlay_draw),
}


def render(jobs: list[tuple[str, tuple, dict]], width_in: float = 9.0) -> list[str]:
    """Draw figure jobs ``(kind, args, kwargs)`` on one canvas; one base64 PNG per job."""
    if not jobs:
        return []
    heights = [FIGURES[k][0](*a, **kw) for k, a, kw in jobs]
    cv = Canvas(width_in, heights)
    for i, (k, a, kw) in enumerate(jobs):
        cv.begin(i)
        FIGURES[k][1](cv, *a, **kw)
    return cv.pngs()


def tracking_figure(*args: Any, **kw: Any) -> str:
    """:func:`tracking_draw` as a stand-alone PNG."""
    return render([("tracking", args, kw)])[0]


def outputs_figure(*args: Any, **kw: Any) -> str:
    """:func:`outputs_draw` as a stand-alone PNG."""
    return render([("outputs", args, kw)])[0]


def spectrum_figure(*args: Any, **kw: Any) -> str:
    """:func:`spectrum_draw` as a stand-alone PNG."""
    return render([("spectrum", args, kw)])[0]


def steps_figure(*args: Any, **kw: Any) -> str:
    """:func:`steps_draw` as a stand-alone PNG."""
    return render([("steps", args, kw)])[0]
