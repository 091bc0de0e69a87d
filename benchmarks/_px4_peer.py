"""A PX4-like MAVLink peer for the companion benchmarks: its own process on 127.0.0.1.

It sends to the client's UDP port what the companion needs of PX4 (HEARTBEAT armed in
OFFBOARD, EXTENDED_SYS_STATE in air and, with ``telemetry``, LOCAL_POSITION_NED and ATTITUDE
at 50 Hz) and acknowledges every COMMAND_LONG / COMMAND_INT.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

os.environ.setdefault("MAVLINK20", "1")


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(port: int, telemetry: bool) -> None:
    """Run the peer until killed, sending to 127.0.0.1:``port``."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                      source_component=1)
    mav = conn.mav
    t0 = time.monotonic()
    next_hb = next_tm = t0
    while True:
        now = time.monotonic()
        if now >= next_hb:
            next_hb += 0.5
            mav.heartbeat_send(2, 12, 128 | 1, 6 << 16, 4)        # armed, OFFBOARD
            mav.extended_sys_state_send(0, 2)                       # in air
        if telemetry and now >= next_tm:
            next_tm += 0.02
            ms = int((now - t0) * 1000)
            mav.local_position_ned_send(ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0)
            mav.attitude_send(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        m = conn.recv_match(blocking=True, timeout=0.005)
        if m is not None and m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            mav.command_ack_send(m.command, 0, 0, 0, m.get_srcSystem(), m.get_srcComponent())


@contextlib.contextmanager
def peer(telemetry: bool = True) -> Iterator[int]:
    """The peer in a subprocess for the ``with`` block; yields the port to listen on."""
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, __file__, str(port), str(int(telemetry))])
    try:
        yield port
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    serve(int(sys.argv[1]), sys.argv[2] == "1")
