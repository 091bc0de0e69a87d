"""Estimators: attitude EKF (Algorithm 1, eq. 4.4.14), altitude KF (eqs. 4.4.15-4.4.17), and the
improved quaternion filter and accelerometer-aided altitude filter (section 4.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.gnc.estimation import (
    Q_EKF,
    R_EKF,
    AcceleratedAltitudeKf,
    QuaternionAttitudeFilter,
    ThesisAltitudeKf,
    ThesisAttitudeEkf,
    magnetometer_angles,
)
from tiltquad_px4.model.rotations import (
    euler_from_quaternion,
    quaternion_from_euler,
    rotation_matrix,
)

G = 9.81
LISBON = np.array([0.265, -0.011, 0.346])
DEG = math.pi / 180


def rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rotation_matrix(quaternion_from_euler(roll, pitch, yaw))


def test_euler_quaternion_round_trip_and_zyx_order():
    e = np.array([0.3, -0.2, 2.5])
    np.testing.assert_allclose(euler_from_quaternion(quaternion_from_euler(*e)), e, atol=1e-12)
    # ZYX: pure yaw of 90 deg maps body x to NED east
    np.testing.assert_allclose(rotation(0, 0, math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_magnetometer_angles_are_exact_only_for_a_vertical_field():
    R = rotation(0.2, -0.1, 0.7)
    vertical = R.T @ np.array([0.0, 0.0, 0.4])
    phi, theta = magnetometer_angles(vertical)              # eqs. 4.4.10-4.4.11
    assert phi == pytest.approx(0.2, abs=1e-12) and theta == pytest.approx(-0.1, abs=1e-12)
    # with the Lisbon field (inclination 52.5 deg) a level vehicle "reads" pitch -37 deg
    _, theta_level = magnetometer_angles(LISBON)
    assert math.degrees(theta_level) == pytest.approx(-37.4, abs=0.2)


def test_thesis_ekf_weights_and_time_update():
    ekf = ThesisAttitudeEkf(0.025, G, LISBON)
    np.testing.assert_array_equal(np.diag(ekf.Q), Q_EKF)
    np.testing.assert_array_equal(np.diag(ekf.R), R_EKF)
    assert len(R_EKF) == 8 and len(Q_EKF) == 3


def test_thesis_ekf_with_a_vertical_field_converges_to_the_true_attitude():
    field = np.array([0.0, 0.0, 0.45])
    roll, pitch, yaw = 5 * DEG, -3 * DEG, 0.0
    R = rotation(roll, pitch, yaw)
    ekf = ThesisAttitudeEkf(0.025, G, field + np.array([1e-3, 0, 0]))
    acc = R.T @ np.array([0.0, 0.0, -G])              # specific force, level reads -g
    for _ in range(400):
        x = ekf.update(np.zeros(3), acc, R.T @ field)
    assert x[0] == pytest.approx(roll, abs=0.1 * DEG)
    assert x[1] == pytest.approx(pitch, abs=0.1 * DEG)


def test_thesis_ekf_bias_with_the_real_field_is_the_weighted_mean():
    # level and still: the accelerometer says pitch 0, eq. 4.4.11 says -37.4 deg; Algorithm 1
    # weighs them by R (eq. 4.4.14): accel row variance 0.093 / g^2 against 0.054
    ekf = ThesisAttitudeEkf(0.025, G, LISBON)
    for _ in range(2000):
        x = ekf.update(np.zeros(3), np.array([0.0, 0.0, -G]), LISBON)
    w_acc, w_mag = G**2 / 0.093, 1 / 0.054
    expected = math.radians(-37.43) * w_mag / (w_acc + w_mag)
    assert x[1] == pytest.approx(expected, abs=0.03 * DEG)
    assert abs(math.degrees(x[1])) > 0.5           # why table 4.2 is not reproduced


def test_quaternion_filter_static_noise_and_gyro_bias():
    rng = np.random.default_rng(3)
    e_true = np.array([8 * DEG, -12 * DEG, 100 * DEG])
    R = rotation(*e_true)
    f = QuaternionAttitudeFilter(G, LISBON)
    f.initialise(R.T @ np.array([0.0, 0.0, -G]), R.T @ LISBON)
    np.testing.assert_allclose(f.euler, e_true, atol=1e-9)        # TRIAD, exact inputs
    bias = np.array([0.01, -0.02, 0.015])
    errs = []
    for k in range(12000):                         # 300 s: the bias integrator is slow
        acc = R.T @ np.array([0.0, 0.0, -G]) + 0.0175 * rng.standard_normal(3)
        mag = R.T @ LISBON + 0.003 * rng.standard_normal(3)
        e = f.update(bias + 2e-4 * rng.standard_normal(3), acc, mag, 0.025)
        if k > 10000:
            errs.append(np.degrees((e - e_true + np.pi) % (2 * np.pi) - np.pi))
    np.testing.assert_allclose(f.bias, bias, atol=5e-4)
    assert np.sqrt(np.mean(np.square(errs))) < 0.1


def test_quaternion_filter_tracks_a_rotation_from_the_gyro():
    f = QuaternionAttitudeFilter(G, LISBON)
    w = np.array([0.0, 0.0, 1.0])
    for k in range(40):                              # 1 s at 1 rad/s about body z
        yaw = (k + 1) * 0.025
        R = rotation(0, 0, yaw)
        f.update(w, R.T @ np.array([0.0, 0.0, -G]), R.T @ LISBON, 0.025)
    assert f.euler[2] == pytest.approx(1.0, abs=1e-3)


def test_altitude_filters_climb():
    """Constant climb acceleration: the thesis KF (no input) lags in velocity, the
    accelerometer-aided one does not (section 4.4.3)."""
    rng = np.random.default_rng(5)
    dt, grad = 0.05, 12.0
    kf = ThesisAltitudeKf(dt, grad, z0=1.0)
    assert kf.R == pytest.approx(400.0 / grad**2)                 # eq. 4.4.17b in m^2
    np.testing.assert_array_equal(np.diag(kf.Q), [45.0, 0.5])     # eq. 4.4.17a
    acc = AcceleratedAltitudeKf(0.44, accel_sigma=3.9e-3, h0=1.0)
    h, v, a = 1.0, 0.0, 0.5
    err_thesis, err_acc = [], []
    for k in range(200):                           # 10 s
        for _ in range(2):                         # accelerometer twice per baro sample
            h += v * dt / 2 + 0.5 * a * (dt / 2) ** 2
            v += a * dt / 2
            acc.predict(-(a + 0.0), dt / 2)        # NED down acceleration
        baro = h + 0.44 * rng.standard_normal()
        acc.correct(baro)
        x = kf.update(baro)
        if k > 40:
            err_thesis.append(x[0] - v)
            err_acc.append(acc.climb_rate - v)
    assert np.sqrt(np.mean(np.square(err_acc))) < 0.02
    assert np.sqrt(np.mean(np.square(err_thesis))) > 10 * np.sqrt(np.mean(np.square(err_acc)))
    assert acc.height == pytest.approx(h, abs=0.1)
