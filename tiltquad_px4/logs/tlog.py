"""MAVLink telemetry log (``.tlog``) reader via pymavlink.

A tlog is a sequence of ``[uint64 big-endian UNIX time us][one MAVLink frame]``. Messages used:
ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, SERVO_OUTPUT_RAW (each port),
ACTUATOR_OUTPUT_STATUS, HEARTBEAT (armed flag, mode), SCALED_IMU (gyro/accel), PARAM_VALUE,
STATUSTEXT, AUTOPILOT_VERSION.
"""

from __future__ import annotations

import contextlib
import io
import math
import struct
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import (
    TILTQUAD_OUTPUT_NAMES,
    FlightLog,
    OutputChannel,
    TopicInfo,
    euler_from_quaternion,
)
from tiltquad_px4.logs.outputs import MAV_TYPES, is_tiltquad_airframe, on_time_base, used_channels

__all__ = ["BACKWARDS_TOLERANCE_S", "looks_like_tlog", "read_tlog", "scan_tlog"]

_AUTOPILOTS = {3: "ArduPilot", 12: "PX4"}
#: record times come from the ground station's clock; smaller steps back are clock noise
BACKWARDS_TOLERANCE_S = 0.5
_SEVERITY = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")


def looks_like_tlog(head: bytes) -> bool:
    """The first record is a plausible UNIX time (years 2000-2100) and a MAVLink frame start."""
    if len(head) < 9:
        return False
    (t_us,) = struct.unpack(">Q", head[:8])
    return 946684800e6 <= t_us <= 4102444800e6 and head[8] in (0xFE, 0xFD)


def scan_tlog(buf: bytes) -> tuple[int, str, np.ndarray]:
    """Walk the tlog records; returns (end offset of the last complete record, why the walk
    stopped or "", record times in us)."""
    n = len(buf)
    pos = 0
    times: list[int] = []
    reason = ""
    while pos < n:
        if pos + 10 > n:
            reason = f"file ends inside a record at byte {pos}"
            break
        magic = buf[pos + 8]
        length = buf[pos + 9]
        if magic == 0xFE:
            size = 8 + length
        elif magic == 0xFD:
            if pos + 11 > n:
                reason = f"file ends inside a record at byte {pos}"
                break
            size = 12 + length + (13 if buf[pos + 10] & 1 else 0)
        else:
            reason = f"no MAVLink frame start at byte {pos + 8} (0x{magic:02x})"
            break
        if pos + 8 + size > n:
            reason = f"file ends inside a MAVLink frame at byte {pos} ({pos + 8 + size - n} " \
                     "bytes missing)"
            break
        times.append(struct.unpack_from(">Q", buf, pos)[0])
        pos += 8 + size
    return pos, reason, np.asarray(times, dtype=np.int64)



@dataclass
class _Messages:
    """What the walk over a tlog's MAVLink messages keeps, per message type."""

    mode_string: Callable[[Any], str]
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    first: dict[str, float] = field(default_factory=dict)
    last: dict[str, float] = field(default_factory=dict)
    att: list[tuple] = field(default_factory=list)
    attq: list[tuple] = field(default_factory=list)
    tgt: list[tuple] = field(default_factory=list)
    imu: list[tuple] = field(default_factory=list)
    hb: list[tuple] = field(default_factory=list)
    status_msgs: list[tuple[float, str, str]] = field(default_factory=list)
    servo: dict[int, list[tuple]] = field(default_factory=lambda: defaultdict(list))
    aos: list[tuple] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    sw: str = ""
    bad: int = 0
    vehicle_sys: int | None = None
    backwards: list[float] = field(default_factory=list)


def _heartbeat(ms: _Messages, m: Any, t: float) -> None:
    if m.type == 6 or m.autopilot == 8:     # GCS or no autopilot
        return
    if ms.vehicle_sys is None:
        ms.vehicle_sys = m.get_srcSystem()
    if m.get_srcSystem() == ms.vehicle_sys:
        ms.hb.append((t, m.type, m.autopilot, m.base_mode, m.custom_mode, ms.mode_string(m)))


def _attitude_msg(ms: _Messages, m: Any, t: float) -> None:
    ms.att.append((t, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))


def _attitude_quaternion(ms: _Messages, m: Any, t: float) -> None:
    ms.attq.append((t, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed))


def _attitude_target(ms: _Messages, m: Any, t: float) -> None:
    ms.tgt.append((t, m.type_mask, *list(m.q), m.body_roll_rate, m.body_pitch_rate,
                   m.body_yaw_rate, m.thrust))


def _servo_output_raw(ms: _Messages, m: Any, t: float) -> None:
    vals = [getattr(m, f"servo{i}_raw", 0) or 0 for i in range(1, 17)]
    ms.servo[int(getattr(m, "port", 0))].append((t, *vals))


def _actuator_output_status(ms: _Messages, m: Any, t: float) -> None:
    ms.aos.append((t, *list(m.actuator)[:32]))


def _scaled_imu(ms: _Messages, m: Any, t: float) -> None:
    typ = m.get_type()
    if not ms.imu or ms.imu[0][0] == typ:     # the first IMU message type seen only
        ms.imu.append((typ, t, m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc))


def _param_value(ms: _Messages, m: Any, t: float) -> None:
    pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
    ms.params[pid.rstrip("\x00")] = float(m.param_value)


def _statustext(ms: _Messages, m: Any, t: float) -> None:
    sev = _SEVERITY[m.severity] if 0 <= m.severity < 8 else str(m.severity)
    ms.status_msgs.append((t, sev, str(m.text).rstrip("\x00")))


def _autopilot_version(ms: _Messages, m: Any, t: float) -> None:
    v = m.flight_sw_version
    ms.sw = f"v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


#: MAVLink message type -> what is kept of it
_HANDLERS: dict[str, Callable[[_Messages, Any, float], None]] = {
    "HEARTBEAT": _heartbeat, "ATTITUDE": _attitude_msg,
    "ATTITUDE_QUATERNION": _attitude_quaternion, "ATTITUDE_TARGET": _attitude_target,
    "SERVO_OUTPUT_RAW": _servo_output_raw, "ACTUATOR_OUTPUT_STATUS": _actuator_output_status,
    "SCALED_IMU": _scaled_imu, "SCALED_IMU2": _scaled_imu, "PARAM_VALUE": _param_value,
    "STATUSTEXT": _statustext, "AUTOPILOT_VERSION": _autopilot_version,
}


def _collect(path: Path, size: int,
             progress: Callable[[float], None] | None) -> _Messages:
    """Decode every MAVLink message with pymavlink (stops at a damaged tail)."""
    from pymavlink import mavutil

    sink = io.StringIO()
    with contextlib.redirect_stdout(sink):
        mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    ms = _Messages(mode_string=mavutil.mode_string_v10)
    prev_t = -math.inf
    n_read = 0
    size = max(size, 1)
    while True:
        n_read += 1
        if progress is not None and n_read % 2000 == 0:
            fh = getattr(mlog, "f", None)
            if fh is not None:
                progress(min(1.0, fh.tell() / size))
        try:
            with contextlib.redirect_stdout(sink):
                m = mlog.recv_msg()
        except Exception:  # pymavlink raises on some damaged tails
            break
        if m is None:
            break
        typ = m.get_type()
        t = float(getattr(m, "_timestamp", 0.0) or 0.0)
        if typ == "BAD_DATA":
            ms.bad += 1
            continue
        if t < prev_t - BACKWARDS_TOLERANCE_S:
            ms.backwards.append(prev_t)
        prev_t = max(prev_t, t)
        ms.counts[typ] += 1
        ms.first.setdefault(typ, t)
        ms.last[typ] = t
        handler = _HANDLERS.get(typ)
        if handler is not None:
            handler(ms, m, t)
    return ms


def _header(path: Path, ms: _Messages) -> FlightLog:
    """The log with its times, parameters, messages, software, vehicle and topics."""
    t0 = min(ms.first.values())
    log = FlightLog(path=path, format="tlog")
    log.start_time_us = int(round(t0 * 1e6))
    log.duration_s = max(ms.last.values()) - t0
    log.parameters = dict(ms.params)
    log.messages = [(t - t0, sev, txt) for t, sev, txt in ms.status_msgs]
    hb = ms.hb
    autopilot = hb[0][2] if hb else None
    ap_name = _AUTOPILOTS.get(autopilot, f"autopilot {autopilot}" if hb else "unknown autopilot")
    sw = next((txt for _, _, txt in ms.status_msgs
               if any(k in txt for k in ("ArduPlane", "ArduCopter", "ArduSub", "ArduRover",
                                         "PX4"))), ms.sw)
    log.software = sw if sw.startswith(("Ardu", "PX4")) else f"{ap_name} {sw}".strip()
    mav_type = hb[0][1] if hb else None
    log.tiltquad = autopilot == 12 and is_tiltquad_airframe(ms.params)
    log.vehicle_type = "tilt-quad" if log.tiltquad else MAV_TYPES.get(mav_type,
                                                                      f"MAV_TYPE {mav_type}")
    log.airframe = (f"HEARTBEAT type {mav_type}, autopilot {autopilot}" if hb else "")
    if "SYS_AUTOSTART" in ms.params:
        log.airframe += f", SYS_AUTOSTART {int(ms.params['SYS_AUTOSTART'])}"
    first, last = ms.first, ms.last
    log.topics = [TopicInfo(k, c, (c - 1) / (last[k] - first[k]) if c > 1 and last[k] > first[k]
                            else math.nan, first[k] - t0, last[k] - t0)
                  for k, c in sorted(ms.counts.items())]
    return log


def _arr(rows: list) -> np.ndarray:
    return np.asarray(rows, dtype=float)


# -- signals, one builder per message family ---------------------------------------------------
def _attitude(log: FlightLog, ms: _Messages, t0: float) -> None:
    """ATTITUDE, else ATTITUDE_QUATERNION: attitude and body rates."""
    if ms.att:
        a = _arr(ms.att)
        log.add("attitude", a[:, 0] - t0, a[:, 1:4], ("roll", "pitch", "yaw"), "rad", "ATTITUDE")
        log.add("rates", a[:, 0] - t0, a[:, 4:7], ("p", "q", "r"), "rad/s", "ATTITUDE")
    elif ms.attq:
        a = _arr(ms.attq)
        log.add("attitude", a[:, 0] - t0, euler_from_quaternion(a[:, 1:5]),
                ("roll", "pitch", "yaw"), "rad", "ATTITUDE_QUATERNION")
        log.add("rates", a[:, 0] - t0, a[:, 5:8], ("p", "q", "r"), "rad/s",
                "ATTITUDE_QUATERNION")


def _target(log: FlightLog, ms: _Messages, t0: float) -> None:
    """ATTITUDE_TARGET: attitude, rate and thrust setpoints (type_mask bits 1, 2, 4 ignore a
    body rate, 128 the attitude)."""
    if not ms.tgt:
        return
    a = _arr(ms.tgt)
    mask = a[:, 1].astype(int)
    e = euler_from_quaternion(a[:, 2:6])
    e[(mask & 128) != 0] = np.nan
    log.add("attitude_setpoint", a[:, 0] - t0, e, ("roll", "pitch", "yaw"), "rad",
            "ATTITUDE_TARGET.q")
    r = a[:, 6:9].copy()
    for bit, k in ((1, 0), (2, 1), (4, 2)):
        r[(mask & bit) != 0, k] = np.nan
    log.add("rates_setpoint", a[:, 0] - t0, r, ("p", "q", "r"), "rad/s",
            "ATTITUDE_TARGET.body_*_rate")
    log.add("thrust_setpoint", a[:, 0] - t0, a[:, 9], ("thrust",), "normalised",
            "ATTITUDE_TARGET.thrust")


def _servo_columns(ms: _Messages, t0: float) -> tuple[np.ndarray | None,
                                                      list[tuple[int, int]], list[np.ndarray]]:
    """The used SERVO_OUTPUT_RAW channels of every port on the first port's time base."""
    chans: list[tuple[int, int]] = []
    cols: list[np.ndarray] = []
    t_ref = None
    for port in sorted(ms.servo):
        a = _arr(ms.servo[port])
        tt = a[:, 0] - t0
        if t_ref is None:
            t_ref = tt
        for k in used_channels(a[:, 1:]):
            cols.append(on_time_base(t_ref, tt, a[:, 1 + k]))
            chans.append((port, k))
    return t_ref, chans, cols


def _outputs(log: FlightLog, ms: _Messages, t0: float) -> None:
    """Output PWM from SERVO_OUTPUT_RAW (else ACTUATOR_OUTPUT_STATUS); the raw
    ACTUATOR_OUTPUT_STATUS values as ``output_status``."""
    t_ref, chans, cols = _servo_columns(ms, t0)
    source = "SERVO_OUTPUT_RAW"
    if ms.aos:
        a = _arr(ms.aos)
        if not chans:
            t_ref = a[:, 0] - t0
            for k in used_channels(a[:, 1:]):
                cols.append(a[:, 1 + k])
                chans.append((0, k))
            source = "ACTUATOR_OUTPUT_STATUS"
        log.add("output_status", a[:, 0] - t0, a[:, 1:], tuple(f"actuator[{i}]" for i in
                                                              range(a.shape[1] - 1)),
                "", "ACTUATOR_OUTPUT_STATUS")
    if not chans:
        return
    multi = len({p for p, _ in chans}) > 1
    names = [f"out{p}.{k + 1}" if multi else f"out{k + 1}" for p, k in chans]
    if log.tiltquad and len(chans) >= 8:
        names[:8] = TILTQUAD_OUTPUT_NAMES
    log.outputs = [OutputChannel(i, names[i], p, k + 1) for i, (p, k) in enumerate(chans)]
    ports = sorted({p for p, _ in chans})
    log.add("outputs", t_ref, np.column_stack(cols), tuple(names), "us",
            f"{source} port{'s' if multi else ''} {', '.join(map(str, ports))}")


def _heartbeats(log: FlightLog, ms: _Messages, t0: float) -> None:
    """HEARTBEAT: armed flag (base_mode bit 128) and flight mode (custom_mode, named)."""
    if not ms.hb:
        return
    hb = ms.hb
    th = np.array([h[0] for h in hb]) - t0
    log.add("armed", th, np.array([float(h[3] & 128 != 0) for h in hb]), ("armed",), "0/1",
            "HEARTBEAT.base_mode & 128")
    log.add("nav_state", th, np.array([float(h[4]) for h in hb]), ("nav_state",), "",
            "HEARTBEAT.custom_mode")
    log.mode_names = {float(h[4]): h[5] for h in hb}


def _imu(log: FlightLog, ms: _Messages, t0: float) -> None:
    """SCALED_IMU (or SCALED_IMU2): gyro mrad/s and accel mG to SI units."""
    if not ms.imu:
        return
    a = np.asarray([r[1:] for r in ms.imu], dtype=float)
    log.add("gyro", a[:, 0] - t0, a[:, 1:4] / 1000.0, ("x", "y", "z"), "rad/s",
            f"{ms.imu[0][0]}.x/y/zgyro")
    log.add("accel", a[:, 0] - t0, a[:, 4:7] * 9.80665e-3, ("x", "y", "z"), "m/s^2",
            f"{ms.imu[0][0]}.x/y/zacc")


_SIGNAL_BUILDERS: tuple[Callable[[FlightLog, _Messages, float], None], ...] = (
    _attitude, _target, _outputs, _heartbeats, _imu)


def _check_integrity(log: FlightLog, ms: _Messages, t0: float, file_size: int,
                     end: int, reason: str, rec_times: np.ndarray) -> None:
    """Framing problems, pymavlink's bad data and record times going backwards."""
    integ = log.integrity
    if reason:
        t_good = (rec_times.max() / 1e6 - t0) if rec_times.size else 0.0
        integ.flag(f"{reason}: the last {file_size - end} of {file_size} bytes are not "
                   f"readable records; good data ends at {t_good:.3f} s", t_s=t_good,
                   truncated="ends inside" in reason, corrupt="ends inside" not in reason)
    if ms.bad:
        integ.flag(f"{ms.bad} chunk(s) of bad data (not MAVLink) skipped by pymavlink",
                   corrupt=True)
    if ms.backwards:
        tb = ms.backwards[0] - t0
        integ.flag(f"record timestamps go backwards at {tb:.3f} s ({len(ms.backwards)} "
                   "time(s))", t_s=tb, corrupt=True)


def read_tlog(path: Path, progress: Callable[[float], None] | None = None) -> FlightLog:
    """Read a MAVLink tlog; ``progress(fraction)`` is called now and then while reading.

    Raises
    ------
    UserError
        Empty, not a tlog, or no MAVLink message in it.
    """
    buf = path.read_bytes()
    if not buf:
        raise UserError(f"{path}: empty file, not a flight log")
    if not looks_like_tlog(buf[:16]):
        raise UserError(f"{path}: not a MAVLink tlog (no timestamped MAVLink frame at the start)")
    end, reason, rec_times = scan_tlog(buf)
    ms = _collect(path, len(buf), progress)
    if not ms.counts:
        raise UserError(f"{path}: no MAVLink message could be decoded; not a tlog")
    log = _header(path, ms)
    t0 = min(ms.first.values())
    for build in _SIGNAL_BUILDERS:
        build(log, ms, t0)
    _check_integrity(log, ms, t0, len(buf), end, reason, rec_times)
    return log
