"""Figure builders for the pages: they take arrays and return figure specifications.

A :class:`Figure` is plain data (panels of traces, shaded spans, axis labels, x range) that
``render_page`` embeds as JSON; the page's script (``templates/figures.js``) turns each into
BokehJS plots in the browser, with zoom and pan, a hover read-out of every line and time
axes shared between all figures of the same ``link`` (as in PX4's Flight Review). Building
the plots in the browser keeps a page as fast to write as its arrays are to encode; long
traces are reduced by :func:`~tiltquad_px4.pages.decimate.envelope`, so their peaks stay.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tiltquad_px4.pages.decimate import envelope

__all__ = ["COLORS", "Figure", "Panel", "Strip", "Trace", "log_panels", "step_grid",
           "time_panels", "time_range"]

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
          "#7f7f7f", "#bcbd22", "#17becf")


def _b64(a: np.ndarray) -> str:
    """Little-endian float32 samples as base64 (NaN kept: BokehJS breaks the line there)."""
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


@dataclass
class Trace:
    """One line of a panel: ``y`` against ``t``; ``step`` holds each value until the next."""

    label: str
    t: np.ndarray
    y: np.ndarray
    step: bool = False
    color: str | None = None

    def to_json(self, index: int) -> dict[str, Any]:
        """The trace decimated to its min/max envelope, samples base64-encoded."""
        t, y = envelope(self.t, self.y)
        return {"label": self.label, "color": self.color or COLORS[index % len(COLORS)],
                "step": self.step, "n": int(t.size), "x": _b64(t), "y": _b64(y)}


@dataclass
class Panel:
    """One plot: its y-axis label, lines and shaded time intervals ``(start, end)``."""

    ylabel: str
    traces: list[Trace]
    spans: list[tuple[float, float]] = field(default_factory=list)

    def x_extent(self) -> tuple[float, float]:
        """First and last sample time over the traces."""
        return time_range(*[tr.t for tr in self.traces])

    def to_json(self) -> dict[str, Any]:
        return {"ylabel": self.ylabel, "spans": [[float(a), float(b)] for a, b in self.spans],
                "x_range": list(self.x_extent()),
                "traces": [tr.to_json(j) for j, tr in enumerate(self.traces)]}


@dataclass
class Strip:
    """Armed and in-air intervals and flight-mode changes ``(name, start)``, drawn as a thin
    plot above time panels."""

    armed: list[tuple[float, float]]
    in_air: list[tuple[float, float]]
    modes: list[tuple[str, float]]

    def to_json(self) -> dict[str, Any]:
        return {"armed": [[float(a), float(b)] for a, b in self.armed],
                "in_air": [[float(a), float(b)] for a, b in self.in_air],
                "modes": [[str(m), float(t)] for m, t in self.modes]}


@dataclass
class Figure:
    """Panels laid out as a ``column`` (one above the other), a ``row`` or a ``grid`` of
    ``ncols``; with ``link``, the panels use the x range ``x_range`` shared by every figure
    of the page with the same link, else each panel spans its own data."""

    panels: list[Panel]
    layout: str = "column"
    xlabel: str = "time [s]"
    x_range: tuple[float, float] | None = None
    link: str | None = None
    ylog: bool = False
    height: int = 190
    ncols: int = 3
    strip: Strip | None = None

    def to_json(self) -> dict[str, Any]:
        """The specification ``templates/figures.js`` draws."""
        return {"layout": self.layout, "xlabel": self.xlabel, "link": self.link,
                "x_range": list(self.x_range) if self.x_range else None, "ylog": self.ylog,
                "height": self.height, "ncols": self.ncols,
                "strip": self.strip.to_json() if self.strip else None,
                "panels": [p.to_json() for p in self.panels]}


def time_range(*ts: np.ndarray) -> tuple[float, float]:
    """First and last finite time over all ``ts`` (an empty or single instant widens to 1 s)."""
    finite = [t[np.isfinite(t)] for t in (np.asarray(x, dtype=float) for x in ts)]
    lo = min((float(t.min()) for t in finite if t.size), default=0.0)
    hi = max((float(t.max()) for t in finite if t.size), default=1.0)
    return (lo, hi) if hi > lo else (lo, lo + 1.0)


def time_panels(panels: list[Panel], x_range: tuple[float, float], xlabel: str = "time [s]",
                link: str = "time", strip: Strip | None = None) -> Figure:
    """Panels stacked in a column on the time range shared by figures of the same ``link``."""
    return Figure(panels, "column", xlabel, x_range, link, strip=strip)


def log_panels(panels: list[Panel], xlabel: str) -> Figure:
    """Panels side by side with a logarithmic y axis (e.g. power spectral densities)."""
    return Figure(panels, "row", xlabel, ylog=True, height=260)


def step_grid(panels: list[Panel], xlabel: str = "time from step [s]", ncols: int = 3) -> Figure:
    """Small close-ups (e.g. of step responses), each on its own x range, ``ncols`` a row."""
    return Figure(panels, "grid", xlabel, height=210, ncols=ncols)
