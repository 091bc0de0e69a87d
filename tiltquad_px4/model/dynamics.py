"""Forces, moments and rigid-body dynamics of a tilt-rotor multicopter (sections 2.4-2.5).

NED world frame, FRD body frame. The state integrated by the plant is

    [x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, w_1..w_N, a_1..a_S, held_1..held_S]

(position and velocity NED; quaternion body->NED; body rates; motor speeds; servo angles;
the PWM each servo holds inside its dead band). Euler angles are offered at the interface.
The rotors' wrench is joined by the body's quadratic drag on the velocity relative to the air
(the vehicle's ``[drag]`` table; the wind, NED, is held over the step like the PWM).
The step is a fixed-step RK4 with the PWM held over the step (zero-order hold), then the
quaternion is renormalised and ground contact is applied: with a ``[landing_gear]`` each foot
in the ground gets a spring-damper normal force and a lateral friction force over the step
(the vehicle rests level at z = 0 on its compressed legs); without one the ground is rigid at z = 0
and the vehicle rests on it (level, at rest) whenever it would pass through it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import config as numba_config
from numba import get_thread_id, njit, prange

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.actuators import (
    M_TAU,
    S_RATE,
    S_TAU,
    motor_row,
    motor_speed_command,
    servo_angle_target,
    servo_hold,
    servo_row,
)
from tiltquad_px4.model.rotations import (
    body_to_ned,
    cross3,
    euler_from_quaternion,
    ned_to_body,
    ned_to_body3,
    quaternion_from_euler,
    quaternion_of,
    quaternion_rate,
    rotate_about,
    rotation_from_euler,  # noqa: F401  (still imported from here by the bridge's tests)
    rotation_matrix,
    yaw_of,
)
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["B_LEN", "B_WIND", "BatchPlant", "check_landing_gear", "drag_force", "forces_moments",
           "initial_state", "NSTATE_RIGID", "Plant", "plant_step", "PlantArrays",
           "R_AX0", "R_LEN", "R_POS", "R_SPIN", "R_TAX0", "R_TAX1", "rhs", "step_mean",
           "thrust_direction", "thrust_directions", "WS_ROWS"]

if TYPE_CHECKING:  # the trim is computed in linear, which builds on this module
    from tiltquad_px4.model.linear import Trim

TILT_NONE, TILT_THESIS, TILT_GIMBAL = 0, 1, 2
_TILT_CODE = {"none": TILT_NONE, "thesis": TILT_THESIS, "gimbal": TILT_GIMBAL}

# rotor row layout
R_POS = 0  # 3: position
R_AX0 = 3  # 3: thrust axis at zero tilt
R_SPIN = 6  # +1 ccw (seen from above), -1 cw
R_KT, R_KQ, R_MODEL, R_NTILT, R_SERVO0, R_SERVO1 = 7, 8, 9, 10, 11, 12
R_TAX0 = 13  # 3: first (outer) tilt axis
R_TAX1 = 16  # 3: second (inner) tilt axis
R_LEN = 19

# body row layout: mass, gravity, inertia (9), inverse inertia (9), drag 1/2 rho cd A (3),
# wind NED (3), then the landing gear: number of legs (0: rigid ground), stiffness, damping,
# friction, lateral damping, the legs' compression at rest (m g / (n k)), feet (3 each);
# B_LEN: the fixed part before the gear
B_M, B_G, B_I, B_IINV, B_DRAG, B_WIND, B_LEN = 0, 1, 2, 11, 20, 23, 26
B_NLEG, B_GK, B_GC, B_GMU, B_GCT, B_GREST, B_FEET = 26, 27, 28, 29, 30, 31, 32

NSTATE_RIGID = 13


class PlantArrays:
    """The vehicle packed into float arrays for the compiled kernels."""

    def __init__(self, v: Vehicle):
        self.n_motors = v.n_motors
        self.n_servos = v.n_servos
        self.n_state = NSTATE_RIGID + v.n_motors + 2 * v.n_servos
        gear = v.landing_gear
        n_legs = 0 if gear is None else len(gear.legs)
        body = np.zeros(B_FEET + 3 * n_legs)
        if gear is not None:
            body[B_NLEG : B_FEET] = (n_legs, gear.stiffness, gear.damping, gear.friction,
                                     gear.lateral_damping,
                                     v.mass * v.gravity / (n_legs * gear.stiffness))
            body[B_FEET:] = np.ravel(gear.legs)
        body[B_M] = v.mass
        body[B_G] = v.gravity
        body[B_I : B_I + 9] = v.inertia.ravel()
        body[B_IINV : B_IINV + 9] = np.linalg.inv(v.inertia).ravel()
        body[B_DRAG : B_DRAG + 3] = v.drag.coefficients
        self.body = body
        rot = np.zeros((v.n_motors, R_LEN))
        for i, r in enumerate(v.rotors):
            rot[i, R_POS : R_POS + 3] = r.position
            rot[i, R_AX0 : R_AX0 + 3] = r.thrust_axis
            rot[i, R_SPIN] = 1.0 if r.spin == "ccw" else -1.0
            rot[i, R_KT] = r.propeller.kt
            rot[i, R_KQ] = r.propeller.kq
            rot[i, R_MODEL] = _TILT_CODE[r.tilt_model]
            rot[i, R_NTILT] = len(r.tilts)
            for k, t in enumerate(r.tilts):
                rot[i, R_SERVO0 + k] = v.servo_index(t.servo)
                rot[i, R_TAX0 + 3 * k : R_TAX0 + 3 * k + 3] = t.axis
        self.rotors = rot
        self.motors = np.array([motor_row(r.motor) for r in v.rotors]).reshape(v.n_motors, 7)
        self.servos = np.array([servo_row(s) for s in v.servos]).reshape(v.n_servos, 10)


# --------------------------------------------------------------------------- kernels


@njit(cache=True, inline='always')
def thrust_direction(rotors: np.ndarray, i: int, alpha: np.ndarray,
                      a0: int) -> tuple[float, float, float]:
    """Unit-thrust direction of rotor ``i`` in body axes; servo j's angle is alpha[a0 + j].

    "thesis": eq. 2.5.14, (-s(theta) c(phi), s(phi) c(theta), -c(theta) c(phi));
    "gimbal": R(axis_1, a_1) R(axis_2, a_2) thrust_axis (first tilt outer).
    """
    model = int(rotors[i, R_MODEL])
    if model == TILT_THESIS:
        phi = alpha[a0 + int(rotors[i, R_SERVO0])]
        th = alpha[a0 + int(rotors[i, R_SERVO1])]
        cf = math.cos(phi)
        ct = math.cos(th)
        return -math.sin(th) * cf, math.sin(phi) * ct, -ct * cf
    nx, ny, nz = rotors[i, R_AX0], rotors[i, R_AX0 + 1], rotors[i, R_AX0 + 2]
    if model == TILT_GIMBAL:
        for k in range(int(rotors[i, R_NTILT]) - 1, -1, -1):
            o = R_TAX0 + 3 * k
            nx, ny, nz = rotate_about(rotors[i, o], rotors[i, o + 1], rotors[i, o + 2],
                                      alpha[a0 + int(rotors[i, R_SERVO0 + k])], nx, ny, nz)
    return nx, ny, nz


@njit(cache=True, inline='always')
def _wrench(rotors: np.ndarray, x: np.ndarray, w0: int,
            a0: int) -> tuple[float, float, float, float, float, float]:
    """Body force and moment (fx, fy, fz, mx, my, mz) of all rotors (eqs. 2.4.1, 2.5.14,
    2.5.16); motor i's speed is x[w0 + i], servo j's angle x[a0 + j].

    Each rotor adds T n and r x (T n), plus its reaction torque -spin Q n, which turns with
    the rotor (spin +1 ccw seen from above, -1 cw).
    """
    fx = fy = fz = mx = my = mz = 0.0
    for i in range(rotors.shape[0]):
        w2 = x[w0 + i] * x[w0 + i]
        t = rotors[i, R_KT] * w2
        s = -rotors[i, R_SPIN] * rotors[i, R_KQ] * w2
        nx, ny, nz = thrust_direction(rotors, i, x, a0)
        tx, ty, tz = t * nx, t * ny, t * nz
        rx, ry, rz = rotors[i, R_POS], rotors[i, R_POS + 1], rotors[i, R_POS + 2]
        fx += tx
        fy += ty
        fz += tz
        cx, cy, cz = cross3(rx, ry, rz, tx, ty, tz)
        mx += cx + s * nx
        my += cy + s * ny
        mz += cz + s * nz
    return fx, fy, fz, mx, my, mz


@njit(cache=True, inline='always')
def _drag(body: np.ndarray, qw: float, qx: float, qy: float, qz: float, vx: float,
          vy: float, vz: float) -> tuple[float, float, float]:
    """Body drag force (FRD) -1/2 rho cd A_i |u_i| u_i, u the body-axes velocity relative to
    the air: S^T (v - v_wind) (eq. 2.5.9)."""
    ux, uy, uz = ned_to_body3(qw, qx, qy, qz, vx - body[B_WIND], vy - body[B_WIND + 1],
                              vz - body[B_WIND + 2])
    return (-body[B_DRAG] * abs(ux) * ux, -body[B_DRAG + 1] * abs(uy) * uy,
            -body[B_DRAG + 2] * abs(uz) * uz)


@njit(cache=True)
def rhs(x: np.ndarray, w_cmd: np.ndarray, a_tgt: np.ndarray, body: np.ndarray,
         rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, dx: np.ndarray) -> None:
    """State derivative: eqs. 2.5.10, 2.5.15 (rotor force plus body drag), 2.5.17
    (quaternion kinematics), 2.3.4, 2.3.5."""
    nm = rotors.shape[0]
    ns = servos.shape[0]
    fx, fy, fz, mx, my, mz = _wrench(rotors, x, 13, 13 + nm)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    dfx, dfy, dfz = _drag(body, qw, qx, qy, qz, x[3], x[4], x[5])
    fx += dfx
    fy += dfy
    fz += dfz
    inv_m = 1.0 / body[B_M]
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    # R F / m + g (eq. 2.5.15), R from the quaternion; quaternion kinematics
    ax, ay, az = body_to_ned(qw, qx, qy, qz, fx, fy, fz)
    dx[3] = ax * inv_m
    dx[4] = ay * inv_m
    dx[5] = az * inv_m + body[B_G]
    p, q, rr = x[10], x[11], x[12]
    dx[6], dx[7], dx[8], dx[9] = quaternion_rate(qw, qx, qy, qz, p, q, rr)
    hx = body[B_I] * p + body[B_I + 1] * q + body[B_I + 2] * rr
    hy = body[B_I + 3] * p + body[B_I + 4] * q + body[B_I + 5] * rr
    hz = body[B_I + 6] * p + body[B_I + 7] * q + body[B_I + 8] * rr
    # Euler: I w' = M - w x (I w)   (eq. 2.5.17)
    gx, gy, gz = cross3(p, q, rr, hx, hy, hz)
    ex = mx - gx
    ey = my - gy
    ez = mz - gz
    iv = B_IINV
    dx[10] = body[iv] * ex + body[iv + 1] * ey + body[iv + 2] * ez
    dx[11] = body[iv + 3] * ex + body[iv + 4] * ey + body[iv + 5] * ez
    dx[12] = body[iv + 6] * ex + body[iv + 7] * ey + body[iv + 8] * ez
    for i in range(nm):  # eq. 2.3.4
        dx[13 + i] = (w_cmd[i] - x[13 + i]) / motors[i, M_TAU]
    for j in range(ns):  # eq. 2.3.5 with the rate limit
        k = 13 + nm + j
        rate = (a_tgt[j] - x[k]) / servos[j, S_TAU]
        lim = servos[j, S_RATE]
        dx[k] = lim if rate > lim else (-lim if rate < -lim else rate)
        dx[k + ns] = 0.0


#: rows of the step workspace: k1, k2, k3, k4, trial state, motor/servo commands
WS_ROWS = 6


@njit(cache=True)
def _step(x: np.ndarray, pwm: np.ndarray, dt: float, body: np.ndarray, rotors: np.ndarray,
          motors: np.ndarray, servos: np.ndarray, acc: np.ndarray, ws: np.ndarray) -> None:
    """One plant step in place: actuator inputs, RK4, renormalise, ground contact.

    ``acc`` receives the mean NED acceleration (3) and body angular acceleration (3) over
    the step, ground reaction included. ``ws`` is a (WS_ROWS, n_state) workspace.
    """
    nm = rotors.shape[0]
    ns = servos.shape[0]
    n = x.shape[0]
    k1, k2, k3, k4, xt, cmd = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5]
    w_cmd = cmd[0:nm]
    a_tgt = cmd[nm : nm + ns]
    for i in range(nm):
        w_cmd[i] = motor_speed_command(pwm[i], motors[i])
    hb = 13 + nm + ns
    for j in range(ns):
        x[hb + j] = servo_hold(pwm[nm + j], x[hb + j], servos[j])
        a_tgt[j] = servo_angle_target(x[hb + j], servos[j])
    v0x, v0y, v0z = x[3], x[4], x[5]
    w0x, w0y, w0z = x[10], x[11], x[12]
    gear = _gear_force(x, body)
    rhs(x, w_cmd, a_tgt, body, rotors, motors, servos, k1)
    h = 0.5 * dt
    for i in range(n):
        xt[i] = x[i] + h * k1[i]
    rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k2)
    for i in range(n):
        xt[i] = x[i] + h * k2[i]
    rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k3)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k4)
    c = dt / 6.0
    for i in range(n):
        x[i] += c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn
    for i in range(13, 13 + nm):
        if x[i] < 0.0:
            x[i] = 0.0
    if body[B_NLEG] == 0.0:
        _rigid_ground(x)
    else:   # the reaction's mean over the step (trapezoid: at its start and at a trial end)
        for i in range(n):
            xt[i] = x[i]
        _gear_reaction(xt, dt, body, gear)
        g1 = _gear_force(xt, body)
        _gear_reaction(x, dt, body, (0.5 * (gear[0] + g1[0]), 0.5 * (gear[1] + g1[1]),
                                     0.5 * (gear[2] + g1[2]), 0.5 * (gear[3] + g1[3]),
                                     0.5 * (gear[4] + g1[4]), 0.5 * (gear[5] + g1[5])))
    inv = 1.0 / dt
    acc[0] = (x[3] - v0x) * inv
    acc[1] = (x[4] - v0y) * inv
    acc[2] = (x[5] - v0z) * inv
    acc[3] = (x[10] - w0x) * inv
    acc[4] = (x[11] - w0y) * inv
    acc[5] = (x[12] - w0z) * inv


#: the compiled step under a public name, for the batched closed loop (sim.batch_kernels)
plant_step = _step


@njit(cache=True, inline='always')
def _gear_reaction(x: np.ndarray, dt: float, body: np.ndarray,
                   f: tuple[float, float, float, float, float, float]) -> None:
    """Add the landing gear's reaction ``f`` (the mean of :func:`_gear_force` at the start of
    the step and at its trial end), held over the step of ``dt``: a constant acceleration,
    integrated exactly in position and velocity, and a constant angular acceleration."""
    fx, fy, fz, mx, my, mz = f
    if fz == 0.0:
        return
    h = dt / body[B_M]
    x[0] += 0.5 * dt * fx * h
    x[1] += 0.5 * dt * fy * h
    x[2] += 0.5 * dt * fz * h
    x[3] += fx * h
    x[4] += fy * h
    x[5] += fz * h
    iv = B_IINV
    x[10] += dt * (body[iv] * mx + body[iv + 1] * my + body[iv + 2] * mz)
    x[11] += dt * (body[iv + 3] * mx + body[iv + 4] * my + body[iv + 5] * mz)
    x[12] += dt * (body[iv + 6] * mx + body[iv + 7] * my + body[iv + 8] * mz)


@njit(cache=True, inline='always')
def _gear_force(x: np.ndarray,
                body: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Ground reaction on the feet: NED force (fx, fy, fz) and body moment (mx, my, mz).

    A foot at p (body) is ``d = z + (R p)_z - p_z + d_rest`` below the ground (the vehicle
    rests level at z = 0 with every leg compressed by d_rest = m g / (n k)); its normal force is
    k d + c d' (>= 0, upward) and its lateral force -c_t v_t, at most ``friction`` times the
    normal force (Coulomb), with the foot's velocity v + R (Omega x p) (eq. 2.5.15's rigid
    body seen at the foot).
    """
    if body[B_NLEG] == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    k, c, mu, ct = body[B_GK], body[B_GC], body[B_GMU], body[B_GCT]
    fx = fy = fz = mx = my = mz = 0.0
    for i in range(int(body[B_NLEG])):
        o = B_FEET + 3 * i
        px, py, pz = body[o], body[o + 1], body[o + 2]
        wx, wy, wz = body_to_ned(qw, qx, qy, qz, px, py, pz)
        d = x[2] + wz - pz + body[B_GREST]
        if d <= 0.0:
            continue
        ox, oy, oz = cross3(x[10], x[11], x[12], px, py, pz)
        ux, uy, uz = body_to_ned(qw, qx, qy, qz, ox, oy, oz)
        normal = k * d + c * (x[5] + uz)
        if normal <= 0.0:
            continue
        tx = -ct * (x[3] + ux)
        ty = -ct * (x[4] + uy)
        lateral = math.sqrt(tx * tx + ty * ty)
        if lateral > mu * normal:
            tx *= mu * normal / lateral
            ty *= mu * normal / lateral
        fx += tx
        fy += ty
        fz -= normal
        bx, by, bz = ned_to_body3(qw, qx, qy, qz, tx, ty, -normal)
        cx, cy, cz = cross3(px, py, pz, bx, by, bz)
        mx += cx
        my += cy
        mz += cz
    return fx, fy, fz, mx, my, mz


@njit(cache=True, inline='always')
def _rigid_ground(x: np.ndarray) -> None:
    """Ground at z = 0 (NED): a vehicle that would pass through it rests on it, level, at
    rest, keeping its heading; one moving up (taking off) is left free."""
    if x[2] < 0.0:
        return
    x[2] = 0.0
    if x[5] < 0.0:
        return
    yaw = yaw_of(x[6], x[7], x[8], x[9])
    x[6], x[7], x[8], x[9] = quaternion_of(0.0, 0.0, yaw)
    for i in (3, 4, 5, 10, 11, 12):
        x[i] = 0.0


@njit(cache=True)
def _step_n(x: np.ndarray, pwm: np.ndarray, dt: float, nsteps: int, body: np.ndarray,
            rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, acc: np.ndarray,
            ws: np.ndarray) -> None:
    for _ in range(nsteps):
        _step(x, pwm, dt, body, rotors, motors, servos, acc, ws)


@njit(cache=True)
def step_mean(x: np.ndarray, pwm: np.ndarray, dt: float, nsteps: int, body: np.ndarray,
              rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, acc: np.ndarray,
              ws: np.ndarray, mean: np.ndarray) -> None:
    """``nsteps`` plant steps; ``mean`` receives the means over them of the specific force
    R^T (a - g) in body axes (eq. 2.6.1, one term per step, 3), of the body rates (3) and the
    angular acceleration (the rate change over the steps divided by their duration, 3)."""
    for i in range(9):
        mean[i] = 0.0
    p0, q0, r0 = x[10], x[11], x[12]
    for _ in range(nsteps):
        _step(x, pwm, dt, body, rotors, motors, servos, acc, ws)
        fx, fy, fz = ned_to_body3(x[6], x[7], x[8], x[9], acc[0], acc[1], acc[2] - body[B_G])
        mean[0] += fx
        mean[1] += fy
        mean[2] += fz
        mean[3] += x[10]
        mean[4] += x[11]
        mean[5] += x[12]
    for i in range(6):
        mean[i] /= nsteps
    t = 1.0 / (nsteps * dt)
    mean[6] = (x[10] - p0) * t
    mean[7] = (x[11] - q0) * t
    mean[8] = (x[12] - r0) * t


@njit(cache=True, parallel=True)
def _step_batch(xb: np.ndarray, pwmb: np.ndarray, dt: float, nsteps: int, body: np.ndarray,
                rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray,
                accb: np.ndarray, wsb: np.ndarray) -> None:
    """Step every vehicle of a batch with the same arithmetic as one; vehicles are shared
    out over numba's threads (each thread has its workspace ``wsb[thread]``)."""
    for b in prange(xb.shape[0]):
        ws = wsb[get_thread_id()]
        for _ in range(nsteps):
            _step(xb[b], pwmb[b], dt, body, rotors, motors, servos, accb[b], ws)


# --------------------------------------------------------------------------- public API


def forces_moments(
    v: Vehicle | PlantArrays, motor_speeds: np.ndarray, servo_angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Body force (N) and moment (N m) of the rotors, eqs. 2.4.1 / 2.5.14 / 2.5.16.

    Gravity is not included (eq. 2.4.1c's m g belongs to the inertial frame, eq. 2.5.15).
    """
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    x = np.concatenate([np.asarray(motor_speeds, dtype=np.float64).reshape(-1),
                        np.asarray(servo_angles, dtype=np.float64).reshape(-1)])
    w = _wrench(arr.rotors, x, 0, arr.n_motors)
    return np.array(w[0:3]), np.array(w[3:6])


def drag_force(v: Vehicle | PlantArrays, quaternion: np.ndarray, velocity_ned: np.ndarray,
               wind_ned: np.ndarray = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Body drag force [N, FRD] at a NED velocity in a NED wind (the plant's drag term)."""
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    body = arr.body.copy()
    body[B_WIND : B_WIND + 3] = wind_ned
    qw, qx, qy, qz = (float(c) for c in quaternion)
    vx, vy, vz = (float(c) for c in velocity_ned)
    return np.array(_drag(body, qw, qx, qy, qz, vx, vy, vz))


def thrust_directions(v: Vehicle | PlantArrays, servo_angles: np.ndarray) -> np.ndarray:
    """Unit-thrust direction of every rotor (n_motors x 3), body axes."""
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    out = np.empty((arr.n_motors, 3))
    alpha = np.asarray(servo_angles, dtype=np.float64).reshape(-1)
    for i in range(arr.n_motors):
        out[i] = thrust_direction(arr.rotors, i, alpha, 0)
    return out


def initial_state(
    v: Vehicle | PlantArrays,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
    motor_speeds: np.ndarray | None = None,
    servo_pwm: np.ndarray | None = None,
) -> np.ndarray:
    """A full plant state vector; servos at ``servo_pwm`` (default trim) and settled there."""
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    nm, ns = arr.n_motors, arr.n_servos
    x = np.zeros(arr.n_state)
    x[0:3] = position
    x[3:6] = velocity
    x[6:10] = quaternion_from_euler(*euler)
    x[10:13] = rates
    if motor_speeds is not None:
        x[13 : 13 + nm] = motor_speeds
    held = arr.servos[:, 2].copy() if servo_pwm is None else np.asarray(servo_pwm, float)
    x[13 + nm + ns :] = held
    for j in range(ns):
        x[13 + nm + j] = servo_angle_target(float(held[j]), arr.servos[j])
    return x


def check_landing_gear(vehicle: Vehicle, dt: float) -> None:
    """Refuse a landing gear too stiff, too damped or too little damped for the step ``dt``.

    The gear's reaction is evaluated at the start of each step and held over it (explicit):
    accurate and stable while the vertical mode's omega dt = sqrt(n k / m) dt <= 0.2, its
    damping n c dt / m <= 0.5 and its damping ratio zeta >= omega dt (ALIV3's gear: 0.056,
    0.11 and zeta = 0.99 with dt = 1 ms).

    Raises
    ------
    UserError
        Naming the vehicle and the key to change.
    """
    gear = vehicle.landing_gear
    if gear is None:
        return
    n = len(gear.legs)
    omega_dt = math.sqrt(n * gear.stiffness / vehicle.mass) * dt
    damp_dt = n * max(gear.damping, gear.lateral_damping) * dt / vehicle.mass
    if omega_dt > 0.2 or damp_dt > 0.5:
        raise UserError(
            f"{vehicle.name}: landing_gear: too stiff or damped for a {dt * 1e3:g} ms plant "
            f"step (sqrt(n k / m) dt = {omega_dt:.3g} must be <= 0.2, n c dt / m = "
            f"{damp_dt:.3g} <= 0.5): lower stiffness / damping / lateral_damping")
    zeta = n * gear.damping / (2.0 * math.sqrt(n * gear.stiffness * vehicle.mass))
    if zeta < omega_dt:
        raise UserError(
            f"{vehicle.name}: landing_gear.damping: damping ratio {zeta:.3g} is below "
            f"{omega_dt:.3g} (sqrt(n k / m) dt): the legs would ring; raise the damping")


class Plant:
    """One vehicle: actuators + rigid body + ground, stepped at a fixed ``dt`` with RK4.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle description.
    dt : float
        Plant step, s (1 ms default).
    """

    def __init__(self, vehicle: Vehicle, dt: float = 0.001):
        if not dt > 0:
            raise ValueError("dt must be > 0")
        check_landing_gear(vehicle, dt)
        self.vehicle = vehicle
        self.arrays = PlantArrays(vehicle)
        self.dt = float(dt)
        self.time = 0.0
        self.state = initial_state(self.arrays)
        self._acc = np.zeros(6)
        self._pwm = np.zeros(vehicle.n_actuators)
        self._ws = np.zeros((WS_ROWS, self.arrays.n_state))
        a = self.arrays
        self._params = (a.body, a.rotors, a.motors, a.servos)

    def reset(
        self,
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        euler: tuple[float, float, float] = (0.0, 0.0, 0.0),
        velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
        trim: Trim | None = None,
    ) -> None:
        """Set the state; with a hover ``trim`` (:class:`~tiltquad_px4.model.linear.Trim`)
        the motors spin at its speeds and the servos hold its PWM.
        """
        speeds = None
        servo_pwm = None
        if trim is not None:
            speeds = trim.omega
            servo_pwm = trim.pwm[self.vehicle.n_motors :]
        self.state = initial_state(
            self.arrays, position, euler, velocity, rates, speeds, servo_pwm
        )
        self.time = 0.0
        self._acc[:] = 0.0

    def set_wind(self, wind_ned: np.ndarray) -> None:
        """The NED air velocity [m/s] from now on (held over the steps until changed)."""
        self.arrays.body[B_WIND : B_WIND + 3] = wind_ned

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt`` with the actuator commands ``pwm`` (us) held."""
        body, rotors, motors, servos = self._params
        if type(pwm) is not np.ndarray or pwm.dtype != np.float64:
            self._pwm[:] = pwm
            pwm = self._pwm
        _step_n(self.state, pwm, self.dt, n, body, rotors, motors, servos, self._acc, self._ws)
        self.time += n * self.dt

    # views of the state
    @property
    def position(self) -> np.ndarray:
        return self.state[0:3]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[3:6]

    @property
    def quaternion(self) -> np.ndarray:
        return self.state[6:10]

    @property
    def rates(self) -> np.ndarray:
        return self.state[10:13]

    @property
    def motor_speeds(self) -> np.ndarray:
        return self.state[13 : 13 + self.arrays.n_motors]

    @property
    def servo_angles(self) -> np.ndarray:
        nm, ns = self.arrays.n_motors, self.arrays.n_servos
        return self.state[13 + nm : 13 + nm + ns]

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw), rad."""
        return euler_from_quaternion(self.quaternion)

    @property
    def rotation(self) -> np.ndarray:
        """Body->NED rotation matrix."""
        return rotation_matrix(self.quaternion)

    @property
    def acceleration(self) -> np.ndarray:
        """Mean NED acceleration over the last step (ground reaction included), m/s^2."""
        return self._acc[0:3]

    @property
    def angular_acceleration(self) -> np.ndarray:
        """Mean body angular acceleration over the last step, rad/s^2."""
        return self._acc[3:6]

    @property
    def step_accelerations(self) -> np.ndarray:
        """:attr:`acceleration` and :attr:`angular_acceleration` of the last step, (6,)."""
        return self._acc

    @property
    def on_ground(self) -> bool:
        """At the resting height z = 0 (NED), to within rounding (1 um)."""
        return bool(self.state[2] >= -1e-6)

    def specific_force(self) -> np.ndarray:
        """What an ideal accelerometer at the CG reads: R^T (a - g), body FRD (eq. 2.6.1)."""
        return np.array(self.specific_force_floats())

    def specific_force_floats(self) -> tuple[float, float, float]:
        """:meth:`specific_force` as three plain floats (one sample: no array to build)."""
        ax, ay, az = self._acc[0:3].tolist()
        return ned_to_body(self.state[6:10], (ax, ay, az - self.vehicle.gravity))


class BatchPlant:
    """``n`` copies of one vehicle stepped together; row b of ``state`` is vehicle b.

    Each vehicle follows exactly the same arithmetic as :class:`Plant`.
    """

    def __init__(self, vehicle: Vehicle, n: int, dt: float = 0.001):
        check_landing_gear(vehicle, dt)
        self.vehicle = vehicle
        self.arrays = PlantArrays(vehicle)
        self.dt = float(dt)
        self.time = 0.0
        self.state = np.tile(initial_state(self.arrays), (n, 1))
        self.acc = np.zeros((n, 6))
        # one step workspace per numba thread (as many as numba can ever run)
        self._ws = np.zeros((numba_config.NUMBA_NUM_THREADS, WS_ROWS, self.arrays.n_state))

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        """Advance every vehicle ``n`` steps; ``pwm`` is (n_vehicles, n_actuators) us."""
        a = self.arrays
        pwm = np.ascontiguousarray(pwm, dtype=np.float64)
        _step_batch(self.state, pwm, self.dt, int(n), a.body, a.rotors, a.motors, a.servos,
                    self.acc, self._ws)
        self.time += n * self.dt
