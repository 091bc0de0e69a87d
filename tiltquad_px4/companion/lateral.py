"""The companion's lateral law: position set-point -> lateral force -> tilt servos (+ core).

Free of I/O: the estimate and the set-point in, the servo angles and PX4's acceleration
set-point out, one call per cycle.

1. Guidance (PX4-style cascade, as ``mc_pos_control``'s PositionControl): velocity set-point
   ``v_sp = p_pos (p_sp - p) + v_ff`` limited to ``vel_max``; acceleration demand
   ``a = p_vel (v_sp - v) + int`` limited to ``accel_max``; world (NED) x, y.
2. Force demand ``F = m a`` rotated world -> body through the yaw (``R_z(psi)^T``).
3. Servos (thesis section 2.4.3): the servo columns of the hover force effectiveness
   (``model.linear``, rows Fx, Fy, per rad) give the minimum-norm servo deviation
   (pseudo-inverse).  Each tilted rotor makes ``T sin(angle)`` of lateral force, so the
   linear deviation is the sine of the exact angle (eqs. 2.4.5-2.4.8, ``T4 = m u' / (2 sin
   theta)`` with the rotor at its hover thrust, PX4 rebalancing the vertical thrust through its
   altitude loop).  The servo share of the force is bounded by ``max_lateral_force`` (the
   safety bound, :func:`safe_lateral_force`), by the servo range and by its rate.
4. Blend: whatever the servos do not give (beyond the bound, range or rate) goes to PX4 as a
   horizontal acceleration set-point, which PX4 makes by tilting the core.  Every cycle
   reports the servo share, the core share and whether anything saturated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tiltquad_px4.companion.servo_map import actuator_set_value, servo_angle_limits
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["LateralGains", "LateralLaw", "LateralOutput", "safe_lateral_force",
           "SAFE_CORE_TILT_DEG", "ServoForceMap", "Setpoint"]

#: core tilt (deg) with which PX4's own position hold must be able to hold the force of
#: servos stuck at their last value (the companion stopped): the default force bound
SAFE_CORE_TILT_DEG = 6.0


def safe_lateral_force(vehicle: Vehicle, core_tilt_deg: float = SAFE_CORE_TILT_DEG) -> float:
    """Largest servo lateral force (N) PX4 balances with a core tilt of ``core_tilt_deg``:
    ``m g tan(tilt)`` (the tilted thrust's horizontal part equals the stuck servo force)."""
    return vehicle.mass * vehicle.gravity * math.tan(math.radians(core_tilt_deg))


@dataclass(frozen=True)
class Setpoint:
    """Where the vehicle should be: NED position (m), yaw (rad), optional velocity (m/s)."""

    x: float
    y: float
    z: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class LateralGains:
    """Gains of the lateral cascade (names after PX4's MPC_XY_P, MPC_XY_VEL_*_ACC).

    The defaults keep a 2 m step well damped with the estimate up to 0.4 s late (a 50 Hz
    MAVLink estimate of a GPS-aided filter); PX4's own defaults (0.95, 1.8, 0.4) act on its
    estimate inside PX4, without the link's delay."""

    pos_p: float = 0.7            #: 1/s
    vel_p: float = 1.4            #: 1/s
    vel_i: float = 0.2            #: 1/s^2
    vel_max: float = 1.0          #: m/s
    int_limit: float = 0.5        #: m/s^2, limit of the integral's acceleration
    #: m/s^2 limit of the demand; None: the servo share, max_lateral_force / m (level core)
    accel_max: float | None = None


@dataclass(frozen=True)
class ServoForceMap:
    """Lateral force of the tilt servos at hover: ``F = M sin(angles)`` and its inverse."""

    matrix: np.ndarray        #: 2 x n_servos, body Fx, Fy (N) per unit sine of each tilt
    pinv: np.ndarray          #: n_servos x 2, minimum-norm inverse
    angle_lo: np.ndarray      #: rad
    angle_hi: np.ndarray      #: rad
    rate: np.ndarray          #: rad/s

    @classmethod
    def of(cls, vehicle: Vehicle, linear_model=None,
           px4_servos: tuple[str, ...] = ()) -> ServoForceMap:
        """From the vehicle's hover effectiveness (``model.linear.linearize``); the servos
        named in ``px4_servos`` are PX4's (its airframe's Servo outputs, e.g. the ALIV3's yaw
        servos in a ``--companion-tilts`` airframe): their columns are left out, so the force
        they would give goes to the core."""
        if linear_model is None:
            from tiltquad_px4.model.linear import linearize

            linear_model = linearize(vehicle)
        nm = vehicle.n_motors
        gains = np.array([s.gain for s in vehicle.servos], float)
        if gains.size == 0:
            raise UserError(f"vehicle {vehicle.name}: no tilt servos for the companion")
        m = np.asarray(linear_model.effectiveness, float)[3:5, nm:] / gains[None, :]
        names = [s.name for s in vehicle.servos]
        m[:, [names.index(n) for n in px4_servos]] = 0.0
        if np.linalg.matrix_rank(m / max(float(np.abs(m).max()), 1e-300), tol=1e-6) < \
                (1 if px4_servos else 2):
            raise UserError(f"vehicle {vehicle.name}: its tilt servos cannot make both body "
                            "Fx and Fy at hover (the companion needs both)" if not px4_servos
                            else f"vehicle {vehicle.name}: without {', '.join(px4_servos)} "
                            "no tilt servo makes a lateral force")
        lims = np.array([servo_angle_limits(s) for s in vehicle.servos], float)
        rate = np.array([s.rate_limit for s in vehicle.servos], float)
        return cls(m, np.linalg.pinv(m), lims[:, 0], lims[:, 1], rate)

    def angles(self, force_body: np.ndarray) -> np.ndarray:
        """Servo angles (rad) giving ``force_body`` (Fx, Fy, N), before range limits."""
        return np.arcsin(np.clip(self.pinv @ force_body, -1.0, 1.0))

    def force(self, angles: np.ndarray) -> np.ndarray:
        """Body Fx, Fy (N) of the servo ``angles`` (rad)."""
        return self.matrix @ np.sin(angles)


@dataclass
class LateralOutput:
    """One cycle of the lateral law."""

    accel_demand: np.ndarray      #: world x, y acceleration demanded, m/s^2
    force_body: np.ndarray        #: body Fx, Fy demanded, N
    servo_force_body: np.ndarray  #: body Fx, Fy the servos give, N
    servo_angles: np.ndarray      #: rad
    servo_values: np.ndarray      #: DO_SET_ACTUATOR values, -1..1
    core_accel: np.ndarray        #: world x, y acceleration set-point for PX4, m/s^2
    demand_limited: bool          #: the acceleration demand hit accel_max
    servo_limited: bool           #: the servo share hit the force bound, range or rate

    @property
    def blend(self) -> float:
        """Share of the demanded force the servos give (1 = level core), 0..1."""
        f = float(np.hypot(*self.force_body))
        return 1.0 if f < 1e-9 else min(1.0, float(np.hypot(*self.servo_force_body)) / f)


def _clip_norm(v: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    n = float(np.hypot(v[0], v[1]))
    return (v * (limit / n), True) if n > limit > 0 or limit == 0 else (v, False)


@dataclass
class LateralLaw:
    """The lateral loop of one vehicle (see the module docstring for the method)."""

    vehicle: Vehicle
    max_lateral_force: float
    gains: LateralGains = field(default_factory=LateralGains)
    servo_map: ServoForceMap | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_lateral_force) and self.max_lateral_force >= 0):
            raise UserError(f"max lateral force {self.max_lateral_force}: must be >= 0 N")
        if self.servo_map is None:
            self.servo_map = ServoForceMap.of(self.vehicle)
        g = self.gains
        self.accel_max = (self.max_lateral_force / self.vehicle.mass if g.accel_max is None
                          else g.accel_max)
        self.reset()

    def reset(self) -> None:
        """Integral to zero, servos at trim."""
        self.integral = np.zeros(2)
        self.angles = np.zeros(len(self.vehicle.servos))

    def update(self, pos: np.ndarray, vel: np.ndarray, yaw: float, sp: Setpoint,
               dt: float) -> LateralOutput:
        """One cycle: estimate (NED position, velocity, yaw) and set-point -> outputs."""
        g, m = self.gains, self.vehicle.mass
        e_p = np.array([sp.x - pos[0], sp.y - pos[1]])
        v_sp, _ = _clip_norm(g.pos_p * e_p + np.array([sp.vx, sp.vy]), g.vel_max)
        e_v = v_sp - np.asarray(vel[:2], float)
        a, limited = _clip_norm(g.vel_p * e_v + self.integral, self.accel_max)
        if not limited:
            self.integral = np.clip(self.integral + g.vel_i * e_v * dt, -g.int_limit,
                                    g.int_limit)
        c, s = math.cos(yaw), math.sin(yaw)
        f_body = m * np.array([c * a[0] + s * a[1], -s * a[0] + c * a[1]])
        f_servo, bounded = _clip_norm(f_body, self.max_lateral_force)
        sm = self.servo_map
        want = sm.angles(f_servo)
        step = sm.rate * dt
        new = np.clip(np.clip(want, self.angles - step, self.angles + step), sm.angle_lo,
                      sm.angle_hi)
        self.angles = new
        f_got = sm.force(new)
        rest = (f_body - f_got) / m
        core = np.array([c * rest[0] - s * rest[1], s * rest[0] + c * rest[1]])
        servo_limited = bounded or bool(np.any(np.abs(new - want) > 1e-6))
        values = np.array([actuator_set_value(sv, ang)
                           for sv, ang in zip(self.vehicle.servos, new)])
        return LateralOutput(a, f_body, f_got, new.copy(), values, core, limited,
                             servo_limited)
