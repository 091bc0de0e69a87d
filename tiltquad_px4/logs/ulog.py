"""PX4 ULog reader (pyulog) for both PX4 generations.

Up to v1.13 the controller output is ``actuator_controls_0`` (roll, pitch, yaw, thrust
normalised); from v1.14 ``vehicle_torque_setpoint`` / ``vehicle_thrust_setpoint`` and the
allocator's ``actuator_motors`` / ``actuator_servos``. ``actuator_outputs`` (PWM, us) is read
from every instance. Topics and fields: PX4's ``msg/*.msg`` message definitions.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import FlightLog, OutputChannel, euler_from_quaternion
from tiltquad_px4.logs.integrity import (
    ULOG_MAGIC,
    UlogScan,
    check_times,
    scan_ulog,
    topic_inventory,
)
from tiltquad_px4.logs.outputs import (
    MAV_TYPES,
    is_tiltquad_airframe,
    on_time_base,
    output_names,
    used_channels,
)

__all__ = ["REGULAR_TOPICS", "TOPICS", "read_ulog"]

#: topics the analyses use (only these are decoded for a report)
TOPICS = (
    "vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
    "vehicle_angular_velocity", "actuator_controls_0", "vehicle_torque_setpoint",
    "vehicle_thrust_setpoint", "actuator_motors", "actuator_servos", "actuator_outputs",
    "vehicle_status", "vehicle_land_detected", "sensor_combined",
    "vehicle_attitude_groundtruth", "vehicle_local_position",
    "vehicle_local_position_groundtruth",
)
#: topics logged at a steady rate: one that stops early marks a damaged log
REGULAR_TOPICS = frozenset({"vehicle_attitude", "sensor_combined", "vehicle_angular_velocity",
                            "vehicle_rates_setpoint", "actuator_outputs", "actuator_controls_0",
                            "vehicle_local_position", "vehicle_attitude_setpoint"})

RPY = ("roll", "pitch", "yaw")


class _Topics:
    """The decoded topics of one ULog: ``(name, multi_id) -> field -> array``."""

    def __init__(self, ulog: Any, t0_us: int) -> None:
        self.data = {(d.name, d.multi_id): d.data for d in ulog.data_list}
        self.t0 = t0_us

    def get(self, name: str, multi_id: int = 0) -> dict[str, np.ndarray] | None:
        return self.data.get((name, multi_id))

    def instances(self, name: str) -> list[int]:
        return sorted(m for (nm, m) in self.data if nm == name)

    def ts(self, d: dict[str, np.ndarray]) -> np.ndarray:
        """Sample times, s from the log's start."""
        return (d["timestamp"].astype(np.int64) - self.t0) / 1e6

    @staticmethod
    def cols(d: dict[str, np.ndarray], fmt: str, n: int) -> np.ndarray:
        """Fields ``fmt.format(i)`` for i < n as float columns."""
        return np.column_stack([d[fmt.format(i)].astype(float) for i in range(n)])


def _read_buffer(path: Path) -> bytes:
    buf = path.read_bytes()
    if not buf:
        raise UserError(f"{path}: empty file, not a flight log")
    if not buf.startswith(ULOG_MAGIC):
        raise UserError(f"{path}: not a ULog file (bad magic bytes)")
    return buf


def _parse(path: Path, buf: bytes, full: bool) -> Any:
    """pyulog's parse of the file (its chatter on stdout swallowed)."""
    from pyulog import ULog

    try:
        with contextlib.redirect_stdout(io.StringIO()):
            return ULog(io.BytesIO(buf), None if full else list(TOPICS))
    except Exception as exc:  # pyulog raises assorted errors on a damaged header
        raise UserError(f"{path}: cannot read ULog header/definitions "
                        f"({type(exc).__name__}: {exc}); the file is damaged or cut") from exc


def _software(ulog: Any) -> str:
    """``PX4 <version> (<hardware>)`` from the info messages."""
    info = ulog.msg_info_dict
    ver = ulog.get_version_info_str() or ""
    if not ver and "ver_sw_release" in info:
        v = ulog.get_version_info()
        ver = f"v{v[0]}.{v[1]}.{v[2]} dev" if v else ""
    return " ".join(x for x in ("PX4", ver, f"({info['ver_hw']})" if "ver_hw" in info
                                else "") if x)


def _header(path: Path, ulog: Any, scan: UlogScan) -> FlightLog:
    """The log with its times, software, parameters, messages, topics and vehicle."""
    log = FlightLog(path=path, format="ulog")
    t0 = int(ulog.start_timestamp)
    log.start_time_us = t0
    last_us = max(int(scan.data_times.max()), int(ulog.last_timestamp))
    log.duration_s = (last_us - t0) / 1e6
    log.software = _software(ulog)
    log.parameters = dict(ulog.initial_parameters)
    log.messages = [((m.timestamp - t0) / 1e6, m.log_level_str(), m.message)
                    for m in ulog.logged_messages]
    for msgs in ulog.logged_messages_tagged.values():
        log.messages.extend(((m.timestamp - t0) / 1e6, m.log_level_str(), m.message)
                            for m in msgs)
    log.messages.sort(key=lambda m: m[0])
    log.topics = topic_inventory(scan, t0)
    mav_type = int(log.parameters.get("MAV_TYPE", 0) or 0)
    log.tiltquad = is_tiltquad_airframe(log.parameters)
    log.vehicle_type = "tilt-quad" if log.tiltquad else MAV_TYPES.get(mav_type,
                                                                      f"MAV_TYPE {mav_type}")
    autostart = log.parameters.get("SYS_AUTOSTART")
    log.airframe = f"SYS_AUTOSTART {autostart}" if autostart is not None else ""
    return log


# -- signals, one reader per topic family ------------------------------------------------------
def _attitude(log: FlightLog, tp: _Topics) -> None:
    """vehicle_attitude (and its body rates, on PX4 versions that log them) and the
    simulator's vehicle_attitude_groundtruth."""
    att = tp.get("vehicle_attitude")
    if att is not None:
        log.add("attitude", tp.ts(att), euler_from_quaternion(tp.cols(att, "q[{}]", 4)),
                RPY, "rad", "vehicle_attitude.q")
        if "rollspeed" in att:
            log.add("rates", tp.ts(att), np.column_stack([att["rollspeed"], att["pitchspeed"],
                                                          att["yawspeed"]]),
                    ("p", "q", "r"), "rad/s", "vehicle_attitude.rollspeed")
    gt = tp.get("vehicle_attitude_groundtruth")
    if gt is not None:
        log.add("truth_attitude", tp.ts(gt), euler_from_quaternion(tp.cols(gt, "q[{}]", 4)),
                RPY, "rad", "vehicle_attitude_groundtruth.q")


def _position(log: FlightLog, tp: _Topics) -> None:
    """vehicle_local_position and its ground truth, NED x/y/z."""
    for topic, name in (("vehicle_local_position", "position"),
                        ("vehicle_local_position_groundtruth", "truth_position")):
        lp = tp.get(topic)
        if lp is not None and all(k in lp for k in ("x", "y", "z")):
            log.add(name, tp.ts(lp), np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(float),
                    ("x", "y", "z"), "m", f"{topic}.x/y/z")


def _attitude_setpoint(log: FlightLog, tp: _Topics) -> None:
    """vehicle_attitude_setpoint.q_d, or roll_body.. where q_d is unset (older PX4)."""
    sp = tp.get("vehicle_attitude_setpoint")
    if sp is None:
        return
    q = tp.cols(sp, "q_d[{}]", 4) if "q_d[0]" in sp else np.zeros((len(sp["timestamp"]), 4))
    e = euler_from_quaternion(q)
    valid = np.linalg.norm(q, axis=1) > 0.5
    if "roll_body" in sp:
        body = np.column_stack([sp["roll_body"], sp["pitch_body"], sp["yaw_body"]])
        e = np.where(valid[:, None], e, body)
        src = "vehicle_attitude_setpoint.q_d (roll_body.. where q_d is unset)"
    else:
        e[~valid] = np.nan
        src = "vehicle_attitude_setpoint.q_d"
    log.add("attitude_setpoint", tp.ts(sp), e, RPY, "rad", src)


def _rates(log: FlightLog, tp: _Topics) -> None:
    """vehicle_angular_velocity and vehicle_rates_setpoint."""
    av = tp.get("vehicle_angular_velocity")
    if av is not None:
        log.add("rates", tp.ts(av), tp.cols(av, "xyz[{}]", 3), ("p", "q", "r"), "rad/s",
                "vehicle_angular_velocity.xyz")
    rs = tp.get("vehicle_rates_setpoint")
    if rs is not None:
        log.add("rates_setpoint", tp.ts(rs),
                np.column_stack([rs["roll"], rs["pitch"], rs["yaw"]]),
                ("p", "q", "r"), "rad/s", "vehicle_rates_setpoint")


def _torque_thrust(log: FlightLog, tp: _Topics) -> None:
    """Torque and thrust setpoints: v1.14's vehicle_torque/thrust_setpoint, else
    actuator_controls_0 (controls 0-2 torque, 3 thrust)."""
    ac = tp.get("actuator_controls_0")
    tq = tp.get("vehicle_torque_setpoint")
    th = tp.get("vehicle_thrust_setpoint")
    if tq is not None:
        log.add("torque_setpoint", tp.ts(tq), tp.cols(tq, "xyz[{}]", 3), RPY,
                "normalised", "vehicle_torque_setpoint.xyz")
    elif ac is not None:
        log.add("torque_setpoint", tp.ts(ac), tp.cols(ac, "control[{}]", 3), RPY,
                "normalised", "actuator_controls_0.control[0..2]")
    if th is not None:
        log.add("thrust_setpoint", tp.ts(th), -th["xyz[2]"].astype(float), ("thrust",),
                "normalised", "-vehicle_thrust_setpoint.xyz[2]")
    elif ac is not None:
        log.add("thrust_setpoint", tp.ts(ac), ac["control[3]"].astype(float), ("thrust",),
                "normalised", "actuator_controls_0.control[3]")


def _allocator(log: FlightLog, tp: _Topics) -> None:
    """The allocator's actuator_motors / actuator_servos, up to the last used control."""
    for topic, name in (("actuator_motors", "motors"), ("actuator_servos", "servos")):
        d = tp.get(topic)
        if d is not None:
            n = sum(1 for k in d if k.startswith("control["))
            v = tp.cols(d, "control[{}]", n)
            last = max(used_channels(v) or [0]) + 1
            log.add(name, tp.ts(d), v[:, :last],
                    tuple(f"control[{i}]" for i in range(last)), "normalised", topic)


def _outputs(log: FlightLog, tp: _Topics) -> None:
    """actuator_outputs (PWM), the used channels of every instance in instance order, on the
    time base of the first instance that has one."""
    all_insts = tp.instances("actuator_outputs")
    out_t: list[np.ndarray] = []
    out_v: list[np.ndarray] = []
    chans: list[tuple[int, int]] = []
    for inst in all_insts:
        d = tp.get("actuator_outputs", inst)
        nout = int(np.max(d["noutputs"])) if "noutputs" in d and len(d["noutputs"]) else 16
        v = tp.cols(d, "output[{}]", min(max(nout, 1), 16))
        chans.extend((inst, k) for k in used_channels(v))
        out_t.append(tp.ts(d))
        out_v.append(v)
    if not chans:
        return
    insts = sorted({i for i, _ in chans})
    pos = {inst: j for j, inst in enumerate(all_insts)}
    t_ref = out_t[pos[insts[0]]]
    columns = [on_time_base(t_ref, out_t[pos[inst]], out_v[pos[inst]][:, k])
               for inst, k in chans]
    names = output_names(chans, log.tiltquad)
    log.outputs = [OutputChannel(i, names[i], inst, k + 1) for i, (inst, k) in enumerate(chans)]
    log.add("outputs", t_ref, np.column_stack(columns), tuple(names), "us",
            "actuator_outputs" + (f" instances {insts}" if len(insts) > 1 else
                                  f" instance {insts[0]}"))


def _status(log: FlightLog, tp: _Topics) -> None:
    """Armed state and flight mode (vehicle_status), in air (vehicle_land_detected)."""
    st = tp.get("vehicle_status")
    if st is not None:
        log.add("armed", tp.ts(st), (st["arming_state"] == 2).astype(float), ("armed",), "0/1",
                "vehicle_status.arming_state == 2")
        log.add("nav_state", tp.ts(st), st["nav_state"].astype(float), ("nav_state",), "",
                "vehicle_status.nav_state")
    ld = tp.get("vehicle_land_detected")
    if ld is not None:
        log.add("in_air", tp.ts(ld), (ld["landed"] == 0).astype(float), ("in_air",), "0/1",
                "vehicle_land_detected.landed == 0")


def _imu(log: FlightLog, tp: _Topics) -> None:
    """Gyro and accelerometer of sensor_combined."""
    sc = tp.get("sensor_combined")
    if sc is not None:
        log.add("gyro", tp.ts(sc), tp.cols(sc, "gyro_rad[{}]", 3), ("x", "y", "z"), "rad/s",
                "sensor_combined.gyro_rad")
        log.add("accel", tp.ts(sc), tp.cols(sc, "accelerometer_m_s2[{}]", 3), ("x", "y", "z"),
                "m/s^2", "sensor_combined.accelerometer_m_s2")


#: the signal readers, in the order the signals are added (later ones replace earlier ones:
#: vehicle_angular_velocity's rates replace vehicle_attitude's)
_SIGNAL_READERS: tuple[Callable[[FlightLog, _Topics], None], ...] = (
    _attitude, _position, _attitude_setpoint, _rates, _torque_thrust, _allocator, _outputs,
    _status, _imu)


def _check_integrity(log: FlightLog, ulog: Any, scan: UlogScan) -> None:
    """Framing problems, pyulog's corruption flag, timestamps, stopped topics, dropouts."""
    integ = log.integrity
    t0 = log.start_time_us
    if scan.stop_reason:
        t_good = (int(scan.data_times.max()) - t0) / 1e6
        lost = scan.file_size - scan.end_offset
        integ.flag(f"{scan.stop_reason}: the last {lost} of {scan.file_size} bytes are not "
                   f"readable data; good data ends at {t_good:.3f} s", t_s=t_good,
                   truncated="ends inside" in scan.stop_reason,
                   corrupt="invalid" in scan.stop_reason)
    for bad, resume, k, why in scan.damaged:
        t = scan.data_times
        after = int(t[k]) if k < t.size else t0 + int(log.duration_s * 1e6)
        # the last sample before the region whose time is plausible (its neighbours in the
        # region may carry garbage timestamps)
        before = t[:k][(t[:k] >= t0) & (t[:k] <= after)]
        t_before = (int(before.max()) - t0) / 1e6 if before.size else 0.0
        t_after = (after - t0) / 1e6
        integ.flag(f"{why}: bytes {bad}-{resume} are unreadable; good data stops at "
                   f"{t_before:.3f} s and readable data resumes at byte {resume}, "
                   f"{t_after:.3f} s (analysed from there on)", corrupt=True)
        integ.gaps.append((t_before, max(t_after, t_before)))
    if ulog.file_corruption:
        integ.flag("pyulog reports file corruption (invalid or unknown messages skipped)",
                   corrupt=True)
    names = {mid: (nm if multi == 0 else f"{nm}.{multi}") for mid, (nm, multi)
             in scan.topics.items()}
    check_times(integ, scan.data_ids, scan.data_times, names, t0, log.duration_s,
                regular=REGULAR_TOPICS)
    if ulog.dropouts:
        total = sum(d.duration for d in ulog.dropouts)
        integ.notes.append(f"logger dropouts: {len(ulog.dropouts)} ({total} ms in total)")


def read_ulog(path: Path, full: bool = False) -> FlightLog:
    """Read a ULog file.

    Parameters
    ----------
    path : Path
        The ``.ulg`` file.
    full : bool
        Decode every topic (slower; ``log info`` only needs the framing walk).

    Returns
    -------
    FlightLog

    Raises
    ------
    UserError
        Not a ULog, empty, or cut before its data section.
    """
    buf = _read_buffer(path)
    scan = scan_ulog(buf)
    ulog = _parse(path, buf, full)
    if scan.data_times.size == 0:
        where = f" ({scan.stop_reason})" if scan.stop_reason else ""
        raise UserError(f"{path}: ULog holds no logged data: no topic sample after the header "
                        f"and definitions{where}; the file is empty or cut before its data")
    log = _header(path, ulog, scan)
    topics = _Topics(ulog, log.start_time_us)
    for read in _SIGNAL_READERS:
        read(log, topics)
    _check_integrity(log, ulog, scan)
    return log
