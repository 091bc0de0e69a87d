"""Rebalancing equations of the principal motions (section 2.4.3), for the ALIV3 layout.

Each function returns the actuator setting (thrusts, speeds, tilt angles, PWM) that produces
one net force or moment and nothing else, following the thesis' closed-form solutions.
K = KQ / KT (m) is the torque-to-thrust ratio, d the arm length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.actuators import motor_pwm_for_speed, servo_pwm_for_angle
from tiltquad_px4.model.linear import require_thesis_layout
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["ActuatorSetting", "horizontal_x", "horizontal_y", "pitch_by_tilt",
           "pitch_position_hold", "roll", "roll_position_hold", "vertical", "yaw"]


@dataclass(frozen=True)
class ActuatorSetting:
    """Actuator setting of one principal motion."""

    thrust: np.ndarray  #: T1..T4, N
    omega: np.ndarray  #: rad/s
    servo_angles: np.ndarray  #: phi2, phi4, theta2, theta4, rad
    pwm: np.ndarray  #: motors 1-4 then servos, us (unquantised)


def _setting(v: Vehicle, thrust: list[float], phi2: float = 0.0, phi4: float = 0.0,
             theta2: float = 0.0, theta4: float = 0.0) -> ActuatorSetting:
    t = np.array(thrust, dtype=float)
    if np.any(t < 0):
        raise UserError("this manoeuvre needs a negative thrust on a rotor: ask for less, "
                        "or choose the tilt sign opposite to the requested acceleration")
    kt = np.array([r.propeller.kt for r in v.rotors])
    w = np.sqrt(t / kt)
    ang = np.array([phi2, phi4, theta2, theta4])
    pwm = [motor_pwm_for_speed(r.motor, wi) for r, wi in zip(v.rotors, w)]
    pwm += [servo_pwm_for_angle(s, a) for s, a in zip(v.servos, ang)]
    return ActuatorSetting(thrust=t, omega=w, servo_angles=ang, pwm=np.array(pwm))


def _geometry(v: Vehicle) -> tuple[float, float, float]:
    """(m g0, d, K) of the ALIV3 layout."""
    require_thesis_layout(v)
    r = v.rotors[0]
    return v.mass * v.gravity, abs(r.position[0]), r.propeller.kq / r.propeller.kt


def vertical(v: Vehicle, accel_up: float = 0.0) -> ActuatorSetting:
    """Vertical motion, eqs. 2.4.2-2.4.4: T = m (g0 + a_up) / 4 on every rotor, no tilt
    (``accel_up`` positive upwards; 0 gives the hover thrust m g0 / 4)."""
    require_thesis_layout(v)
    t = v.mass * (v.gravity + accel_up) / 4.0
    return _setting(v, [t] * 4)


def horizontal_x(v: Vehicle, accel: float, theta: float) -> ActuatorSetting:
    """Forward/backward motion, eqs. 2.4.5-2.4.6: theta2 = theta4 = theta,
    T2 = T4 = -m u' / (2 sin theta), T1 = T3 = m g0 / 2 - T4 cos theta."""
    mg, _, _ = _geometry(v)
    t4 = -v.mass * accel / (2.0 * math.sin(theta))
    t1 = mg / 2.0 - t4 * math.cos(theta)
    return _setting(v, [t1, t4, t1, t4], theta2=theta, theta4=theta)


def horizontal_y(v: Vehicle, accel: float, phi: float) -> ActuatorSetting:
    """Sideways motion, eqs. 2.4.7-2.4.8: phi2 = phi4 = phi,
    T2 = T4 = m v' / (2 sin phi), T1 = T3 = m g0 / 2 - T4 cos phi."""
    mg, _, _ = _geometry(v)
    t4 = v.mass * accel / (2.0 * math.sin(phi))
    t1 = mg / 2.0 - t4 * math.cos(phi)
    return _setting(v, [t1, t4, t1, t4], phi2=phi, phi4=phi)


def roll(v: Vehicle, p_dot: float, theta4: float) -> ActuatorSetting:
    """Roll motion, eqs. 2.4.9-2.4.10 (theta4 < 0 for a positive roll acceleration)."""
    mg, d, k = _geometry(v)
    ixx = float(v.inertia[0, 0])
    s4, c4 = math.sin(theta4), math.cos(theta4)
    t4 = -ixx * p_dot / (2.0 * s4 * (d * d / k + k))
    theta2 = math.atan(-k * s4 / (k * c4 - 2.0 * d * s4))
    t2 = -t4 * s4 / math.sin(theta2)
    t1 = mg / 2.0 - t4 * (c4 - d / k * s4)
    return _setting(v, [t1, t2, t1, t4], theta2=theta2, theta4=theta4)


def pitch_by_tilt(v: Vehicle, q_dot: float, phi_star: float) -> ActuatorSetting:
    """Pitch motion by tilting, eqs. 2.4.11-2.4.12: phi4 = -phi2 = phi*,
    T2 = T4 = Iyy q' / (2 K sin phi*), T1 = T3 = m g0 / 2 - T4 cos phi*."""
    mg, _, k = _geometry(v)
    t4 = float(v.inertia[1, 1]) * q_dot / (2.0 * k * math.sin(phi_star))
    t1 = mg / 2.0 - t4 * math.cos(phi_star)
    return _setting(v, [t1, t4, t1, t4], phi2=-phi_star, phi4=phi_star)


def yaw(v: Vehicle, r_dot: float, theta4: float) -> ActuatorSetting:
    """Yaw motion, eqs. 2.4.13-2.4.14 (theta4 > 0 for a positive yaw acceleration)."""
    mg, d, k = _geometry(v)
    izz = float(v.inertia[2, 2])
    s4, c4 = math.sin(theta4), math.cos(theta4)
    t4 = izz * r_dot / (2.0 * s4 * (k * k / d + d))
    theta2 = math.atan(-d * s4 / (d * c4 + 2.0 * k * s4))
    t2 = -t4 * s4 / math.sin(theta2)
    t1 = mg / 2.0 - t4 * (c4 + k / d * s4)
    return _setting(v, [t1, t2, t1, t4], theta2=theta2, theta4=theta4)


def pitch_position_hold(v: Vehicle, pitch: float) -> ActuatorSetting:
    """Hold position with the core pitched, eqs. 2.4.15-2.4.16:
    theta_c = -2 theta on rotors 2 and 4, T = m g0 / (4 cos theta) on all four."""
    mg, _, _ = _geometry(v)
    t = mg / (4.0 * math.cos(pitch))
    return _setting(v, [t] * 4, theta2=-2.0 * pitch, theta4=-2.0 * pitch)


def roll_position_hold(v: Vehicle, roll_angle: float) -> ActuatorSetting:
    """Hold position with the core rolled ("analogous" to eq. 2.4.16):
    phi_c = -2 phi on rotors 2 and 4, T = m g0 / (4 cos phi) on all four."""
    mg, _, _ = _geometry(v)
    t = mg / (4.0 * math.cos(roll_angle))
    return _setting(v, [t] * 4, phi2=-2.0 * roll_angle, phi4=-2.0 * roll_angle)
