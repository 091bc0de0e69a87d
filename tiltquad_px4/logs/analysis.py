"""Analyses of a :class:`~tiltquad_px4.logs.flightlog.FlightLog` into the typed results of
:mod:`tiltquad_px4.logs.results` (whose ``Analysis.to_dict`` is the JSON form).

Segmentation (armed, in air, flight modes), attitude and rate tracking and step responses
(with the shared :mod:`tiltquad_px4.sim.metrics`), actuator statistics, saturation, imbalance of
opposite motors, correlations with the axis commands and the actuators that carry each axis,
and the vibration spectrum of the gyro and accelerometer.

Analysis window: the armed time (the whole log when it holds no arming state), cut at the
time where good data ends when the file is damaged.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tiltquad_px4.logs.effectiveness import output_effectiveness
from tiltquad_px4.logs.flightlog import FlightLog, OutputChannel, Signal
from tiltquad_px4.logs.results import (
    ActuatorStats,
    Analysis,
    AnalysisWindow,
    AngleError,
    AxisCarrier,
    AxisTracking,
    Correlations,
    Lockstep,
    ModeSegment,
    MotorImbalance,
    PositionError,
    Segments,
    SensorSpectrum,
    SpectrumPeak,
    StepResult,
)
from tiltquad_px4.logs.spectrum import welch_psd
from tiltquad_px4.sim import metrics as mt

__all__ = ["AXES", "LAG_MIN_CORRELATION", "MIN_EFFECTIVENESS_SHARE", "NAV_STATES",
           "POSITION_ALIGN_S", "PWM_SIM_LIMITS_US", "RATE_AXES", "SATURATION_TOL_US",
           "STEP_MIN_DEG", "UNUSED_SPAN_US", "Analysis", "analyse", "analysis_window",
           "disarmed_value", "mode_name", "output_limits", "segmentation"]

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


def mode_name(log: FlightLog, value: float) -> str:
    """A flight mode's name: the log's own, else PX4's nav_state names (ULog)."""
    name = log.mode_names.get(float(value)) if log.mode_names else None
    if name is None:
        name = NAV_STATES.get(int(value), f"nav_state {int(value)}") \
            if log.format == "ulog" else f"mode {int(value)}"
    return name


def segmentation(log: FlightLog) -> Segments:
    """Armed and in-air intervals and flight-mode segments, in s."""
    t_end = log.duration_s
    modes: list[ModeSegment] = []
    ns = log.signals.get("nav_state")
    if ns is not None and len(ns):
        vals = ns.values.ravel()
        for i in range(vals.size):
            if i and vals[i] == vals[i - 1]:
                continue
            if modes:
                modes[-1].end_s = float(ns.t[i])
            modes.append(ModeSegment(mode_name(log, vals[i]), float(ns.t[i]), float(t_end)))
    return Segments(armed=_intervals(log.signals.get("armed"), t_end),
                    in_air=_intervals(log.signals.get("in_air"), t_end), modes=modes)


def analysis_window(log: FlightLog, seg: Segments) -> AnalysisWindow:
    """The armed intervals (or the whole log), within the log's own span from 0 to its
    duration (a topic's stray sample before the log's start or after its end does not stretch
    it), cut where good data ends and with the unreadable regions of a damaged file left out.
    """
    t_end = float(log.duration_s)
    if "armed" in log.signals and seg.armed:
        win = [(max(a, 0.0), min(b, t_end)) for a, b in seg.armed]
        kind = "armed"
    else:
        win = [(0.0, t_end)]
        kind = "all" if "armed" not in log.signals else "all (never armed)"
    g = log.integrity.good_until_s
    if math.isfinite(g):
        win = [(a, min(b, g)) for a, b in win if a < g]
    for gap_a, gap_b in log.integrity.gaps:
        win = [piece for a, b in win for piece in ((a, min(b, gap_a)), (max(a, gap_b), b))]
    return AnalysisWindow(kind, [(a, b) for a, b in win if b > a])


#: radians to degrees
DEG = 180.0 / math.pi


def _transients(steps: list[StepResult], axis: str) -> list[tuple[float, float]]:
    """Settling intervals after the steps of one axis: from each step to its settling time,
    or to the end of its window when it never settles."""
    out = []
    for st in steps:
        if st.signal != axis or st.t_step_s is None:
            continue
        settle = st.settling_time_s
        end = st.t_step_s + settle if settle is not None and math.isfinite(settle) \
            else st.window_end_s
        out.append((st.t_step_s, end))
    return out


def _tracking(log: FlightLog, est: str, sp: str, axes: tuple[str, ...], window: AnalysisWindow,
              series: dict[str, Any], key: str, unit: str,
              steps: list[StepResult] | None = None) -> dict[str, AxisTracking]:
    """Tracking of ``est`` against ``sp`` per axis, in degrees (or deg/s); with ``steps``
    also the RMSE outside the settling time after each step of that axis."""
    out: dict[str, AxisTracking] = {}
    e, s = log.signals[est], log.signals[sp]
    t = e.t
    inside = _mask(t, window.intervals) & (t >= s.t[0]) & (t <= s.t[-1] if s.t.size else False)
    series[key] = {"t": t, "est": e.values, "sp_t": s.t, "sp": s.values}
    for ax, name in zip(axes, AXES, strict=True):
        ref = _zoh(s.t, s.column(ax), t)
        meas = e.column(ax)
        ok = inside & np.isfinite(ref) & np.isfinite(meas)
        if ok.sum() < 3:
            out[name] = AxisTracking(unit, None, None, None, None, int(ok.sum()))
            continue
        angle = name == "yaw" and key == "attitude"
        m = mt.tracking_metrics(t[ok], ref[ok], meas[ok], angle=angle, max_lag_s=1.0,
                                min_correlation=LAG_MIN_CORRELATION)
        res = AxisTracking(unit, m.rmse * DEG, m.max_abs * DEG, m.mean_abs * DEG,
                           None if math.isnan(m.lag_s) else m.lag_s, m.n)
        if steps is not None:
            settled = ok & ~_mask(t, _transients(steps, name))
            err = mt.tracking_error(ref[settled], meas[settled], angle=angle)
            res.rmse_settled = mt.error_stats(err).rmse * DEG if settled.sum() >= 3 else None
            res.samples_settled = int(settled.sum())
        out[name] = res
    return out


def _detect_steps(s: Signal, window: AnalysisWindow) -> list[tuple[str, mt.Step]]:
    """Steps of at least ``STEP_MIN_DEG`` in the attitude setpoint, per axis."""
    found: list[tuple[str, mt.Step]] = []
    for ax in AXES:
        ts, xs = s.t, s.column(ax)
        keep = _mask(ts, window.intervals) & np.isfinite(xs)
        if keep.sum() < 3:
            continue
        steps = mt.detect_steps(ts[keep], xs[keep], min_step=math.radians(STEP_MIN_DEG[ax]),
                                max_transition_s=0.3, min_hold_s=0.5, hold_tolerance=0.1,
                                angle=ax == "yaw")
        found.extend((ax, st) for st in steps)
    return found


def _end_error(e: Signal, ax: str, final: float, t_end: float) -> float | None:
    """Reference minus estimate at the last sample of a step's window, deg."""
    k = int(np.searchsorted(e.t, t_end, side="right")) - 1
    if k < 0 or not math.isfinite(e.column(ax)[k]):
        return None
    err = mt.tracking_error(np.array([final]), e.column(ax)[k:k + 1], angle=ax == "yaw")
    return float(err[0]) * DEG


def _steps(log: FlightLog, window: AnalysisWindow) -> list[StepResult]:
    """Steps in the attitude setpoint and the estimate's response to each."""
    if not log.has("attitude", "attitude_setpoint"):
        return []
    e = log.signals["attitude"]
    found = _detect_steps(log.signals["attitude_setpoint"], window)
    starts = sorted(st.t_s for _, st in found)
    out: list[StepResult] = []
    for ax, st in found:
        # a step's window ends at the next step of any axis (or the end of its own hold)
        later = [t for t in starts if t > st.t_s]
        t_end = min(st.t_end_s, later[0]) if later else st.t_end_s
        r = mt.step_response(e.t, e.column(ax), st.t_s, st.initial, st.final, t_end=t_end,
                             angle=ax == "yaw")
        d = r.to_dict(ax)
        for k in ("initial", "reference", "steady_state_error"):
            if d[k] is not None:
                d[k] = float(d[k]) * DEG
        out.append(StepResult(**d, unit="deg", window_end_s=t_end,
                              end_error=_end_error(e, ax, st.final, t_end)))
    out.sort(key=lambda d: d.t_step_s)
    return out


#: PX4's SITL output module pwm_out_sim: its fixed range and disarmed value, us
#: (src/modules/simulation/pwm_out_sim/PWMSim.hpp, PWM_SIM_PWM_MIN/MAX/DISARMED_MAGIC)
PWM_SIM_LIMITS_US = (1000.0, 2000.0, 900.0)


def _param(p: dict[str, Any], *names: str) -> float | None:
    """The first of the named parameters that is set (PX4 marks "unset" with -1 or 0)."""
    for n in names:
        v = p.get(n)
        if v is not None and not isinstance(v, str) and float(v) > 0:
            return float(v)
    return None


def output_limits(log: FlightLog, instance: int, channel: int) -> tuple[float, float, str]:
    """Lower and upper PWM limit of an output channel and where they come from.

    In this order: the limits a log exported by this package carries; the log's parameters
    (PX4 ``PWM_MAIN_MINn``/``MAXn`` of instance 0, ``PWM_AUX_*`` of instance 1, then the
    all-channel ``PWM_MAIN_MIN``/``PWM_MIN``; ArduPilot ``SERVOn_MIN``/``MAX``); a PX4 SITL
    log's pwm_out_sim range (``PWM_SIM_LIMITS_US``); the model's own limits for our
    recordings; else 1000-2000 us.
    """
    k = next((o.index for o in log.outputs
              if o.instance == instance and o.channel == channel), None)
    if k is not None and k in log.output_limits:
        return log.output_limits[k]
    p = log.parameters
    if log.format == "tlog":
        lo, hi = _param(p, f"SERVO{channel}_MIN"), _param(p, f"SERVO{channel}_MAX")
        if lo is None:
            lo = _param(p, "PWM_MIN", f"PWM_MAIN_MIN{channel}")
            hi = _param(p, "PWM_MAX", f"PWM_MAIN_MAX{channel}")
        src = f"SERVO{channel}_MIN/MAX" if f"SERVO{channel}_MIN" in p else "parameters"
    else:
        grp = "MAIN" if instance == 0 else "AUX"
        lo = _param(p, f"PWM_{grp}_MIN{channel}", f"PWM_{grp}_MIN", "PWM_MIN")
        hi = _param(p, f"PWM_{grp}_MAX{channel}", f"PWM_{grp}_MAX", "PWM_MAX")
        src = f"PWM_{grp}_MIN/MAX parameters"
    if lo is not None and hi is not None and hi > lo:
        return lo, hi, src
    if log.format == "ulog" and "SITL" in log.software:
        return PWM_SIM_LIMITS_US[0], PWM_SIM_LIMITS_US[1], "PX4 SITL pwm_out_sim range"
    if log.format == "mcap":
        return _model_limits(channel)
    return 1000.0, 2000.0, "default 1000-2000 us"


def _model_limits(channel: int) -> tuple[float, float, str]:
    """Limits of the model vehicle's motor or servo on a 1-based output channel."""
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


def disarmed_value(log: FlightLog, instance: int, channel: int) -> float | None:
    """The PWM an output holds when disarmed or unused, us: PX4 ``PWM_MAIN_DISn`` /
    ``PWM_AUX_DISn`` / ``PWM_DISARMED``, PX4 SITL's pwm_out_sim 900 us; None when unknown."""
    k = next((o.index for o in log.outputs
              if o.instance == instance and o.channel == channel), None)
    if k is not None and k in log.output_limits:
        return log.output_disarmed.get(k)
    grp = "MAIN" if instance == 0 else "AUX"
    v = _param(log.parameters, f"PWM_{grp}_DIS{channel}", f"PWM_{grp}_DISARM", "PWM_DISARMED")
    if v is None and log.format == "ulog" and "SITL" in log.software:
        v = PWM_SIM_LIMITS_US[2]
    return v


def _saturation(sat: np.ndarray, lo: float, hi: float,
                disarmed: float | None) -> tuple[float | None, ...]:
    """Saturated, lower and upper fraction of the in-air samples ``sat``, the idle ones left
    out: samples at a disarmed value outside the range, and an output that sat still at its
    lower limit (one that was not driven: e.g. a VTOL's pusher in hover)."""
    tol = SATURATION_TOL_US
    if disarmed is not None and not lo - tol <= disarmed <= hi + tol:
        sat = sat[np.abs(sat - disarmed) > tol]
    if sat.size == 0:
        return (None,) * 3
    if float(sat.max() - sat.min()) <= UNUSED_SPAN_US and float(sat.max()) <= lo + tol:
        return (0.0, 0.0, 0.0)
    low = float(np.mean(sat <= lo + tol))
    up = float(np.mean(sat >= hi - tol))
    return (low + up, low, up)


def _actuator_stats(log: FlightLog, ch: OutputChannel, v: np.ndarray, sat: np.ndarray,
                    kind: str) -> ActuatorStats:
    """Statistics of one output's finite samples ``v`` over the window and its saturation
    over the finite samples ``sat`` in the air."""
    lo, hi, src = output_limits(log, ch.instance, ch.channel)
    stats: tuple[float | None, ...] = (None,) * 4 if v.size == 0 else (
        float(v.min()), float(v.mean()), float(v.max()), float(v.std()))
    fractions = _saturation(sat, lo, hi, disarmed_value(log, ch.instance, ch.channel))
    return ActuatorStats(ch.index, ch.name, ch.instance, ch.channel, *stats, *fractions,
                         samples=int(v.size), limits_us=(lo, hi), limits_source=src,
                         window=kind, saturation_samples=int(sat.size))


def _actuators(log: FlightLog, window: AnalysisWindow, in_air: list[tuple[float, float]],
               series: dict[str, Any]) -> list[ActuatorStats]:
    """Output statistics over the window; saturation over the time in the air within it
    (the whole window when the log has no landed/in-air state)."""
    if not log.has("outputs"):
        return []
    o = log.signals["outputs"]
    inside = _mask(o.t, window.intervals)
    flying = inside & _mask(o.t, in_air) if log.has("in_air") else inside
    series["outputs"] = {"t": o.t, "v": o.values, "names": o.columns}
    out = []
    for ch in log.outputs:
        v = o.values[:, ch.index]
        w, f = v[inside], v[flying]
        out.append(_actuator_stats(log, ch, w[np.isfinite(w)], f[np.isfinite(f)],
                                   window.kind))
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


def _imbalance(actuators: list[ActuatorStats],
               pairs: list[tuple[int, int]]) -> list[MotorImbalance]:
    out = []
    for a, b in pairs:
        ma, mb = actuators[a].mean_us, actuators[b].mean_us
        if ma is None or mb is None:
            continue
        span = 0.5 * (ma + mb) - actuators[a].limits_us[0]
        out.append(MotorImbalance((actuators[a].name, actuators[b].name), ma - mb,
                                  100.0 * (ma - mb) / span if span > 0 else None))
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


#: an output whose samples in the air span at most this is "unused" (did not move), us
UNUSED_SPAN_US = 4.0


def _residual(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``x`` less its least-squares fit ``a z + b`` (NaN where either is not finite)."""
    ok = np.isfinite(x) & np.isfinite(z)
    out = np.full(x.shape, np.nan)
    if ok.sum() < 5:
        return out
    basis = np.column_stack([z[ok], np.ones(int(ok.sum()))])
    coef, *_ = np.linalg.lstsq(basis, x[ok], rcond=None)
    out[ok] = x[ok] - basis @ coef
    return out


def _axis_correlations(v: np.ndarray, cmds: dict[str, np.ndarray],
                       thrust: np.ndarray | None) -> dict[str, float | None]:
    """Correlation of one output with each axis command, the thrust command's share taken out
    of both first (partial correlation): the motors all follow the thrust, which hides the
    share of roll and pitch they carry."""
    if thrust is None:
        return {k: _pearson(v, c) for k, c in cmds.items()}
    vr = _residual(v, thrust)
    return {k: _pearson(v, c) if k == "thrust_sp" else _pearson(vr, _residual(c, thrust))
            for k, c in cmds.items()}


#: a motor whose effectiveness on an axis is below this share of the largest is no carrier
MIN_EFFECTIVENESS_SHARE = 0.05


def _carriers(corr: dict[str, dict[str, float | None]], cmds: dict[str, Any],
              eff: dict[str, dict[str, float]]) -> dict[str, list[AxisCarrier]]:
    """Per axis, the outputs correlating at least 0.5 with its command (torque setpoint,
    else rate setpoint, else measured rate), strongest first; where the log gives an
    output's effectiveness (``eff``), one with next to none on the axis is left out."""
    carriers: dict[str, list[AxisCarrier]] = {}
    for ax in (*AXES, "thrust"):
        keys = [f"{ax}_torque_sp", f"{ax}_rate_sp", f"{ax}_rate"] if ax != "thrust" \
            else ["thrust_sp"]
        key = next((k for k in keys if k in cmds), None)
        if key is None:
            continue
        top = max((abs(e[ax]) for e in eff.values()), default=0.0) if ax != "thrust" else 0.0
        rows = []
        for nm, c in corr.items():
            share = eff[nm][ax] if top > 0 and nm in eff else None
            if c.get(key) is None or abs(c[key]) < 0.5 or (
                    share is not None and abs(share) < MIN_EFFECTIVENESS_SHARE * top):
                continue
            rows.append(AxisCarrier(nm, c[key], share))
        rows.sort(key=lambda r: -abs(r.correlation))
        carriers[ax] = rows
    return carriers


def _correlations(log: FlightLog, window: AnalysisWindow,
                  in_air: list[tuple[float, float]]) -> Correlations:
    """Correlation of each output with each command over the window; the actuators carrying
    each axis by their motion in the air (thrust's share removed, see
    :func:`_axis_correlations`) and the log's own effectiveness where it has one (see
    :mod:`tiltquad_px4.logs.effectiveness`), leaving out the outputs that did not move there
    (``unused``: span of at most ``UNUSED_SPAN_US``)."""
    if not log.has("outputs"):
        return Correlations()
    cmds = _commands(log)
    if not cmds:
        return Correlations()
    o = log.signals["outputs"]
    inside = _mask(o.t, window.intervals)
    flying = inside & _mask(o.t, in_air) if log.has("in_air") else inside
    t, tf = o.t[inside], o.t[flying]

    def on(tt: np.ndarray) -> dict[str, np.ndarray]:
        return {k: np.interp(tt, tc, xc, left=np.nan, right=np.nan)
                for k, (tc, xc) in cmds.items()}

    c_win, c_air = on(t), on(tf)
    thrust = c_air.get("thrust_sp")
    corr: dict[str, dict[str, float | None]] = {}
    moving: dict[str, dict[str, float | None]] = {}
    unused: list[str] = []
    for ch in log.outputs:
        corr[ch.name] = {k: _pearson(o.values[inside, ch.index], c) for k, c in c_win.items()}
        v = o.values[flying, ch.index]
        fin = v[np.isfinite(v)]
        if fin.size and float(fin.max() - fin.min()) <= UNUSED_SPAN_US:
            unused.append(ch.name)
            continue
        moving[ch.name] = _axis_correlations(v, c_air, thrust)
    eff = output_effectiveness(log)
    return Correlations(corr, _carriers(moving, cmds, eff), unused, moving, eff)


def _sensor_spectrum(s: Signal, window: AnalysisWindow, unit: str,
                     ) -> tuple[SensorSpectrum, dict[str, Any]] | None:
    """Welch PSD of one 3-axis sensor (mean removed) over the window, resampled on a uniform
    grid (gaps bridged linearly); None when there are too few samples."""
    inside = _mask(s.t, window.intervals)
    t = s.t[inside]
    if t.size < 64:
        return None
    d = np.diff(t)
    d = d[d > 0]
    if d.size == 0:
        return None
    dt = float(np.median(d))
    fs = 1.0 / dt
    if fs < 10:
        return SensorSpectrum(skipped=f"sample rate {fs:.1f} Hz too low for a spectrum"), {}
    grid = np.arange(t[0], t[-1], dt)
    x = np.column_stack([np.interp(grid, t, s.values[inside, k]) for k in range(3)])
    nper = int(min(1024, max(64, 2 ** int(math.log2(max(grid.size // 8, 64))))))
    f, p = welch_psd(x - x.mean(axis=0), fs, min(nper, grid.size))
    peaks = {}
    band = f > 2.0
    for k, ax in enumerate(("x", "y", "z")):
        if band.any():
            i = int(np.argmax(np.where(band, p[:, k], -1)))
            # RMS from the PSD (trapezoid rule; np.trapezoid needs numpy 2)
            area = float(np.sum(0.5 * (p[1:, k] + p[:-1, k]) * np.diff(f)))
            peaks[ax] = SpectrumPeak(float(f[i]), float(np.sqrt(area)))
    return SensorSpectrum(fs, unit, peaks), {"f": f, "p": p, "unit": unit}


def _spectrum(log: FlightLog, window: AnalysisWindow,
              series: dict[str, Any]) -> dict[str, SensorSpectrum]:
    """Vibration spectra of the gyro and the accelerometer."""
    out: dict[str, SensorSpectrum] = {}
    for name, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        if not log.has(name):
            continue
        got = _sensor_spectrum(log.signals[name], window, unit)
        if got is None:
            continue
        out[name], psd = got
        if psd:
            series[f"psd_{name}"] = psd
    return out


def _needs(what: str, log: FlightLog, *names: str) -> str:
    return f"{what}: needs " + " and ".join(n for n in names if not log.has(n))


def _tracking_sections(an: Analysis, log: FlightLog) -> None:
    """Attitude and rate tracking (the attitude's also without the settling after the
    steps of ``an.steps``), or what they miss."""
    if log.has("attitude", "attitude_setpoint"):
        an.attitude = _tracking(log, "attitude", "attitude_setpoint", AXES, an.window,
                                an.series, "attitude", "deg", an.steps)
    else:
        an.missing.append(_needs("attitude tracking", log, "attitude", "attitude_setpoint"))
    if log.has("rates", "rates_setpoint"):
        an.rates = _tracking(log, "rates", "rates_setpoint", RATE_AXES, an.window, an.series,
                             "rates", "deg_s")
    else:
        an.missing.append(_needs("rate tracking", log, "rates", "rates_setpoint"))


def analyse(log: FlightLog) -> Analysis:
    """All analyses of a log; what cannot be done is listed in ``missing``."""
    seg = segmentation(log)
    an = Analysis(file=str(log.path), format=log.format, software=log.software,
                  vehicle_type=log.vehicle_type, airframe=log.airframe,
                  duration_s=float(log.duration_s), integrity=log.integrity, segments=seg,
                  window=analysis_window(log, seg))
    an.steps = _steps(log, an.window)
    _tracking_sections(an, log)
    an.actuators = _actuators(log, an.window, seg.in_air, an.series)
    if not an.actuators:
        an.missing.append("actuator outputs (actuator_outputs / SERVO_OUTPUT_RAW / "
                          "/actuators/pwm)")
    an.imbalance = _imbalance(an.actuators, _motor_pairs(log)) if an.actuators else []
    an.correlations = _correlations(log, an.window, seg.in_air)
    an.vibration = _spectrum(log, an.window, an.series)
    if not an.vibration:
        an.missing.append("vibration spectrum: no gyro/accelerometer data")
    an.estimation = _estimation(log, an.window)
    an.position_estimation = _position_estimation(log, an.window)
    an.lockstep = _lockstep(log)
    return an


def _estimation(log: FlightLog, window: AnalysisWindow) -> dict[str, AngleError]:
    """Estimate against the simulation's truth, per angle in degrees (recordings only)."""
    if not log.has("attitude", "truth_attitude"):
        return {}
    e, tr = log.signals["attitude"], log.signals["truth_attitude"]
    if e.source == tr.source:
        return {}
    out: dict[str, AngleError] = {}
    inside = _mask(e.t, window.intervals)
    for ax in AXES:
        ref = mt.resample(tr.t, tr.column(ax), e.t, angle=ax == "yaw")
        err = mt.tracking_error(ref[inside], e.column(ax)[inside], angle=ax == "yaw")
        st = mt.error_stats(err)
        out[ax] = AngleError(st.rmse * DEG, st.mean_abs * DEG, st.max_abs * DEG, st.n)
    return out


#: how long after the window's start the two position frames are aligned (on the ground)
POSITION_ALIGN_S = 0.5


def _position_estimation(log: FlightLog, window: AnalysisWindow) -> dict[str, PositionError]:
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
    inside = _mask(e.t, window.intervals) & (e.t >= tr.t[0]) & (e.t <= tr.t[-1])
    if not inside.any():
        return {}
    t0 = float(e.t[inside][0])
    align = inside & (e.t <= t0 + POSITION_ALIGN_S)
    out: dict[str, PositionError] = {}
    for ax in ("x", "y", "z"):
        diff = e.column(ax) - mt.resample(tr.t, tr.column(ax), e.t)
        d0 = diff[align]
        d0 = d0[np.isfinite(d0)]
        if not d0.size:
            continue
        offset = float(d0.mean())
        st = mt.error_stats(diff[inside] - offset)
        out[ax] = PositionError(st.rmse, st.mean_abs, st.max_abs, offset, st.n)
    return out


def _column_max(s: Signal, name: str) -> float | None:
    return float(np.nanmax(s.column(name))) if name in s.columns else None


def _lockstep(log: FlightLog) -> Lockstep | None:
    """Lockstep statistics of a bridge run: steps, simulated time, waiting for PX4."""
    if not log.has("lockstep"):
        return None
    s = log.signals["lockstep"]
    out = Lockstep(messages=len(s), steps=_column_max(s, "step"),
                   replies=_column_max(s, "replies"))   # PX4's replies so far: the last count
    sim_us = _column_max(s, "sim_time_us")
    if sim_us is not None:
        out.sim_time_s = sim_us / 1e6
    if "wall_wait_s" in s.columns:
        w = s.column("wall_wait_s")
        w = w[np.isfinite(w)]
        if w.size:
            out.wall_wait_mean_s = float(w.mean())
            out.wall_wait_max_s = float(w.max())
            out.wall_wait_total_s = float(w.sum())
    return out
