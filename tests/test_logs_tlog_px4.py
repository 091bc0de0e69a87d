"""A PX4-style tlog written here with pymavlink (no public PX4 tlog exists): ATTITUDE,
ATTITUDE_TARGET, SERVO_OUTPUT_RAW on two ports, HEARTBEAT arming, PARAM_VALUE."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from tiltquad_px4.logs import load_log
from tiltquad_px4.logs.analysis import analyse


def _euler_to_q(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


@pytest.fixture(scope="module")
def px4_tlog(tmp_path_factory):
    from pymavlink.dialects.v20 import common as mavlink

    path = tmp_path_factory.mktemp("tlog") / "px4.tlog"
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000.0
    frames = []

    def put(t, msg):
        frames.append(struct.pack(">Q", int(round((t0 + t) * 1e6))) + msg.pack(mav))

    put(0.0, mavlink.MAVLink_param_value_message(b"SYS_AUTOSTART", 4100, 6, 2, 0))
    put(0.0, mavlink.MAVLink_param_value_message(b"PWM_MAIN_MIN1", 1000, 9, 2, 1))
    truth = []
    for i in range(1000):                               # 20 s at 50 Hz
        t = 0.02 * i
        armed = 2.0 <= t < 18.0
        if i % 25 == 0:
            put(t, mavlink.MAVLink_heartbeat_message(
                2, 12, 128 | 1 if armed else 1, 0, 4, 3))
        ref = math.radians(10.0) if 5.0 <= t < 10.0 else 0.0
        roll = ref - math.radians(1.0) * math.sin(t)     # a known tracking error
        put(t, mavlink.MAVLink_attitude_message(int(t * 1000), roll, 0.0, 0.2, 0.0, 0.0, 0.0))
        put(t + 0.001, mavlink.MAVLink_attitude_target_message(
            int(t * 1000), 0, _euler_to_q(ref, 0.0, 0.2), 0.0, 0.0, 0.0, 0.6))
        pwm = [1500 + i % 7, 1510, 1520, 1530] + [0] * 12
        put(t, mavlink.MAVLink_servo_output_raw_message(int(t * 1e6) & 0xFFFFFFFF, 0, *pwm))
        put(t, mavlink.MAVLink_servo_output_raw_message(
            int(t * 1e6) & 0xFFFFFFFF, 1, 1400, 1450, 1550 + i % 3, 1600, *[0] * 12))
        truth.append((t, armed, ref, roll, pwm[0]))
    frames.sort(key=lambda f: f[:8])                   # a tlog is in receive order
    path.write_bytes(b"".join(frames))
    return path, np.array(truth, dtype=float)


def test_px4_tlog_is_read_with_tiltquad_names(px4_tlog):
    path, _ = px4_tlog
    log = load_log(path)
    assert log.format == "tlog" and log.software.startswith("PX4")
    assert log.tiltquad and log.vehicle_type == "tilt-quad"
    assert [o.name for o in log.outputs] == ["motor1", "motor2", "motor3", "motor4", "phi2",
                                            "phi4", "theta2", "theta4"]
    assert [o.instance for o in log.outputs] == [0] * 4 + [1] * 4
    assert log.duration_s == pytest.approx(19.981, abs=1e-6)


def test_px4_tlog_metrics_against_the_written_values(px4_tlog):
    path, truth = px4_tlog
    m = analyse(load_log(path)).to_dict()
    t, armed, ref, roll, pwm1 = truth.T
    armed = armed > 0.5
    assert m["segments"]["armed"][0] == pytest.approx([2.0, 18.0], abs=1e-6)
    a0 = m["actuators"][0]
    # armed window: HEARTBEAT at 2.0 s starts it and the one at 18.0 s ends it (inclusive)
    win = (t >= 2.0) & (t <= 18.0)
    assert a0["mean_us"] == pytest.approx(pwm1[win].mean(), rel=1e-12)
    assert a0["max_us"] == pwm1[win].max() and a0["min_us"] == pwm1[win].min()
    assert m["actuators"][4]["mean_us"] == 1400.0
    # attitude target 1 ms after each ATTITUDE: the estimate is compared with the previous one
    err = []
    for k in np.nonzero(win)[0]:
        if k == 0:
            continue
        err.append(ref[k - 1] - roll[k])
    rmse = math.degrees(math.sqrt(np.mean(np.square(err))))
    assert m["attitude"]["roll"]["rmse_deg"] == pytest.approx(rmse, rel=1e-6)
    # the 10 deg roll step at 5 s is found
    steps = [s for s in m["steps"] if s["signal"] == "roll"]
    assert [round(s["t_step_s"], 3) for s in steps] == [5.001, 10.001]
    assert steps[0]["reference"] == pytest.approx(10.0, abs=1e-4)


def test_quaternion_attitude_and_actuator_output_status(tmp_path):
    """Without ATTITUDE and SERVO_OUTPUT_RAW: ATTITUDE_QUATERNION and ACTUATOR_OUTPUT_STATUS."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for i in range(200):
        t = 1_700_000_000.0 + 0.05 * i
        stamp = struct.pack(">Q", int(round(t * 1e6)))
        frames.append(stamp + mavlink.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3).pack(mav))
        q = _euler_to_q(0.1, -0.2, 3.0)
        frames.append(stamp + mavlink.MAVLink_attitude_quaternion_message(
            i * 50, *q, 0.01, 0.02, 0.03).pack(mav))
        frames.append(stamp + mavlink.MAVLink_actuator_output_status_message(
            i * 50000, 4, [1100.0 + i, 1200.0, 1300.0, 1400.0] + [0.0] * 28).pack(mav))
    path = tmp_path / "q.tlog"
    path.write_bytes(b"".join(frames))
    log = load_log(path)
    att = log.signals["attitude"]
    assert att.source == "ATTITUDE_QUATERNION"
    np.testing.assert_allclose(att.values[0], [0.1, -0.2, 3.0], atol=1e-6)
    np.testing.assert_allclose(log.signals["rates"].values[0], [0.01, 0.02, 0.03], rtol=1e-6)
    assert log.signals["outputs"].source.startswith("ACTUATOR_OUTPUT_STATUS")
    m = analyse(log).to_dict()
    assert m["actuators"][0]["mean_us"] == pytest.approx(1100 + 199 / 2)
    assert m["actuators"][3]["max_us"] == 1400.0
