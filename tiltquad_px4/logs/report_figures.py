"""The interactive figures of a log report (specifications for
:mod:`tiltquad_px4.pages.figures`), built from the analysis' series."""

from __future__ import annotations

from typing import Any

import numpy as np

from tiltquad_px4.logs.flightlog import FlightLog
from tiltquad_px4.pages.figures import (
    Figure,
    Panel,
    Strip,
    Trace,
    log_panels,
    step_grid,
    time_panels,
    time_range,
)

__all__ = ["output_groups", "outputs_figure", "overlay_figure", "spectrum_figure", "steps_figure",
           "tracking_figure"]


def _unwrapped(v: np.ndarray) -> np.ndarray:
    """``np.unwrap`` over the finite samples only (setpoints may hold NaN gaps)."""
    out = np.full(v.shape[0], np.nan)
    ok = np.isfinite(v)
    if ok.any():
        out[ok] = np.unwrap(v[ok])
    return out


def output_groups(log: FlightLog) -> list[tuple[str, list[int]]]:
    """Output channels to plot together: motors and servos, else at most 8 a panel."""
    names = [o.name for o in log.outputs]
    motors = [i for i, n in enumerate(names) if n.startswith("motor")]
    servos = [i for i in range(len(names)) if i not in motors]
    if motors and servos:
        return [("motors", motors), ("servos", servos)]
    if len(names) > 8:
        return [("outputs", list(range(8))), ("outputs", list(range(8, len(names))))]
    return [("outputs", list(range(len(names))))]


def tracking_figure(x_range: tuple[float, float], series: dict[str, Any], columns: tuple[str, ...],
                    labels: tuple[str, ...], unit_scale: float, unit: str,
                    window: list[tuple[float, float]], segments: dict | None = None,
                    angle_wrap: tuple[bool, ...] = (False, False, False)) -> Figure:
    """Setpoint (held between samples) against estimate per axis, the analysis window shaded;
    with ``segments`` (when they hold any), the armed / in-air / flight-mode strip on top."""
    t, est, spt, sp = series["t"], series["est"], series["sp_t"], series["sp"]
    panels = []
    for k, lab in enumerate(labels):
        ye, ys = est[:, k], sp[:, k]
        if angle_wrap[k]:
            ye, ys = _unwrapped(ye), _unwrapped(ys)
        panels.append(Panel(f"{lab} [{unit}]", [
            Trace(f"{columns[k]} estimate", t, ye * unit_scale),
            Trace(f"{columns[k]} setpoint", spt, ys * unit_scale, step=True)], list(window)))
    strip = None
    if segments and any(segments.get(k) for k in ("armed", "in_air", "modes")):
        strip = Strip(segments.get("armed", []), segments.get("in_air", []),
                      [(m["mode"], m["start_s"]) for m in segments.get("modes", [])])
    return time_panels(panels, x_range, strip=strip)


def outputs_figure(x_range: tuple[float, float], series: dict[str, Any],
                   window: list[tuple[float, float]],
                   groups: list[tuple[str, list[int]]]) -> Figure:
    """PWM of every output channel, one panel per group (e.g. motors, servos)."""
    t, v, names = series["t"], series["v"], series["names"]
    return time_panels([Panel(f"{title} [us]", [Trace(names[i], t, v[:, i]) for i in idx],
                              list(window)) for title, idx in groups], x_range)


def spectrum_figure(psds: list[tuple[str, dict[str, Any]]]) -> Figure:
    """Welch PSD per sensor (x, y, z) on a log scale, side by side."""
    panels = []
    for name, d in psds:
        f, pw = d["f"][1:], d["p"][1:]
        panels.append(Panel(f"{name} PSD [({d['unit']})²/Hz]",
                            [Trace(ax, f, np.maximum(pw[:, j], 1e-20))
                             for j, ax in enumerate("xyz")]))
    return log_panels(panels, "frequency [Hz]")


def _step_panel(t: np.ndarray, y: np.ndarray, st: dict[str, Any],
                columns: tuple[str, ...]) -> Panel:
    """One step's response (deg) and reference, time counted from the step."""
    t0 = st["t_step_s"]
    t1 = min(st["window_end_s"], t0 + 10.0)
    k = columns.index(st["signal"])
    w = (t >= t0 - 0.5) & (t <= t1)
    yy = np.degrees(np.unwrap(y[w, k])) if st["signal"] == "yaw" else np.degrees(y[w, k])
    ref = st["reference"]
    if st["signal"] == "yaw" and yy.size:
        yy = yy + 360.0 * np.round((st["initial"] - yy[0]) / 360.0)
        ref = st["initial"] + ((st["reference"] - st["initial"] + 180.0) % 360.0 - 180.0)
    return Panel(f"{st['signal']} [deg]", [
        Trace("response", t[w] - t0, yy),
        Trace("reference", np.array([-0.5, 0.0, t1 - t0]),
              np.array([st["initial"], ref, ref]), step=True)])


def steps_figure(t: np.ndarray, y: np.ndarray, steps: list[dict[str, Any]],
                 columns: tuple[str, ...], max_steps: int = 6) -> Figure:
    """Close-up of each detected step (at most ``max_steps``), in degrees."""
    return step_grid([_step_panel(t, y, st, columns) for st in steps[:max_steps]])


def overlay_figure(curves: list[tuple[str, np.ndarray, np.ndarray]], labels: tuple[str, ...],
                   unit: str) -> Figure:
    """Several logs' signals on common panels: ``curves`` are ``(name, t, values (n, k))``
    with ``t`` already aligned (e.g. from each log's analysis window)."""
    x_range = time_range(*[c[1] for c in curves])
    return time_panels([Panel(f"{lab} [{unit}]", [Trace(name, t, v[:, k])
                                                  for name, t, v in curves])
                        for k, lab in enumerate(labels)], x_range,
                       "time from the start of the analysis window [s]", link="compare")
