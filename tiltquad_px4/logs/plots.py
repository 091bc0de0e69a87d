"""PNG figures of a log report for print (``log report --png``), drawn with matplotlib.

The interactive page uses Bokeh (:mod:`tiltquad_px4.logs.report_figures`); these are the
same figures as ordinary matplotlib Axes with matplotlib's own tick locators and labels,
long traces reduced to their min/max envelope (peaks kept).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.logs.analysis import AXES
from tiltquad_px4.logs.flightlog import FlightLog
from tiltquad_px4.logs.results import Analysis
from tiltquad_px4.pages.decimate import envelope

__all__ = ["envelope", "write_pngs"]

DPI = 150
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")


def _stack(n: int, xlabel: str) -> tuple[Any, list[Any]]:
    """A figure of ``n`` panels sharing the time axis."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 1.8 * n + 0.6), dpi=DPI, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel(xlabel)
    return fig, list(axes)


def _shade(ax: Any, window: list[tuple[float, float]]) -> None:
    for a, b in window:
        ax.axvspan(a, b, color="#2ca02c", alpha=0.08, lw=0)


def _tracking(series: dict[str, Any], labels: tuple[str, ...], scale: float, unit: str,
              window: list[tuple[float, float]], wrap: tuple[bool, ...]) -> Any:
    """Estimate against setpoint per axis (cf. :func:`report_figures.tracking_figure`)."""
    fig, axes = _stack(len(labels), "time [s]")
    for k, (ax, lab) in enumerate(zip(axes, labels, strict=True)):
        ye, ys = series["est"][:, k], series["sp"][:, k].copy()
        if wrap[k]:
            ye = np.unwrap(ye)
            ok = np.isfinite(ys)
            ys[ok] = np.unwrap(ys[ok])
        ax.plot(*envelope(series["t"], ye * scale), color=_COLORS[0], lw=0.8, label="estimate")
        ax.step(*envelope(series["sp_t"], ys * scale), where="post", color=_COLORS[1], lw=0.8,
                label="setpoint")
        _shade(ax, window)
        ax.set_ylabel(f"{lab} [{unit}]")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    return fig


def _outputs(series: dict[str, Any], window: list[tuple[float, float]],
             groups: list[tuple[str, list[int]]]) -> Any:
    """PWM of every output, one panel per group."""
    fig, axes = _stack(len(groups), "time [s]")
    for ax, (title, idx) in zip(axes, groups, strict=True):
        for j, i in enumerate(idx):
            ax.plot(*envelope(series["t"], series["v"][:, i]), color=_COLORS[j % 10], lw=0.7,
                    label=series["names"][i])
        _shade(ax, window)
        ax.set_ylabel(f"{title} [us]")
        ax.legend(loc="upper right", fontsize=6, ncol=min(len(idx), 8))
    return fig


def _spectrum(psds: list[tuple[str, dict[str, Any]]]) -> Any:
    """Welch PSD per sensor, log scale."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.0), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, len(psds), squeeze=False)[0]
    for ax, (name, d) in zip(axes, psds, strict=True):
        for j, c in enumerate("xyz"):
            ax.semilogy(d["f"][1:], np.maximum(d["p"][1:, j], 1e-20), color=_COLORS[j],
                        lw=0.7, label=c)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"{name} PSD [({d['unit']})²/Hz]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
    return fig


def _figures(log: FlightLog, an: Analysis) -> dict[str, Any]:
    """File stem -> matplotlib figure, for each analysis the log allows."""
    from tiltquad_px4.logs.report_figures import output_groups

    out: dict[str, Any] = {}
    win = an.window.intervals
    if an.attitude:
        out["attitude"] = _tracking(an.series["attitude"], AXES, 180 / math.pi, "deg", win,
                                    (False, False, True))
    if an.rates:
        out["rates"] = _tracking(an.series["rates"], ("roll rate", "pitch rate", "yaw rate"),
                                 180 / math.pi, "deg/s", win, (False, False, False))
    if an.actuators:
        out["outputs"] = _outputs(an.series["outputs"], win, output_groups(log))
    psds = [(n, an.series[f"psd_{n}"]) for n in ("gyro", "accel") if f"psd_{n}" in an.series]
    if psds:
        out["vibration"] = _spectrum(psds)
    return out


def write_pngs(log: FlightLog, an: Analysis, out_dir: Path) -> list[Path]:
    """Write ``attitude.png``, ``rates.png``, ``outputs.png``, ``vibration.png`` (those the
    log has data for) into ``out_dir``; the paths written."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    paths = []
    for stem, fig in _figures(log, an).items():
        FigureCanvasAgg(fig)
        path = out_dir / f"{stem}.png"
        fig.savefig(path)
        paths.append(path)
    return paths
