"""The scripted manoeuvres of ``sitl run``: the attitude doublets and the velocity hold.

The hold must brake: its tilt accelerates the vehicle against its velocity (NED, FRD body:
roll right accelerates right, pitch up accelerates backwards), whatever the heading.  Checked
against the rigid-body physics of a tilted thrust vector, not against the formula it uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_bridge.flight import HOLD_TILT_MAX, hold_tilt
from sitl_bridge.maneuvers import MANEUVERS, get_maneuver
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.rotations import rotation_from_euler


def horizontal_acceleration(roll: float, pitch: float, yaw: float, g: float = 9.81):
    """NED horizontal acceleration of a vehicle whose thrust (along body -z) holds its weight
    in the vertical, at attitude (roll, pitch, yaw): eq. 2.5.15 with T = m g / cos."""
    r = rotation_from_euler(roll, pitch, yaw)
    thrust_dir = r @ np.array([0.0, 0.0, -1.0])
    a = thrust_dir * g / -thrust_dir[2]
    return a[:2]


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0, 90.0, 180.0, -120.0])
@pytest.mark.parametrize("vn, ve", [(1.0, 0.0), (0.0, -0.5), (0.3, 0.4), (-0.2, 0.1)])
def test_hold_tilt_brakes_at_any_heading(vn, ve, yaw_deg):
    yaw = math.radians(yaw_deg)
    roll, pitch = hold_tilt(vn, ve, yaw)
    a = horizontal_acceleration(roll, pitch, yaw)
    v = np.array([vn, ve])
    # against the velocity, about HOLD_KV (0.5 /s) times it (small tilts: tan ~ angle)
    assert a @ v < 0
    np.testing.assert_allclose(a, -0.5 * v, atol=0.02 * np.linalg.norm(v) + 1e-9)


def test_hold_tilt_is_limited_and_zero_at_rest():
    assert hold_tilt(0.0, 0.0, 1.0) == (0.0, 0.0)
    roll, pitch = hold_tilt(30.0, -30.0, 0.0)                      # fast: saturates
    assert abs(roll) == pytest.approx(HOLD_TILT_MAX) and abs(pitch) == pytest.approx(
        HOLD_TILT_MAX)
    assert HOLD_TILT_MAX == pytest.approx(math.radians(6.0))


def test_attitude_steps_are_doublets_that_leave_no_speed():
    """Each +10 deg step has an equal and opposite one of the same length (net tilt impulse
    zero), and the level phases and the yaw manoeuvre are velocity holds."""
    steps = get_maneuver("attitude-steps").steps
    for axis in ("roll_deg", "pitch_deg"):
        impulse = sum(getattr(s, axis) * s.duration_s for s in steps)
        assert impulse == 0.0
        assert {getattr(s, axis) for s in steps} == {10.0, -10.0, 0.0}
    assert all(s.hold for s in steps if s.roll_deg == 0.0 and s.pitch_deg == 0.0)
    yaw = get_maneuver("yaw").steps
    assert all(s.hold for s in yaw)
    assert [s.yaw_deg for s in yaw] == [90.0, 0.0, 90.0, 180.0, 270.0, 360.0]
    assert MANEUVERS["flight-test"].steps == steps + yaw


def test_unknown_manoeuvre_names_the_known_ones():
    with pytest.raises(UserError, match="known: hover, yaw, attitude-steps, flight-test"):
        get_maneuver("loop")
