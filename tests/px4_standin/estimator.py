"""State estimate of the stand-in autopilot -- TEST STAND-IN.

Attitude: complementary filter (gyro integration, accelerometer tilt and magnetometer heading
corrections).  Position/velocity: per-axis Kalman filters (position, velocity, accelerometer
bias) driven by the accelerometer, corrected by the barometer (down) and GPS (north, east).
"""

from __future__ import annotations

import math

import numpy as np

from tiltquad_px4.dynamics import euler_from_quaternion, quaternion_from_euler, rotation_matrix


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


class AxisFilter:
    """Kalman filter of one axis: x = (position, velocity, accel bias), input = acceleration."""

    def __init__(self, accel_noise: float, bias_walk: float) -> None:
        self.x = np.zeros(3)
        self.P = np.diag([1.0, 1.0, 0.1])
        self.qa = accel_noise ** 2
        self.qb = bias_walk ** 2

    def predict(self, accel: float, dt: float) -> None:
        p, v, b = self.x
        a = accel - b
        self.x = np.array([p + v * dt + 0.5 * a * dt * dt, v + a * dt, b])
        F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
        G = np.array([0.5 * dt * dt, dt, 0.0])
        self.P = F @ self.P @ F.T + self.qa * np.outer(G, G) + np.diag([0.0, 0.0, self.qb * dt])

    def correct(self, index: int, value: float, variance: float) -> None:
        H = np.zeros(3)
        H[index] = 1.0
        S = self.P[index, index] + variance
        K = self.P[:, index] / S
        self.x = self.x + K * (value - self.x[index])
        self.P = self.P - np.outer(K, H @ self.P)


class StandInEstimator:
    """Attitude + NED position/velocity from the HIL sensors (stand-in's own estimator)."""

    def __init__(self, vehicle) -> None:
        s = vehicle.sensors
        self.field_ned = np.asarray(s.magnetometer.field_ned, float)
        self.declination = math.atan2(self.field_ned[1], self.field_ned[0])
        self.g = float(vehicle.gravity)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.attitude_ok = False
        self.gyro_bias = np.zeros(3)
        self.axes = [AxisFilter(0.35, 0.02), AxisFilter(0.35, 0.02), AxisFilter(0.35, 0.02)]
        self.baro_var = (float(s.barometer.noise_rms) * 0.085) ** 2 + 0.01   # m^2 (dh/dp)
        self.gps_pos_var = np.asarray(s.gps.position_noise, float) ** 2 + 0.05
        self.gps_vel_var = float(s.gps.velocity_noise) ** 2 + 0.01
        self.baro_ref: float | None = None
        self._baro_init: list[float] = []
        self.gps_ok_since: float | None = None
        self.origin: tuple[float, float, float] | None = None   # lat, lon, alt of the first fix
        self.last_mag = None
        self.accel_ned = np.zeros(3)

    # -- attitude -----------------------------------------------------------------------------
    def _init_attitude(self, accel, mag) -> None:
        fx, fy, fz = accel
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        q0 = quaternion_from_euler(roll, pitch, 0.0)
        m_e = rotation_matrix(q0) @ np.asarray(mag, float)
        yaw = self.declination - math.atan2(m_e[1], m_e[0])
        self.q = quaternion_from_euler(roll, pitch, yaw)
        self.attitude_ok = True

    def update_imu(self, t: float, dt: float, accel, gyro, mag) -> None:
        """One IMU sample (and a magnetometer sample when ``mag`` is not None)."""
        accel = np.asarray(accel, float)
        if mag is not None:
            self.last_mag = np.asarray(mag, float)
        if not self.attitude_ok:
            if self.last_mag is not None:
                self._init_attitude(accel, self.last_mag)
            return
        R = rotation_matrix(self.q)
        w = np.asarray(gyro, float) - self.gyro_bias
        corr = np.zeros(3)
        na = np.linalg.norm(accel)
        if 0.5 * self.g < na < 1.5 * self.g:
            v_meas = -accel / na
            v_est = R[2, :]                                  # R^T e3
            corr += 0.3 * cross3(v_meas, v_est)
        if mag is not None:
            m_e = R @ self.last_mag
            err = math.atan2(m_e[1], m_e[0]) - self.declination   # heading error (measured)
            err = (err + math.pi) % (2 * math.pi) - math.pi
            corr -= 0.5 * err * R[2, :]
        self.gyro_bias -= 0.002 * corr * dt
        w = w + corr
        dq = _qmul(self.q, np.array([0.0, 0.5 * w[0] * dt, 0.5 * w[1] * dt, 0.5 * w[2] * dt]))
        q = self.q + dq
        self.q = q / np.linalg.norm(q)
        # translation prediction
        R = rotation_matrix(self.q)
        a_ned = R @ accel + np.array([0.0, 0.0, self.g])
        self.accel_ned = a_ned
        for i in range(3):
            self.axes[i].predict(a_ned[i], dt)

    def update_baro(self, altitude_m: float) -> None:
        """Barometric altitude [m AMSL]; the first samples set the reference (home)."""
        if self.baro_ref is None:
            self._baro_init.append(altitude_m)
            if len(self._baro_init) >= 10:
                self.baro_ref = float(np.mean(self._baro_init))
            return
        self.axes[2].correct(0, -(altitude_m - self.baro_ref), self.baro_var)

    def update_gps(self, t: float, fix_type: int, north: float, east: float,
                   vel_ned, origin_lla) -> None:
        """A GPS fix already converted to NED metres about the origin."""
        if fix_type < 3:
            self.gps_ok_since = None
            return
        if self.gps_ok_since is None:
            self.gps_ok_since = t
        if self.origin is None:
            self.origin = origin_lla
            self.axes[0].x[0] = north
            self.axes[1].x[0] = east
        self.axes[0].correct(0, north, self.gps_pos_var[0])
        self.axes[1].correct(0, east, self.gps_pos_var[1])
        self.axes[0].correct(1, vel_ned[0], self.gps_vel_var)
        self.axes[1].correct(1, vel_ned[1], self.gps_vel_var)
        self.axes[2].correct(1, vel_ned[2], self.gps_vel_var * 4.0)

    # -- outputs ------------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return np.array([a.x[0] for a in self.axes])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([a.x[1] for a in self.axes])

    @property
    def euler(self) -> np.ndarray:
        return euler_from_quaternion(self.q)

    def position_ok(self, t: float) -> bool:
        return (self.attitude_ok and self.baro_ref is not None and self.gps_ok_since is not None
                and t - self.gps_ok_since >= 1.0)
