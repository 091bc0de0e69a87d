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
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import (
    TILTQUAD_OUTPUT_NAMES,
    FlightLog,
    OutputChannel,
    TopicInfo,
    euler_from_quaternion,
)
from tiltquad_px4.logs.ulog import MAV_TYPES, _mask_nonzero_channels, is_tiltquad_airframe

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
    from pymavlink import mavutil

    sink = io.StringIO()
    with contextlib.redirect_stdout(sink):
        mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    counts: dict[str, int] = defaultdict(int)
    first: dict[str, float] = {}
    last: dict[str, float] = {}
    att, attq, tgt, imu, hb, status_msgs = [], [], [], [], [], []
    servo: dict[int, list] = defaultdict(list)
    aos: list = []
    params: dict[str, float] = {}
    sw = ""
    bad = 0
    vehicle_sys = None
    prev_t = -math.inf
    backwards: list[float] = []
    n_read = 0
    size = max(len(buf), 1)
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
            bad += 1
            continue
        if t < prev_t - BACKWARDS_TOLERANCE_S:
            backwards.append(prev_t)
        prev_t = max(prev_t, t)
        counts[typ] += 1
        first.setdefault(typ, t)
        last[typ] = t
        if typ == "HEARTBEAT":
            if m.type == 6 or m.autopilot == 8:     # GCS or no autopilot
                continue
            if vehicle_sys is None:
                vehicle_sys = m.get_srcSystem()
            if m.get_srcSystem() == vehicle_sys:
                hb.append((t, m.type, m.autopilot, m.base_mode, m.custom_mode,
                           mavutil.mode_string_v10(m)))
        elif typ == "ATTITUDE":
            att.append((t, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif typ == "ATTITUDE_QUATERNION":
            attq.append((t, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif typ == "ATTITUDE_TARGET":
            q = list(m.q)
            tgt.append((t, m.type_mask, *q, m.body_roll_rate, m.body_pitch_rate,
                        m.body_yaw_rate, m.thrust))
        elif typ == "SERVO_OUTPUT_RAW":
            vals = [getattr(m, f"servo{i}_raw", 0) or 0 for i in range(1, 17)]
            servo[int(getattr(m, "port", 0))].append((t, *vals))
        elif typ == "ACTUATOR_OUTPUT_STATUS":
            aos.append((t, *list(m.actuator)[:32]))
        elif typ in ("SCALED_IMU", "SCALED_IMU2") and (not imu or imu[0][0] == typ):
            imu.append((typ, t, m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc))
        elif typ == "PARAM_VALUE":
            pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            params[pid.rstrip("\x00")] = float(m.param_value)
        elif typ == "STATUSTEXT":
            sev = _SEVERITY[m.severity] if 0 <= m.severity < 8 else str(m.severity)
            status_msgs.append((t, sev, str(m.text).rstrip("\x00")))
        elif typ == "AUTOPILOT_VERSION":
            v = m.flight_sw_version
            sw = f"v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"
    if not counts:
        raise UserError(f"{path}: no MAVLink message could be decoded; not a tlog")
    t0 = min(first.values())
    t_end = max(last.values())
    log = FlightLog(path=path, format="tlog")
    log.start_time_us = int(round(t0 * 1e6))
    log.duration_s = t_end - t0
    log.parameters = dict(params)
    log.messages = [(t - t0, sev, txt) for t, sev, txt in status_msgs]
    autopilot = hb[0][2] if hb else None
    ap_name = _AUTOPILOTS.get(autopilot, f"autopilot {autopilot}" if hb else "unknown autopilot")
    for _, _, txt in status_msgs:
        if ("ArduPlane" in txt or "ArduCopter" in txt or "ArduSub" in txt
                       or "ArduRover" in txt or "PX4" in txt):
            sw = txt
            break
    log.software = sw if sw.startswith(("Ardu", "PX4")) else f"{ap_name} {sw}".strip()
    mav_type = hb[0][1] if hb else None
    log.tiltquad = autopilot == 12 and is_tiltquad_airframe(params)
    log.vehicle_type = "tilt-quad" if log.tiltquad else MAV_TYPES.get(mav_type,
                                                                      f"MAV_TYPE {mav_type}")
    log.airframe = (f"HEARTBEAT type {mav_type}, autopilot {autopilot}" if hb else "")
    if "SYS_AUTOSTART" in params:
        log.airframe += f", SYS_AUTOSTART {int(params['SYS_AUTOSTART'])}"
    log.topics = [TopicInfo(k, c, (c - 1) / (last[k] - first[k]) if c > 1 and last[k] > first[k]
                            else math.nan, first[k] - t0, last[k] - t0)
                  for k, c in sorted(counts.items())]

    def arr(rows: list, start: int = 0) -> np.ndarray:
        return np.asarray([r[start:] for r in rows], dtype=float)

    if att:
        a = arr(att)
        log.add("attitude", a[:, 0] - t0, a[:, 1:4], ("roll", "pitch", "yaw"), "rad", "ATTITUDE")
        log.add("rates", a[:, 0] - t0, a[:, 4:7], ("p", "q", "r"), "rad/s", "ATTITUDE")
    elif attq:
        a = arr(attq)
        log.add("attitude", a[:, 0] - t0, euler_from_quaternion(a[:, 1:5]),
                ("roll", "pitch", "yaw"), "rad", "ATTITUDE_QUATERNION")
        log.add("rates", a[:, 0] - t0, a[:, 5:8], ("p", "q", "r"), "rad/s",
                "ATTITUDE_QUATERNION")
    if tgt:
        a = arr(tgt)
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
    chans: list[tuple[int, int]] = []
    cols: list[np.ndarray] = []
    t_ref = None
    for port in sorted(servo):
        a = arr(servo[port])
        tt = a[:, 0] - t0
        if t_ref is None:
            t_ref = tt
        for k in _mask_nonzero_channels(a[:, 1:]):
            v = a[:, 1 + k]
            cols.append(v if tt.size == t_ref.size and np.array_equal(tt, t_ref)
                        else np.interp(t_ref, tt, v, left=np.nan, right=np.nan))
            chans.append((port, k))
    source = "SERVO_OUTPUT_RAW"
    if not chans and aos:
        a = arr(aos)
        t_ref = a[:, 0] - t0
        for k in _mask_nonzero_channels(a[:, 1:]):
            cols.append(a[:, 1 + k])
            chans.append((0, k))
        source = "ACTUATOR_OUTPUT_STATUS"
    if aos:
        a = arr(aos)
        log.add("output_status", a[:, 0] - t0, a[:, 1:], tuple(f"actuator[{i}]" for i in
                                                              range(a.shape[1] - 1)),
                "", "ACTUATOR_OUTPUT_STATUS")
    if chans:
        multi = len({p for p, _ in chans}) > 1
        names = [f"out{p}.{k + 1}" if multi else f"out{k + 1}" for p, k in chans]
        if log.tiltquad and len(chans) >= 8:
            names[:8] = TILTQUAD_OUTPUT_NAMES
        log.outputs = [OutputChannel(i, names[i], p, k + 1) for i, (p, k) in enumerate(chans)]
        ports = sorted({p for p, _ in chans})
        log.add("outputs", t_ref, np.column_stack(cols), tuple(names), "us",
                f"{source} port{'s' if multi else ''} {', '.join(map(str, ports))}")
    if hb:
        th = np.array([h[0] for h in hb]) - t0
        log.add("armed", th, np.array([float(h[3] & 128 != 0) for h in hb]), ("armed",), "0/1",
                "HEARTBEAT.base_mode & 128")
        log.add("nav_state", th, np.array([float(h[4]) for h in hb]), ("nav_state",), "",
                "HEARTBEAT.custom_mode")
        log.mode_names = {float(h[4]): h[5] for h in hb}
    if imu:
        a = np.asarray([r[1:] for r in imu], dtype=float)
        log.add("gyro", a[:, 0] - t0, a[:, 1:4] / 1000.0, ("x", "y", "z"), "rad/s",
                f"{imu[0][0]}.x/y/zgyro")
        log.add("accel", a[:, 0] - t0, a[:, 4:7] * 9.80665e-3, ("x", "y", "z"), "m/s^2",
                f"{imu[0][0]}.x/y/zacc")
    integ = log.integrity
    if reason:
        t_good = (rec_times.max() / 1e6 - t0) if rec_times.size else 0.0
        integ.flag(f"{reason}: the last {len(buf) - end} of {len(buf)} bytes are not readable "
                   f"records; good data ends at {t_good:.3f} s", t_s=t_good,
                   truncated="ends inside" in reason, corrupt="ends inside" not in reason)
    if bad:
        integ.flag(f"{bad} chunk(s) of bad data (not MAVLink) skipped by pymavlink", corrupt=True)
    if backwards:
        tb = backwards[0] - t0
        integ.flag(f"record timestamps go backwards at {tb:.3f} s ({len(backwards)} time(s))",
                   t_s=tb, corrupt=True)
    return log
