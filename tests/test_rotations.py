"""Rotation math against independent truth: scipy's Rotation for the conversions (its
quaternions are (x, y, z, w), ours (w, x, y, z)), numeric differentiation for the rates and
derivatives, and the compiled per-row loops against the one-value functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tiltquad_px4.model.rotations import (
    body_to_ned,
    cross,
    euler_from_quaternion,
    euler_rate_matrix,
    ned_to_body,
    quaternion_error,
    quaternion_from_euler,
    quaternion_from_matrix,
    quaternion_product,
    quaternion_rate,
    rotate_about,
    rotate_by_vector,
    rotation_derivatives,
    rotation_from_euler,
    rotation_matrix,
)


def _wxyz(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def _scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def _eulers(n: int, seed: int = 1) -> np.ndarray:
    """(n, 3) roll, pitch, yaw away from the pitch singularity."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-math.pi, math.pi, n),
                            rng.uniform(-1.4, 1.4, n),
                            rng.uniform(-math.pi, math.pi, n)])


def _same_rotation(q: np.ndarray, ref: np.ndarray) -> None:
    """q and ref are the same rotation (q and -q are)."""
    sign = 1.0 if q @ ref >= 0 else -1.0
    np.testing.assert_allclose(q, sign * ref, atol=1e-12)


def test_quaternion_from_euler_is_scipys_intrinsic_zyx():
    for roll, pitch, yaw in _eulers(50):
        ref = _wxyz(Rotation.from_euler("ZYX", [yaw, pitch, roll]))
        _same_rotation(quaternion_from_euler(roll, pitch, yaw), ref)


def test_euler_from_quaternion_one_and_rows_match_scipy():
    e = _eulers(200)
    q = np.array([_wxyz(Rotation.from_euler("ZYX", [y, p, r])) for r, p, y in e])
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")[:, ::-1]
    rows = euler_from_quaternion(q)
    assert rows.shape == (200, 3)
    np.testing.assert_allclose(rows, ref, atol=1e-10)
    np.testing.assert_allclose(rows, e, atol=1e-10)
    # the compiled row loop and the one-value call are the same arithmetic
    for k in range(0, 200, 17):
        np.testing.assert_array_equal(euler_from_quaternion(q[k]), rows[k])


def test_euler_from_quaternion_passes_nan_and_zero_rows_through():
    out = euler_from_quaternion(np.array([[np.nan, 0, 0, 0], [0.0, 0, 0, 0], [1.0, 0, 0, 0]]))
    assert np.isnan(out[0]).all()
    np.testing.assert_array_equal(out[1:], 0.0)
    # |2 (w y - z x)| slightly above 1 from rounding: pitch saturates at +-90 deg
    s = math.sqrt(0.5) * (1 + 1e-9)
    assert euler_from_quaternion(np.array([s, 0, s, 0]))[1] == pytest.approx(math.pi / 2)


def test_rotation_matrices_match_scipy_and_euler_form_of_eq_2_5_9():
    e = _eulers(40, seed=3)
    q = np.array([quaternion_from_euler(*row) for row in e])
    mats = rotation_matrix(q)
    assert mats.shape == (40, 3, 3)
    for k, (roll, pitch, yaw) in enumerate(e):
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        np.testing.assert_allclose(mats[k], ref, atol=1e-12)
        np.testing.assert_array_equal(rotation_matrix(q[k]), mats[k])
        np.testing.assert_allclose(rotation_from_euler(roll, pitch, yaw), ref, atol=1e-12)


def test_vector_rotations_are_the_matrix_and_its_transpose():
    rng = np.random.default_rng(4)
    for roll, pitch, yaw in _eulers(20, seed=5):
        q = quaternion_from_euler(roll, pitch, yaw)
        v = rng.normal(size=3)
        r = _scipy(q)
        np.testing.assert_allclose(body_to_ned(*q, *v), r.apply(v), atol=1e-12)
        np.testing.assert_allclose(ned_to_body(q, v), r.inv().apply(v), atol=1e-12)
        np.testing.assert_allclose(ned_to_body(q, tuple(v)), r.inv().apply(v), atol=1e-12)


def test_quaternion_from_matrix_every_branch():
    # trace > 0, and rotations near pi about x, y, z (each largest-diagonal branch)
    rots = [Rotation.from_euler("ZYX", [0.3, -0.2, 0.1])]
    rots += [Rotation.from_rotvec(3.0 * np.array(ax)) for ax in np.eye(3)]
    rots += list(Rotation.random(30, random_state=6))
    for r in rots:
        q = quaternion_from_matrix(r.as_matrix())
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        _same_rotation(q, _wxyz(r))


def test_quaternion_product_composes_like_scipy():
    a, b = Rotation.random(2, random_state=7)
    np.testing.assert_allclose(quaternion_product(_wxyz(a), _wxyz(b)), _wxyz(a * b) *
                               np.sign(quaternion_product(_wxyz(a), _wxyz(b)) @ _wxyz(a * b)),
                               atol=1e-12)


def test_rotate_by_vector_turns_in_body_axes():
    q = quaternion_from_euler(0.2, -0.4, 1.0)
    rv = np.array([0.05, -0.02, 0.3])
    _same_rotation(rotate_by_vector(q, rv), _wxyz(_scipy(q) * Rotation.from_rotvec(rv)))
    assert rotate_by_vector(q, np.zeros(3)) is q


def test_rotate_about_is_rodrigues():
    rng = np.random.default_rng(8)
    for _ in range(20):
        k = rng.normal(size=3)
        k /= np.linalg.norm(k)
        ang, v = rng.uniform(-3, 3), rng.normal(size=3)
        np.testing.assert_allclose(rotate_about(*k, ang, *v),
                                   Rotation.from_rotvec(k * ang).apply(v), atol=1e-12)


def test_quaternion_error_is_the_rotation_from_estimate_to_setpoint():
    q = quaternion_from_euler(0.1, 0.2, -0.5)
    q_sp = quaternion_from_euler(-0.2, 0.3, 0.4)
    rv = (_scipy(q).inv() * _scipy(q_sp)).as_rotvec()          # body axes of q
    ang = np.linalg.norm(rv)
    np.testing.assert_allclose(quaternion_error(q, q_sp), 2 * math.sin(ang / 2) * rv / ang,
                               atol=1e-12)
    # sign(w): the short way round when q_sp is given as -q_sp
    np.testing.assert_allclose(quaternion_error(q, -q_sp), quaternion_error(q, q_sp), atol=1e-12)


def test_quaternion_rate_and_euler_rate_matrix_by_numeric_differentiation():
    w = np.array([0.4, -0.7, 0.9])
    h = 1e-6
    for roll, pitch, yaw in _eulers(10, seed=9):
        r0 = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        after, before = r0 * Rotation.from_rotvec(w * h), r0 * Rotation.from_rotvec(-w * h)
        q0 = _wxyz(r0)
        qa, qb = _wxyz(after), _wxyz(before)
        qa, qb = qa * np.sign(qa @ q0), qb * np.sign(qb @ q0)
        np.testing.assert_allclose(quaternion_rate(*q0, *w), (qa - qb) / (2 * h), atol=1e-6)
        ea = after.as_euler("ZYX")[::-1]
        eb = before.as_euler("ZYX")[::-1]
        d = (ea - eb + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(euler_rate_matrix(roll, pitch) @ w, d / (2 * h), atol=1e-5)


def test_rotation_derivatives_by_numeric_differentiation():
    e0 = np.array([0.3, -0.5, 1.1])
    h = 1e-6
    for k, ds in enumerate(rotation_derivatives(*e0)):
        ep, em = e0.copy(), e0.copy()
        ep[k] += h
        em[k] -= h
        num = (rotation_from_euler(*ep) - rotation_from_euler(*em)) / (2 * h)
        np.testing.assert_allclose(ds, num, atol=1e-8)


def test_cross_one_rows_and_broadcast_agree_with_numpy():
    rng = np.random.default_rng(10)
    a, b = rng.normal(size=(25, 3)), rng.normal(size=(25, 3))
    rows = cross(a, b)
    np.testing.assert_array_equal(rows, np.cross(a, b))
    np.testing.assert_array_equal(cross(a[3], b[3]), rows[3])
    np.testing.assert_array_equal(cross(a, b[0]), np.cross(a, b[0]))
    np.testing.assert_array_equal(cross([1, 0, 0], [0, 1, 0]), [0.0, 0.0, 1.0])
