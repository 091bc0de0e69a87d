"""The project's one MCAP recording format: channels (:mod:`.channels`), writer
(:mod:`.writer`) and reader (:mod:`.reader`).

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

from tiltquad_px4.recording.channels import (
    CHANNELS,
    FORMAT_VERSION,
    METADATA_NAME,
    SCHEMA_PREFIX,
    Channel,
    Field,
    json_schema,
)
from tiltquad_px4.recording.reader import MCAP_MAGIC, Recording, read_recording
from tiltquad_px4.recording.writer import Recorder

__all__ = ["CHANNELS", "FORMAT_VERSION", "MCAP_MAGIC", "METADATA_NAME", "SCHEMA_PREFIX",
           "Channel", "Field", "Recorder", "Recording", "json_schema", "read_recording"]
