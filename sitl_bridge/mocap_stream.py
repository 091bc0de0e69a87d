"""The simulated motion-capture system: the plant's pose, with noise and latency, as the UDP
pose stream of ``docs/formats/mocap.md`` (what ``--mocap-port`` sends).

Each capture (``rate_hz``, on the simulated clock) takes the truth's position and attitude,
adds white noise (``noise_m`` per position axis, ``noise_m`` / 1 m rad per attitude axis),
and is sent ``latency_s`` of simulated time later, stamped with its capture time.
"""

from __future__ import annotations

import collections
import socket

import numpy as np

from sitl_bridge.feed import Schedule
from tiltquad_px4.companion.mocap import Pose, encode_pose
from tiltquad_px4.model.rotations import quaternion_of

__all__ = ["MocapStream"]


class MocapStream:
    """Sends the plant's pose to ``127.0.0.1:port`` (UDP) as a motion-capture system would.

    Parameters
    ----------
    port : int
        UDP port of the receiver (the companion's ``--mocap udp://127.0.0.1:PORT``).
    rng : numpy.random.Generator
        Noise source.
    noise_m : float
        Position noise, m (1 sigma per axis); the attitude's is noise_m / 1 m, rad.
    latency_s : float
        Capture-to-send delay, s of simulated time.
    rate_hz : float
        Capture rate.
    """

    def __init__(self, port: int, rng: np.random.Generator, *, noise_m: float = 0.002,
                 latency_s: float = 0.01, rate_hz: float = 100.0, host: str = "127.0.0.1"):
        self.address = (host, int(port))
        self.rng = rng
        self.noise_m = float(noise_m)
        self.latency_us = float(latency_s) * 1e6
        self.schedule = Schedule(1e6 / rate_hz)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._queue: collections.deque[tuple[int, bytes]] = collections.deque()
        self.sent = 0
        self.send_errors = 0

    def capture(self, t_us: int, plant) -> Pose:
        """One noisy pose of the plant's truth at ``t_us``."""
        s = self.noise_m
        pos = tuple((plant.position + s * self.rng.standard_normal(3)).tolist())
        roll, pitch, yaw = (plant.euler + s * self.rng.standard_normal(3)).tolist()
        var = max(s * s, 1e-8)
        return Pose(t_us / 1e6, pos, tuple(quaternion_of(roll, pitch, yaw)), (var,) * 3,
                    (var,) * 3)

    def update(self, t_us: int, plant) -> None:
        """Capture when due; send every capture whose latency has passed."""
        if self.schedule.due(t_us):
            self._queue.append((t_us, encode_pose(self.capture(t_us, plant), t_us)))
        while self._queue and self._queue[0][0] + self.latency_us <= t_us:
            _, data = self._queue.popleft()
            try:
                self.sock.sendto(data, self.address)
                self.sent += 1
            except OSError:
                self.send_errors += 1      # nobody listening yet (ECONNREFUSED): dropped

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()
