"""Trim and linear model against section 2.8 (eqs. 2.8.10-2.8.16, 2.8.15 corrected) and 4.2."""

from __future__ import annotations

import numpy as np
import pytest

from tiltquad_px4.model.linear import (
    a_thesis_form,
    bv_thesis_form,
    controllability_matrix,
    hover_trim,
    linearize,
    measurement_matrix,
    observability_matrix,
)
from tiltquad_px4.model.vehicle import load_vehicle

from .conftest import DATA


@pytest.fixture(scope="module")
def lin(aliv3):
    return linearize(aliv3)


def test_bv_equals_eq_2_8_12_with_corrected_2_8_15(aliv3, lin):
    kt, kq, kd, ks, d = 1.105e-5, 1.65e-7, 1.05, 2.0944e-3, 0.30
    w0 = np.sqrt(aliv3.mass * aliv3.gravity / (4 * kt))
    ix, iy, iz = 0.0367, 0.0262, 0.0504
    m = aliv3.mass
    bv = lin.Bv
    # motors: 2 Kt Kd w0 (d) and 2 Kq Kd w0 (eq. 2.8.15, motor terms as printed)
    assert bv[0, 1] == pytest.approx(2 * kt * kd * w0 * d / ix)
    assert bv[1, 0] == pytest.approx(2 * kt * kd * w0 * d / iy)
    assert bv[2, 0] == pytest.approx(-2 * kq * kd * w0 / iz)
    assert bv[5, 2] == pytest.approx(-2 * kt * kd * w0 / m)
    # servos: Kt Ks w0^2 and Kq Ks w0^2 (the printed 2 Kt^2 Ks w0^2 is a misprint)
    assert bv[3, 6] == pytest.approx(-kt * ks * w0**2 / m)  # theta2 -> u'
    assert bv[4, 4] == pytest.approx(kt * ks * w0**2 / m)  # phi2 -> v'
    assert bv[0, 6] == pytest.approx(kq * ks * w0**2 / ix)  # theta2 -> p'
    assert bv[1, 4] == pytest.approx(-kq * ks * w0**2 / iy)  # phi2 -> q'
    assert bv[2, 7] == pytest.approx(kt * ks * w0**2 * d / iz)  # theta4 -> r'
    np.testing.assert_allclose(bv, bv_thesis_form(aliv3, lin.trim), rtol=1e-12, atol=1e-15)
    # the zero pattern of eq. 2.8.12
    zeros = [(0, 0), (0, 2), (0, 4), (0, 5), (1, 1), (1, 3), (1, 6), (1, 7), (2, 4), (2, 5),
             (3, 0), (3, 4), (4, 0), (4, 6), (5, 4), (5, 6)]
    for i, j in zeros:
        assert abs(bv[i, j]) < 1e-15


def test_analytic_and_numerical_jacobians_agree(lin):
    np.testing.assert_allclose(lin.B_numeric, lin.B, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(lin.A_numeric, lin.A, atol=1e-8)
    assert lin.bv_analytic_vs_numeric_max_rel_error < 1e-6


def test_a_has_the_gravity_coupling_eq_2_8_10_omits(aliv3, lin):
    g = aliv3.gravity
    i = lin.state_names.index
    assert lin.A[i("vx"), i("pitch")] == pytest.approx(-g)
    assert lin.A[i("vy"), i("roll")] == pytest.approx(g)
    diff = lin.A - a_thesis_form()
    diff[i("vx"), i("pitch")] = diff[i("vy"), i("roll")] = 0.0
    assert np.all(diff == 0.0)


def test_ranks(lin):
    assert lin.controllability_rank == 12
    assert lin.observability_rank == 8
    # the thesis' printed A gives the same ranks (section 4.2)
    a = a_thesis_form()
    assert np.linalg.matrix_rank(controllability_matrix(a, lin.B)) == 12
    assert np.linalg.matrix_rank(observability_matrix(a, measurement_matrix())) == 8


def test_linearisation_predicts_the_nonlinear_plant(aliv3, lin):
    """Hover with theta2 held 1 us off trim: the plant's accelerations equal B du."""
    from tiltquad_px4.model.dynamics import Plant

    plant = Plant(aliv3, dt=1e-5)
    plant.reset(position=(0, 0, -5), trim=lin.trim)
    pwm = np.round(lin.trim.pwm)
    pwm[6] += 1.0
    plant.state[13:17] = 1.05 * (pwm[:4] - 1000)  # motors settled at their integer command
    plant.state[17 + 2] = aliv3.servos[2].gain * 1.0  # theta2 settled at its command
    plant.state[21 + 2] = pwm[6]
    plant.step(pwm)
    du = pwm - lin.trim.pwm
    got = np.concatenate([plant.angular_acceleration, plant.acceleration])
    np.testing.assert_allclose(got, lin.B[:6] @ du, rtol=0.05, atol=1e-6)


@pytest.mark.parametrize("name", ["quad_all_tilt_y.toml", "tricopter_yaw_servo.toml"])
def test_other_vehicles_trim_and_linearise(name):
    v = load_vehicle(DATA / name)
    lin = linearize(v)
    assert lin.controllability_rank == 12
    assert lin.bv_analytic_vs_numeric_max_rel_error < 1e-4
    np.testing.assert_allclose(lin.A_numeric, lin.A, atol=1e-8)
    t = hover_trim(v)
    assert np.all(t.thrust > 0)
    if v.n_motors == 3:  # the tricopter's tail servo tilts, so it hovers slightly rolled
        assert 0 < abs(t.attitude[0]) < np.radians(5)
        assert abs(t.servo_angles[0]) > 0
