"""Tilt-servo angle <-> PX4 "Peripheral via Actuator Set" value, the one mapping both ways.

PX4 (``src/lib/mixer_module/mixer_module.cpp``, ``output_limit_calc_single``) maps a value of
an Actuator Set function (301-306) linearly from [-1, 1] onto the channel's
[PWM_MAIN_MINn, PWM_MAIN_MAXn]; the centre (trim) parameter applies to Servo functions only.
So the value of a servo angle is its PWM (eq. 2.3.5, ``pwm = trim + angle / Ks``) placed on
the servo's [pwm_min, pwm_max]; a generated airframe gives the channel that min and max.
"""

from __future__ import annotations

import numpy as np

from tiltquad_px4.model.vehicle import Servo

__all__ = ["actuator_set_pwm_range", "actuator_set_value", "angle_of_actuator_set_value",
           "servo_angle_limits"]


def actuator_set_pwm_range(servo: Servo) -> tuple[int, int]:
    """PWM_MAIN_MINn, PWM_MAIN_MAXn of the channel that carries ``servo`` as Actuator Set."""
    return int(round(servo.pwm_min)), int(round(servo.pwm_max))


def servo_angle_limits(servo: Servo) -> tuple[float, float]:
    """(lowest, highest) tilt angle, rad: the vehicle's angle limits within its PWM range."""
    a = servo.gain * (servo.pwm_min - servo.pwm_trim)
    b = servo.gain * (servo.pwm_max - servo.pwm_trim)
    lo, hi = min(a, b), max(a, b)
    return max(lo, servo.angle_min), min(hi, servo.angle_max)


def actuator_set_value(servo: Servo, angle: float | np.ndarray) -> float | np.ndarray:
    """DO_SET_ACTUATOR value in [-1, 1] of a tilt ``angle`` (rad), clipped to the range.

    PWM of eq. 2.3.5, ``trim + angle / Ks``, then PX4's linear map from [min, max] to [-1, 1]
    inverted: ``2 (pwm - min) / (max - min) - 1``.
    """
    lo, hi = actuator_set_pwm_range(servo)
    pwm = servo.pwm_trim + np.asarray(angle, float) / servo.gain
    value = np.clip(2.0 * (pwm - lo) / (hi - lo) - 1.0, -1.0, 1.0)
    return float(value) if np.ndim(value) == 0 else value


def angle_of_actuator_set_value(servo: Servo, value: float | np.ndarray) -> float | np.ndarray:
    """Tilt angle (rad) that PX4's output of Actuator Set ``value`` gives the servo."""
    lo, hi = actuator_set_pwm_range(servo)
    pwm = lo + (np.asarray(value, float) + 1.0) * 0.5 * (hi - lo)
    angle = servo.gain * (pwm - servo.pwm_trim)
    return float(angle) if np.ndim(angle) == 0 else angle
