"""The companion's MAVLink link to PX4 (pymavlink): what it hears and what it sends.

Sent, each from PX4 v1.17's handling:

- SET_POSITION_TARGET_LOCAL_NED (``src/modules/mavlink/mavlink_receiver.cpp``): z position,
  yaw and x/y acceleration; the ignored fields become NaN in ``trajectory_setpoint``, and
  ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp`` then closes the z
  position/velocity loop and the yaw while the x/y acceleration (0: a level core) passes
  through ``_accelerationControl`` to the attitude set-point (NaN x/y position and velocity
  add nothing: ``ControlMath::addIfNotNanVector3f``).
- COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR (187): params 1-6 = Actuator Set 1-6 in [-1, 1], NaN
  leaves one unchanged, param 7 = 0, the first set
  (``src/lib/mixer_module/functions/FunctionActuatorSet.hpp``); the commander acknowledges it.
- COMMAND_LONG MAV_CMD_DO_SET_MODE (176) with PX4's OFFBOARD main mode (6).
- COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (511): the estimate at the loop's rate.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from tiltquad_px4.companion.connection import Endpoint  # noqa: E402
from tiltquad_px4.companion.safety import Px4Status  # noqa: E402
from tiltquad_px4.errors import UserError  # noqa: E402

__all__ = ["ESTIMATE_MESSAGES", "Estimate", "Px4Link", "Px4Tracker", "PX4_MAIN_OFFBOARD",
           "SETPOINT_TYPE_MASK"]

#: PX4 custom main mode OFFBOARD (``src/modules/commander/px4_custom_mode.h``)
PX4_MAIN_OFFBOARD = 6
#: POSITION_TARGET_TYPEMASK: ignore x, y, vx, vy, vz, az and yaw rate (use z, ax, ay, yaw)
SETPOINT_TYPE_MASK = 1 | 2 | 8 | 16 | 32 | 256 | 2048
#: the messages that make PX4's estimate
ESTIMATE_MESSAGES = ("LOCAL_POSITION_NED", "ATTITUDE")
_MAV_CMD_DO_SET_ACTUATOR = 187
#: PX4 custom main mode AUTO and its TAKEOFF sub mode (px4_custom_mode.h)
_PX4_MAIN_AUTO, _PX4_SUB_TAKEOFF = 4, 2
_MAV_CMD_DO_SET_MODE = 176
_MAV_AUTOPILOT_INVALID = 8
_MAV_COMP_ID_ONBOARD_COMPUTER = 191


@dataclass
class Estimate:
    """PX4's state estimate: NED position (m), velocity (m/s), Euler angles (rad)."""

    x: float = math.nan
    y: float = math.nan
    z: float = math.nan
    vx: float = math.nan
    vy: float = math.nan
    vz: float = math.nan
    roll: float = math.nan
    pitch: float = math.nan
    yaw: float = math.nan


class Px4Tracker:
    """PX4's state from the messages it sends (no I/O: feed it with :meth:`on_message`).

    The first autopilot heard is PX4; messages of other systems on the link are ignored."""

    def __init__(self) -> None:
        self.estimate = Estimate()
        self.system = self.component = None
        self.armed = self.offboard = self.airborne = self.taking_off = False
        self.t_heartbeat = self.t_position = self.t_attitude = None
        self.acks = 0

    def on_message(self, m, now: float) -> None:
        """Take one received message at ``now`` (s, monotonic)."""
        kind = m.get_type()
        e = self.estimate
        if self.system is not None and m.get_srcSystem() != self.system:
            return                                        # another vehicle on the link
        if kind == "HEARTBEAT":
            if m.autopilot == _MAV_AUTOPILOT_INVALID:
                return                                    # a ground station or a peer
            self.system, self.component = m.get_srcSystem(), m.get_srcComponent()
            self.armed = bool(m.base_mode & 128)
            main, sub = (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF
            self.offboard = bool(m.base_mode & 1) and main == PX4_MAIN_OFFBOARD
            self.taking_off = main == _PX4_MAIN_AUTO and sub == _PX4_SUB_TAKEOFF
            self.t_heartbeat = now
        elif kind == "LOCAL_POSITION_NED":
            e.x, e.y, e.z, e.vx, e.vy, e.vz = m.x, m.y, m.z, m.vx, m.vy, m.vz
            self.t_position = now
        elif kind == "ATTITUDE":
            e.roll, e.pitch, e.yaw = m.roll, m.pitch, m.yaw
            self.t_attitude = now
        elif kind == "EXTENDED_SYS_STATE":
            self.airborne = m.landed_state == 2            # MAV_LANDED_STATE_IN_AIR
        elif kind == "COMMAND_ACK" and m.command == _MAV_CMD_DO_SET_ACTUATOR:
            self.acks += 1

    def status(self, now: float) -> Px4Status:
        """The safety state machine's view at ``now``."""
        def age(t):
            return None if t is None else now - t

        est = None if self.t_position is None or self.t_attitude is None else \
            max(age(self.t_position), age(self.t_attitude))
        # PX4 reports "in air" from the start of its take-off climb: airborne once it is done
        return Px4Status(age(self.t_heartbeat), est, self.armed, self.offboard,
                         self.airborne and not self.taking_off)


class Px4Link:
    """A pymavlink connection to PX4; sends are thread-safe (motion capture sends too)."""

    def __init__(self, endpoint: Endpoint, system_id: int = 1,
                 component_id: int = _MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        from pymavlink import mavutil

        try:
            kw = {"baud": endpoint.baud} if endpoint.kind == "serial" else {}
            self.conn = mavutil.mavlink_connection(
                endpoint.device, source_system=system_id, source_component=component_id,
                autoreconnect=True, **kw)
        except (OSError, ValueError) as exc:
            raise UserError(f"--connect {endpoint.url}: {exc}") from None
        self.mav = self.conn.mav
        self.lock = threading.Lock()
        self.target = (1, 1)
        self.t0 = time.monotonic()
        self.sends = 0
        self.send_s = 0.0             #: wall time spent in sends, s

    def receive(self) -> list:
        """Every message waiting now (non-blocking)."""
        out = []
        while True:
            try:
                m = self.conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                return out
            if m is None:
                return out
            if m.get_type() != "BAD_DATA":
                out.append(m)

    def _send(self, fn, *args) -> None:
        with self.lock:
            t0 = time.perf_counter()
            try:
                fn(*args)
                self.sends += 1
            except (OSError, ConnectionError):
                pass                                       # link down: PX4 must cope
            self.send_s += time.perf_counter() - t0

    def setpoint(self, z: float, yaw: float, ax: float, ay: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: z position, yaw, x/y acceleration (NED)."""
        ms = int((time.monotonic() - self.t0) * 1000) & 0xFFFFFFFF
        self._send(self.mav.set_position_target_local_ned_send, ms, *self.target, 1,
                   SETPOINT_TYPE_MASK, 0.0, 0.0, z, 0.0, 0.0, 0.0, ax, ay, 0.0, yaw, 0.0)

    def actuators(self, values: list[float]) -> None:
        """DO_SET_ACTUATOR: ``values`` on Actuator Set 1.. (up to 6; the rest left as is)."""
        p = [float(v) for v in values[:6]] + [math.nan] * (6 - min(6, len(values)))
        self._send(self.mav.command_long_send, *self.target, _MAV_CMD_DO_SET_ACTUATOR, 0,
                   *p, 0.0)

    def heartbeat(self) -> None:
        """HEARTBEAT of an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, no autopilot), so
        that PX4 knows the companion's address on a link where it talks first."""
        self._send(self.mav.heartbeat_send, 18, _MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def request_streams(self, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511) for LOCAL_POSITION_NED and ATTITUDE at
        ``rate_hz`` and EXTENDED_SYS_STATE at 5 Hz (PX4's ``mavlink_receiver.cpp`` sets the
        stream rate of the link the command came on)."""
        for msg_id, hz in ((32, rate_hz), (30, rate_hz), (245, 5.0)):
            self._send(self.mav.command_long_send, *self.target, 511, 0, float(msg_id),
                       1e6 / hz, 0.0, 0.0, 0.0, 0.0, 0.0)

    def request_offboard(self) -> None:
        """DO_SET_MODE: PX4's OFFBOARD (custom main mode 6)."""
        self._send(self.mav.command_long_send, *self.target, _MAV_CMD_DO_SET_MODE, 0,
                   1.0, float(PX4_MAIN_OFFBOARD), 0.0, 0.0, 0.0, 0.0, 0.0)

    def odometry(self, fields: dict) -> None:
        """ODOMETRY with pymavlink's ``odometry_send`` keyword arguments (motion capture)."""
        self._send(lambda: self.mav.odometry_send(**fields))

    def close(self) -> None:
        with self.lock:
            self.conn.close()
