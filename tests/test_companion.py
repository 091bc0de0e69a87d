"""The companion's pieces against independent truth: the thesis' rebalancing equations
(section 2.4.3), PX4's Actuator Set output mapping (mixer_module.cpp), the safety rules, the
connection strings and the waypoint format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.companion.connection import parse_connection
from tiltquad_px4.companion.lateral import LateralLaw, Setpoint, safe_lateral_force
from tiltquad_px4.companion.safety import TRIM_REPEATS, Px4Status, Safety
from tiltquad_px4.companion.servo_map import (
    actuator_set_value,
    angle_of_actuator_set_value,
)
from tiltquad_px4.companion.setpoints import LEVEL_TRANSLATION, read_waypoints
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.rebalancing import horizontal_x, horizontal_y


def test_actuator_set_value_is_pxs_linear_map_of_the_servo_pwm(aliv3):
    s = aliv3.servos[2]
    # eq. 2.3.5: 30 deg is 30 / 60 * 500 us = 250 us above trim, 1750 us; PX4 maps [-1, 1]
    # linearly onto [1000, 2000] us for functions 301-306: 1750 us is 0.5
    assert actuator_set_value(s, math.radians(30.0)) == pytest.approx(0.5, abs=1e-4)
    assert actuator_set_value(s, 0.0) == pytest.approx(0.0)
    assert actuator_set_value(s, math.radians(-90.0)) == -1.0          # clipped
    a = np.linspace(-1.0, 1.0, 9)
    assert np.allclose(actuator_set_value(s, angle_of_actuator_set_value(s, a)), a)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_servo_angle_for_a_force_matches_the_thesis_rebalancing(aliv3, axis):
    law = LateralLaw(aliv3, 100.0)
    accel = 1.5                                                   # m/s^2 along the axis
    sp = Setpoint(10.0, 0.0, -2.0, 0.0) if axis == "x" else Setpoint(0.0, 10.0, -2.0, 0.0)
    law.gains = law.gains.__class__(vel_p=accel / law.gains.vel_max, vel_i=0.0)
    law.accel_max = 10.0
    for _ in range(50):                                           # past the rate limit
        out = law.update(np.zeros(3), np.zeros(3), 0.0, sp, 0.02)
    hover = aliv3.mass * aliv3.gravity / 4.0
    if axis == "x":     # eqs. 2.4.5-2.4.6, theta2 = theta4 = theta, T2 = T4 = -m u'/(2 sin)
        theta = out.servo_angles[2]
        assert out.servo_angles[3] == pytest.approx(theta)
        assert horizontal_x(aliv3, accel, theta).thrust[1] == pytest.approx(hover, rel=1e-3)
    else:               # eqs. 2.4.7-2.4.8, phi2 = phi4 = phi, T2 = T4 = m v'/(2 sin phi)
        phi = out.servo_angles[0]
        assert horizontal_y(aliv3, accel, phi).thrust[1] == pytest.approx(hover, rel=1e-3)
    assert np.allclose(out.core_accel, 0.0, atol=1e-9) and out.blend == pytest.approx(1.0)


def test_force_beyond_the_bound_goes_to_the_core_and_is_reported(aliv3):
    bound = safe_lateral_force(aliv3)
    assert bound == pytest.approx(aliv3.mass * 9.81 * math.tan(math.radians(6.0)))
    law = LateralLaw(aliv3, bound)
    law.accel_max = 3.0
    yaw = math.radians(90.0)                      # facing east: world +x is body -y
    for _ in range(50):
        out = law.update(np.zeros(3), np.zeros(3), yaw, Setpoint(5.0, 0.0, -2.0, yaw), 0.02)
    assert out.servo_limited
    assert np.hypot(*out.servo_force_body) == pytest.approx(bound, rel=1e-6)
    assert out.servo_force_body[1] < 0 and abs(out.servo_force_body[0]) < 1e-6
    # what the servos give plus the core's share is the whole demand, in the world frame
    servo_world = np.array([-out.servo_force_body[1], out.servo_force_body[0]]) / aliv3.mass
    assert np.allclose(servo_world + out.core_accel, out.accel_demand, atol=1e-9)
    assert 0.0 < out.blend < 1.0


def test_servo_rate_limit_holds_per_cycle(aliv3):
    law = LateralLaw(aliv3, 100.0)
    law.accel_max = 10.0
    out = law.update(np.zeros(3), np.zeros(3), 0.0, Setpoint(10.0, 0.0, -2.0, 0.0), 0.02)
    assert np.max(np.abs(out.servo_angles)) == pytest.approx(
        math.radians(aliv3.servos[2].rate_limit_deg_s) * 0.02)
    assert out.servo_limited and np.hypot(*out.core_accel) > 0


def _status(**kw):
    base = dict(heartbeat_age=0.1, estimate_age=0.01, armed=True, offboard=False,
                airborne=True)
    base.update(kw)
    return Px4Status(**base)


def test_safety_waits_engages_trims_and_does_not_retake_from_the_pilot():
    s = Safety(engage=True)
    assert s.update(0.0, _status(heartbeat_age=None)).state == "waiting"
    a = s.update(0.1, _status(armed=False))
    assert a.state == "waiting" and not a.command_servos
    a = s.update(0.2, _status(airborne=False))
    assert a.state == "ready" and a.stream_setpoints and not a.request_offboard
    assert s.update(0.3, _status()).request_offboard
    assert not s.update(0.4, _status()).request_offboard          # retried after 1 s only
    a = s.update(0.5, _status(offboard=True))
    assert a.state == "active" and a.command_servos
    trims = [s.update(0.6 + 0.02 * i, _status()) for i in range(TRIM_REPEATS + 1)]
    assert [x.send_trim for x in trims] == [True] * TRIM_REPEATS + [False]
    assert not any(x.command_servos for x in trims)
    assert not any(s.update(3.0 + i, _status()).request_offboard for i in range(3))
    assert s.update(9.0, _status(offboard=True)).state == "active"   # the pilot's choice


def test_safety_trims_on_disarm_and_on_stop_then_stops():
    s = Safety()
    s.update(0.0, _status(offboard=True))
    assert s.update(0.1, _status(armed=False)).send_trim
    s = Safety()
    s.update(0.0, _status(offboard=True))
    s.stop()
    acts = [s.update(0.1 + i, _status(offboard=True)) for i in range(TRIM_REPEATS + 1)]
    assert all(a.send_trim for a in acts[:TRIM_REPEATS]) and acts[-1].state == "stopped"
    s = Safety()
    s.stop()                                       # PX4 never heard: nothing to send
    assert s.update(0.0, _status(heartbeat_age=None)).state == "stopped"


@pytest.mark.parametrize("url, device, baud", [
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", 0),
    ("udp://:14540", "udpin:0.0.0.0:14540", 0),
    ("udpout://127.0.0.1:14580", "udpout:127.0.0.1:14580", 0),
    ("tcp://localhost:5760", "tcp:localhost:5760", 0),
    ("serial:///dev/ttyAMA0:921600", "/dev/ttyAMA0", 921600)])
def test_connection_strings(url, device, baud):
    e = parse_connection(url)
    assert (e.device, e.baud) == (device, baud)


@pytest.mark.parametrize("url", ["14540", "udpin://0.0.0.0", "udpin://0.0.0.0:0",
                                 "tcp://:5760", "serial:///dev/ttyAMA0", "serial://tty:9600",
                                 "http://x:1", "udpin://a b:1"])
def test_bad_connection_strings_name_the_option(url):
    with pytest.raises(UserError, match="^--connect "):
        parse_connection(url)


def test_waypoints_file_and_its_errors(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("[[waypoint]]\nx = 1.0\ny = -2\nhold_s = 4\n[[waypoint]]\nx = 0\ny = 0\n"
                 "up = 0.5\nyaw_deg = 90\n")
    src = read_waypoints(p)
    assert src.duration == 14.0 and src.step_at(5.0)[1].dyaw_deg == 90.0
    for text, key in (("[[waypoint]]\nx = 1\n", "waypoint[0].y"),
                      ("[[waypoint]]\nx = 1\ny = 'a'\n", "waypoint[0].y"),
                      ("[[waypoint]]\nx = 1\ny = 1\nz = 3\n", "waypoint[0].z"),
                      ("[[waypoint]]\nx = 1\ny = 1\nhold_s = 0\n", "waypoint[0].hold_s"),
                      ("speed = 2\n", "speed"), ("x = [\n", "not a TOML")):
        p.write_text(text)
        with pytest.raises(UserError, match=rf"^{p}: .*{key}".replace("[", r"\[")
                           .replace("]", r"\]")):
            read_waypoints(p)


def test_level_translation_table():
    moves = [(s.dx, s.dy, s.dyaw_deg) for s in LEVEL_TRANSLATION]
    assert (2.0, 0.0, 0.0) in moves and (0.0, 2.0, 0.0) in moves and (2.0, 0.0, 90.0) in moves
    diag = [s for s in LEVEL_TRANSLATION if s.dx and s.dy]
    assert all(math.hypot(s.dx, s.dy) == pytest.approx(2.0) and s.dx == s.dy for s in diag)
    assert all(s.hold_s == 10.0 for s in LEVEL_TRANSLATION)


def test_tracker_follows_the_first_autopilot_and_ignores_other_systems():
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as m2

    from tiltquad_px4.companion.px4_link import Px4Tracker

    def wire(sysid, msg):
        mav = m2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        return m2.MAVLink(None).parse_buffer(msg.pack(mav))[0]

    tr = Px4Tracker()
    tr.on_message(wire(255, m2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), 0.0)  # a GCS
    assert tr.system is None
    tr.on_message(wire(3, m2.MAVLink_heartbeat_message(2, 12, 128 | 1, 6 << 16, 4, 3)), 0.1)
    tr.on_message(wire(1, m2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)), 0.2)
    tr.on_message(wire(1, m2.MAVLink_local_position_ned_message(0, 9, 9, 9, 0, 0, 0)), 0.2)
    tr.on_message(wire(3, m2.MAVLink_local_position_ned_message(0, 1, 2, -3, 0, 0, 0)), 0.3)
    assert tr.system == 3 and tr.armed and tr.offboard       # PX4 main mode 6, armed bit
    assert (tr.estimate.x, tr.estimate.y, tr.estimate.z) == (1.0, 2.0, -3.0)
    tr.on_message(wire(3, m2.MAVLink_extended_sys_state_message(0, 2)), 0.4)     # in air
    tr.on_message(wire(3, m2.MAVLink_heartbeat_message(2, 12, 129, (4 << 16) | (2 << 24), 4,
                                                       3)), 0.4)            # AUTO.TAKEOFF
    assert not tr.status(0.4).airborne                  # --engage waits for the climb's end
    tr.on_message(wire(3, m2.MAVLink_heartbeat_message(2, 12, 129, (4 << 16) | (3 << 24), 4,
                                                       3)), 0.5)            # AUTO.LOITER
    assert tr.status(0.5).airborne
