"""The interactive summary page of one simulator run (``DIR/summary.html`` of ``sim run``).

Built from the recording read back and its metrics, like the log reports: tables through the
one number formatter, Bokeh figures (:mod:`tiltquad_px4.pages.figures`) with linked time axes,
zoom and hover, laid out like the thesis' figures 4.1-4.11 (attitude, position, actuators,
estimation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tiltquad_px4.formatting import format_value, kind_of
from tiltquad_px4.pages.figures import Figure, Panel, Trace, time_panels, time_range

__all__ = ["run_figures", "run_page", "step_rows"]

DEG = 180.0 / np.pi

#: the run's settings shown in the head table: metrics key and title
_INFO = (("vehicle", "vehicle"), ("seed", "seed"), ("controller", "controller"),
         ("estimator", "estimator"), ("weights", "LQR weights"),
         ("attitude_rate_hz", "attitude loop [Hz]"), ("altitude_rate_hz", "altitude loop [Hz]"),
         ("plant_rate_hz", "plant [Hz]"), ("real_time_factor", "real-time factor"),
         ("wall_time_s", "wall time [s]"))
_STEP_HEAD = ["signal", "unit", "from", "to", "rise [s]", "settling [s]", "overshoot [%]",
              "peak time [s]", "steady-state error"]


def step_rows(metrics: dict) -> list[list[Any]]:
    """One table row per step response of ``metrics["steps"]`` (``_STEP_HEAD`` order); the
    levels and the error as the quantity of the row's unit."""
    rows = []
    for s in metrics.get("steps", []):
        kind = kind_of(f"[{s['unit']}]")
        rows.append([s["signal"], s["unit"], format_value(s["initial"], kind),
                     format_value(s["reference"], kind), s["rise_time_s"], s["settling_time_s"],
                     s["overshoot_pct"], s.get("peak_time_s"),
                     format_value(s["steady_state_error"], kind)])
    return rows


def _scalar_rows(metrics: dict) -> list[list[Any]]:
    """Every other top-level number of the metrics (drift, altitude drop, ...), by key."""
    shown = {k for k, _ in _INFO} | {"seed"}
    rows = [[k, format_value(v, kind_of(k))] for k, v in metrics.items()
            if k not in shown and isinstance(v, (int, float)) and not isinstance(v, bool)]
    for k, v in metrics.items():
        if isinstance(v, dict) and v and all(isinstance(x, (int, float)) for x in v.values()):
            rows += [[f"{k} {axis}", format_value(x, kind_of(k))] for axis, x in v.items()]
    return rows


def _estimation_rows(metrics: dict) -> list[list[Any]]:
    """RMSE and largest error of each estimator family: attitude, height, climb rate."""
    rows = []
    for family, groups in (metrics.get("estimation_by_estimator") or {}).items():
        row: list[Any] = [family]
        for group in ("angle", "altitude", "vertical_velocity"):
            g = groups.get(group) or {}
            row += [g.get("rmse"), g.get("max_abs")]
        rows.append(row)
    return rows


def _tracking_panels(rec: Any, keys: tuple[str, ...], scale: dict[str, float],
                     labels: dict[str, str]) -> list[Panel]:
    """Truth against the reference (held between samples), one panel per signal."""
    tr, ref = rec["/truth/state"], rec["/reference"]
    panels = []
    for k in keys:
        unwrap = np.unwrap if k == "yaw" else np.asarray
        panels.append(Panel(labels[k], [
            Trace("response", tr["t"], unwrap(tr[k]) * scale[k]),
            Trace("reference", ref["t"], unwrap(ref[k]) * scale[k], step=True)]))
    return panels


def _actuator_panels(rec: Any) -> list[Panel]:
    """Motor and servo PWM commands (fig. 5.8 layout)."""
    pwm = rec["/actuators/pwm"]
    t = pwm["t"]
    motors = [Trace(f"motor {i + 1}", t, pwm["motor_us"][:, i], step=True)
              for i in range(pwm["motor_us"].shape[1])]
    names = ("phi2", "phi4", "theta2", "theta4")
    servos = [Trace(names[i] if i < len(names) else f"servo {i + 1}", t, pwm["servo_us"][:, i],
                    step=True) for i in range(pwm["servo_us"].shape[1])]
    return [Panel("motor PWM [us]", motors), Panel("servo PWM [us]", servos)]


def _estimation_panels(rec: Any) -> list[Panel]:
    """Each estimator family against the truth: attitude, height and climb rate."""
    tr = rec["/truth/state"]
    families = [(t, t.rsplit("/", 1)[1]) for t in ("/estimate/thesis", "/estimate/improved",
                                                   "/estimate/accel_aided") if t in rec]
    spec = (("roll", DEG, "roll [deg]"), ("pitch", DEG, "pitch [deg]"),
            ("yaw", DEG, "yaw [deg]"), ("z", -1.0, "height [m]"), ("vz", -1.0, "climb rate [m/s]"))
    panels = []
    for k, s, label in spec:
        unwrap = np.unwrap if k == "yaw" else np.asarray
        traces = [Trace("truth", tr["t"], unwrap(tr[k]) * s, color="#000000")]
        traces += [Trace(name, rec[topic]["t"], unwrap(rec[topic][k]) * s)
                   for topic, name in families]
        panels.append(Panel(label, traces))
    return panels


def run_figures(rec: Any) -> dict[str, Figure]:
    """The page's figures of a recording read back (:func:`~tiltquad_px4.recording.read_recording`),
    on one shared time axis."""
    x_range = time_range(rec["/truth/state"]["t"])
    deg = {k: DEG for k in ("roll", "pitch", "yaw")}
    figs = {
        "attitude": time_panels(_tracking_panels(
            rec, ("roll", "pitch", "yaw"), deg,
            {k: f"{k} [deg]" for k in deg}), x_range),
        "position": time_panels(_tracking_panels(
            rec, ("x", "y", "z"), {"x": 1.0, "y": 1.0, "z": -1.0},
            {"x": "x [m]", "y": "y [m]", "z": "height -z [m]"}), x_range),
        "actuators": time_panels(_actuator_panels(rec), x_range),
    }
    if any(t in rec for t in ("/estimate/thesis", "/estimate/improved")):
        figs["estimation"] = time_panels(_estimation_panels(rec), x_range)
    return figs


def _blocks(metrics: dict, figures: dict[str, Figure], description: str,
            images: list[str]) -> list[dict]:
    info = [[title, format_value(metrics[k], kind_of(title))] for k, title in _INFO
            if k in metrics]
    blocks: list[dict] = [{"p": description}] if description else []
    blocks.append({"table": {"head": ["", ""], "rows": info, "left": 1}})
    if metrics.get("steps"):
        blocks += [{"h2": "Step responses"},
                   {"table": {"head": _STEP_HEAD, "rows": step_rows(metrics), "left": 2}}]
    scalars = _scalar_rows(metrics)
    if scalars:
        blocks += [{"h2": "Other figures of the run"},
                   {"table": {"head": ["metric", "value"], "rows": scalars, "left": 1}}]
    titles = {"attitude": "Attitude (figs. 4.1-4.3)", "position": "Position (NED; height up)",
              "actuators": "Actuator commands", "estimation": "Estimation (figs. 4.8, 4.9)"}
    for name in figures:
        blocks += [{"h2": titles[name]}, {"plot": name}]
    est = _estimation_rows(metrics)
    if est:
        head = ["estimator", "attitude RMSE [deg]", "attitude max [deg]", "height RMSE [m]",
                "height max [m]", "climb-rate RMSE", "climb-rate max"]
        blocks += [{"h2": "Estimation errors [deg, m, m/s]"},
                   {"table": {"head": head, "rows": est, "left": 1}}]
    blocks += [{"h2": "Files"}, {"table": {"head": ["", ""], "left": 1, "rows": [
        [{"href": "run.mcap", "text": "run.mcap"}, "the recording (Foxglove, our readers)"],
        [{"href": "metrics.json", "text": "metrics.json"}, "every figure of this page"]]}}]
    if images:
        blocks += [{"h2": "Figures for print (PNG)"}, *({"image": n} for n in images)]
    return blocks


def run_page(rec: Any, metrics: dict, description: str = "",
             images: list[str] | None = None) -> str:
    """The HTML text of a run's summary page: settings, step responses, the other metrics,
    the interactive figures and the estimation errors; ``images`` (PNG names) linked at the end."""
    from tiltquad_px4.pages import render_page

    figures = run_figures(rec)
    return render_page("base.html", {
        "title": f"Simulation: {metrics.get('scenario', '')}",
        "blocks": _blocks(metrics, figures, description, images or []),
        "figures": figures, "footer": "Generated by tiltquad-px4 sim run."})
