"""The companion and the companion-tilts airframe agree on who owns which servo.

The ALIV3's airframe keeps theta2 and theta4 with PX4 for yaw (its motors cannot yaw it), so
the companion, told so (``--px4-servos``, which ``sitl run`` reads from the airframe's
Servo functions), must make body Fx through the core and body Fy with phi2 = phi4 (thesis
eqs. 2.4.7-2.4.8: sideways motion by tilting rotors 2 and 4 about x alike)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.translation_run import px4_servo_names
from tiltquad_px4.companion.lateral import LateralLaw, ServoForceMap, Setpoint
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.allocation import allocate
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.px4.companion_airframe import yaw_servos

REPO = Path(__file__).resolve().parents[1]
AIRFRAME = REPO / "airframes" / "companion" / "init.d-posix" / "airframes" / \
    "14101_aliv3_companion"


@pytest.fixture(scope="module")
def aliv3():
    return load_vehicle("aliv3")


def test_the_airframe_gives_px4_the_servos_the_generator_keeps_for_yaw(aliv3):
    a = allocate(aliv3)
    assert px4_servo_names(AIRFRAME, "aliv3") == [a.actuator_names[i] for i in yaw_servos(a)]
    classic = REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"
    assert px4_servo_names(classic, "aliv3") == [s.name for s in aliv3.servos]


def _settle(law, sp, yaw=0.0):
    for _ in range(100):                                 # past the servos' rate limit
        out = law.update(np.zeros(3), np.zeros(3), yaw, sp, 0.02)
    return out


def test_without_the_yaw_servos_x_goes_to_the_core_and_y_to_phi(aliv3):
    sm = ServoForceMap.of(aliv3, px4_servos=("theta2", "theta4"))
    law = LateralLaw(aliv3, 100.0, servo_map=sm)
    law.accel_max = 1.0
    out = _settle(law, Setpoint(10.0, 0.0, -2.0, 0.0))       # north, heading north: body x
    assert np.allclose(out.servo_angles, 0.0, atol=1e-12)
    assert out.core_accel == pytest.approx([1.0, 0.0], abs=1e-9) and out.blend == 0.0
    law.reset()
    out = _settle(law, Setpoint(0.0, 10.0, -2.0, 0.0))       # east: body y
    phi2, phi4, theta2, theta4 = out.servo_angles
    assert phi2 == pytest.approx(phi4) and phi2 > 0 and theta2 == theta4 == 0.0
    assert np.allclose(out.core_accel, 0.0, atol=1e-9)
    # eq. 2.4.7: two rotors at hover thrust tilted by phi give m a = 2 (m g / 4) sin(phi)
    assert 2 * aliv3.mass * aliv3.gravity / 4 * math.sin(phi2) == pytest.approx(
        aliv3.mass * 1.0, rel=2e-2)


def test_at_90_deg_yaw_world_x_is_body_y_and_flies_level(aliv3):
    law = LateralLaw(aliv3, 100.0, servo_map=ServoForceMap.of(
        aliv3, px4_servos=("theta2", "theta4")))
    law.accel_max = 1.0
    out = _settle(law, Setpoint(10.0, 0.0, -2.0, math.radians(90)), yaw=math.radians(90))
    assert np.allclose(out.core_accel, 0.0, atol=1e-9) and out.servo_angles[0] < 0


def test_a_vehicle_left_without_lateral_servos_is_refused(aliv3):
    with pytest.raises(UserError, match="no tilt servo makes a lateral force"):
        ServoForceMap.of(aliv3, px4_servos=("phi2", "phi4", "theta2", "theta4"))
