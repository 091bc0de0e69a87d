"""Interactive, self-contained HTML reports of flight logs and their ``metrics.json``.

Each section of a report is a list of page blocks (headings, tables, plots; see the
``blocks.html`` template of :mod:`tiltquad_px4.pages`); the plots are Bokeh figures whose time
axes are linked, drawn from the analysis' series with the peaks kept.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.analysis import AXES, analyse
from tiltquad_px4.logs.flightlog import FlightLog, Integrity
from tiltquad_px4.logs.results import Analysis, AxisTracking

__all__ = ["apply_naming", "integrity_banner", "render_compare", "render_index",
           "render_report", "report_one", "summary_row", "use_truth", "warm_up"]

Block = dict[str, Any]


def _table(head: list[str], rows: list[list[Any]], left: int = 1) -> Block:
    return {"table": {"head": head, "rows": rows, "left": left}}


def _h2(text: str) -> Block:
    return {"h2": text}


def _p(text: str, muted: bool = False) -> Block:
    return {"p": text, "muted": muted}


def integrity_banner(integ: Integrity) -> Block:
    """The banner at the top of the report: damaged or complete."""
    if not integ.ok:
        what = " and ".join(w for w, f in (("truncated", integ.truncated),
                                           ("corrupt", integ.corrupt)) if f)
        until = integ.good_until_s
        when = f"Good data ends at {until:.3f} s; " if not math.isnan(until) else ""
        return {"banner": "bad", "title": f"Damaged log: {what}.",
                "text": f"{when}the analyses use the good part only.", "items": integ.notes}
    if integ.notes:
        return {"banner": "warn", "text": "Log complete. Notes:", "items": integ.notes}
    return {"banner": "ok", "text": "Log complete: no truncation or corruption found."}


class _Figures:
    """The figures of one page, built while its sections are written (none when plots are
    off); time plots share one x range over the log, so zooming one zooms all."""

    def __init__(self, enabled: bool, duration_s: float) -> None:
        self.enabled = enabled
        self.duration_s = duration_s if math.isfinite(duration_s) and duration_s > 0 else 1.0
        self.built: dict[str, Any] = {}
        self.x_range = (0.0, self.duration_s)

    def add(self, name: str, build: Callable[..., Any], *args: Any) -> list[Block]:
        """The figure ``build(*args)`` under ``name``, placed where the block goes."""
        if not self.enabled:
            return []
        self.built[name] = build(*args)
        return [{"plot": name}]


def _head(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    """Integrity banner, the log's description and what could not be analysed."""
    blocks = [integrity_banner(an.integrity), _table(["", ""], [
        ["file", str(log.path)], ["format", log.format], ["software", log.software or "–"],
        ["vehicle type", log.vehicle_type or "–"], ["airframe", log.airframe or "–"],
        ["output naming", "tilt-quad (motors 1-4, phi2, phi4, theta2, theta4)"
         if log.tiltquad else "generic"],
        ["duration [s]", an.duration_s],
        ["analysis window", f"{an.window.kind}: {an.window.duration_s:.1f} s"]], left=2)]
    if an.missing:
        blocks.append({"banner": "warn", "text": "Not analysed (missing in this log):",
                       "items": list(an.missing)})
    return blocks


def _segments(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    seg = an.segments
    blocks = [_h2("1. Flight segments"),
              _p(f"armed {seg.armed_s:.1f} s, in air {seg.in_air_s:.1f} s.")]
    if seg.modes:
        blocks.append(_table(["mode", "start [s]", "end [s]"],
                             [[x.mode, x.start_s, x.end_s] for x in seg.modes]))
    return blocks


def _tracking_table(tracking: dict[str, AxisTracking], unit: str) -> Block:
    return _table(["axis", f"RMSE [{unit}]", f"max |error| [{unit}]", f"mean |error| [{unit}]",
                   "lag [s]", "samples"],
                  [[ax, d.rmse, d.max_abs_error, d.mean_abs_error, d.lag_s, d.samples]
                   for ax, d in tracking.items()])


def _attitude(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    from tiltquad_px4.logs.report_figures import tracking_figure

    if not an.attitude:
        return [_h2("2. Attitude tracking"), _p("No attitude and attitude setpoint in this log.",
                                                 muted=True)]
    return [_h2("2. Attitude tracking"), _tracking_table(an.attitude, "deg"),
            *figs.add("attitude", tracking_figure, figs.x_range, an.series["attitude"], AXES,
                      AXES, 180 / math.pi, "deg", an.window.intervals, an.segments.to_dict(),
                      (False, False, True))]


def _steps(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    from tiltquad_px4.logs.report_figures import steps_figure

    if not an.steps:
        return [_h2("3. Step responses"),
                _p("No step found in the attitude setpoints (steps of at least 3 deg "
                   "roll/pitch or 10 deg yaw, held 0.5 s).", muted=True)]
    e = log.signals["attitude"]
    return [_h2("3. Step responses"),
            _table(["axis", "t [s]", "from [deg]", "to [deg]", "rise [s]", "settling [s]",
                    "overshoot [%]", "steady-state error [deg]"],
                   [[d.signal, d.t_step_s, d.initial, d.reference, d.rise_time_s,
                     d.settling_time_s, d.overshoot_pct, d.steady_state_error]
                    for d in an.steps]),
            *figs.add("steps", steps_figure, e.t, e.values, [d.to_dict() for d in an.steps],
                      AXES)]


def _rates(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    from tiltquad_px4.logs.report_figures import tracking_figure

    if not an.rates:
        return [_h2("4. Rate tracking"), _p("No angular rates and rate setpoints in this log.",
                                             muted=True)]
    return [_h2("4. Rate tracking"), _tracking_table(an.rates, "deg/s"),
            *figs.add("rates", tracking_figure, figs.x_range, an.series["rates"],
                      ("p", "q", "r"), ("roll rate", "pitch rate", "yaw rate"), 180 / math.pi,
                      "deg/s", an.window.intervals)]


def _actuators(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    from tiltquad_px4.logs.report_figures import output_groups, outputs_figure

    if not an.actuators:
        return [_h2("5. Actuator outputs"), _p("No actuator outputs in this log.", muted=True)]
    blocks = [
        _h2("5. Actuator outputs"),
        _p(f"Statistics over the {an.window.kind} window; saturation = fraction of samples "
           "within 1 us of the lower or upper limit."),
        _table(["index", "name", "min [us]", "mean [us]", "max [us]", "std [us]", "at lower",
                "at upper", "saturation", "limits [us]"],
               [[a.index, a.name, a.min_us, a.mean_us, a.max_us, a.std_us, a.lower_fraction,
                 a.upper_fraction, a.saturation_fraction,
                 f"{a.limits_us[0]:.0f}-{a.limits_us[1]:.0f} ({a.limits_source})"]
                for a in an.actuators], left=2)]
    if an.imbalance:
        blocks.append(_p("Imbalance of opposite motors (mean difference; a steady difference "
                         "is the trim the controller holds):"))
        blocks.append(_table(["pair", "mean difference [us]", "relative [%]"],
                             [[" - ".join(d.pair), d.mean_difference_us, d.relative_pct]
                              for d in an.imbalance]))
    blocks += figs.add("outputs", outputs_figure, figs.x_range, an.series["outputs"],
                       an.window.intervals, output_groups(log))
    return blocks


def _carriers(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    corr = an.correlations
    if not corr.by_output:
        return [_h2("6. Which actuators carry each axis"),
                _p("Needs actuator outputs and axis commands.", muted=True)]
    keys = list(next(iter(corr.by_output.values())).keys())
    return [_h2("6. Which actuators carry each axis"),
            _p("Pearson correlation of each output with each command over the window."),
            _table(["output", *keys], [[nm, *[c[k] for k in keys]]
                                       for nm, c in corr.by_output.items()]),
            _table(["axis", "actuators with |correlation| >= 0.5"],
                   [[ax, ", ".join(f"{r.name} ({r.correlation:+.2f})" for r in rows) or "none"]
                    for ax, rows in corr.carriers.items()], left=2)]


def _vibration(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    from tiltquad_px4.logs.report_figures import spectrum_figure

    if not an.vibration:
        return [_h2("7. Vibration"), _p("No gyro/accelerometer data.", muted=True)]
    rows: list[list[Any]] = []
    for n, d in an.vibration.items():
        if d.skipped is not None:
            rows.append([n, d.skipped, "", "", ""])
            continue
        rows.extend([f"{n} {ax}", d.sample_rate_hz, p.peak_hz, p.rms, d.unit]
                    for ax, p in d.axes.items())
    psds = [(n, an.series[f"psd_{n}"]) for n in ("gyro", "accel") if f"psd_{n}" in an.series]
    return [_h2("7. Vibration"),
            _table(["sensor", "rate [Hz]", "peak above 2 Hz [Hz]", "RMS", "unit"], rows),
            *(figs.add("spectrum", spectrum_figure, psds) if psds else [])]


def _simulation(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    """Estimation against the truth and the bridge's lockstep (simulations only)."""
    if not (an.estimation or an.position_estimation or an.lockstep):
        return []
    blocks = [_h2("Simulation and bridge")]
    if an.estimation:
        blocks.append(_p("Estimate against the simulation's truth over the window:"))
        blocks.append(_table(["angle", "RMSE [deg]", "mean |error| [deg]",
                              "max |error| [deg]", "samples"],
                             [[ax, d.rmse_deg, d.mean_abs_deg, d.max_abs_deg, d.samples]
                              for ax, d in an.estimation.items()]))
    if an.position_estimation:
        blocks.append(_p("Position estimate against the truth over the window (NED; the two "
                         "frames aligned over the window's first 0.5 s, on the ground: the "
                         "errors are those built up since):"))
        blocks.append(_table(["axis", "RMSE [m]", "mean |error| [m]", "max |error| [m]",
                              "origin offset removed [m]", "samples"],
                             [[ax, d.rmse_m, d.mean_abs_m, d.max_abs_m, d.offset_m, d.samples]
                              for ax, d in an.position_estimation.items()]))
    if an.lockstep:
        blocks.append(_p("Lockstep with PX4:"))
        blocks.append(_table(["quantity", "value"],
                             [[k, v] for k, v in an.lockstep.to_dict().items()]))
    return blocks


def _messages(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    if not log.messages:
        return [_h2("8. Logged messages"), _p("None.", muted=True)]
    rows = [[f"{t:.3f}", lvl, txt] for t, lvl, txt in log.messages[:500]]
    return [_h2("8. Logged messages"), _table(["t [s]", "level", "message"], rows, left=3)]


def _topics(log: FlightLog, an: Analysis, figs: _Figures) -> list[Block]:
    blocks = [_h2("9. Topics and parameters"),
              {"details": f"{len(log.topics)} topics/messages",
               **_table(["topic", "count", "rate [Hz]"],
                        [[ti.name, ti.count, ti.rate_hz] for ti in log.topics])}]
    if log.parameters:
        blocks.append({"details": f"{len(log.parameters)} parameters",
                       **_table(["name", "value"], [[k, v] for k, v in
                                                    sorted(log.parameters.items())])})
    return blocks


#: the report's sections in order, each (log, analysis, figures) -> page blocks
_SECTIONS: tuple[Callable[[FlightLog, Analysis, _Figures], list[Block]], ...] = (
    _head, _segments, _attitude, _steps, _rates, _actuators, _carriers, _vibration,
    _simulation, _messages, _topics)


def render_report(log: FlightLog, an: Analysis, plots: bool = True,
                  images: list[str] | None = None) -> str:
    """The HTML text of one log's report (one section per analysis); ``images`` are the
    names of PNG figures written beside it, linked at the end."""
    from tiltquad_px4.pages import render_page

    figs = _Figures(plots, an.duration_s)
    blocks = [b for section in _SECTIONS for b in section(log, an, figs)]
    if images:
        blocks += [_h2("Figures for print (PNG)"), *({"image": n} for n in images)]
    return render_page("base.html", {
        "title": f"Flight log report: {log.path.name}", "blocks": blocks,
        "figures": figs.built, "footer": "Generated by tiltquad-px4 log report."})


def warm_up(tlogs: bool = False, plots: bool = True) -> None:
    """Import the heavy libraries once (before forking batch workers, so they share them)."""
    import pyulog  # noqa: F401

    if plots:
        from tiltquad_px4.pages.render import preload

        preload()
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
               attitude: str = "estimate", png: bool = False) -> dict[str, Any]:
    """Read, analyse and write ``out_dir/report.html`` and ``out_dir/metrics.json`` (and,
    with ``png``, PNG figures for print beside them).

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
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        images: list[str] = []
        if png:
            from tiltquad_px4.logs.plots import write_pngs

            images = [p.name for p in write_pngs(log, an, out_dir)]
        text = render_report(log, an, plots=plots, images=images)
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
    from tiltquad_px4.pages import render_page

    head = ["log", "format", "duration [s]", "roll RMSE [deg]", "pitch RMSE [deg]",
            "yaw RMSE [deg]", "outputs", "max saturation", "steps", "status"]
    body = []
    for r in rows:
        name = {"href": links[r["log"]], "text": r["log"]} if r["log"] in links else r["log"]
        if r.get("error"):
            body.append([name, f"error: {r['error']}"])
            continue
        body.append([name, r["format"], r["duration_s"], r["roll_rmse_deg"],
                     r["pitch_rmse_deg"], r["yaw_rmse_deg"], r["outputs"],
                     r["max_saturation"], r["steps"], r["status"]])
    return render_page("base.html", {
        "title": "Flight logs compared", "blocks": [_table(head, body)],
        "footer": "Generated by tiltquad-px4 log report."})


def _window_start(an: Analysis) -> float:
    return an.window.intervals[0][0] if an.window.intervals else 0.0


def _compare_curves(names: list[str], logs: list[FlightLog], analyses: list[Analysis],
                    key: str, columns: list[str] | None = None) -> list[tuple]:
    """``(name, t from the window start, values)`` of signal ``key`` of each log (attitude in
    degrees with yaw unwrapped; outputs restricted to ``columns``)."""
    curves = []
    for nm, lg, an in zip(names, logs, analyses, strict=True):
        sig = lg.signals[key]
        if columns is None:
            v = np.degrees(sig.values.copy())
            v[:, 2] = np.degrees(np.unwrap(sig.values[:, 2]))
        else:
            idx = [next(o.index for o in lg.outputs if o.name == c) for c in columns]
            v = sig.values[:, idx]
        curves.append((nm, sig.t - _window_start(an), v))
    return curves


def render_compare(logs: list[FlightLog], analyses: list[Analysis], rows: list[dict[str, Any]],
                   plots: bool = True) -> str:
    """HTML page comparing two logs: the metric table and overlays of attitude and of the
    outputs both logs have, each log's time counted from the start of its analysis window."""
    from tiltquad_px4.logs.report_figures import overlay_figure
    from tiltquad_px4.pages import render_page

    names = [f"{tag}: {lg.path.name}" for tag, lg in zip("AB", logs, strict=True)]
    blocks: list[Block] = []
    for nm, an in zip(names, analyses, strict=True):
        blocks += [_p(nm), integrity_banner(an.integrity)]
    blocks.append(_table(["metric", "A", "B", "B - A"],
                         [[r["metric"], r["a"], r["b"], r["difference"]] for r in rows]))
    figs = _Figures(plots, 1.0)
    if all(lg.has("attitude") for lg in logs):
        blocks += [_h2("Attitude"), *figs.add(
            "attitude", overlay_figure, _compare_curves(names, logs, analyses, "attitude"),
            AXES, "deg")]
    common = [o.name for o in logs[0].outputs if o.name in {x.name for x in logs[1].outputs}]
    if common:
        blocks += [_h2("Actuator outputs"), *figs.add(
            "outputs", overlay_figure,
            _compare_curves(names, logs, analyses, "outputs", common[:4]), tuple(common[:4]),
            "us")]
    return render_page("base.html", {
        "title": "Flight logs compared", "blocks": blocks, "figures": figs.built,
        "footer": "Generated by tiltquad-px4 log compare."})
