"""Motion-capture poses to PX4 as MAVLink ODOMETRY (external vision for EKF2).

Pose sources are pluggable, opened from one spec string:

- ``udp://127.0.0.1:PORT``: the project's UDP pose stream (``docs/formats/mocap.md``), what
  ``sitl bridge --mocap-port`` sends from the simulated truth;
- ``qualisys://HOST[:PORT]?body=NAME``: Qualisys Track Manager through its Python SDK
  ``qtm-rt`` (6D rigid bodies, lab frame z up);
- ``optitrack://HOST?body=NAME``, ``vicon://HOST?body=NAME``: through ``motioncapture`` (the
  C++ library of the Crazyflie project with its Python binding; lab frame z up).

The SDKs are optional (``pip install 'tiltquad-px4[mocap]'``), imported when a source is
opened. Lab frames with z up are turned into NED as x north, y west, z up (the body's FLU
into FRD): ``(x, y, z) -> (x, -y, -z)``, quaternion ``(w, x, y, z) -> (w, x, -y, -z)``.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol
from urllib.parse import parse_qs, urlsplit

from tiltquad_px4.errors import UserError

__all__ = ["decode_pose", "encode_pose", "ForwarderCounters", "MAV_ESTIMATOR_TYPE_MOCAP",
           "MAV_ESTIMATOR_TYPE_VISION", "MAV_FRAME_BODY_FRD", "MAV_FRAME_LOCAL_NED",
           "global_origin_fields", "MotionCaptureSource", "MocapForwarder", "odometry_fields",
           "open_pose_source", "Pose", "POSE_FORMAT", "PoseSource", "QualisysSource",
           "UdpPoseSource", "zup_to_ned"]

#: the UDP pose datagram (docs/formats/mocap.md): magic, version, flags, time, NED position,
#: quaternion body->NED (w, x, y, z), position and attitude variances; little-endian, 96 bytes
POSE_FORMAT = struct.Struct("<4sHHQ3d4d3f3f")
POSE_MAGIC = b"TQMC"
POSE_VERSION = 1

#: MAVLink enums (common.xml) used in ODOMETRY
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_ESTIMATOR_TYPE_VISION = 2
MAV_ESTIMATOR_TYPE_MOCAP = 6


@dataclass(frozen=True)
class Pose:
    """One motion-capture pose: body -> NED.

    ``time_s`` is the source's clock at the sample; ``position`` NED, m; ``q`` the quaternion
    (w, x, y, z) body (FRD) -> NED; variances in m^2 (N, E, D) and rad^2 (roll, pitch, yaw).
    """

    time_s: float
    position: tuple[float, float, float]
    q: tuple[float, float, float, float]
    position_variance: tuple[float, float, float] = (1e-4, 1e-4, 1e-4)
    attitude_variance: tuple[float, float, float] = (1e-4, 1e-4, 1e-4)


class PoseSource(Protocol):
    """What :func:`open_pose_source` returns."""

    def receive(self, timeout: float) -> Pose | None:
        """The next pose, or None when none came within ``timeout`` s."""

    def close(self) -> None:
        """Release the connection."""


def encode_pose(pose: Pose, time_usec: int) -> bytes:
    """The UDP datagram of ``pose`` (``time_usec``: its sample time on the sender's clock)."""
    return POSE_FORMAT.pack(POSE_MAGIC, POSE_VERSION, 0, int(time_usec), *pose.position,
                            *pose.q, *pose.position_variance, *pose.attitude_variance)


def decode_pose(data: bytes) -> Pose:
    """A datagram back into a :class:`Pose`; ValueError when it is not one."""
    if len(data) != POSE_FORMAT.size:
        raise ValueError(f"{len(data)} bytes, a pose datagram has {POSE_FORMAT.size}")
    v = POSE_FORMAT.unpack(data)
    if v[0] != POSE_MAGIC or v[1] != POSE_VERSION:
        raise ValueError(f"not a version {POSE_VERSION} pose datagram ({v[0]!r}, {v[1]})")
    pos, q, pvar, avar = v[4:7], v[7:11], v[11:14], v[14:17]
    norm = math.sqrt(sum(c * c for c in q))
    if not all(math.isfinite(c) for c in (*pos, *q)) or abs(norm - 1.0) > 1e-3:
        raise ValueError("position not finite or quaternion not of unit norm")
    return Pose(v[3] / 1e6, pos, tuple(c / norm for c in q), pvar, avar)


class UdpPoseSource:
    """Poses from the UDP stream of :func:`encode_pose` datagrams, bound on ``host:port``."""

    def __init__(self, host: str, port: int) -> None:
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise UserError(f"udp://{host}:{port}: cannot listen: {exc.strerror}") from None
        self.address = self.sock.getsockname()
        self.bad_datagrams = 0

    def receive(self, timeout: float) -> Pose | None:
        """The next valid pose within ``timeout`` s (bad datagrams are counted, skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(512)
            except TimeoutError:
                return None
            try:
                return decode_pose(data)
            except ValueError:
                self.bad_datagrams += 1

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


def zup_to_ned(position, q_wxyz) -> tuple[tuple[float, float, float],
                                          tuple[float, float, float, float]]:
    """A lab pose with z up (body FLU) into NED (body FRD): x kept, y and z negated."""
    x, y, z = (float(c) for c in position)
    w, qx, qy, qz = (float(c) for c in q_wxyz)
    return (x, -y, -z), (w, qx, -qy, -qz)


class _ThreadedSource:
    """A source whose SDK delivers frames in its own loop: the newest pose, handed over."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._pose: Pose | None = None
        self._stop = threading.Event()
        self.error: str | None = None

    def _put(self, pose: Pose) -> None:
        with self._cond:
            self._pose = pose
            self._cond.notify_all()

    def receive(self, timeout: float) -> Pose | None:
        """The newest pose not yet taken, waiting up to ``timeout`` s."""
        with self._cond:
            if self._pose is None:
                self._cond.wait(timeout)
            pose, self._pose = self._pose, None
        if pose is None and self.error:
            raise UserError(self.error)
        return pose

    def close(self) -> None:
        """Stop the SDK's loop."""
        self._stop.set()


class MotionCaptureSource(_ThreadedSource):
    """OptiTrack, Vicon (or Qualisys) through the ``motioncapture`` package."""

    def __init__(self, kind: str, host: str, body: str) -> None:
        super().__init__()
        mc = _import_sdk("motioncapture", "motioncapture", kind)
        try:
            self._mc = mc.connect(kind, {"hostname": host})
        except RuntimeError as exc:
            raise UserError(f"{kind}://{host}: cannot connect: {exc}") from None
        self.body = body
        threading.Thread(target=self._loop, daemon=True).start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._mc.waitForNextFrame()
            rb = self._mc.rigidBodies.get(self.body)
            if rb is None:
                continue
            r = rb.rotation
            pos, q = zup_to_ned(rb.position, (r.w, r.x, r.y, r.z))
            self._put(Pose(time.monotonic(), pos, q))


class QualisysSource(_ThreadedSource):
    """Qualisys Track Manager's real-time 6D stream through ``qtm-rt`` (positions in mm)."""

    def __init__(self, host: str, port: int, body: str) -> None:
        super().__init__()
        self._qtm = _import_sdk("qtm_rt", "qtm-rt", "qualisys")
        self.host, self.port, self.body = host, port, body
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        import asyncio

        try:
            asyncio.run(self._stream())
        except Exception as exc:  # noqa: BLE001 - the SDK's errors, reported to receive()
            self.error = f"qualisys://{self.host}:{self.port}: {exc}"

    async def _stream(self) -> None:
        import asyncio
        import xml.etree.ElementTree as ET

        conn = await self._qtm.connect(self.host, port=self.port)
        if conn is None:
            raise ConnectionError("QTM did not answer")
        xml = await conn.get_parameters(parameters=["6d"])
        names = [e.text for e in ET.fromstring(xml).iter("Name")]
        if self.body not in names:
            raise LookupError(f"no rigid body {self.body!r} (QTM has {', '.join(names)})")
        index = names.index(self.body)

        def on_packet(packet) -> None:
            _, bodies = packet.get_6d()
            position, rotation = bodies[index]
            if math.isnan(position.x):
                return                                     # body not seen in this frame
            self._put(Pose(time.monotonic(), *_qtm_pose(position, rotation.matrix)))

        await conn.stream_frames(components=["6d"], on_packet=on_packet)
        while not self._stop.is_set():
            await asyncio.sleep(0.05)
        await conn.stream_frames_stop()
        conn.disconnect()


def _qtm_pose(position, matrix) -> tuple[tuple[float, float, float],
                                         tuple[float, float, float, float]]:
    """QTM's 6D body (mm; rotation matrix column by column, body -> lab z up) into NED."""
    m = [[matrix[3 * c + r] for c in range(3)] for r in range(3)]
    w = math.sqrt(max(0.0, 1.0 + m[0][0] + m[1][1] + m[2][2])) / 2.0
    if w > 1e-6:
        q = (w, (m[2][1] - m[1][2]) / (4 * w), (m[0][2] - m[2][0]) / (4 * w),
             (m[1][0] - m[0][1]) / (4 * w))
    else:                                                  # 180 deg: the largest axis
        x = math.sqrt(max(0.0, 1.0 + m[0][0] - m[1][1] - m[2][2])) / 2.0
        y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0][0] + m[1][1] - m[2][2])) / 2.0,
                          m[0][1])
        z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0][0] - m[1][1] + m[2][2])) / 2.0,
                          m[0][2])
        q = (0.0, x, y, z)
    return zup_to_ned((position.x / 1e3, position.y / 1e3, position.z / 1e3), q)


def _import_sdk(module: str, package: str, kind: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise UserError(f"{kind}:// needs the Python package {package}: pip install "
                        f"'tiltquad-px4[mocap]' (or pip install {package})") from None


def open_pose_source(spec: str) -> PoseSource:
    """Open the pose source of ``spec`` (see the module's docstring for the forms).

    Raises
    ------
    UserError
        On a malformed spec, an unknown scheme, a missing SDK or a failed connection.
    """
    parts = urlsplit(spec)
    query = parse_qs(parts.query)
    body = query.get("body", [None])[0]
    try:
        port = parts.port
    except ValueError:
        raise UserError(f"--mocap {spec}: the port must be a number 0..65535") from None
    host = parts.hostname
    if parts.scheme == "udp":
        if not host or port is None:
            raise UserError(f"--mocap {spec}: give udp://HOST:PORT, e.g. udp://127.0.0.1:5005")
        return UdpPoseSource(host, port)
    if parts.scheme in ("qualisys", "optitrack", "vicon"):
        if not host or not body:
            raise UserError(f"--mocap {spec}: give {parts.scheme}://HOST?body=NAME (the "
                            "rigid body's name in the motion-capture software)")
        if parts.scheme == "qualisys":
            return QualisysSource(host, port or 22223, body)
        return MotionCaptureSource(parts.scheme, host, body)
    raise UserError(f"--mocap {spec}: unknown source; use udp://HOST:PORT, qualisys://HOST, "
                    "optitrack://HOST or vicon://HOST")


def odometry_fields(pose: Pose, time_usec: int, reset_counter: int = 0) -> dict:
    """Keyword arguments of pymavlink's ``mav.odometry_send`` for ``pose``, as PX4 reads them.

    PX4's ``MavlinkReceiver::handle_message_odometry`` (mavlink_receiver.cpp) takes the
    position in ``frame_id`` MAV_FRAME_LOCAL_NED, ``q`` body -> that frame, the position
    variances from ``pose_covariance`` entries 0, 6, 11 and the attitude's from 15, 18, 20
    (a 6x6 upper triangle, row by row). It publishes MAV_ESTIMATOR_TYPE_VISION (2) as
    vehicle_visual_odometry, the topic EKF2 fuses as external vision (EKF2.hpp
    ``_ev_odom_sub``); MOCAP (6) goes to vehicle_mocap_odometry, which EKF2 does not read, so
    the type sent is VISION. No velocity (NaN, ``child_frame_id`` MAV_FRAME_BODY_FRD).
    """
    nan = float("nan")
    cov = [nan] * 21
    cov[0], cov[6], cov[11] = pose.position_variance
    cov[15], cov[18], cov[20] = pose.attitude_variance
    for i in (1, 2, 3, 4, 5, 7, 8, 9, 10, 12, 13, 14, 16, 17, 19):
        cov[i] = 0.0
    vel_cov = [nan] * 21
    return dict(time_usec=int(time_usec), frame_id=MAV_FRAME_LOCAL_NED,
                child_frame_id=MAV_FRAME_BODY_FRD,
                x=pose.position[0], y=pose.position[1], z=pose.position[2], q=list(pose.q),
                vx=nan, vy=nan, vz=nan, rollspeed=nan, pitchspeed=nan, yawspeed=nan,
                pose_covariance=cov, velocity_covariance=vel_cov, reset_counter=reset_counter,
                estimator_type=MAV_ESTIMATOR_TYPE_VISION, quality=100)


def global_origin_fields(latitude_deg: float, longitude_deg: float, altitude_m: float,
                         target_system: int) -> dict:
    """Keyword arguments of pymavlink's ``mav.set_gps_global_origin_send``: the geodetic
    origin of the motion-capture frame, which EKF2 takes without GPS (EKF2.cpp,
    VEHICLE_CMD_SET_GPS_GLOBAL_ORIGIN) so that PX4 has a global position, a home and its
    auto modes (take-off, land) indoors."""
    return dict(target_system=int(target_system), latitude=int(round(latitude_deg * 1e7)),
                longitude=int(round(longitude_deg * 1e7)), altitude=int(round(altitude_m * 1e3)))


@dataclass
class ForwarderCounters:
    """What a :class:`MocapForwarder` did."""

    received: int = 0
    sent: int = 0
    skipped_rate: int = 0       #: poses dropped by the rate limit
    send_errors: int = 0
    last_error: str | None = None
    last_pose: Pose | None = field(default=None, repr=False)


class MocapForwarder:
    """Poses from ``source`` to ``send_fields(odometry_fields(...))`` in a thread.

    Parameters
    ----------
    source : PoseSource
        Where poses come from.
    send_fields : callable
        Receives each ODOMETRY's keyword arguments (e.g. ``lambda f: mav.odometry_send(**f)``).
    rate_limit_hz : float
        At most this many ODOMETRY messages per second (PX4's EKF2 fuses external vision at
        up to its filter rate; 0: no limit).
    clock_usec : callable
        The ``time_usec`` stamped on each message (default: monotonic time in us).
    """

    def __init__(self, source: PoseSource, send_fields: Callable[[dict], None], *,
                 rate_limit_hz: float = 50.0, clock_usec: Callable[[], int] | None = None):
        if rate_limit_hz < 0:
            raise UserError(f"mocap rate limit must be >= 0 Hz, got {rate_limit_hz:g}")
        self.source = source
        self.send_fields = send_fields
        self.min_interval_s = 1.0 / rate_limit_hz if rate_limit_hz > 0 else 0.0
        self.clock_usec = clock_usec or (lambda: time.monotonic_ns() // 1000)
        self.counters = ForwarderCounters()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start forwarding in a daemon thread."""
        self._thread = threading.Thread(target=self._run, name="mocap-forwarder", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (the source stays open: its owner closes it)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _run(self) -> None:
        c = self.counters
        last_sent = -math.inf
        while not self._stop.is_set():
            pose = self.source.receive(0.1)
            if pose is None:
                continue
            c.received += 1
            c.last_pose = pose
            now = time.monotonic()
            if now - last_sent < self.min_interval_s:
                c.skipped_rate += 1
                continue
            try:
                self.send_fields(odometry_fields(pose, self.clock_usec()))
            except (OSError, ValueError) as exc:
                c.send_errors += 1
                c.last_error = str(exc)
                continue
            last_sent = now
            c.sent += 1
