"""Controllers: LQR on the thesis' sub-states (sections 4.1-4.3, 4.5) and a PX4-style cascade.

State order (``tiltquad_px4.model.linear``): x = [p, q, r, vx, vy, vz, roll, pitch, yaw, x, y, z]
(body rates, NED velocity, Euler angles, NED position).  The thesis splits the regulator into
three LQRs on sub-states (attitude [p, q, r, roll, pitch, yaw], altitude [vz, z], position
[vx, vy, x, y]), each acting on all 8 PWM deviations from trim; the simulator adds their
outputs.  The LQR acts on PWM deviations [us] because the thesis' B is per us of PWM (eq. 2.8.12).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_continuous_are

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.rotations import quaternion_error

__all__ = ["ALTITUDE_STATES", "ATTITUDE_STATES", "bryson", "CascadeController", "CascadeGains",
           "DeadBandCompensator", "design_lqr", "loop_margins", "LoopMargins", "lqr",
           "LqrController", "LqrDesign", "LqrWeights", "POSITION_STATES", "PositionGains",
           "STATE_NAMES", "SubDesign", "THESIS_BRYSON", "THESIS_SEPARATE",
           "THESIS_WITH_ESTIMATORS", "TUNED", "WEIGHT_SETS", "wrap_angle"]

#: sub-state indices into the 12-state vector
ATTITUDE_STATES = (0, 1, 2, 6, 7, 8)
ALTITUDE_STATES = (5, 11)
POSITION_STATES = (3, 4, 9, 10)
STATE_NAMES = ("p", "q", "r", "vx", "vy", "vz", "roll", "pitch", "yaw", "x", "y", "z")


def bryson(max_values: np.ndarray | list[float]) -> np.ndarray:
    """Diagonal weight matrix by Bryson's rule, eqs. 4.1.6-4.1.7: W_ii = 1 / max_i^2."""
    m = np.asarray(max_values, dtype=float)
    if np.any(m <= 0):
        raise ValueError("Bryson's rule needs positive maximum values")
    return np.diag(1.0 / m**2)


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous LQR, eqs. 4.1.3-4.1.5: returns K = R^-1 B^T P, P, closed-loop poles of A - BK."""
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return K, P, np.linalg.eigvals(A - B @ K)


@dataclass(frozen=True)
class LqrWeights:
    """Diagonals of Q (per sub-system) and R (per actuator, same R for one sub-system).

    Units: Q_att [(s/rad)^2 x3, rad^-2 x3], Q_alt [(s/m)^2, m^-2], Q_pos [(s/m)^2 x2, m^-2 x2],
    R [us^-2].
    """

    q_att: tuple[float, ...]
    q_alt: tuple[float, ...]
    q_pos: tuple[float, ...]
    r_att: float
    r_alt: float
    r_pos: float
    source: str = ""


#: eqs. 4.3.2, 4.3.3 and 4.3.4: the controllers tuned separately with ideal sensors
THESIS_SEPARATE = LqrWeights(
    q_att=(4000, 10000, 3500, 12000, 15000, 7000), q_alt=(2500, 10000),
    q_pos=(2500, 2500, 3500, 3500), r_att=0.1, r_alt=0.01, r_pos=0.01,
    source="thesis eqs. 4.3.2, 4.3.3, 4.3.4 (ideal sensors)")

#: eq. 4.5.1: the weights used with the estimators in the loop
THESIS_WITH_ESTIMATORS = LqrWeights(
    q_att=(750, 3000, 450, 4000, 10500, 800), q_alt=(50, 100),
    q_pos=(2500, 2500, 3500, 3500), r_att=0.1, r_alt=0.1, r_pos=0.1,
    source="thesis eq. 4.5.1 (with estimators)")

#: eq. 4.3.1: the first Bryson iteration (1 deg, 1 deg/s, 5 deg yaw, 1 us)
THESIS_BRYSON = LqrWeights(
    q_att=(3265, 3265, 131, 3265, 3265, 131), q_alt=(2500, 10000),
    q_pos=(2500, 2500, 3500, 3500), r_att=1.0, r_alt=0.01, r_pos=0.01,
    source="thesis eq. 4.3.1 (Bryson first iteration)")

#: retuned for the sampled loop with actuator lags (see README "Simulator"): with the motor lag
#: (50 ms), the 40 Hz zero-order hold and the averaged gyro (25 ms together), eq. 4.5.1 leaves
#: the pitch loop 5 dB of gain margin (4.3.2: 0.7 dB) and it limit-cycles at about 1.2 Hz.
#: Lower rate weights and higher angle weights keep the bandwidth and give > 60 deg / 11 dB.
TUNED = LqrWeights(
    q_att=(200, 200, 1500, 8000, 8000, 8000), q_alt=(200, 1000),
    q_pos=(8000, 8000, 3500, 3500), r_att=0.1, r_alt=0.1, r_pos=0.1,
    source="retuned from eq. 4.5.1 for margins with actuator lag and 40 Hz sampling")

WEIGHT_SETS = {
    "tuned": TUNED,
    "thesis-separate": THESIS_SEPARATE,
    "thesis-estimators": THESIS_WITH_ESTIMATORS,
    "thesis-bryson": THESIS_BRYSON,
}


@dataclass
class SubDesign:
    """One sub-system LQR: its states, weights, gain (n_inputs x n_sub) and poles."""

    name: str
    states: tuple[int, ...]
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    poles: np.ndarray

    @property
    def state_names(self) -> list[str]:
        """Names of the sub-states."""
        return [STATE_NAMES[i] for i in self.states]


@dataclass
class LqrDesign:
    """The three thesis LQRs on one linear model, and their sum as one 8 x 12 gain."""

    weights: LqrWeights
    attitude: SubDesign
    altitude: SubDesign
    position: SubDesign
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        K = np.zeros((self.B.shape[1], self.A.shape[0]))
        for sub in self.subsystems:
            K[:, list(sub.states)] += sub.K
        self.K = K

    @property
    def subsystems(self) -> tuple[SubDesign, SubDesign, SubDesign]:
        """The attitude, altitude and position designs."""
        return (self.attitude, self.altitude, self.position)

    def closed_loop_poles(self) -> np.ndarray:
        """Poles of the full 12-state linear model under the summed gain, eq. 4.1.2."""
        return np.linalg.eigvals(self.A - self.B @ self.K)


def design_lqr(A: np.ndarray, B: np.ndarray, weights: LqrWeights = THESIS_WITH_ESTIMATORS,
               ) -> LqrDesign:
    """Design the attitude, altitude and position LQRs on the sub-states of (A, B).

    ``A`` is 12 x 12 and ``B`` 12 x n_actuators (per us of PWM).  Each sub-system is the block
    of A and the rows of B for its states (eqs. 2.8.10-2.8.12 restricted; the gravity coupling
    of the corrected A enters the position subsystem only through roll/pitch, which are not
    position sub-states, so it acts there as a disturbance the attitude loop removes).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    m = B.shape[1]
    subs = []
    for name, states, q, r in (("attitude", ATTITUDE_STATES, weights.q_att, weights.r_att),
                               ("altitude", ALTITUDE_STATES, weights.q_alt, weights.r_alt),
                               ("position", POSITION_STATES, weights.q_pos, weights.r_pos)):
        idx = list(states)
        As, Bs = A[np.ix_(idx, idx)], B[idx, :]
        n = len(idx)
        ctrb = np.hstack([np.linalg.matrix_power(As, k) @ Bs for k in range(n)])
        rank = int(np.linalg.matrix_rank(ctrb, tol=1e-9 * max(1.0, float(np.abs(ctrb).max()))))
        if rank < n:
            names = " ".join(STATE_NAMES[i] for i in states)
            raise UserError(
                f"the {name} LQR needs every one of its states ({names}) controllable by the "
                f"actuators at hover, but the controllability rank is {rank} < {n} (e.g. no "
                "lateral force); 'sim run --controller cascade' flies it without an LQR")
        Q, R = np.diag(np.asarray(q, dtype=float)), r * np.eye(m)
        K, _, poles = lqr(As, Bs, Q, R)
        subs.append(SubDesign(name, tuple(states), Q, R, K, poles))
    return LqrDesign(weights, subs[0], subs[1], subs[2], A, B)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class LqrController:
    """u = u_trim - K (x - x_ref), eq. 4.1.1, with the yaw error wrapped; PWM out [us]."""

    def __init__(self, design: LqrDesign, trim_pwm: np.ndarray, pwm_min: np.ndarray,
                 pwm_max: np.ndarray) -> None:
        self.design = design
        self.K = np.ascontiguousarray(design.K)
        self.trim_pwm = np.asarray(trim_pwm, dtype=float)
        self.pwm_min = np.asarray(pwm_min, dtype=float)
        self.pwm_max = np.asarray(pwm_max, dtype=float)
        A, B = design.A, design.B
        self._ff = -np.linalg.pinv(B[0:6]) @ A[0:6]

    def feedforward(self, x_ref: np.ndarray) -> np.ndarray:
        """PWM offset [us] that makes ``x_ref`` an equilibrium of the linear model.

        The minimum-norm u with A x_ref + B u = 0 in the rate and velocity rows: for a tilted
        core reference it counter-tilts the rotors so the thrust stays vertical (no drift) and
        cancels the yaw/roll/pitch moment side effects.  The thesis uses no feedforward; its
        drift of about 0.2 m (figs. 4.6-4.7) is what the position LQR alone leaves.
        """
        x = np.array(x_ref, dtype=float)
        return self._ff @ x

    def update(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """PWM command [us] for estimated state ``x`` and reference ``x_ref`` (12,)."""
        e = x - x_ref
        e[8] = (e[8] + np.pi) % (2.0 * np.pi) - np.pi
        u = self.trim_pwm + self.feedforward(x_ref) - self.K @ e
        return np.clip(u, self.pwm_min, self.pwm_max)


# --------------------------------------------------------------------------- margins

def _actuator_augmented(A: np.ndarray, B: np.ndarray, time_constants: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) with a first-order lag 1/(tau s + 1) in front of every input (eqs. 2.3.4-2.3.5)."""
    n, m = B.shape
    tau = np.asarray(time_constants, dtype=float)
    Aa = np.zeros((n + m, n + m))
    Aa[:n, :n] = A
    Aa[:n, n:] = B
    Aa[n:, n:] = np.diag(-1.0 / tau)
    Ba = np.zeros((n + m, m))
    Ba[n:, :] = np.diag(1.0 / tau)
    return Aa, Ba


@dataclass(frozen=True)
class LoopMargins:
    """Loop-at-a-time margins with the loop broken at one actuator input."""

    actuator: str
    gain_margin_db: float        # inf when the phase never crosses -180 deg
    phase_margin_deg: float      # inf when |L| never crosses 1
    crossover_rad_s: float


def loop_margins(design: LqrDesign, actuator_names: list[str],
                 time_constants: np.ndarray | None = None, delay_s: float = 0.0,
                 freqs: np.ndarray | None = None) -> list[LoopMargins]:
    """Gain/phase margins at each actuator input, other loops closed (loop-at-a-time).

    The plant may include the actuator lags (``time_constants`` per input, s) and a pure delay
    ``delay_s`` (e.g. 1.5 control periods for a sampled controller with zero-order hold), which
    the ideal LQR guarantee (infinite gain margin, 60 deg phase margin) ignores.
    """
    A, B, K = design.A, design.B, design.K
    n, m = B.shape
    if time_constants is not None:
        A, B = _actuator_augmented(A, B, time_constants)
        K = np.hstack([K, np.zeros((m, m))])
    if freqs is None:
        freqs = np.logspace(-2, 3, 3000)
    out = []
    eye = np.eye(A.shape[0])
    for i in range(m):
        others = [j for j in range(m) if j != i]
        Acl = A - B[:, others] @ K[others, :]
        L = np.array([(K[i, :] @ np.linalg.solve(1j * w * eye - Acl, B[:, i]))
                      * np.exp(-1j * w * delay_s) for w in freqs])
        mag = np.abs(L)
        phase = np.unwrap(np.angle(L))
        pm, wc = np.inf, np.nan
        cross = np.where((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
        if cross.size and np.max(mag) > 1e-9:
            k = cross[-1]
            wc = float(freqs[k])
            pm = float((np.degrees(phase[k]) + 180.0) % 360.0)
        gm = np.inf
        # gain margin: at the -180 deg phase crossings where |L| < 1 (upper gain margin)
        ph = (np.degrees(phase) + 180.0) % 360.0 - 180.0
        sign_change = np.where((np.abs(ph[:-1]) > 90) & (np.sign(ph[:-1]) != np.sign(ph[1:])))[0]
        g = mag[sign_change]
        g = g[(g > 1e-12) & (g < 1.0)]
        if g.size:
            gm = float(-20.0 * np.log10(np.max(g)))
        if np.max(mag) < 1e-9:
            pm, gm = np.inf, np.inf
        out.append(LoopMargins(actuator_names[i], gm, pm, wc))
    return out


# --------------------------------------------------------------------------- PX4-style cascade

@dataclass(frozen=True)
class PositionGains:
    """PX4 mc_pos_control's gains (MPC_XY_P, MPC_XY_VEL_*_ACC, MPC_Z_P, MPC_Z_VEL_*_ACC).

    Per NED axis (x, y, z): velocity setpoint = p (p_sp - p) [1/s], limited to vel_max [m/s];
    acceleration = vel_p e_v + vel_i int(e_v) - vel_d dv/dt [1/s, 1/s^2, -], the integral
    limited to acc_int_limit [m/s^2]; the tilt of the thrust to tilt_max_deg.
    """

    tilt_max_deg: float = 25.0
    acc_int_limit: float = 3.0
    p: tuple[float, float, float] = (0.95, 0.95, 1.0)
    vel_max: tuple[float, float, float] = (2.0, 2.0, 1.0)
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)
    vel_d: tuple[float, float, float] = (0.2, 0.2, 0.0)


@dataclass(frozen=True)
class CascadeGains:
    """Gains of the PX4-style cascade (names follow PX4's MC_* parameters).

    Attitude: rate setpoint = att_p * (quaternion attitude error) [1/s], limited to rate_max.
    Rate: normalised torque = rate_p e + rate_i int(e) - rate_d d(rate)/dt, each axis in [-1, 1].
    Altitude: vz setpoint = z_p (z_sp - z); thrust = hover + vz_p e_vz + vz_i int(e_vz).
    Position mode: :class:`PositionGains`.
    """

    att_p: tuple[float, float, float] = (3.0, 3.0, 3.0)
    rate_max: tuple[float, float, float] = (3.5, 3.5, 3.5)
    rate_p: tuple[float, float, float] = (0.04, 0.03, 0.15)
    rate_i: tuple[float, float, float] = (0.02, 0.015, 0.1)
    rate_d: tuple[float, float, float] = (0.0005, 0.0004, 0.0)
    rate_int_limit: float = 0.3
    z_p: float = 1.5
    vz_p: float = 0.08
    vz_i: float = 0.03
    vz_max: float = 2.0
    hover_thrust: float = 0.5
    position: PositionGains = field(default_factory=PositionGains)


class CascadeController:
    """PX4-style cascaded attitude (P on quaternion error) + rate (PID) + altitude controller.

    Produces the normalised commands a PX4 mixer takes: roll, pitch, yaw in [-1, 1] and thrust
    in [0, 1] (control group 0 indices 0-3).
    """

    def __init__(self, gains: CascadeGains = CascadeGains()) -> None:
        self.g = gains
        self._att_p = np.asarray(gains.att_p, dtype=float)
        self._rate_max = np.asarray(gains.rate_max, dtype=float)
        self._kp = np.asarray(gains.rate_p, dtype=float)
        self._ki = np.asarray(gains.rate_i, dtype=float)
        self._kd = np.asarray(gains.rate_d, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Clear the integrators and the derivative memory."""
        self._rate_int = np.zeros(3)
        self._last_rates: np.ndarray | None = None
        self._vz_int = 0.0
        self._acc_int = np.zeros(3)
        self._last_vel: np.ndarray | None = None

    def position(self, pos: np.ndarray, vel: np.ndarray, pos_sp: np.ndarray, yaw_sp: float,
                 gravity: float, dt: float) -> tuple[np.ndarray, float]:
        """Attitude setpoint (quaternion) and thrust [0, 1] holding ``pos_sp`` (NED, m).

        PX4 mc_pos_control (PositionControl): position P -> velocity PID -> NED acceleration
        -> body z axis along the wanted specific force, tilt limited; collective thrust scales
        the hover thrust by |specific force| / g (PX4's MPC_THR_HOVER mapping).
        """
        g = self.g.position
        vel = np.asarray(vel, dtype=float)
        vel_max = np.asarray(g.vel_max, dtype=float)
        vel_sp = np.clip(np.asarray(g.p) * (np.asarray(pos_sp, dtype=float) - pos),
                         -vel_max, vel_max)
        e = vel_sp - vel
        dv = np.zeros(3) if self._last_vel is None else (vel - self._last_vel) / dt
        self._last_vel = vel.copy()
        acc = np.asarray(g.vel_p) * e + self._acc_int - np.asarray(g.vel_d) * dv
        lim = g.acc_int_limit
        self._acc_int = np.clip(self._acc_int + np.asarray(g.vel_i) * e * dt, -lim, lim)
        f = acc - np.array([0.0, 0.0, gravity])          # wanted specific force, NED
        f[2] = min(f[2], -0.1 * gravity)
        horiz = math.hypot(f[0], f[1])
        h_max = -f[2] * math.tan(math.radians(g.tilt_max_deg))
        if horiz > h_max:
            f[0:2] *= h_max / horiz
        # the body z axis (down) is -f / |f|; in the heading frame it gives roll and pitch
        cy, sy = math.cos(yaw_sp), math.sin(yaw_sp)
        zx = -(cy * f[0] + sy * f[1])
        zy = -(-sy * f[0] + cy * f[1])
        zz = -f[2]
        n = math.sqrt(zx * zx + zy * zy + zz * zz)
        roll = math.asin(max(-1.0, min(1.0, -zy / n)))
        pitch = math.atan2(zx, zz)
        thrust = float(np.clip(self.g.hover_thrust * n / gravity, 0.0, 1.0))
        from tiltquad_px4.model.dynamics import quaternion_from_euler  # numba only when flown

        return quaternion_from_euler(roll, pitch, yaw_sp), thrust

    def attitude(self, q: np.ndarray, q_sp: np.ndarray) -> np.ndarray:
        """Body rate setpoint [rad/s] from the attitude error (PX4 AttitudeControl)."""
        return np.clip(self._att_p * quaternion_error(q, q_sp), -self._rate_max, self._rate_max)

    def rates(self, rates: np.ndarray, rates_sp: np.ndarray, dt: float) -> np.ndarray:
        """Normalised roll/pitch/yaw torque commands from the rate PID (PX4 RateControl)."""
        e = rates_sp - rates
        d = np.zeros(3) if self._last_rates is None else (rates - self._last_rates) / dt
        self._last_rates = np.array(rates, dtype=float)
        u = self._kp * e + self._rate_int - self._kd * d
        # anti-windup: integrate only while the output is not saturated
        if np.all(np.abs(u) < 1.0):
            lim = self.g.rate_int_limit
            self._rate_int = np.clip(self._rate_int + self._ki * e * dt, -lim, lim)
        return np.clip(u, -1.0, 1.0)

    def thrust(self, z: float, vz: float, z_sp: float, tilt_cos: float, dt: float) -> float:
        """Normalised collective thrust [0, 1] from the NED altitude error, tilt-compensated."""
        g = self.g
        vz_sp = float(np.clip(g.z_p * (z_sp - z), -g.vz_max, g.vz_max))
        e = vz_sp - vz                                   # NED: positive = descend faster
        self._vz_int = float(np.clip(self._vz_int + g.vz_i * e * dt, -0.3, 0.3))
        t = g.hover_thrust - (g.vz_p * e + self._vz_int)
        return float(np.clip(t / max(tilt_cos, 0.5), 0.0, 1.0))


class DeadBandCompensator:
    """Inverse of the servos' hysteresis dead band (section 2.7.2), applied to PWM commands.

    A servo keeps its held PWM while a new command stays within ``dead_band`` us of it.  The
    compensator tracks the held value (the same rule as the servo) and turns a requested change
    smaller than the dead band into either no change (below half of it) or the smallest change
    the servo accepts, so the servo behaves like a quantiser with a step of the dead band
    instead of a relay with hysteresis (which makes the yaw loop limit-cycle).
    """

    def __init__(self, dead_band_us: np.ndarray, initial_pwm: np.ndarray,
                 resolution_us: float = 1.0) -> None:
        self.db = np.asarray(dead_band_us, dtype=float)
        self.held = np.round(np.asarray(initial_pwm, dtype=float))
        self.res = float(resolution_us)

    def __call__(self, pwm: np.ndarray) -> np.ndarray:
        """Servo PWM commands [us] to send for the wanted ``pwm``."""
        d = pwm - self.held
        a = np.abs(d)
        out = np.where(a > self.db, pwm,
                       np.where(a >= 0.5 * self.db,
                                self.held + np.sign(d) * (self.db + self.res), self.held))
        out = np.round(out)
        moved = np.abs(out - self.held) > self.db
        self.held = np.where(moved, out, self.held)
        return out
