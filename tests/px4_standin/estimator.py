"""State estimate of the stand-in autopilot -- TEST STAND-IN.

Attitude: the project's quaternion complementary filter
(:class:`tiltquad_px4.gnc.estimation.QuaternionAttitudeFilter`, 3-D magnetometer model).
Height: the project's accelerometer-aided altitude KF
(:class:`tiltquad_px4.gnc.estimation.AcceleratedAltitudeKf`) on the barometer.
North/east: a small per-axis KF (position, velocity, accel bias) on the accelerometer and GPS
(what PX4's EKF2 does with GPS; the project has no horizontal estimator).
"""

from __future__ import annotations

import numpy as np

from tiltquad_px4.gnc.estimation import (
    AcceleratedAltitudeKf,
    ComplementaryGains,
    QuaternionAttitudeFilter,
)
from tiltquad_px4.model.rotations import rotation_matrix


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
        S = self.P[index, index] + variance
        K = self.P[:, index] / S
        self.x = self.x + K * (value - self.x[index])
        self.P = self.P - np.outer(K, self.P[index, :])


class StandInEstimator:
    """Attitude + NED position/velocity from the HIL sensors."""

    def __init__(self, vehicle) -> None:
        s = vehicle.sensors
        self.g = float(vehicle.gravity)
        # a low accelerometer gain: a multicopter flying position loops accelerates sideways,
        # which would tilt the estimate (PX4's EKF fuses the accelerometer in its model instead)
        self.attitude = QuaternionAttitudeFilter(
            self.g, np.asarray(s.magnetometer.field_ned),
            ComplementaryGains(k_mag=0.6, k_acc=0.3))
        self.attitude_ok = False
        baro_sigma_m = float(s.barometer.noise_rms) * 0.085          # dh/dp near sea level
        self.height = AcceleratedAltitudeKf(baro_sigma_m, accel_sigma=0.01, bias_sigma=0.003)
        self.axes = [AxisFilter(0.35, 0.02), AxisFilter(0.35, 0.02)]
        self.gps_pos_var = np.asarray(s.gps.position_noise, float) ** 2 + 0.05
        self.gps_vel_var = float(s.gps.velocity_noise) ** 2 + 0.01
        self.baro_ref: float | None = None
        self._baro_init: list[float] = []
        self.gps_ok_since: float | None = None
        self.origin: tuple[float, float, float] | None = None   # lat, lon, alt of the first fix
        self.last_mag = None
        self.accel_gps = np.zeros(3)          #: NED, from successive GPS velocities, m/s^2
        self._last_gps_vel: tuple[float, np.ndarray] | None = None

    @property
    def q(self) -> np.ndarray:
        return self.attitude.q

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.attitude.bias

    def update_imu(self, t: float, dt: float, accel, gyro, mag) -> None:
        """One IMU sample (and a magnetometer sample when ``mag`` is not None)."""
        accel = np.asarray(accel, float)
        if mag is not None:
            self.last_mag = np.asarray(mag, float)
        if not self.attitude_ok:
            if self.last_mag is not None:
                self.attitude.initialise(accel, self.last_mag)
                self.attitude_ok = True
            return
        # the horizontal acceleration from the GPS velocity: a tilt-rotor accelerates sideways
        # with a level core, and PX4's EKF2 sees that through GPS velocity fusion
        self.attitude.update(np.asarray(gyro, float), accel,
                             None if mag is None else self.last_mag, dt, self.accel_gps)
        a_ned = rotation_matrix(self.attitude.q) @ accel + np.array([0.0, 0.0, self.g])
        self.height.predict(a_ned[2], dt)
        self.axes[0].predict(a_ned[0], dt)
        self.axes[1].predict(a_ned[1], dt)

    def update_baro(self, altitude_m: float) -> None:
        """Barometric altitude [m AMSL]; the first samples set the reference (home)."""
        if self.baro_ref is None:
            self._baro_init.append(altitude_m)
            if len(self._baro_init) >= 50:
                self.baro_ref = float(np.mean(self._baro_init))
            return
        self.height.correct(altitude_m - self.baro_ref)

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
        v_now = np.array([vel_ned[0], vel_ned[1], 0.0])
        if self._last_gps_vel is not None and t > self._last_gps_vel[0]:
            a = (v_now - self._last_gps_vel[1]) / (t - self._last_gps_vel[0])
            self.accel_gps = 0.5 * self.accel_gps + 0.5 * a
        self._last_gps_vel = (t, v_now)
        for i, (p, v) in enumerate(((north, vel_ned[0]), (east, vel_ned[1]))):
            self.axes[i].correct(0, p, self.gps_pos_var[i])
            self.axes[i].correct(1, v, self.gps_vel_var)

    @property
    def position(self) -> np.ndarray:
        return np.array([self.axes[0].x[0], self.axes[1].x[0], -self.height.height])

    @property
    def velocity(self) -> np.ndarray:
        return np.array([self.axes[0].x[1], self.axes[1].x[1], -self.height.climb_rate])

    @property
    def euler(self) -> np.ndarray:
        return self.attitude.euler

    def position_ok(self, t: float) -> bool:
        return (self.attitude_ok and self.baro_ref is not None and self.gps_ok_since is not None
                and t - self.gps_ok_since >= 2.0)
