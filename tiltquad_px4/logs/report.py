"""Self-contained HTML reports (plots embedded as base64 PNG) and ``metrics.json``."""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.analysis import AXES, analyse
from tiltquad_px4.logs.flightlog import FlightLog, Integrity
from tiltquad_px4.logs.results import Analysis, AxisTracking

__all__ = ["apply_naming", "integrity_banner", "render_compare", "render_figures",
           "render_index", "render_report", "report_one", "summary_row", "use_truth",
           "warm_up"]

_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:1.2em auto;max-width:72em;
color:#222;padding:0 1em}
h1{font-size:1.4em;margin-bottom:.2em}h2{font-size:1.15em;border-bottom:1px solid #ccc;
margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #ddd;padding:.2em .5em;text-align:right}th{background:#f4f4f4}
td.l,th.l{text-align:left}
.banner{padding:.6em 1em;border-radius:4px;margin:.8em 0}
.bad{background:#fde2e1;border:1px solid #e0a0a0}.ok{background:#e6f4e6;border:1px solid #a6d0a6}
.warn{background:#fff6d9;border:1px solid #e6d28a}
img{max-width:100%}.muted{color:#777}details{margin:.5em 0}
"""


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.0f}"
    return html.escape(str(v))


def _table(head: list[str], rows: list[list[Any]], left: int = 1) -> str:
    h = "".join(f"<th class='l'>{html.escape(c)}</th>" if i < left else
                f"<th>{html.escape(c)}</th>" for i, c in enumerate(head))
    body = []
    for r in rows:
        cells = "".join(f"<td class='l'>{_fmt(c)}</td>" if i < left else f"<td>{_fmt(c)}</td>"
                        for i, c in enumerate(r))
        body.append(f"<tr>{cells}</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def _img(b64: str, alt: str) -> str:
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{b64}'>"


def integrity_banner(integ: Integrity) -> str:
    """The banner at the top of the report: damaged or complete."""
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in integ.notes)
    if not integ.ok:
        what = " and ".join(w for w, f in (("truncated", integ.truncated),
                                           ("corrupt", integ.corrupt)) if f)
        until = integ.good_until_s
        when = f" Good data ends at <b>{until:.3f} s</b>;" if not math.isnan(until) else ""
        return (f"<div class='banner bad'><b>Damaged log: {what}.</b>{when} the analyses use "
                f"the good part only.<ul>{notes}</ul></div>")
    if integ.notes:
        return f"<div class='banner warn'>Log complete. Notes:<ul>{notes}</ul></div>"
    return "<div class='banner ok'>Log complete: no truncation or corruption found.</div>"


def _output_groups(log: FlightLog) -> list[tuple[str, list[int]]]:
    names = [o.name for o in log.outputs]
    motors = [i for i, n in enumerate(names) if n.startswith("motor")]
    servos = [i for i in range(len(names)) if i not in motors]
    if motors and servos:
        return [("motors", motors), ("servos", servos)]
    if len(names) > 8:
        return [("outputs", list(range(8))), ("outputs", list(range(8, len(names))))]
    return [("outputs", list(range(len(names))))]


def render_figures(jobs: list[tuple[str, tuple, dict]]) -> list[str]:
    """Draw plot jobs ``(figure kind, args, kwargs)`` on one canvas; base64 PNGs in order."""
    from tiltquad_px4.logs import plots as pl

    return pl.render(jobs)


@dataclass
class _Figure:
    """Place of a figure in the report, filled once all plot jobs have been drawn."""

    index: int
    alt: str


class _Figures:
    """The plot jobs of one report, collected while its sections are written."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.jobs: list[tuple[str, tuple, dict]] = []

    def add(self, name: str, alt: str, *args: Any, **kw: Any) -> list[_Figure]:
        """A figure of kind ``name`` (none when plots are off)."""
        if not self.enabled:
            return []
        self.jobs.append((name, args, kw))
        return [_Figure(len(self.jobs) - 1, alt)]


_Part = str | _Figure


def _muted(text: str) -> str:
    return f"<p class='muted'>{text}</p>"


def _head(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    """Title, integrity banner, the log's description and what could not be analysed."""
    parts: list[_Part] = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Flight log report: "
        f"{html.escape(log.path.name)}</title><style>{_CSS}</style></head><body>",
        f"<h1>Flight log report: {html.escape(log.path.name)}</h1>",
        integrity_banner(an.integrity),
        _table(["", ""], [
            ["file", str(log.path)], ["format", log.format], ["software", log.software or "–"],
            ["vehicle type", log.vehicle_type or "–"], ["airframe", log.airframe or "–"],
            ["output naming", "tilt-quad (motors 1-4, phi2, phi4, theta2, theta4)"
             if log.tiltquad else "generic"],
            ["duration [s]", an.duration_s],
            ["analysis window", f"{an.window.kind}: {an.window.duration_s:.1f} s"]], left=2)]
    if an.missing:
        parts.append("<div class='banner warn'>Not analysed (missing in this log):<ul>" +
                     "".join(f"<li>{html.escape(x)}</li>" for x in an.missing) + "</ul></div>")
    return parts


def _segments(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    seg = an.segments
    parts: list[_Part] = ["<h2>1. Flight segments</h2>",
                          f"<p>armed {seg.armed_s:.1f} s, in air {seg.in_air_s:.1f} s.</p>"]
    if seg.modes:
        parts.append(_table(["mode", "start [s]", "end [s]"],
                            [[x.mode, x.start_s, x.end_s] for x in seg.modes]))
    return parts


def _tracking_table(tracking: dict[str, AxisTracking], unit: str) -> str:
    return _table(["axis", f"RMSE [{unit}]", f"max |error| [{unit}]", f"mean |error| [{unit}]",
                   "lag [s]", "samples"],
                  [[ax, d.rmse, d.max_abs_error, d.mean_abs_error, d.lag_s, d.samples]
                   for ax, d in tracking.items()])


def _attitude(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not an.attitude:
        return ["<h2>2. Attitude tracking</h2>",
                _muted("No attitude and attitude setpoint in this log.")]
    return ["<h2>2. Attitude tracking</h2>", _tracking_table(an.attitude, "deg"),
            *figs.add("tracking", "attitude tracking", an.series["attitude"], AXES, AXES,
                      180 / math.pi, "deg", an.window.intervals,
                      segments=an.segments.to_dict(), angle_wrap=(False, False, True))]


def _steps(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not an.steps:
        return ["<h2>3. Step responses</h2>",
                _muted("No step found in the attitude setpoints (steps of at least 3 deg "
                       "roll/pitch or 10 deg yaw, held 0.5 s).")]
    e = log.signals["attitude"]
    return ["<h2>3. Step responses</h2>",
            _table(["axis", "t [s]", "from [deg]", "to [deg]", "rise [s]", "settling [s]",
                    "overshoot [%]", "steady-state error [deg]"],
                   [[d.signal, d.t_step_s, d.initial, d.reference, d.rise_time_s,
                     d.settling_time_s, d.overshoot_pct, d.steady_state_error]
                    for d in an.steps]),
            *figs.add("steps", "steps", e.t, e.values, [d.to_dict() for d in an.steps], AXES)]


def _rates(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not an.rates:
        return ["<h2>4. Rate tracking</h2>",
                _muted("No angular rates and rate setpoints in this log.")]
    return ["<h2>4. Rate tracking</h2>", _tracking_table(an.rates, "deg/s"),
            *figs.add("tracking", "rate tracking", an.series["rates"], ("p", "q", "r"),
                      ("roll rate", "pitch rate", "yaw rate"), 180 / math.pi, "deg/s",
                      an.window.intervals)]


def _actuators(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not an.actuators:
        return ["<h2>5. Actuator outputs</h2>", _muted("No actuator outputs in this log.")]
    parts: list[_Part] = [
        "<h2>5. Actuator outputs</h2>",
        f"<p>Statistics over the {an.window.kind} window; saturation = fraction of samples "
        "within 1 us of the lower or upper limit.</p>",
        _table(["index", "name", "min [us]", "mean [us]", "max [us]", "std [us]", "at lower",
                "at upper", "saturation", "limits [us]"],
               [[a.index, a.name, a.min_us, a.mean_us, a.max_us, a.std_us, a.lower_fraction,
                 a.upper_fraction, a.saturation_fraction,
                 f"{a.limits_us[0]:.0f}-{a.limits_us[1]:.0f} ({a.limits_source})"]
                for a in an.actuators], left=2)]
    if an.imbalance:
        parts.append("<p>Imbalance of opposite motors (mean difference; a steady difference "
                     "is the trim the controller holds):</p>")
        parts.append(_table(["pair", "mean difference [us]", "relative [%]"],
                            [[" - ".join(d.pair), d.mean_difference_us, d.relative_pct]
                             for d in an.imbalance]))
    parts += figs.add("outputs", "actuator outputs", an.series["outputs"], an.window.intervals,
                      _output_groups(log))
    return parts


def _carriers(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    corr = an.correlations
    if not corr.by_output:
        return ["<h2>6. Which actuators carry each axis</h2>",
                _muted("Needs actuator outputs and axis commands.")]
    keys = list(next(iter(corr.by_output.values())).keys())
    return ["<h2>6. Which actuators carry each axis</h2>",
            "<p>Pearson correlation of each output with each command over the window.</p>",
            _table(["output", *keys], [[nm, *[c[k] for k in keys]]
                                       for nm, c in corr.by_output.items()]),
            _table(["axis", "actuators with |correlation| >= 0.5"],
                   [[ax, ", ".join(f"{r.name} ({r.correlation:+.2f})" for r in rows) or "none"]
                    for ax, rows in corr.carriers.items()], left=2)]


def _vibration(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not an.vibration:
        return ["<h2>7. Vibration</h2>", _muted("No gyro/accelerometer data.")]
    rows: list[list[Any]] = []
    for n, d in an.vibration.items():
        if d.skipped is not None:
            rows.append([n, d.skipped, "", "", ""])
            continue
        rows.extend([f"{n} {ax}", d.sample_rate_hz, p.peak_hz, p.rms, d.unit]
                    for ax, p in d.axes.items())
    psds = [(n, an.series[f"psd_{n}"]) for n in ("gyro", "accel") if f"psd_{n}" in an.series]
    return ["<h2>7. Vibration</h2>",
            _table(["sensor", "rate [Hz]", "peak above 2 Hz [Hz]", "RMS", "unit"], rows),
            *(figs.add("spectrum", "vibration spectrum", psds) if psds else [])]


def _simulation(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    """Estimation against the truth and the bridge's lockstep (simulations only)."""
    if not (an.estimation or an.position_estimation or an.lockstep):
        return []
    parts: list[_Part] = ["<h2>Simulation and bridge</h2>"]
    if an.estimation:
        parts.append("<p>Estimate against the simulation's truth over the window:</p>")
        parts.append(_table(["angle", "RMSE [deg]", "mean |error| [deg]", "max |error| [deg]",
                             "samples"],
                            [[ax, d.rmse_deg, d.mean_abs_deg, d.max_abs_deg, d.samples]
                             for ax, d in an.estimation.items()]))
    if an.position_estimation:
        parts.append("<p>Position estimate against the truth over the window (NED; the two "
                     "frames aligned over the window's first 0.5 s, on the ground: the errors "
                     "are those built up since):</p>")
        parts.append(_table(["axis", "RMSE [m]", "mean |error| [m]", "max |error| [m]",
                             "origin offset removed [m]", "samples"],
                            [[ax, d.rmse_m, d.mean_abs_m, d.max_abs_m, d.offset_m, d.samples]
                             for ax, d in an.position_estimation.items()]))
    if an.lockstep:
        parts.append("<p>Lockstep with PX4:</p>")
        parts.append(_table(["quantity", "value"],
                            [[k, v] for k, v in an.lockstep.to_dict().items()]))
    return parts


def _messages(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    if not log.messages:
        return ["<h2>8. Logged messages</h2>", _muted("None.")]
    rows = [[f"{t:.3f}", lvl, txt] for t, lvl, txt in log.messages[:500]]
    return ["<h2>8. Logged messages</h2>", _table(["t [s]", "level", "message"], rows, left=3)]


def _topics(log: FlightLog, an: Analysis, figs: _Figures) -> list[_Part]:
    parts: list[_Part] = [
        "<h2>9. Topics and parameters</h2>",
        f"<details><summary>{len(log.topics)} topics/messages</summary>" +
        _table(["topic", "count", "rate [Hz]"],
               [[ti.name, ti.count, ti.rate_hz] for ti in log.topics]) + "</details>"]
    if log.parameters:
        parts.append(f"<details><summary>{len(log.parameters)} parameters</summary>" +
                     _table(["name", "value"], [[k, v] for k, v in
                                                sorted(log.parameters.items())], left=1) +
                     "</details>")
    parts.append("<p class='muted'>Generated by tiltquad-px4 log report.</p></body></html>")
    return parts


#: the report's sections in order, each (log, analysis, figures) -> HTML parts
_SECTIONS: tuple[Callable[[FlightLog, Analysis, _Figures], list[_Part]], ...] = (
    _head, _segments, _attitude, _steps, _rates, _actuators, _carriers, _vibration,
    _simulation, _messages, _topics)


def render_report(log: FlightLog, an: Analysis, plots: bool = True) -> str:
    """The HTML text of one log's report (one section per analysis)."""
    figs = _Figures(plots)
    parts = [p for section in _SECTIONS for p in section(log, an, figs)]
    pngs = render_figures(figs.jobs)
    return "".join(_img(pngs[p.index], p.alt) if isinstance(p, _Figure) else p for p in parts)


def warm_up(tlogs: bool = False) -> None:
    """Import the heavy libraries once (before forking batch workers, so they share them)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import pyulog  # noqa: F401
    import scipy.signal  # noqa: F401

    if tlogs:
        from pymavlink import mavutil

        mavutil.set_dialect("ardupilotmega")


def use_truth(log: FlightLog) -> None:
    """Judge the simulation's true attitude instead of the estimate (recordings only).

    Raises
    ------
    UserError
        The log has no truth.
    """
    if not log.has("truth_attitude"):
        raise UserError(f"{log.path}: --attitude truth needs a recording with /truth/state "
                        "(or a ULog with vehicle_attitude_groundtruth)")
    log.signals["attitude"] = log.signals["truth_attitude"]


def report_one(path: Path, out_dir: Path, plots: bool = True, tiltquad: bool | None = None,
               progress: Callable[[float], None] | None = None,
               attitude: str = "estimate") -> dict[str, Any]:
    """Read, analyse and write ``out_dir/report.html`` and ``out_dir/metrics.json``.

    Returns the metrics (JSON-ready). Raises UserError for unreadable logs.
    """
    from tiltquad_px4.logs import load_log

    log = load_log(path, progress=progress)
    if attitude == "truth":
        use_truth(log)
    if tiltquad is not None:
        apply_naming(log, tiltquad)
    an = analyse(log)
    metrics = an.to_dict()
    text = render_report(log, an, plots=plots)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
        (out_dir / "report.html").write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{out_dir}: cannot write the report: {exc.strerror or exc}") from exc
    return metrics


def apply_naming(log: FlightLog, tiltquad: bool) -> None:
    """Force (or drop) the tilt-quad output names."""
    from tiltquad_px4.logs.flightlog import TILTQUAD_OUTPUT_NAMES

    log.tiltquad = tiltquad
    if "outputs" not in log.signals:
        return
    for i, o in enumerate(log.outputs):
        if tiltquad and i < 8:
            o.name = TILTQUAD_OUTPUT_NAMES[i]
        elif not tiltquad:
            o.name = f"out{o.instance}.{o.channel}" if len({x.instance for x in log.outputs}) \
                > 1 else f"out{o.channel}"
    sig = log.signals["outputs"]
    sig.columns = tuple(o.name for o in log.outputs)


def summary_row(name: str, m: dict[str, Any] | None, error: str | None = None) -> dict[str, Any]:
    """One line of the terminal summary / index page."""
    if m is None:
        return {"log": name, "error": error}
    att = m.get("attitude") or {}
    acts = m.get("actuators") or []
    sat = [a["saturation_fraction"] for a in acts if a.get("saturation_fraction") is not None]
    integ = m["integrity"]
    return {
        "log": name, "format": m["format"], "duration_s": m["duration_s"],
        "roll_rmse_deg": (att.get("roll") or {}).get("rmse_deg"),
        "pitch_rmse_deg": (att.get("pitch") or {}).get("rmse_deg"),
        "yaw_rmse_deg": (att.get("yaw") or {}).get("rmse_deg"),
        "outputs": len(acts), "max_saturation": max(sat) if sat else None,
        "steps": len(m.get("steps") or []),
        "status": "ok" if integ["ok"] else (
            "truncated" if integ["truncated"] else "corrupt") + (
            f" (good until {integ['good_until_s']:.1f} s)" if integ["good_until_s"] is not None
            else ""),
        "error": None,
    }


def render_index(rows: list[dict[str, Any]], links: dict[str, str]) -> str:
    """Index page comparing several logs side by side."""
    head = ["log", "format", "duration [s]", "roll RMSE [deg]", "pitch RMSE [deg]",
            "yaw RMSE [deg]", "outputs", "max saturation", "steps", "status"]
    body = []
    for r in rows:
        name = html.escape(r["log"])
        link = f"<a href='{html.escape(links[r['log']])}'>{name}</a>" if r["log"] in links \
            else name
        if r.get("error"):
            body.append(f"<tr><td class='l'>{link}</td><td class='l' colspan='9'>error: "
                        f"{html.escape(r['error'])}</td></tr>")
            continue
        cells = [r["format"], r["duration_s"], r["roll_rmse_deg"], r["pitch_rmse_deg"],
                 r["yaw_rmse_deg"], r["outputs"], r["max_saturation"], r["steps"], r["status"]]
        body.append(f"<tr><td class='l'>{link}</td>" +
                    "".join(f"<td>{_fmt(c)}</td>" for c in cells) + "</tr>")
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Flight log index</title>"
            f"<style>{_CSS}</style></head><body><h1>Flight logs compared</h1>"
            f"<table><tr>{th}</tr>{''.join(body)}</table>"
            "<p class='muted'>Generated by tiltquad-px4 log report.</p></body></html>")


def render_compare(logs: list[FlightLog], analyses: list[Analysis], rows: list[dict[str, Any]],
                   plots: bool = True) -> str:
    """HTML page comparing two logs: the metric table and overlays of attitude and of the
    outputs both logs have, each log's time counted from the start of its analysis window."""
    names = [f"{tag}: {lg.path.name}" for tag, lg in zip("AB", logs, strict=True)]
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Compare "
             f"{html.escape(logs[0].path.name)} and {html.escape(logs[1].path.name)}</title>"
             f"<style>{_CSS}</style></head><body><h1>Flight logs compared</h1>"]
    for nm, an in zip(names, analyses, strict=True):
        parts.append(f"<p>{html.escape(nm)}</p>{integrity_banner(an.integrity)}")
    parts.append(_table(["metric", "A", "B", "B - A"],
                        [[r["metric"], r["a"], r["b"], r["difference"]] for r in rows]))
    jobs: list[tuple[str, tuple, dict]] = []
    titles: list[str] = []

    def start(lg: FlightLog, an: Analysis) -> float:
        return an.window.intervals[0][0] if an.window.intervals else 0.0

    if plots and all(lg.has("attitude") for lg in logs):
        curves = []
        for nm, lg, an in zip(names, logs, analyses, strict=True):
            sig = lg.signals["attitude"]
            v = np.degrees(sig.values.copy())
            v[:, 2] = np.degrees(np.unwrap(sig.values[:, 2]))
            curves.append((nm, sig.t - start(lg, an), v))
        jobs.append(("overlay", (curves, AXES, "deg"), {}))
        titles.append("Attitude")
    common = [o.name for o in logs[0].outputs if o.name in {x.name for x in logs[1].outputs}]
    if plots and common:
        curves = []
        for nm, lg, an in zip(names, logs, analyses, strict=True):
            sig = lg.signals["outputs"]
            idx = [next(o.index for o in lg.outputs if o.name == c) for c in common[:4]]
            curves.append((nm, sig.t - start(lg, an), sig.values[:, idx]))
        jobs.append(("overlay", (curves, tuple(common[:4]), "us"), {}))
        titles.append("Actuator outputs")
    for title, png in zip(titles, render_figures(jobs), strict=True):
        parts.append(f"<h2>{title}</h2>{_img(png, title)}")
    parts.append("<p class='muted'>Generated by tiltquad-px4 log compare.</p></body></html>")
    return "".join(parts)
