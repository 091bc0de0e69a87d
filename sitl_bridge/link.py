"""MAVLink 2 framing of the PX4 simulator link (PX4's SimulatorMavlink.cpp), via pymavlink.

One :class:`MavlinkLink` per connection: it packs the messages a simulator sends (HIL_SENSOR,
HIL_GPS, HIL_STATE_QUATERNION, HEARTBEAT, COMMAND_ACK) and parses what arrives, keeping only
well-formed messages from the expected system.  Everything else -- random bytes, bad CRCs,
unknown message ids, messages from other system ids -- is dropped and counted in
:class:`LinkCounters`, never raised.

pymavlink computes the CRC with ``fastcrc`` when it is installed (a dependency of this
project); the pure-Python fallback is several times slower.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["ACCEL_FIELDS", "BARO_FIELDS", "CMD_SET_MESSAGE_INTERVAL",
           "DIFF_PRESSURE_FIELDS", "GYRO_FIELDS", "MAG_FIELDS", "MODE_ARMED",
           "MSG_COMMAND_LONG", "MSG_HEARTBEAT", "MSG_HIL_ACTUATOR_CONTROLS",
           "MSG_HIL_GPS", "MSG_HIL_SENSOR", "MSG_HIL_STATE_QUATERNION", "RESET_FIELDS",
           "LinkCounters", "MavlinkLink", "mavlink2"]

#: HIL_SENSOR ``fields_updated`` groups that PX4 tests as ``(flags & G) == G``
ACCEL_FIELDS = 1 | 2 | 4
GYRO_FIELDS = 8 | 16 | 32
MAG_FIELDS = 64 | 128 | 256
BARO_FIELDS = 512 | 2048 | 4096          # abs_pressure, pressure_alt, temperature
DIFF_PRESSURE_FIELDS = 1024
RESET_FIELDS = 1 << 31

#: MAVLink ids used on the link
MSG_HEARTBEAT = 0
MSG_COMMAND_LONG = 76
MSG_HIL_ACTUATOR_CONTROLS = 93
MSG_HIL_SENSOR = 107
MSG_HIL_GPS = 113
MSG_HIL_STATE_QUATERNION = 115
CMD_SET_MESSAGE_INTERVAL = 511

#: MAV_MODE_FLAG_SAFETY_ARMED
MODE_ARMED = 128


@dataclass
class LinkCounters:
    """What arrived on the link, by kind (all counts of messages or bad-data events)."""

    accepted: int = 0
    bad_data: int = 0          # bad prefix, bad CRC, truncated frames: pymavlink BAD_DATA events
    bad_bytes: int = 0         # bytes in those events
    unknown: int = 0           # well-framed messages of ids outside the common dialect
    other_system: int = 0      # well-formed messages from another system id
    unhandled: int = 0         # well-formed messages from PX4 the simulator does not use

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return asdict(self)

    @property
    def ignored(self) -> int:
        """Everything that was dropped."""
        return self.bad_data + self.unknown + self.other_system + self.unhandled


class MavlinkLink:
    """Packs and parses MAVLink 2 for one simulator <-> autopilot connection.

    Parameters
    ----------
    system_id, component_id : int
        Our own ids (the simulator's; PX4 ignores them).
    peer_system_id : int or None
        Accept only messages from this system id (PX4: MAV_SYS_ID = instance + 1); ``None``
        accepts the first system that sends a valid message and then only that one.
    """

    def __init__(self, system_id: int = 1, component_id: int = 200,
                 peer_system_id: int | None = None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.peer_system_id = peer_system_id
        self.counters = LinkCounters()
        # the two messages of every sensor period: built once, refilled and packed each time
        self._sensor = mavlink2.MAVLink_hil_sensor_message(0, *([0.0] * 13), 0, 0)
        self._state = mavlink2.MAVLink_hil_state_quaternion_message(
            0, [1.0, 0.0, 0.0, 0.0], *([0.0] * 3), *([0] * 3), *([0] * 4), 0, *([0] * 3))

    # -- receiving ----------------------------------------------------------------------------
    def feed(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """Parse received bytes; return the accepted messages in order (others are counted)."""
        out = []
        mav = self.mav
        m = mav.parse_char(data)       # parse_buffer, without its last call on an empty buffer
        if m is None:
            return out
        msgs = [m]
        while mav.buf_len():
            m = mav.parse_char(b"")
            if m is None:
                break
            msgs.append(m)
        c = self.counters
        for m in msgs:
            if type(m) is mavlink2.MAVLink_unknown:   # well framed, id not in the dialect
                c.unknown += 1
                continue
            if m.get_msgId() < 0:                      # MAVLink_bad_data
                c.bad_data += 1
                c.bad_bytes += len(m.get_msgbuf() or b"")
                continue
            sysid = m.get_srcSystem()
            if self.peer_system_id is None:
                self.peer_system_id = sysid
            elif sysid != self.peer_system_id:
                c.other_system += 1
                continue
            c.accepted += 1
            out.append(m)
        return out

    # -- sending ------------------------------------------------------------------------------
    def _pack(self, m) -> bytes:
        """The frame of ``m`` with the next sequence number (as pymavlink's ``send`` counts)."""
        mav = self.mav
        buf = m.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return buf

    def heartbeat(self) -> bytes:
        """Our HEARTBEAT (type generic, autopilot invalid: a simulator, not an autopilot)."""
        return self._pack(self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE))

    def command_ack(self, command: int, result: int) -> bytes:
        """COMMAND_ACK for a COMMAND_LONG (result: MAV_RESULT)."""
        target = self.peer_system_id or 0
        return self._pack(self.mav.command_ack_encode(command, result, 0, 0, target, 0))

    def hil_sensor(self, time_usec: int, accel, gyro, mag, abs_pressure_hpa: float,
                   pressure_alt_m: float, temperature_c: float, fields_updated: int,
                   sensor_id: int = 0) -> bytes:
        """HIL_SENSOR (107): SI units, body FRD, pressure in hPa (section 2.1)."""
        m = self._sensor
        m.time_usec = int(time_usec)
        m.xacc, m.yacc, m.zacc = _floats3(accel)
        m.xgyro, m.ygyro, m.zgyro = _floats3(gyro)
        m.xmag, m.ymag, m.zmag = _floats3(mag)
        m.abs_pressure = float(abs_pressure_hpa)
        m.pressure_alt = float(pressure_alt_m)
        m.temperature = float(temperature_c)
        m.fields_updated = int(fields_updated)
        m.id = int(sensor_id)
        return self._pack(m)

    def hil_gps(self, time_usec: int, fix_type: int, lat_deg: float, lon_deg: float,
                alt_m: float, eph_m: float, epv_m: float, vel_ned, satellites: int = 10,
                gps_id: int = 0) -> bytes:
        """HIL_GPS (113): degE7, mm, eph/epv in cm (as PX4 reads them), cm/s NED (section 2.2)."""
        vn, ve, vd = (float(v) for v in vel_ned)
        ground = math.hypot(vn, ve)
        cog = (math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0 if ground > 0.1 else 65535
        return self._pack(self.mav.hil_gps_encode(
            int(time_usec), int(fix_type), int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)),
            int(round(alt_m * 1000.0)), _u16(eph_m * 100.0), _u16(epv_m * 100.0),
            _u16(ground * 100.0), _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0),
            int(cog) if cog != 65535 else 65535, int(satellites), int(gps_id), 0))

    def hil_state_quaternion(self, time_usec: int, quaternion, rates, lat_deg: float,
                             lon_deg: float, alt_m: float, vel_ned, accel_body) -> bytes:
        """HIL_STATE_QUATERNION (115): ground truth; accelerations in mG (section 2.3)."""
        vn, ve, vd = _floats3(vel_ned)
        k = 1000.0 / 9.80665
        ax, ay, az = _floats3(accel_body)
        m = self._state
        m.time_usec = int(time_usec)
        m.attitude_quaternion = (quaternion.tolist() if hasattr(quaternion, "tolist")
                                 else list(quaternion))
        m.rollspeed, m.pitchspeed, m.yawspeed = _floats3(rates)
        m.lat, m.lon = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        m.alt = int(round(alt_m * 1000.0))
        m.vx, m.vy, m.vz = _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0)
        m.ind_airspeed = _u16(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
        m.true_airspeed = 0
        m.xacc, m.yacc, m.zacc = _i16(ax * k), _i16(ay * k), _i16(az * k)
        return self._pack(m)


def _floats3(v) -> tuple[float, float, float]:
    """Three Python floats from a (3,) array or sequence (array indexing is slow per item)."""
    if type(v) is tuple:                  # already numbers (struct.pack takes ints too)
        return v
    x, y, z = v.tolist() if hasattr(v, "tolist") else v
    return float(x), float(y), float(z)


def _u16(v: float) -> int:
    r = round(v)
    return 0 if r < 0 else 65534 if r > 65534 else r


def _i16(v: float) -> int:
    r = round(v)
    return -32767 if r < -32767 else 32767 if r > 32767 else r
