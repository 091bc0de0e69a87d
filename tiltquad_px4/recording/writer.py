"""The incremental MCAP writer of the project's recordings (the Foxglove SDK's compiled writer).

Messages go into small compressed chunks that are written as the run goes (and flushed at
least every ``flush_interval_s`` of wall time), so a run that is killed leaves a file that
:func:`~tiltquad_px4.recording.reader.read_recording` still reads (up to the last written
chunk). NaN is written as ``null``; an infinity is refused (JSON has none), never written as a
wrong number. Messages are encoded with orjson and handed to the SDK's writer (in Rust: chunking
and zstd compression cost the run about a quarter of the pure-Python ``mcap`` writer's time).
With a :class:`~tiltquad_px4.recording.scene.VehicleScene` the recorder adds Foxglove's
well-known messages (frames, scene, paths); with ``live_port`` it also serves every channel
on a Foxglove WebSocket server on 127.0.0.1 while the run goes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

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
from tiltquad_px4.recording.wellknown import SCENE_TOPICS, WELL_KNOWN, WELL_KNOWN_PREFIX

if TYPE_CHECKING:
    from tiltquad_px4.recording.scene import VehicleScene

__all__ = ["Recorder"]

_INFINITIES = (math.inf, -math.inf)


def _number(v: Any) -> float:
    """A float for JSON; NaN stays NaN (orjson writes null), an infinity is refused."""
    x = float(v)
    if x in _INFINITIES:
        raise ValueError(f"JSON has no infinity ({x})")
    return x


def _integer(v: Any) -> int | None:
    if type(v) is int:
        return v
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
        xs = list(map(float, v))
    else:
        xs = np.asarray(v, dtype=float).ravel().tolist()
    if not math.isfinite(sum(xs)):
        _finite(xs)
    return xs


_ENCODE = {"number": _number, "integer": _integer, "array": _array}


class Recorder:
    """Incremental MCAP writer of the project's channels.

    Parameters
    ----------
    path : str or Path or None
        Output file (overwritten); None: no file (a live view only).
    metadata : mapping, optional
        Run description (vehicle, scenario, seed, ...); values are stored as strings in an
        MCAP metadata record written at the start of the file.
    chunk_size : int
        Uncompressed chunk size in bytes; a chunk is written when it is full.
    flush_interval_s : float
        Longest wall time between flushes, so a killed run loses at most that much.
    extra_channels : iterable of Channel, optional
        Additional channels beyond :data:`CHANNELS`.
    scene : VehicleScene, optional
        Adds Foxglove's frames, scene and paths (``/tf``, ``/scene``, ``/trajectory``,
        ``/reference/path``) derived from the recorded messages.
    live_port : int, optional
        Also serve every channel on a Foxglove WebSocket server at 127.0.0.1:``live_port``
        (0: any free port, see :attr:`live_port`) until :meth:`close`.

    Examples
    --------
    >>> with Recorder("run.mcap", metadata={"vehicle": "aliv3"}) as rec:  # doctest: +SKIP
    ...     rec.write("/truth/state", 0.001, {"roll": 0.0, "pitch": 0.0})
    """

    def __init__(
        self,
        path: str | Path | None,
        metadata: Mapping[str, Any] | None = None,
        *,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 1.0,
        extra_channels: tuple[Channel, ...] | list[Channel] = (),
        scene: VehicleScene | None = None,
        live_port: int | None = None,
    ) -> None:
        import foxglove

        self.path = None if path is None else Path(path)
        self.channels = dict(CHANNELS)
        for c in extra_channels:
            self.channels[c.topic] = c
        self._fields = {
            t: {n: _ENCODE[f.kind] for n, f in c.fields.items()} for t, c in self.channels.items()
        }
        # per topic: field encoders, field names, whether all are numbers (a shorter path in
        # write()); one look-up per message
        self._specs = {
            t: (enc, frozenset(enc), all(f.kind == "number" for f in self.channels[t].fields
                                         .values()))
            for t, enc in self._fields.items()
        }
        self._context = foxglove.Context()
        self._server = None
        if live_port is not None:
            from tiltquad_px4.recording.live import start_live_server

            self._server = start_live_server(self._context, live_port)
        try:
            self._writer = (_NoFile() if self.path is None
                            else _open_writer(self.path, self._context, chunk_size))
        except UserError:
            if self._server is not None:
                self._server.stop()
            raise
        meta = {"format_version": FORMAT_VERSION}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._writer.write_metadata(METADATA_NAME, meta)
        self._sdk_channels: dict[str, Any] = {}
        self._loggers: dict[str, Any] = {}
        self._scene = scene
        self._scene_topics = frozenset(("/truth/state", "/actuators/pwm", "/reference"))
        self._flush_interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self._closed = False
        self.message_count = 0
        self._writer.flush()

    @property
    def live_port(self) -> int | None:
        """Port of the live WebSocket server (None without one)."""
        return None if self._server is None else int(self._server.port)

    # -- writing -----------------------------------------------------------------------------
    def _channel(self, topic: str) -> Any:
        """The SDK channel of a topic (registered on first use, with its JSON schema)."""
        ch = self._sdk_channels.get(topic)
        if ch is None:
            import foxglove

            if topic in SCENE_TOPICS:
                name = SCENE_TOPICS[topic]
                schema_name, schema = WELL_KNOWN_PREFIX + name, WELL_KNOWN[name]
            elif topic in self.channels:
                c = self.channels[topic]
                schema_name, schema = SCHEMA_PREFIX + c.schema, json_schema(c)
            else:
                raise ValueError(
                    f"unknown recording topic {topic!r}; known: {', '.join(self.channels)}"
                )
            ch = foxglove.Channel(
                topic, message_encoding="json", context=self._context,
                schema=foxglove.Schema(name=schema_name, encoding="jsonschema",
                                       data=json.dumps(schema).encode()))
            self._sdk_channels[topic] = ch
            # the compiled channel's log(bytes, log_time, sink_id) when the SDK has one: the
            # Python wrapper's type checks cost as much again per message
            base = getattr(ch, "base", None)
            self._loggers[topic] = (base.log if base is not None
                                    else lambda data, ns, _sink, ch=ch: ch.log(data, log_time=ns))
        return ch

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
        spec = self._specs.get(topic)
        if spec is None:
            self._channel(topic)  # raises the unknown-topic error
            raise AssertionError("unreachable")
        encoders, names, numbers_only = spec
        if not values.keys() <= names:
            name = next(n for n in values if n not in encoders)
            raise ValueError(
                f"unknown field {name!r} for topic {topic}; known: {', '.join(encoders)}"
            )
        try:
            if numbers_only:
                xs = list(map(float, values.values()))
                if not math.isfinite(sum(xs)):
                    _finite(xs)
                msg: dict[str, Any] = dict(zip(values, xs))
            else:
                msg = {name: encoders[name](value) for name, value in values.items()}
        except ValueError as exc:
            raise ValueError(f"{topic}: {exc}: {dict(values)!r}") from None
        ns = round(t_s * 1e9)
        if ns < 0:
            raise ValueError(f"negative time {t_s} s on {topic}")
        self._log(topic, ns, msg)
        if self._scene is not None and topic in self._scene_topics:
            for s_topic, s_ns, s_msg in self._scene.observe(topic, ns, msg):
                self._log(s_topic, s_ns, s_msg)
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval:
            self.flush()

    def _log(self, topic: str, ns: int, msg: Mapping[str, Any]) -> None:
        log = self._loggers.get(topic)
        if log is None:
            self._channel(topic)
            log = self._loggers[topic]
        log(orjson.dumps(msg), ns, None)
        self.message_count += 1

    def flush(self) -> None:
        """Write the open chunk and flush the file (data so far survives a crash)."""
        if not self._closed:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Finish the MCAP (summary, footer), close the file and stop the live server;
        safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        finally:
            if self._server is not None:
                self._server.stop()

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _NoFile:
    """The writer of a recorder without a file (a live view only)."""

    def write_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        """Nothing to write."""

    def flush(self) -> None:
        """Nothing to flush."""

    def close(self) -> None:
        """Nothing to close."""


def _open_writer(path: Path, context: Any, chunk_size: int) -> Any:
    """The SDK's MCAP writer on ``path`` (zstd chunks of ``chunk_size`` bytes)."""
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=chunk_size,
                               profile="tiltquad-px4")
    try:
        return foxglove.open_mcap(path, allow_overwrite=True, context=context,
                                  writer_options=options)
    except (OSError, RuntimeError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise UserError(f"{path}: cannot write recording: {reason}") from None
