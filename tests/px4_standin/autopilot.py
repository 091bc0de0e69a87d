"""Commander, flight modes and outputs of the stand-in autopilot -- TEST STAND-IN.

Driven only by the simulator's messages: ``on_hil_sensor`` runs estimator, controllers and
commander at the sensor rate and returns the ``controls[]`` PX4 would send.  Modes follow
PX4's custom modes (AUTO.TAKEOFF / AUTO.LOITER / AUTO.LAND / OFFBOARD).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tests.px4_standin.control import FlightController
from tests.px4_standin.estimator import StandInEstimator
from tests.px4_standin.simlink import StaleDetector

EARTH_RADIUS_M = 6378137.0
#: PX4 custom main modes / AUTO sub modes
MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 3, 4, 6
SUB_TAKEOFF, SUB_LOITER, SUB_LAND = 2, 3, 6
MODES = {"takeoff": (MAIN_AUTO, SUB_TAKEOFF), "hold": (MAIN_AUTO, SUB_LOITER),
         "position": (MAIN_POSCTL, 0),
         "land": (MAIN_AUTO, SUB_LAND), "offboard": (MAIN_OFFBOARD, 0)}
#: MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


def read_output_functions(path: str | Path) -> dict[int, int]:
    """PWM_MAIN_FUNCn of an airframe file (channel 0-based -> function), as PX4 reads params."""
    funcs = {}
    for line in Path(path).read_text().splitlines():
        m = re.match(r"\s*param\s+(?:set-default|set)\s+(?:PWM_MAIN|HIL_ACT)_FUNC(\d+)\s+(\d+)",
                     line)
        if m:
            funcs[int(m[1]) - 1] = int(m[2])
    return funcs


@dataclass
class Setpoint:
    """Offboard set-point: SET_ATTITUDE_TARGET (``q``, ``thrust``) or
    SET_POSITION_TARGET_LOCAL_NED (``position``, ``acceleration``: NaN where ignored, and
    ``yaw``), as PX4's mavlink_receiver.cpp fills ``trajectory_setpoint``."""

    q: np.ndarray | None
    thrust: float
    time: float
    position: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    yaw: float = math.nan


@dataclass
class Params:
    """The few PX4 parameters the stand-in honours."""

    values: dict = field(default_factory=lambda: {
        "MIS_TAKEOFF_ALT": 2.5, "MPC_TKO_SPEED": 1.0, "MPC_LAND_SPEED": 0.7,
        "COM_DISARM_PRFLT": 10.0, "COM_OF_LOSS_T": 1.0, "MPC_THR_HOVER": 0.5,
        "MAV_SYS_ID": 1.0, "COM_RCL_EXCEPT": 0.0, "COM_OBL_RC_ACT": 0.0})


class StandInAutopilot:
    """Estimator + controllers + commander; outputs like PX4's pwm_out_sim."""

    def __init__(self, vehicle, functions: dict[int, int] | None, legacy: bool = False,
                 mixer_path: str | None = None) -> None:
        self.vehicle = vehicle
        self.est = StandInEstimator(vehicle)
        self.ctrl = FlightController(vehicle, *(() if mixer_path is None else (mixer_path,)))
        self.params = Params()
        self.params.values["MPC_THR_HOVER"] = round(self.ctrl.thrust_model.hover, 4)
        nm, ns = vehicle.n_motors, vehicle.n_servos
        if functions is None:       # default layout: motors 1.., servos after
            functions = {i: 101 + i for i in range(nm)}
            functions.update({nm + j: 201 + j for j in range(ns)})
        self.functions = functions
        self.legacy = legacy
        self.armed = False
        self.mode = "hold"
        self.landed = True
        self.t = 0.0
        self.last_t: float | None = None
        self.pos_sp = np.zeros(3)
        self.yaw_sp = 0.0
        self.takeoff_alt = None
        self.offboard_sp: Setpoint | None = None
        #: Peripheral via Actuator Set 1-6 (functions 301-306): NaN until set, then they
        #: persist (PX4 src/lib/mixer_module/functions/FunctionActuatorSet.hpp)
        self.actuator_set = [math.nan] * 6
        self.armed_time = 0.0
        self.land_quiet_since: float | None = None
        self.stale = {k: StaleDetector() for k in ("accel", "gyro", "mag", "baro")}
        self.home_lla: tuple[float, float, float] | None = None
        self.home_z = 0.0              # local z of home: set again at arming, as PX4 does
        self.messages: list[str] = []
        self.outputs = self._idle_outputs()
        self._rates = np.zeros(3)
        self._pos_tick = 0
        self._pos_out = None
        self.sea_level = float(vehicle.sensors.barometer.sea_level_pressure)

    # -- health -------------------------------------------------------------------------------
    @property
    def sensors_stale(self) -> list[str]:
        return [k for k, d in self.stale.items() if d.stale]

    def ready(self) -> bool:
        """Pre-arm checks: estimate healthy, GPS position, no stale sensor."""
        return (not self.sensors_stale and self.est.position_ok(self.t)
                and self.home_lla is not None)

    def say(self, text: str) -> None:
        self.messages.append(text)

    # -- sensors ------------------------------------------------------------------------------
    def on_hil_sensor(self, m) -> None:
        t = m.time_usec / 1e6
        dt = 0.004 if self.last_t is None else max(t - self.last_t, 1e-4)
        self.last_t = t
        self.t = t
        f = m.fields_updated
        accel = (m.xacc, m.yacc, m.zacc)
        gyro = (m.xgyro, m.ygyro, m.zgyro)
        mag = (m.xmag, m.ymag, m.zmag) if (f & 448) == 448 else None
        if (f & 7) == 7:
            self.stale["accel"].update(t, accel)
        if (f & 56) == 56:
            self.stale["gyro"].update(t, gyro)
        if mag is not None:
            self.stale["mag"].update(t, mag)
        stale_mag = self.stale["mag"].stale
        self.est.update_imu(t, dt, accel, gyro, None if stale_mag else mag)
        self._rates = np.asarray(gyro, float) - self.est.gyro_bias
        if (f & 6656) == 6656:                    # baro used only with bits 9, 11 and 12
            self.stale["baro"].update(t, (m.abs_pressure,))
            p = m.abs_pressure * 100.0
            alt = 44330.0 * (1.0 - (p / self.sea_level) ** (1.0 / 5.255))
            self.est.update_baro(alt)
        self._control(dt)

    def on_hil_gps(self, m) -> None:
        lat, lon, alt = m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0
        if m.fix_type >= 3 and self.est.origin is None:
            self.est.origin = (lat, lon, alt)
        if self.est.origin is None:
            return
        lat0, lon0, _ = self.est.origin
        north = math.radians(lat - lat0) * EARTH_RADIUS_M
        east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        vel = (m.vn / 100.0, m.ve / 100.0, m.vd / 100.0)
        self.est.update_gps(self.t, m.fix_type, north, east, vel, (lat, lon, alt))
        if self.home_lla is None and self.est.position_ok(self.t):
            self.home_lla = self.est.origin
            self.say("home set")

    # -- commands -----------------------------------------------------------------------------
    def arm(self, arm: bool, force: bool = False) -> bool:
        if arm:
            if self.armed:
                return True
            if not (self.ready() or force):
                why = ("sensors stale: " + ", ".join(self.sensors_stale) if self.sensors_stale
                       else "estimate not ready")
                self.say(f"Preflight Fail: {why}")
                return False
            self.armed = True
            self.armed_time = self.t
            self._set_home_here()
            self.landed = True
            self.mode = "hold"
            self.pos_sp = self.est.position.copy()
            self.yaw_sp = float(self.est.euler[2])
            self.ctrl.reset()
            self._pos_out = None
            self.say("Armed")
            return True
        if self.armed and not self.landed and not force:
            return False
        self._disarm("by command")
        return True

    def _set_home_here(self) -> None:
        """PX4 sets home to the current position on arming (altitude = origin - z)."""
        if self.home_lla is None or self.est.origin is None:
            return
        self.home_z = float(self.est.position[2])
        self.home_lla = (self.home_lla[0], self.home_lla[1], self.est.origin[2] - self.home_z)

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.mode = "hold"
        self.landed = True
        self.say(f"Disarmed {why}")

    def takeoff(self, altitude_amsl: float | None) -> bool:
        if not self.armed:
            return False
        rel = self.params.values["MIS_TAKEOFF_ALT"]
        if altitude_amsl is not None and math.isfinite(altitude_amsl) and self.home_lla:
            rel = altitude_amsl - self.home_lla[2]
        self.takeoff_alt = max(rel, 0.5)
        p = self.est.position
        self.pos_sp = np.array([p[0], p[1], p[2]])
        self.yaw_sp = float(self.est.euler[2])
        self.mode = "takeoff"
        self.landed = False
        self.ctrl.reset()
        self._pos_out = None
        self.say(f"Takeoff to {self.takeoff_alt:.1f} m")
        return True

    def land(self) -> bool:
        if not self.armed:
            return False
        self.mode = "land"
        self.pos_sp = self.est.position.copy()
        self.land_quiet_since = None
        return True

    def set_mode(self, main: int, sub: int) -> bool:
        if main == MAIN_OFFBOARD:
            sp = self.offboard_sp
            if sp is None or self.t - sp.time > self.params.values["COM_OF_LOSS_T"]:
                self.say("Offboard denied: no setpoints")
                return False
            self.mode = "offboard"
            return True
        if main == MAIN_AUTO and sub == SUB_LOITER or main == MAIN_POSCTL:
            self.mode = "hold"
            self.pos_sp = self.est.position.copy()
            return True
        if main == MAIN_AUTO and sub == SUB_LAND:
            return self.land()
        if main == MAIN_AUTO and sub == SUB_TAKEOFF:
            return self.takeoff(None)
        return False

    def set_attitude_target(self, q, thrust: float) -> None:
        self.offboard_sp = Setpoint(np.asarray(q, float), float(thrust), self.t)

    def set_position_target(self, m) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED: each ignored field NaN, as
        PX4's ``handle_message_set_position_target_local_ned``; the velocity fields are not
        followed by the stand-in (the companion does not use them)."""
        mask = int(m.type_mask)
        if int(m.coordinate_frame) != 1:
            return

        def take(values, first_bit):
            return np.array([math.nan if mask & (first_bit << i) else float(v)
                             for i, v in enumerate(values)])

        pos = take((m.x, m.y, m.z), 1)
        acc = take((m.afx, m.afy, m.afz), 64)
        yaw = math.nan if mask & 1024 else float(m.yaw)
        if np.all(np.isnan(pos)) and np.all(np.isnan(acc)):
            return
        self.offboard_sp = Setpoint(None, 0.0, self.t, pos, acc, yaw)

    def set_actuators(self, params, index: int) -> None:
        """MAV_CMD_DO_SET_ACTUATOR: params 1-6 of set ``index`` (only 0 exists); a NaN
        leaves its output unchanged (FunctionActuatorSet.hpp)."""
        if index != 0:
            return
        for i, v in enumerate(params[:6]):
            if math.isfinite(v):
                self.actuator_set[i] = float(v)

    def _offboard_loss(self, pos) -> None:
        """COM_OBL_RC_ACT (src/modules/commander/failsafe/failsafe.cpp,
        ``fromOffboardLossActParam``): 0 position mode, 4 land, others: hold."""
        act = int(self.params.values["COM_OBL_RC_ACT"])
        self.say("Offboard lost: failsafe")
        self.pos_sp = pos.copy()
        if act == 4:
            self.land()
        else:
            self.mode = "position" if act == 0 else "hold"

    def _offboard_target(self, sp: Setpoint, pos, vel, dt: float):
        """Attitude and thrust for a position-target set-point (x/y: position or
        acceleration; z position; yaw), PositionControl's per-axis set-points."""
        p = sp.position
        pos_sp = np.where(np.isnan(p), pos, p)
        acc_xy = None
        if np.isnan(p[0]) and not np.isnan(sp.acceleration[0]):
            acc_xy = sp.acceleration[0:2]
        yaw = self.yaw_sp if math.isnan(sp.yaw) else sp.yaw
        return self.ctrl.position(pos, vel, pos_sp, yaw, dt, None, acc_xy)

    # -- control ------------------------------------------------------------------------------
    def _idle_outputs(self) -> list[float]:
        """Mixer outputs -1..1 of a disarmed / idle vehicle: motors at min, servos centred."""
        nm = self.vehicle.n_motors
        return [-1.0] * nm + [0.0] * (self.ctrl.mixer.n_outputs - nm)

    @property
    def pwm(self) -> list[float]:
        """What PX4's output driver would send, us (v in -1..1 over 1000..2000)."""
        return [1500.0 + 500.0 * v for v in self.outputs]

    def _control(self, dt: float) -> None:
        est = self.est
        if not self.armed:
            self.outputs = self._idle_outputs()
            return
        if self.landed and self.mode not in ("takeoff",):
            if self.t - self.armed_time > self.params.values["COM_DISARM_PRFLT"]:
                self._disarm("(no takeoff)")
            self.outputs = self._idle_outputs()
            return
        pos, vel = est.position, est.velocity
        q = est.q
        vz_override = None
        if self.mode == "takeoff":
            target = self.home_z - self.takeoff_alt           # above home, as PX4
            # climb at MPC_TKO_SPEED, slowing down over the last metre (a smooth arrival)
            speed = self.params.values["MPC_TKO_SPEED"] * min(1.0, 0.3 + (pos[2] - target))
            self.pos_sp[2] = max(target, self.pos_sp[2] - speed * dt)
            if abs(pos[2] - target) < 0.1 and abs(vel[2]) < 0.15:
                self.mode = "hold"
                self.pos_sp[2] = target
                self.say("Takeoff done: holding")
        elif self.mode == "land":
            vz_override = self.params.values["MPC_LAND_SPEED"]
            if abs(vel[2]) < 0.15 and pos[2] > -0.5:
                if self.land_quiet_since is None:
                    self.land_quiet_since = self.t
                elif self.t - self.land_quiet_since > 1.0:
                    self._disarm("(landed)")
                    self.outputs = self._idle_outputs()
                    return
            else:
                self.land_quiet_since = None
        if self.mode == "offboard":
            sp = self.offboard_sp
            if sp is None or self.t - sp.time > self.params.values["COM_OF_LOSS_T"]:
                self._offboard_loss(pos)
            elif sp.q is None:
                q_sp, thrust = self._offboard_target(sp, pos, vel, dt)
            else:
                q_sp = sp.q
                thrust = sp.thrust
        if self.mode != "offboard":
            # position control at half the IMU rate (PX4 runs it at the EKF output rate)
            self._pos_tick = (self._pos_tick + 1) % 2
            if self._pos_tick == 1 or self._pos_out is None:
                self._pos_out = self.ctrl.position(pos, vel, self.pos_sp, self.yaw_sp, 2 * dt,
                                                   vz_override)
            q_sp, thrust = self._pos_out
        else:
            self._pos_out = None
        self.outputs = self.ctrl.outputs(q, self._rates, q_sp, thrust, dt)

    # -- outputs ------------------------------------------------------------------------------
    def controls(self) -> list[float]:
        """controls[16] as pwm_out_sim sends them (PX4 src/modules/simulation/pwm_out_sim).

        Mixer output v (-1..1) of a motor -> (v + 1) / 2 in 0..1, of a servo -> v; modern PX4
        puts output k on the channel whose PWM_MAIN_FUNC is Motor k / Servo k, legacy PX4 sends
        the mixer outputs in order (unassigned channels -1 when armed).  Quantised like PX4's
        (0.001 motors, 0.002 servos); all 0 when disarmed.
        """
        out = [0.0] * 16
        if not self.armed:
            return out
        nm = self.vehicle.n_motors
        v = self.outputs
        if self.legacy:
            out = [-1.0] * 16
            for i, x in enumerate(v):
                out[i] = round((x + 1.0) / 2.0, 3) if i < nm else round(x / 0.002) * 0.002
            return out
        for ch, func in self.functions.items():
            if 101 <= func < 101 + nm:
                out[ch] = round((v[func - 101] + 1.0) / 2.0, 3)
            elif 201 <= func < 201 + len(v) - nm:
                out[ch] = round(v[nm + func - 201] / 0.002) * 0.002
            elif 301 <= func <= 306:             # Actuator Set: NaN -> the disarmed value
                a = self.actuator_set[func - 301]
                out[ch] = round(a / 0.002) * 0.002 if math.isfinite(a) else 0.0
        return out

    # -- telemetry helpers --------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        main, sub = MODES[self.mode]
        return (main << 16) | (sub << 24)

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.mode == "takeoff":
            return LANDED_TAKEOFF
        if self.mode == "land":
            return LANDED_LANDING
        return LANDED_IN_AIR
