"""What identification needs from a flight log: the actuator PWM, the gyro and accelerometer,
the airborne part; refused with the reason when the log cannot serve.

The gyro and accelerometer samples are taken as means over the interval since the previous
sample: PX4's ``sensor_combined`` holds the integrated IMU deltas divided by their interval
(``src/modules/sensors/vehicle_imu/VehicleIMU.cpp``), and the simulator records the mean of
each control period's samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["IdentData", "MIN_AIRBORNE_S", "identification_data"]

#: the shortest airborne stretch a log must hold, s
MIN_AIRBORNE_S = 20.0
#: the shortest IMU interval kept: faster samples are merged into means over >= this, s
MIN_BOX_S = 0.008


@dataclass
class IdentData:
    """One log's inputs and outputs on their own time bases.

    Attributes
    ----------
    name : str
        The log's file name (for comments and messages).
    t_pwm, pwm : ndarray
        Actuator command times (s) and PWM (n, n_actuators), motors then servos, us.
    t_imu : ndarray
        End times of the IMU intervals (n + 1 edges: ``t_imu[k]`` .. ``t_imu[k + 1]`` is
        interval k), s.
    gyro, accel : ndarray
        Mean angular rate (rad/s) and specific force (m/s^2) over each interval, body FRD.
    airborne : ndarray of bool
        Per interval: in the air with every motor spinning.
    notes : list of str
        What was left out and why (a damaged or truncated file's bad part).
    """

    name: str
    t_pwm: np.ndarray
    pwm: np.ndarray
    t_imu: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    airborne: np.ndarray
    notes: list[str]


def _merge_boxes(t: np.ndarray, values: np.ndarray, min_box: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Means over consecutive intervals merged until each spans at least ``min_box``."""
    dt = np.diff(t)
    step = max(1, int(round(min_box / max(float(np.median(dt)), 1e-6))))
    if step == 1:
        return t, values[1:]
    n = (t.size - 1) // step
    edges = t[: n * step + 1 : step]
    w = dt[: n * step].reshape(n, step)
    v = values[1 : n * step + 1].reshape(n, step, -1)
    means = (v * w[:, :, None]).sum(axis=1) / w.sum(axis=1)[:, None]
    return edges, means


def _held(t_from: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` sampled at ``t``, each held from its time stamp (zero-order hold)."""
    k = np.clip(np.searchsorted(t_from, t, side="right") - 1, 0, t_from.size - 1)
    return values[k]


def _thrust_model_inverse(u: np.ndarray, factor: float) -> np.ndarray:
    """The output x (0..1) whose thrust f x^2 + (1 - f) x is ``u``: what PX4's motor output
    function sends for the allocator's thrust (``THR_MDL_FAC``,
    ``src/lib/mixer_module/functions/FunctionMotors.hpp``)."""
    if not 1e-6 < factor <= 1.0:
        return u
    b = (1.0 - factor) / (2.0 * factor)
    return -b + np.sqrt(b * b + u / factor)


def _commands(log, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray, str]:
    """Actuator commands in us: PX4's allocator outputs (``actuator_motors`` 0..1,
    ``actuator_servos`` -1..1) when they are logged faster than ``actuator_outputs``, spanning
    each actuator's PWM range as PX4's output drivers do; else the logged PWM."""
    out = log.signals["outputs"]
    nm, ns = vehicle.n_motors, vehicle.n_servos
    if not (log.has("motors") and (ns == 0 or log.has("servos"))):
        return out.t, out.values, out.source
    m = log.signals["motors"]
    sv = log.signals["servos"] if ns else m
    fast = np.median(np.diff(m.t)) < 0.5 * np.median(np.diff(out.t))
    if not fast or m.values.ndim != 2 or m.values.shape[1] < nm or \
            (ns and (sv.values.ndim != 2 or sv.values.shape[1] < ns)):
        return out.t, out.values, out.source
    lo = np.array([r.motor.pwm_min for r in vehicle.rotors])
    hi = np.array([r.motor.pwm_max for r in vehicle.rotors])
    x = _thrust_model_inverse(np.clip(np.nan_to_num(m.values[:, :nm]), 0.0, 1.0),
                              float(log.parameters.get("THR_MDL_FAC", 0.0) or 0.0))
    motors = lo + x * (hi - lo)
    cols = [motors]
    if ns:
        u = np.clip(np.nan_to_num(_held(sv.t, sv.values[:, :ns], m.t)), -1.0, 1.0)
        trim = np.array([x.pwm_trim for x in vehicle.servos])
        up = np.array([x.pwm_max for x in vehicle.servos]) - trim
        down = trim - np.array([x.pwm_min for x in vehicle.servos])
        cols.append(trim + np.where(u >= 0, u * up, u * down))
    return m.t, np.hstack(cols), f"{m.source} and {sv.source} (full rate)"


def _airborne(log, t_mid: np.ndarray, t_pwm: np.ndarray, pwm: np.ndarray,
              vehicle: Vehicle) -> np.ndarray:
    """In the air (the log's land detector, else everything) with all motors above their
    dead zone."""
    ok = np.ones(t_mid.size, bool)
    if log.has("in_air"):
        s = log.signals["in_air"]
        idx = np.clip(np.searchsorted(s.t, t_mid, side="right") - 1, 0, len(s) - 1)
        ok &= s.values.reshape(-1)[idx] > 0.5
    dead = np.array([r.motor.dead_zone_us for r in vehicle.rotors]) + 20.0
    k = np.clip(np.searchsorted(t_pwm, t_mid, side="right") - 1, 0, t_pwm.size - 1)
    ok &= np.all(pwm[k, : vehicle.n_motors] > dead, axis=1)
    if log.integrity.gaps:
        for a, b in log.integrity.gaps:
            ok &= ~((t_mid > a - 1.0) & (t_mid < b + 1.0))
    if np.isfinite(log.integrity.good_until_s):
        ok &= t_mid < log.integrity.good_until_s
    return ok


def identification_data(path: str | Path, vehicle: Vehicle) -> IdentData:
    """Read ``path`` (ULog, tlog or our MCAP) for identifying ``vehicle``.

    Raises UserError naming the file when it lacks actuator outputs or IMU data, is of
    another vehicle class (its outputs do not match the vehicle's actuators), or holds less
    than :data:`MIN_AIRBORNE_S` of airborne data.
    """
    from tiltquad_px4.logs import load_log

    log = load_log(path)
    name = Path(path).name
    if not log.has("outputs"):
        raise UserError(f"{path}: no actuator outputs (PWM) in the log; identification needs "
                        "what was commanded to every motor and servo")
    if not log.has("gyro", "accel"):
        raise UserError(f"{path}: no IMU data (gyro and accelerometer) in the log")
    out = log.signals["outputs"]
    n_act = vehicle.n_actuators
    if out.values.ndim != 2 or out.values.shape[1] != n_act or not log.tiltquad:
        kind = log.vehicle_type or "unknown"
        used = out.values.shape[1] if out.values.ndim == 2 else 1
        raise UserError(f"{path}: a {kind} log with {used} used outputs; vehicle "
                        f"{vehicle.name} has {n_act} actuators "
                        f"({', '.join(vehicle.actuator_names)}): another vehicle class")
    gyro, accel = log.signals["gyro"], log.signals["accel"]
    n = min(len(gyro), len(accel))
    t_imu = gyro.t[:n]
    if n < 3 or np.any(np.abs(accel.t[:n] - t_imu) > 1e-3):
        raise UserError(f"{path}: gyro and accelerometer samples are not on one time base")
    both = np.hstack([gyro.values[:n], accel.values[:n]])
    t_imu, means = _merge_boxes(t_imu, both, MIN_BOX_S)
    t_pwm, pwm, _ = _commands(log, vehicle)
    pwm = np.nan_to_num(pwm, nan=0.0)
    keep = (t_imu[1:] > t_pwm[0]) & (t_imu[:-1] >= t_pwm[0])
    t_mid = 0.5 * (t_imu[1:] + t_imu[:-1])
    airborne = keep & _airborne(log, t_mid, t_pwm, pwm, vehicle)
    dt = float(np.median(np.diff(t_imu)))
    if airborne.sum() * dt < MIN_AIRBORNE_S:
        raise UserError(f"{path}: only {airborne.sum() * dt:.1f} s airborne with every motor "
                        f"spinning (identification needs at least {MIN_AIRBORNE_S:g} s)")
    notes = [f"{name}: {n} (identified from the readable part only)"
             for n in log.integrity.notes] if not log.integrity.ok else []
    return IdentData(name, t_pwm, pwm, t_imu, means[:, :3], means[:, 3:], airborne, notes)
