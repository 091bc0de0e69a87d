"""What the simulator tells PX4 each sensor period: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION.

The readings come from the project's sensor models (:mod:`tiltquad_px4.model.sensors`, thesis
section 2.6) evaluated on the plant's truth; this module only schedules them at their rates and
puts them in PX4's units and frames (PX4's SimulatorMavlink.cpp):

- IMU (accel + gyro groups) in every HIL_SENSOR, i.e. at the sensor rate (250 Hz default),
  averaged over the period's plant steps, the accelerometer within PX4's +-16 g;
- magnetometer and barometer groups when their own period is due (whole groups, as PX4
  tests ``(fields_updated & G) == G``); pressure in hPa, pressure altitude in m, temperature;
- HIL_GPS at the GPS rate, through the model's delay line; fix 3D after ``gps_fix_delay_s``;
- HIL_STATE_QUATERNION (ground truth) only at the interval PX4 asks for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl_bridge.link import (
    ACCEL_FIELDS,
    BARO_FIELDS,
    GYRO_FIELDS,
    MAG_FIELDS,
    MavlinkLink,
)
from tiltquad_px4.model.rotations import ned_to_body
from tiltquad_px4.model.sensors import SensorSuite, altitude_from_pressure, ned_to_geodetic

__all__ = ["GPS_UTC_START_US", "PX4_ACCEL_RANGE", "Schedule", "SensorFeed", "SensorSample"]

#: m/s^2: PX4's accelerometer range, +-16 g: its IMU drivers configure it (MPU6000.hpp,
#: AFS_SEL_16G) and SimulatorMavlink.cpp declares it for HIL_SENSOR (ACCEL_FIFO_RANGE)
PX4_ACCEL_RANGE = 16.0 * 9.80665

#: UTC time of simulated time zero in HIL_GPS (PX4 stores it as time_utc_usec): 2026-01-01
GPS_UTC_START_US = 1_767_225_600_000_000


class Schedule:
    """A periodic event on a simulated clock: due at t0, t0 + T, ... (never more often)."""

    def __init__(self, period_us: float, first_us: float = 0.0) -> None:
        self.period_us = float(period_us)
        self.next_us = float(first_us)

    def due(self, t_us: int) -> bool:
        """True (and advance) when the event is due at ``t_us``."""
        if self.period_us <= 0 or t_us < self.next_us:
            return False
        self.next_us += self.period_us
        if self.next_us <= t_us:                    # fell behind: keep the rate, not the phase
            self.next_us = t_us + self.period_us
        return True


@dataclass(slots=True)
class SensorSample:
    """The readings sent in one sensor period (None where a sensor was not due)."""

    time_us: int
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    mag: tuple[float, float, float] | None
    pressure_pa: float | None
    temperature_c: float | None
    gps: object | None          # tiltquad_px4.model.sensors.GpsFix
    fields_updated: int


class SensorFeed:
    """Builds the simulator -> PX4 messages of each sensor period from a plant.

    Parameters
    ----------
    vehicle : Vehicle
        Sensor parameters (``vehicle.sensors``).
    home : Home
        Geodetic origin of the NED frame.
    rng : numpy.random.Generator
        Noise source (seeded: a run is reproducible).
    noise : bool
        False makes every reading noise-free (PX4 then flags them stale: for tests only).
    gps_rate_hz : float or None
        HIL_GPS rate (None: the vehicle's GPS rate).
    gps_fix_delay_s : float
        Simulated time before the receiver reports a 3D fix (before it: no fix).
    gps_correlation_time_s : float
        Correlation time of the GPS position error (0: white noise).
    gps : bool
        False: no HIL_GPS at all (flights on motion capture).
    mocap : MocapStream or None
        The simulated motion-capture stream, fed each period (:mod:`sitl_bridge.mocap_stream`).
    """

    def __init__(self, vehicle, home, rng: np.random.Generator, *, noise: bool = True,
                 gps_rate_hz: float | None = None, gps_fix_delay_s: float = 0.5,
                 gps_correlation_time_s: float = 0.0, gps: bool = True, mocap=None) -> None:
        self.home = home
        self.mocap = mocap
        self.suite = SensorSuite.from_vehicle(
            vehicle, rng, home_altitude=home.altitude_m,
            home_lat_lon=(home.latitude_deg, home.longitude_deg),
            gps_correlation_time=gps_correlation_time_s)
        # PX4 runs the accelerometer at +-16 g whatever the vehicle file's setting: a touch-down
        # beyond +-2 g must reach PX4's integration whole
        acc = self.suite.accelerometer
        acc.range = max(acc.range, PX4_ACCEL_RANGE)
        if not noise:
            for s in (self.suite.accelerometer, self.suite.gyroscope,
                      self.suite.magnetometer, self.suite.barometer):
                s.sigma = 0.0
            self.suite.gps.position_noise = np.zeros(3)
            self.suite.gps.velocity_noise = 0.0
        s = vehicle.sensors
        self.mag_schedule = Schedule(1e6 / s.magnetometer.rate)
        self.baro_schedule = Schedule(1e6 / s.barometer.rate)
        self.gps_schedule = Schedule(1e6 / (gps_rate_hz or s.gps.rate) if gps else 0.0)
        self.state_schedule = Schedule(0.0)          # off until PX4 asks (SET_MESSAGE_INTERVAL)
        self.gps_fix_delay_us = gps_fix_delay_s * 1e6
        noise_h = float(np.hypot(*np.asarray(s.gps.position_noise, float)[:2]))
        self.eph_m = max(noise_h, 0.3)
        self.epv_m = max(float(np.asarray(s.gps.position_noise, float)[2]), 0.4)
        self.sea_level_pressure = float(s.barometer.sea_level_pressure)
        # flat earth about home, as tiltquad_px4.model.sensors.ned_to_geodetic (precomputed)
        self._lat0, self._lon0, self._alt0 = home.as_tuple()
        self._deg_per_m_n = float(ned_to_geodetic((1.0, 0.0, 0.0), home.as_tuple())[0]
                                  - self._lat0)
        self._deg_per_m_e = float(ned_to_geodetic((0.0, 1.0, 0.0), home.as_tuple())[1]
                                  - self._lon0)

    def set_state_interval(self, interval_us: float, now_us: int) -> None:
        """PX4's SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION (<= 0: off)."""
        self.state_schedule = Schedule(max(interval_us, 0.0), now_us)

    def sample(self, plant, t_us: int) -> SensorSample:
        """Readings due at ``t_us`` from the plant's current truth; the IMU's from its mean
        over the sensor period where the plant keeps one (:mod:`sitl_bridge.imu_period`)."""
        su = self.suite
        imu = getattr(plant, "period_imu", plant)
        accel = su.accelerometer.measure(imu)
        gyro = su.gyroscope.measure(imu)
        fields = ACCEL_FIELDS | GYRO_FIELDS
        mag = pressure = temperature = gps = None
        if self.mag_schedule.due(t_us):
            mag = su.magnetometer.measure(plant)
            fields |= MAG_FIELDS
        if self.baro_schedule.due(t_us):
            pressure = su.barometer.measure(plant)
            altitude = self._alt0 - float(plant.position[2])
            temperature = 15.0 - 0.0065 * altitude          # ISA lapse rate
            fields |= BARO_FIELDS
        if self.gps_schedule.due(t_us):
            gps = su.gps.measure(plant)
        if self.mocap is not None:
            self.mocap.update(t_us, plant)
        return SensorSample(t_us, accel, gyro, mag, pressure, temperature, gps, fields)

    def encode(self, link: MavlinkLink, plant, s: SensorSample) -> bytes:
        """The bytes to send for one sample: HIL_SENSOR, then HIL_GPS / HIL_STATE_QUATERNION."""
        zero = (0.0, 0.0, 0.0)
        if s.pressure_pa is not None:
            p_hpa = s.pressure_pa / 100.0
            p_alt = altitude_from_pressure(s.pressure_pa, self.sea_level_pressure)
        else:
            p_hpa = p_alt = 0.0
        out = link.hil_sensor(s.time_us, s.accel, s.gyro, s.mag if s.mag is not None else zero,
                              p_hpa, p_alt, s.temperature_c or 0.0, s.fields_updated)
        if s.gps is not None:
            fix = 3 if s.time_us >= self.gps_fix_delay_us else 0
            g = s.gps
            out += link.hil_gps(GPS_UTC_START_US + s.time_us, fix, g.latitude_deg,
                                g.longitude_deg, g.altitude_m,
                                self.eph_m, self.epv_m, g.velocity_ned)
        if self.state_schedule.due(s.time_us):
            n, e, d = plant.position.tolist()
            lat = self._lat0 + n * self._deg_per_m_n
            lon = self._lon0 + e * self._deg_per_m_e
            alt = self._alt0 - d
            accel_body = ned_to_body(plant.quaternion, plant.acceleration)
            out += link.hil_state_quaternion(s.time_us, plant.quaternion, plant.rates, lat, lon,
                                             alt, plant.velocity, accel_body)
        return out
