"""PX4's multicopter rate and attitude loops on one body axis, as sampled-data transfer functions.

The structure is PX4 v1.17's:

- the rate controller (``src/lib/rate_control/rate_control.cpp``) computes the torque set-point
  ``K (P e + I_int - D w_dot)`` with ``e = rate_sp - rate``, the integral updated after the
  output (``I_int[k] = I_int[k-1] + K I e[k] T``), and ``w_dot`` the derivative of the filtered
  rate;
- the rate is the gyro through a 2nd-order Butterworth low-pass at ``IMU_GYRO_CUTOFF``
  (``LowPassFilter2p``, bilinear with pre-warping); ``w_dot`` is the backward difference of that
  filtered rate through a first-order ``AlphaFilter`` at ``IMU_DGYRO_CUTOFF``
  (``VehicleAngularVelocity::FilterAngularAcceleration``);
- both run at the gyro's publication rate (the sensor rate, at most ``IMU_GYRO_RATEMAX``);
- the attitude controller (``AttitudeControl::update``) makes ``rate_sp = MC_*_P * e_att`` (for
  small errors the yaw weight cancels: ``setProportionalGain`` divides the yaw gain by it);
- the torque set-point reaches the actuators through the control allocation, one unit of
  command being a fixed torque (the allocation's normalisation), held for one period.

The plant of an axis is the rigid body ``w_dot = M / I`` (thesis eq. 2.5.14) driven by the
actuators' torques, each a first-order lag of its command (motor eq. 2.3.4, servo eq. 2.3.5):
``M = sum_j c_j u / (tau_j s + 1)``. It is discretised exactly (zero-order hold) at the loop
period, with whole periods of transport delay for the computation and the measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = ["AxisGains", "AxisLoop", "AxisPlant", "LoopMargins", "LoopTiming", "attitude_loop",
           "attitude_step", "margins",
           "rate_loop", "rate_tracking"]


@dataclass(frozen=True)
class AxisPlant:
    """One body axis: inertia and the torque per unit of normalised command, per actuator."""

    axis: str  #: "roll", "pitch" or "yaw"
    inertia: float  #: kg m^2 (diagonal of the inertia tensor)
    torques: tuple[float, ...]  #: N m per unit command of this axis, one per actuator group
    time_constants: tuple[float, ...]  #: s, first-order lag of each group (0: none)

    @property
    def torque_per_unit(self) -> float:
        """Steady torque of one unit of command, N m."""
        return float(sum(self.torques))


@dataclass(frozen=True)
class LoopTiming:
    """Rates, delays and filters of PX4's loop (``IMU_GYRO_CUTOFF``, ``IMU_DGYRO_CUTOFF``)."""

    rate_hz: float = 250.0  #: rate-loop rate: the gyro publication rate
    delay_samples: int = 1  #: periods from gyro sample to the actuators' new command
    attitude_delay_samples: int = 1  #: periods from attitude estimate to the rate set-point
    gyro_cutoff_hz: float = 40.0  #: IMU_GYRO_CUTOFF (0: off)
    dgyro_cutoff_hz: float = 20.0  #: IMU_DGYRO_CUTOFF (0: off)

    @property
    def period(self) -> float:
        """Loop period, s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class AxisGains:
    """PX4's gains of one axis: MC_*RATE_P/I/D/K and MC_*_P."""

    p: float
    i: float
    d: float
    k: float = 1.0
    attitude_p: float = 4.0


@dataclass(frozen=True)
class LoopMargins:
    """Stability margins of one loop, broken at its output."""

    crossover_rad_s: float  #: gain crossover (|L| = 1), rad/s
    phase_margin_deg: float  #: at the crossover
    gain_margin_db: float  #: at the phase crossover (inf if the phase never reaches -180 deg)
    phase_crossover_rad_s: float  #: where the phase is -180 deg (nan if never)


def _butterworth2(fs: float, fc: float) -> tuple[np.ndarray, np.ndarray]:
    """PX4's LowPassFilter2p coefficients (b, a); pass-through when off or above Nyquist."""
    if fc <= 0 or fc >= fs / 2:
        return np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    ohm = math.tan(math.pi * max(fc, fs * 0.001) / fs)
    c = 1.0 + 2.0 * math.cos(math.pi / 4) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4) * ohm + ohm * ohm) / c
    return np.array([b0, 2 * b0, b0]), np.array([1.0, a1, a2])


def _alpha(fs: float, fc: float) -> float:
    """PX4's AlphaFilter coefficient ``dt / (tau + dt)``; 1 (no filter) when off."""
    if fc <= 0 or fc >= fs / 2:
        return 1.0
    dt, tau = 1.0 / fs, 1.0 / (2 * math.pi * fc)
    return dt / (tau + dt)


def _poly(coef: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """sum_k coef[k] z^-k at the points whose inverse is ``zi``."""
    return sum(c * zi ** k for k, c in enumerate(coef))


def _plant_response(plant: AxisPlant, period: float, z: np.ndarray) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """ZOH-exact responses from the held command to the sampled rate and angle."""
    lagged = [(c, t) for c, t in zip(plant.torques, plant.time_constants) if t > 0]
    direct = sum(c for c, t in zip(plant.torques, plant.time_constants) if t <= 0)
    n = len(lagged) + 2  # actuator torques, rate, angle
    a = np.zeros((n, n))
    b = np.zeros(n)
    for j, (c, t) in enumerate(lagged):
        a[j, j] = -1.0 / t
        b[j] = c / t
        a[-2, j] = 1.0 / plant.inertia
    b[-2] = direct / plant.inertia
    a[-1, -2] = 1.0
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = a * period, b * period
    e = expm(m)
    phi, gam = e[:n, :n], e[:n, n]
    mats = z[:, None, None] * np.eye(n) - phi
    x = np.linalg.solve(mats, np.broadcast_to(gam, (len(z), n))[..., None])[..., 0]
    return x[:, -2], x[:, -1]


class AxisLoop:
    """The fixed parts of one axis' loop (plant, delay, filters) at the frequencies ``w``
    (rad/s), so that many gains can be tried cheaply."""

    def __init__(self, plant: AxisPlant, timing: LoopTiming, w: np.ndarray) -> None:
        t = timing.period
        self.w = w
        self.z = np.exp(1j * w * t)
        zi = 1.0 / self.z
        g_rate, g_angle = _plant_response(plant, t, self.z)
        delay = zi ** timing.delay_samples
        self.g_rate, self.g_angle = g_rate * delay, g_angle * delay
        bg, ag = _butterworth2(timing.rate_hz, timing.gyro_cutoff_hz)
        self.gyro = _poly(bg, zi) / _poly(ag, zi)
        al = _alpha(timing.rate_hz, timing.dgyro_cutoff_hz)
        self.deriv = (1.0 - zi) / t * al / (1.0 - (1.0 - al) * zi)
        self.integ = t * zi / (1.0 - zi)
        self.att_delay = zi ** timing.attitude_delay_samples

    def _controller(self, g: AxisGains) -> tuple[np.ndarray, np.ndarray]:
        c_err = g.k * (g.p + g.i * self.integ)          # on the rate error
        return c_err, c_err + g.k * g.d * self.deriv     # and all on the measured rate

    def rate_loop(self, g: AxisGains) -> np.ndarray:
        """Open rate loop broken at the torque set-point: ``C(z) F_gyro(z) G(z) z^-d``."""
        return self._controller(g)[1] * self.gyro * self.g_rate

    def rate_tracking(self, g: AxisGains) -> np.ndarray:
        """Closed rate loop, rate set-point to true rate."""
        c_err, c_meas = self._controller(g)
        return c_err * self.g_rate / (1.0 + c_meas * self.gyro * self.g_rate)

    def attitude_tracking(self, g: AxisGains) -> np.ndarray:
        """Closed attitude loop, attitude set-point to true angle (the attitude estimate
        delayed by the attitude delay, as in :meth:`attitude_loop`)."""
        c_err, c_meas = self._controller(g)
        angle = c_err * self.g_angle / (1.0 + c_meas * self.gyro * self.g_rate)
        return g.attitude_p * angle / (1.0 + g.attitude_p * angle * self.att_delay)

    def attitude_loop(self, g: AxisGains) -> np.ndarray:
        """Open attitude loop broken at the rate set-point: ``MC_*_P z^-d_att`` times the
        closed rate loop from rate set-point to angle."""
        c_err, c_meas = self._controller(g)
        angle = c_err * self.g_angle / (1.0 + c_meas * self.gyro * self.g_rate)
        return g.attitude_p * angle * self.att_delay


def rate_loop(plant: AxisPlant, gains: AxisGains, timing: LoopTiming,
              w: np.ndarray) -> np.ndarray:
    """Open rate loop broken at the torque set-point (see :class:`AxisLoop`)."""
    return AxisLoop(plant, timing, w).rate_loop(gains)


def rate_tracking(plant: AxisPlant, gains: AxisGains, timing: LoopTiming,
                  w: np.ndarray) -> np.ndarray:
    """Closed rate loop, rate set-point to true rate (see :class:`AxisLoop`)."""
    return AxisLoop(plant, timing, w).rate_tracking(gains)


def attitude_loop(plant: AxisPlant, gains: AxisGains, timing: LoopTiming,
                  w: np.ndarray) -> np.ndarray:
    """Open attitude loop broken at the rate set-point (see :class:`AxisLoop`)."""
    return AxisLoop(plant, timing, w).attitude_loop(gains)


def attitude_step(plant: AxisPlant, gains: AxisGains, timing: LoopTiming,
                  seconds: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit attitude-step response of the closed loop at the loop's samples: the inverse
    discrete Fourier transform of the closed loop on the unit circle (at DC the loop, of type
    one, tracks exactly), summed into a step. Returns (t s, angle per unit step)."""
    n = 2 * int(math.ceil(seconds * timing.rate_hz / 2))
    w = 2 * math.pi * timing.rate_hz * np.arange(1, n // 2 + 1) / n
    h = np.concatenate([[1.0], AxisLoop(plant, timing, w).attitude_tracking(gains)])
    impulse = np.fft.irfft(h, n)
    return np.arange(n) * timing.period, np.cumsum(impulse)


def margins(loop: np.ndarray, w: np.ndarray) -> LoopMargins:
    """Crossover, phase and gain margins of an open loop sampled on an increasing grid ``w``.

    With several gain crossovers the one with the least phase margin counts; with several
    phase crossovers the one with the least gain margin.
    """
    mag = np.abs(loop)
    phase = np.degrees(np.unwrap(np.angle(loop)))
    db = 20 * np.log10(mag)
    cross = np.nonzero((db[:-1] >= 0) & (db[1:] < 0))[0]
    if len(cross) == 0:
        wc, pm = math.nan, math.inf
    else:
        cands = [(wk, _wrap(180.0 + ph)) for wk, ph in
                 (_interp(w, db, phase, i, 0.0) for i in cross)]
        wc, pm = min(cands, key=lambda c: c[1])
    gm, w180 = math.inf, math.nan
    shifted = (phase + 180.0) / 360.0
    turns = np.floor(shifted)
    for i in np.nonzero(turns[:-1] != turns[1:])[0]:
        level = 360.0 * max(turns[i], turns[i + 1]) - 180.0
        wp, d = _interp(w, phase, db, i, level)
        if -d < gm:
            gm, w180 = -d, wp
    return LoopMargins(float(wc), float(pm), float(gm), float(w180))


def _wrap(deg: float) -> float:
    """An angle in -180..180 deg."""
    return (deg + 180.0) % 360.0 - 180.0


def _interp(w: np.ndarray, x: np.ndarray, y: np.ndarray, i: int,
            level: float) -> tuple[float, float]:
    """Where ``x`` passes ``level`` between samples i and i+1 (log w), and ``y`` there."""
    f = (level - x[i]) / (x[i + 1] - x[i])
    lw = math.log(w[i]) + f * (math.log(w[i + 1]) - math.log(w[i]))
    return math.exp(lw), float(y[i] + f * (y[i + 1] - y[i]))
