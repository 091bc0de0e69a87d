"""Wind: a steady wind, Dryden turbulence and a discrete 1-cosine gust, as NED air velocity.

Pure physics, no I/O.  The wind is a property of a run (a scenario's ``[wind]`` table or a
campaign sample), not of the vehicle; it acts on the body through the vehicle's drag model
(:mod:`tiltquad_px4.model.dynamics`, the ``[drag]`` table of the vehicle file).

Turbulence follows the low-altitude Dryden model of MIL-F-8785C (also MIL-HDBK-1797), with the
altitude h in feet inside the formulas:

    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    L_w = h,            L_u = L_v = h / (0.177 + 0.000823 h)^1.2

and the one-sided spectra in temporal frequency omega (rad/s) for an air mass carried past the
vehicle at the speed V (frozen turbulence: V is the mean wind speed for a hovering vehicle):

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_w(omega) = sigma_w^2 (L_w / (pi V)) (1 + 3 (L_w omega / V)^2) / (1 + (L_w omega / V)^2)^2

(Phi_v has Phi_w's form with L_v, sigma_v).  Each component is white noise through its forming
filter, discretised exactly at the sample period and started from its stationary
distribution, so a series has the standard's variance from its first sample.  The axes: u along
the mean wind, v across it (horizontal), w down.

The 1-cosine gust is v_m / 2 (1 - cos(2 pi (t - t_0) / T)) for t_0 <= t <= t_0 + T, the discrete
gust shape of MIL-F-8785C rising over T / 2 to its peak v_m and returning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.polynomial.legendre import leggauss

__all__ = ["dryden_lengths", "dryden_psd", "dryden_sigmas", "FT", "gust_profile",
           "MIN_ALTITUDE_M", "Wind", "wind_series"]

FT = 0.3048  #: metres per foot
#: the low-altitude model's lower bound (10 ft); lower altitudes use it
MIN_ALTITUDE_M = 10 * FT


@dataclass(frozen=True)
class Wind:
    """The wind of one run.

    speed: mean wind [m/s] (W20 of MIL-F-8785C, the wind 20 ft above ground); from_deg: the
    direction it blows from, clockwise from north [deg]; turbulence: Dryden turbulence on
    top of it (intensity from ``speed``, or ``sigma`` [m/s] for sigma_w when > 0); altitude
    [m] for the scale lengths; gust: a 1-cosine gust of peak ``gust_speed`` [m/s] from
    ``gust_from_deg`` starting at ``gust_start`` [s] lasting ``gust_duration`` [s]; length:
    when > 0, the turbulence's scale length [m] on all three axes instead of the standard's.
    """

    speed: float = 0.0
    from_deg: float = 0.0
    turbulence: bool = False
    sigma: float = 0.0
    altitude: float = 2.0
    gust_speed: float = 0.0
    gust_from_deg: float = 0.0
    gust_start: float = 0.0
    gust_duration: float = 1.0
    length: float = 0.0

    @property
    def calm(self) -> bool:
        """No wind, no turbulence, no gust."""
        return self.speed == 0.0 and self.gust_speed == 0.0 and not (
            self.turbulence and self.sigma > 0.0)


def _toward(from_deg: float) -> np.ndarray:
    """NED unit vector of air moving away from the direction ``from_deg``."""
    a = math.radians(from_deg)
    return np.array([-math.cos(a), -math.sin(a), 0.0])


def dryden_sigmas(w20: float, altitude_m: float, sigma_w: float = 0.0
                  ) -> tuple[float, float, float]:
    """(sigma_u, sigma_v, sigma_w) [m/s], MIL-F-8785C low altitude (sigma_w = 0.1 W20)."""
    h = max(altitude_m, MIN_ALTITUDE_M) / FT
    sw = sigma_w if sigma_w > 0.0 else 0.1 * w20
    su = sw / (0.177 + 0.000823 * h) ** 0.4
    return su, su, sw


def dryden_lengths(altitude_m: float) -> tuple[float, float, float]:
    """(L_u, L_v, L_w) [m], MIL-F-8785C low altitude."""
    h = max(altitude_m, MIN_ALTITUDE_M) / FT
    lu = h / (0.177 + 0.000823 * h) ** 1.2
    return lu * FT, lu * FT, h * FT


def dryden_psd(omega: np.ndarray, sigma: float, length: float, speed: float,
               longitudinal: bool) -> np.ndarray:
    """One-sided Dryden spectrum [(m/s)^2 / (rad/s)] at ``omega`` [rad/s] (module docstring)."""
    x = (length * np.asarray(omega, dtype=float) / speed) ** 2
    if longitudinal:
        return sigma ** 2 * (2.0 * length / (math.pi * speed)) / (1.0 + x)
    return sigma ** 2 * (length / (math.pi * speed)) * (1.0 + 3.0 * x) / (1.0 + x) ** 2


def _forming_filter(sigma: float, length: float, speed: float, longitudinal: bool
                    ) -> tuple[float, np.ndarray]:
    """tau = L / V and the output row C of the Dryden forming filter
    H_u = k / (1 + tau s), k = sigma sqrt(2 L / (pi V)), or
    H_w = k (1 + sqrt(3) tau s) / (1 + tau s)^2, k = sigma sqrt(L / (pi V)),
    whose states (:func:`_filter_states`) do not depend on sigma."""
    tau = length / speed
    if longitudinal:
        k = sigma * math.sqrt(2.0 * length / (math.pi * speed))
        return tau, np.array([k / tau])
    k = sigma * math.sqrt(length / (math.pi * speed))
    return tau, np.array([k / tau ** 2, k * math.sqrt(3.0) / tau])


@lru_cache(maxsize=256)
def _filter_states(tau: float, dt: float, longitudinal: bool
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, chol(Qd), chol(P)) of the forming filter's states sampled at ``dt``: x' = -x / tau
    + n (longitudinal) or the controllable canonical form of 1 / (1 + tau s)^2, driven by
    white noise of one-sided unit spectrum over rad/s (two-sided intensity pi).

    Exact discretisation: Phi = exp(A dt) in closed form (a double pole for the second
    order), Qd = pi int_0^dt exp(A s) b b^T exp(A^T s) ds by 8-point Gauss-Legendre (smooth
    integrand: exact to rounding), and the stationary covariance P of the continuous
    Lyapunov equation A P + P A^T + pi b b^T = 0: pi tau / 2, or diag(pi tau^3 / 4, pi tau / 4).
    """
    r = math.exp(-dt / tau)
    nodes, weights = leggauss(8)
    s = 0.5 * dt * (nodes + 1.0)
    e = np.exp(-s / tau)
    if longitudinal:
        phi = np.array([[r]])
        p = np.array([[math.pi * tau / 2.0]])
        g = e[:, None]
    else:
        phi = r * np.array([[1.0 + dt / tau, dt], [-dt / tau ** 2, 1.0 - dt / tau]])
        p = np.diag([math.pi * tau ** 3 / 4.0, math.pi * tau / 4.0])
        g = e[:, None] * np.column_stack([s, 1.0 - s / tau])
    qd = math.pi * (g.T * (0.5 * dt * weights)) @ g
    return phi, np.linalg.cholesky(qd), np.linalg.cholesky(p)


def _filtered_noise(sigma: float, length: float, speed: float, longitudinal: bool,
                    n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of one Dryden component, stationary from the first."""
    tau, c = _forming_filter(sigma, length, speed, longitudinal)
    phi, lq, l0 = _filter_states(tau, dt, longitudinal)
    x = l0 @ rng.standard_normal(len(c))
    w = rng.standard_normal((n, len(c)))
    out = np.empty(n)
    _recursion(phi, lq, c, x, w, out)
    return out


@njit(cache=True)
def _recursion(phi: np.ndarray, lq: np.ndarray, c: np.ndarray, x: np.ndarray, w: np.ndarray,
               out: np.ndarray) -> None:
    """out[k] = c x_k, x_{k+1} = Phi x_k + L w_k (the discretised forming filter)."""
    m = x.shape[0]
    x = x.copy()
    xn = np.empty(m)
    for k in range(out.shape[0]):
        acc = 0.0
        for i in range(m):
            acc += c[i] * x[i]
        out[k] = acc
        for i in range(m):
            v = 0.0
            for j in range(m):
                v += phi[i, j] * x[j] + lq[i, j] * w[k, j]
            xn[i] = v
        for i in range(m):
            x[i] = xn[i]


def gust_profile(t: np.ndarray, peak: float, start: float, duration: float) -> np.ndarray:
    """The 1-cosine gust speed [m/s] at times ``t`` (module docstring)."""
    t = np.asarray(t, dtype=float)
    s = (t - start) / duration
    inside = (s >= 0.0) & (s <= 1.0)
    return np.where(inside, 0.5 * peak * (1.0 - np.cos(2.0 * math.pi * s)), 0.0)


def wind_series(wind: Wind, n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """NED air velocity [m/s] at t_k = k dt, k = 0..n-1, shape (n, 3).

    The steady wind, plus Dryden turbulence in the wind's axes (u along it, v across, w down)
    when ``wind.turbulence``, plus the 1-cosine gust.  ``rng`` draws the turbulence only.
    """
    out = np.zeros((n, 3))
    along = _toward(wind.from_deg)
    out += wind.speed * along
    if wind.turbulence and wind.speed > 0.0:
        sig = dryden_sigmas(wind.speed, wind.altitude, wind.sigma)
        lens = dryden_lengths(wind.altitude) if wind.length <= 0.0 else (wind.length,) * 3
        across = np.array([-along[1], along[0], 0.0])
        for axis, s, ln, lon in zip((along, across, np.array([0.0, 0.0, 1.0])), sig, lens,
                                    (True, False, False)):
            out += np.outer(_filtered_noise(s, ln, wind.speed, lon, n, dt, rng), axis)
    if wind.gust_speed != 0.0:
        g = gust_profile(np.arange(n) * dt, wind.gust_speed, wind.gust_start,
                         wind.gust_duration)
        out += np.outer(g, _toward(wind.gust_from_deg))
    return out
