"""MCAP reader: the project's own recordings (see :mod:`tiltquad_px4.recording`) into the
flight-log model; other MCAP files (e.g. ROS 2 bags) give their channel inventory."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.export import EXPORT_METADATA, LOG_PREFIX, field_name
from tiltquad_px4.logs.flightlog import TILTQUAD_OUTPUT_NAMES, FlightLog, OutputChannel, TopicInfo
from tiltquad_px4.recording import SCHEMA_PREFIX, Recording, read_recording

__all__ = ["read_mcap"]

RPY = ("roll", "pitch", "yaw")


def read_mcap(path: Path) -> FlightLog:
    """Read an MCAP file (raises UserError for empty / non-MCAP files)."""
    rec = read_recording(path)
    log = FlightLog(path=path, format="mcap")
    if not rec.inventory:
        raise UserError(f"{path}: MCAP holds no messages" + (
            f" ({'; '.join(rec.problems)})" if rec.problems else ""))
    if EXPORT_METADATA in rec.all_metadata:
        return _from_export(rec, log)
    ours = bool(rec.metadata) or any(s.startswith(SCHEMA_PREFIX) for s in rec.schemas.values())
    origin = _inventory(log, rec, ours)
    _describe(log, rec, ours)
    _check_integrity(log, rec, origin)
    ch = _Channels(rec, origin)
    for build in _SIGNAL_BUILDERS:
        build(log, ch)
    return log


def _inventory(log: FlightLog, rec: Recording, ours: bool) -> float:
    """Duration and topic inventory; returns the time origin, s (0 for our recordings, whose
    time is the simulated time, else the first message)."""
    inv = rec.inventory
    t_first = min(v[1] for v in inv.values()) / 1e9
    t_last = max(v[2] for v in inv.values()) / 1e9
    origin = 0.0 if ours else t_first
    log.start_time_us = int(round(origin * 1e6))
    log.duration_s = t_last - origin
    log.topics = _topic_infos(inv, -origin)
    return origin


def _topic_infos(inv: dict[str, list], offset_s: float) -> list[TopicInfo]:
    """Inventory entries ``[count, first ns, last ns, encoding]`` as topics, times shifted by
    ``offset_s``."""
    return [TopicInfo(k, v[0], (v[0] - 1) / ((v[2] - v[1]) / 1e9) if v[2] > v[1]
                      else math.nan, v[1] / 1e9 + offset_s, v[2] / 1e9 + offset_s)
            for k, v in sorted(inv.items())]


def _describe(log: FlightLog, rec: Recording, ours: bool) -> None:
    """Software, airframe and vehicle type from the recorder's metadata (or the encodings of
    a foreign MCAP)."""
    if ours:
        meta = rec.metadata
        log.software = f"tiltquad-px4 recording (format {meta.get('format_version', '?')})"
        vehicle = meta.get("vehicle", "")
        keys = ("vehicle", "scenario", "seed", "controller", "estimator")
        log.airframe = ", ".join(f"{k} {meta[k]}" for k in keys if k in meta)
        log.vehicle_type = "tilt-quad" if vehicle.lower().startswith("aliv3") or not vehicle \
            else vehicle
    else:
        encodings = sorted({v[3] for v in rec.inventory.values()})
        log.software = "MCAP (not a tiltquad-px4 recording; encodings " + \
            (", ".join(encodings) if encodings else "none") + ")"


def _last_message_s(rec: Recording) -> float:
    """Log time of the last message read, s: of the decoded channels, else of the inventory
    (a foreign MCAP whose encodings are not decoded still counts its messages)."""
    if math.isfinite(rec.end_time_s):
        return rec.end_time_s
    return max(v[2] for v in rec.inventory.values()) / 1e9


def _check_integrity(log: FlightLog, rec: Recording, origin: float) -> None:
    """The reader's problems: unfinished file (truncated), damaged chunk (corrupt), notes."""
    for p in rec.problems:
        if "not closed" in p:
            t_good = _last_message_s(rec) - origin
            log.integrity.flag(f"{p}; good data ends at {t_good:.3f} s", t_s=t_good,
                               truncated=True)
        elif "damaged" in p:
            log.integrity.flag(p, corrupt=True)
        else:
            log.integrity.notes.append(p)


class _Channels:
    """A recording's channels with times from the log's origin."""

    def __init__(self, rec: Recording, origin: float) -> None:
        self.rec = rec
        self.origin = origin

    def __contains__(self, topic: str) -> bool:
        return topic in self.rec

    def t(self, topic: str) -> np.ndarray:
        return self.rec[topic]["t"] - self.origin

    def pick(self, topic: str, fields: tuple[str, ...]) -> np.ndarray:
        """The named fields as float columns (NaN for a field the channel lacks)."""
        d = self.rec[topic]
        n = d["t"].size
        return np.column_stack([d[f].astype(float) if f in d else np.full(n, np.nan)
                                for f in fields])


#: height above the plant's ground [m] from which a recording's vehicle counts as in the air
IN_AIR_HEIGHT_M = 0.05


def _states(log: FlightLog, ch: _Channels) -> None:
    """Attitude, rates and position from /estimate/state (else /truth/state); the truth."""
    est = "/estimate/state" if "/estimate/state" in ch else (
        "/truth/state" if "/truth/state" in ch else None)
    if est is not None:
        log.add("attitude", ch.t(est), ch.pick(est, RPY), RPY, "rad", f"{est} roll/pitch/yaw")
        log.add("rates", ch.t(est), ch.pick(est, ("p", "q", "r")), ("p", "q", "r"), "rad/s",
                f"{est} p/q/r")
        log.add("position", ch.t(est), ch.pick(est, ("x", "y", "z")), ("x", "y", "z"), "m",
                f"{est} x/y/z")
    tr = "/truth/state"
    if tr in ch:
        log.add("truth_attitude", ch.t(tr), ch.pick(tr, RPY), RPY, "rad",
                "/truth/state roll/pitch/yaw")
        pos = ch.pick(tr, ("x", "y", "z"))
        log.add("truth_position", ch.t(tr), pos, ("x", "y", "z"), "m", "/truth/state x/y/z")
        # the plant's ground is z = 0 (NED): in the air once clear of it, as PX4's land
        # detector tells a ULog's analysis
        log.add("in_air", ch.t(tr), (pos[:, 2] < -IN_AIR_HEIGHT_M).astype(float),
                ("in_air",), "0/1", f"/truth/state z < -{IN_AIR_HEIGHT_M} m")


def _reference(log: FlightLog, ch: _Channels) -> None:
    """The attitude setpoint from /reference."""
    if "/reference" in ch:
        log.add("attitude_setpoint", ch.t("/reference"), ch.pick("/reference", RPY), RPY,
                "rad", "/reference roll/pitch/yaw")


def _pwm(log: FlightLog, ch: _Channels) -> None:
    """Outputs from /actuators/pwm: motors then servos (the tilt-quad's names for 4 + 4)."""
    if "/actuators/pwm" not in ch:
        return
    d = ch.rec["/actuators/pwm"]
    n = d["t"].size
    m = d.get("motor_us", np.zeros((n, 0)))
    s = d.get("servo_us", np.zeros((n, 0)))
    m = m.reshape(n, -1) if m.size else np.zeros((n, 0))
    s = s.reshape(n, -1) if s.size else np.zeros((n, 0))
    if m.shape[1] == 4 and s.shape[1] == 4:
        names = list(TILTQUAD_OUTPUT_NAMES)
        log.tiltquad = True
    else:
        names = [f"motor{i + 1}" for i in range(m.shape[1])] + \
                [f"servo{i + 1}" for i in range(s.shape[1])]
    log.outputs = [OutputChannel(i, nm, 0, i + 1) for i, nm in enumerate(names)]
    log.add("outputs", ch.t("/actuators/pwm"), np.column_stack([m, s]), tuple(names), "us",
            "/actuators/pwm motor_us, servo_us")


def _imu(log: FlightLog, ch: _Channels) -> None:
    """Gyro and accelerometer from /sensors/imu."""
    if "/sensors/imu" not in ch:
        return
    d = ch.rec["/sensors/imu"]
    if "gyro" in d:
        log.add("gyro", ch.t("/sensors/imu"), d["gyro"], ("x", "y", "z"), "rad/s",
                "/sensors/imu gyro")
    if "accel" in d:
        log.add("accel", ch.t("/sensors/imu"), d["accel"], ("x", "y", "z"), "m/s^2",
                "/sensors/imu accel")


def _bridge(log: FlightLog, ch: _Channels) -> None:
    """The HIL/SITL bridge's lockstep bookkeeping and PX4's HIL_ACTUATOR_CONTROLS."""
    if "/bridge/lockstep" in ch:
        d = ch.rec["/bridge/lockstep"]
        cols = tuple(c for c in ("step", "sim_time_us", "wall_wait_s", "replies") if c in d)
        if cols:
            log.add("lockstep", ch.t("/bridge/lockstep"),
                    np.column_stack([d[c].astype(float) for c in cols]), cols, "",
                    "/bridge/lockstep")
    if "/px4/actuator_controls" in ch and "controls" in ch.rec["/px4/actuator_controls"]:
        c = ch.rec["/px4/actuator_controls"]["controls"]
        log.add("hil_controls", ch.t("/px4/actuator_controls"), c,
                tuple(f"controls[{i}]" for i in range(c.shape[1])), "normalised",
                "/px4/actuator_controls controls")


_SIGNAL_BUILDERS: tuple[Callable[[FlightLog, _Channels], None], ...] = (
    _states, _reference, _pwm, _imu, _bridge)


def _from_export(rec: Recording, log: FlightLog) -> FlightLog:
    """Rebuild a log exported by ``log export --to mcap`` from its ``/log/*`` channels."""
    meta = rec.all_metadata[EXPORT_METADATA]
    offset = float(meta.get("time_offset_s", "0"))
    log.software = meta.get("software", "")
    log.vehicle_type = meta.get("vehicle_type", "")
    log.airframe = meta.get("airframe", "")
    log.tiltquad = meta.get("tiltquad") == "1"
    log.duration_s = float(meta.get("duration_s", "nan"))
    log.parameters = json.loads(meta.get("parameters", "{}"))
    log.messages = [tuple(m) for m in json.loads(meta.get("messages", "[]"))]
    log.mode_names = {float(k): v for k, v in json.loads(meta.get("mode_names", "{}")).items()}
    log.outputs = [OutputChannel(*o) for o in json.loads(meta.get("outputs", "[]"))]
    integ = json.loads(meta.get("integrity", "{}"))
    for note in integ.get("notes", []):
        log.integrity.notes.append(note)
    log.integrity.truncated = bool(integ.get("truncated"))
    log.integrity.corrupt = bool(integ.get("corrupt"))
    if integ.get("good_until_s") is not None:
        log.integrity.good_until_s = float(integ["good_until_s"])
    log.integrity.gaps = [(float(a), float(b)) for a, b in integ.get("gaps", [])]
    for k, lo, hi, src, dis in json.loads(meta.get("output_limits", "[]")):
        log.output_limits[int(k)] = (float(lo), float(hi), str(src))
        if dis is not None:
            log.output_disarmed[int(k)] = float(dis)
    for p in rec.problems:
        if "not closed" in p:
            t_good = _last_message_s(rec) + offset
            log.integrity.flag(f"{p}; good data ends at {t_good:.3f} s", t_s=t_good,
                               truncated=True)
    log.topics = _topic_infos(rec.inventory, offset)
    for topic, d in rec.items():
        if not topic.startswith(LOG_PREFIX):
            continue
        name = topic[len(LOG_PREFIX):]
        cmeta = rec.channel_metadata.get(topic, {})
        columns = tuple(json.loads(cmeta.get("columns", "[]")))
        if not columns:
            columns = tuple(k for k in d if k != "t")
        vals = np.column_stack([d[field_name(c)].astype(float) for c in columns])
        if len(columns) == 1:
            vals = vals[:, 0]
        log.add(name, d["t"] + offset, vals, columns, cmeta.get("unit", ""),
                cmeta.get("source", topic))
    return log
