"""A minimal ULog writer (PX4's log format, definitions + data sections) -- TEST STAND-IN.

Writes the topics the log tools read (vehicle_attitude, vehicle_local_position,
vehicle_status, actuator_outputs) so that ``sitl run`` leaves a readable ``.ulg`` like PX4's.
"""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b"\x55\x4c\x6f\x67\x01\x12\x35"

TOPICS = {
    "vehicle_attitude": ("uint64_t timestamp;float[4] q;", "<Q4f"),
    "vehicle_local_position": ("uint64_t timestamp;float x;float y;float z;float vx;float vy;"
                               "float vz;float heading;", "<Q7f"),
    "vehicle_status": ("uint64_t timestamp;uint8_t arming_state;uint8_t nav_state;",
                       "<QBB"),
    "actuator_outputs": ("uint64_t timestamp;uint32_t noutputs;float[16] output;", "<QI16f"),
}


class ULogWriter:
    """Writes a ULog file incrementally (flushed on every call to :meth:`flush`)."""

    def __init__(self, path: str | Path, sys_name: str = "PX4 TEST STAND-IN",
                 params: dict | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self.f.write(MAGIC + b"\x01" + struct.pack("<Q", 0))
        self._msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        for name, (fmt, _) in TOPICS.items():
            self._msg(b"F", f"{name}:{fmt}".encode())
        self._info("char[{}] sys_name", sys_name)
        self._info("char[{}] ver_hw", "SITL")
        for k, v in (params or {}).items():
            key = f"float {k}".encode()
            self._msg(b"P", bytes([len(key)]) + key + struct.pack("<f", float(v)))
        self.ids = {}
        for i, name in enumerate(TOPICS):
            self.ids[name] = i
            self._msg(b"A", struct.pack("<BH", 0, i) + name.encode())

    def _msg(self, kind: bytes, payload: bytes) -> None:
        self.f.write(struct.pack("<HB", len(payload), kind[0]) + payload)

    def _info(self, key_fmt: str, value: str) -> None:
        v = value.encode()
        key = key_fmt.format(len(v)).encode()
        self._msg(b"I", bytes([len(key)]) + key + v)

    def write(self, topic: str, timestamp_us: int, *values) -> None:
        fmt = TOPICS[topic][1]
        self._msg(b"D", struct.pack("<H", self.ids[topic]) + struct.pack(fmt, timestamp_us,
                                                                         *values))

    def log(self, timestamp_us: int, text: str, level: int = 6) -> None:
        """A logged string (level 6 = info)."""
        self._msg(b"L", struct.pack("<BQ", ord("0") + level, timestamp_us) + text.encode())

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        if not self.f.closed:
            self.f.close()
