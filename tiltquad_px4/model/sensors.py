"""Sensor models of the Pixhawk IMU, magnetometer, barometer and a GPS (thesis section 2.6, 2.7.4).

Every model follows the chain of the thesis' sensor block (section 2.7.4): the ideal reading of
the model equation, plus Gaussian noise, then the datasheet range (saturation) and the
resolution (quantisation).  The noise is added before the saturation so that a reading can never
leave the sensor's range, which is what a real sensor's output register does.

All models are pure functions of the truth values handed to ``sample``; they draw their noise
from the :class:`numpy.random.Generator` given at construction (no global random state), so a
seed makes a run reproducible.  ``sample`` accepts one sample (shape ``(3,)``) or a batch
(shape ``(n, 3)``), which lets a simulator draw a whole control period of 1 kHz IMU samples in one
call.  Each sensor has its own ``rate`` [Hz] and ``period`` [s]; scheduling is the caller's job.

Sign convention: NED world, FRD body.  The accelerometer reads specific force, so a level vehicle
at rest reads about (0, 0, -9.81) m/s^2 (the thesis writes eq. 2.6.1 with the gravity vector
pointing "up" in its figure; the physics is the same).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from tiltquad_px4.model.rotations import cross, ned_to_body

__all__ = ["Accelerometer", "altitude_from_pressure", "BARO_EXPONENT", "BARO_SCALE_HEIGHT_M",
           "Barometer", "EARTH_RADIUS_M", "Gps", "GpsFix", "Gyroscope", "Magnetometer",
           "ned_to_geodetic", "noise_sigma", "pressure_at_altitude", "quantise", "SensorSuite"]

#: ISA barometric formula constants of eq. 2.6.6
BARO_SCALE_HEIGHT_M = 44330.0
BARO_EXPONENT = 5.255
EARTH_RADIUS_M = 6378137.0


def quantise(x: np.ndarray | float, resolution: float) -> np.ndarray | float:
    """Round to the nearest multiple of ``resolution`` (the quantiser block of section 2.7.4)."""
    if resolution <= 0.0:
        return x
    return np.round(np.asarray(x) / resolution) * resolution


def _finish(x: float, lo: float, hi: float, resolution: float) -> float:
    """Saturate and quantise one float exactly as ``quantise(np.clip(x, lo, hi), res)`` does."""
    if x != x:                                     # NaN passes through, as in np.clip
        return x
    x = lo if x < lo else hi if x > hi else x
    return round(x / resolution) * resolution if resolution > 0.0 else x


def noise_sigma(noise_density: float, bandwidth: float) -> float:
    """Per-sample standard deviation of white noise: density * sqrt(bandwidth)."""
    return float(noise_density) * float(np.sqrt(bandwidth))


def pressure_at_altitude(altitude_m: np.ndarray | float, sea_level_pressure: float
                         ) -> np.ndarray | float:
    """Static pressure [Pa] at an altitude above mean sea level [m], eq. 2.6.6 without noise."""
    if not isinstance(altitude_m, float):        # a float stays a float (one sample: faster)
        altitude_m = np.asarray(altitude_m)
    ratio = 1.0 - altitude_m / BARO_SCALE_HEIGHT_M
    return sea_level_pressure * ratio**BARO_EXPONENT


def altitude_from_pressure(pressure_pa: np.ndarray | float, sea_level_pressure: float
                           ) -> np.ndarray | float:
    """Altitude above mean sea level [m] from a pressure [Pa]: the inverse of eq. 2.6.6."""
    if not isinstance(pressure_pa, float):
        pressure_pa = np.asarray(pressure_pa)
    ratio = pressure_pa / sea_level_pressure
    return BARO_SCALE_HEIGHT_M * (1.0 - ratio ** (1.0 / BARO_EXPONENT))


def _finish3(ideal: tuple[float, float, float], sigma: float, rng: np.random.Generator,
             lo: float, hi: float, resolution: float) -> tuple[float, float, float]:
    """One 3-axis reading: ideal + sigma * N(0, 1), saturated, quantised (section 2.7.4)."""
    nx, ny, nz = rng.standard_normal(3).tolist()
    return (_finish(ideal[0] + sigma * nx, lo, hi, resolution),
            _finish(ideal[1] + sigma * ny, lo, hi, resolution),
            _finish(ideal[2] + sigma * nz, lo, hi, resolution))


class Accelerometer:
    """3-axis accelerometer at a lever arm ``r`` from the CG, eq. 2.6.2.

    reading = f_cg + Omega_dot x r + Omega x (Omega x r) + mu_a, saturated to +-range and
    quantised, where f_cg is the specific force at the CG in body axes (R^T (a - g), which for
    a hovering vehicle is the -S^T g^I term of eq. 2.6.2 and for a manoeuvring one adds the
    a^B term of eq. 2.6.1).  The bias b_a is zero (calibrated, section 2.6.1).
    """

    def __init__(self, config: Any, rng: np.random.Generator) -> None:
        self.position = np.asarray(config.position, dtype=float).reshape(3)
        self.range = float(config.range)
        self.sigma = noise_sigma(config.noise_density, config.bandwidth)
        self.resolution = float(config.resolution)
        self.rate = float(config.rate)
        self.period = 1.0 / self.rate
        self._rng = rng
        self._position = tuple(self.position.tolist())

    def ideal(self, specific_force_cg: np.ndarray, rates: np.ndarray,
              angular_acceleration: np.ndarray) -> np.ndarray:
        """Noise-free reading with the lever-arm terms of eq. 2.6.2 [m/s^2]."""
        w = np.asarray(rates, dtype=float)
        r = np.broadcast_to(self.position, w.shape)
        return (np.asarray(specific_force_cg, dtype=float)
                + cross(np.asarray(angular_acceleration, dtype=float), r)
                + cross(w, cross(w, r)))

    def sample(self, specific_force_cg: np.ndarray, rates: np.ndarray,
               angular_acceleration: np.ndarray) -> np.ndarray:
        """One (3,) or a batch (n, 3) of readings [m/s^2], eq. 2.6.2 + section 2.7.4."""
        a = self.ideal(specific_force_cg, rates, angular_acceleration)
        a = a + self.sigma * self._rng.standard_normal(a.shape)
        return quantise(np.clip(a, -self.range, self.range), self.resolution)

    def measure(self, plant: Any) -> tuple[float, float, float]:
        """One reading from a plant's current truth (``specific_force()``, ``rates``, ...).

        The same arithmetic as :meth:`sample` for one sample, in plain floats, returned as a
        tuple (a simulator link reads one sample per period, where array overhead would
        dominate).
        """
        fx, fy, fz = plant.specific_force_floats()
        p, q, r = plant.rates.tolist()
        dp, dq, dr = plant.angular_acceleration.tolist()
        rx, ry, rz = self._position
        # Omega_dot x r and Omega x (Omega x r), eq. 2.6.2
        cx, cy, cz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx
        ideal = (fx + (dq * rz - dr * ry) + (q * cz - r * cy),
                 fy + (dr * rx - dp * rz) + (r * cx - p * cz),
                 fz + (dp * ry - dq * rx) + (p * cy - q * cx))
        return _finish3(ideal, self.sigma, self._rng, -self.range, self.range, self.resolution)


class Gyroscope:
    """3-axis rate gyroscope, eq. 2.6.4: reading = Omega + b_g + mu_g [rad/s]."""

    def __init__(self, config: Any, rng: np.random.Generator) -> None:
        self.range = float(config.range)
        self.sigma = noise_sigma(config.noise_density, config.bandwidth)
        self.resolution = float(config.resolution)
        self.rate = float(config.rate)
        self.period = 1.0 / self.rate
        self.bias = np.asarray(getattr(config, "bias", (0.0, 0.0, 0.0)), dtype=float).reshape(3)
        self._rng = rng

    def sample(self, rates: np.ndarray) -> np.ndarray:
        """One (3,) or a batch (n, 3) of readings [rad/s]."""
        w = np.asarray(rates, dtype=float) + self.bias
        w = w + self.sigma * self._rng.standard_normal(w.shape)
        return quantise(np.clip(w, -self.range, self.range), self.resolution)

    def measure(self, plant: Any) -> tuple[float, float, float]:
        """One reading from a plant's current body rates (:meth:`sample`, as a tuple)."""
        bx, by, bz = self.bias.tolist()
        p, q, r = plant.rates.tolist()
        return _finish3((p + bx, q + by, r + bz), self.sigma, self._rng, -self.range,
                        self.range, self.resolution)


class Magnetometer:
    """3-axis magnetometer, eq. 2.6.5: reading = S^T N^I + mu_m [gauss]."""

    def __init__(self, config: Any, rng: np.random.Generator) -> None:
        self.range = float(config.range)
        self.sigma = float(config.noise_rms)
        self.resolution = float(config.resolution)
        self.rate = float(config.rate)
        self.period = 1.0 / self.rate
        self.field_ned = np.asarray(config.field_ned, dtype=float).reshape(3)
        self._rng = rng

    def ideal(self, rotation: np.ndarray) -> np.ndarray:
        """Earth field in body axes; ``rotation`` is body->NED, (3, 3) or (n, 3, 3)."""
        R = np.asarray(rotation, dtype=float)
        if R.ndim == 2:
            return R.T @ self.field_ned
        return np.einsum("nji,j->ni", R, self.field_ned)

    def sample(self, rotation: np.ndarray) -> np.ndarray:
        """One (3,) or a batch (n, 3) of readings [gauss]."""
        m = self.ideal(rotation)
        m = m + self.sigma * self._rng.standard_normal(m.shape)
        return quantise(np.clip(m, -self.range, self.range), self.resolution)

    def measure(self, plant: Any) -> tuple[float, float, float]:
        """One reading from a plant's current attitude (:meth:`sample`, as a tuple)."""
        ideal = ned_to_body(plant.quaternion, self.field_ned)
        return _finish3(ideal, self.sigma, self._rng, -self.range, self.range, self.resolution)


class Barometer:
    """Static-pressure sensor, eq. 2.6.6: p = p0 (1 - h/44330)^5.255 + mu_b [Pa].

    ``home_altitude`` [m above mean sea level] is the altitude of the NED origin, so the vehicle
    altitude is h = home_altitude - z.
    """

    def __init__(self, config: Any, rng: np.random.Generator, home_altitude: float = 0.0) -> None:
        self.range_min = float(config.range_min)
        self.range_max = float(config.range_max)
        self.sigma = float(config.noise_rms)
        self.resolution = float(config.resolution)
        self.rate = float(config.rate)
        self.period = 1.0 / self.rate
        self.sea_level_pressure = float(config.sea_level_pressure)
        self.home_altitude = float(home_altitude)
        self._rng = rng

    def ideal(self, z_ned: np.ndarray | float) -> np.ndarray | float:
        """Noise-free pressure [Pa] at NED down position ``z_ned`` [m] (a float for a float)."""
        z = z_ned if isinstance(z_ned, float) else np.asarray(z_ned, dtype=float)
        return pressure_at_altitude(self.home_altitude - z, self.sea_level_pressure)

    def sample(self, z_ned: np.ndarray | float) -> np.ndarray | float:
        """One reading (float) or a batch (n,) of readings [Pa]."""
        p = self.ideal(z_ned)
        p = p + self.sigma * self._rng.standard_normal(np.shape(p))
        out = quantise(np.clip(p, self.range_min, self.range_max), self.resolution)
        return float(out) if np.ndim(out) == 0 else out

    def altitude(self, pressure_pa: np.ndarray | float) -> np.ndarray | float:
        """Height above the NED origin [m] (positive up) from a pressure reading."""
        return altitude_from_pressure(pressure_pa, self.sea_level_pressure) - self.home_altitude

    def measure(self, plant: Any) -> float:
        """Reading from a plant's current NED position (:meth:`sample` for one sample)."""
        p = self.ideal(float(plant.position[2])) + self.sigma * float(self._rng.standard_normal())
        return _finish(p, self.range_min, self.range_max, self.resolution)


@dataclass(frozen=True)
class GpsFix:
    """One GPS solution: measured at ``time`` (the truth it reports is ``delay`` older)."""

    time: float
    position_ned: np.ndarray     # m, relative to home
    velocity_ned: np.ndarray     # m/s
    latitude_deg: float
    longitude_deg: float
    altitude_m: float            # above mean sea level


def ned_to_geodetic(position_ned: np.ndarray, home: tuple[float, float, float]
                    ) -> tuple[float, float, float]:
    """Latitude, longitude [deg] and altitude [m] of a NED offset from ``home`` (flat earth)."""
    lat0, lon0, alt0 = home
    n, e, d = (float(v) for v in position_ned)
    lat = lat0 + np.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(e / (EARTH_RADIUS_M * np.cos(np.radians(lat0))))
    return float(lat), float(lon), float(alt0 - d)


class Gps:
    """GPS receiver: position error, white velocity noise and a fixed transport delay.

    The position error is a first-order Gauss-Markov process per axis with the standard
    deviation ``position_noise`` and the correlation time ``correlation_time`` [s]:
    e_k = phi e_{k-1} + sigma sqrt(1 - phi^2) w_k with phi = exp(-dt / tau), started from its
    stationary distribution.  Real receivers wander slowly (tau of tens of seconds) rather than
    jump at every fix; ``correlation_time = 0`` gives white noise.

    ``sample(time, position, velocity)`` stores the truth and returns the fix that reports the
    truth of ``time - delay`` (the newest stored sample not younger than that), or ``None`` while
    the receiver has no sample old enough.  Feed it at least at its ``rate``.
    """

    def __init__(self, config: Any, rng: np.random.Generator,
                 home: tuple[float, float, float] = (38.737, -9.139, 0.0),
                 correlation_time: float = 0.0) -> None:
        if correlation_time < 0:
            raise ValueError(f"correlation_time must be >= 0, got {correlation_time:g}")
        self.rate = float(config.rate)
        self.period = 1.0 / self.rate
        self.delay = float(config.delay)
        self.position_noise = np.asarray(config.position_noise, dtype=float).reshape(3)
        self.velocity_noise = float(config.velocity_noise)
        self.correlation_time = float(correlation_time)
        self.home = tuple(float(h) for h in home)
        self._error: np.ndarray | None = None       # the position error of the last fix
        self._error_time = 0.0
        self._rng = rng
        self._buffer: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def reset(self) -> None:
        """Forget the stored truth and the position error (after a plant reset)."""
        self._buffer.clear()
        self._error = None

    def sample(self, time: float, position_ned: np.ndarray, velocity_ned: np.ndarray
               ) -> GpsFix | None:
        """Store the truth of ``time`` and return the delayed, noisy fix (or ``None``)."""
        self._buffer.append((float(time), np.array(position_ned, dtype=float),
                             np.array(velocity_ned, dtype=float)))
        target = time - self.delay + 1e-9
        chosen = None
        while self._buffer and self._buffer[0][0] <= target:
            chosen = self._buffer.popleft()
        if chosen is None:
            return None
        self._buffer.appendleft(chosen)       # it may still be the newest old-enough sample
        _, pos, vel = chosen
        pos = pos + self._position_error(float(time))
        vel = vel + self.velocity_noise * self._rng.standard_normal(3)
        lat, lon, alt = ned_to_geodetic(pos, self.home)
        return GpsFix(float(time), pos, vel, lat, lon, alt)

    def _position_error(self, time: float) -> np.ndarray:
        """The position error of a fix at ``time``: Gauss-Markov, or white for tau = 0."""
        w = self._rng.standard_normal(3)
        tau = self.correlation_time
        if tau <= 0.0 or self._error is None:
            e = self.position_noise * w                 # white, or the stationary start
        else:
            phi = math.exp(-max(time - self._error_time, 0.0) / tau)
            e = phi * self._error + self.position_noise * math.sqrt(1.0 - phi * phi) * w
        self._error, self._error_time = e, time
        return e

    def measure(self, plant: Any) -> GpsFix | None:
        """Fix from a plant's current time, position and velocity."""
        return self.sample(plant.time, plant.position, plant.velocity)


@dataclass
class SensorSuite:
    """All sensors of a vehicle, sharing one random generator (eqs. 2.6.2-2.6.6)."""

    accelerometer: Accelerometer
    gyroscope: Gyroscope
    magnetometer: Magnetometer
    barometer: Barometer
    gps: Gps

    @classmethod
    def from_vehicle(cls, vehicle: Any, rng: np.random.Generator, home_altitude: float = 0.0,
                     home_lat_lon: tuple[float, float] = (38.737, -9.139),
                     gps_correlation_time: float = 0.0) -> SensorSuite:
        """Build the suite from ``vehicle.sensors`` and a seeded generator (the GPS position
        error white, or Gauss-Markov with ``gps_correlation_time`` [s])."""
        s = vehicle.sensors
        return cls(
            accelerometer=Accelerometer(s.accelerometer, rng),
            gyroscope=Gyroscope(s.gyroscope, rng),
            magnetometer=Magnetometer(s.magnetometer, rng),
            barometer=Barometer(s.barometer, rng, home_altitude=home_altitude),
            gps=Gps(s.gps, rng, home=(home_lat_lon[0], home_lat_lon[1], home_altitude),
                    correlation_time=gps_correlation_time),
        )
