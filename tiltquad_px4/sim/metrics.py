"""Tracking and step-response metrics: the one code path for simulation, bridge runs and logs.

Pure functions of numpy arrays (no I/O). Times are in seconds; signal units are whatever the
caller passes (the callers convert to degrees where they report degrees).

Definitions (the classical ones, e.g. Ogata, *Modern Control Engineering*, sec. 5-3):

* rise time: 10 % to 90 % of the step, first crossings after the step;
* settling time: from the step until the response enters, and stays in, a band of 2 % of the
  step size around the target;
* overshoot: peak excursion beyond the target in the direction of the step, in % of the step;
* steady-state error: target minus the mean response over the last 10 % of the window.

The target is the reference's new value (``relative_to="reference"``, default) or the
response's own final value (``relative_to="final"``, as MATLAB's ``stepinfo``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "ErrorStats",
    "Step",
    "StepMetrics",
    "TrackingMetrics",
    "detect_steps",
    "error_stats",
    "lag_xcorr",
    "resample",
    "step_response",
    "tracking_error",
    "tracking_metrics",
    "wrap_angle",
]


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi).

    Parameters
    ----------
    a : array_like
        Angles in rad.

    Returns
    -------
    ndarray
        ``(a + pi) mod 2 pi - pi``.
    """
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def resample(t_src: np.ndarray, x_src: np.ndarray, t_dst: np.ndarray,
             angle: bool = False) -> np.ndarray:
    """Linear interpolation of a signal onto other times (NaN outside the source's range).

    Parameters
    ----------
    t_src, x_src : ndarray
        Source times (increasing) and values; NaN samples are dropped first.
    t_dst : ndarray
        Times wanted.
    angle : bool
        Interpolate an angle in rad through its unwrapped form, result wrapped to [-pi, pi).

    Returns
    -------
    ndarray
        Values at ``t_dst``.
    """
    t_src = np.asarray(t_src, dtype=float)
    x_src = np.asarray(x_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    ok = np.isfinite(x_src) & np.isfinite(t_src)
    t_src, x_src = t_src[ok], x_src[ok]
    out = np.full(t_dst.shape, np.nan)
    if t_src.size == 0:
        return out
    if angle:
        x_src = np.unwrap(x_src)
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    out[inside] = np.interp(t_dst[inside], t_src, x_src)
    return wrap_angle(out) if angle else out


def tracking_error(reference: np.ndarray, measured: np.ndarray, angle: bool = False) -> np.ndarray:
    """Tracking error ``reference - measured`` (wrapped to [-pi, pi) for angles such as yaw)."""
    e = np.asarray(reference, dtype=float) - np.asarray(measured, dtype=float)
    return wrap_angle(e) if angle else e


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of an error signal (NaN samples ignored).

    Attributes
    ----------
    rmse, mean_abs, max_abs : float
        Root mean square, mean absolute and maximum absolute error (NaN if no sample).
    n : int
        Number of finite samples used.
    """

    rmse: float
    mean_abs: float
    max_abs: float
    n: int


def error_stats(error: np.ndarray) -> ErrorStats:
    """RMSE, mean absolute and maximum absolute value of an error signal.

    Parameters
    ----------
    error : ndarray
        Error samples; NaN ignored.

    Returns
    -------
    ErrorStats
    """
    e = np.asarray(error, dtype=float).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        return ErrorStats(math.nan, math.nan, math.nan, 0)
    a = np.abs(e)
    return ErrorStats(float(np.sqrt(np.mean(e * e))), float(a.mean()), float(a.max()), int(e.size))


def _uniform(t: np.ndarray, *xs: np.ndarray, dt: float | None = None):
    """Resample signals on a common uniform grid spanning ``t`` (median step by default)."""
    t = np.asarray(t, dtype=float)
    if dt is None:
        d = np.diff(t)
        d = d[d > 0]
        dt = float(np.median(d)) if d.size else 0.0
    if dt <= 0 or t.size < 2:
        return None, dt, ()
    n = int(math.floor((t[-1] - t[0]) / dt * (1 + 1e-12))) + 1
    grid = np.minimum(t[0] + dt * np.arange(n), t[-1])
    return grid, dt, tuple(resample(t, x, grid) for x in xs)


def lag_xcorr(t: np.ndarray, reference: np.ndarray, measured: np.ndarray,
              max_lag_s: float = 1.0, angle: bool = False, dt: float | None = None,
              min_correlation: float = 0.0) -> float:
    """Delay of ``measured`` behind ``reference`` from the peak of their cross-correlation.

    Both signals are sampled at the times ``t`` (resampled on a uniform grid of step ``dt``,
    default the median time step), their means removed, and the lag maximising the
    cross-correlation within ``+-max_lag_s`` is refined by a parabola through the peak.

    Parameters
    ----------
    t : ndarray
        Sample times in s (increasing).
    reference, measured : ndarray
        The two signals at ``t``; NaN samples are bridged by interpolation.
    max_lag_s : float
        Largest lag searched, s.
    angle : bool
        Unwrap both signals first (yaw).
    dt : float, optional
        Grid step, s.
    min_correlation : float
        Smallest correlation coefficient at the peak for the lag to mean something.

    Returns
    -------
    float
        Lag in s, positive when ``measured`` lags behind ``reference``; NaN when the signals
        are too short or constant, when the best lag lies on the search limit (no peak inside
        the range) or when the peak's correlation is below ``min_correlation``.
    """
    r = np.asarray(reference, dtype=float)
    m = np.asarray(measured, dtype=float)
    t = np.asarray(t, dtype=float)
    ok = np.isfinite(r) & np.isfinite(m) & np.isfinite(t)
    if ok.sum() < 4:
        return math.nan
    t, r, m = t[ok], r[ok], m[ok]
    if angle:
        r, m = np.unwrap(r), np.unwrap(m)
    grid, dt, (rg, mg) = _uniform(t, r, m, dt=dt)
    if grid is None or grid.size < 4:
        return math.nan
    rg = rg - rg.mean()
    mg = mg - mg.mean()
    if not (np.any(rg) and np.any(mg)):
        return math.nan
    kmax = int(min(rg.size - 1, round(max_lag_s / dt)))
    lags, vals = _lag_correlation(rg, mg, kmax)
    i = int(np.argmax(vals))
    if vals[i] < min_correlation or (kmax > 0 and i in (0, len(vals) - 1)):
        return math.nan
    return _parabolic_peak(vals, i, float(lags[i])) * dt


def _lag_correlation(rg: np.ndarray, mg: np.ndarray, kmax: int) -> tuple[np.ndarray, np.ndarray]:
    """Lags -kmax..kmax (samples) and the correlation coefficient of the zero-mean ``mg``
    shifted by each lag against ``rg`` (FFT cross-correlation)."""
    n = rg.size
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    spec = np.fft.rfft(mg, nfft) * np.conj(np.fft.rfft(rg, nfft))
    cc = np.fft.irfft(spec, nfft)
    # cc[k] = sum_i m[i+k] r[i]; negative lags wrap to the end
    lags = np.arange(-kmax, kmax + 1)
    # normalise by the energy of the overlapping parts (correlation coefficient per lag),
    # so the shrinking overlap does not pull the peak towards zero lag
    cm = np.concatenate(([0.0], np.cumsum(mg * mg)))
    cr = np.concatenate(([0.0], np.cumsum(rg * rg)))
    pos = np.clip(lags, 0, None)
    neg = np.clip(-lags, 0, None)
    em = cm[n - neg] - cm[pos]            # m[i + k] for i + k in [pos, n - neg)
    er = cr[n - pos] - cr[neg]            # r[i]     for i     in [neg, n - pos)
    return lags, cc[lags % nfft] / np.sqrt(np.maximum(em * er, 1e-300))


def _parabolic_peak(vals: np.ndarray, i: int, k: float) -> float:
    """The lag ``k`` of the sample peak ``vals[i]`` refined by a parabola through it and its
    neighbours (unchanged at the ends or without a maximum)."""
    if 0 < i < len(vals) - 1:
        y0, y1, y2 = vals[i - 1], vals[i], vals[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            k += 0.5 * (y0 - y2) / den
    return k


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking quality of one signal.

    Attributes
    ----------
    rmse, mean_abs, max_abs : float
        Of ``reference - measured`` (wrapped for angles), in the signal's unit.
    lag_s : float
        Cross-correlation lag of the measurement behind the reference, s.
    n : int
        Samples used.
    """

    rmse: float
    mean_abs: float
    max_abs: float
    lag_s: float
    n: int


def tracking_metrics(t: np.ndarray, reference: np.ndarray, measured: np.ndarray,
                     angle: bool = False, max_lag_s: float = 1.0,
                     min_correlation: float = 0.0) -> TrackingMetrics:
    """Error statistics and lag of a measured signal against its reference, at common times.

    Parameters
    ----------
    t : ndarray
        Common sample times, s (resample first with :func:`resample`).
    reference, measured : ndarray
        Signals at ``t``.
    angle : bool
        Wrap the error to [-pi, pi) (yaw) and unwrap for the lag.
    max_lag_s : float
        Largest lag searched, s.
    min_correlation : float
        See :func:`lag_xcorr`.

    Returns
    -------
    TrackingMetrics
    """
    st = error_stats(tracking_error(reference, measured, angle=angle))
    lag = lag_xcorr(t, reference, measured, max_lag_s=max_lag_s, angle=angle,
                    min_correlation=min_correlation)
    return TrackingMetrics(st.rmse, st.mean_abs, st.max_abs, lag, st.n)


@dataclass(frozen=True)
class Step:
    """A step found in a reference signal.

    Attributes
    ----------
    t_s : float
        Time of the step (first sample at the new level), s.
    t_end_s : float
        End of the window the step owns (next step or end of the signal), s.
    initial, final : float
        Reference level before and after.
    """

    t_s: float
    t_end_s: float
    initial: float
    final: float

    @property
    def size(self) -> float:
        """``final - initial``."""
        return self.final - self.initial


def detect_steps(t: np.ndarray, reference: np.ndarray, min_step: float,
                 max_transition_s: float = 0.2, min_hold_s: float = 0.5,
                 hold_tolerance: float = 0.1, angle: bool = False) -> list[Step]:
    """Find steps in a (mostly piecewise-constant) reference signal.

    A step is a change of at least ``min_step`` completed within ``max_transition_s``, after
    which the reference stays within ``hold_tolerance * |step|`` of its new level for at
    least ``min_hold_s`` (or until the next step).

    Parameters
    ----------
    t, reference : ndarray
        Sample times (s, increasing) and reference values; NaN samples are ignored.
    min_step : float
        Smallest change counted as a step (signal unit).
    max_transition_s : float
        Longest time the change may take (logged setpoints ramp over a few samples).
    min_hold_s : float
        Shortest hold of the new level.
    hold_tolerance : float
        Allowed drift of the held level as a fraction of the step size.
    angle : bool
        Treat the reference as an angle in rad (steps across +-pi are unwrapped).

    Returns
    -------
    list of Step
        In time order.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(reference, dtype=float)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.size < 2:
        return []
    if angle:
        x = np.unwrap(x)
    starts = _step_candidates(t, x, min_step, max_transition_s)
    steps: list[Step] = []
    for k, (i0, i1) in enumerate(starts):
        t_next = t[starts[k + 1][0]] if k + 1 < len(starts) else t[-1]
        initial, final = float(x[i0]), float(x[i1])
        size = final - initial
        if t_next - t[i1] < min_hold_s:
            continue
        w = (t >= t[i1]) & (t <= t[i1] + min_hold_s)
        if np.any(np.abs(x[w] - final) > hold_tolerance * abs(size)):
            continue
        if angle:
            initial, final = float(wrap_angle(initial)), float(wrap_angle(final))
        steps.append(Step(float(t[i1]), float(t_next), initial, final))
    return steps


def _step_candidates(t: np.ndarray, x: np.ndarray, min_step: float,
                     max_transition_s: float) -> list[tuple[int, int]]:
    """(index of the level before, index of the new level) of every run of samples moving
    the same way whose summed change within ``max_transition_s`` reaches ``min_step``."""
    n = t.size
    dx = np.diff(x)
    moving = np.abs(dx) > 0.25 * min_step
    starts: list[tuple[int, int]] = []
    i = 0
    while i < n - 1:
        if not moving[i]:
            i += 1
            continue
        j = i
        while j + 1 < n - 1 and moving[j + 1] and t[j + 2] - t[i] <= max_transition_s \
                and np.sign(dx[j + 1]) == np.sign(dx[i]):
            j += 1
        if abs(x[j + 1] - x[i]) >= min_step and t[j + 1] - t[i] <= max_transition_s:
            starts.append((i, j + 1))  # level before at i, new level from j + 1
        i = j + 1
    return starts


@dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics of one step.

    Attributes
    ----------
    t_step_s : float
        Time of the step, s.
    initial, reference : float
        Reference before and after the step.
    rise_time_s : float
        10-90 % rise time, s (NaN if 90 % is never reached).
    settling_time_s : float
        2 % settling time from the step, s (NaN if not settled by the end of the window).
    overshoot_pct : float
        Overshoot in % of the step (0 if none).
    steady_state_error : float
        Target minus the mean response over the last 10 % of the window.
    peak_time_s : float
        Time from the step to the peak excursion, s.
    """

    t_step_s: float
    initial: float
    reference: float
    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float
    steady_state_error: float
    peak_time_s: float

    def to_dict(self, signal: str | None = None) -> dict[str, float | str]:
        """As a JSON-ready dict (NaN -> None); ``signal`` adds the signal's name first."""
        d: dict[str, float | str] = {} if signal is None else {"signal": signal}
        for k, v in asdict(self).items():
            d[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return d


def _first_crossing(t: np.ndarray, u: np.ndarray, level: float, start: int) -> float:
    """First time at or after index ``start`` where the normalised response ``u`` reaches
    ``level`` (linear interpolation between samples)."""
    idx = np.nonzero(u[start:] >= level)[0]
    if idx.size == 0:
        return math.nan
    k = start + int(idx[0])
    if k == 0 or u[k - 1] >= level:
        return float(t[k])
    return float(t[k - 1] + (level - u[k - 1]) * (t[k] - t[k - 1]) / (u[k] - u[k - 1]))


def _step_window(t: np.ndarray, y: np.ndarray, t_step: float, t_end: float | None,
                 initial: float, final: float, angle: bool
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """The finite samples of [t_step, t_end] and the target; for an angle the response is
    unwrapped onto the reference's branch and ``final`` taken the short way from ``initial``."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    t_end = float(t[-1]) if t_end is None else float(t_end)
    w = (t >= t_step) & (t <= t_end) & np.isfinite(y)
    tw, yw = t[w], y[w]
    if angle and yw.size:
        yw = np.unwrap(yw)
        yw = yw + 2 * np.pi * np.round((initial - yw[0]) / (2 * np.pi))
        final = initial + float(wrap_angle(final - initial))
    return tw, yw, final


def _rise_time(tw: np.ndarray, u: np.ndarray) -> float:
    """10-90 % rise time of the normalised response ``u`` at ``tw`` (NaN if never 90 %)."""
    t10 = _first_crossing(tw, u, 0.1, 0)
    if not math.isfinite(t10):
        return math.nan
    k10 = int(np.searchsorted(tw, t10))
    t90 = _first_crossing(tw, u, 0.9, max(k10 - 1, 0))
    return t90 - t10 if math.isfinite(t90) else math.nan


def _settling_time(tw: np.ndarray, u: np.ndarray, band: float, t_step: float) -> float:
    """Time from ``t_step`` until ``u`` stays within 1 +- ``band`` (NaN if it leaves the
    band at the last sample), the band crossing interpolated."""
    outside = np.nonzero(np.abs(u - 1.0) > band)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == u.size - 1:
        return math.nan
    k = int(outside[-1])
    # interpolate the band crossing between the last outside and first inside sample
    lvl = 1.0 + band if u[k] > 1.0 else 1.0 - band
    frac = (lvl - u[k]) / (u[k + 1] - u[k]) if u[k + 1] != u[k] else 1.0
    return float(tw[k] + frac * (tw[k + 1] - tw[k]) - t_step)


def step_response(t: np.ndarray, y: np.ndarray, t_step: float, initial: float, final: float,
                  t_end: float | None = None, band: float = 0.02,
                  relative_to: str = "reference", angle: bool = False) -> StepMetrics:
    """Rise time, settling time, overshoot and steady-state error of a step response.

    Parameters
    ----------
    t, y : ndarray
        Response samples (s, signal unit); NaN samples ignored.
    t_step : float
        Time of the step in the reference, s.
    initial, final : float
        Reference before and after the step.
    t_end : float, optional
        End of the window (default: end of the data).
    band : float
        Settling band as a fraction of the step size (0.02 = 2 %).
    relative_to : {"reference", "final"}
        Target for the 10/90 % levels, band and overshoot: the reference ``final`` or the
        response's mean over the last 10 % of the window.
    angle : bool
        Unwrap ``y`` (rad) to the branch nearest the reference first (yaw).

    Returns
    -------
    StepMetrics

    Raises
    ------
    ValueError
        Zero step size or unknown ``relative_to``.
    """
    if final == initial:
        raise ValueError("step of zero size")
    if relative_to not in ("reference", "final"):
        raise ValueError(f"relative_to must be 'reference' or 'final', not {relative_to!r}")
    tw, yw, final = _step_window(t, y, t_step, t_end, initial, final, angle)
    nan = math.nan
    if tw.size < 3:
        return StepMetrics(t_step, initial, final, nan, nan, nan, nan, nan)
    tail = tw >= tw[-1] - 0.1 * (tw[-1] - t_step)
    y_final = float(np.mean(yw[tail]))
    sse = final - y_final
    target = final if relative_to == "reference" else y_final
    size = target - initial
    if size == 0:
        return StepMetrics(t_step, initial, final, nan, nan, nan, sse, nan)
    u = (yw - initial) / size                 # normalised: 0 before, 1 at the target
    rise = _rise_time(tw, u)
    settle = _settling_time(tw, u, band, t_step)
    kp = int(np.argmax(u))
    overshoot = max(0.0, float(u[kp] - 1.0) * 100.0)
    ref_out = float(wrap_angle(final)) if angle else float(final)
    return StepMetrics(float(t_step), float(initial), ref_out, float(rise), float(settle),
                       overshoot, float(sse), float(tw[kp] - t_step))
