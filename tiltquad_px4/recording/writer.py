"""The incremental MCAP writer of the project's recordings.

Messages go into small compressed chunks that are written and flushed as the run goes (and at
least every ``flush_interval_s`` of wall time), so a run that is killed leaves a file that
:func:`~tiltquad_px4.recording.reader.read_recording` still reads (up to the last flushed
chunk). NaN is written as ``null``; an infinity is refused (JSON has none), never written as a
wrong number. Messages are encoded with orjson (about 14x faster than the standard library's
``json`` for a state message, which matters at seven messages per 4 ms sensor period).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from tiltquad_px4.errors import UserError
from tiltquad_px4.recording.channels import (
    CHANNELS,
    FORMAT_VERSION,
    METADATA_NAME,
    SCHEMA_PREFIX,
    Channel,
    json_schema,
)

__all__ = ["Recorder"]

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
