"""Truncation and corruption checks that the log libraries do not make themselves.

pyulog silently returns what it could read from a cut file; these checks walk the ULog
message framing, look for timestamps going backwards and for regular topics that stop
before the log does, and turn the findings into an :class:`~tiltquad_px4.logs.flightlog.Integrity`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from tiltquad_px4.logs.flightlog import Integrity, TopicInfo

__all__ = ["RESYNC_MESSAGES", "ULOG_MAGIC", "UlogScan", "check_times", "scan_ulog",
           "topic_inventory"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
#: ULog message types (ULog file format spec)
_ULOG_TYPES = frozenset(b"BFIMPQALRDCSO")


@dataclass
class UlogScan:
    """What a walk over a ULog file's message framing found.

    Attributes
    ----------
    file_size : int
    end_offset : int
        Byte offset where the last complete, valid message ends.
    stop_reason : str
        ``""`` when the walk reached the end of the file exactly, else why it stopped.
    topics : dict
        ``msg_id -> (name, multi_id)`` from the subscriptions.
    data_ids, data_times : ndarray
        msg_id and timestamp (us) of every data message, in file order.
    header_timestamp : int
        Timestamp in the file header (us).
    damaged : list of (int, int, int, str)
        Damaged regions the walk stepped over: first bad byte, byte where valid messages
        resume, index (in ``data_ids``) of the first data message after it, and why.
    """

    file_size: int
    end_offset: int
    stop_reason: str
    topics: dict[int, tuple[str, int]]
    data_ids: np.ndarray
    data_times: np.ndarray
    header_timestamp: int
    damaged: list[tuple[int, int, int, str]] = field(default_factory=list)


#: consecutive valid messages that make a resumption point after a damaged region
RESYNC_MESSAGES = 8


def _chain_ok(buf: bytes, pos: int, subs: dict[int, tuple[str, int]]) -> bool:
    """True when ``RESYNC_MESSAGES`` valid messages follow one another from ``pos`` (data
    messages of subscribed topics, other types as the spec lists them)."""
    n = len(buf)
    for _ in range(RESYNC_MESSAGES):
        if pos + 3 > n:
            return pos == n
        size, typ = struct.unpack_from("<HB", buf, pos)
        if typ not in _ULOG_TYPES or size == 0 or pos + 3 + size > n:
            return False
        if typ == 68 and (size < 10 or (buf[pos + 3] | (buf[pos + 4] << 8)) not in subs):
            return False
        pos += 3 + size
    return True


def _resync(buf: bytes, pos: int, subs: dict[int, tuple[str, int]]) -> int | None:
    """The first offset after ``pos`` where readable messages resume, None when none do."""
    for q in range(pos + 1, len(buf) - 3):
        if buf[q + 2] in _ULOG_TYPES and _chain_ok(buf, q, subs):
            return q
    return None


def _walk(buf: bytes, pos: int, subs: dict[int, tuple[str, int]],
          positions: list[int]) -> tuple[int, str]:
    """Walk valid messages from ``pos``; returns where the walk stopped and why (``""`` at
    the exact end of the file). Data message offsets go to ``positions``, subscriptions to
    ``subs``."""
    n = len(buf)
    unpack = struct.Struct("<HB").unpack_from
    types = _ULOG_TYPES
    append = positions.append
    while True:
        if pos + 3 > n:
            return pos, ("" if pos == n else f"file ends inside a message header at byte {pos}")
        size, typ = unpack(buf, pos)
        if typ not in types or size == 0:
            return pos, f"invalid message (type {typ}, size {size}) at byte {pos}"
        end = pos + 3 + size
        if end > n:
            return pos, f"file ends inside a message at byte {pos} ({end - n} bytes missing)"
        if typ == 68:  # 'D'
            append(pos)
        elif typ == 65:  # 'A': multi_id u8, msg_id u16, name
            subs[buf[pos + 4] | (buf[pos + 5] << 8)] = (
                buf[pos + 6:end].decode("utf-8", "replace"), buf[pos + 3])
        pos = end


def scan_ulog(buf: bytes) -> UlogScan:
    """Walk the ``[uint16 size][uint8 type][payload]`` framing of a ULog file in memory; past
    an invalid message the walk resumes where ``RESYNC_MESSAGES`` valid messages follow one
    another (the damaged regions are listed in ``damaged``)."""
    header_ts = struct.unpack_from("<Q", buf, 8)[0] if len(buf) >= 16 else 0
    positions: list[int] = []
    subs: dict[int, tuple[str, int]] = {}
    damaged: list[tuple[int, int, int, str]] = []
    pos, reason = _walk(buf, 16, subs, positions)
    while reason.startswith("invalid"):
        resume = _resync(buf, pos, subs)
        if resume is None:
            break
        damaged.append((pos, resume, len(positions), reason))
        pos, reason = _walk(buf, resume, subs, positions)
    arr = np.frombuffer(buf, dtype=np.uint8)
    p = np.asarray(positions, dtype=np.int64)
    sizes = arr[p].astype(np.int64) | (arr[p + 1].astype(np.int64) << 8)
    ok = sizes >= 10
    # index of the first data message after each damaged region, among the kept ones
    kept_before = np.concatenate([[0], np.cumsum(ok)])
    damaged = [(a, b, int(kept_before[k]), r) for a, b, k, r in damaged]
    p = p[ok]
    ids = arr[p + 3].astype(np.int64) | (arr[p + 4].astype(np.int64) << 8)
    idx = (p + 5)[:, None] + np.arange(8)
    times = arr[idx].copy().view("<u8").ravel().astype(np.int64) if p.size else np.zeros(
        0, np.int64)
    return UlogScan(len(buf), pos, reason, subs, ids, times, header_ts, damaged)


def topic_inventory(scan: UlogScan, t0_us: int) -> list[TopicInfo]:
    """Count and mean rate of every subscribed topic (multi-instances as ``name.N``)."""
    out: list[TopicInfo] = []
    if scan.data_ids.size == 0:
        return out
    order = np.argsort(scan.data_ids, kind="stable")
    ids = scan.data_ids[order]
    times = scan.data_times[order]
    uniq, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    for mid, s, c in zip(uniq.tolist(), starts.tolist(), counts.tolist(), strict=True):
        name, multi = scan.topics.get(mid, (f"msg_id {mid}", 0))
        label = name if multi == 0 else f"{name}.{multi}"
        tt = times[s:s + c]
        first, last = (tt.min() - t0_us) / 1e6, (tt.max() - t0_us) / 1e6
        rate = (c - 1) / (last - first) if c > 1 and last > first else math.nan
        out.append(TopicInfo(label, int(c), float(rate), float(first), float(last)))
    out.sort(key=lambda ti: ti.name)
    return out


def _flag_backwards(integrity: Integrity, name: str, tt: np.ndarray, t0_us: int) -> None:
    """Flag a topic whose timestamps ``tt`` (us, file order) go backwards."""
    d = np.diff(tt)
    back = np.nonzero(d < 0)[0]
    if back.size:
        t_bad = (tt[int(back[0])] - t0_us) / 1e6
        integrity.flag(
            f"timestamps go backwards in {name} at {t_bad:.3f} s "
            f"({back.size} time(s), by up to {-d.min() / 1e6:.3f} s)",
            t_s=t_bad, corrupt=True)


def _flag_stopped(integrity: Integrity, ends: dict[str, tuple[float, float]],
                  t_end_s: float) -> None:
    """Flag regular topics (name -> last sample s, period s) that stop well before the
    others; note when all regular data ends well before the log's last timestamp."""
    data_end = max(e for e, _ in ends.values())
    late = t_end_s - data_end
    if late > max(2.0, 0.05 * t_end_s):
        integrity.notes.append(
            f"regular data ends at {data_end:.3f} s but the log's last timestamp is "
            f"{t_end_s:.3f} s (a few samples of other topics lie far beyond); "
            f"analyses cover the data up to {data_end:.3f} s")
    for name, (last, med) in sorted(ends.items(), key=lambda kv: kv[1][0]):
        gap = data_end - last
        if gap > max(2.0, 50 * med) and gap > 0.05 * data_end:
            integrity.flag(
                f"topic {name} stops at {last:.3f} s, {gap:.1f} s before the other data "
                f"ends (it was logged every {med * 1e3:.0f} ms)", t_s=last, corrupt=True)


def check_times(integrity: Integrity, scan_ids: np.ndarray, scan_times: np.ndarray,
                names: dict[int, str], t0_us: int, t_end_s: float,
                regular: frozenset[str] | None = None) -> None:
    """Flag timestamps going backwards and regular topics that stop before the log ends.

    Parameters
    ----------
    integrity : Integrity
        Updated in place.
    scan_ids, scan_times : ndarray
        Topic id and timestamp (us) of every sample, in file order.
    names : dict
        Topic id -> display name.
    t0_us : int
        Time origin, us.
    t_end_s : float
        End of the log, s.
    regular : frozenset of str, optional
        Only these topic names are checked for disappearing (default: every topic with at
        least 50 samples at 2 Hz or more).
    """
    if scan_ids.size == 0:
        return
    order = np.argsort(scan_ids, kind="stable")
    ids = scan_ids[order]
    times = scan_times[order]
    uniq, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    ends: dict[str, tuple[float, float]] = {}     # regular topic -> (last sample s, period s)
    for mid, s, c in zip(uniq.tolist(), starts.tolist(), counts.tolist(), strict=True):
        tt = times[s:s + c]
        name = names.get(mid, str(mid))
        if c < 2:
            continue
        _flag_backwards(integrity, name, tt, t0_us)
        if c < 50 or (regular is not None and name.split(".")[0] not in regular):
            continue
        med = float(np.median(np.diff(tt))) / 1e6
        if 0 < med <= 0.5:
            ends[name] = ((int(tt.max()) - t0_us) / 1e6, med)
    if ends:
        _flag_stopped(integrity, ends, t_end_s)
