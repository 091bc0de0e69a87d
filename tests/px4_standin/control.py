"""PX4-style cascaded controllers and the allocation of the stand-in -- TEST STAND-IN.

Position P -> velocity PI -> thrust vector -> attitude P (quaternion error) -> rate PI ->
torque -> allocation.  The allocation is the pseudo-inverse of the vehicle's linearised
effectiveness (roll, pitch, yaw moments and vertical force per us of PWM about the hover
trim, :func:`tiltquad_px4.linear.linearize`), so the servos take the yaw as on the ALIV3.
"""

from __future__ import annotations

import math

import numpy as np

from tiltquad_px4.dynamics import rotation_matrix
from tiltquad_px4.linear import linearize


def _qconj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quaternion_from_matrix(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


class Allocation:
    """Torque + collective thrust -> PWM through the linearised effectiveness about hover."""

    def __init__(self, vehicle) -> None:
        lin = linearize(vehicle)
        self.trim_pwm = np.asarray(lin.trim.pwm, float)
        E = np.asarray(lin.effectiveness, float)
        self.B = E[[0, 1, 2, 5], :]                 # Mx, My, Mz, Fz per us
        self.pinv = np.linalg.pinv(self.B)
        self.mass = float(vehicle.mass)
        self.g = float(vehicle.gravity)
        self.lo = np.array([r.motor.pwm_min for r in vehicle.rotors]
                           + [s.pwm_min for s in vehicle.servos], float)
        self.hi = np.array([r.motor.pwm_max for r in vehicle.rotors]
                           + [s.pwm_max for s in vehicle.servos], float)
        self.n_motors = vehicle.n_motors
        # full collective thrust (all motors at pwm_max, steady state) for thrust 0..1 setpoints
        tmax = 0.0
        for r in vehicle.rotors:
            m = r.motor
            w = m.gain * (m.pwm_max - m.pwm_zero)
            tmax += r.propeller.kt * w * w
        self.max_thrust = tmax
        self.hover_thrust = self.mass * self.g / tmax

    def pwm(self, torque, thrust_n: float) -> np.ndarray:
        """PWM for body torques [N m] and a collective thrust [N] (up, along -z body)."""
        wrench = np.array([torque[0], torque[1], torque[2], -thrust_n + self.mass * self.g])
        return np.clip(self.trim_pwm + self.pinv @ wrench, self.lo, self.hi)


class CascadedController:
    """Position -> velocity -> attitude -> rate loops (PX4's multicopter structure)."""

    def __init__(self, vehicle) -> None:
        self.inertia = np.asarray(vehicle.inertia, float)
        self.mass = float(vehicle.mass)
        self.g = float(vehicle.gravity)
        self.alloc = Allocation(vehicle)
        self.att_p = np.array([4.0, 4.0, 2.5])
        self.rate_p = np.array([9.0, 9.0, 6.0])
        self.rate_i = np.array([2.0, 2.0, 1.0])
        self.rate_max = np.radians([180.0, 180.0, 200.0])
        self.pos_p = np.array([0.6, 0.6, 1.2])
        self.vel_p = np.array([1.2, 1.2, 4.0])
        self.vel_i = np.array([0.2, 0.2, 1.5])
        self.vel_max = np.array([1.0, 1.0, 1.0])
        self.tilt_max = math.radians(25.0)
        self.reset()

    def reset(self) -> None:
        self.rate_int = np.zeros(3)
        self.vel_int = np.zeros(3)

    def position(self, pos, vel, pos_sp, yaw_sp: float, dt: float, vz_sp_override=None):
        """Position/velocity loops -> (attitude quaternion setpoint, thrust [N])."""
        vel_sp = np.clip(self.pos_p * (np.asarray(pos_sp) - pos), -self.vel_max, self.vel_max)
        if vz_sp_override is not None:
            vel_sp[2] = vz_sp_override
        err = vel_sp - vel
        self.vel_int = np.clip(self.vel_int + err * dt, -2.0, 2.0)
        acc_sp = self.vel_p * err + self.vel_i * self.vel_int
        f = self.mass * (acc_sp - np.array([0.0, 0.0, self.g]))     # NED force wanted
        if f[2] > -0.1 * self.mass * self.g:
            f[2] = -0.1 * self.mass * self.g
        horiz = math.hypot(f[0], f[1])
        max_h = -f[2] * math.tan(self.tilt_max)
        if horiz > max_h:
            f[0] *= max_h / horiz
            f[1] *= max_h / horiz
        z_b = -f / np.linalg.norm(f)
        x_c = np.array([math.cos(yaw_sp), math.sin(yaw_sp), 0.0])
        y_b = cross3(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        x_b = cross3(y_b, z_b)
        q_sp = quaternion_from_matrix(np.column_stack([x_b, y_b, z_b]))
        return q_sp, float(np.linalg.norm(f))

    def attitude(self, q, rates, q_sp, thrust_n: float, dt: float):
        """Attitude + rate loops -> PWM of all actuators."""
        q_err = _qmul(_qconj(q), q_sp)
        if q_err[0] < 0:
            q_err = -q_err
        rate_sp = np.clip(2.0 * self.att_p * q_err[1:], -self.rate_max, self.rate_max)
        err = rate_sp - rates
        self.rate_int = np.clip(self.rate_int + err * dt, -0.5, 0.5)
        alpha = self.rate_p * err + self.rate_i * self.rate_int
        w = np.asarray(rates)
        torque = self.inertia @ alpha + cross3(w, self.inertia @ w)
        return self.alloc.pwm(torque, thrust_n), rotation_matrix(q)
