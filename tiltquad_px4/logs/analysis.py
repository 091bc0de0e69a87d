"""Analyses of a :class:`~tiltquad_px4.logs.flightlog.FlightLog` into JSON-ready metrics.

Segmentation (armed, in air, flight modes), attitude and rate tracking and step responses
(with the shared :mod:`tiltquad_px4.sim.metrics`), actuator statistics, saturation, imbalance of
opposite motors, correlations with the axis commands and the actuators that carry each axis,
and the vibration spectrum of the gyro and accelerometer.

Analysis window: the armed time (the whole log when it holds no arming state), cut at the
time where good data ends when the file is damaged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tiltquad_px4.logs.flightlog import FlightLog, Signal
from tiltquad_px4.sim import metrics as mt

AXES = ("roll", "pitch", "yaw")
RATE_AXES = ("p", "q", "r")
#: smallest attitude setpoint change counted as a step, deg
STEP_MIN_DEG = {"roll": 3.0, "pitch": 3.0, "yaw": 10.0}
#: PX4 vehicle_status.nav_state names
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER",
              5: "AUTO_RTL", 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD",
              15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND", 19: "AUTO_FOLLOW_TARGET",
              20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF"}
#: a lag is reported only where setpoint and estimate correlate at least this well
LAG_MIN_CORRELATION = 0.5
#: tolerance of "at the limit", us
SATURATION_TOL_US = 1.0


@dataclass
class Analysis:
    """Everything a report shows: JSON metrics plus the arrays the plots need."""

    metrics: dict[str, Any]
    window: list[tuple[float, float]]
    series: dict[str, Any] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)


def _intervals(sig: Signal | None, t_end: float, t_start: float = 0.0) -> list[tuple[float, float]]:
    """Intervals where a 0/1 step signal is 1 (each sample holds until the next)."""
    if sig is None or len(sig) == 0:
        return []
    t = sig.t
    v = sig.values.ravel() > 0.5
    out: list[tuple[float, float]] = []
    start = None
    for i in range(t.size):
        if v[i] and start is None:
            start = max(float(t[i]), t_start)
        elif not v[i] and start is not None:
            out.append((start, float(t[i])))
            start = None
    if start is not None:
        out.append((start, max(t_end, start)))
    return out


def _mask(t: np.ndarray, window: list[tuple[float, float]]) -> np.ndarray:
    m = np.zeros(t.shape, dtype=bool)
    for a, b in window:
        m |= (t >= a) & (t <= b)
    return m


def _zoh(t_src: np.ndarray, x_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Zero-order hold: the last source sample at or before each destination time."""
    idx = np.searchsorted(t_src, t_dst, side="right") - 1
    out = np.full(t_dst.shape + x_src.shape[1:], np.nan)
    ok = idx >= 0
    out[ok] = x_src[idx[ok]]
    return out


def segmentation(log: FlightLog) -> dict[str, Any]:
    """Armed and in-air intervals and flight-mode segments, in s."""
    t_end = log.duration_s
    armed = _intervals(log.signals.get("armed"), t_end)
    in_air = _intervals(log.signals.get("in_air"), t_end)
    modes: list[dict[str, Any]] = []
    ns = log.signals.get("nav_state")
    if ns is not None and len(ns):
        vals = ns.values.ravel()
        for i in range(vals.size):
            if i and vals[i] == vals[i - 1]:
                continue
            name = log.mode_names.get(float(vals[i])) if log.mode_names else None
            if name is None:
                name = NAV_STATES.get(int(vals[i]), f"nav_state {int(vals[i])}") \
                    if log.format == "ulog" else f"mode {int(vals[i])}"
            if modes:
                modes[-1]["end_s"] = float(ns.t[i])
            modes.append({"mode": name, "start_s": float(ns.t[i]), "end_s": float(t_end)})
    return {
        "armed": [[a, b] for a, b in armed],
        "in_air": [[a, b] for a, b in in_air],
        "modes": modes,
        "armed_s": float(sum(b - a for a, b in armed)),
        "in_air_s": float(sum(b - a for a, b in in_air)),
    }


def analysis_window(log: FlightLog, seg: dict[str, Any]) -> tuple[list[tuple[float, float]], str]:
    """The armed intervals (or the whole log), cut where good data ends."""
    if "armed" in log.signals and seg["armed"]:
        win = [(a, b) for a, b in seg["armed"]]
        kind = "armed"
    else:
        start = min((float(s.t[0]) for s in log.signals.values() if len(s)), default=0.0)
        win = [(min(start, 0.0), float(log.duration_s))]
        kind = "all" if "armed" not in log.signals else "all (never armed)"
    g = log.integrity.good_until_s
    if math.isfinite(g):
        win = [(a, min(b, g)) for a, b in win if a < g]
    return win, kind


def _tracking(log: FlightLog, est: str, sp: str, axes_est: tuple[str, ...],
              axes_sp: tuple[str, ...], window, series: dict, key: str) -> dict[str, Any]:
    """Tracking of ``est`` against ``sp`` per axis, in degrees (or deg/s)."""
    out: dict[str, Any] = {}
    e, s = log.signals[est], log.signals[sp]
    t = e.t
    inside = _mask(t, window) & (t >= s.t[0]) & (t <= s.t[-1] if s.t.size else False)
    series[key] = {"t": t, "est": e.values, "sp_t": s.t, "sp": s.values}
    for ae, asp, name in zip(axes_est, axes_sp, AXES, strict=True):
        ref = _zoh(s.t, s.column(asp), t)
        meas = e.column(ae)
        ok = inside & np.isfinite(ref) & np.isfinite(meas)
        if ok.sum() < 3:
            out[name] = {"rmse_deg": None, "max_abs_error_deg": None, "mean_abs_error_deg": None,
                         "lag_s": None, "samples": int(ok.sum())}
            continue
        angle = name == "yaw" and key == "attitude"
        m = mt.tracking_metrics(t[ok], ref[ok], meas[ok], angle=angle, max_lag_s=1.0,
                                min_correlation=LAG_MIN_CORRELATION)
        deg = 180.0 / math.pi
        out[name] = {"rmse_deg": m.rmse * deg, "max_abs_error_deg": m.max_abs * deg,
                     "mean_abs_error_deg": m.mean_abs * deg,
                     "lag_s": None if math.isnan(m.lag_s) else m.lag_s, "samples": m.n}
    return out


def _steps(log: FlightLog, window) -> list[dict[str, Any]]:
    """Steps in the attitude setpoint and the estimate's response to each."""
    out: list[dict[str, Any]] = []
    if not log.has("attitude", "attitude_setpoint"):
        return out
    e, s = log.signals["attitude"], log.signals["attitude_setpoint"]
    deg = 180.0 / math.pi
    found: list[tuple[str, mt.Step]] = []
    for ax in AXES:
        ts, xs = s.t, s.column(ax)
        keep = _mask(ts, window) & np.isfinite(xs)
        if keep.sum() < 3:
            continue
        steps = mt.detect_steps(ts[keep], xs[keep], min_step=math.radians(STEP_MIN_DEG[ax]),
                                max_transition_s=0.3, min_hold_s=0.5, hold_tolerance=0.1,
                                angle=ax == "yaw")
        found.extend((ax, st) for st in steps)
    starts = sorted(st.t_s for _, st in found)
    for ax, st in found:
        # a step's window ends at the next step of any axis (or the end of its own hold)
        later = [t for t in starts if t > st.t_s]
        t_end = min(st.t_end_s, later[0]) if later else st.t_end_s
        st = mt.Step(st.t_s, t_end, st.initial, st.final)
        r = mt.step_response(e.t, e.column(ax), st.t_s, st.initial, st.final,
                             t_end=st.t_end_s, angle=ax == "yaw")
        d = r.to_dict(ax)
        for k in ("initial", "reference", "steady_state_error"):
            if d[k] is not None:
                d[k] = float(d[k]) * deg
        d["unit"] = "deg"
        d["window_end_s"] = st.t_end_s
        out.append(d)
    out.sort(key=lambda d: d["t_step_s"])
    return out


def output_limits(log: FlightLog, instance: int, channel: int) -> tuple[float, float, str]:
    """Lower and upper PWM limit of an output channel and where they come from."""
    p = log.parameters

    def get(*names: str) -> float | None:
        for n in names:
            v = p.get(n)
            if v is not None and float(v) > 0:
                return float(v)
        return None

    if log.format == "mcap":
        try:
            from tiltquad_px4.model.vehicle import load_vehicle

            v = load_vehicle("aliv3")
            idx = channel - 1
            if idx < v.n_motors:
                mot = v.rotors[idx].motor
                return float(mot.pwm_min), float(mot.pwm_max), "vehicle aliv3 motor limits"
            sv = v.servos[idx - v.n_motors]
            return float(sv.pwm_min), float(sv.pwm_max), "vehicle aliv3 servo limits"
        except Exception:  # model not available or channel out of range
            return 1000.0, 2000.0, "default 1000-2000 us"
    if log.format == "tlog":
        lo, hi = get(f"SERVO{channel}_MIN"), get(f"SERVO{channel}_MAX")
        if lo is None:
            lo, hi = get("PWM_MIN", f"PWM_MAIN_MIN{channel}"), get("PWM_MAX",
                                                                  f"PWM_MAIN_MAX{channel}")
        src = f"SERVO{channel}_MIN/MAX" if f"SERVO{channel}_MIN" in p else "parameters"
    else:
        grp = "MAIN" if instance == 0 else "AUX"
        lo = get(f"PWM_{grp}_MIN{channel}", f"PWM_{grp}_MIN", "PWM_MIN")
        hi = get(f"PWM_{grp}_MAX{channel}", f"PWM_{grp}_MAX", "PWM_MAX")
        src = f"PWM_{grp}_MIN/MAX parameters"
    if lo is None or hi is None or hi <= lo:
        return 1000.0, 2000.0, "default 1000-2000 us"
    return lo, hi, src


def _actuators(log: FlightLog, window, kind: str, series: dict) -> list[dict[str, Any]]:
    if not log.has("outputs"):
        return []
    o = log.signals["outputs"]
    inside = _mask(o.t, window)
    series["outputs"] = {"t": o.t, "v": o.values, "names": o.columns}
    out = []
    for ch in log.outputs:
        v = o.values[inside, ch.index]
        v = v[np.isfinite(v)]
        lo, hi, src = output_limits(log, ch.instance, ch.channel)
        if v.size == 0:
            stats = dict(min_us=None, mean_us=None, max_us=None, std_us=None,
                         saturation_fraction=None, lower_fraction=None, upper_fraction=None)
        else:
            low = float(np.mean(v <= lo + SATURATION_TOL_US))
            up = float(np.mean(v >= hi - SATURATION_TOL_US))
            stats = dict(min_us=float(v.min()), mean_us=float(v.mean()), max_us=float(v.max()),
                         std_us=float(v.std()), saturation_fraction=low + up,
                         lower_fraction=low, upper_fraction=up)
        out.append({"index": ch.index, "name": ch.name, "instance": ch.instance,
                    "channel": ch.channel, **stats, "samples": int(v.size),
                    "limits_us": [lo, hi], "limits_source": src, "window": kind})
    return out


def _motor_pairs(log: FlightLog) -> list[tuple[int, int]]:
    """Opposite motor pairs: tilt-quad "+" (1, 3) and (2, 4); PX4 quad-x (1, 2) and (3, 4)."""
    n = len(log.outputs)
    if n < 4:
        return []
    if log.tiltquad:
        return [(0, 2), (1, 3)]
    if log.vehicle_type == "quadrotor":
        return [(0, 1), (2, 3)]
    return []


def _imbalance(actuators: list[dict[str, Any]], pairs) -> list[dict[str, Any]]:
    out = []
    for a, b in pairs:
        ma, mb = actuators[a]["mean_us"], actuators[b]["mean_us"]
        if ma is None or mb is None:
            continue
        lo_a = actuators[a]["limits_us"][0]
        span = 0.5 * (ma + mb) - lo_a
        out.append({"pair": [actuators[a]["name"], actuators[b]["name"]],
                    "mean_difference_us": ma - mb,
                    "relative_pct": 100.0 * (ma - mb) / span if span > 0 else None})
    return out


def _commands(log: FlightLog) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    cmds: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if log.has("rates_setpoint"):
        s = log.signals["rates_setpoint"]
        for ax, c in zip(AXES, RATE_AXES, strict=True):
            cmds[f"{ax}_rate_sp"] = (s.t, s.column(c))
    if log.has("torque_setpoint"):
        s = log.signals["torque_setpoint"]
        for ax in AXES:
            cmds[f"{ax}_torque_sp"] = (s.t, s.column(ax))
    if log.has("thrust_setpoint"):
        s = log.signals["thrust_setpoint"]
        cmds["thrust_sp"] = (s.t, s.values.ravel())
    if not cmds and log.has("rates"):
        # no command recorded (e.g. a simulation recording): the measured body rates
        s = log.signals["rates"]
        for ax, c in zip(AXES, RATE_AXES, strict=True):
            cmds[f"{ax}_rate"] = (s.t, s.column(c))
    return cmds


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 5:
        return None
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = math.sqrt(float(np.dot(a, a) * np.dot(b, b)))
    return float(np.dot(a, b) / den) if den > 0 else None


def _correlations(log: FlightLog, window) -> tuple[dict[str, dict[str, float | None]],
                                                   dict[str, list[dict[str, Any]]]]:
    """Correlation of each output with each command; the actuators carrying each axis."""
    if not log.has("outputs"):
        return {}, {}
    cmds = _commands(log)
    if not cmds:
        return {}, {}
    o = log.signals["outputs"]
    inside = _mask(o.t, window)
    t = o.t[inside]
    corr: dict[str, dict[str, float | None]] = {}
    for ch in log.outputs:
        v = o.values[inside, ch.index]
        corr[ch.name] = {k: _pearson(v, np.interp(t, tc, xc, left=np.nan, right=np.nan))
                         for k, (tc, xc) in cmds.items()}
    carriers: dict[str, list[dict[str, Any]]] = {}
    for ax in (*AXES, "thrust"):
        keys = [f"{ax}_torque_sp", f"{ax}_rate_sp", f"{ax}_rate"] if ax != "thrust" \
            else ["thrust_sp"]
        key = next((k for k in keys if k in cmds), None)
        if key is None:
            continue
        rows = [{"name": nm, "correlation": c[key]} for nm, c in corr.items()
                if c.get(key) is not None and abs(c[key]) >= 0.5]
        rows.sort(key=lambda r: -abs(r["correlation"]))
        carriers[ax] = rows
    return corr, carriers


def _spectrum(log: FlightLog, window, series: dict) -> dict[str, Any]:
    """Welch PSD of gyro and accelerometer (mean removed) over the window."""
    from scipy.signal import welch

    out: dict[str, Any] = {}
    for name, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        if not log.has(name):
            continue
        s = log.signals[name]
        inside = _mask(s.t, window)
        t = s.t[inside]
        if t.size < 64:
            continue
        d = np.diff(t)
        d = d[d > 0]
        if d.size == 0:
            continue
        dt = float(np.median(d))
        fs = 1.0 / dt
        if fs < 10:
            out[name] = {"skipped": f"sample rate {fs:.1f} Hz too low for a spectrum"}
            continue
        grid = np.arange(t[0], t[-1], dt)
        # resample on a uniform grid per window piece (gaps are bridged linearly)
        x = np.column_stack([np.interp(grid, t, s.values[inside, k]) for k in range(3)])
        nper = int(min(1024, max(64, 2 ** int(math.log2(max(grid.size // 8, 64))))))
        f, p = welch(x - x.mean(axis=0), fs=fs, nperseg=min(nper, grid.size), axis=0)
        peaks = {}
        for k, ax in enumerate(("x", "y", "z")):
            band = f > 2.0
            if band.any():
                i = int(np.argmax(np.where(band, p[:, k], -1)))
                # RMS from the PSD (trapezoid rule; np.trapezoid needs numpy 2)
                area = float(np.sum(0.5 * (p[1:, k] + p[:-1, k]) * np.diff(f)))
                peaks[ax] = {"peak_hz": float(f[i]), "rms": float(np.sqrt(area))}
        out[name] = {"sample_rate_hz": fs, "unit": unit, "axes": peaks}
        series[f"psd_{name}"] = {"f": f, "p": p, "unit": unit}
    return out


def analyse(log: FlightLog) -> Analysis:
    """All analyses of a log; what cannot be done is listed in ``missing``."""
    seg = segmentation(log)
    window, kind = analysis_window(log, seg)
    series: dict[str, Any] = {"segments": seg}
    missing: list[str] = []
    m: dict[str, Any] = {
        "file": str(log.path),
        "format": log.format,
        "software": log.software,
        "vehicle_type": log.vehicle_type,
        "airframe": log.airframe,
        "duration_s": float(log.duration_s),
        "integrity": {"ok": log.integrity.ok, "truncated": log.integrity.truncated,
                      "corrupt": log.integrity.corrupt,
                      "good_until_s": None if math.isnan(log.integrity.good_until_s)
                      else float(log.integrity.good_until_s),
                      "notes": list(log.integrity.notes)},
        "segments": seg,
        "window": {"kind": kind, "intervals": [[a, b] for a, b in window],
                   "duration_s": float(sum(b - a for a, b in window))},
    }
    if log.has("attitude", "attitude_setpoint"):
        m["attitude"] = _tracking(log, "attitude", "attitude_setpoint", AXES, AXES, window,
                                  series, "attitude")
    else:
        m["attitude"] = {}
        missing.append("attitude tracking: needs " + " and ".join(
            n for n in ("attitude", "attitude_setpoint") if not log.has(n)))
    if log.has("rates", "rates_setpoint"):
        rt = _tracking(log, "rates", "rates_setpoint", RATE_AXES, RATE_AXES, window, series,
                       "rates")
        m["rates"] = {ax: {k.replace("_deg", "_deg_s"): v for k, v in d.items()}
                      for ax, d in rt.items()}
    else:
        m["rates"] = {}
        missing.append("rate tracking: needs " + " and ".join(
            n for n in ("rates", "rates_setpoint") if not log.has(n)))
    m["steps"] = _steps(log, window)
    acts = _actuators(log, window, kind, series)
    m["actuators"] = acts
    if not acts:
        missing.append("actuator outputs (actuator_outputs / SERVO_OUTPUT_RAW / /actuators/pwm)")
    m["imbalance"] = _imbalance(acts, _motor_pairs(log)) if acts else []
    corr, carriers = _correlations(log, window)
    m["correlations"] = corr
    m["axis_actuators"] = carriers
    m["vibration"] = _spectrum(log, window, series)
    if not m["vibration"]:
        missing.append("vibration spectrum: no gyro/accelerometer data")
    m["estimation"] = _estimation(log, window)
    m["position_estimation"] = _position_estimation(log, window)
    m["lockstep"] = _lockstep(log)
    m["missing"] = missing
    return Analysis(metrics=m, window=window, series=series, missing=missing)


def _estimation(log: FlightLog, window) -> dict[str, Any]:
    """Estimate against the simulation's truth, per angle in degrees (recordings only)."""
    if not log.has("attitude", "truth_attitude"):
        return {}
    e, tr = log.signals["attitude"], log.signals["truth_attitude"]
    if e.source == tr.source:
        return {}
    out: dict[str, Any] = {}
    inside = _mask(e.t, window)
    deg = 180.0 / math.pi
    for ax in AXES:
        ref = mt.resample(tr.t, tr.column(ax), e.t, angle=ax == "yaw")
        err = mt.tracking_error(ref[inside], e.column(ax)[inside], angle=ax == "yaw")
        st = mt.error_stats(err)
        out[ax] = {"rmse_deg": st.rmse * deg, "mean_abs_deg": st.mean_abs * deg,
                   "max_abs_deg": st.max_abs * deg, "samples": st.n}
    return out


#: how long after the window's start the two position frames are aligned (on the ground)
POSITION_ALIGN_S = 0.5


def _position_estimation(log: FlightLog, window) -> dict[str, Any]:
    """Position estimate against the simulation's truth, per NED axis in m (simulations only).

    A PX4 log's estimate and truth have different origins (the EKF's against the simulator's
    reference point), so the mean difference over the first ``POSITION_ALIGN_S`` of the window
    (armed, still on the ground) is removed and reported as ``offset_m``: the errors are those
    accumulated since then, e.g. a height estimate that runs off in the climb.
    """
    if not log.has("position", "truth_position"):
        return {}
    e, tr = log.signals["position"], log.signals["truth_position"]
    if e.source == tr.source or not len(tr):
        return {}
    inside = _mask(e.t, window) & (e.t >= tr.t[0]) & (e.t <= tr.t[-1])
    if not inside.any():
        return {}
    t0 = float(e.t[inside][0])
    align = inside & (e.t <= t0 + POSITION_ALIGN_S)
    out: dict[str, Any] = {}
    for ax in ("x", "y", "z"):
        diff = e.column(ax) - mt.resample(tr.t, tr.column(ax), e.t)
        d0 = diff[align]
        d0 = d0[np.isfinite(d0)]
        if not d0.size:
            continue
        offset = float(d0.mean())
        st = mt.error_stats(diff[inside] - offset)
        out[ax] = {"rmse_m": st.rmse, "mean_abs_m": st.mean_abs, "max_abs_m": st.max_abs,
                   "offset_m": offset, "samples": st.n}
    return out


def _lockstep(log: FlightLog) -> dict[str, Any]:
    """Lockstep statistics of a bridge run: steps, simulated time, waiting for PX4."""
    if not log.has("lockstep"):
        return {}
    s = log.signals["lockstep"]
    out: dict[str, Any] = {"messages": len(s)}
    if "step" in s.columns:
        out["steps"] = float(np.nanmax(s.column("step")))
    if "sim_time_us" in s.columns:
        out["sim_time_s"] = float(np.nanmax(s.column("sim_time_us"))) / 1e6
    if "wall_wait_s" in s.columns:
        w = s.column("wall_wait_s")
        w = w[np.isfinite(w)]
        if w.size:
            out.update(wall_wait_mean_s=float(w.mean()), wall_wait_max_s=float(w.max()),
                       wall_wait_total_s=float(w.sum()))
    if "replies" in s.columns:                  # PX4's replies so far: the last count
        out["replies"] = float(np.nanmax(s.column("replies")))
    return out
