"""The actuator states a PWM history produces, for trial time constants and a dead time, and
their integrals over the log's IMU intervals.

Each motor follows eq. 2.3.4 and each servo eq. 2.3.5 (rate limit, dead band and integer PWM
through the model's own command kernels in :mod:`tiltquad_px4.model.actuators`), sampled on a
fine grid with the commands held from their time stamps (plus the dead time). From the
states come the regressors of identification: the PWM each actuator acts as (its state
expressed in us, what Bv multiplies) and the unit-coefficient force and moments of the rotors
(eqs. 2.4.1, 2.5.14, 2.5.16 with KT = 1 or KQ = 1).

IMU samples are means over their interval, so a rate difference ``g[k+1] - g[k]`` is the
angular acceleration weighted by a triangle over the two intervals: :func:`ramp_means` gives
each regressor under that same weight, :func:`box_means` its plain interval means.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tiltquad_px4.model.actuators import (
    M_GAIN,
    M_ZERO,
    S_GAIN,
    S_RATE,
    S_TRIM,
    motor_speed_command,
    servo_angle_target,
    servo_hold,
)
from tiltquad_px4.model.dynamics import R_POS, R_SPIN, PlantArrays, thrust_direction
from tiltquad_px4.model.rotations import cross3

__all__ = ["FINE_DT", "actuator_pwm_states", "box_means", "fine_grid", "ramp_means",
           "rotor_wrench_units"]

#: the fine grid step, s
FINE_DT = 0.001


def fine_grid(t0: float, t1: float, dt: float = FINE_DT) -> np.ndarray:
    """Times ``t0, t0 + dt, ..`` up to and including ``t1``."""
    return t0 + dt * np.arange(int(math.ceil((t1 - t0) / dt)) + 1)


@njit(cache=True)
def _advance(w: np.ndarray, a: np.ndarray, held: np.ndarray, pwm_k: np.ndarray,
             motors: np.ndarray, servos: np.ndarray, tau_m: float, tau_s: float,
             h: float) -> None:
    """Motors and servos over ``h`` seconds with the command ``pwm_k`` held (exact
    exponentials of eqs. 2.3.4-2.3.5, the servo rate limit applied to the step)."""
    nm = motors.shape[0]
    em = math.exp(-h / tau_m)
    es = math.exp(-h / tau_s)
    for i in range(nm):
        wc = motor_speed_command(pwm_k[i], motors[i])
        w[i] = wc + (w[i] - wc) * em
    for j in range(servos.shape[0]):
        tgt = servo_angle_target(held[j], servos[j])
        d = tgt + (a[j] - tgt) * es - a[j]
        lim = servos[j, S_RATE] * h
        a[j] += lim if d > lim else (-lim if d < -lim else d)


@njit(cache=True)
def _simulate(t_cmd: np.ndarray, pwm: np.ndarray, t_f: np.ndarray, motors: np.ndarray,
              servos: np.ndarray, tau_m: float, tau_s: float, delay: float,
              out_w: np.ndarray, out_a: np.ndarray) -> None:
    """Motor speeds (rad/s) and servo angles (rad) on the fine grid ``t_f``; command k acts
    from ``t_cmd[k] + delay``, also inside a grid step."""
    nm, ns = motors.shape[0], servos.shape[0]
    dt = t_f[1] - t_f[0]
    k = 0
    while k + 1 < t_cmd.size and t_cmd[k + 1] + delay <= t_f[0]:
        k += 1
    held = np.empty(ns)
    w = np.empty(nm)
    a = np.empty(ns)
    for i in range(nm):
        w[i] = motor_speed_command(pwm[k, i], motors[i])
    for j in range(ns):
        held[j] = servo_hold(pwm[k, nm + j], -1e9, servos[j])
        a[j] = servo_angle_target(held[j], servos[j])
    for n in range(t_f.size):
        out_w[n, :] = w
        out_a[n, :] = a
        t = t_f[n]
        t_end = t + dt
        while True:
            t_next = t_cmd[k + 1] + delay if k + 1 < t_cmd.size else np.inf
            stop = min(t_next, t_end)
            if stop > t:
                _advance(w, a, held, pwm[k], motors, servos, tau_m, tau_s, stop - t)
                t = stop
            if t_next > t_end:
                break
            k += 1
            for j in range(ns):
                held[j] = servo_hold(pwm[k, nm + j], held[j], servos[j])


def actuator_pwm_states(arrays: PlantArrays, t_cmd: np.ndarray, pwm: np.ndarray,
                        t_f: np.ndarray, tau_m: float, tau_s: float, delay: float = 0.0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motor speeds, servo angles and every actuator's state in us on the grid ``t_f``.

    Returns ``(w (n, nm) rad/s, a (n, ns) rad, u (n, nm + ns) us)``; ``u`` is the steady
    PWM that would hold each state (motors ``w / Kd + PWM_zero``, servos ``a / Ks + trim``).
    """
    nm, ns = arrays.n_motors, arrays.n_servos
    w = np.empty((t_f.size, nm))
    a = np.empty((t_f.size, ns))
    _simulate(np.ascontiguousarray(t_cmd, float), np.ascontiguousarray(pwm, float), t_f,
              arrays.motors, arrays.servos, float(tau_m), float(tau_s), float(delay), w, a)
    m, s = arrays.motors, arrays.servos
    u = np.hstack([w / m[:, M_GAIN] + m[:, M_ZERO], a / s[:, S_GAIN] + s[:, S_TRIM]])
    return w, a, u


@njit(cache=True)
def _wrench_units(rotors: np.ndarray, w: np.ndarray, a: np.ndarray, out: np.ndarray) -> None:
    for n in range(w.shape[0]):
        for c in range(9):
            out[n, c] = 0.0
        for i in range(rotors.shape[0]):
            w2 = w[n, i] * w[n, i]
            nx, ny, nz = thrust_direction(rotors, i, a[n], 0)
            cx, cy, cz = cross3(rotors[i, R_POS], rotors[i, R_POS + 1], rotors[i, R_POS + 2],
                                nx, ny, nz)
            s = -rotors[i, R_SPIN] * w2
            out[n, 0] += nx * w2
            out[n, 1] += ny * w2
            out[n, 2] += nz * w2
            out[n, 3] += cx * w2
            out[n, 4] += cy * w2
            out[n, 5] += cz * w2
            out[n, 6] += s * nx
            out[n, 7] += s * ny
            out[n, 8] += s * nz


def rotor_wrench_units(arrays: PlantArrays, w: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Per grid point: force of all rotors per unit KT (3), their moment per unit KT (3) and
    the reaction torque per unit KQ (3), body axes (eqs. 2.4.1, 2.5.16)."""
    out = np.empty((w.shape[0], 9))
    _wrench_units(arrays.rotors, np.ascontiguousarray(w), np.ascontiguousarray(a), out)
    return out


def _cumulative(t_f: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Running integrals of x and of (t - t_f[0]) x (trapezoid)."""
    dt = t_f[1] - t_f[0]
    s = (t_f - t_f[0])[:, None]
    c0 = np.zeros_like(x)
    c1 = np.zeros_like(x)
    c0[1:] = np.cumsum(0.5 * (x[1:] + x[:-1]) * dt, axis=0)
    sx = s * x
    c1[1:] = np.cumsum(0.5 * (sx[1:] + sx[:-1]) * dt, axis=0)
    return c0, c1


def _at(t_f: np.ndarray, c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Running integrals at times ``t`` (linear between grid points)."""
    pos = np.clip((t - t_f[0]) / (t_f[1] - t_f[0]), 0.0, t_f.size - 1.000001)
    i = pos.astype(np.int64)
    f = (pos - i)[:, None]
    return c[i] * (1.0 - f) + c[i + 1] * f


def box_means(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Means of ``x`` over the intervals ``edges[k] .. edges[k + 1]``."""
    c0, _ = _cumulative(t_f, x)
    c = _at(t_f, c0, edges)
    return (c[1:] - c[:-1]) / np.diff(edges)[:, None]


def ramp_means(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per pair of neighbouring intervals k, k + 1: the weighted mean of ``x`` that the
    difference of the interval means of its integral measures, ``(m[k+1] - m[k]) / T``
    with T the mean of the two interval lengths (weights rise over interval k, fall over
    k + 1)."""
    c0, c1 = _cumulative(t_f, x)
    s = edges - t_f[0]
    a0, a1 = _at(t_f, c0, edges), _at(t_f, c1, edges)
    d0, d1 = a0[1:] - a0[:-1], a1[1:] - a1[:-1]
    T = np.diff(edges)
    rise = (d1 - s[:-1, None] * d0) / T[:, None]          # int (s - t_k) x over interval k
    fall = (s[1:, None] * d0 - d1) / T[:, None]           # int (t_k+1 - s) x over interval k
    return (rise[:-1] + fall[1:]) / (0.5 * (T[:-1] + T[1:]))[:, None]
