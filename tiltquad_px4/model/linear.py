"""Hover trim and the linear model (section 2.8), controllability and observability (4.2).

State x = [p, q, r, vx, vy, vz, roll, pitch, yaw, x, y, z] (the thesis' [Omega, P', Phi, P],
velocities NED), input u = PWM of motors 1..N then servos, in us. A and B are given both from
the analytic derivative of the force/moment model (eqs. 2.8.10-2.8.12, with eq. 2.8.15
corrected and the gravity coupling that eq. 2.8.10 omits) and from a numerical Jacobian of
the nonlinear model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.actuators import motor_pwm_for_speed, servo_pwm_for_angle
from tiltquad_px4.model.dynamics import PlantArrays, forces_moments, thrust_directions
from tiltquad_px4.model.rotations import (
    cross,
    euler_rate_matrix,
    rotation_derivatives,
    rotation_from_euler,
)
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["a_thesis_form", "analytic_ab", "BV_ROWS", "bv_thesis_form", "controllability_matrix",
           "effectiveness_analytic", "EFFECTIVENESS_ROWS", "hover_trim", "linearize",
           "LinearModel", "max_relative_error", "MEASURED", "measurement_matrix",
           "numerical_jacobians", "observability_matrix", "require_thesis_layout",
           "state_derivative", "STATE_NAMES", "Trim"]

STATE_NAMES = ["p", "q", "r", "vx", "vy", "vz", "roll", "pitch", "yaw", "x", "y", "z"]
BV_ROWS = ["p'", "q'", "r'", "u'", "v'", "w'"]
EFFECTIVENESS_ROWS = ["Mx", "My", "Mz", "Fx", "Fy", "Fz"]
#: the thesis' measured set (section 4.2): gyro rates, attitude, altitude
MEASURED = ["p", "q", "r", "roll", "pitch", "yaw", "z"]


@dataclass(frozen=True)
class Trim:
    """Hover trim point (section 2.8.1, eq. 2.8.6)."""

    omega: np.ndarray  #: motor speeds, rad/s
    thrust: np.ndarray  #: rotor thrusts, N
    servo_angles: np.ndarray  #: rad
    pwm: np.ndarray  #: all actuators (motors then servos), us, unquantised
    attitude: np.ndarray  #: (roll, pitch) of the hover, rad; zero for a level hover


def _unit_wrench(arr: PlantArrays, alpha: np.ndarray) -> np.ndarray:
    """6 x N: body [F; M] per newton of thrust of each rotor (reaction torque included)."""
    n = thrust_directions(arr, alpha)
    w = np.zeros((6, arr.n_motors))
    for i in range(arr.n_motors):
        row = arr.rotors[i]
        r = row[0:3]
        spin, kt, kq = row[6], row[7], row[8]
        w[0:3, i] = n[i]
        w[3:6, i] = cross(r, n[i]) - spin * (kq / kt) * n[i]
    return w


def hover_trim(v: Vehicle) -> Trim:
    """Hover: net force balancing the weight and zero moment (eq. 2.8.6).

    The minimum-norm thrusts with all servos at zero tilt are taken when they balance a level
    vehicle (ALIV3: T = m g0 / 4 each, eq. 2.4.4). Otherwise servo angles are solved for too,
    and, where a level hover is impossible (a tricopter's yaw servo also pushes sideways),
    the roll and pitch of the hover as well (least squares, small angles preferred).

    Raises
    ------
    UserError
        If the vehicle cannot hover within its motor and servo limits.
    """
    arr = PlantArrays(v)
    weight = v.mass * v.gravity
    level = np.array([0.0, 0.0, -weight, 0.0, 0.0, 0.0])
    alpha = np.zeros(v.n_servos)
    attitude = np.zeros(2)
    thrusts = np.linalg.lstsq(_unit_wrench(arr, alpha), level, rcond=None)[0]
    residual = _unit_wrench(arr, alpha) @ thrusts - level
    if np.max(np.abs(residual)) > 1e-9 * weight or np.any(thrusts <= 0):
        thrusts, alpha, attitude = _solve_trim(v, arr, thrusts)
    omega = np.sqrt(thrusts / arr.rotors[:, 7])
    pwm = np.array(
        [motor_pwm_for_speed(r.motor, w) for r, w in zip(v.rotors, omega)]
        + [servo_pwm_for_angle(s, a) for s, a in zip(v.servos, alpha)]
    )
    for r, p in zip(v.rotors, pwm):
        if p > r.motor.pwm_max or p < r.motor.dead_zone_us:
            raise UserError(
                f"vehicle {v.name!r}: motor {r.name} needs {p:.1f} us to hover, outside "
                f"{r.motor.dead_zone_us:g}..{r.motor.pwm_max:g} us"
            )
    return Trim(omega=omega, thrust=thrusts, servo_angles=alpha, pwm=pwm, attitude=attitude)


def _solve_trim(v: Vehicle, arr: PlantArrays,
                guess: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thrusts, servo angles and hover attitude by nonlinear least squares."""
    weight = v.mass * v.gravity
    nm, ns = v.n_motors, v.n_servos
    kt = arr.rotors[:, 7]
    lim = np.radians(30.0)
    lo = np.concatenate([np.zeros(nm), [s.angle_min for s in v.servos], [-lim, -lim]])
    hi = np.concatenate([np.full(nm, np.inf), [s.angle_max for s in v.servos], [lim, lim]])
    w_guess = np.sqrt(np.maximum(guess, weight / (2 * nm)) / kt)

    def wrench_error(z: np.ndarray) -> np.ndarray:
        f, m = forces_moments(arr, z[:nm], z[nm : nm + ns])
        g_body = rotation_from_euler(z[-2], z[-1], 0.0).T @ np.array([0.0, 0.0, weight])
        return np.concatenate([f + g_body, m]) / weight

    def res(z: np.ndarray) -> np.ndarray:
        return np.concatenate([wrench_error(z), 1e-4 * z[nm:]])

    z0 = np.concatenate([w_guess, np.zeros(ns + 2)])
    sol = least_squares(res, z0, bounds=(lo, hi), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    polished = least_squares(wrench_error, sol.x, bounds=(lo, hi), xtol=1e-15, ftol=1e-15,
                             gtol=1e-15)
    if np.max(np.abs(wrench_error(polished.x))) > 1e-9:
        raise UserError(f"vehicle {v.name!r}: no hover trim exists within the servo range "
                        "and 30 deg of tilt (the rotors cannot balance weight and moments)")
    z = polished.x
    return kt * z[:nm] ** 2, z[nm : nm + ns], z[nm + ns :]


def state_derivative(v: Vehicle | PlantArrays, x: np.ndarray, u: np.ndarray,
                     static_maps: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """f(x, u) of eq. 2.8.1 in the thesis' Euler state, actuators at steady state.

    Motors: w = Kd (PWM - PWM_zero); servos: angle = Ks (PWM - trim) (no saturation or
    quantisation, as in the linearisation). Eqs. 2.5.10-2.5.17.
    """
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    nm = arr.n_motors
    w = arr.motors[:, 4] * (u[:nm] - arr.motors[:, 2])
    alpha = arr.servos[:, 3] * (u[nm:] - arr.servos[:, 2])
    f, m = forces_moments(arr, w, alpha)
    body = arr.body
    inertia = body[2:11].reshape(3, 3)
    omega = x[0:3]
    roll, pitch, yaw = x[6:9]
    dx = np.empty(12)
    dx[0:3] = body[11:20].reshape(3, 3) @ (m - cross(omega, inertia @ omega))
    dx[3:6] = rotation_from_euler(roll, pitch, yaw) @ f / body[0] + np.array([0, 0, body[1]])
    dx[6:9] = euler_rate_matrix(roll, pitch) @ omega
    dx[9:12] = x[3:6]
    return dx


def _direction_derivatives(arr: PlantArrays, alpha: np.ndarray) -> np.ndarray:
    """d n_i / d alpha_j (N x S x 3), analytic, for the thesis and gimbal tilt models."""
    out = np.zeros((arr.n_motors, arr.n_servos, 3))
    n = thrust_directions(arr, alpha)
    for i in range(arr.n_motors):
        row = arr.rotors[i]
        model, ntilt = int(row[9]), int(row[10])
        if model == 0:
            continue
        sv = [int(row[11]), int(row[12])]
        if model == 1:  # eq. 2.5.14
            ph, th = alpha[sv[0]], alpha[sv[1]]
            sf, cf, st, ct = np.sin(ph), np.cos(ph), np.sin(th), np.cos(th)
            out[i, sv[0]] += [st * sf, cf * ct, ct * sf]
            out[i, sv[1]] += [-ct * cf, -sf * st, st * cf]
            continue
        axes = [row[13:16], row[16:19]]
        if ntilt == 1:
            out[i, sv[0]] += cross(axes[0], n[i])
        else:
            from scipy.spatial.transform import Rotation

            r1 = Rotation.from_rotvec(axes[0] * alpha[sv[0]]).as_matrix()
            inner = Rotation.from_rotvec(axes[1] * alpha[sv[1]]).as_matrix() @ row[3:6]
            out[i, sv[0]] += cross(axes[0], n[i])
            out[i, sv[1]] += r1 @ cross(axes[1], inner)
    return out


def effectiveness_analytic(v: Vehicle, trim: Trim) -> np.ndarray:
    """6 x n_actuators wrench derivative at trim per us: rows Mx, My, Mz (N m), Fx, Fy, Fz (N).

    Motor i: dT/dPWM = 2 KT w0 Kd along n_i; servo j: T_i dn_i/dalpha_j Ks (eq. 2.8.15 as
    corrected: KT Ks w0^2 and KQ Ks w0^2, not 2 KT^2 ...).
    """
    arr = PlantArrays(v)
    nm = arr.n_motors
    e = np.zeros((6, v.n_actuators))
    n = thrust_directions(arr, trim.servo_angles)
    dn = _direction_derivatives(arr, trim.servo_angles)
    for i in range(nm):
        row = arr.rotors[i]
        r, spin, kt, kq = row[0:3], row[6], row[7], row[8]
        w0 = trim.omega[i]
        kd = arr.motors[i, 4]
        dt_du = 2.0 * kt * w0 * kd
        dq_du = 2.0 * kq * w0 * kd
        e[3:6, i] = dt_du * n[i]
        e[0:3, i] = dt_du * cross(r, n[i]) - spin * dq_du * n[i]
        t0, q0 = kt * w0**2, kq * w0**2
        for j in range(v.n_servos):
            ks = arr.servos[j, 3]
            d = dn[i, j]
            e[3:6, nm + j] += t0 * ks * d
            e[0:3, nm + j] += ks * (t0 * cross(r, d) - spin * q0 * d)
    return e


def numerical_jacobians(v: Vehicle, trim: Trim, z0: float = -1.0) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) by central differences of :func:`state_derivative` at the trim point."""
    arr = PlantArrays(v)
    x0 = np.zeros(12)
    x0[6:8] = trim.attitude
    x0[11] = z0
    u0 = trim.pwm.copy()
    a = np.zeros((12, 12))
    b = np.zeros((12, v.n_actuators))
    for k in range(12):
        h = 1e-6
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        a[:, k] = (state_derivative(arr, xp, u0) - state_derivative(arr, xm, u0)) / (2 * h)
    for k in range(v.n_actuators):
        h = 1e-3
        up, um = u0.copy(), u0.copy()
        up[k] += h
        um[k] -= h
        b[:, k] = (state_derivative(arr, x0, up) - state_derivative(arr, x0, um)) / (2 * h)
    return a, b


def analytic_ab(v: Vehicle, trim: Trim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, effectiveness) from the analytic derivatives at hover.

    A is eq. 2.8.10 plus the gravity coupling dS/dPhi F0 / m between attitude and velocity
    (for a level hover x'' = -g0 theta, y'' = +g0 phi); B = [Bv; 0] (eq. 2.8.11) with the
    force rows turned into the world frame by the hover attitude (identity when level).
    """
    e = effectiveness_analytic(v, trim)
    roll0, pitch0 = trim.attitude
    a = np.zeros((12, 12))
    a[6:9, 0:3] = euler_rate_matrix(roll0, pitch0)
    a[9:12, 3:6] = np.eye(3)
    f0 = _unit_wrench(PlantArrays(v), trim.servo_angles)[0:3] @ trim.thrust
    for k, ds in enumerate(rotation_derivatives(roll0, pitch0, 0.0)):
        a[3:6, 6 + k] = ds @ f0 / v.mass
    s0 = rotation_from_euler(roll0, pitch0, 0.0)
    b = np.zeros((12, v.n_actuators))
    b[0:3] = np.linalg.solve(v.inertia, e[0:3])
    b[3:6] = s0 @ e[3:6] / v.mass
    return a + 0.0, b + 0.0, e + 0.0  # + 0.0: no negative zeros in tables


def a_thesis_form() -> np.ndarray:
    """A exactly as printed in eq. 2.8.10 (no gravity coupling), for comparison only."""
    a = np.zeros((12, 12))
    a[6:9, 0:3] = np.eye(3)
    a[9:12, 3:6] = np.eye(3)
    return a


def bv_thesis_form(v: Vehicle, trim: Trim) -> np.ndarray:
    """Bv of eq. 2.8.12 with the entries of eq. 2.8.15 as corrected (ALIV3 layout only).

    Raises
    ------
    UserError
        If the vehicle is not the thesis' "+" layout with tilting rotors 2 and 4.
    """
    require_thesis_layout(v)
    r = v.rotors[0]
    d = abs(r.position[0])
    kt, kq = r.propeller.kt, r.propeller.kq
    kd = r.motor.gain
    ks = v.servos[0].gain
    w0 = float(trim.omega[0])
    ix, iy, iz = np.diag(v.inertia)
    m = v.mass
    mt, mq = 2 * kt * kd * w0, 2 * kq * kd * w0  # per us of motor PWM
    st, sq = kt * ks * w0**2, kq * ks * w0**2  # per us of servo PWM (corrected 2.8.15)
    mx = [0, mt * d, 0, -mt * d]
    my = [mt * d, 0, -mt * d, 0]
    mz = [-mq, mq, mq, -mq]
    fz = [-mt] * 4
    bv = np.zeros((6, 8))
    bv[0, :4] = np.array(mx) / ix
    bv[1, :4] = np.array(my) / iy
    bv[2, :4] = np.array(mz) / iz
    bv[5, :4] = np.array(fz) / m
    # servos phi2, phi4, theta2, theta4 (columns 5..8 of eq. 2.8.12)
    bv[0, 6], bv[0, 7] = sq / ix, -sq / ix  # Q3, Q4
    bv[1, 4], bv[1, 5] = -sq / iy, sq / iy  # Q1, Q2
    bv[2, 6], bv[2, 7] = -st * d / iz, st * d / iz  # Q5, Q6
    bv[3, 6], bv[3, 7] = -st / m, -st / m  # Fx,2 Fx,4
    bv[4, 4], bv[4, 5] = st / m, st / m  # Fy,2 Fy,4
    return bv


def require_thesis_layout(v: Vehicle) -> None:
    """Raise UserError unless ``v`` has the thesis' layout: 4 rotors in "+", rotors 2 and 4
    tilting (eq. 2.5.14), servos phi2, phi4, theta2, theta4."""
    names = [s.name for s in v.servos]
    ok = (
        v.n_motors == 4
        and names == ["phi2", "phi4", "theta2", "theta4"]
        and [r.tilt_model for r in v.rotors] == ["none", "thesis", "none", "thesis"]
    )
    if not ok:
        raise UserError(
            f"vehicle {v.name!r}: the thesis formulas need the ALIV3 layout "
            "(4 rotors in '+', rotors 2 and 4 tilting, servos phi2, phi4, theta2, theta4)"
        )


def controllability_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[B, AB, ..., A^(n-1) B] (section 4.2)."""
    blocks = [b]
    for _ in range(a.shape[0] - 1):
        blocks.append(a @ blocks[-1])
    return np.hstack(blocks)


def observability_matrix(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """[C; CA; ...; C A^(n-1)] (section 4.2)."""
    blocks = [c]
    for _ in range(a.shape[0] - 1):
        blocks.append(blocks[-1] @ a)
    return np.vstack(blocks)


def measurement_matrix(names: list[str] = MEASURED) -> np.ndarray:
    """C selecting the named states."""
    c = np.zeros((len(names), 12))
    for i, n in enumerate(names):
        c[i, STATE_NAMES.index(n)] = 1.0
    return c


def max_relative_error(numeric: np.ndarray, analytic: np.ndarray) -> float:
    """Largest entry-wise relative difference; entries below 1e-6 of their row's largest
    (zero analytically) are compared with that floor, not with themselves."""
    scale = np.maximum(np.abs(analytic), 1e-6 * np.max(np.abs(analytic), axis=1, keepdims=True))
    scale = np.where(scale > 0, scale, 1.0)
    return float(np.max(np.abs(numeric - analytic) / scale))


@dataclass(frozen=True)
class LinearModel:
    """The linearised vehicle at hover (section 2.8.2)."""

    trim: Trim
    A: np.ndarray  #: 12 x 12, analytic (with gravity coupling)
    B: np.ndarray  #: 12 x n_actuators, analytic
    Bv: np.ndarray  #: 6 x n_actuators, rows p', q', r', u', v', w' (body), per us
    effectiveness: np.ndarray  #: 6 x n_actuators, rows Mx, My, Mz (N m/us), Fx, Fy, Fz (N/us)
    A_numeric: np.ndarray
    B_numeric: np.ndarray
    controllability_rank: int
    observability_rank: int
    bv_analytic_vs_numeric_max_rel_error: float
    a_analytic_vs_numeric_max_abs_error: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]


def linearize(v: Vehicle) -> LinearModel:
    """Trim, A, B, Bv and effectiveness at hover, analytic and numerical, with ranks."""
    trim = hover_trim(v)
    a, b, e = analytic_ab(v, trim)
    bv = np.vstack([b[0:3], e[3:6] / v.mass])
    an, bn = numerical_jacobians(v, trim)
    rank_c = int(np.linalg.matrix_rank(controllability_matrix(a, b)))
    rank_o = int(np.linalg.matrix_rank(observability_matrix(a, measurement_matrix())))
    return LinearModel(
        trim=trim,
        A=a,
        B=b,
        Bv=bv,
        effectiveness=e,
        A_numeric=an,
        B_numeric=bn,
        controllability_rank=rank_c,
        observability_rank=rank_o,
        bv_analytic_vs_numeric_max_rel_error=max_relative_error(bn[0:6], b[0:6]),
        a_analytic_vs_numeric_max_abs_error=float(np.max(np.abs(an - a))),
        state_names=tuple(STATE_NAMES),
        input_names=tuple(v.actuator_names),
    )
