"""The companion's lateral law in our simulator, with a model of what PX4 does with its
set-points (``sim run SCENARIO --companion``; no PX4, no MAVLink).

Each attitude period the simulator's cascade asks this object for the attitude set-point,
the collective thrust and the servo PWM.  At the companion's rate the lateral law
(:mod:`tiltquad_px4.companion.lateral`) turns the scenario's x, y reference and the estimate
into servo angles and a core acceleration; the servo angles reach the servos as PX4 outputs
them (:mod:`tiltquad_px4.companion.servo_map`: value -> PWM of an Actuator Set channel).
PX4's share is modelled as ``PositionControl.cpp`` treats the companion's per-axis
set-point: z position -> velocity PID -> acceleration, x/y acceleration passed through, body
z axis along the specific force (``_accelerationControl``), yaw from the set-point.  The
motors alone are allocated (servos owned by the companion): ``model.allocation.allocate``
with the servos weighted out.
"""

from __future__ import annotations

import math

import numpy as np

from tiltquad_px4.companion.lateral import LateralLaw, Setpoint, safe_lateral_force
from tiltquad_px4.companion.servo_map import actuator_set_pwm_range
from tiltquad_px4.gnc.control import PositionGains
from tiltquad_px4.model.rotations import quaternion_from_euler

__all__ = ["companion_mixer", "CompanionInSim", "MotorsOnlyMixer"]

#: pseudo-inverse weight of a servo in the motors-only allocation (larger = used less)
SERVO_WEIGHT = 1e9


class MotorsOnlyMixer:
    """Normalised (roll, pitch, yaw, thrust) -> PWM of every actuator, the motors allocated
    alone (as a ``--companion-tilts`` airframe has PX4 do); servos left at trim."""

    def __init__(self, vehicle) -> None:
        from tiltquad_px4.model.allocation import allocate, hover_signal

        nm, ns = vehicle.n_motors, vehicle.n_servos
        self.alloc = allocate(vehicle, weights=np.r_[np.ones(nm), np.full(ns, SERVO_WEIGHT)])
        self.nm = nm
        self.hover = float(np.mean(hover_signal(self.alloc)))

    def hover_thrust(self, trim_pwm: np.ndarray) -> float:
        """The thrust command of the hover trim."""
        return self.hover

    def __call__(self, cmd: np.ndarray) -> np.ndarray:
        a, nm = self.alloc, self.nm
        d = np.array([cmd[0], cmd[1], cmd[2], cmd[3] - self.hover])
        units = a.matrix[:nm] @ d
        pwm = a.trim_pwm.copy()
        pwm[:nm] = a.trim_pwm[:nm] + units * a.us_per_unit[:nm]
        return np.clip(pwm, a.pwm_min, a.pwm_max)


class CompanionInSim:
    """The lateral law at ``rate_hz`` plus PX4's handling of its offboard set-point."""

    def __init__(self, vehicle, rate_hz: float = 50.0, max_lateral_force: float | None = None,
                 position: PositionGains | None = None, hover_thrust: float = 0.5) -> None:
        force = safe_lateral_force(vehicle) if max_lateral_force is None else max_lateral_force
        self.vehicle = vehicle
        self.law = LateralLaw(vehicle, force)
        self.period = 1.0 / rate_hz
        self.next_t = 0.0
        self.g = PositionGains() if position is None else position
        self.hover = hover_thrust
        self.vz_int = 0.0
        self.servo_pwm = np.array([s.pwm_trim for s in vehicle.servos], float)
        self.core_accel = np.zeros(2)
        self.last = None
        lims = [actuator_set_pwm_range(s) for s in vehicle.servos]
        self._lo = np.array([lo for lo, _ in lims], float)
        self._hi = np.array([hi for _, hi in lims], float)

    def __call__(self, t: float, x_est: np.ndarray, ref: dict, dt: float
                 ) -> tuple[np.ndarray, float, np.ndarray]:
        """(attitude quaternion set-point, thrust 0..1, servo PWM) for this period."""
        if t + 1e-9 >= self.next_t:
            self.next_t = t + self.period
            sp = Setpoint(ref["x"], ref["y"], ref["z"], ref["yaw"])
            out = self.law.update(x_est[9:12], x_est[3:6], float(x_est[8]), sp, self.period)
            self.core_accel = out.core_accel
            # what PX4's output makes of each DO_SET_ACTUATOR value (servo_map's linear map)
            self.servo_pwm = self._lo + (out.servo_values + 1.0) * 0.5 * (self._hi - self._lo)
            self.last = out
        q_sp, thrust = self._px4(x_est, ref, dt)
        return q_sp, thrust, self.servo_pwm.copy()

    def _px4(self, x_est: np.ndarray, ref: dict, dt: float) -> tuple[np.ndarray, float]:
        """PositionControl with z position, x/y acceleration and yaw set-points."""
        g, grav = self.g, self.vehicle.gravity
        vz_sp = float(np.clip(g.p[2] * (ref["z"] - x_est[11]), -g.vel_max[2], g.vel_max[2]))
        e = vz_sp - float(x_est[5])
        az = g.vel_p[2] * e + self.vz_int
        self.vz_int = float(np.clip(self.vz_int + g.vel_i[2] * e * dt, -grav, grav))
        f = np.array([self.core_accel[0], self.core_accel[1], az - grav])
        horiz, h_max = math.hypot(f[0], f[1]), -f[2] * math.tan(math.radians(g.tilt_max_deg))
        if horiz > h_max:
            f[0:2] *= h_max / horiz
        yaw = ref["yaw"]
        cy, sy = math.cos(yaw), math.sin(yaw)
        zx, zy, zz = -(cy * f[0] + sy * f[1]), -(-sy * f[0] + cy * f[1]), -f[2]
        n = math.sqrt(zx * zx + zy * zy + zz * zz)
        roll = math.asin(max(-1.0, min(1.0, -zy / n)))
        pitch = math.atan2(zx, zz)
        thrust = float(np.clip(self.hover * n / grav, 0.0, 1.0))
        return quaternion_from_euler(roll, pitch, yaw), thrust


def companion_mixer(vehicle, rate_hz: float = 50.0,
                    max_lateral_force: float | None = None) -> MotorsOnlyMixer:
    """The simulator's mixer for ``--companion``: motors only, carrying the companion
    (``Simulation`` takes the ``companion`` attribute of its mixer)."""
    mixer = MotorsOnlyMixer(vehicle)
    mixer.companion = CompanionInSim(vehicle, rate_hz, max_lateral_force,
                                     hover_thrust=mixer.hover)
    return mixer
