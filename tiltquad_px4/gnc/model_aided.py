"""Model-aided altitude estimation: the autopilot's thrust model fused with accelerometer,
barometer and GPS (an improved estimator beyond the thesis' section 4.4).

The autopilot knows what it commands: the PWM of every motor and servo.  Through the vehicle's
actuator and propeller model (eqs. 2.3.4, 2.3.5, 2.3.10, 2.5.14) it predicts the rotor force;
rotated by the estimated attitude that is a prediction of the vertical specific force, which
:class:`ModelAidedAltitudeKf` fuses with the accelerometer's, the barometric height and, when
the vehicle has one, the delayed GPS height and climb rate.  The model's error is estimated as
a thrust scale error and an unmodelled vertical force, both random walks.

The kernels are numba-compiled: the filter runs at the attitude rate inside the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from tiltquad_px4.gnc.estimation import VerticalEstimate
from tiltquad_px4.model.actuators import (
    M_TAU,
    S_RATE,
    S_TAU,
    motor_speed_command,
    servo_angle_target,
    servo_hold,
)
from tiltquad_px4.model.dynamics import R_KT, PlantArrays, thrust_direction

__all__ = ["filter_period", "ModelAidedAltitudeKf", "ModelAidedNoise", "N_STATE",
           "propagate_covariance", "propagate_thrust", "scalar_update", "ThrustModel"]

N_STATE = 4


@njit(cache=True)
def _propagate(pwm: np.ndarray, dt: float, substeps: int, kt: np.ndarray, mass: float,
               rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, w: np.ndarray,
               held: np.ndarray, angles: np.ndarray, mean_angles: np.ndarray,
               out: np.ndarray) -> None:
    """Hold ``pwm`` for ``dt``: motor speeds (exact first-order lag, eq. 2.3.4), servo angles
    (eq. 2.3.5, dead band, rate limit), and the mean body specific force into ``out`` (thrust
    directions of the period's mean servo angles)."""
    nm = rotors.shape[0]
    ns = servos.shape[0]
    h = dt / substeps
    for j in range(ns):
        held[j] = servo_hold(pwm[nm + j], held[j], servos[j])
        tgt = servo_angle_target(held[j], servos[j])
        a = angles[j]
        mean = 0.0
        for _ in range(substeps):
            rate = (tgt - a) / servos[j, S_TAU]
            lim = servos[j, S_RATE]
            step = h * (lim if rate > lim else (-lim if rate < -lim else rate))
            mean += (a + 0.5 * step) / substeps
            a += step
        angles[j] = a
        mean_angles[j] = mean
    out[0] = out[1] = out[2] = 0.0
    for i in range(nm):
        wc = motor_speed_command(pwm[i], motors[i])
        d = w[i] - wc
        r = dt / motors[i, M_TAU]
        e1 = np.exp(-r)
        # mean of w^2 over the period for w = wc + d exp(-t / tau)
        mean_w2 = wc * wc + 2.0 * wc * d * (1.0 - e1) / r + d * d * (1.0 - e1 * e1) / (2.0 * r)
        w[i] = wc + d * e1
        nx, ny, nz = thrust_direction(rotors, i, mean_angles, 0)
        t = kt[i] * mean_w2 / mass
        out[0] += t * nx
        out[1] += t * ny
        out[2] += t * nz


class ThrustModel:
    """The autopilot's model of the rotor force, driven by the commanded PWM.

    Motors: the static map (dead zone, saturation, integer PWM) and first-order lag of
    eq. 2.3.4, propagated exactly over a zero-order-hold period; propellers T = K_T w^2
    (eq. 2.3.10); tilt servos eq. 2.3.5 with dead band and rate limit; thrust directions
    eq. 2.5.14.  ``thrust_error`` scales every K_T of the model (0: the vehicle file's values;
    0.1: a model that predicts 10 % more thrust than the vehicle makes), for robustness
    studies.
    """

    def __init__(self, vehicle: Any, thrust_error: float = 0.0,
                 motor_speeds: np.ndarray | None = None,
                 servo_pwm: np.ndarray | None = None) -> None:
        a = PlantArrays(vehicle)
        self._arrays = a
        self.mass = float(vehicle.mass)
        self.kt = a.rotors[:, R_KT] * (1.0 + float(thrust_error))
        self.w = (np.zeros(a.n_motors) if motor_speeds is None
                  else np.array(motor_speeds, dtype=float))
        self.held = (a.servos[:, 2].copy() if servo_pwm is None
                     else np.array(servo_pwm, dtype=float))
        self.angles = np.array([servo_angle_target(float(h), a.servos[j])
                                for j, h in enumerate(self.held)])
        self._out = np.zeros(3)
        self._mean_angles = self.angles.copy()

    def propagate(self, pwm: np.ndarray, dt: float, substeps: int = 25) -> np.ndarray:
        """Hold ``pwm`` [us] for ``dt`` [s]; returns the mean body specific force F/m [m/s^2]
        over the period (FRD, without gravity)."""
        a = self._arrays
        _propagate(np.asarray(pwm, dtype=np.float64), float(dt), int(substeps), self.kt,
                   self.mass, a.rotors, a.motors, a.servos, self.w, self.held, self.angles,
                   self._mean_angles, self._out)
        return self._out.copy()


@dataclass(frozen=True)
class ModelAidedNoise:
    """Noise of :class:`ModelAidedAltitudeKf` (1 sigma).

    ``scale_walk`` [1/sqrt(s)]: random walk of the thrust model's scale error (K_T drift with
    battery voltage and temperature); ``bias_walk`` [m/s^2/sqrt(s)]: random walk of an
    unmodelled vertical force; ``model_noise`` [m/s^2/sqrt(Hz)]: white acceleration the model
    does not predict; ``scale0``, ``bias0``: the model's error before take-off.
    """

    scale_walk: float = 2e-4
    bias_walk: float = 1e-3
    model_noise: float = 1e-3
    scale0: float = 0.1
    bias0: float = 0.5


@njit(cache=True)
def _scalar_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, innov: float,
                   r: float) -> None:
    """In-place Kalman update with one scalar measurement."""
    n = x.shape[0]
    PH = np.zeros(n)           # P H by loops: numba's @ compiles its BLAS path slowly
    for i in range(n):
        for j in range(n):
            PH[i] += P[i, j] * H[j]
    s = r
    for i in range(n):
        s += H[i] * PH[i]
    for i in range(n):
        k = PH[i] / s
        x[i] += k * innov
        for j in range(n):
            P[i, j] -= k * PH[j]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@njit(cache=True)
def propagate_covariance(F: np.ndarray, P: np.ndarray, out: np.ndarray) -> None:
    """out = F P F^T (the Kalman prediction's covariance) by loops (see _scalar_update)."""
    n = F.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                for m in range(n):
                    acc += F[i, k] * P[k, m] * F[j, m]
            out[i, j] = acc


@njit(cache=True)
def _period(x: np.ndarray, P: np.ndarray, f_m: float, dt: float, y_acc: float,
            y_baro: float, has_baro: bool, g: float, q: np.ndarray, r_acc: float,
            r_baro: float) -> None:
    """One filter period in place: prediction with the thrust model, accelerometer update,
    barometer update.  ``q`` = (model_noise^2, scale_walk^2, bias_walk^2)."""
    a_up = (1.0 + x[2]) * f_m + x[3] - g
    F = np.eye(4)
    F[0, 1] = dt
    F[0, 2] = 0.5 * dt * dt * f_m
    F[0, 3] = 0.5 * dt * dt
    F[1, 2] = dt * f_m
    F[1, 3] = dt
    x[0] += x[1] * dt + 0.5 * a_up * dt * dt
    x[1] += a_up * dt
    Pn = np.zeros((4, 4))
    propagate_covariance(F, P, Pn)
    qv = q[0] * dt
    Pn[0, 0] += qv * dt * dt / 3.0
    Pn[0, 1] += qv * dt / 2.0
    Pn[1, 0] += qv * dt / 2.0
    Pn[1, 1] += qv
    Pn[2, 2] += q[1] * dt
    Pn[3, 3] += q[2] * dt
    for i in range(4):         # not P[:, :] = Pn: 2-D slice assignment takes ~10 s to compile
        for j in range(4):
            P[i, j] = Pn[i, j]
    H = np.zeros(4)
    H[2] = f_m
    H[3] = 1.0
    _scalar_update(x, P, H, y_acc - ((1.0 + x[2]) * f_m + x[3]), r_acc)
    if has_baro:
        H[:] = 0.0
        H[0] = 1.0
        _scalar_update(x, P, H, y_baro - x[0], r_baro)


#: the compiled kernels under public names, for the batched closed loop (sim.batch_kernels)
propagate_thrust = _propagate
scalar_update = _scalar_update
filter_period = _period


class ModelAidedAltitudeKf(VerticalEstimate):
    """Thrust-model-aided altitude KF with accelerometer, barometer and (delayed) GPS.

    x = [h, h_dot, s, b]: height up [m], climb rate up [m/s], thrust-model scale error [-],
    unmodelled vertical specific force [m/s^2].  The thrust model predicts the vertical specific
    force f_m (:class:`ThrustModel`, rotated by the estimated attitude); the true one is
    f = (1 + s) f_m + b, so per period dt

        h_dot' = (1 + s) f_m + b - g                  (prediction, vertical row of eq. 2.5.15)
        y_acc  = (1 + s) f_m + b + n_acc              (accelerometer, vertical, eq. 2.6.2)
        y_baro = h + n_baro                           (barometric height, eq. 2.6.6)
        y_gps  = [h, h_dot](t - delay) + n_gps        (GPS fix, delayed)

    with s and b random walks (:class:`ModelAidedNoise`).  A GPS fix reports the truth of
    ``gps_delay`` seconds ago: the filter keeps its last periods, applies the fix to the
    state of its time and runs the periods since again (exact delayed fusion).
    """

    def __init__(self, gravity: float, baro_sigma_m: float, accel_density: float,
                 noise: ModelAidedNoise = ModelAidedNoise(), h0: float = 0.0,
                 gps_sigma: tuple[float, float] | None = None, gps_delay: float = 0.0) -> None:
        self.g = float(gravity)
        self.noise = noise
        self.x = np.array([float(h0), 0.0, 0.0, 0.0])
        self.P = np.diag([1e-4, 1e-4, noise.scale0 ** 2, noise.bias0 ** 2])
        self.r_baro = float(baro_sigma_m) ** 2
        self.accel_density2 = float(accel_density) ** 2      # (m/s^2)^2 / Hz
        self._q = np.array([noise.model_noise ** 2, noise.scale_walk ** 2,
                            noise.bias_walk ** 2])
        self.gps_r = None if gps_sigma is None else np.array(gps_sigma, dtype=float) ** 2
        self.gps_delay = float(gps_delay)
        self._k = 0                                           # periods run
        self._hist: list = []      # (period index, t_end, x, P, f_m, dt, y_acc, y_baro)
        self._t = 0.0

    def update(self, f_model_up: float, dt: float, accel_up: float,
               baro_height: float | None = None) -> None:
        """One period: the thrust model's mean vertical specific force ``f_model_up`` and the
        accelerometer's ``accel_up`` over the period (up, m/s^2), and a new barometric
        height [m, up] if one arrived."""
        has_b = baro_height is not None
        yb = float(baro_height) if has_b else 0.0
        _period(self.x, self.P, float(f_model_up), float(dt), float(accel_up), yb, has_b,
                self.g, self._q, self.accel_density2 / dt, self.r_baro)
        self._t += dt
        if self.gps_r is not None:
            self._hist.append((self._t, self.x.copy(), self.P.copy(), float(f_model_up),
                               float(dt), float(accel_up), baro_height))
            while len(self._hist) > 1 and self._hist[0][0] < self._t - self.gps_delay - 1e-6:
                self._hist.pop(0)

    def correct_gps(self, height: float, climb_rate: float) -> bool:
        """Fuse a GPS fix (height up [m], climb rate up [m/s]) reporting the truth of
        ``gps_delay`` ago; returns False when the filter has no state of that time yet."""
        if self.gps_r is None or not self._hist:
            return False
        t_fix = self._t - self.gps_delay
        t0, x, P = self._hist[0][0], self._hist[0][1].copy(), self._hist[0][2].copy()
        if abs(t0 - t_fix) > 1e-6:
            return False
        H = np.zeros(N_STATE)
        for i, (y, r) in enumerate(zip((height, climb_rate), self.gps_r)):
            H[:] = 0.0
            H[i] = 1.0
            _scalar_update(x, P, H, float(y) - x[i], float(r))
        self._hist[0] = (t0, x.copy(), P.copy()) + self._hist[0][3:]
        for j in range(1, len(self._hist)):
            t, _, _, f_m, dt, y_acc, y_baro = self._hist[j]
            has_b = y_baro is not None
            _period(x, P, f_m, dt, y_acc, float(y_baro) if has_b else 0.0, has_b, self.g,
                    self._q, self.accel_density2 / dt, self.r_baro)
            self._hist[j] = (t, x.copy(), P.copy(), f_m, dt, y_acc, y_baro)
        self.x, self.P = x, P
        return True

    @property
    def thrust_scale_error(self) -> float:
        """Estimated relative thrust error s of the model (true thrust = (1 + s) model)."""
        return float(self.x[2])

    @property
    def vertical_force_error(self) -> float:
        """Estimated total model error of the vertical specific force, s f + b [m/s^2], at
        hover thrust (f = g)."""
        return float(self.x[2] * self.g + self.x[3])
