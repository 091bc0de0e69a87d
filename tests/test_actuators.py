"""Actuator models against section 2.3 / 2.7.1-2.7.2 and the parameter sheet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.model.actuators import (
    motor_pwm_for_speed,
    steady_motor_speed,
    steady_servo_angle,
    thrust,
    torque,
)
from tiltquad_px4.model.dynamics import Plant


def test_motor_static_map_saturation_dead_zone_and_integer_pwm(aliv3):
    m = aliv3.rotors[0].motor
    assert steady_motor_speed(m, 1000) == 0.0
    assert steady_motor_speed(m, 1049) == 0.0  # dead zone
    assert steady_motor_speed(m, 1050) == pytest.approx(1.05 * 50)
    assert steady_motor_speed(m, 2500) == pytest.approx(1050.0)  # saturated at 2000 us
    assert steady_motor_speed(m, 1600.4) == steady_motor_speed(m, 1600)  # integer PWM
    assert steady_motor_speed(m, 1600.6) == steady_motor_speed(m, 1601)
    assert motor_pwm_for_speed(m, 649.89435) == pytest.approx(1618.947, abs=1e-3)


def test_propeller_thrust_and_torque(aliv3):
    p = aliv3.rotors[0].propeller
    w = 649.894
    assert thrust(p, w) == pytest.approx(1.105e-5 * w * w)
    assert torque(p, w) / thrust(p, w) == pytest.approx(1.65e-7 / 1.105e-5)
    # hover: four rotors carry the weight, eq. 2.4.4
    assert 4 * thrust(p, math.sqrt(aliv3.mass * aliv3.gravity / (4 * p.kt))) == pytest.approx(
        aliv3.mass * aliv3.gravity)


def test_motor_first_order_response(aliv3):
    """eq. 2.3.4: after one time constant the speed reaches 1 - 1/e of the step."""
    plant = Plant(aliv3, dt=0.0005)
    tau = aliv3.rotors[0].motor.time_constant
    pwm = np.array([1500.0] * 4 + [1500.0] * 4)
    plant.step(pwm, n=round(tau / plant.dt))
    target = 1.05 * 500
    assert plant.motor_speeds[0] == pytest.approx(target * (1 - math.exp(-1)), rel=1e-4)


def test_servo_trim_range_dead_band_and_rate_limit(aliv3):
    s = aliv3.servos[0]
    assert steady_servo_angle(s, 1500) == 0.0
    assert steady_servo_angle(s, 2000) == pytest.approx(math.radians(60), rel=1e-4)
    assert steady_servo_angle(s, 1000) == pytest.approx(math.radians(-60), rel=1e-4)
    plant = Plant(aliv3)
    base = np.array([1000.0] * 4 + [1500.0] * 4)
    small = base.copy()
    small[4] = 1504  # within the 5 us dead band: the servo does not move
    plant.step(small, n=500)
    assert plant.servo_angles[0] == 0.0
    big = base.copy()
    big[4] = 2000  # full deflection: the first-order response is rate limited
    plant.step(big, n=50)
    assert plant.servo_angles[0] == pytest.approx(s.rate_limit * 0.05, rel=1e-6)
    plant.step(big, n=3000)
    assert plant.servo_angles[0] == pytest.approx(steady_servo_angle(s, 2000), rel=1e-6)
