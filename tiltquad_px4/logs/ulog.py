"""PX4 ULog reader (pyulog) for both PX4 generations.

Up to v1.13 the controller output is ``actuator_controls_0`` (roll, pitch, yaw, thrust
normalised); from v1.14 ``vehicle_torque_setpoint`` / ``vehicle_thrust_setpoint`` and the
allocator's ``actuator_motors`` / ``actuator_servos``. ``actuator_outputs`` (PWM, us) is read
from every instance. Topics and fields: ``msg/*.msg`` of PX4 (see ../shared/reference
px4-interfaces.md section 6).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import (
    TILTQUAD_OUTPUT_NAMES,
    FlightLog,
    OutputChannel,
    euler_from_quaternion,
)
from tiltquad_px4.logs.integrity import ULOG_MAGIC, check_times, scan_ulog, topic_inventory

#: topics the analyses use (only these are decoded for a report)
TOPICS = (
    "vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
    "vehicle_angular_velocity", "actuator_controls_0", "vehicle_torque_setpoint",
    "vehicle_thrust_setpoint", "actuator_motors", "actuator_servos", "actuator_outputs",
    "vehicle_status", "vehicle_land_detected", "sensor_combined",
    "vehicle_attitude_groundtruth", "vehicle_local_position",
    "vehicle_local_position_groundtruth",
)

#: MAV_TYPE -> vehicle type
MAV_TYPES = {1: "fixed-wing", 2: "quadrotor", 3: "coaxial", 4: "helicopter", 13: "hexarotor",
             14: "octorotor", 15: "tricopter", 19: "vtol (tailsitter duo)",
             20: "vtol (tailsitter quad)", 21: "vtol (tiltrotor)", 22: "vtol (fixed rotor)",
             10: "ground rover", 12: "submarine"}

def tiltquad_autostarts() -> frozenset[int]:
    """SYS_AUTOSTART numbers of our airframes: the public Tilt-Quadrotor (4100, PX4 PR #9496,
    also what the legacy generator writes) and the generator's modern one (14100)."""
    try:
        from tiltquad_px4.px4.generate import LEGACY_AUTOSTART, MODERN_AUTOSTART

        return frozenset({LEGACY_AUTOSTART, MODERN_AUTOSTART})
    except ImportError:  # generator not installed: its documented numbers
        return frozenset({4100, 14100})


def is_tiltquad_airframe(params: dict) -> bool:
    """Our airframe: SYS_AUTOSTART 4100 or 14100, or a Custom control allocation
    (CA_AIRFRAME 9) with 4 rotors and 4 servos as torque control surfaces, which is what the
    project's airframe generator writes."""
    if int(params.get("SYS_AUTOSTART", 0) or 0) in tiltquad_autostarts():
        return True
    return (int(params.get("CA_AIRFRAME", -1)) == 9
            and int(params.get("CA_ROTOR_COUNT", -1)) == 4
            and int(params.get("CA_SV_CS_COUNT", -1)) == 4)


def _mask_nonzero_channels(values: np.ndarray, disarmed: float | None = None) -> list[int]:
    """Channels that carry something: not all zero/NaN, and not parked for the whole log at
    a disarmed-style value (<= 950 us, or the channel's disarmed value if given), which is
    where PX4 keeps outputs that have no function."""
    used = []
    for k in range(values.shape[1]):
        col = values[:, k]
        fin = col[np.isfinite(col)]
        if not fin.size or not np.any(fin != 0):
            continue
        if fin.max() == fin.min() and (fin[0] <= 950 or (disarmed is not None
                                                         and fin[0] == disarmed)):
            continue
        used.append(k)
    return used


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
    from pyulog import ULog

    buf = path.read_bytes()
    if not buf:
        raise UserError(f"{path}: empty file, not a flight log")
    if not buf.startswith(ULOG_MAGIC):
        raise UserError(f"{path}: not a ULog file (bad magic bytes)")
    scan = scan_ulog(buf)
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink):
            ulog = ULog(io.BytesIO(buf), None if full else list(TOPICS))
    except Exception as exc:  # pyulog raises assorted errors on a damaged header
        raise UserError(f"{path}: cannot read ULog header/definitions "
                        f"({type(exc).__name__}: {exc}); the file is damaged or cut") from exc
    if scan.data_times.size == 0:
        where = f" ({scan.stop_reason})" if scan.stop_reason else ""
        raise UserError(f"{path}: ULog holds no logged data: no topic sample after the header "
                        f"and definitions{where}; the file is empty or cut before its data")
    log = FlightLog(path=path, format="ulog")
    t0 = int(ulog.start_timestamp)
    log.start_time_us = t0
    last_us = int(scan.data_times.max()) if scan.data_times.size else int(ulog.last_timestamp)
    last_us = max(last_us, int(ulog.last_timestamp))
    log.duration_s = (last_us - t0) / 1e6
    info = ulog.msg_info_dict
    ver = ulog.get_version_info_str() or ""
    if not ver and "ver_sw_release" in info:
        v = ulog.get_version_info()
        ver = f"v{v[0]}.{v[1]}.{v[2]} dev" if v else ""
    log.software = " ".join(x for x in ("PX4", ver, f"({info['ver_hw']})" if "ver_hw" in info
                                        else "") if x)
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

    data = {(d.name, d.multi_id): d.data for d in ulog.data_list}

    def ts(d: dict) -> np.ndarray:
        return (d["timestamp"].astype(np.int64) - t0) / 1e6

    def cols(d: dict, fmt: str, n: int) -> np.ndarray:
        return np.column_stack([d[fmt.format(i)].astype(float) for i in range(n)])

    att = data.get(("vehicle_attitude", 0))
    if att is not None:
        log.add("attitude", ts(att), euler_from_quaternion(cols(att, "q[{}]", 4)),
                ("roll", "pitch", "yaw"), "rad", "vehicle_attitude.q")
        if "rollspeed" in att:
            log.add("rates", ts(att), np.column_stack([att["rollspeed"], att["pitchspeed"],
                                                       att["yawspeed"]]),
                    ("p", "q", "r"), "rad/s", "vehicle_attitude.rollspeed")
    gt = data.get(("vehicle_attitude_groundtruth", 0))
    if gt is not None:
        log.add("truth_attitude", ts(gt), euler_from_quaternion(cols(gt, "q[{}]", 4)),
                ("roll", "pitch", "yaw"), "rad", "vehicle_attitude_groundtruth.q")
    for topic, name in (("vehicle_local_position", "position"),
                        ("vehicle_local_position_groundtruth", "truth_position")):
        lp = data.get((topic, 0))
        if lp is not None and all(k in lp for k in ("x", "y", "z")):
            log.add(name, ts(lp), np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(float),
                    ("x", "y", "z"), "m", f"{topic}.x/y/z")
    sp = data.get(("vehicle_attitude_setpoint", 0))
    if sp is not None:
        q = cols(sp, "q_d[{}]", 4) if "q_d[0]" in sp else np.zeros((len(sp["timestamp"]), 4))
        e = euler_from_quaternion(q)
        valid = np.linalg.norm(q, axis=1) > 0.5
        if "roll_body" in sp:
            body = np.column_stack([sp["roll_body"], sp["pitch_body"], sp["yaw_body"]])
            e = np.where(valid[:, None], e, body)
            src = "vehicle_attitude_setpoint.q_d (roll_body.. where q_d is unset)"
        else:
            e[~valid] = np.nan
            src = "vehicle_attitude_setpoint.q_d"
        log.add("attitude_setpoint", ts(sp), e, ("roll", "pitch", "yaw"), "rad", src)
    av = data.get(("vehicle_angular_velocity", 0))
    if av is not None:
        log.add("rates", ts(av), cols(av, "xyz[{}]", 3), ("p", "q", "r"), "rad/s",
                "vehicle_angular_velocity.xyz")
    rs = data.get(("vehicle_rates_setpoint", 0))
    if rs is not None:
        log.add("rates_setpoint", ts(rs), np.column_stack([rs["roll"], rs["pitch"], rs["yaw"]]),
                ("p", "q", "r"), "rad/s", "vehicle_rates_setpoint")
    ac = data.get(("actuator_controls_0", 0))
    tq = data.get(("vehicle_torque_setpoint", 0))
    th = data.get(("vehicle_thrust_setpoint", 0))
    if tq is not None:
        log.add("torque_setpoint", ts(tq), cols(tq, "xyz[{}]", 3), ("roll", "pitch", "yaw"),
                "normalised", "vehicle_torque_setpoint.xyz")
    elif ac is not None:
        log.add("torque_setpoint", ts(ac), cols(ac, "control[{}]", 3), ("roll", "pitch", "yaw"),
                "normalised", "actuator_controls_0.control[0..2]")
    if th is not None:
        log.add("thrust_setpoint", ts(th), -th["xyz[2]"].astype(float), ("thrust",),
                "normalised", "-vehicle_thrust_setpoint.xyz[2]")
    elif ac is not None:
        log.add("thrust_setpoint", ts(ac), ac["control[3]"].astype(float), ("thrust",),
                "normalised", "actuator_controls_0.control[3]")
    for topic, name in (("actuator_motors", "motors"), ("actuator_servos", "servos")):
        d = data.get((topic, 0))
        if d is not None:
            n = sum(1 for k in d if k.startswith("control["))
            v = cols(d, "control[{}]", n)
            used = _mask_nonzero_channels(v) or [0]
            log.add(name, ts(d), v[:, : max(used) + 1],
                    tuple(f"control[{i}]" for i in range(max(used) + 1)), "normalised", topic)
    # actuator outputs, every instance, in instance order
    out_t: list[np.ndarray] = []
    out_v: list[np.ndarray] = []
    chans: list[tuple[int, int]] = []
    for inst in sorted(m for (nm, m) in data if nm == "actuator_outputs"):
        d = data[("actuator_outputs", inst)]
        nout = int(np.max(d["noutputs"])) if "noutputs" in d and len(d["noutputs"]) else 16
        nout = min(max(nout, 1), 16)
        v = cols(d, "output[{}]", nout)
        for k in _mask_nonzero_channels(v):
            chans.append((inst, k))
        out_t.append(ts(d))
        out_v.append(v)
    if chans:
        insts = sorted({i for i, _ in chans})
        t_ref = out_t[sorted(m for (nm, m) in data if nm == "actuator_outputs").index(insts[0])]
        all_insts = sorted(m for (nm, m) in data if nm == "actuator_outputs")
        columns = []
        for inst, k in chans:
            j = all_insts.index(inst)
            tt, vv = out_t[j], out_v[j][:, k]
            columns.append(vv if tt.size == t_ref.size and np.array_equal(tt, t_ref)
                           else np.interp(t_ref, tt, vv, left=np.nan, right=np.nan))
        names = _output_names(chans, log.tiltquad)
        log.outputs = [OutputChannel(i, names[i], inst, k + 1)
                       for i, (inst, k) in enumerate(chans)]
        log.add("outputs", t_ref, np.column_stack(columns), tuple(names), "us",
                "actuator_outputs" + (f" instances {insts}" if len(insts) > 1 else
                                      f" instance {insts[0]}"))
    st = data.get(("vehicle_status", 0))
    if st is not None:
        log.add("armed", ts(st), (st["arming_state"] == 2).astype(float), ("armed",), "0/1",
                "vehicle_status.arming_state == 2")
        log.add("nav_state", ts(st), st["nav_state"].astype(float), ("nav_state",), "",
                "vehicle_status.nav_state")
    ld = data.get(("vehicle_land_detected", 0))
    if ld is not None:
        log.add("in_air", ts(ld), (ld["landed"] == 0).astype(float), ("in_air",), "0/1",
                "vehicle_land_detected.landed == 0")
    sc = data.get(("sensor_combined", 0))
    if sc is not None:
        log.add("gyro", ts(sc), cols(sc, "gyro_rad[{}]", 3), ("x", "y", "z"), "rad/s",
                "sensor_combined.gyro_rad")
        log.add("accel", ts(sc), cols(sc, "accelerometer_m_s2[{}]", 3), ("x", "y", "z"),
                "m/s^2", "sensor_combined.accelerometer_m_s2")
    # integrity
    integ = log.integrity
    if scan.stop_reason:
        t_good = (int(scan.data_times.max()) - t0) / 1e6 if scan.data_times.size else 0.0
        lost = scan.file_size - scan.end_offset
        integ.flag(f"{scan.stop_reason}: the last {lost} of {scan.file_size} bytes are not "
                   f"readable data; good data ends at {t_good:.3f} s", t_s=t_good,
                   truncated="ends inside" in scan.stop_reason,
                   corrupt="invalid" in scan.stop_reason)
    if ulog.file_corruption:
        integ.flag("pyulog reports file corruption (invalid or unknown messages skipped)",
                   corrupt=True)
    names = {mid: (nm if multi == 0 else f"{nm}.{multi}") for mid, (nm, multi)
             in scan.topics.items()}
    check_times(integ, scan.data_ids, scan.data_times, names, t0, log.duration_s,
                regular=frozenset({"vehicle_attitude", "sensor_combined",
                                   "vehicle_angular_velocity", "vehicle_rates_setpoint",
                                   "actuator_outputs", "actuator_controls_0",
                                   "vehicle_local_position", "vehicle_attitude_setpoint"}))
    if ulog.dropouts:
        total = sum(d.duration for d in ulog.dropouts)
        integ.notes.append(f"logger dropouts: {len(ulog.dropouts)} ({total} ms in total)")
    return log


def _output_names(chans: list[tuple[int, int]], tiltquad: bool) -> list[str]:
    if tiltquad and len(chans) >= 8:
        return [TILTQUAD_OUTPUT_NAMES[i] if i < 8 else f"out{inst}.{k + 1}"
                for i, (inst, k) in enumerate(chans)]
    multi = len({i for i, _ in chans}) > 1
    return [f"out{inst}.{k + 1}" if multi else f"out{k + 1}" for inst, k in chans]
