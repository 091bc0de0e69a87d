"""metrics.json of a simulator run, computed from its recording with the shared metric functions.

Angles are reported in degrees, positions in metres, velocities in m/s.  Step records use
:func:`tiltquad_px4.sim.metrics.step_response` (rise 10-90 %, settling 2 %, overshoot, steady-state
error) on the recorded truth; estimation errors use :func:`tiltquad_px4.sim.metrics.error_stats` on
the recorded estimate minus the recorded truth at the estimate's times.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tiltquad_px4.sim.metrics import error_stats, resample, step_response, wrap_angle
from tiltquad_px4.sim.scenarios import ANGLE_SIGNALS, Scenario

__all__ = ["altitude_drop", "drift", "ESTIMATE_TOPICS", "estimation_errors", "run_metrics",
           "step_records", "step_windows"]

#: estimate channels of the two estimator families (the in-loop one is also /estimate/state)
ESTIMATE_TOPICS = {"thesis": "/estimate/thesis", "improved": "/estimate/improved",
                   "accel_aided": "/estimate/accel_aided"}


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def step_windows(scenario: Scenario) -> list[tuple[str, float, float, float, float]]:
    """(signal, t_step, t_end, initial, final) for every reference change of a scenario.

    The window of a step ends at the next reference change of any signal (or the end of the
    run), so the coupling of a later manoeuvre does not count against an earlier step.
    A non-level initial attitude adds a recovery step to 0 at t = 0 (fig. 4.11).
    """
    ref = scenario.initial_reference()
    out = []
    for i, sig in enumerate(("roll", "pitch")):
        if abs(scenario.initial_euler[i]) > 1e-9:
            out.append([sig, 0.0, scenario.duration, scenario.initial_euler[i], 0.0])
    for s in scenario.steps:
        if s.value == ref[s.signal]:
            continue
        out.append([s.signal, s.time, scenario.duration, ref[s.signal], s.value])
        ref[s.signal] = s.value
    for i, w in enumerate(out):
        for later in out[i + 1:]:
            if later[1] > w[1]:
                w[2] = later[1]
                break
    return [tuple(w) for w in out]


def _truth_signal(truth: dict, signal: str) -> np.ndarray:
    y = np.asarray(truth[signal], dtype=float)
    if signal == "yaw":
        y = np.unwrap(y)
    return y


def step_records(rec: Any, scenario: Scenario) -> list[dict]:
    """One record per reference step: signal, reference, rise/settling/overshoot/sse."""
    truth = rec["/truth/state"]
    t = truth["t"]
    out = []
    for sig, t0, t1, y0, y1 in step_windows(scenario):
        y = _truth_signal(truth, sig)
        scale = 180.0 / math.pi if sig in ANGLE_SIGNALS else 1.0
        m = step_response(t, y * scale, t0, y0 * scale, y1 * scale, t_end=t1)
        d = m.to_dict(sig)
        d["unit"] = "deg" if sig in ANGLE_SIGNALS else "m"
        d["t_end_s"] = t1
        out.append(d)
    return out


def _stats(err: np.ndarray) -> dict:
    st = error_stats(err)
    e = np.asarray(err, dtype=float)
    mean = float(np.mean(e[np.isfinite(e)])) if st.n else math.nan
    # "mean": the signed mean (bias), the "mean error" of thesis table 4.3
    return {"rmse": st.rmse, "mean_abs": st.mean_abs, "max_abs": st.max_abs, "mean": mean,
            "n": st.n}


def estimation_errors(rec: Any, topic: str) -> dict:
    """Errors of one estimate channel against the truth: angle (deg), altitude (m),
    vertical_velocity (m/s), each with rmse, mean_abs, max_abs (tables 4.2, 4.3)."""
    truth = rec["/truth/state"]
    est = rec[topic]
    te = est["t"]
    out: dict[str, Any] = {}
    angle_errs = []
    per_angle = {}
    for k in ("roll", "pitch", "yaw"):
        tr = resample(truth["t"], truth[k], te, angle=True)
        e = np.degrees(wrap_angle(np.asarray(est[k]) - tr))
        angle_errs.append(e)
        per_angle[k] = _stats(e)
    out["angle"] = {**_stats(np.concatenate(angle_errs)), **per_angle}
    out["altitude"] = _stats(np.asarray(est["z"]) - resample(truth["t"], truth["z"], te))
    out["vertical_velocity"] = _stats(np.asarray(est["vz"])
                                      - resample(truth["t"], truth["vz"], te))
    return out


def drift(rec: Any) -> dict:
    """Largest x and y distance of the truth from the reference [m] (figs. 4.6, 4.7)."""
    truth, ref = rec["/truth/state"], rec["/reference"]
    out = {}
    for k in ("x", "y"):
        r = resample(ref["t"], ref[k], truth["t"])
        e = np.abs(np.asarray(truth[k]) - r)
        out[k] = float(np.nanmax(e))
    return out


def altitude_drop(rec: Any) -> float:
    """Largest height below the altitude reference [m] (>= 0; NED z above the reference z)."""
    truth, ref = rec["/truth/state"], rec["/reference"]
    r = resample(ref["t"], ref["z"], truth["t"])
    return float(max(0.0, np.nanmax(np.asarray(truth["z"]) - r)))


def run_metrics(rec: Any, scenario: Scenario, run_info: dict | None = None) -> dict:
    """The metrics.json content of one recorded run."""
    out: dict[str, Any] = {"scenario": scenario.name}
    out.update(run_info or {})
    out["steps"] = step_records(rec, scenario)
    if scenario.drift:
        d = drift(rec)
        out["drift_m"] = max(d.values())
        out["drift_xy_m"] = d
    if scenario.altitude_drop:
        out["altitude_drop_m"] = altitude_drop(rec)
    in_loop = (run_info or {}).get("estimator", "improved")
    if scenario.estimation and "/estimate/state" in rec and len(rec["/estimate/state"]["t"]):
        out["estimation"] = {"estimator": in_loop,
                             **estimation_errors(rec, "/estimate/state")}
    # both estimator families ran on the same samples; report both in every run
    out["estimation_by_estimator"] = {
        name: estimation_errors(rec, topic) for name, topic in ESTIMATE_TOPICS.items()
        if topic in rec and len(rec[topic]["t"])}
    return _clean(out)
