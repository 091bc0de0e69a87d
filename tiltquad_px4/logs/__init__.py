"""Flight-log tools: readers (PX4 ULog, MAVLink tlog, our MCAP) into one signal model,
analyses (segmentation, tracking, steps, actuators, vibration), HTML reports and export."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs.flightlog import FlightLog, Signal

__all__ = ["FlightLog", "Signal", "detect_format", "load_log"]


def detect_format(path: Path) -> str:
    """``"ulog"``, ``"tlog"`` or ``"mcap"`` from the file's first bytes.

    Raises
    ------
    UserError
        Missing, unreadable, empty or not a log.
    """
    from tiltquad_px4.logs.integrity import ULOG_MAGIC
    from tiltquad_px4.logs.tlog import looks_like_tlog
    from tiltquad_px4.recording.reader import MCAP_MAGIC

    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, not a log file")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise UserError(f"{path}: cannot open: {exc.strerror}") from exc
    if not head:
        raise UserError(f"{path}: empty file, not a flight log")
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if looks_like_tlog(head):
        return "tlog"
    raise UserError(f"{path}: not a flight log (neither PX4 ULog, MAVLink tlog nor MCAP)")


def load_log(path: str | Path, full: bool = False,
             progress: Callable[[float], None] | None = None) -> FlightLog:
    """Read any supported log into a :class:`FlightLog` (format from the content).

    ``progress(fraction)`` is called while long files are read (tlogs, whose decoding is the
    slow part)."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt == "ulog":
        from tiltquad_px4.logs.ulog import read_ulog

        return read_ulog(path, full=full)
    if fmt == "tlog":
        from tiltquad_px4.logs.tlog import read_tlog

        return read_tlog(path, progress=progress)
    from tiltquad_px4.logs.mcaplog import read_mcap

    return read_mcap(path)
