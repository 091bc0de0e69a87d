"""PX4's side of the simulator link (PX4's SimulatorMavlink.cpp) -- TEST STAND-IN."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

#: PX4 answers at most at IMU_INTEG_RATE = 250 Hz
REPLY_PERIOD_US = 4000
#: PX4's first actuator message comes about 1 s of simulated time after the first sensor message
FIRST_REPLY_AFTER_US = 1_000_000
#: simulated time of identical consecutive samples after which a sensor counts as stale
STALE_AFTER_S = 0.5


def connect(host: str, port: int, timeout_s: float = 30.0) -> socket.socket:
    """Connect as PX4 does: the simulator is the server; retry until it listens."""
    deadline = time.monotonic() + timeout_s
    while True:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.connect((host, port))
        except (ConnectionRefusedError, OSError):
            s.close()
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)
            continue
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return s


class ReplyGate:
    """When PX4 answers a HIL_SENSOR: not before ~1 s simulated, then at most every 4000 us."""

    def __init__(self, first_reply_after_us: int = FIRST_REPLY_AFTER_US,
                 period_us: int = REPLY_PERIOD_US) -> None:
        self.first_after = first_reply_after_us
        self.period = period_us
        self.t0: int | None = None
        self.last: int | None = None

    def should_reply(self, t_us: int) -> bool:
        if self.t0 is None:
            self.t0 = t_us
        if t_us - self.t0 < self.first_after:
            return False
        if self.last is not None and t_us - self.last < self.period:
            return False
        self.last = t_us
        return True


class StaleDetector:
    """Flags a sensor whose value repeats exactly (PX4 rejects noise-free sensors as stale)."""

    def __init__(self, after_s: float = STALE_AFTER_S) -> None:
        self.after_s = after_s
        self.last: tuple | None = None
        self.since: float | None = None
        self.stale = False

    def update(self, t: float, value: tuple) -> bool:
        """One sample at simulated time ``t``; True while the value has not changed."""
        if value == self.last:
            if self.since is not None and t - self.since >= self.after_s:
                self.stale = True
        else:
            self.since = t
            self.stale = False
        self.last = value
        return self.stale


class SimulatorLink:
    """The TCP link to the simulator, PX4 side."""

    def __init__(self, sock: socket.socket, system_id: int) -> None:
        self.sock = sock
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.system_id = system_id

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def handshake(self) -> None:
        """One HEARTBEAT, then SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us)."""
        self.send(self.mav.heartbeat_encode(0, 12, 0, 0, 0).pack(self.mav))
        self.send(self.mav.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0)
                  .pack(self.mav))

    def heartbeat(self, armed: bool) -> bytes:
        return self.mav.heartbeat_encode(0, 12, 128 if armed else 0, 0, 0).pack(self.mav)

    def actuator_controls(self, time_usec: int, controls, armed: bool) -> bytes:
        return self.mav.hil_actuator_controls_encode(
            int(time_usec), [float(c) for c in controls], 0x81 if armed else 0x01, 1
        ).pack(self.mav)

    def receive(self, timeout_s: float | None):
        """Messages available (blocking up to ``timeout_s``); [] on timeout; None on EOF."""
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return []
        except (ConnectionResetError, OSError):
            return None
        if not data:
            return None
        return [m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0]
