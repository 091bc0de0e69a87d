"""Pass criteria of a campaign sample, from its metrics (thesis section 4.3 targets).

Each criterion gives a *margin*, the measured value over its limit (> 1 fails; a step that
never rises or settles counts as infinitely late), so that a sample's worst margin orders
the samples from the worst down and ranks the parameters continuously. The criteria beyond
metrics.json (core tilt, actuator saturation, box) read the run's recorded truth, reference
and actuator commands: :func:`flight_envelope`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tiltquad_px4.campaign.spec import RISE_TARGETS_S, SETTLE_TARGETS_S, Criteria
from tiltquad_px4.sim.metrics import resample

__all__ = ["ENVELOPE_KEYS", "evaluate", "flight_envelope", "longest_run_s"]

#: the metrics :func:`flight_envelope` adds to a sample's metrics
ENVELOPE_KEYS = ("max_tilt_error_deg", "saturation_longest_s", "box_ratio")


def longest_run_s(t: np.ndarray, flag: np.ndarray) -> float:
    """Longest time ``flag`` stays true, s (a true sample holds until the next sample)."""
    t = np.asarray(t, dtype=float)
    flag = np.asarray(flag, dtype=bool)
    if t.size < 2 or not flag.any():
        return 0.0
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    best = cur = 0.0
    for on, d in zip(flag, dt):
        cur = cur + d if on else 0.0
        best = max(best, cur)
    return float(best)


def _box_ratio(truth: dict, ref: dict, margin: tuple[float, float, float]) -> float:
    """The largest distance of the truth outside the references' bounding box, per axis in
    units of that axis' ``margin`` (1: at the edge of the box widened by the margin)."""
    worst = 0.0
    for k, m in zip(("x", "y", "z"), margin):
        r = np.asarray(ref[k], dtype=float)
        y = np.asarray(truth[k], dtype=float)
        out = np.maximum(float(np.nanmin(r)) - y, y - float(np.nanmax(r)))
        worst = max(worst, float(np.nanmax(out)) / m if m > 0 else
                    (math.inf if np.nanmax(out) > 0 else 0.0))
    return max(0.0, worst)


def flight_envelope(rec: Any, vehicle: Any, criteria: Criteria) -> dict[str, float]:
    """Core tilt beyond the reference (deg), the longest actuator saturation (s) and the box
    ratio (1: at the edge of the references' box widened by its margin; 0 without a box) of
    one recorded run (``rec``: :func:`~tiltquad_px4.recording.read_recording`)."""
    truth, ref, pwm = rec["/truth/state"], rec["/reference"], rec["/actuators/pwm"]
    tilt = 0.0
    for k in ("roll", "pitch"):
        r = resample(ref["t"], ref[k], truth["t"])
        tilt = max(tilt, float(np.degrees(np.nanmax(np.abs(np.asarray(truth[k]) - r)))))
    u = np.column_stack([np.asarray(pwm["motor_us"], float).reshape(len(pwm["t"]), -1),
                         np.asarray(pwm["servo_us"], float).reshape(len(pwm["t"]), -1)])
    lo = np.array([r.motor.pwm_min for r in vehicle.rotors] + [s.pwm_min for s in vehicle.servos])
    hi = np.array([r.motor.pwm_max for r in vehicle.rotors] + [s.pwm_max for s in vehicle.servos])
    sat = max((longest_run_s(pwm["t"], (u[:, j] <= lo[j]) | (u[:, j] >= hi[j]))
               for j in range(u.shape[1])), default=0.0)
    box = _box_ratio(truth, ref, criteria.box_margin_m) if criteria.box_margin_m else 0.0
    return {"max_tilt_error_deg": tilt, "saturation_longest_s": sat, "box_ratio": box}


def _late(value: Any, limit: float) -> float:
    """Margin of a time: value / limit, a missing (never reached) time infinitely late."""
    if value is None or not math.isfinite(float(value)):
        return math.inf
    return float(value) / limit


def evaluate(metrics: dict, criteria: Criteria) -> dict[str, float]:
    """Margin per criterion (value / limit; > 1 fails) of one sample's metrics.

    ``settle``/``rise``: the worst step of the scenario against thesis section 4.3;
    ``max_tilt_deg``, ``saturation_max_s``: the envelope value over the limit;
    ``box_margin_m``: the box ratio (inside the widened box: <= 1). A criterion whose
    metric is missing (an engine that does not compute it) is NaN.
    """
    out: dict[str, float] = {}
    steps = metrics.get("steps") or []
    if criteria.settle:
        out["settle"] = max((_late(s.get("settling_time_s"), SETTLE_TARGETS_S[s["signal"]])
                             for s in steps), default=0.0)
    if criteria.rise:
        out["rise"] = max((_late(s.get("rise_time_s"), RISE_TARGETS_S[s["signal"]])
                           for s in steps), default=0.0)
    pairs = (("max_tilt_deg", "max_tilt_error_deg"), ("saturation_max_s", "saturation_longest_s"))
    for name, key in pairs:
        limit = getattr(criteria, name)
        if limit is not None:
            v = metrics.get(key)
            out[name] = math.nan if v is None else float(v) / limit
    if criteria.box_margin_m is not None:
        v = metrics.get("box_ratio")
        out["box_margin_m"] = math.nan if v is None else float(v)
    return out
