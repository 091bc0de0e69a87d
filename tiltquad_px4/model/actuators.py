"""Actuator models: motor + ESC (eq. 2.3.4), tilt servo (eq. 2.3.5), propeller (eqs. 2.3.10-11).

The command kernels (saturation, dead zone/band, integer PWM, static gain) are numba-compiled
and work on packed parameter rows (see :func:`motor_row` and :func:`servo_row`) so that the
plant step can call them; the first-order lags themselves are part of the plant's state
derivative (``dynamics.rhs``). Plain-Python twins for single values (``steady_*``) serve
trim and tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from tiltquad_px4.model.vehicle import Motor, Propeller, Servo

__all__ = ["motor_pwm_for_speed", "motor_row", "motor_speed_command", "quantise_pwm",
           "servo_angle_target", "servo_hold", "servo_pwm_for_angle", "servo_row",
           "steady_motor_speed", "steady_servo_angle", "thrust", "torque"]

# packed motor row: pwm_min, pwm_max, pwm_zero, dead_zone, gain, tau, resolution
M_MIN, M_MAX, M_ZERO, M_DEAD, M_GAIN, M_TAU, M_RES = range(7)
# packed servo row: pwm_min, pwm_max, trim, gain, angle_min, angle_max, dead_band, tau, rate, res
S_MIN, S_MAX, S_TRIM, S_GAIN, S_AMIN, S_AMAX, S_DEAD, S_TAU, S_RATE, S_RES = range(10)


def motor_row(m: Motor) -> np.ndarray:
    """Pack a :class:`Motor` for the kernels."""
    return np.array(
        [m.pwm_min, m.pwm_max, m.pwm_zero, m.dead_zone_us, m.gain, m.time_constant,
         m.pwm_resolution],
        dtype=np.float64,
    )


def servo_row(s: Servo) -> np.ndarray:
    """Pack a :class:`Servo` for the kernels (angles in rad)."""
    return np.array(
        [s.pwm_min, s.pwm_max, s.pwm_trim, s.gain, s.angle_min, s.angle_max, s.dead_band_us,
         s.time_constant, s.rate_limit, s.pwm_resolution],
        dtype=np.float64,
    )


@njit(cache=True, inline='always')
def quantise_pwm(pwm: float, lo: float, hi: float, resolution: float) -> float:
    """Saturate to [lo, hi], then round to the PWM resolution (section 2.7.1)."""
    if pwm != pwm:  # NaN: treat as the lowest command
        pwm = lo
    if pwm < lo:
        pwm = lo
    elif pwm > hi:
        pwm = hi
    if resolution > 0.0:
        pwm = np.floor(pwm / resolution + 0.5) * resolution
    return pwm


@njit(cache=True, inline='always')
def motor_speed_command(pwm: float, row: np.ndarray) -> float:
    """Steady-state speed (rad/s) for a PWM command: saturation, dead zone, integer PWM,
    then the static gain of eq. 2.3.4, w = Kd (PWM - PWM_zero)."""
    p = quantise_pwm(pwm, row[M_MIN], row[M_MAX], row[M_RES])
    if p < row[M_DEAD]:
        return 0.0
    w = row[M_GAIN] * (p - row[M_ZERO])
    return w if w > 0.0 else 0.0


@njit(cache=True, inline='always')
def servo_hold(pwm: float, held: float, row: np.ndarray) -> float:
    """The PWM the servo acts on: saturated, integer, and unchanged while the new command
    stays within the dead band of the held one (section 2.7.2)."""
    p = quantise_pwm(pwm, row[S_MIN], row[S_MAX], row[S_RES])
    if abs(p - held) > row[S_DEAD]:
        return p
    return held


@njit(cache=True, inline='always')
def servo_angle_target(held: float, row: np.ndarray) -> float:
    """Steady-state tilt angle (rad) of eq. 2.3.5: Ks (PWM - trim), limited to the range."""
    a = row[S_GAIN] * (held - row[S_TRIM])
    if a < row[S_AMIN]:
        return row[S_AMIN]
    if a > row[S_AMAX]:
        return row[S_AMAX]
    return a


def thrust(prop: Propeller, w: float | np.ndarray) -> float | np.ndarray:
    """Propeller thrust T = KT w^2, N (eq. 2.3.10)."""
    return prop.kt * np.square(w)


def torque(prop: Propeller, w: float | np.ndarray) -> float | np.ndarray:
    """Propeller drag torque Q = KQ w^2, N m (eq. 2.3.11)."""
    return prop.kq * np.square(w)


def steady_motor_speed(motor: Motor, pwm: float) -> float:
    """Steady-state motor speed for a PWM command (eq. 2.3.4 at s = 0), rad/s."""
    return float(motor_speed_command(float(pwm), motor_row(motor)))


def motor_pwm_for_speed(motor: Motor, w: float) -> float:
    """Inverse static map (unquantised PWM for speed ``w``); inverse of eq. 2.3.4 at s = 0."""
    return motor.pwm_zero + w / motor.gain


def steady_servo_angle(servo: Servo, pwm: float) -> float:
    """Steady-state servo angle for a PWM command (eq. 2.3.5 at s = 0), rad."""
    row = servo_row(servo)
    held = servo_hold(float(pwm), -1e9, row)
    return float(servo_angle_target(held, row))


def servo_pwm_for_angle(servo: Servo, angle: float) -> float:
    """Inverse static map: unquantised PWM for a tilt angle (rad)."""
    return servo.pwm_trim + angle / servo.gain
