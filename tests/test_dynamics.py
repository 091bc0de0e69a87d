"""Forces, moments and rigid-body dynamics against the thesis (sections 2.4-2.5) and physics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tiltquad_px4.model.dynamics import BatchPlant, Plant, forces_moments
from tiltquad_px4.model.linear import hover_trim, state_derivative
from tiltquad_px4.model.rotations import (
    euler_rate_matrix,
    ned_to_body,
    quaternion_from_euler,
    rotation_from_euler,
    rotation_matrix,
)
from tiltquad_px4.model.vehicle import Drag, load_vehicle

from .conftest import DATA

RNG = np.random.default_rng(20181)


def eq_2_4_1(v, w, phi2, phi4, th2, th4):
    """Eq. 2.4.1 a-f written out term by term (gravity left out of 2.4.1c)."""
    kt, kq = v.rotors[0].propeller.kt, v.rotors[0].propeller.kq
    d = 0.30
    t = kt * w**2
    q = kq * w**2
    t1, t2, t3, t4 = t
    q1, q2, q3, q4 = q
    s, c = math.sin, math.cos
    fx = -t2 * s(th2) * c(phi2) - t4 * s(th4) * c(phi4)
    fy = t2 * s(phi2) * c(th2) + t4 * s(phi4) * c(th4)
    fz = -(t1 + t2 * c(th2) * c(phi2) + t3 + t4 * c(th4) * c(phi4))
    mx = (t2 * c(phi2) * c(th2) * d - t4 * c(phi4) * c(th4) * d
          + q2 * s(th2) * c(phi2) - q4 * s(th4) * c(phi4))
    my = (t1 - t3) * d - q2 * s(phi2) * c(th2) + q4 * s(phi4) * c(th4)
    mz = (-q1 + q2 * c(phi2) * c(th2) + q3 - q4 * c(phi4) * c(th4)
          - t2 * c(phi2) * s(th2) * d + t4 * c(phi4) * s(th4) * d)
    return np.array([fx, fy, fz]), np.array([mx, my, mz])


def test_forces_and_moments_equal_eq_2_4_1_at_random_tilts(aliv3):
    for _ in range(300):
        w = RNG.uniform(0, 1050, 4)
        phi2, phi4, th2, th4 = RNG.uniform(-math.radians(60), math.radians(60), 4)
        f, m = forces_moments(aliv3, w, np.array([phi2, phi4, th2, th4]))
        f_ref, m_ref = eq_2_4_1(aliv3, w, phi2, phi4, th2, th4)
        np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-12)


def test_gimbal_model_agrees_with_eq_2_5_14_to_second_order(aliv3, tmp_path):
    """An exact two-servo gimbal differs from eq. 2.5.14 only at third order in the tilt."""
    from tiltquad_px4.model.vehicle import vehicle_to_toml

    text = vehicle_to_toml(aliv3).replace('tilt_model = "thesis"', 'tilt_model = "gimbal"')
    p = tmp_path / "gimbal.toml"
    p.write_text(text)
    gimbal = load_vehicle(p)
    w = np.full(4, 650.0)
    for eps in (0.1, 0.05):
        ang = eps * np.array([1.0, -0.7, 0.5, 0.9])
        f1, m1 = forces_moments(aliv3, w, ang)
        f2, m2 = forces_moments(gimbal, w, ang)
        err = np.max(np.abs(np.concatenate([f1 - f2, m1 - m2])))
        assert err < 5.0 * eps**3


def test_free_fall_accelerates_at_g(aliv3):
    plant = Plant(dataclasses.replace(aliv3, drag=Drag()))     # in vacuum: no body drag
    plant.reset(position=(0, 0, -100))
    off = np.array([1000.0] * 4 + [1500.0] * 4)
    plant.step(off, n=1000)
    g = aliv3.gravity
    assert plant.velocity[2] == pytest.approx(g * 1.0, rel=1e-9)
    assert plant.position[2] == pytest.approx(-100 + 0.5 * g, rel=1e-9)
    np.testing.assert_allclose(plant.specific_force(), 0.0, atol=1e-9)  # weightless


def test_trim_is_an_equilibrium(aliv3):
    t = hover_trim(aliv3)
    assert t.omega == pytest.approx(np.full(4, 649.9), abs=0.05)  # parameter sheet
    assert t.pwm[:4] == pytest.approx(np.full(4, 1618.9), abs=0.05)
    x0 = np.zeros(12)
    x0[11] = -2.0
    np.testing.assert_allclose(state_derivative(aliv3, x0, t.pwm), 0.0, atol=1e-12)
    f, m = forces_moments(aliv3, t.omega, t.servo_angles)
    np.testing.assert_allclose(f, [0, 0, -aliv3.mass * aliv3.gravity], atol=1e-12)
    np.testing.assert_allclose(m, 0.0, atol=1e-12)


def test_pure_moment_gives_inverse_inertia_times_moment(aliv3):
    plant = Plant(aliv3, dt=1e-5)
    plant.reset(position=(0, 0, -10))
    pwm = np.array([1700.0, 1650, 1600, 1580, 1500, 1500, 1500, 1500])
    plant.state[13:17] = 1.05 * (pwm[:4] - 1000)  # motors settled at their command
    _, m = eq_2_4_1(aliv3, plant.state[13:17].copy(), 0, 0, 0, 0)
    plant.step(pwm)
    np.testing.assert_allclose(plant.angular_acceleration, m / np.diag(aliv3.inertia),
                               rtol=1e-4)


def test_gyroscopic_term_sign(aliv3):
    """Torque-free body: p' = -(Iz - Iy) q r / Ix etc. (eq. 2.5.19, corrected)."""
    plant = Plant(aliv3, dt=1e-6)
    p, q, r = 1.0, -2.0, 3.0
    plant.reset(position=(0, 0, -10), rates=(p, q, r))
    plant.step(np.array([1000.0] * 4 + [1500.0] * 4))
    ix, iy, iz = np.diag(aliv3.inertia)
    expected = [-(iz - iy) * q * r / ix, -(ix - iz) * p * r / iy, -(iy - ix) * p * q / iz]
    np.testing.assert_allclose(plant.angular_acceleration, expected, rtol=1e-4)


def test_rotation_matrix_orthonormal_and_matches_eq_2_5_9():
    s, c = math.sin, math.cos
    for _ in range(100):
        f, t, p = RNG.uniform(-1.5, 1.5), RNG.uniform(-1.5, 1.5), RNG.uniform(-3, 3)
        # eq. 2.5.9 with row 1, column 2 corrected to c(psi)s(theta)s(phi) - c(phi)s(psi)
        ref = np.array([
            [c(t) * c(p), c(p) * s(t) * s(f) - c(f) * s(p), s(f) * s(p) + c(f) * c(p) * s(t)],
            [c(t) * s(p), c(f) * c(p) + s(f) * s(t) * s(p), c(f) * s(t) * s(p) - c(p) * s(f)],
            [-s(t), c(t) * s(f), c(f) * c(t)],
        ])
        sx = np.array([[1, 0, 0], [0, c(f), -s(f)], [0, s(f), c(f)]])
        sy = np.array([[c(t), 0, s(t)], [0, 1, 0], [-s(t), 0, c(t)]])
        sz = np.array([[c(p), -s(p), 0], [s(p), c(p), 0], [0, 0, 1]])
        np.testing.assert_allclose(ref, sz @ sy @ sx, atol=1e-12)  # eq. 2.5.5
        r = rotation_matrix(quaternion_from_euler(f, t, p))
        np.testing.assert_allclose(r, ref, atol=1e-12)
        np.testing.assert_allclose(rotation_from_euler(f, t, p), ref, atol=1e-12)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)


def test_euler_rate_map_matches_finite_differences(aliv3):
    h = 1e-6
    for _ in range(20):
        e0 = RNG.uniform([-0.8, -0.8, -2.5], [0.8, 0.8, 2.5])
        w = RNG.uniform(-2, 2, 3)
        plant = Plant(aliv3, dt=h)
        plant.reset(position=(0, 0, -10), euler=tuple(e0), rates=tuple(w))
        plant.step(np.array([1000.0] * 4 + [1500.0] * 4))
        rate = (plant.euler - e0) / h
        np.testing.assert_allclose(rate, euler_rate_matrix(e0[0], e0[1]) @ w, rtol=1e-4,
                                   atol=1e-5)


def test_vehicle_on_ground_stays_at_rest_with_motors_off(aliv3):
    """A vehicle file without [landing_gear]: the rigid ground (tests/test_landing_gear.py
    has the legs)."""
    plant = Plant(dataclasses.replace(aliv3, landing_gear=None))
    plant.step(np.array([1000.0] * 4 + [1500.0] * 4), n=3000)
    assert plant.on_ground
    np.testing.assert_array_equal(plant.position, 0.0)
    np.testing.assert_array_equal(plant.velocity, 0.0)
    np.testing.assert_allclose(plant.specific_force(), [0, 0, -aliv3.gravity], atol=1e-12)


def test_take_off_and_land_without_passing_through_ground(aliv3):
    plant = Plant(dataclasses.replace(aliv3, landing_gear=None))
    full = np.array([2000.0] * 4 + [1500.0] * 4)
    plant.step(full, n=1000)
    assert plant.position[2] < -1.0  # climbed
    off = np.array([1000.0] * 4 + [1500.0] * 4)
    lowest = 0.0
    for _ in range(400):
        plant.step(off, n=10)
        lowest = max(lowest, plant.position[2])
    assert lowest == 0.0
    assert plant.on_ground and np.all(plant.velocity == 0.0)


def test_batch_and_sequential_runs_agree(aliv3):
    n = 5
    batch = BatchPlant(aliv3, n)
    batch.state[:, 2] = -5.0
    pwm = 1500 + RNG.uniform(-300, 300, (n, 8))
    singles = []
    for b in range(n):
        p = Plant(aliv3)
        p.state[:] = batch.state[b]
        singles.append(p)
    for _ in range(200):
        batch.step(pwm)
        for b, p in enumerate(singles):
            p.step(pwm[b])
    for b, p in enumerate(singles):
        np.testing.assert_array_equal(batch.state[b], p.state)


def test_all_tilt_vehicle_translates_without_tilting_core():
    v = load_vehicle(DATA / "quad_all_tilt_y.toml")
    t = hover_trim(v)
    plant = Plant(v)
    plant.reset(position=(0, 0, -5), trim=t)
    pwm = t.pwm.copy()
    pwm[4:] = 1450  # all four rotors tilt the same way about y
    plant.step(pwm, n=300)
    assert abs(plant.velocity[0]) > 0.05  # moves along x
    assert max(abs(plant.euler[0]), abs(plant.euler[1])) < 0.05  # core stays nearly level


def test_ned_to_body_is_the_transposed_rotation_matrix():
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3) * 10.0
        np.testing.assert_allclose(ned_to_body(q, v), rotation_matrix(q).T @ v, rtol=0,
                                   atol=1e-13)
        np.testing.assert_allclose(ned_to_body(q, tuple(v)), rotation_matrix(q).T @ v, rtol=0,
                                   atol=1e-13)


def test_reset_at_the_hover_trim_holds_the_hover(aliv3):
    t = hover_trim(aliv3)
    given = Plant(aliv3)
    given.reset(position=(0, 0, -5), trim=t)
    np.testing.assert_allclose(given.motor_speeds, t.omega, rtol=1e-12)
    given.step(t.pwm, 200)    # hover; the plant rounds the PWM to whole us: a small sink
    assert given.position[2] == pytest.approx(-5.0, abs=1e-4)
    np.testing.assert_allclose(given.rates, 0.0, atol=1e-9)
