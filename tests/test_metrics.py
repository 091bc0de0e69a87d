"""Shared metrics on synthetic signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.sim.metrics import (
    detect_steps,
    error_stats,
    lag_xcorr,
    resample,
    step_response,
    tracking_error,
    tracking_metrics,
    wrap_angle,
)


def first_order(t, tau, t0=0.0, a=0.0, b=1.0):
    y = np.where(t < t0, a, b - (b - a) * np.exp(-(t - t0) / tau))
    return y


def second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))


@pytest.mark.parametrize("tau", [0.05, 0.3, 1.7])
def test_first_order_step_rise_and_settling(tau):
    t = np.arange(0, 12 * tau, tau / 2000)
    m = step_response(t, first_order(t, tau), 0.0, 0.0, 1.0)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=1e-3)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), rel=1e-3)
    assert m.overshoot_pct == 0.0
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-4)


def test_first_order_negative_step_with_offset_and_delay():
    tau, t0 = 0.4, 2.0
    t = np.arange(0, 10, 1e-3)
    y = first_order(t, tau, t0=t0, a=0.3, b=-0.2)          # a downward step of -0.5
    m = step_response(t, y, t0, 0.3, -0.2)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=2e-3)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), rel=2e-3)
    assert m.overshoot_pct == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_and_peak_time(zeta):
    wn = 4.0
    t = np.arange(0, 15, 1e-4)
    m = step_response(t, second_order(t, zeta, wn), 0.0, 0.0, 1.0)
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-3)
    assert m.peak_time_s == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta**2)), rel=1e-3)
    # the 2 % envelope bound: settling is no later than -ln(0.02 sqrt(1-z^2)) / (z wn)
    bound = -math.log(0.02 * math.sqrt(1 - zeta**2)) / (zeta * wn)
    assert 0 < m.settling_time_s <= bound


def test_steady_state_error_and_relative_to_final():
    tau = 0.2
    t = np.arange(0, 5, 1e-3)
    y = first_order(t, tau, b=0.9)                      # reaches only 90 % of a unit step
    m = step_response(t, y, 0.0, 0.0, 1.0)
    assert m.steady_state_error == pytest.approx(0.1, abs=1e-4)
    assert math.isnan(m.settling_time_s)                # never inside the 2 % band of 1.0
    mf = step_response(t, y, 0.0, 0.0, 1.0, relative_to="final")
    assert mf.rise_time_s == pytest.approx(tau * math.log(9), rel=2e-3)
    assert mf.settling_time_s == pytest.approx(tau * math.log(50), rel=2e-3)


def test_yaw_step_across_pi_is_unwrapped():
    tau = 0.5
    t = np.arange(0, 6, 1e-3)
    y = wrap_angle(3.0 + 0.5 * (1 - np.exp(-t / tau)))  # 3.0 -> 3.5 rad, wraps past pi
    m = step_response(t, y, 0.0, 3.0, float(wrap_angle(3.5)), angle=True)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=2e-3)
    assert m.reference == pytest.approx(3.5 - 2 * math.pi)      # reported wrapped
    assert m.overshoot_pct == 0.0


def test_rmse_mean_and_max_of_a_sine_error():
    t = np.linspace(0, 10, 100001)
    e = 0.3 * np.sin(2 * np.pi * t)
    s = error_stats(e)
    assert s.rmse == pytest.approx(0.3 / math.sqrt(2), rel=1e-4)
    assert s.mean_abs == pytest.approx(0.3 * 2 / math.pi, rel=1e-4)
    assert s.max_abs == pytest.approx(0.3, rel=1e-6)
    assert error_stats(np.array([np.nan, 1.0, -1.0])).n == 2


def test_yaw_error_is_wrapped():
    e = tracking_error(np.array([math.pi - 0.05]), np.array([-math.pi + 0.05]), angle=True)
    assert e[0] == pytest.approx(-0.1)


@pytest.mark.parametrize("delay", [0.0, 0.037, 0.25])
def test_lag_of_a_delayed_signal(delay):
    rng = np.random.default_rng(1)
    t = np.arange(0, 20, 0.002)
    knots = np.arange(-1, 22, 0.2)
    vals = rng.normal(size=knots.size)
    ref = np.interp(t, knots, vals)                    # smooth random reference
    meas = np.interp(t - delay, knots, vals)           # the same, delayed
    assert lag_xcorr(t, ref, meas, max_lag_s=1.0) == pytest.approx(delay, abs=0.002)
    assert lag_xcorr(t, meas, ref, max_lag_s=1.0) == pytest.approx(-delay, abs=0.002)


def test_tracking_metrics_of_a_delayed_sine():
    t = np.arange(0, 10, 0.001)
    ref = np.sin(t)
    meas = np.sin(t - 0.1)
    m = tracking_metrics(t, ref, meas)
    # |sin(t) - sin(t - d)| = 2 sin(d/2) |cos(t - d/2)|
    amp = 2 * math.sin(0.05)
    assert m.max_abs == pytest.approx(amp, rel=1e-3)
    assert m.lag_s == pytest.approx(0.1, abs=0.003)


def test_detect_steps_in_a_noisy_sampled_reference():
    rng = np.random.default_rng(0)
    t = np.arange(0, 30, 0.02)
    ref = np.zeros_like(t)
    ref[t >= 5] = 0.2
    ref[t >= 15] = -0.1
    ref[(t >= 15) & (t < 15.05)] = 0.05                # a two-sample ramp into the step
    ref[t >= 25] = -0.1 + 0.01                          # too small to count
    ref = ref + rng.normal(scale=0.002, size=t.size)
    steps = detect_steps(t, ref, min_step=0.05)
    assert [round(s.t_s, 2) for s in steps] == [5.0, 15.06]
    assert steps[0].initial == pytest.approx(0.0, abs=0.01)
    assert steps[0].final == pytest.approx(0.2, abs=0.01)
    assert steps[1].final == pytest.approx(-0.1, abs=0.01)
    assert steps[0].t_end_s == pytest.approx(15.0, abs=0.02)


def test_ramps_are_not_steps():
    t = np.arange(0, 10, 0.01)
    assert detect_steps(t, 0.1 * t, min_step=0.05) == []


def test_steps_and_metrics_end_to_end():
    tau = 0.3
    t = np.arange(0, 20, 0.001)
    ref = np.where(t >= 2, 0.5, 0.0)
    y = first_order(t, tau, t0=2.0, b=0.5)
    (step,) = detect_steps(t, ref, min_step=0.1)
    m = step_response(t, y, step.t_s, step.initial, step.final, t_end=step.t_end_s)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=2e-3)
    d = m.to_dict("roll")
    assert d["signal"] == "roll" and d["reference"] == 0.5
    assert set(d) >= {"rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error"}


def test_resample_angle_through_the_wrap():
    t = np.array([0.0, 1.0])
    x = np.array([math.pi - 0.1, -math.pi + 0.1])
    v = resample(t, x, np.array([0.5, 2.0]), angle=True)
    assert abs(v[0]) == pytest.approx(math.pi, abs=1e-9) and math.isnan(v[1])


def test_lag_is_nan_without_a_real_peak():
    rng = np.random.default_rng(3)
    t = np.arange(0, 20, 0.01)
    a, b = rng.normal(size=t.size), rng.normal(size=t.size)      # unrelated signals
    assert math.isnan(lag_xcorr(t, a, b, max_lag_s=1.0, min_correlation=0.5))
    knots = np.arange(-4, 24, 0.2)
    vals = rng.normal(size=knots.size)
    ref = np.interp(t, knots, vals)
    late = np.interp(t - 2.0, knots, vals)          # 2 s late: beyond the 1 s searched
    assert math.isnan(lag_xcorr(t, ref, late, max_lag_s=1.0, min_correlation=0.5))
    slow = np.sin(2 * np.pi * t / 40.0)               # a quarter period off: peak at the limit
    assert math.isnan(lag_xcorr(t, slow, np.sin(2 * np.pi * (t - 10.0) / 40.0),
                                max_lag_s=1.0))
    assert lag_xcorr(t, ref, late, max_lag_s=3.0) == pytest.approx(2.0, abs=0.01)
