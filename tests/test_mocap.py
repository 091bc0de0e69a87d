"""Motion capture to PX4: the UDP pose format, pose sources, ODOMETRY as PX4's
handle_message_odometry (mavlink_receiver.cpp) reads it, the forwarder over real UDP on
127.0.0.1, and the bridge's simulated motion capture (--mocap-port, --no-gps)."""

from __future__ import annotations

import math
import os
import socket
import sys
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sitl_bridge import BridgeConfig  # noqa: E402
from sitl_bridge.mocap_stream import MocapStream  # noqa: E402
from tests.px4_standin.harness import BridgeThread, FakePx4  # noqa: E402
from tiltquad_px4.companion.mocap import (  # noqa: E402
    POSE_FORMAT,
    MocapForwarder,
    Pose,
    _qtm_pose,
    decode_pose,
    encode_pose,
    odometry_fields,
    open_pose_source,
    zup_to_ned,
)
from tiltquad_px4.errors import UserError  # noqa: E402
from tiltquad_px4.model.dynamics import Plant  # noqa: E402
from tiltquad_px4.model.rotations import euler_from_quaternion, quaternion_of  # noqa: E402

POSE = Pose(12.5, (1.0, -2.0, -1.5), tuple(quaternion_of(0.1, -0.2, 1.0)), (1e-4, 2e-4, 3e-4),
            (4e-4, 5e-4, 6e-4))


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_pose_datagram_round_trip_and_refusals():
    data = encode_pose(POSE, 12_500_000)
    assert len(data) == POSE_FORMAT.size == 96 and data[:4] == b"TQMC"
    back = decode_pose(data)
    assert back.time_s == 12.5 and back.position == POSE.position
    np.testing.assert_allclose(back.q, POSE.q, atol=1e-15)
    np.testing.assert_allclose(back.attitude_variance, POSE.attitude_variance, rtol=1e-6)
    for bad in (data[:-1], b"XXXX" + data[4:], encode_pose(Pose(0, (math.nan, 0, 0),
                                                                (1, 0, 0, 0)), 0),
                encode_pose(Pose(0, (0, 0, 0), (2, 0, 0, 0)), 0)):
        with pytest.raises(ValueError):
            decode_pose(bad)


def test_odometry_fields_are_what_px4s_handler_reads():
    """Encoded by pymavlink and decoded again, then read the way handle_message_odometry
    does: frame_id LOCAL_NED copies the position, covariance entries 0/6/11 and 15/18/20 are
    the variances, estimator type VISION goes to vehicle_visual_odometry (EKF2's input)."""
    fields = odometry_fields(POSE, 123_456)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=197)
    msg = mav.odometry_encode(**fields)
    m = mav.decode(bytearray(msg.pack(mav)))
    assert m.get_type() == "ODOMETRY" and m.time_usec == 123_456
    assert m.frame_id == mavlink2.MAV_FRAME_LOCAL_NED
    assert m.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD
    assert m.estimator_type == mavlink2.MAV_ESTIMATOR_TYPE_VISION
    np.testing.assert_allclose((m.x, m.y, m.z), POSE.position, rtol=1e-6)
    np.testing.assert_allclose(m.q, POSE.q, atol=1e-7)
    cov = np.array(m.pose_covariance)
    np.testing.assert_allclose(cov[[0, 6, 11]], POSE.position_variance, rtol=1e-6)
    np.testing.assert_allclose(cov[[15, 18, 20]], POSE.attitude_variance, rtol=1e-6)
    assert all(math.isnan(v) for v in (m.vx, m.vy, m.vz))           # no velocity fused
    assert m.quality >= 0                                           # EKF2_EV_QMIN 0
    roll, pitch, yaw = euler_from_quaternion(np.array(m.q))
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.2, 1.0), abs=1e-6)


def test_z_up_lab_frames_become_ned():
    # a body yawed +30 deg about the lab's z (up) is yawed -30 deg about NED's down axis
    a = math.radians(30)
    pos, q = zup_to_ned((1.0, 2.0, 3.0), (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)))
    assert pos == (1.0, -2.0, -3.0)
    assert euler_from_quaternion(np.array(q))[2] == pytest.approx(-a)
    # QTM's rotation matrix, column by column, positions in mm
    c, s = math.cos(a), math.sin(a)
    matrix = (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)

    class P:
        x, y, z = 1000.0, 2000.0, 500.0

    pos, q = _qtm_pose(P, matrix)
    assert pos == pytest.approx((1.0, -2.0, -0.5))
    assert euler_from_quaternion(np.array(q))[2] == pytest.approx(-a)


@pytest.mark.parametrize(("spec", "message"), [
    ("tcp://127.0.0.1:5000", "unknown source"),
    ("udp://127.0.0.1", "give udp://HOST:PORT"),
    ("udp://127.0.0.1:99999", "the port must be a number"),
    ("qualisys://10.0.0.5", "body=NAME"),
    ("vicon://?body=x", "body=NAME"),
])
def test_bad_specs_are_user_errors(spec, message):
    with pytest.raises(UserError, match=message):
        open_pose_source(spec)


def test_missing_sdk_and_unreachable_qualisys_are_user_errors(monkeypatch):
    monkeypatch.setitem(sys.modules, "motioncapture", None)
    with pytest.raises(UserError, match=r"needs the Python package motioncapture: pip install"):
        open_pose_source("optitrack://127.0.0.1?body=aliv3")
    pytest.importorskip("qtm_rt")
    src = open_pose_source(f"qualisys://127.0.0.1:{_free_udp_port()}?body=aliv3")
    with pytest.raises(UserError, match="qualisys://127.0.0.1"):
        for _ in range(50):                           # the connection fails in its thread
            src.receive(0.1)
    src.close()


def test_udp_source_skips_bad_datagrams():
    src = open_pose_source("udp://127.0.0.1:0")
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.sendto(b"garbage", src.address)
    out.sendto(encode_pose(POSE, 7_000_000), src.address)
    pose = src.receive(2.0)
    assert pose is not None and pose.time_s == 7.0 and src.bad_datagrams == 1
    assert src.receive(0.05) is None
    src.close()
    out.close()


def test_forwarder_sends_odometry_over_udp_at_its_rate_limit():
    """A 200 Hz pose stream in, ODOMETRY out through pymavlink's UDP link, limited to 50 Hz."""
    src = open_pose_source("udp://127.0.0.1:0")
    px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)     # PX4's MAVLink UDP port
    px4.bind(("127.0.0.1", 0))
    px4.settimeout(2.0)
    link = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=197)

    def send_fields(f: dict) -> None:
        link.sendto(mav.odometry_encode(**f).pack(mav), px4.getsockname())

    fwd = MocapForwarder(src, send_fields, rate_limit_hz=50.0)
    fwd.start()
    stop = threading.Event()

    def stream() -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        k = 0
        while not stop.is_set():
            p = Pose(k * 0.005, (0.01 * k, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0))
            s.sendto(encode_pose(p, k * 5000), src.address)
            k += 1
            time.sleep(0.005)
        s.close()

    sender = threading.Thread(target=stream)
    sender.start()
    rx = mavlink2.MAVLink(None)
    got, t0 = [], time.monotonic()
    while time.monotonic() - t0 < 1.0:
        for m in rx.parse_buffer(px4.recv(512)) or []:
            got.append((time.monotonic(), m))
    stop.set()
    sender.join()
    fwd.stop()
    c = fwd.counters
    assert all(m.get_type() == "ODOMETRY" for _, m in got)
    assert 35 <= len(got) <= 52                                    # 50 Hz for 1 s
    assert c.received > 1.8 * c.sent and c.skipped_rate == c.received - c.sent
    assert c.send_errors == 0
    gaps = np.diff([t for t, _ in got])
    assert gaps.min() > 0.015                                       # never faster than 50 Hz
    xs = [m.x for _, m in got]
    assert np.all(np.diff(xs) > 0) and all(m.z == pytest.approx(-1.0) for _, m in got)
    src.close()
    px4.close()
    link.close()


def test_bridge_mocap_stream_has_its_latency_and_noise(aliv3):
    port = _free_udp_port()
    src = open_pose_source(f"udp://127.0.0.1:{port}")
    plant = Plant(aliv3)
    plant.reset(position=(1.0, 2.0, -3.0), euler=(0.0, 0.0, 0.5))
    stream = MocapStream(port, np.random.default_rng(1), noise_m=0.01, latency_s=0.02)
    sent_at = {}
    for step in range(1, 501):                                      # 2 s at 250 Hz
        t_us = step * 4000
        before = stream.sent
        stream.update(t_us, plant)
        if stream.sent > before:
            sent_at[stream.sent] = t_us
    poses = [src.receive(1.0) for _ in range(stream.sent)]
    assert 196 <= stream.sent <= 200 and all(p is not None for p in poses)  # 100 Hz
    lat = [sent_at[i + 1] / 1e6 - p.time_s for i, p in enumerate(poses)]
    assert min(lat) >= 0.02 - 1e-9 and max(lat) < 0.02 + 0.004 + 1e-9
    pos = np.array([p.position for p in poses])
    assert np.abs(pos.mean(axis=0) - (1.0, 2.0, -3.0)).max() < 0.003
    assert pos.std(axis=0) == pytest.approx([0.01] * 3, rel=0.2)
    yaw = [euler_from_quaternion(np.array(p.q))[2] for p in poses]
    assert np.mean(yaw) == pytest.approx(0.5, abs=0.003)
    assert poses[0].position_variance == pytest.approx((1e-4,) * 3)
    src.close()
    stream.close()


def test_bridge_without_gps_sends_mocap_on_the_simulated_clock(aliv3):
    port = _free_udp_port()
    src = open_pose_source(f"udp://127.0.0.1:{port}")
    cfg = BridgeConfig(port=0, speed=0.0, free_run_speed=0.0, free_run_max_s=0.0,
                       stall_timeout_s=2.0, wait_for_heartbeat_s=2.0, duration_s=1.0,
                       gps=False, mocap_port=port, mocap_latency_s=0.0)
    bt = BridgeThread(aliv3, cfg)
    px4 = FakePx4(bt.port)
    kinds = set()
    while True:
        m = px4.recv(3.0)
        assert m is not None
        kinds.add(m.get_type())
        if m.get_type() == "HIL_SENSOR" and m.time_usec >= 1_000_000:
            break
    bt.join()
    px4.close()
    assert "HIL_GPS" not in kinds and "HIL_SENSOR" in kinds
    poses = []
    while (p := src.receive(0.5)) is not None:
        poses.append(p)
    src.close()
    assert 95 <= len(poses) <= 101                                   # 100 Hz for 1 s
    t = np.array([p.time_s for p in poses])
    # captures on the 4 ms simulated clock at 100 Hz: 8 or 12 ms apart, 10 ms on average
    assert set(np.round(np.diff(t), 6)) <= {0.008, 0.012}
    assert np.diff(t).mean() == pytest.approx(0.01, abs=3e-4)
    assert np.abs(np.array([p.position for p in poses])).max() < 0.02  # at rest at the origin


def test_bad_mocap_options_are_user_errors():
    with pytest.raises(UserError, match="--mocap-port"):
        BridgeConfig(mocap_port=70000)
    with pytest.raises(UserError, match="--mocap-noise"):
        BridgeConfig(mocap_noise_m=-1.0)


def test_global_origin_is_what_px4s_set_gps_global_origin_handler_reads():
    """mavlink_receiver.cpp: latitude/longitude in 1e-7 deg, altitude in mm, for its system."""
    from tiltquad_px4.companion.mocap import global_origin_fields

    mav = mavlink2.MAVLink(None, srcSystem=5, srcComponent=197)
    m = mav.decode(bytearray(mav.set_gps_global_origin_encode(
        **global_origin_fields(38.737, -9.139, 100.0, 5)).pack(mav)))
    assert m.get_type() == "SET_GPS_GLOBAL_ORIGIN" and m.target_system == 5
    assert (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3) == pytest.approx(
        (38.737, -9.139, 100.0), abs=1e-7)
