"""Export a log to MCAP (JSON channels Foxglove plots) or to CSV (one file per signal).

MCAP export writes

* every source topic as it is: ULog topics as ``/ulog/<topic>[.<instance>]`` (array fields
  regrouped, ``q[0..3]`` -> ``q``), tlog messages as ``/mavlink/<TYPE>``;
* every signal of the flight-log model as ``/log/<signal>`` (one field per column, units in
  the schema), with the log's description in an MCAP metadata record, so that
  ``log report`` on the exported file gives the same metrics as on the original (the
  description carries the log's own output limits and flight-mode names).

CSV export writes one file per signal, ``t_s`` then the columns.

Time origin, the same in both: exported time = the log's time (s from its start, as in the
reports) minus ``time_offset(log)``, the earliest sample's time when a topic has samples
before the log's start, else 0 (MCAP times are unsigned). The offset is recorded in the MCAP
metadata (``time_offset_s``) and added back when the export is read.
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import FlightLog

__all__ = ["export_csv", "export_mcap", "EXPORT_METADATA", "field_name", "LOG_PREFIX",
           "time_offset"]

#: MCAP metadata record name of an exported log's description
EXPORT_METADATA = "tiltquad_px4.log_export"
LOG_PREFIX = "/log/"


def field_name(column: str) -> str:
    """A JSON field name Foxglove message paths accept (``control[0]`` -> ``control_0``)."""
    return re.sub(r"[^0-9A-Za-z_]", "_", column).strip("_") or "value"


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        x = float(v)
        return None if math.isnan(x) else x
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (bytes, bytearray)):
        return v.decode("latin-1")
    return str(v)


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return None if not math.isfinite(v) else v
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def _schema(title: str, sample: dict[str, Any], units: dict[str, str] | None = None) -> bytes:
    props: dict[str, Any] = {}
    for k, v in sample.items():
        if isinstance(v, list):
            p: dict[str, Any] = {"type": "array"}
        elif isinstance(v, bool):
            p = {"type": "boolean"}
        elif isinstance(v, int):
            p = {"type": ["integer", "null"]}
        elif isinstance(v, float) or v is None:
            p = {"type": ["number", "null"]}
        else:
            p = {"type": "string"}
        if units and units.get(k):
            p["description"] = f"{k} [{units[k]}]"
        props[k] = p
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


class _McapOut:
    """A small JSON-channel MCAP writer with schemas inferred from the first message."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        from tiltquad_px4 import __version__

        try:
            self._f = open(path, "wb")  # noqa: SIM115
        except OSError as exc:
            raise UserError(f"{path}: cannot write: {exc.strerror}") from exc
        self.w = Writer(self._f, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self.w.start(profile="", library=f"tiltquad-px4 {__version__}")
        self.ids: dict[str, int] = {}
        self.count = 0

    def channel(self, topic: str, sample: dict[str, Any], units: dict[str, str] | None = None,
                metadata: dict[str, str] | None = None) -> int:
        cid = self.ids.get(topic)
        if cid is None:
            sid = self.w.register_schema(topic.strip("/").replace("/", "."), "jsonschema",
                                         _schema(topic, sample, units))
            cid = self.w.register_channel(topic, "json", sid, metadata or {})
            self.ids[topic] = cid
        return cid

    def write(self, cid: int, t_ns: int, msg: dict[str, Any]) -> None:
        data = json.dumps(msg, separators=(",", ":"), default=_json_default,
                          allow_nan=False).encode()
        self.w.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns, sequence=self.count)
        self.count += 1

    def close(self, metadata: dict[str, str]) -> None:
        self.w.add_metadata(EXPORT_METADATA, metadata)
        self.w.finish()
        self._f.close()


def _mode_names(log: FlightLog) -> dict[str, str]:
    """Every flight-mode number in the log with its name, as the analysis names it."""
    from tiltquad_px4.logs.analysis import mode_name

    ns = log.signals.get("nav_state")
    values = sorted(set(ns.values.ravel().tolist())) if ns is not None else []
    return {repr(float(v)): mode_name(log, v) for v in values if math.isfinite(v)}


def _output_limits(log: FlightLog) -> list[list[Any]]:
    """``[index, lower us, upper us, source, disarmed us or None]`` of every output, as the
    analysis finds them."""
    from tiltquad_px4.logs.analysis import disarmed_value, output_limits

    return [[o.index, *output_limits(log, o.instance, o.channel),
             disarmed_value(log, o.instance, o.channel)] for o in log.outputs]


def _log_metadata(log: FlightLog) -> dict[str, str]:
    """The log's description: what the ``/log/*`` channels need to be analysed as the
    original is (its own output limits and mode names included)."""
    return {
        "source_file": str(log.path), "source_format": log.format, "software": log.software,
        "vehicle_type": log.vehicle_type, "airframe": log.airframe,
        "tiltquad": "1" if log.tiltquad else "0", "duration_s": repr(float(log.duration_s)),
        "outputs": json.dumps([[o.index, o.name, o.instance, o.channel] for o in log.outputs]),
        "parameters": json.dumps(log.parameters, default=_json_default),
        "messages": json.dumps(log.messages[:2000]),
        "integrity": json.dumps(log.integrity.to_dict()),
        "mode_names": json.dumps(_mode_names(log)),
        "output_limits": json.dumps(_output_limits(log)),
    }


def time_offset(log: FlightLog) -> float:
    """Shift that makes every exported time non-negative (MCAP times are unsigned)."""
    lows = [float(s.t[0]) for s in log.signals.values() if len(s)]
    return min([0.0, *lows])


def _write_signals(out: _McapOut, log: FlightLog, offset: float) -> None:
    for name, sig in log.signals.items():
        cols = [field_name(c) for c in sig.columns]
        vals = sig.values.reshape(len(sig), -1)
        units = dict.fromkeys(cols, sig.unit)
        meta = {"columns": json.dumps(list(sig.columns)), "unit": sig.unit, "source": sig.source}
        rows = vals.tolist()
        if not rows:
            continue
        cid = out.channel(LOG_PREFIX + name, dict.fromkeys(cols, 0.0), units, meta)
        t_ns = np.round((sig.t - offset) * 1e9).astype(np.int64)
        for ti, row in zip(t_ns.tolist(), rows, strict=True):
            out.write(cid, max(ti, 0), dict(zip(cols, _clean(row), strict=True)))


def _write_ulog_topics(out: _McapOut, log: FlightLog, offset: float) -> None:
    from pyulog import ULog

    ulog = ULog(str(log.path))
    t0 = ulog.start_timestamp
    for d in ulog.data_list:
        topic = f"/ulog/{d.name}" + (f".{d.multi_id}" if d.multi_id else "")
        keys = [k for k in d.data if k != "timestamp"]
        groups: dict[str, list[str]] = {}
        for k in keys:
            m = re.fullmatch(r"(.+)\[(\d+)\]", k)
            groups.setdefault(m.group(1) if m else k, []).append(k)
        cols = {g: [d.data[k] for k in ks] for g, ks in groups.items()}
        n = len(d.data["timestamp"])
        ts = ((d.data["timestamp"].astype(np.int64) - t0) * 1000
              - int(round(offset * 1e9))).tolist()
        lists = {g: (np.column_stack(a).tolist() if len(a) > 1 or "[" in groups[g][0]
                     else a[0].tolist()) for g, a in cols.items()}
        if n == 0:
            continue
        sample = {g: lists[g][0] for g in lists}
        cid = out.channel(topic, sample)
        for i in range(n):
            out.write(cid, max(ts[i], 0), {g: _clean(lists[g][i]) for g in lists})


def _write_tlog_messages(out: _McapOut, log: FlightLog, offset: float) -> None:
    import contextlib
    import io

    from pymavlink import mavutil

    with contextlib.redirect_stdout(io.StringIO()):
        mlog = mavutil.mavlink_connection(str(log.path), dialect="ardupilotmega")
    t0 = log.start_time_us / 1e6
    while True:
        try:
            m = mlog.recv_msg()
        except Exception:
            break
        if m is None:
            break
        typ = m.get_type()
        if typ == "BAD_DATA":
            continue
        d = {k: v for k, v in m.to_dict().items() if k != "mavpackettype"}
        d["srcSystem"] = m.get_srcSystem()
        d["srcComponent"] = m.get_srcComponent()
        d = {k: (_clean(list(v)) if isinstance(v, (list, tuple)) else _clean(v))
             for k, v in d.items()}
        cid = out.channel(f"/mavlink/{typ}", d)
        t_ns = int(round((float(m._timestamp) - t0 - offset) * 1e9))
        out.write(cid, max(t_ns, 0), d)


def export_mcap(log: FlightLog, path: Path) -> int:
    """Write ``log`` to an MCAP file; returns the number of messages written."""
    out = _McapOut(path)
    offset = time_offset(log)
    meta = _log_metadata(log)
    meta["time_offset_s"] = repr(offset)
    try:
        if log.format == "ulog":
            _write_ulog_topics(out, log, offset)
        elif log.format == "tlog":
            _write_tlog_messages(out, log, offset)
        _write_signals(out, log, offset)
    finally:
        out.close(meta)
    return out.count


def export_csv(log: FlightLog, folder: Path) -> list[Path]:
    """One CSV per signal (``t_s`` then the columns with units in the header), times from
    the origin the MCAP export uses (see the module docstring)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{folder}: cannot create the CSV folder: {exc.strerror or exc}") from exc
    written = []
    offset = time_offset(log)
    for name, sig in log.signals.items():
        p = folder / f"{name}.csv"
        vals = sig.values.reshape(len(sig), -1)
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", *[f"{c} [{sig.unit}]" if sig.unit else c for c in sig.columns]])
            for ti, row in zip((sig.t - offset).tolist(), vals.tolist(), strict=True):
                w.writerow([repr(ti), *["" if x != x else repr(x) for x in row]])
        written.append(p)
    return written
