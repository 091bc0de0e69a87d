"""MCAP reader: the project's own recordings (see :mod:`tiltquad_px4.recording`) into the
flight-log model; other MCAP files (e.g. ROS 2 bags) give their channel inventory."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.export import EXPORT_METADATA, LOG_PREFIX, field_name
from tiltquad_px4.logs.flightlog import TILTQUAD_OUTPUT_NAMES, FlightLog, OutputChannel, TopicInfo
from tiltquad_px4.recording import SCHEMA_PREFIX, read_recording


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
    inv = rec.inventory
    if inv:
        t_first = min(v[1] for v in inv.values()) / 1e9
        t_last = max(v[2] for v in inv.values()) / 1e9
    else:
        t_first = t_last = math.nan
    origin = 0.0 if ours else (t_first if math.isfinite(t_first) else 0.0)
    log.start_time_us = int(round(origin * 1e6))
    log.duration_s = t_last - origin
    log.topics = [TopicInfo(k, v[0], (v[0] - 1) / ((v[2] - v[1]) / 1e9) if v[2] > v[1]
                            else math.nan, v[1] / 1e9 - origin, v[2] / 1e9 - origin)
                  for k, v in sorted(inv.items())]
    if ours:
        meta = rec.metadata
        log.software = f"tiltquad-px4 recording (format {meta.get('format_version', '?')})"
        vehicle = meta.get("vehicle", "")
        keys = ("vehicle", "scenario", "seed", "controller", "estimator")
        log.airframe = ", ".join(f"{k} {meta[k]}" for k in keys if k in meta)
        log.vehicle_type = "tilt-quad" if vehicle.lower().startswith("aliv3") or not vehicle \
            else vehicle
    else:
        encodings = sorted({v[3] for v in inv.values()})
        log.software = "MCAP (not a tiltquad-px4 recording; encodings " + \
            (", ".join(encodings) if encodings else "none") + ")"
    for p in rec.problems:
        if "not closed" in p:
            log.integrity.flag(f"{p}; good data ends at {rec.end_time_s - origin:.3f} s",
                               t_s=rec.end_time_s - origin, truncated=True)
        elif "damaged" in p:
            log.integrity.flag(p, corrupt=True)
        else:
            log.integrity.notes.append(p)

    def t(topic: str) -> np.ndarray:
        return rec[topic]["t"] - origin

    def pick(topic: str, fields: tuple[str, ...]) -> np.ndarray:
        d = rec[topic]
        n = d["t"].size
        return np.column_stack([d[f].astype(float) if f in d else np.full(n, np.nan)
                                for f in fields])

    est = "/estimate/state" if "/estimate/state" in rec else (
        "/truth/state" if "/truth/state" in rec else None)
    if est is not None:
        log.add("attitude", t(est), pick(est, ("roll", "pitch", "yaw")),
                ("roll", "pitch", "yaw"), "rad", f"{est} roll/pitch/yaw")
        log.add("rates", t(est), pick(est, ("p", "q", "r")), ("p", "q", "r"), "rad/s",
                f"{est} p/q/r")
        log.add("position", t(est), pick(est, ("x", "y", "z")), ("x", "y", "z"), "m",
                f"{est} x/y/z")
    if "/truth/state" in rec:
        log.add("truth_attitude", t("/truth/state"), pick("/truth/state", ("roll", "pitch",
                                                                            "yaw")),
                ("roll", "pitch", "yaw"), "rad", "/truth/state roll/pitch/yaw")
        log.add("truth_position", t("/truth/state"), pick("/truth/state", ("x", "y", "z")),
                ("x", "y", "z"), "m", "/truth/state x/y/z")
    if "/reference" in rec:
        log.add("attitude_setpoint", t("/reference"), pick("/reference", ("roll", "pitch",
                                                                           "yaw")),
                ("roll", "pitch", "yaw"), "rad", "/reference roll/pitch/yaw")
    if "/actuators/pwm" in rec:
        d = rec["/actuators/pwm"]
        n = d["t"].size
        m = d.get("motor_us", np.zeros((n, 0)))
        s = d.get("servo_us", np.zeros((n, 0)))
        m = m.reshape(n, -1) if m.size else np.zeros((n, 0))
        s = s.reshape(n, -1) if s.size else np.zeros((n, 0))
        vals = np.column_stack([m, s])
        if m.shape[1] == 4 and s.shape[1] == 4:
            names = list(TILTQUAD_OUTPUT_NAMES)
            log.tiltquad = True
        else:
            names = [f"motor{i + 1}" for i in range(m.shape[1])] + \
                    [f"servo{i + 1}" for i in range(s.shape[1])]
        log.outputs = [OutputChannel(i, nm, 0, i + 1) for i, nm in enumerate(names)]
        log.add("outputs", t("/actuators/pwm"), vals, tuple(names), "us",
                "/actuators/pwm motor_us, servo_us")
    if "/sensors/imu" in rec:
        d = rec["/sensors/imu"]
        if "gyro" in d:
            log.add("gyro", t("/sensors/imu"), d["gyro"], ("x", "y", "z"), "rad/s",
                    "/sensors/imu gyro")
        if "accel" in d:
            log.add("accel", t("/sensors/imu"), d["accel"], ("x", "y", "z"), "m/s^2",
                    "/sensors/imu accel")
    if "/bridge/lockstep" in rec:
        d = rec["/bridge/lockstep"]
        cols = tuple(c for c in ("step", "sim_time_us", "wall_wait_s", "replies") if c in d)
        if cols:
            log.add("lockstep", t("/bridge/lockstep"),
                    np.column_stack([d[c].astype(float) for c in cols]), cols, "",
                    "/bridge/lockstep")
    if "/px4/actuator_controls" in rec and "controls" in rec["/px4/actuator_controls"]:
        d = rec["/px4/actuator_controls"]
        c = d["controls"]
        log.add("hil_controls", t("/px4/actuator_controls"), c,
                tuple(f"controls[{i}]" for i in range(c.shape[1])), "normalised",
                "/px4/actuator_controls controls")
    return log


def _from_export(rec, log: FlightLog) -> FlightLog:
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
    for p in rec.problems:
        if "not closed" in p:
            log.integrity.flag(p, t_s=rec.end_time_s + offset, truncated=True)
    log.topics = [TopicInfo(k, v[0], (v[0] - 1) / ((v[2] - v[1]) / 1e9) if v[2] > v[1]
                            else math.nan, v[1] / 1e9 + offset, v[2] / 1e9 + offset)
                  for k, v in sorted(rec.inventory.items())]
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
