"""Model-aided altitude estimation: the thrust model against the plant, the delayed GPS fusion
against in-order fusion, and the filter's error against the truth over many noise seeds, also
with a thrust model that is 8-10 % wrong."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tiltquad_px4.gnc.model_aided import ModelAidedAltitudeKf, ModelAidedNoise, ThrustModel
from tiltquad_px4.model.dynamics import Plant
from tiltquad_px4.model.linear import hover_trim
from tiltquad_px4.model.vehicle import Drag, load_vehicle
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

G = 9.81
DT = 0.025                       # attitude period (40 Hz)
BARO_M = 0.445                   # MS5611 5 Pa + 6.5 Pa quantiser at 12 Pa/m
ACC_DENSITY = 2.77e-3            # MPU-6000 per-period noise density, m/s^2/sqrt(Hz)


@pytest.fixture(scope="module")
def aliv3():
    return load_vehicle("aliv3")


def test_thrust_model_predicts_the_plants_specific_force(aliv3):
    # independent truth: the plant's RK4 integration of eqs. 2.3.4, 2.3.5, 2.4.1, 2.5.15
    trim = hover_trim(aliv3)
    # the model predicts the rotors' force: the plant without the body's drag
    plant = Plant(dataclasses.replace(aliv3, drag=Drag()), dt=0.001)
    plant.reset(position=(0, 0, -5), trim=trim)
    model = ThrustModel(aliv3, motor_speeds=trim.omega, servo_pwm=trim.pwm[4:])
    f0 = model.propagate(trim.pwm, DT)
    np.testing.assert_allclose(f0, [0.0, 0.0, -G], atol=1e-3)       # hover: thrust = m g
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(40):                  # 1 s of random motor and servo commands
        pwm = trim.pwm + np.concatenate([rng.uniform(-80, 80, 4), rng.uniform(-60, 60, 4)])
        f_model = model.propagate(pwm, DT)
        f_plant = np.zeros(3)
        for _ in range(25):
            r0 = plant.rotation
            plant.step(pwm, 1)
            r_mid = 0.5 * (r0 + plant.rotation)          # the body turns during the step
            f_plant += r_mid.T @ (plant.acceleration - [0.0, 0.0, G]) / 25
        worst = max(worst, abs(f_model[2] - f_plant[2]))
        # to 2 mm/s^2: a tenth of the accelerometer noise of one period
        np.testing.assert_allclose(f_model, f_plant, atol=2e-3, err_msg=f"period {k}")
    assert 0.0 < worst


def test_thrust_model_error_scales_the_thrust(aliv3):
    trim = hover_trim(aliv3)
    exact = ThrustModel(aliv3, motor_speeds=trim.omega, servo_pwm=trim.pwm[4:])
    wrong = ThrustModel(aliv3, 0.1, motor_speeds=trim.omega, servo_pwm=trim.pwm[4:])
    pwm = trim.pwm + np.array([30, 0, -30, 10, 0, 0, 0, 0])
    np.testing.assert_allclose(wrong.propagate(pwm, DT), 1.1 * exact.propagate(pwm, DT),
                               rtol=1e-12)


def _synthetic_flight(seed: int, thrust_error: float, seconds: float = 60.0,
                      gps: bool = True):
    """A vertical flight with known truth: climb manoeuvres, sheet-noise sensors, and a
    thrust model that predicts (1 + thrust_error) times the true specific force."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    t = DT * np.arange(1, n + 1)
    a_up = 0.6 * np.sin(0.4 * t) + 0.4 * np.sign(np.sin(0.15 * t)) * (t > 10)
    v = np.cumsum(a_up) * DT
    h = 1.0 + np.cumsum(v) * DT
    f_true = a_up + G
    delay_n = 8
    kf = ModelAidedAltitudeKf(G, BARO_M, ACC_DENSITY, ModelAidedNoise(), h0=1.0,
                              gps_sigma=(0.5, 0.05) if gps else None, gps_delay=delay_n * DT)
    err, var, force_err = [], [], []
    for k in range(n):
        acc = f_true[k] + ACC_DENSITY / math.sqrt(DT) * rng.standard_normal()
        baro = h[k] + BARO_M * rng.standard_normal() if k % 2 == 1 else None
        f_m = (1.0 + thrust_error) * f_true[k]
        kf.update(f_m, DT, acc, baro)
        if gps and k % 4 == 3 and k >= delay_n:
            kf.correct_gps(h[k - delay_n] + 0.5 * rng.standard_normal(),
                           v[k - delay_n] + 0.05 * rng.standard_normal())
        err.append(kf.height - h[k])
        var.append(kf.P[0, 0])
        force_err.append((1 + kf.x[2]) * f_m + kf.x[3] - f_true[k])
    return np.array(err), np.array(var), np.array(force_err), t


@pytest.mark.parametrize("thrust_error", [0.0, 0.08, -0.10])
def test_filter_error_against_truth_over_seeds(thrust_error):
    rmse, nees = [], []
    for seed in range(8):
        err, var, force_err, t = _synthetic_flight(seed, thrust_error)
        late = t > 5.0
        # the wrong thrust model is learnt within seconds: the predicted force is right
        assert np.sqrt(np.mean(force_err[late] ** 2)) < 0.01
        rmse.append(np.sqrt(np.mean(err ** 2)))
        nees.append(np.mean(err[late] ** 2 / var[late]))
    # accuracy near the optimum for these sensors (steady-state sigma 0.034 m with GPS)
    assert np.mean(rmse) < 0.04 and max(rmse) < 0.06
    # consistency: the filter's covariance tells the truth about its error
    assert 0.5 < np.mean(nees) < 1.6


def test_gps_makes_the_filter_better():
    with_gps = np.mean([np.sqrt(np.mean(_synthetic_flight(s, 0.05)[0] ** 2))
                        for s in range(8)])
    without = np.mean([np.sqrt(np.mean(_synthetic_flight(s, 0.05, gps=False)[0] ** 2))
                       for s in range(8)])
    assert with_gps < 0.85 * without


def test_delayed_gps_fusion_equals_fusion_in_time_order():
    rng = np.random.default_rng(5)
    n, delay_n = 80, 8
    f = G + 0.3 * rng.standard_normal(n)
    acc = f + 0.02 * rng.standard_normal(n)
    baro = 0.4 * rng.standard_normal(n)
    gps_h, gps_v = 0.5 * rng.standard_normal(n), 0.05 * rng.standard_normal(n)
    late = ModelAidedAltitudeKf(G, BARO_M, ACC_DENSITY, gps_sigma=(0.5, 0.05),
                                gps_delay=delay_n * DT)
    ordered = ModelAidedAltitudeKf(G, BARO_M, ACC_DENSITY, gps_sigma=(0.5, 0.05),
                                   gps_delay=0.0)
    fixes = range(19, n - 20, 4)
    for k in range(n):
        b = baro[k] if k % 2 else None
        late.update(f[k], DT, acc[k], b)
        ordered.update(f[k], DT, acc[k], b)
        if k in fixes:                            # the fix belongs to period k ...
            assert ordered.correct_gps(gps_h[k], gps_v[k])
        if k - delay_n in fixes:                  # ... and arrives delay_n periods later
            assert late.correct_gps(gps_h[k - delay_n], gps_v[k - delay_n])
    np.testing.assert_allclose(late.x, ordered.x, atol=1e-12)
    np.testing.assert_allclose(late.P, ordered.P, atol=1e-12)


def _closed_loop(aliv3, seed: int, **cfg):
    sim = Simulation(aliv3, load_scenario("estimation"), SimConfig(**cfg), seed=seed)
    rec: dict[str, list] = {}

    def sink(ch, t, m):
        if ch in ("/truth/state", "/estimate/improved"):
            rec.setdefault(ch, []).append((t, m["z"]))
    sim.run(sink)
    tr, est = np.array(rec["/truth/state"]), np.array(rec["/estimate/improved"])
    return est[:, 1] - np.interp(est[:, 0], tr[:, 0], tr[:, 1])


def test_closed_loop_estimation_scenario_against_truth(aliv3):
    # the filter in the loop, nonlinear model, sheet noise, 3 seeds; one with a 10 % thrust
    # model error: the error stays at the level the sensors allow (about 0.03 m rms)
    rmse = []
    for seed, err in ((1, 0.0), (2, 0.0), (3, 0.1)):
        e = _closed_loop(aliv3, seed, thrust_model_error=err)
        rmse.append(float(np.sqrt(np.mean(e ** 2))))
        assert np.max(np.abs(e)) < 0.15
    assert np.mean(rmse) < 0.045 and max(rmse) < 0.07
