"""The project's one MCAP recording format: channels, writer and reader.

Every run of the simulator and of the HIL/SITL bridge is recorded with :class:`Recorder` into
an MCAP file with JSON messages and ``jsonschema`` schemas, so Foxglove plots every field. Log
time and publish time of a message are the *simulated* time in nanoseconds.

The writer is incremental: messages go into small compressed chunks that are written and
flushed as the run goes (and at least every ``flush_interval_s`` of wall time), so a run that is
killed leaves a file that :func:`read_recording` still reads (up to the last flushed chunk).
Used as a context manager, the recorder closes the file properly on exceptions and on
``KeyboardInterrupt``.

NaN is not valid JSON: NaN values are written as ``null`` and read back as NaN.  JSON has no
infinity either: an infinite value is refused (an error), never written as a wrong number.
Messages are encoded and decoded with orjson (about 14x faster than the standard library's
``json`` for a state message, which matters at seven messages per 4 ms sensor period).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from tiltquad_px4.errors import UserError

#: schema name prefix of our channels
SCHEMA_PREFIX = "tiltquad_px4."
#: name of the MCAP metadata record holding the recorder's metadata
METADATA_NAME = "tiltquad_px4.recording"
#: version of the channel layout below
FORMAT_VERSION = "1"


@dataclass(frozen=True)
class Field:
    """One field of a channel.

    Parameters
    ----------
    kind : {"number", "integer", "array"}
        JSON type; arrays are lists of numbers (read back as 2-D arrays).
    unit : str
        Unit, stated in the schema description.
    size : int or None
        Expected length of an array field (``None``: any length).
    """

    kind: str
    unit: str = ""
    size: int | None = None


@dataclass(frozen=True)
class Channel:
    """A recording channel: topic, schema name, description and fields."""

    topic: str
    schema: str
    description: str
    fields: Mapping[str, Field]


def _state_fields() -> dict[str, Field]:
    out = {k: Field("number", "rad") for k in ("roll", "pitch", "yaw")}
    out.update({k: Field("number", "m (NED)") for k in ("x", "y", "z")})
    out.update({k: Field("number", "m/s (NED)") for k in ("vx", "vy", "vz")})
    out.update({k: Field("number", "rad/s (body FRD)") for k in ("p", "q", "r")})
    return out


_CHANNEL_LIST = [
    Channel("/truth/state", "VehicleState", "True vehicle state (Euler ZYX angles, NED)",
            _state_fields()),
    Channel("/estimate/state", "VehicleState", "Estimated vehicle state (Euler ZYX, NED)",
            _state_fields()),
    Channel("/reference", "Reference", "Controller references (any subset of the fields)",
            {**{k: Field("number", "rad") for k in ("roll", "pitch", "yaw")},
             **{k: Field("number", "m (NED)") for k in ("x", "y", "z")}}),
    Channel("/actuators/pwm", "ActuatorPwm", "Actuator commands as PWM pulse widths",
            {"motor_us": Field("array", "us"), "servo_us": Field("array", "us")}),
    Channel("/sensors/imu", "Imu", "IMU sample (body FRD)",
            {"accel": Field("array", "m/s^2", 3), "gyro": Field("array", "rad/s", 3)}),
    Channel("/sensors/baro", "Barometer", "Barometer sample",
            {"pressure_pa": Field("number", "Pa"), "temperature_c": Field("number", "degC")}),
    Channel("/sensors/mag", "Magnetometer", "Magnetometer sample (body FRD)",
            {"field": Field("array", "gauss", 3)}),
    Channel("/sensors/gps", "Gps", "GPS fix",
            {"lat_deg": Field("number", "deg"), "lon_deg": Field("number", "deg"),
             "alt_m": Field("number", "m AMSL"), "vn": Field("number", "m/s"),
             "ve": Field("number", "m/s"), "vd": Field("number", "m/s"),
             "fix_type": Field("integer", "")}),
    Channel("/px4/actuator_controls", "Px4ActuatorControls",
            "HIL_ACTUATOR_CONTROLS received from PX4 (controls -1..1 or 0..1)",
            {"controls": Field("array", "", 16), "mode": Field("integer", ""),
             "flags": Field("integer", "")}),
    Channel("/bridge/lockstep", "Lockstep", "Lockstep bookkeeping of the HIL/SITL bridge per "
            "sensor step (replies: PX4's replies received so far)",
            {"step": Field("integer", ""), "sim_time_us": Field("integer", "us"),
             "wall_wait_s": Field("number", "s"), "replies": Field("integer", "")}),
]

#: all channels of a recording, by topic
CHANNELS: dict[str, Channel] = {c.topic: c for c in _CHANNEL_LIST}


def json_schema(channel: Channel) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a channel's messages."""
    props: dict[str, Any] = {}
    for name, f in channel.fields.items():
        desc = f"{name} [{f.unit}]" if f.unit else name
        if f.kind == "array":
            prop: dict[str, Any] = {"type": "array", "items": {"type": ["number", "null"]}}
            if f.size is not None:
                prop["minItems"] = prop["maxItems"] = f.size
        elif f.kind == "integer":
            prop = {"type": ["integer", "null"]}
        else:
            prop = {"type": ["number", "null"]}
        prop["description"] = desc
        props[name] = prop
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": SCHEMA_PREFIX + channel.schema,
        "description": channel.description,
        "type": "object",
        "properties": props,
        "additionalProperties": False,
    }


_INFINITIES = (math.inf, -math.inf)


def _number(v: Any) -> float:
    """A float for JSON; NaN stays NaN (orjson writes null), an infinity is refused."""
    x = float(v)
    if x in _INFINITIES:
        raise ValueError(f"JSON has no infinity ({x})")
    return x


def _integer(v: Any) -> int | None:
    if v is None:
        return None
    if isinstance(v, float) and math.isnan(v):
        return None
    return int(v)


def _finite(xs: list[float]) -> list[float]:
    """``xs``, refusing infinities; NaN is kept (orjson writes null).

    One sum() clears the usual case: a finite sum has no NaN and no infinity in it (an
    infinite or NaN sum may also be an overflow or inf - inf: then each value is looked at).
    """
    if not math.isfinite(sum(xs)):
        for x in xs:
            _number(x)
    return xs


def _array(v: Any) -> list[float]:
    if type(v) is list or type(v) is tuple:
        return _finite(list(map(float, v)))
    return _finite(np.asarray(v, dtype=float).ravel().tolist())


_ENCODE = {"number": _number, "integer": _integer, "array": _array}


class Recorder:
    """Incremental MCAP writer of the project's channels.

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    metadata : mapping, optional
        Run description (vehicle, scenario, seed, ...); values are stored as strings in an
        MCAP metadata record written at the start of the file.
    chunk_size : int
        Uncompressed chunk size in bytes; a chunk is written and flushed when it is full.
    flush_interval_s : float
        Longest wall time between flushes, so a killed run loses at most that much.
    extra_channels : iterable of Channel, optional
        Additional channels beyond :data:`CHANNELS`.

    Examples
    --------
    >>> with Recorder("run.mcap", metadata={"vehicle": "aliv3"}) as rec:  # doctest: +SKIP
    ...     rec.write("/truth/state", 0.001, {"roll": 0.0, "pitch": 0.0})
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Any] | None = None,
        *,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 1.0,
        extra_channels: tuple[Channel, ...] | list[Channel] = (),
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.channels = dict(CHANNELS)
        for c in extra_channels:
            self.channels[c.topic] = c
        self._fields = {
            t: {n: _ENCODE[f.kind] for n, f in c.fields.items()} for t, c in self.channels.items()
        }
        # channels whose fields are all numbers take a shorter path in write()
        self._numbers_only = {
            t: all(f.kind == "number" for f in c.fields.values())
            for t, c in self.channels.items()
        }
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise UserError(f"{self.path}: cannot write recording: {exc.strerror}") from exc
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        from tiltquad_px4 import __version__

        self._writer.start(profile="", library=f"tiltquad-px4 {__version__}")
        meta = {"format_version": FORMAT_VERSION}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._writer.add_metadata(METADATA_NAME, meta)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._flush_interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self._closed = False
        self.message_count = 0
        self._file.flush()

    # -- writing -----------------------------------------------------------------------------
    def _channel_id(self, topic: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is None:
            if topic not in self.channels:
                raise ValueError(
                    f"unknown recording topic {topic!r}; known: {', '.join(self.channels)}"
                )
            ch = self.channels[topic]
            sid = self._schema_ids.get(ch.schema)
            if sid is None:
                data = json.dumps(json_schema(ch)).encode()
                sid = self._writer.register_schema(SCHEMA_PREFIX + ch.schema, "jsonschema", data)
                self._schema_ids[ch.schema] = sid
            cid = self._writer.register_channel(topic, "json", sid)
            self._channel_ids[topic] = cid
        return cid

    def write(self, topic: str, t_s: float, values: Mapping[str, Any]) -> None:
        """Record one message.

        Parameters
        ----------
        topic : str
            One of :data:`CHANNELS` (or an extra channel).
        t_s : float
            Simulated time in seconds; log and publish time are ``round(t_s * 1e9)`` ns.
        values : mapping
            Field values (a subset of the channel's fields); NaN is written as null.

        Raises
        ------
        ValueError
            Unknown topic or field, or a write after :meth:`close` (programming errors).
        """
        if self._closed:
            raise ValueError(f"{self.path}: recorder is closed")
        encoders = self._fields.get(topic)
        if encoders is None:
            self._channel_id(topic)  # raises the unknown-topic error
            raise AssertionError("unreachable")
        if not values.keys() <= encoders.keys():
            name = next(n for n in values if n not in encoders)
            raise ValueError(
                f"unknown field {name!r} for topic {topic}; known: {', '.join(encoders)}"
            )
        try:
            if self._numbers_only[topic]:
                msg: dict[str, Any] = dict(zip(values, _finite(list(map(float,
                                                                        values.values())))))
            else:
                msg = {name: encoders[name](value) for name, value in values.items()}
        except ValueError as exc:
            raise ValueError(f"{topic}: {exc}: {dict(values)!r}") from None
        cid = self._channel_id(topic)
        ns = round(t_s * 1e9)
        if ns < 0:
            raise ValueError(f"negative time {t_s} s on {topic}")
        data = orjson.dumps(msg)
        self._writer.add_message(cid, log_time=ns, data=data, publish_time=ns,
                                 sequence=self.message_count)
        self.message_count += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk and flush the file (data so far survives a crash)."""
        if not self._closed:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Finish the MCAP (summary, footer) and close the file; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recording(dict):
    """What :func:`read_recording` returns: ``topic -> field -> ndarray`` (plus ``"t"`` in s).

    Attributes
    ----------
    path : Path
    metadata : dict
        The recorder's metadata (strings).
    closed : bool
        False when the file has no footer (the writer was killed before closing it).
    problems : list of str
        What went wrong while reading (unfinished file, damaged tail).
    end_time_s : float
        Time of the last message read (NaN when there is none).
    schemas : dict
        Schema name of each topic.
    all_metadata : dict
        Every MCAP metadata record: name -> key -> value.
    channel_metadata : dict
        Metadata of each channel: topic -> key -> value.
    inventory : dict
        Every channel with messages (any encoding): topic -> [count, first log_time ns,
        last log_time ns, message encoding].
    """

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.metadata: dict[str, str] = {}
        self.closed = False
        self.problems: list[str] = []
        self.end_time_s = math.nan
        self.schemas: dict[str, str] = {}
        self.inventory: dict[str, list] = {}
        self.all_metadata: dict[str, dict[str, str]] = {}
        self.channel_metadata: dict[str, dict[str, str]] = {}


class _Columns:
    """Messages of one channel accumulated column by column (far less memory than keeping
    every decoded message dict)."""

    def __init__(self) -> None:
        self.n = 0
        self.cols: dict[str, list] = {}
        self.times: list[int] = []

    def add(self, t_ns: int, msg: dict[str, Any]) -> None:
        cols = self.cols
        for k, v in msg.items():
            col = cols.get(k)
            if col is None:
                col = cols[k] = [None] * self.n
            col.append(v)
        self.n += 1
        self.times.append(t_ns)
        if len(msg) != len(cols):
            for col in cols.values():          # pad the fields this message lacks
                if len(col) < self.n:
                    col.append(None)

    def arrays(self) -> dict[str, np.ndarray]:
        t = np.asarray(self.times, dtype=np.int64)
        order = None if t.size < 2 or np.all(np.diff(t) >= 0) else np.argsort(t, kind="stable")
        out: dict[str, np.ndarray] = {"t": (t if order is None else t[order]) / 1e9}
        for name, col in self.cols.items():
            arr = _column_array(col)
            out[name] = arr if order is None else arr[order]
        return out


def _column_array(col: list) -> np.ndarray:
    """One field's values as an array: int64 when all are integers, else float with NaN for
    null; list fields as 2-D (rows padded with NaN)."""
    sample = next((v for v in col if v is not None), None)
    if isinstance(sample, list):
        try:
            arr = np.array(col, dtype=float)
            if arr.ndim == 2:
                return arr
        except (ValueError, TypeError):
            pass
        width = max((len(v) for v in col if isinstance(v, list)), default=0)
        arr = np.full((len(col), width), np.nan)
        for i, v in enumerate(col):
            if isinstance(v, list):
                arr[i, : len(v)] = [np.nan if x is None else x for x in v]
        return arr
    if isinstance(sample, int) and not isinstance(sample, bool) and all(
            type(v) is int for v in col):
        return np.asarray(col, dtype=np.int64)
    try:
        return np.array(col, dtype=float)
    except (ValueError, TypeError):
        return np.array([float(v) if isinstance(v, (int, float)) else np.nan for v in col])


def read_recording(path: str | Path, topics: list[str] | None = None) -> Recording:
    """Read a recording (ours or any MCAP with JSON channels) into numpy arrays.

    The file is streamed record by record, so an unfinished file (writer killed, no footer)
    is read up to its last complete chunk; ``closed`` is then False and ``problems`` says so.

    Parameters
    ----------
    path : str or Path
        The MCAP file.
    topics : list of str, optional
        Only these topics.

    Returns
    -------
    Recording
        ``rec[topic][field]`` arrays (2-D for list fields) and ``rec[topic]["t"]`` in seconds,
        sorted by time.

    Raises
    ------
    UserError
        The file cannot be opened, is empty or is not an MCAP file.
    """
    from mcap.records import Channel as McapChannel
    from mcap.records import Chunk, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    rec = Recording(path)
    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise UserError(f"{path}: cannot open: {exc.strerror}") from exc
    with fh:
        head = fh.read(8)
        if not head:
            raise UserError(f"{path}: empty file, not an MCAP recording")
        if head != b"\x89MCAP0\r\n":
            raise UserError(f"{path}: not an MCAP file (bad magic bytes)")
        fh.seek(0)
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        columns: dict[int, _Columns] = {}
        wanted = set(topics) if topics is not None else None
        skipped_encodings: set[str] = set()

        def handle(r: Any) -> None:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, McapChannel):
                channels[r.id] = r
                if r.metadata:
                    rec.channel_metadata[r.topic] = dict(r.metadata)
            elif isinstance(r, Message):
                ch = channels.get(r.channel_id)
                if ch is None:
                    return
                inv = rec.inventory.get(ch.topic)
                if inv is None:
                    rec.inventory[ch.topic] = [1, r.log_time, r.log_time, ch.message_encoding]
                else:
                    inv[0] += 1
                    inv[1] = min(inv[1], r.log_time)
                    inv[2] = max(inv[2], r.log_time)
                if wanted is not None and ch.topic not in wanted:
                    return
                if ch.message_encoding != "json":
                    skipped_encodings.add(ch.message_encoding)
                    return
                try:
                    m = orjson.loads(r.data)
                except ValueError:
                    try:                      # not strict JSON (e.g. Python's NaN literals)
                        m = json.loads(r.data)
                    except ValueError:
                        rec.problems.append(f"undecodable JSON message on {ch.topic}")
                        return
                if not isinstance(m, dict):
                    return
                acc = columns.get(r.channel_id)
                if acc is None:
                    acc = columns[r.channel_id] = _Columns()
                acc.add(r.log_time, m)
            elif isinstance(r, Metadata):
                rec.all_metadata.setdefault(r.name, {}).update(r.metadata)
                if r.name == METADATA_NAME:
                    rec.metadata.update(r.metadata)

        reader = StreamReader(fh, emit_chunks=True, record_size_limit=1 << 30)
        footer = data_end = False
        offset = 0
        try:
            for r in reader.records:
                if isinstance(r, Chunk):
                    try:
                        inner = breakup_chunk(r)
                    except Exception as exc:  # damaged chunk: stop at it
                        rec.problems.append(f"damaged chunk at byte {offset}: {exc}")
                        break
                    for x in inner:
                        handle(x)
                else:
                    handle(r)
                if isinstance(r, DataEnd):
                    data_end = True
                if isinstance(r, Footer):
                    footer = True
                offset = fh.tell()
        except Exception as exc:  # EndOfFile, struct.error, bad record: unfinished tail
            kind = type(exc).__name__
            if not footer:
                rec.problems.append(
                    f"file was not closed (no MCAP footer; {kind} after byte {offset}): "
                    "the writer stopped before finishing, data up to the last complete chunk"
                )
        rec.closed = footer and data_end
        if not rec.closed and not any("not closed" in p for p in rec.problems):
            rec.problems.append("file was not closed (no MCAP footer)")
    for cid, acc in columns.items():
        ch = channels[cid]
        rec[ch.topic] = acc.arrays()
        sch = schemas.get(ch.schema_id)
        rec.schemas[ch.topic] = sch.name if sch is not None else ""
    ends = [v["t"][-1] for v in rec.values() if len(v["t"])]
    rec.end_time_s = float(max(ends)) if ends else math.nan
    if skipped_encodings:
        rec.problems.append(
            "channels with non-JSON encodings not decoded: " + ", ".join(sorted(skipped_encodings))
        )
    return rec
