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
FINE_DT = 0.002


def fine_grid(t0: float, t1: float, dt: float = FINE_DT) -> np.ndarray:
    """Times ``t0, t0 + dt, ..`` up to and including ``t1``."""
    return t0 + dt * np.arange(int(math.ceil((t1 - t0) / dt)) + 1)


@njit(cache=True)
def _advance(w: np.ndarray, a: np.ndarray, held: np.ndarray, pwm_k: np.ndarray,
             motors: np.ndarray, servos: np.ndarray, em: float, es: float,
             h: float) -> None:
    """Motors and servos over ``h`` seconds with the command ``pwm_k`` held (exact
    exponentials of eqs. 2.3.4-2.3.5: ``em``, ``es`` are exp(-h / tau); the servo rate
    limit applied to the step)."""
    nm = motors.shape[0]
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
    em_dt, es_dt = math.exp(-dt / tau_m), math.exp(-dt / tau_s)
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
                h = stop - t
                if abs(h - dt) < 1e-12:
                    _advance(w, a, held, pwm[k], motors, servos, em_dt, es_dt, h)
                else:
                    _advance(w, a, held, pwm[k], motors, servos, math.exp(-h / tau_m),
                             math.exp(-h / tau_s), h)
                t = stop
            if t_next > t_end:
                break
            k += 1
            for j in range(ns):
                held[j] = servo_hold(pwm[k, nm + j], held[j], servos[j])


def actuator_pwm_states(arrays: PlantArrays, t_cmd: np.ndarray, pwm: np.ndarray,
                        t_f: np.ndarray, tau_m: float, tau_s: float, delay: float = 0.0,
                        with_pwm: bool = True
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Motor speeds, servo angles and every actuator's state in us on the grid ``t_f``.

    Returns ``(w (n, nm) rad/s, a (n, ns) rad, u (n, nm + ns) us)``; ``u`` is the steady
    PWM that would hold each state (motors ``w / Kd + PWM_zero``, servos ``a / Ks + trim``),
    None without ``with_pwm``.
    """
    nm, ns = arrays.n_motors, arrays.n_servos
    w = np.empty((t_f.size, nm))
    a = np.empty((t_f.size, ns))
    _simulate(np.ascontiguousarray(t_cmd, float), np.ascontiguousarray(pwm, float), t_f,
              arrays.motors, arrays.servos, float(tau_m), float(tau_s), float(delay), w, a)
    if not with_pwm:
        return w, a, None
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


@njit(cache=True)
def _interval_integrals(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray,
                        d0: np.ndarray, d1: np.ndarray) -> None:
    """Per interval k (``edges[k] .. edges[k + 1]``): the integral of ``x`` (linear between
    grid points) into ``d0[k]`` and of (s - edges[k]) x into ``d1[k]``, in one pass."""
    n_int = edges.size - 1
    k = 0
    while k < n_int and edges[k + 1] <= t_f[0]:
        k += 1
    for n in range(t_f.size - 1):
        t0, t1 = t_f[n], t_f[n + 1]
        u = max(t0, edges[0])
        while k < n_int and u < t1:
            v = min(t1, edges[k + 1])
            if v > u:
                h = v - u
                fu, fv = (u - t0) / (t1 - t0), (v - t0) / (t1 - t0)
                su = u - edges[k]
                for c in range(x.shape[1]):
                    xu = x[n, c] + (x[n + 1, c] - x[n, c]) * fu
                    xv = x[n, c] + (x[n + 1, c] - x[n, c]) * fv
                    d0[k, c] += 0.5 * h * (xu + xv)
                    d1[k, c] += su * h * 0.5 * (xu + xv) + h * h * (xu + 2.0 * xv) / 6.0
            if v >= edges[k + 1]:
                k += 1
            u = v
        if k >= n_int:
            break


def _integrals(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    d0 = np.zeros((edges.size - 1, x.shape[1]))
    d1 = np.zeros_like(d0)
    _interval_integrals(t_f, np.ascontiguousarray(x, dtype=np.float64),
                        np.ascontiguousarray(edges, dtype=np.float64), d0, d1)
    return d0, d1


def box_means(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Means of ``x`` over the intervals ``edges[k] .. edges[k + 1]``."""
    d0, _ = _integrals(t_f, x, edges)
    return d0 / np.diff(edges)[:, None]


def ramp_means(t_f: np.ndarray, x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per pair of neighbouring intervals k, k + 1: the weighted mean of ``x`` that the
    difference of the interval means of its integral measures, ``(m[k+1] - m[k]) / T``
    with T the mean of the two interval lengths (weights rise over interval k, fall over
    k + 1)."""
    d0, d1 = _integrals(t_f, x, edges)
    T = np.diff(edges)[:, None]
    rise = d1 / T                       # int (s - t_k) x over interval k, over T_k
    fall = (T * d0 - d1) / T            # int (t_k+1 - s) x over interval k, over T_k
    return (rise[:-1] + fall[1:]) / (0.5 * (T[:-1] + T[1:]))
