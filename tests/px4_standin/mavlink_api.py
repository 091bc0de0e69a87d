"""PX4's MAVLink UDP links of the stand-in (API 14580+i -> 14540+i, GCS 18570+i -> 14550) --
TEST STAND-IN.  Binds 127.0.0.1 only.

Enough of PX4's side for MAVSDK and pymavlink scripts: HEARTBEAT with PX4 custom modes,
SYS_STATUS health bits, ATTITUDE(_QUATERNION), LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
EXTENDED_SYS_STATE, HOME_POSITION, GPS_RAW_INT, STATUSTEXT; COMMAND_LONG/INT arm (400),
take-off (22), land (21), set mode (176), message requests (511, 512, 520) with COMMAND_ACK;
PARAM_* for a few parameters; SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED for
offboard; MAV_CMD_DO_SET_ACTUATOR (Actuator Set outputs 301-306).
"""

from __future__ import annotations

import math
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

M = mavlink2
#: SYS_STATUS sensor bits the stand-in reports (gyro, accel, mag, abs pressure, GPS, rate/att/
#: yaw/z/xy control, motor outputs, AHRS, pre-arm check)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
           | M.MAV_SYS_STATUS_PREARM_CHECK)


class UdpLink:
    """One PX4 MAVLink UDP link: bound locally, sending to a remote port (or the last sender)."""

    def __init__(self, local_port: int, remote_port: int, system_id: int,
                 host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, local_port))
        self.sock.setblocking(False)
        self.remote = (host, remote_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True

    def send(self, msg) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.remote)
        except OSError:
            pass                              # nobody listening yet: UDP, like PX4

    def receive(self) -> list:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, OSError):
                return out
            self.remote = addr                 # PX4 answers whoever talks to it
            out.extend(m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0)

    def close(self) -> None:
        self.sock.close()


class Telemetry:
    """Periodic telemetry and command handling on the UDP links."""

    def __init__(self, autopilot, links: list[UdpLink], system_id: int) -> None:
        self.ap = autopilot
        self.links = links
        self.system_id = system_id
        self.next = {}
        self.last_wall_heartbeat = 0.0
        self.boot_ms = 0
        self._said = 0
        self.param_types: dict[str, int] = {}

    def _due(self, key: str, t: float, period: float) -> bool:
        n = self.next.get(key, 0.0)
        if t + 1e-9 >= n:
            self.next[key] = max(n + period, t)
            return True
        return False

    def _send_all(self, msg) -> None:
        for link in self.links:
            link.send(msg)

    def heartbeat(self):
        ap = self.ap
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        state = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                           ap.custom_mode, state, 3)

    def tick(self, t: float) -> None:
        """Send what is due at simulated time ``t`` (and a heartbeat at least 1 Hz wall)."""
        ap = self.ap
        self.boot_ms = int(t * 1000)
        ms = self.boot_ms
        now = time.monotonic()
        if self._due("hb", t, 1.0) or now - self.last_wall_heartbeat > 1.0:
            self.last_wall_heartbeat = now
            self._send_all(self.heartbeat())
        while self._said < len(ap.messages):
            text = ap.messages[self._said][:50]
            self._said += 1
            self._send_all(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, text.encode()))
        est = ap.est
        if self._due("sys", t, 1.0):
            health = SENSORS if ap.ready() else SENSORS & ~(M.MAV_SYS_STATUS_PREARM_CHECK
                                                           | M.MAV_SYS_STATUS_SENSOR_GPS)
            if ap.sensors_stale:
                health &= ~(M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_AHRS)
            self._send_all(M.MAVLink_sys_status_message(SENSORS, SENSORS, health, 100, 12600,
                                                        -1, 90, 0, 0, 0, 0, 0, 0))
        if self._due("att", t, 0.02):
            r, p, y = est.euler
            w = ap._rates
            self._send_all(M.MAVLink_attitude_message(ms, r, p, y, *w))
            q = est.q
            self._send_all(M.MAVLink_attitude_quaternion_message(ms, *q, *w, [0, 0, 0, 0]))
        if self._due("pos", t, 0.02):
            pos, vel = est.position, est.velocity
            self._send_all(M.MAVLink_local_position_ned_message(ms, *pos, *vel))
            if est.origin is not None:
                lat0, lon0, alt0 = est.origin              # global = origin + local
                lat = lat0 + math.degrees(pos[0] / 6378137.0)
                lon = lon0 + math.degrees(pos[1] / (6378137.0 * math.cos(math.radians(lat0))))
                hdg = int((math.degrees(est.euler[2]) % 360.0) * 100)
                self._send_all(M.MAVLink_global_position_int_message(
                    ms, int(lat * 1e7), int(lon * 1e7), int((alt0 - pos[2]) * 1000),
                    int((ap.home_z - pos[2]) * 1000), int(vel[0] * 100), int(vel[1] * 100),
                    int(vel[2] * 100), hdg))
        if self._due("ext", t, 0.2):
            self._send_all(M.MAVLink_extended_sys_state_message(0, ap.landed_state))
            fix = 3 if est.gps_ok_since is not None else 0
            lat0, lon0, alt0 = est.origin or (0.0, 0.0, 0.0)
            self._send_all(M.MAVLink_gps_raw_int_message(
                int(t * 1e6), fix, int(lat0 * 1e7), int(lon0 * 1e7), int(alt0 * 1000), 50, 80,
                0, 65535, 10))
        if ap.home_lla is not None and self._due("home", t, 1.0):
            self._send_all(self.home_position())

    def home_position(self):
        lat, lon, alt = self.ap.home_lla
        return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)

    def autopilot_version(self):
        return M.MAVLink_autopilot_version_message(
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
            0x010E0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)

    # -- commands -----------------------------------------------------------------------------
    def handle(self, link: UdpLink, m) -> None:
        ap = self.ap
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if getattr(m, "target_system", self.system_id) not in (0, self.system_id):
                return
            if kind == "COMMAND_INT":
                p = (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)
            else:
                p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            result = self._command(link, m.command, p)
            link.send(M.MAVLink_command_ack_message(m.command, result, 0, 0,
                                                    m.get_srcSystem(), m.get_srcComponent()))
        elif kind == "SET_ATTITUDE_TARGET":
            ap.set_attitude_target(m.q, m.thrust)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            ap.set_position_target(m)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
            self._param_value(link, name)
        elif kind == "PARAM_SET":
            name = m.param_id.rstrip("\x00")
            if name in ap.params.values:                # raw value: INT32 are bytewise
                ap.params.values[name] = float(m.param_value)
                self.param_types[name] = m.param_type
            self._param_value(link, name)
        elif kind == "PARAM_REQUEST_LIST":
            for name in ap.params.values:
                self._param_value(link, name)

    def _param_value(self, link: UdpLink, name: str) -> None:
        names = list(self.ap.params.values)
        if name not in self.ap.params.values:
            return
        link.send(M.MAVLink_param_value_message(
            name.encode(), float(self.ap.params.values[name]),
            self.param_types.get(name, M.MAV_PARAM_TYPE_REAL32),
            len(names), names.index(name)))

    def _command(self, link: UdpLink, cmd: int, p) -> int:
        ap = self.ap
        if cmd == M.MAV_CMD_DO_SET_ACTUATOR:      # NaN = leave; the commander acks it
            ap.set_actuators(list(p[:6]), int(p[6] + 0.5) if math.isfinite(p[6]) else -1)
            return M.MAV_RESULT_ACCEPTED
        p = [0.0 if isinstance(x, float) and math.isnan(x) and i < 4 else x
             for i, x in enumerate(p)]               # MAVSDK sends NaN for unused params
        ok, bad, unsup = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return ok if ap.arm(p[0] > 0.5, force=p[1] == 21196) else bad
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return ok if ap.takeoff(p[6]) else bad
        if cmd == M.MAV_CMD_NAV_LAND:
            return ok if ap.land() else bad
        if cmd == M.MAV_CMD_DO_SET_MODE:
            return ok if ap.set_mode(int(p[1]), int(p[2])) else bad
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return ok
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                link.send(self.autopilot_version())
                return ok
            if mid == M.MAVLINK_MSG_ID_HOME_POSITION and ap.home_lla is not None:
                link.send(self.home_position())
                return ok
            return unsup
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self.autopilot_version())
            return ok
        return unsup
