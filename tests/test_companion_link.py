"""The companion's MAVLink on the wire (real UDP sockets on 127.0.0.1): what PX4 receives
from it, checked against PX4 v1.17's handling, and set-points forwarded from a ground
station on a second link."""

from __future__ import annotations

import math
import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from tiltquad_px4.companion.connection import parse_connection  # noqa: E402
from tiltquad_px4.companion.lateral import safe_lateral_force  # noqa: E402
from tiltquad_px4.companion.runner import CompanionConfig, run_companion  # noqa: E402
from tiltquad_px4.companion.setpoints import ForwardedSource  # noqa: E402
from tiltquad_px4.recording import read_recording  # noqa: E402


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakePx4:
    """PX4's side, hovering armed in OFFBOARD at 2 m; keeps what it receives."""

    def __init__(self, companion_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.to = ("127.0.0.1", companion_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.received: list = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.to)

    def run(self) -> None:
        next_hb = next_tm = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 0.5
                self.send(mavlink2.MAVLink_heartbeat_message(2, 12, 128 | 1, 6 << 16, 4, 3))
                self.send(mavlink2.MAVLink_extended_sys_state_message(0, 2))
            if now >= next_tm:
                next_tm += 0.02
                ms = int(now * 1000) & 0xFFFFFFFF
                self.send(mavlink2.MAVLink_local_position_ned_message(ms, 0, 0, -2, 0, 0, 0))
                self.send(mavlink2.MAVLink_attitude_message(ms, 0, 0, 0, 0, 0, 0))
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.received.append(m)
                if m.get_type() == "COMMAND_LONG":
                    self.send(mavlink2.MAVLink_command_ack_message(m.command, 0, 0, 0, 0, 0))


def test_setpoints_and_actuator_commands_as_px4_reads_them(aliv3, tmp_path):
    port, gcs_port = _port(), _port()
    px4 = FakePx4(port)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gmav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def ground_station():
        while not any(m.get_type() == "COMMAND_LONG" for m in list(px4.received)):
            time.sleep(0.02)                        # the companion's links are up
        for _ in range(15):                         # x, y, z and yaw given
            gcs.sendto(gmav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0b111111000, 1.5, -0.5, -2.5, 0, 0, 0, 0, 0, 0, 0.3, 0)
                .pack(gmav), ("127.0.0.1", gcs_port))
            time.sleep(0.1)

    threading.Thread(target=ground_station, daemon=True).start()
    log = tmp_path / "c.mcap"
    cfg = CompanionConfig(parse_connection(f"udpin://127.0.0.1:{port}"), 50.0,
                          safe_lateral_force(aliv3), 3.0, record_path=str(log),
                          gcs=parse_connection(f"udpin://127.0.0.1:{gcs_port}", "--gcs"))
    res = run_companion(aliv3, cfg, ForwardedSource(), threading.Event())
    px4.stop.set()
    px4.thread.join(5)
    assert res.active_cycles > 100 and res.actuator_acks > 100

    sps = [m for m in px4.received if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    acts = [m for m in px4.received if m.get_type() == "COMMAND_LONG" and m.command == 187]
    # mavlink_receiver.cpp: LOCAL_NED frame; z and yaw used, x/y position and velocity NaN,
    # x/y acceleration used (PositionControl's per-axis set-point)
    assert {m.coordinate_frame for m in sps} == {1}
    assert {m.type_mask for m in sps} == {1 | 2 | 8 | 16 | 32 | 256 | 2048}
    late = sps[len(sps) * 3 // 4:][:20]             # active, after the ground station's
    assert all(abs(m.z + 2.5) < 1e-6 and abs(m.yaw - 0.3) < 1e-6 for m in late)
    # while trimming at the end: a hold of where PX4 is, no acceleration
    assert sps[-1].z == -2.0 and sps[-1].afx == 0.0 and sps[-1].afy == 0.0
    # an onboard controller's heartbeat once a second
    beats = [m for m in px4.received if m.get_type() == "HEARTBEAT"]
    assert len(beats) >= 3 and {(m.type, m.autopilot) for m in beats} == {(18, 8)}
    # the estimate asked for at the loop's rate, from the first system heard
    intervals = {int(m.param1): m.param2 for m in px4.received
                 if m.get_type() == "COMMAND_LONG" and m.command == 511}
    assert intervals[32] == intervals[30] == 20000.0 and intervals[245] == 200000.0
    assert all(m.target_system == 1 for m in px4.received if m.get_type() == "COMMAND_LONG")
    # FunctionActuatorSet.hpp: param7 = 0 is the first set; params 5-6 NaN leave those outputs
    assert all(m.param7 == 0 and math.isnan(m.param5) and math.isnan(m.param6) for m in acts)
    # 1.5 m north, 0.5 m west, yaw 0.3 rad: a body force forward (theta2 = theta4 < 0,
    # eq. 2.4.5) and, rotated into the body frame, to the left (phi2 = phi4 < 0, eq. 2.4.7)
    mid = acts[len(acts) * 3 // 4]
    assert mid.param3 < -0.01 and abs(mid.param3 - mid.param4) < 1e-6
    assert mid.param1 < -0.01 and abs(mid.param1 - mid.param2) < 1e-6
    # the end: the trim values (0 for the ALIV3's 1500 us trim) sent several times
    assert [a.param1 for a in acts[-5:]] == [0.0] * 5
    assert all(a.param3 == 0.0 for a in acts[-5:])

    rec = read_recording(log)
    ref = rec["/reference"]
    assert abs(ref["x"][-1] - 1.5) < 1e-9 and abs(ref["y"][-1] + 0.5) < 1e-9
    assert ref["z"][0] == -2.0                      # before the ground station: hold
