"""Rebalancing equations (section 2.4.3) evaluated in the nonlinear force/moment model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.errors import UserError
from tiltquad_px4.model import rebalancing as rb
from tiltquad_px4.model.dynamics import forces_moments
from tiltquad_px4.model.rotations import rotation_from_euler
from tiltquad_px4.model.vehicle import load_vehicle

from .conftest import DATA


def wrench(v, s, euler=(0.0, 0.0, 0.0)):
    """Net force in the world frame (gravity included) and body moment."""
    f, m = forces_moments(v, s.omega, s.servo_angles)
    f_world = rotation_from_euler(*euler) @ f + np.array([0, 0, v.mass * v.gravity])
    return f_world, m


def only(vec, index, value, tol=1e-9):
    expected = np.zeros(len(vec))
    if index is not None:
        expected[index] = value
    np.testing.assert_allclose(vec, expected, atol=tol)


def test_hover_and_vertical(aliv3):
    f, m = wrench(aliv3, rb.vertical(aliv3))
    only(f, None, 0)
    only(m, None, 0)
    f, m = wrench(aliv3, rb.vertical(aliv3, accel_up=2.0))
    only(f, 2, -aliv3.mass * 2.0)  # NED: up is -z
    only(m, None, 0)


@pytest.mark.parametrize("accel", [0.5, -0.8])
def test_horizontal_x_and_y(aliv3, accel):
    theta = -math.copysign(math.radians(10), accel)
    f, m = wrench(aliv3, rb.horizontal_x(aliv3, accel, theta))
    only(f, 0, aliv3.mass * accel)
    only(m, None, 0)
    phi = math.copysign(math.radians(10), accel)
    f, m = wrench(aliv3, rb.horizontal_y(aliv3, accel, phi))
    only(f, 1, aliv3.mass * accel)
    only(m, None, 0)


def test_roll_pitch_yaw(aliv3):
    ix, iy, iz = np.diag(aliv3.inertia)
    s = rb.roll(aliv3, 2.0, math.radians(-5))
    assert s.servo_angles[2] > 0 > s.servo_angles[3]  # theta2 > 0, theta4 < 0 (fig. 2.9)
    f, m = wrench(aliv3, s)
    only(f, None, 0)
    only(m, 0, ix * 2.0)
    s = rb.pitch_by_tilt(aliv3, 0.3, math.radians(20))
    assert s.servo_angles[0] < 0 < s.servo_angles[1]  # phi2 < 0 < phi4 (fig. 2.10)
    f, m = wrench(aliv3, s)
    only(f, None, 0)
    only(m, 1, iy * 0.3)
    s = rb.yaw(aliv3, 1.0, math.radians(6))
    assert s.servo_angles[2] < 0 < s.servo_angles[3]  # theta2 < 0 < theta4 (fig. 2.11)
    assert s.thrust[1] > s.thrust[3]  # T2 > T4 (text below eq. 2.4.14)
    f, m = wrench(aliv3, s)
    only(f, None, 0)
    only(m, 2, iz * 1.0)


@pytest.mark.parametrize("angle", [math.radians(5), math.radians(-12)])
def test_position_hold_with_tilted_core(aliv3, angle):
    f, m = wrench(aliv3, rb.pitch_position_hold(aliv3, angle), euler=(0.0, angle, 0.0))
    only(f, None, 0)
    only(m, None, 0)
    f, m = wrench(aliv3, rb.roll_position_hold(aliv3, angle), euler=(angle, 0.0, 0.0))
    only(f, None, 0)
    only(m, None, 0)


def test_settings_give_pwm_within_limits(aliv3):
    s = rb.yaw(aliv3, 1.0, math.radians(6))
    assert np.all((s.pwm >= 1000) & (s.pwm <= 2000))
    assert s.pwm[6] < 1500 < s.pwm[7]


def test_other_layouts_and_wrong_signs_are_refused(aliv3):
    with pytest.raises(UserError, match="ALIV3 layout"):
        rb.vertical(load_vehicle(DATA / "quad_all_tilt_y.toml"))
    with pytest.raises(UserError, match="negative thrust"):
        rb.horizontal_x(aliv3, 1.0, math.radians(10))  # forward needs theta < 0
