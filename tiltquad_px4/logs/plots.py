"""Report figures (matplotlib, Agg, no pyplot) as base64 PNG strings.

Figures are kept light so a report costs about as much as parsing the log: long series are
reduced to a min/max envelope of at most ``MAX_POINTS`` points per line, few ticks, low dpi.
"""

from __future__ import annotations

import base64
import io
import math
from typing import Any

import numpy as np

MAX_POINTS = 1500
DPI = 72
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return base64.b64encode(buf.getvalue()).decode("ascii")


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
    with np.errstate(all="ignore"):
        lo = np.nanargmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
        hi = np.nanargmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    rows = np.arange(yb.shape[0])
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return tt, yy


def _style(ax, ylabel: str, xlabel: str | None = None, xticks: bool = True,
           nx: int = 6, ny: int = 3) -> None:
    """Labels, few ticks (tick objects dominate matplotlib's drawing time), light grid.

    Axes without ``xticks`` get no x tick objects at all (panels above a shared time axis).
    """
    from matplotlib.ticker import MaxNLocator, NullLocator

    ax.set_ylabel(ylabel, fontsize=8)
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=8)
    ax.xaxis.set_major_locator(MaxNLocator(nx) if xticks else NullLocator())
    ax.yaxis.set_major_locator(MaxNLocator(ny))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_minor_locator(NullLocator())
    ax.tick_params(labelsize=7, length=2)
    ax.grid(True, lw=0.3, alpha=0.5)


def _stack(fig, n: int, ratios: list[float] | None = None) -> list:
    """``n`` panels above each other sharing a time range, without shared tick machinery."""
    axs = fig.subplots(n, 1, gridspec_kw={"height_ratios": ratios} if ratios else None)
    return list(np.atleast_1d(axs))


def _align_x(axs, lo: float, hi: float) -> None:
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        for ax in axs:
            ax.set_xlim(lo, hi)


def _shade(ax, intervals, color="#2ca02c", alpha=0.08) -> None:
    for a, b in intervals:
        ax.axvspan(a, b, color=color, alpha=alpha, lw=0)


def tracking_figure(series: dict[str, Any], columns: tuple[str, ...], labels: tuple[str, ...],
                    unit_scale: float, unit: str, window, segments: dict | None = None,
                    angle_wrap: tuple[bool, ...] = (False, False, False)) -> str:
    """Setpoint vs estimate per axis (optionally with a segmentation strip on top)."""
    n = len(columns)
    rows = n + (1 if segments is not None else 0)
    ratios = ([0.45] if segments is not None else []) + [1.0] * n
    fig = _figure(9.0, 1.5 * n + (0.6 if segments is not None else 0) + 0.4)
    axs = _stack(fig, rows, ratios)
    t, est, spt, sp = series["t"], series["est"], series["sp_t"], series["sp"]
    span = (min(t[0], spt[0]) if t.size and spt.size else math.nan,
            max(t[-1], spt[-1]) if t.size and spt.size else math.nan)
    _align_x(axs, *span)
    if segments is not None:
        segment_strip(axs.pop(0), segments)
    for k, (ax, lab) in enumerate(zip(axs, labels, strict=True)):
        ye = est[:, k] * unit_scale
        ys = sp[:, k] * unit_scale
        if angle_wrap[k]:
            ye = np.degrees(np.unwrap(est[:, k])) if unit_scale != 1 else np.unwrap(est[:, k])
            ok = np.isfinite(sp[:, k])
            ys = np.full(sp.shape[0], np.nan)
            if ok.any():
                ys[ok] = np.unwrap(sp[ok, k]) * unit_scale
        te, ye = envelope(t, ye)
        ax.plot(te, ye, lw=0.8, color=_COLORS[0], label="estimate")
        ax.step(spt, ys, where="post", lw=0.8, color=_COLORS[1], label="setpoint")
        _shade(ax, window)
        last = k == n - 1
        _style(ax, f"{lab} [{unit}]", "time [s]" if last else None, xticks=last)
    axs[0].legend(fontsize=7, loc="upper right", ncol=2, frameon=False)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.97, bottom=0.16 if rows < 3 else 0.09,
                        hspace=0.12)
    return _png(fig)


def segment_strip(ax, segments: dict) -> None:
    """Armed / in-air bars and flight-mode labels on one thin axes."""
    for a, b in segments.get("armed", []):
        ax.broken_barh([(a, b - a)], (0.55, 0.4), color="#d62728", alpha=0.6)
    for a, b in segments.get("in_air", []):
        ax.broken_barh([(a, b - a)], (0.05, 0.4), color="#1f77b4", alpha=0.6)
    lo, hi = ax.get_xlim()
    for md in segments.get("modes", []):
        x = max(md["start_s"], lo)
        ax.axvline(x, color="k", lw=0.5)
        ax.text(x, 1.25, " " + md["mode"], fontsize=6, va="center", clip_on=True)
    from matplotlib.ticker import NullLocator

    ax.set_ylim(0, 1.5)
    ax.xaxis.set_major_locator(NullLocator())
    ax.set_yticks([0.25, 0.75, 1.25])
    ax.set_yticklabels(["in air", "armed", "mode"], fontsize=6)
    ax.tick_params(labelsize=6, length=0)


def outputs_figure(series: dict[str, Any], window, groups: list[tuple[str, list[int]]]) -> str:
    """PWM of every output channel, one panel per group (e.g. motors, servos)."""
    t, v, names = series["t"], series["v"], series["names"]
    fig = _figure(9.0, 1.7 * len(groups) + 0.4)
    axs = _stack(fig, len(groups))
    if t.size:
        _align_x(axs, float(t[0]), float(t[-1]))
    for g, (ax, (title, idx)) in enumerate(zip(axs, groups, strict=True)):
        for j, i in enumerate(idx):
            tt, yy = envelope(t, v[:, i])
            ax.plot(tt, yy, lw=0.7, color=_COLORS[j % len(_COLORS)], label=names[i])
        _shade(ax, window)
        last = g == len(groups) - 1
        _style(ax, f"{title} [us]", "time [s]" if last else None, xticks=last)
        ax.legend(fontsize=6, loc="upper right", ncol=min(8, len(idx)), frameon=False)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.97, bottom=0.22 if len(groups) < 2
                        else 0.12, hspace=0.12)
    return _png(fig)


def spectrum_figure(psds: list[tuple[str, dict[str, Any]]]) -> str:
    """Welch PSD per sensor, x/y/z, log scale."""
    fig = _figure(9.0, 2.3)
    axs = list(np.atleast_1d(fig.subplots(1, len(psds))))
    for ax, (name, d) in zip(axs, psds, strict=True):
        f, p = d["f"], d["p"]
        for k, lab in enumerate(("x", "y", "z")):
            ax.semilogy(f[1:], np.maximum(p[1:, k], 1e-20), lw=0.7, color=_COLORS[k], label=lab)
        _style(ax, f"{name} PSD [({d['unit']})²/Hz]", "frequency [Hz]", nx=5)
        from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

        ax.yaxis.set_major_locator(LogLocator(numticks=4))
        ax.yaxis.set_minor_locator(NullLocator())
        # plain "1e-03" labels: the default formatter goes through mathtext (slow)
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:.0e}"))
        ax.legend(fontsize=7, frameon=False, ncol=3)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.95, bottom=0.2, wspace=0.25)
    return _png(fig)


def steps_figure(t: np.ndarray, y: np.ndarray, steps: list[dict[str, Any]],
                 columns: tuple[str, ...], max_steps: int = 6) -> str:
    """Close-up of each detected step (response and reference), in degrees."""
    shown = steps[:max_steps]
    ncol = min(3, len(shown))
    nrow = int(math.ceil(len(shown) / ncol))
    fig = _figure(9.0, 1.8 * nrow + 0.3)
    axs = list(np.atleast_1d(fig.subplots(nrow, ncol)).ravel())
    for ax, st in zip(axs, shown, strict=False):
        k = columns.index(st["signal"])
        t0 = st["t_step_s"]
        t1 = min(st["window_end_s"], t0 + 10.0)
        w = (t >= t0 - 0.5) & (t <= t1)
        yy = np.degrees(np.unwrap(y[w, k])) if st["signal"] == "yaw" else np.degrees(y[w, k])
        if st["signal"] == "yaw" and yy.size:
            yy = yy + 360.0 * np.round((st["initial"] - yy[0]) / 360.0)
        ax.plot(t[w] - t0, yy, lw=0.8, color=_COLORS[0])
        ax.step([-0.5, 0.0, t1 - t0], [st["initial"], st["reference"], st["reference"]],
                where="post", lw=0.8, color=_COLORS[1])
        _style(ax, f"{st['signal']} [deg]", "time from step [s]", nx=4)
    for ax in axs[len(shown):]:
        ax.set_visible(False)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.95, bottom=0.18 if nrow == 1 else 0.1,
                        wspace=0.3, hspace=0.45)
    return _png(fig)
