"""Fly a scripted manoeuvre through PX4's MAVLink API link (``sitl run``).

The plan (:func:`fly`) is the same for both clients:

1. wait until the autopilot reports a healthy estimate (SYS_STATUS pre-arm/GPS bits, a home
   position), 2. set MIS_TAKEOFF_ALT and arm, 3. take off (MAV_CMD_NAV_TAKEOFF) and wait for the
   altitude, 4. hover in hold, 5. stream offboard attitude setpoints (SET_ATTITUDE_TARGET),
   switch to OFFBOARD and fly the manoeuvre's attitude steps while the script holds the altitude
   through the thrust setpoint, 6. back to hold, land, wait until disarmed.

Every phase is timed on the autopilot's *simulated* clock (``time_boot_ms`` of its telemetry), so
it does not matter how fast lockstep runs; wall-clock limits only guard against a dead link.

Clients: :class:`PymavlinkClient` (pymavlink, always available) and
:class:`sitl_bridge.flight_mavsdk.MavsdkClient` (MAVSDK-Python's gRPC API, package
``mavsdk-grpc``).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sitl_bridge.maneuvers import Maneuver

__all__ = ["HOLD_KV", "HOLD_TILT_MAX", "LANDED_ON_GROUND", "PX4_MODES", "PX4_MODE_HOLD",
           "PX4_MODE_OFFBOARD", "FlightError", "FlightReport", "FlightState",
           "PymavlinkClient", "fly", "hold_tilt"]

os.environ.setdefault("MAVLINK20", "1")

#: PX4 custom modes (main << 16 | sub << 24)
PX4_MODE_HOLD = (4, 3)
PX4_MODE_OFFBOARD = (6, 0)
#: PX4 (main mode, sub mode) -> the names the script uses
PX4_MODES = {(4, 2): "takeoff", (4, 3): "hold", (4, 6): "land", (6, 0): "offboard"}
#: MAV_LANDED_STATE
LANDED_ON_GROUND = 1


class FlightError(RuntimeError):
    """The scripted flight could not be completed (the message says which phase)."""


@dataclass
class FlightState:
    """What the script knows of the vehicle (from telemetry)."""

    sim_time_s: float = 0.0
    armed: bool = False
    landed_state: int = 0
    relative_alt_m: float = 0.0    # above PX4's home (v1.17 may move home in flight)
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0            # PX4's local z (NED)
    down_at_arming_m: float | None = None
    vz_m_s: float = 0.0
    vn_m_s: float = 0.0            # PX4's local velocity north / east
    ve_m_s: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    healthy: bool = False
    home: bool = False
    mode: str = ""                 # PX4 flight mode: takeoff, hold, offboard, land, other
    messages: list[str] = field(default_factory=list)

    @property
    def height_m(self) -> float:
        """Height above the arming point from PX4's local position: the script's altitude.

        Not the altitude above home: PX4 v1.17 corrects its home altitude after take-off
        against the GPS altitude, which moves home (and ``relative_alt_m``) in flight, while
        PX4's altitude control holds the local z.
        """
        z0 = self.down_at_arming_m if self.down_at_arming_m is not None else 0.0
        return z0 - self.down_m


@dataclass
class FlightReport:
    """What happened in the flight (simulated times in s, angles in deg, distances in m)."""

    maneuver: str
    client: str
    phases: dict[str, float] = field(default_factory=dict)
    hover_altitude_error_max_m: float | None = None
    hover_horizontal_drift_max_m: float | None = None
    hover_home_shift_max_m: float | None = None   # |altitude above home - local height|
    offboard_excursion_max_m: float | None = None  # from where the offboard steps began
    yaw_tracking: list[dict] = field(default_factory=list)
    landed: bool = False
    messages: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


class PymavlinkClient:
    """PX4's API link through pymavlink (COMMAND_LONG, PARAM_SET, SET_ATTITUDE_TARGET).

    Parameters
    ----------
    url : str
        pymavlink connection string, e.g. ``udpin:127.0.0.1:14540`` (PX4 instance 0 sends its
        API link there).
    system_id : int
        PX4's MAV_SYS_ID (instance + 1).
    """

    name = "pymavlink"

    def __init__(self, url: str = "udpin:127.0.0.1:14540", system_id: int = 1) -> None:
        from pymavlink import mavutil

        self._mavutil = mavutil
        self.conn = mavutil.mavlink_connection(url, source_system=245, source_component=190)
        self.system_id = system_id
        self.state = FlightState()
        self._acks: dict[int, int] = {}
        self._params: dict[str, float] = {}
        self._hb_sim = -1.0
        self._hb_wall = 0.0

    # -- telemetry ----------------------------------------------------------------------------
    def _heartbeat(self) -> None:
        """A GCS HEARTBEAT every 0.5 s of simulated time (and 1 s of wall time): PX4 counts
        its datalink on them (COM_DL_LOSS_T runs on simulated time, so at 10x real time a
        1 Hz wall-clock heartbeat would look like a lost link)."""
        now = time.monotonic()
        if self.state.sim_time_s - self._hb_sim >= 0.5 or now - self._hb_wall >= 1.0:
            self._hb_sim, self._hb_wall = self.state.sim_time_s, now
            self.conn.mav.heartbeat_send(self._mavutil.mavlink.MAV_TYPE_GCS,
                                         self._mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def pump(self, timeout_s: float = 0.05) -> None:
        """Read the messages that arrive within ``timeout_s`` (wall) and update the state."""
        self._heartbeat()
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.conn.recv_match(blocking=True, timeout=max(0.0, deadline - time.monotonic()))
            if m is None:
                return
            self._update(m)
            if time.monotonic() >= deadline:
                return

    def _update(self, m) -> None:
        if m.get_srcSystem() != self.system_id:
            return
        s = self.state
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.autopilot != 12:
                return
            s.armed = bool(m.base_mode & 128)
            main, sub = (m.custom_mode >> 16) & 0xFF, (m.custom_mode >> 24) & 0xFF
            s.mode = PX4_MODES.get((main, sub), PX4_MODES.get((main, 0), "other"))
        elif kind == "ATTITUDE":
            s.sim_time_s = max(s.sim_time_s, m.time_boot_ms / 1000.0)
            s.roll, s.pitch, s.yaw = m.roll, m.pitch, m.yaw
        elif kind == "LOCAL_POSITION_NED":
            s.sim_time_s = max(s.sim_time_s, m.time_boot_ms / 1000.0)
            s.north_m, s.east_m, s.down_m = m.x, m.y, m.z
            s.vn_m_s, s.ve_m_s, s.vz_m_s = m.vx, m.vy, m.vz
        elif kind == "GLOBAL_POSITION_INT":
            s.relative_alt_m = m.relative_alt / 1000.0      # above home (PX4: set at arming)
        elif kind == "EXTENDED_SYS_STATE":
            s.landed_state = m.landed_state
        elif kind == "SYS_STATUS":
            gps = self._mavutil.mavlink.MAV_SYS_STATUS_SENSOR_GPS
            # a GPS only where PX4 has one (--no-gps flights on motion capture have none)
            need = (self._mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
                    | (gps & m.onboard_control_sensors_present))
            s.healthy = (m.onboard_control_sensors_health & need) == need
        elif kind == "HOME_POSITION":
            s.home = True
        elif kind == "STATUSTEXT":
            s.messages.append(m.text)
        elif kind == "COMMAND_ACK":
            self._acks[m.command] = m.result
        elif kind == "PARAM_VALUE":
            self._params[m.param_id] = m.param_value

    # -- commands -----------------------------------------------------------------------------
    def _exchange(self, send: Callable[[], None], answer: Callable[[], Any],
                  timeout_s: float = 1.0, tries: int = 3) -> Any:
        """``send()``, then read telemetry until ``answer()`` is not None (returned) or
        ``timeout_s`` passes; up to ``tries`` times.  None when PX4 never answered."""
        for _ in range(tries):
            send()
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self.pump(0.02)
                got = answer()
                if got is not None:
                    return got
        return None

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        """COMMAND_LONG, retried until PX4 acknowledges it; returns MAV_RESULT."""
        p = list(params) + [0.0] * (7 - len(params))

        def send() -> None:
            self._acks.pop(cmd, None)
            self.conn.mav.command_long_send(self.system_id, 1, cmd, 0, *p)

        result = self._exchange(send, lambda: self._acks.get(cmd), timeout_s / 3)
        if result is None:
            raise FlightError(f"no COMMAND_ACK for command {cmd}")
        return result

    def connect(self, timeout_s: float, alive: Callable[[], bool] | None = None) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if alive is not None and not alive():
                raise FlightError("PX4 exited before its API link came up")
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.get_srcSystem() == self.system_id and m.autopilot == 12:
                self._update(m)
                return
        raise FlightError(f"no PX4 HEARTBEAT on the API link within {timeout_s:g} s")

    def set_param(self, name: str, value: float) -> None:
        confirmed = self._exchange(
            lambda: self.conn.mav.param_set_send(self.system_id, 1, name.encode(), float(value),
                                                 self._mavutil.mavlink.MAV_PARAM_TYPE_REAL32),
            lambda: True if abs(self._params.get(name, math.nan) - value) < 1e-4 else None)
        if confirmed is None:
            raise FlightError(f"PX4 did not confirm parameter {name} = {value}")

    def set_param_int(self, name: str, value: int) -> bool:
        """An INT32 parameter, PX4's bytewise encoding (the int's bytes in the float field)."""
        import struct

        as_float = struct.unpack("<f", struct.pack("<i", int(value)))[0]

        def send() -> None:
            self._params.pop(name, None)
            self.conn.mav.param_set_send(self.system_id, 1, name.encode(), as_float,
                                         self._mavutil.mavlink.MAV_PARAM_TYPE_INT32)

        def answer() -> bool | None:
            got = self._params.get(name)
            if got is None:
                return None
            return struct.pack("<f", got) == struct.pack("<f", as_float) or got == value

        return bool(self._exchange(send, answer))

    def get_param(self, name: str) -> float | None:
        return self._exchange(
            lambda: self.conn.mav.param_request_read_send(self.system_id, 1, name.encode(), -1),
            lambda: self._params.get(name))

    def arm(self) -> bool:
        return self.command(400, 1.0) == 0

    def takeoff(self, altitude_m: float) -> bool:
        return self.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0

    def land(self) -> bool:
        return self.command(21, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0

    def set_mode(self, main: int, sub: int) -> bool:
        return self.command(176, 1, main, sub) == 0

    def start_offboard(self) -> bool:
        return self.set_mode(*PX4_MODE_OFFBOARD)

    def stop_offboard(self) -> bool:
        return self.set_mode(*PX4_MODE_HOLD)

    def set_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        """Offboard attitude setpoint (rad) with a normalised thrust 0..1."""
        from tiltquad_px4.model.rotations import quaternion_from_euler

        q = [float(x) for x in quaternion_from_euler(roll, pitch, yaw)]
        self.conn.mav.set_attitude_target_send(int(self.state.sim_time_s * 1000),
                                               self.system_id, 1, 0b00000111, q, 0, 0, 0,
                                               float(thrust))

    def close(self) -> None:
        self.conn.close()


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class _Watch:
    """The flight's guards: the wall-clock end, and whether PX4 and the bridge still run."""

    client: Any
    wall_end: float
    wall_timeout_s: float
    alive: Callable[[], bool] | None = None

    def pump(self, what: str, timeout_s: float = 0.02) -> None:
        """Check the guards (FlightError naming phase ``what``), then read telemetry."""
        if time.monotonic() > self.wall_end:
            raise FlightError(f"{what}: wall-clock limit of {self.wall_timeout_s:g} s reached")
        if self.alive is not None and not self.alive():
            raise FlightError(f"{what}: PX4 or the bridge exited")
        self.client.pump(timeout_s)

    def wait(self, pred: Callable[[], bool], sim_s: float, what: str) -> None:
        """Pump until ``pred()``; FlightError after ``sim_s`` of simulated time."""
        s = self.client.state
        t_end = s.sim_time_s + sim_s
        while not pred():
            if s.sim_time_s > t_end:
                raise FlightError(f"{what}: not within {sim_s:g} s of simulated time "
                                  f"(last messages: {'; '.join(s.messages[-3:]) or 'none'})")
            self.pump(what)


def fly(client, maneuver: Maneuver, *, progress: Callable[[str], None] | None = None,
        wall_timeout_s: float = 600.0, alive: Callable[[], bool] | None = None,
        phase: Callable | None = None) -> FlightReport:
    """Fly ``maneuver`` with ``client``; returns the report (raises FlightError on failure).

    ``alive`` (optional) is polled whenever telemetry is read: False (PX4 or the bridge
    died) fails at once, as does the wall-clock limit ``wall_timeout_s``. ``phase``
    (optional, e.g. :class:`sitl_bridge.translation.TranslationPhase`) is flown instead of
    the attitude steps, as ``phase(watch, report, progress)``.
    """
    say = progress or (lambda m: None)
    rep = FlightReport(maneuver.name, client.name)
    w = _Watch(client, time.monotonic() + wall_timeout_s, wall_timeout_s, alive)
    hover_thrust = _arm(w, maneuver, rep, say)
    _take_off(w, maneuver, rep, say)
    _hover(w, maneuver, rep, say)
    if phase is not None:
        phase(w, rep, say)
    elif maneuver.steps:
        _offboard_steps(w, maneuver, hover_thrust, rep, say)
    say("landing")
    if not client.land():
        raise FlightError("land refused")
    s = client.state
    rep.phases["land"] = s.sim_time_s
    w.wait(lambda: not s.armed, 60.0, "landing and disarm")
    rep.phases["disarmed"] = s.sim_time_s
    rep.landed = True
    rep.messages = list(s.messages)
    say(f"landed and disarmed at simulated t = {s.sim_time_s:.1f} s")
    return rep


def _arm(w: _Watch, maneuver: Maneuver, rep: FlightReport, say) -> float:
    """Wait for a healthy estimate and a home, set the take-off altitude, arm; returns
    PX4's hover thrust (MPC_THR_HOVER, 0.5 if unknown)."""
    client, s = w.client, w.client.state
    say("waiting for a healthy estimate and a home position")
    w.wait(lambda: s.healthy and s.home, 120.0, "healthy estimate")
    rep.phases["healthy"] = s.sim_time_s
    hover_thrust = client.get_param("MPC_THR_HOVER") or 0.5
    client.set_param("MIS_TAKEOFF_ALT", maneuver.takeoff_alt_m)
    say(f"arming (simulated t = {s.sim_time_s:.1f} s)")
    for _ in range(5):
        if client.arm():
            break
        w.pump("arming", 0.5)
    else:
        raise FlightError(f"arming refused: {'; '.join(s.messages[-3:])}")
    rep.phases["armed"] = s.sim_time_s
    s.down_at_arming_m = s.down_m
    return hover_thrust


def _take_off(w: _Watch, maneuver: Maneuver, rep: FlightReport, say) -> None:
    s = w.client.state
    if not w.client.takeoff(maneuver.takeoff_alt_m):
        raise FlightError("take-off refused")
    say(f"taking off to {maneuver.takeoff_alt_m:g} m")
    t_cmd = s.sim_time_s
    # done when within 0.15 m of the altitude above home; PX4 may switch to hold below it
    # and climb the rest slowly (hover thrust still being estimated): accept hold after 15 s
    w.wait(lambda: abs(s.height_m - maneuver.takeoff_alt_m) < 0.15
           or (s.mode == "hold" and s.sim_time_s - t_cmd > 15.0), 40.0, "take-off")
    w.wait(lambda: abs(s.vz_m_s) < 0.2, 10.0, "settling after take-off")
    rep.phases["takeoff_done"] = s.sim_time_s


def _hover(w: _Watch, maneuver: Maneuver, rep: FlightReport, say) -> None:
    """Hover in hold for the manoeuvre's hover time, noting the altitude error, the drift
    and how far PX4 moved its home altitude."""
    s = w.client.state
    t0 = s.sim_time_s
    n0, e0 = s.north_m, s.east_m
    alt_err = drift = home_shift = 0.0
    say(f"hovering {maneuver.hover_s:g} s")
    while s.sim_time_s - t0 < maneuver.hover_s:
        w.pump("hover")
        if s.sim_time_s - t0 > 1.0:           # PX4 finishes the take-off manoeuvre first
            alt_err = max(alt_err, abs(s.height_m - maneuver.takeoff_alt_m))
            home_shift = max(home_shift, abs(s.relative_alt_m - s.height_m))
            drift = max(drift, math.hypot(s.north_m - n0, s.east_m - e0))
    rep.hover_altitude_error_max_m = alt_err
    rep.hover_home_shift_max_m = home_shift
    if home_shift > 0.5:
        say(f"note: PX4 moved its home altitude by up to {home_shift:.2f} m after take-off "
            "(altitude above home and the local height disagree); the script uses the local "
            "height")
    rep.hover_horizontal_drift_max_m = drift
    rep.phases["hover_done"] = s.sim_time_s


#: the script's velocity hold in offboard (hold steps, settling): gain (1/s), tilt limit
HOLD_KV, HOLD_TILT_MAX = 0.5, math.radians(6.0)


def hold_tilt(vn: float, ve: float, yaw: float, g: float = 9.81) -> tuple[float, float]:
    """Roll and pitch [rad] that stop a vehicle moving at (vn, ve) m/s NED with heading
    ``yaw``: a = -HOLD_KV v, tilt = atan(a / g) in the heading's axes (roll right accelerates
    right, pitch up accelerates back), each at most HOLD_TILT_MAX.

    PX4 holds no position in attitude offboard.  Velocity only: the script sees PX4's
    telemetry late when lockstep runs many times faster than real time, and a position term
    then overshoots.
    """
    an, ae = -HOLD_KV * vn, -HOLD_KV * ve
    fwd = an * math.cos(yaw) + ae * math.sin(yaw)
    right = -an * math.sin(yaw) + ae * math.cos(yaw)
    lim = HOLD_TILT_MAX
    return (max(-lim, min(lim, math.atan2(right, g))),
            max(-lim, min(lim, -math.atan2(fwd, g))))


class _AltitudeHold:
    """The script's altitude hold through the thrust set-point in attitude offboard: PID on
    the local height, scaled by the hover thrust and the tilt."""

    def __init__(self, state: FlightState, alt_ref_m: float, hover_thrust: float) -> None:
        self.s = state
        self.alt_ref_m = alt_ref_m
        self.hover_thrust = hover_thrust
        self.integ = 0.0
        self.last_t = state.sim_time_s

    def thrust(self, roll: float, pitch: float) -> float:
        s = self.s
        dt = max(0.0, min(s.sim_time_s - self.last_t, 0.1))
        self.last_t = s.sim_time_s
        err = self.alt_ref_m - s.height_m
        self.integ = max(-2.0, min(2.0, self.integ + err * dt))
        acc = 2.0 * err - 2.5 * (-s.vz_m_s) + 0.6 * self.integ         # m/s^2 up
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        return max(0.05, min(0.95, self.hover_thrust * (1.0 + acc / 9.81) / tilt))


def _offboard_steps(w: _Watch, maneuver: Maneuver, hover_thrust: float, rep: FlightReport,
                    say) -> None:
    client, s = w.client, w.client.state
    yaw0 = s.yaw
    n0, e0 = s.north_m, s.east_m          # where the steps begin (the excursion's origin)
    hold = _AltitudeHold(s, maneuver.takeoff_alt_m, hover_thrust)
    excursion = 0.0

    def fly_for(duration_s: float, roll: float, pitch: float, yaw: float, brake: bool) -> None:
        """Stream one set-point (``brake``: roll/pitch from :func:`hold_tilt`) for
        ``duration_s`` simulated seconds, noting how far the vehicle goes."""
        nonlocal excursion
        t_start = s.sim_time_s
        while s.sim_time_s - t_start < duration_s:
            if brake:
                roll, pitch = hold_tilt(s.vn_m_s, s.ve_m_s, yaw)
            client.set_attitude(roll, pitch, yaw, hold.thrust(roll, pitch))
            w.pump("offboard")
            excursion = max(excursion, math.hypot(s.north_m - n0, s.east_m - e0))

    _start_offboard(w, lambda: client.set_attitude(0.0, 0.0, yaw0, hold.thrust(0.0, 0.0)), say)
    rep.phases["offboard"] = s.sim_time_s
    say("offboard attitude steps")
    for i, step in enumerate(maneuver.steps):
        y = _wrap(yaw0 + math.radians(step.yaw_deg))
        fly_for(step.duration_s, math.radians(step.roll_deg), math.radians(step.pitch_deg), y,
                step.hold)
        rep.yaw_tracking.append({"step": i, "yaw_ref_deg": math.degrees(y),
                                 "yaw_end_deg": math.degrees(s.yaw),
                                 "yaw_error_end_deg": abs(math.degrees(_wrap(s.yaw - y))),
                                 "roll_end_deg": math.degrees(s.roll),
                                 "pitch_end_deg": math.degrees(s.pitch)})
    fly_for(maneuver.settle_s, 0.0, 0.0, _wrap(yaw0 + math.radians(maneuver.steps[-1].yaw_deg)),
            True)
    rep.offboard_excursion_max_m = excursion
    if not client.stop_offboard():
        raise FlightError("leaving OFFBOARD refused")
    rep.phases["offboard_done"] = s.sim_time_s


def _start_offboard(w: _Watch, send_level: Callable[[], None], say) -> None:
    """Exempt offboard from the RC-loss failsafe, stream set-points, switch to OFFBOARD."""
    client = w.client
    # without RC, PX4 treats OFFBOARD as "no manual control" (v1.13 then stays in hold):
    # COM_RCL_EXCEPT bit 2 exempts offboard from the RC-loss failsafe
    if not client.set_param_int("COM_RCL_EXCEPT", 4):
        say("note: COM_RCL_EXCEPT not confirmed (PX4 may refuse OFFBOARD without RC)")
    for _ in range(10):                      # PX4 needs setpoints before OFFBOARD
        send_level()
        w.pump("offboard set-points")
    if not client.start_offboard():
        raise FlightError(f"OFFBOARD refused: {'; '.join(client.state.messages[-3:])}")
