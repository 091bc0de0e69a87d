"""Self-contained HTML reports (plots embedded as base64 PNG) and ``metrics.json``."""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.analysis import AXES, Analysis, analyse
from tiltquad_px4.logs.flightlog import FlightLog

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


def jsonable(obj: Any) -> Any:
    """Recursively turn numpy values and NaN into JSON-ready values (NaN -> None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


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


def integrity_banner(m: dict[str, Any]) -> str:
    """The banner at the top of the report: damaged or complete."""
    integ = m["integrity"]
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in integ["notes"])
    if not integ["ok"]:
        what = " and ".join(w for w, f in (("truncated", integ["truncated"]),
                                           ("corrupt", integ["corrupt"])) if f)
        until = integ["good_until_s"]
        when = f" Good data ends at <b>{until:.3f} s</b>;" if until is not None else ""
        return (f"<div class='banner bad'><b>Damaged log: {what}.</b>{when} the analyses use "
                f"the good part only.<ul>{notes}</ul></div>")
    if integ["notes"]:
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


def render_report(log: FlightLog, an: Analysis, plots: bool = True) -> str:
    """The HTML text of one log's report (one section per analysis)."""
    jobs: list[tuple[str, tuple, dict]] = []

    class _Plot:
        """Placeholder replaced by the rendered figure once all jobs have run."""

        def __init__(self, name: str, alt: str, *args: Any, **kw: Any) -> None:
            self.index = len(jobs)
            self.alt = alt
            jobs.append((name, args, kw))

    m = an.metrics
    s = an.series
    seg = m["segments"]
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Flight log report: "
             f"{html.escape(log.path.name)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Flight log report: {html.escape(log.path.name)}</h1>",
             integrity_banner(m)]
    parts.append(_table(["", ""], [
        ["file", str(log.path)], ["format", log.format], ["software", log.software or "–"],
        ["vehicle type", log.vehicle_type or "–"], ["airframe", log.airframe or "–"],
        ["output naming", "tilt-quad (motors 1-4, phi2, phi4, theta2, theta4)" if log.tiltquad
         else "generic"],
        ["duration [s]", m["duration_s"]],
        ["analysis window", f"{m['window']['kind']}: {m['window']['duration_s']:.1f} s"]], left=2))
    if an.missing:
        parts.append("<div class='banner warn'>Not analysed (missing in this log):<ul>" +
                     "".join(f"<li>{html.escape(x)}</li>" for x in an.missing) + "</ul></div>")

    parts.append("<h2>1. Flight segments</h2>")
    parts.append(f"<p>armed {seg['armed_s']:.1f} s, in air {seg['in_air_s']:.1f} s.</p>")
    if seg["modes"]:
        parts.append(_table(["mode", "start [s]", "end [s]"],
                            [[x["mode"], x["start_s"], x["end_s"]] for x in seg["modes"]]))
    parts.append("<h2>2. Attitude tracking</h2>")
    if m["attitude"]:
        parts.append(_table(["axis", "RMSE [deg]", "max |error| [deg]", "mean |error| [deg]",
                             "lag [s]", "samples"],
                            [[ax, d["rmse_deg"], d["max_abs_error_deg"], d["mean_abs_error_deg"],
                              d["lag_s"], d["samples"]] for ax, d in m["attitude"].items()]))
        if plots:
            parts.append(_Plot("tracking", "attitude tracking", s["attitude"], AXES,
                               AXES, 180 / math.pi, "deg", an.window, segments=seg,
                               angle_wrap=(False, False, True)))
    else:
        parts.append("<p class='muted'>No attitude and attitude setpoint in this log.</p>")
    parts.append("<h2>3. Step responses</h2>")
    if m["steps"]:
        parts.append(_table(["axis", "t [s]", "from [deg]", "to [deg]", "rise [s]",
                             "settling [s]", "overshoot [%]", "steady-state error [deg]"],
                            [[d["signal"], d["t_step_s"], d["initial"], d["reference"],
                              d["rise_time_s"], d["settling_time_s"], d["overshoot_pct"],
                              d["steady_state_error"]] for d in m["steps"]]))
        if plots:
            e = log.signals["attitude"]
            parts.append(_Plot("steps", "steps", e.t, e.values, m["steps"], AXES))
    else:
        parts.append("<p class='muted'>No step found in the attitude setpoints "
                     "(steps of at least 3 deg roll/pitch or 10 deg yaw, held 0.5 s).</p>")
    parts.append("<h2>4. Rate tracking</h2>")
    if m["rates"]:
        parts.append(_table(["axis", "RMSE [deg/s]", "max |error| [deg/s]",
                             "mean |error| [deg/s]", "lag [s]", "samples"],
                            [[ax, d["rmse_deg_s"], d["max_abs_error_deg_s"],
                              d["mean_abs_error_deg_s"], d["lag_s"], d["samples"]]
                             for ax, d in m["rates"].items()]))
        if plots:
            parts.append(_Plot("tracking", "rate tracking", s["rates"], ("p", "q", "r"),
                               ("roll rate", "pitch rate", "yaw rate"), 180 / math.pi,
                               "deg/s", an.window))
    else:
        parts.append("<p class='muted'>No angular rates and rate setpoints in this log.</p>")
    parts.append("<h2>5. Actuator outputs</h2>")
    if m["actuators"]:
        parts.append(f"<p>Statistics over the {m['window']['kind']} window; saturation = "
                     "fraction of samples within 1 us of the lower or upper limit.</p>")
        parts.append(_table(["index", "name", "min [us]", "mean [us]", "max [us]", "std [us]",
                             "at lower", "at upper", "saturation", "limits [us]"],
                            [[a["index"], a["name"], a["min_us"], a["mean_us"], a["max_us"],
                              a["std_us"], a["lower_fraction"], a["upper_fraction"],
                              a["saturation_fraction"],
                              f"{a['limits_us'][0]:.0f}-{a['limits_us'][1]:.0f} "
                              f"({a['limits_source']})"] for a in m["actuators"]], left=2))
        if m["imbalance"]:
            parts.append("<p>Imbalance of opposite motors (mean difference; a steady "
                         "difference is the trim the controller holds):</p>")
            parts.append(_table(["pair", "mean difference [us]", "relative [%]"],
                                [[" - ".join(d["pair"]), d["mean_difference_us"],
                                  d["relative_pct"]] for d in m["imbalance"]]))
        if plots:
            parts.append(_Plot("outputs", "actuator outputs", s["outputs"], an.window,
                               _output_groups(log)))
    else:
        parts.append("<p class='muted'>No actuator outputs in this log.</p>")
    parts.append("<h2>6. Which actuators carry each axis</h2>")
    if m["correlations"]:
        keys = list(next(iter(m["correlations"].values())).keys())
        parts.append("<p>Pearson correlation of each output with each command over the "
                     "window.</p>")
        parts.append(_table(["output", *keys], [[nm, *[c[k] for k in keys]]
                                                for nm, c in m["correlations"].items()]))
        parts.append(_table(["axis", "actuators with |correlation| >= 0.5"],
                            [[ax, ", ".join(f"{r['name']} ({r['correlation']:+.2f})"
                                            for r in rows) or "none"]
                             for ax, rows in m["axis_actuators"].items()], left=2))
    else:
        parts.append("<p class='muted'>Needs actuator outputs and axis commands.</p>")
    parts.append("<h2>7. Vibration</h2>")
    vib = m["vibration"]
    psds = [(n, s[f"psd_{n}"]) for n in ("gyro", "accel") if f"psd_{n}" in s]
    if vib:
        rows = []
        for n, d in vib.items():
            if "skipped" in d:
                rows.append([n, d["skipped"], "", "", ""])
                continue
            for ax, p in d["axes"].items():
                rows.append([f"{n} {ax}", d["sample_rate_hz"], p["peak_hz"], p["rms"], d["unit"]])
        parts.append(_table(["sensor", "rate [Hz]", "peak above 2 Hz [Hz]", "RMS", "unit"], rows))
        if plots and psds:
            parts.append(_Plot("spectrum", "vibration spectrum", psds))
    else:
        parts.append("<p class='muted'>No gyro/accelerometer data.</p>")
    pos = m.get("position_estimation") or {}
    if m["estimation"] or pos or m["lockstep"]:
        parts.append("<h2>Simulation and bridge</h2>")
        if m["estimation"]:
            parts.append("<p>Estimate against the simulation's truth over the window:</p>")
            parts.append(_table(["angle", "RMSE [deg]", "mean |error| [deg]",
                                 "max |error| [deg]", "samples"],
                                [[ax, d["rmse_deg"], d["mean_abs_deg"], d["max_abs_deg"],
                                  d["samples"]] for ax, d in m["estimation"].items()]))
        if pos:
            parts.append("<p>Position estimate against the truth over the window (NED; the "
                         "two frames aligned over the window's first 0.5 s, on the ground: "
                         "the errors are those built up since):</p>")
            parts.append(_table(["axis", "RMSE [m]", "mean |error| [m]", "max |error| [m]",
                                 "origin offset removed [m]", "samples"],
                                [[ax, d["rmse_m"], d["mean_abs_m"], d["max_abs_m"],
                                  d["offset_m"], d["samples"]] for ax, d in pos.items()]))
        if m["lockstep"]:
            parts.append("<p>Lockstep with PX4:</p>")
            parts.append(_table(["quantity", "value"], [[k, v] for k, v in
                                                        m["lockstep"].items()]))
    parts.append("<h2>8. Logged messages</h2>")
    if log.messages:
        rows = [[f"{t:.3f}", lvl, txt] for t, lvl, txt in log.messages[:500]]
        parts.append(_table(["t [s]", "level", "message"], rows, left=3))
    else:
        parts.append("<p class='muted'>None.</p>")
    parts.append("<h2>9. Topics and parameters</h2>")
    parts.append("<details><summary>" + f"{len(log.topics)} topics/messages</summary>" +
                 _table(["topic", "count", "rate [Hz]"],
                        [[ti.name, ti.count, ti.rate_hz] for ti in log.topics]) + "</details>")
    if log.parameters:
        parts.append("<details><summary>" + f"{len(log.parameters)} parameters</summary>" +
                     _table(["name", "value"], [[k, v] for k, v in
                                                sorted(log.parameters.items())], left=1) +
                     "</details>")
    parts.append("<p class='muted'>Generated by tiltquad-px4 log report.</p></body></html>")
    pngs = render_figures(jobs)
    return "".join(_img(pngs[p.index], p.alt) if isinstance(p, _Plot) else p for p in parts)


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
    metrics = jsonable(an.metrics)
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
        parts.append(f"<p>{html.escape(nm)}</p>{integrity_banner(an.metrics)}")
    parts.append(_table(["metric", "A", "B", "B - A"],
                        [[r["metric"], r["a"], r["b"], r["difference"]] for r in rows]))
    jobs: list[tuple[str, tuple, dict]] = []
    titles: list[str] = []

    def start(lg: FlightLog, an: Analysis) -> float:
        return an.window[0][0] if an.window else 0.0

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
