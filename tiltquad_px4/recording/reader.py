"""Reading a recording (ours or any MCAP with JSON channels) into numpy arrays.

The file is streamed record by record, so an unfinished file (writer killed, no footer) is
read up to its last complete chunk. NaN, written as ``null``, is read back as NaN. Channels of
Foxglove's well-known schemas (frames, scene, paths: nested messages, not columns) are listed
in the inventory but not decoded.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np
import orjson

from tiltquad_px4.errors import UserError
from tiltquad_px4.recording.channels import METADATA_NAME
from tiltquad_px4.recording.wellknown import WELL_KNOWN_PREFIX

__all__ = ["MCAP_MAGIC", "Recording", "read_recording"]

#: the first eight bytes of every MCAP file
MCAP_MAGIC = b"\x89MCAP0\r\n"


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


class _Decoder:
    """The records of one MCAP file into a :class:`Recording`: schemas, channels, metadata
    and the JSON messages (column by column), one handler per record type."""

    def __init__(self, rec: Recording, topics: Iterable[str] | None) -> None:
        from mcap.records import Channel, Message, Metadata, Schema

        self.rec = rec
        self.wanted = set(topics) if topics is not None else None
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.columns: dict[int, _Columns] = {}
        self.skipped_encodings: set[str] = set()
        self.well_known: set[int] = set()   # Foxglove's scene channels: counted, not decoded
        self.handlers: dict[type, Callable[[Any], None]] = {
            Schema: self.schema, Channel: self.channel, Message: self.message,
            Metadata: self.metadata}

    def handle(self, r: Any) -> None:
        """Take one record (records of other types are ignored)."""
        h = self.handlers.get(type(r))
        if h is not None:
            h(r)

    def schema(self, r: Any) -> None:
        self.schemas[r.id] = r

    def channel(self, r: Any) -> None:
        self.channels[r.id] = r
        sch = self.schemas.get(r.schema_id)
        if sch is not None and sch.name.startswith(WELL_KNOWN_PREFIX):
            self.well_known.add(r.id)
        if r.metadata:
            self.rec.channel_metadata[r.topic] = dict(r.metadata)

    def metadata(self, r: Any) -> None:
        self.rec.all_metadata.setdefault(r.name, {}).update(r.metadata)
        if r.name == METADATA_NAME:
            self.rec.metadata.update(r.metadata)

    def message(self, r: Any) -> None:
        ch = self.channels.get(r.channel_id)
        if ch is None:
            return
        inv = self.rec.inventory.get(ch.topic)
        if inv is None:
            self.rec.inventory[ch.topic] = [1, r.log_time, r.log_time, ch.message_encoding]
        else:
            inv[0] += 1
            inv[1] = min(inv[1], r.log_time)
            inv[2] = max(inv[2], r.log_time)
        if self.wanted is not None and ch.topic not in self.wanted:
            return
        if ch.message_encoding != "json":
            self.skipped_encodings.add(ch.message_encoding)
            return
        if r.channel_id in self.well_known:
            return
        m = self.decode(ch.topic, r.data)
        if not isinstance(m, dict):
            return
        acc = self.columns.get(r.channel_id)
        if acc is None:
            acc = self.columns[r.channel_id] = _Columns()
        acc.add(r.log_time, m)

    def decode(self, topic: str, data: bytes) -> Any:
        """A JSON message (``None`` and a problem noted when it is not JSON)."""
        try:
            return orjson.loads(data)
        except ValueError:
            try:                      # not strict JSON (e.g. Python's NaN literals)
                return json.loads(data)
            except ValueError:
                self.rec.problems.append(f"undecodable JSON message on {topic}")
                return None

    def finish(self) -> None:
        """Arrays per topic, schema names, end time and the encodings not decoded."""
        rec = self.rec
        for cid, acc in self.columns.items():
            ch = self.channels[cid]
            rec[ch.topic] = acc.arrays()
            sch = self.schemas.get(ch.schema_id)
            rec.schemas[ch.topic] = sch.name if sch is not None else ""
        ends = [v["t"][-1] for v in rec.values() if len(v["t"])]
        rec.end_time_s = float(max(ends)) if ends else math.nan
        if self.skipped_encodings:
            rec.problems.append("channels with non-JSON encodings not decoded: "
                                + ", ".join(sorted(self.skipped_encodings)))


def _open_mcap(path: Path) -> IO[bytes]:
    """The file opened at its start, after checking the MCAP magic bytes."""
    try:
        fh = open(path, "rb")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise UserError(f"{path}: cannot open: {exc.strerror}") from exc
    head = fh.read(8)
    if head != MCAP_MAGIC:
        fh.close()
        if not head:
            raise UserError(f"{path}: empty file, not an MCAP recording")
        raise UserError(f"{path}: not an MCAP file (bad magic bytes)")
    fh.seek(0)
    return fh


def _stream(fh: IO[bytes], dec: _Decoder) -> None:
    """Feed every record (chunks broken up) to ``dec``; an unfinished or damaged tail ends
    the walk and is noted in the recording's ``problems``; sets ``closed``."""
    from mcap.records import Chunk, DataEnd, Footer
    from mcap.stream_reader import StreamReader, breakup_chunk

    rec = dec.rec
    handlers = dec.handlers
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
                    h = handlers.get(type(x))
                    if h is not None:
                        h(x)
            else:
                dec.handle(r)
            data_end |= isinstance(r, DataEnd)
            footer |= isinstance(r, Footer)
            offset = fh.tell()
    except Exception as exc:  # EndOfFile, struct.error, bad record: unfinished tail
        if not footer:
            rec.problems.append(
                f"file was not closed (no MCAP footer; {type(exc).__name__} after byte "
                f"{offset}): the writer stopped before finishing, data up to the last "
                "complete chunk")
    rec.closed = footer and data_end
    if not rec.closed and not any("not closed" in p for p in rec.problems):
        rec.problems.append("file was not closed (no MCAP footer)")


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
    path = Path(path)
    rec = Recording(path)
    dec = _Decoder(rec, topics)
    with _open_mcap(path) as fh:
        _stream(fh, dec)
    dec.finish()
    return rec
