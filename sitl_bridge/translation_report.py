"""Figures of a level-translation flight and the side-by-side page (``sitl run --maneuver
level-translation``).

Position and altitude are measured on PX4's estimate as the flight script logged it
(``translation-log.json``: what PX4 and the companion control; the simulated GPS wanders
with its correlated error, so the truth would charge the controller with the estimator's
drift), the core's attitude and the servos on the bridge's recording (``bridge.mcap``: the
true state, the PWM the plant received), over the step times of the log (PX4's simulated
clock, which in lockstep is the bridge's). Step metrics follow
:mod:`tiltquad_px4.sim.metrics`' definitions: rise time to 90 % of the step along its
direction, settling time into a 0.2 m band around the target (staying there), core tilt as
the largest |roll| and |pitch|.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["companion_steps", "FlightFigures", "SETTLE_BAND_M", "StepFigures", "flight_figures",
           "translation_page", "write_comparison"]

#: settling band around the target, m
SETTLE_BAND_M = 0.2
#: a step shorter than this is a yaw or hold step, not a lateral one
MIN_STEP_M = 0.5


@dataclass
class StepFigures:
    """One step: target relative to the phase's origin, and what the vehicle did."""

    step: int
    north_m: float
    east_m: float
    yaw_deg: float
    distance_m: float                 #: from the previous target
    rise_time_s: float | None         #: to 90 % of the distance along the step
    settling_time_s: float | None     #: into SETTLE_BAND_M for good (None: not settled)
    final_error_m: float
    max_abs_roll_deg: float           #: core (true attitude)
    max_abs_pitch_deg: float
    altitude_error_max_m: float       #: PX4's estimate against the held altitude
    servo_max_deflection_deg: dict[str, float]
    servo_saturated_fraction: float   #: samples with a servo at its PWM limit


@dataclass
class FlightFigures:
    """A flight's steps and summary; ``safety`` for the kill / leave-OFFBOARD cases."""

    mode: str
    steps: list[StepFigures] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    safety: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The JSON form."""
        return asdict(self)


def _truth(mcap: Path) -> dict[str, np.ndarray]:
    from tiltquad_px4.recording.reader import read_recording

    rec = read_recording(mcap, ["/truth/state", "/actuators/pwm"])
    st, pwm = rec["/truth/state"], rec["/actuators/pwm"]
    return {"t": st["t"], "x": st["x"], "y": st["y"], "z": st["z"], "roll": st["roll"],
            "pitch": st["pitch"], "yaw": st["yaw"], "tp": pwm["t"], "servo": pwm["servo_us"]}


def _clock_shift(est_c: dict, samples: np.ndarray, t_c: float, guess: float) -> float:
    """PX4's time minus the companion's at the companion's time ``t_c``: the shift that
    lays the estimate the companion received (``/estimate/state``) over the one the script
    logged, within 15 s of ``guess`` (the clocks drift apart when the simulation falls
    behind real time)."""
    sel = (est_c["t"] > t_c - 3.0) & (est_c["t"] < t_c + 3.0)
    if np.count_nonzero(sel) < 20:
        return guess
    tc, xc, yc = est_c["t"][sel], est_c["x"][sel], est_c["y"][sel]
    shifts = guess + np.arange(-15.0, 15.0, 0.02)
    cost = [np.mean((np.interp(tc + d, samples[:, 0], samples[:, 1]) - xc) ** 2
                    + (np.interp(tc + d, samples[:, 0], samples[:, 2]) - yc) ** 2)
            for d in shifts]
    return float(shifts[int(np.argmin(cost))])


def companion_steps(mcap: Path, engaged_s: float, samples: np.ndarray) -> list[dict]:
    """The steps as the companion commanded them (its ``/reference``: constant stretches of
    x, y, yaw), on PX4's clock: its first active cycle is the moment the script saw OFFBOARD
    (``engaged_s``), and each step's start is placed by :func:`_clock_shift` against the
    script's ``samples`` (t, north, east, ...)."""
    from tiltquad_px4.recording.reader import read_recording

    rec = read_recording(mcap, ["/companion/state", "/reference", "/estimate/state"])
    st, ref = rec["/companion/state"], rec["/reference"]
    active = st["t"][st["state"] == 2]
    if not active.size or not ref["t"].size:
        return []
    shift = engaged_s - float(active[0])
    keys = ("x", "y", "z", "yaw")
    change = np.flatnonzero(np.any([np.abs(np.diff(ref[k])) > 1e-6 for k in keys], axis=0))
    starts, out = np.r_[0, change + 1], []
    for k, a in enumerate(starts):
        shift = _clock_shift(rec["/estimate/state"], samples, float(ref["t"][a]), shift) \
            if k else shift
        out.append({"step": k, "t_start": float(ref["t"][a]) + shift,
                    "north": float(ref["x"][a]), "east": float(ref["y"][a]),
                    "down": float(ref["z"][a]), "yaw": float(ref["yaw"][a])})
    for this, nxt in zip(out, out[1:]):
        this["t_end"] = nxt["t_start"]
    out[-1]["t_end"] = float(ref["t"][-1]) + shift
    return [s for s in out if s["t_end"] - s["t_start"] >= 1.0]


def _step(tr: dict, est: np.ndarray, vehicle, k: int, st: dict, prev: np.ndarray,
          origin: dict) -> StepFigures:
    """Position and altitude on PX4's estimate (what PX4 and the companion control: the
    simulated GPS wanders with its correlated error), attitude and servos on the truth."""
    me = (est[:, 0] >= st["t_start"]) & (est[:, 0] <= st["t_end"])
    t, p = est[me, 0] - st["t_start"], est[me, 1:3]
    target = np.array([st["north"], st["east"]])
    d = target - prev
    dist = float(np.linalg.norm(d))
    rise = None
    if dist >= MIN_STEP_M and t.size:
        hit = np.flatnonzero((p - prev) @ (d / dist) >= 0.9 * dist)
        rise = float(t[hit[0]]) if hit.size else None
    err = np.linalg.norm(p - target, axis=1)
    out = np.flatnonzero(err > SETTLE_BAND_M)
    settle = 0.0 if not out.size else (float(t[out[-1] + 1]) if out[-1] + 1 < t.size
                                       else None)
    m = (tr["t"] >= st["t_start"]) & (tr["t"] <= st["t_end"])
    servo = tr["servo"][(tr["tp"] >= st["t_start"]) & (tr["tp"] <= st["t_end"])]
    return StepFigures(
        k, st["north"] - origin["north"], st["east"] - origin["east"],
        math.degrees((st["yaw"] - origin["yaw"] + math.pi) % (2 * math.pi) - math.pi), dist,
        rise, settle, float(err[-1]) if err.size else float("nan"),
        float(np.degrees(np.max(np.abs(tr["roll"][m])))),
        float(np.degrees(np.max(np.abs(tr["pitch"][m])))),
        float(np.max(np.abs(est[me, 3] - st["down"]))) if t.size else float("nan"),
        _servo_deflection(vehicle, servo), _saturated(vehicle, servo))


def _servo_deflection(vehicle, servo: np.ndarray) -> dict[str, float]:
    return {s.name: float(np.degrees(np.max(np.abs(servo[:, j] - s.pwm_trim)) * s.gain))
            if servo.size else 0.0 for j, s in enumerate(vehicle.servos)}


def _saturated(vehicle, servo: np.ndarray) -> float:
    if not servo.size:
        return 0.0
    lo = np.array([s.pwm_min for s in vehicle.servos]) + 1.0
    hi = np.array([s.pwm_max for s in vehicle.servos]) - 1.0
    return float(np.mean(np.any((servo <= lo) | (servo >= hi), axis=1)))


def flight_figures(mcap: Path, log: dict, vehicle) -> FlightFigures:
    """The figures of one flight from its recording and its ``translation-log.json``."""
    tr = _truth(mcap)
    est = np.array(log["samples"], float)
    o = log["origin"]
    prev = np.array([o["north"], o["east"]])
    ff = FlightFigures(log["mode"])
    for k, st in enumerate(log["steps"]):
        if st["t_start"] >= min(tr["t"][-1], est[-1, 0]):
            break
        ff.steps.append(_step(tr, est, vehicle, k, st, prev, o))
        prev = np.array([st["north"], st["east"]])
    ff.summary = _summary(ff.steps)
    ff.safety = _safety(tr, log.get("events", {}), vehicle)
    return ff


def _summary(steps: list[StepFigures]) -> dict:
    lateral = [s for s in steps if s.distance_m >= MIN_STEP_M]
    if not steps:
        return {}
    settled = [s.settling_time_s for s in lateral]
    return {"lateral_steps": len(lateral),
            "max_abs_roll_deg": max(s.max_abs_roll_deg for s in steps),
            "max_abs_pitch_deg": max(s.max_abs_pitch_deg for s in steps),
            "rise_time_max_s": max((s.rise_time_s for s in lateral
                                    if s.rise_time_s is not None), default=None),
            "settling_time_max_s": None if None in settled else max(settled, default=None),
            "steps_not_settled": sum(x is None for x in settled),
            "altitude_error_max_m": max(s.altitude_error_max_m for s in steps),
            "servo_max_deflection_deg": max(max(s.servo_max_deflection_deg.values(),
                                                default=0.0) for s in steps),
            "servo_saturated_fraction": float(np.mean([s.servo_saturated_fraction
                                                       for s in steps]))}


def _safety(tr: dict, events: dict, vehicle) -> dict:
    """After a SIGKILL of the companion or PX4 leaving OFFBOARD, until the script stopped
    watching (``offboard_done``): how far the vehicle went from where it was and the largest
    tilt; over the rest of the recording (landing, disarm): when the companion's servos
    (``events["companion_servos"]``, default all) were back at their trim (within 5 us)."""
    key = "killed" if "killed" in events else "left_offboard" if "left_offboard" in events \
        else None
    if key is None:
        return {}
    t0, t1 = events[key], events.get("offboard_done", float(tr["t"][-1]))
    m = (tr["t"] >= t0) & (tr["t"] <= t1)
    p0 = np.array([np.interp(t0, tr["t"], tr[k]) for k in ("x", "y", "z")])
    p = np.vstack([tr[k][m] for k in ("x", "y", "z")]).T
    tilt = np.degrees(np.arccos(np.clip(np.cos(tr["roll"]) * np.cos(tr["pitch"]), -1, 1)))
    servo, tp = tr["servo"], tr["tp"]
    names = [s.name for s in vehicle.servos]
    mine = [names.index(n) for n in events.get("companion_servos", names)]
    trims = np.array([s.pwm_trim for s in vehicle.servos])[mine]
    after = tp >= t0
    back = np.flatnonzero(np.all(np.abs(servo[after][:, mine] - trims) <= 5.0, axis=1))
    held = servo[min(np.searchsorted(tp, t1), len(tp) - 1)]
    return {"event": key, "t_s": t0, "observed_s": float(t1 - t0),
            "max_distance_m": float(np.max(np.linalg.norm(p - p0, axis=1))),
            "max_tilt_deg": float(np.max(tilt[m])),
            "max_tilt_whole_flight_deg": float(np.max(tilt)),
            "servo_us_at_event": servo[min(np.searchsorted(tp, t0), len(tp) - 1)].tolist(),
            "servo_us_after_0_5_s": servo[min(np.searchsorted(tp, t0 + 0.5),
                                              len(tp) - 1)].tolist(),
            "servo_us_end_of_watch": held.tolist(), "servo_us_last": servo[-1].tolist(),
            "servo_trim_after_s": float(tp[after][back[0]] - t0) if back.size else None}


def translation_page(flights: dict[str, FlightFigures]) -> str:
    """The HTML page that puts the flights side by side."""
    from tiltquad_px4.pages import fmt, render_page

    names = list(flights)
    rows = []
    for key, label in (("max_abs_roll_deg", "max |roll| of the core (deg)"),
                       ("max_abs_pitch_deg", "max |pitch| of the core (deg)"),
                       ("rise_time_max_s", "rise time, slowest lateral step (s)"),
                       ("settling_time_max_s", "settling into 0.2 m, slowest step (s)"),
                       ("steps_not_settled", "lateral steps not settled"),
                       ("altitude_error_max_m", "altitude error max (m)"),
                       ("servo_max_deflection_deg", "servo deflection max (deg)"),
                       ("servo_saturated_fraction", "time with a servo at its limit")):
        rows.append([label] + [fmt(flights[n].summary.get(key)) for n in names])
    blocks = [{"h2": "Both flights"}, {"table": {"head": ["", *names], "rows": rows,
                                                   "left": 1}}]
    for n in names:
        blocks.append({"h2": f"Steps: {n}"})
        blocks.append({"table": {"head": ["step", "north m", "east m", "yaw deg", "rise s",
                                          "settling s", "max |roll| deg", "max |pitch| deg",
                                          "alt err m"],
                                 "rows": [[s.step, fmt(s.north_m), fmt(s.east_m),
                                           fmt(s.yaw_deg), fmt(s.rise_time_s),
                                           fmt(s.settling_time_s), fmt(s.max_abs_roll_deg),
                                           fmt(s.max_abs_pitch_deg),
                                           fmt(s.altitude_error_max_m)]
                                          for s in flights[n].steps], "left": 0}})
        if flights[n].safety:
            blocks.append({"table": {"head": ["safety", "value"], "left": 1, "rows": [
                [k, fmt(v) if not isinstance(v, list) else ", ".join(fmt(x) for x in v)]
                for k, v in flights[n].safety.items()]}})
    return render_page("base.html", {"title": "Level translation: PX4 alone and with the "
                                     "companion", "blocks": blocks,
                                     "footer": "Generated by tiltquad-px4 sitl run."})


def write_comparison(flights: dict[str, FlightFigures], out: Path) -> tuple[Path, Path]:
    """``translation.json`` and ``translation.html`` in ``out``."""
    j, h = out / "translation.json", out / "translation.html"
    j.write_text(json.dumps({n: f.as_dict() for n, f in flights.items()}, indent=2) + "\n")
    h.write_text(translation_page(flights))
    return j, h
