"""The project's one MCAP recording format: the channels (:mod:`.channels`), the writer
(:mod:`.writer`), the reader (:mod:`.reader`), and Foxglove's 3D view of the vehicle
(:mod:`.wellknown` schemas, :mod:`.scene`, the :mod:`.live` WebSocket server and the
``foxglove-layout.json`` shipped beside them).

Every run of the simulator and of the HIL/SITL bridge is recorded with :class:`Recorder` into
an MCAP file with JSON messages and ``jsonschema`` schemas, so Foxglove plots every field. Log
time and publish time of a message are the *simulated* time in nanoseconds. Used as a context
manager, the recorder closes the file properly on exceptions and on ``KeyboardInterrupt``;
:func:`read_recording` reads a file whose writer was killed up to its last flushed chunk.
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
