"""Figures of a campaign summary: histograms of its key metrics, drawn by the page script.

A histogram is a :class:`~tiltquad_px4.pages.figures.Panel` whose trace holds each bin's
count from its left edge to the next (a step line), so the one figure script of the pages
draws it with zoom and a hover read-out; failing samples are a second trace on the same bins.
"""

from __future__ import annotations

import numpy as np

from tiltquad_px4.pages.figures import Figure, Panel, Trace

__all__ = ["histogram_panel", "metric_histograms"]


def histogram_panel(label: str, values: np.ndarray, failed: np.ndarray, bins: int = 30
                    ) -> Panel | None:
    """The histogram of the finite ``values`` (all samples, and the failing ones); None when
    no value is finite."""
    v = np.asarray(values, dtype=float)
    f = np.asarray(failed, dtype=bool)
    ok = np.isfinite(v)
    if not ok.any():
        return None
    lo, hi = float(v[ok].min()), float(v[ok].max())
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, bins + 1)
    traces = []
    for name, sel in (("all samples", ok), ("failing", ok & f)):
        counts, _ = np.histogram(v[sel], bins=edges)
        traces.append(Trace(name, edges, np.append(counts, counts[-1]).astype(float),
                            step=True))
    return Panel(label, traces)


def metric_histograms(columns: dict[str, np.ndarray], failed: np.ndarray) -> Figure | None:
    """One histogram per metric (``label -> values``) in a grid; None when none has data."""
    panels = [p for p in (histogram_panel(k, v, failed) for k, v in columns.items())
              if p is not None]
    if not panels:
        return None
    return Figure(panels, "grid", "value", height=220, ncols=2)
