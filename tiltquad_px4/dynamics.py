"""Forces, moments and rigid-body dynamics of a tilt-rotor multicopter (sections 2.4-2.5).

NED world frame, FRD body frame. The state integrated by the plant is

    [x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, w_1..w_N, a_1..a_S, held_1..held_S]

(position and velocity NED; quaternion body->NED; body rates; motor speeds; servo angles;
the PWM each servo holds inside its dead band). Euler angles are offered at the interface.
The step is a fixed-step RK4 with the PWM held over the step (zero-order hold), then the
quaternion is renormalised and ground contact is applied: the ground is z = 0 and the vehicle
rests on it (level, at rest) whenever it would pass through it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tiltquad_px4.actuators import (
    motor_row,
    motor_speed_command,
    motor_speed_rate,
    servo_angle_rate,
    servo_angle_target,
    servo_hold,
    servo_row,
)
from tiltquad_px4.vehicle import Vehicle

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

# body row layout: mass, gravity, inertia (9), inverse inertia (9)
B_M, B_G, B_I, B_IINV, B_LEN = 0, 1, 2, 11, 20

NSTATE_RIGID = 13


class PlantArrays:
    """The vehicle packed into float arrays for the compiled kernels."""

    def __init__(self, v: Vehicle):
        self.n_motors = v.n_motors
        self.n_servos = v.n_servos
        self.n_state = NSTATE_RIGID + v.n_motors + 2 * v.n_servos
        body = np.zeros(B_LEN)
        body[B_M] = v.mass
        body[B_G] = v.gravity
        body[B_I : B_I + 9] = v.inertia.ravel()
        body[B_IINV : B_IINV + 9] = np.linalg.inv(v.inertia).ravel()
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


@njit(cache=True)
def _rotate_about(axis: np.ndarray, angle: float, v: np.ndarray, out: np.ndarray) -> None:
    """Rodrigues' rotation of v about the unit ``axis`` by ``angle`` (right hand)."""
    c = math.cos(angle)
    s = math.sin(angle)
    kx, ky, kz = axis[0], axis[1], axis[2]
    dot = kx * v[0] + ky * v[1] + kz * v[2]
    cx = ky * v[2] - kz * v[1]
    cy = kz * v[0] - kx * v[2]
    cz = kx * v[1] - ky * v[0]
    out[0] = v[0] * c + cx * s + kx * dot * (1.0 - c)
    out[1] = v[1] * c + cy * s + ky * dot * (1.0 - c)
    out[2] = v[2] * c + cz * s + kz * dot * (1.0 - c)


@njit(cache=True)
def _thrust_direction(row: np.ndarray, alpha: np.ndarray, out: np.ndarray) -> None:
    """Unit-thrust direction of one rotor in body axes for the servo angles ``alpha``.

    "thesis": eq. 2.5.14, (-s(theta) c(phi), s(phi) c(theta), -c(theta) c(phi));
    "gimbal": R(axis_1, a_1) R(axis_2, a_2) thrust_axis (first tilt outer).
    """
    model = int(row[R_MODEL])
    if model == TILT_NONE:
        out[0] = row[R_AX0]
        out[1] = row[R_AX0 + 1]
        out[2] = row[R_AX0 + 2]
    elif model == TILT_THESIS:
        phi = alpha[int(row[R_SERVO0])]
        th = alpha[int(row[R_SERVO1])]
        out[0] = -math.sin(th) * math.cos(phi)
        out[1] = math.sin(phi) * math.cos(th)
        out[2] = -math.cos(th) * math.cos(phi)
    else:
        tmp = np.empty(3)
        out[0] = row[R_AX0]
        out[1] = row[R_AX0 + 1]
        out[2] = row[R_AX0 + 2]
        for k in range(int(row[R_NTILT]) - 1, -1, -1):
            a = alpha[int(row[R_SERVO0 + k])]
            _rotate_about(row[R_TAX0 + 3 * k : R_TAX0 + 3 * k + 3], a, out, tmp)
            out[0] = tmp[0]
            out[1] = tmp[1]
            out[2] = tmp[2]


@njit(cache=True)
def _wrench(rotors: np.ndarray, omega: np.ndarray, alpha: np.ndarray,
            force: np.ndarray, moment: np.ndarray) -> None:
    """Body force and moment of all rotors (eqs. 2.4.1, 2.5.14, 2.5.16).

    Each rotor adds T n and r x (T n), plus its reaction torque -spin Q n, which turns with
    the rotor (spin +1 ccw seen from above, -1 cw).
    """
    n = np.empty(3)
    force[:] = 0.0
    moment[:] = 0.0
    for i in range(rotors.shape[0]):
        row = rotors[i]
        w = omega[i]
        t = row[R_KT] * w * w
        q = row[R_KQ] * w * w
        _thrust_direction(row, alpha, n)
        fx, fy, fz = t * n[0], t * n[1], t * n[2]
        rx, ry, rz = row[R_POS], row[R_POS + 1], row[R_POS + 2]
        force[0] += fx
        force[1] += fy
        force[2] += fz
        s = -row[R_SPIN] * q
        moment[0] += ry * fz - rz * fy + s * n[0]
        moment[1] += rz * fx - rx * fz + s * n[1]
        moment[2] += rx * fy - ry * fx + s * n[2]


@njit(cache=True)
def _rotation(qw: float, qx: float, qy: float, qz: float, r: np.ndarray) -> None:
    """Body->NED rotation matrix of a unit quaternion (equals S of eq. 2.5.9, corrected)."""
    r[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    r[0, 1] = 2.0 * (qx * qy - qw * qz)
    r[0, 2] = 2.0 * (qx * qz + qw * qy)
    r[1, 0] = 2.0 * (qx * qy + qw * qz)
    r[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    r[1, 2] = 2.0 * (qy * qz - qw * qx)
    r[2, 0] = 2.0 * (qx * qz - qw * qy)
    r[2, 1] = 2.0 * (qy * qz + qw * qx)
    r[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)


@njit(cache=True)
def _rhs(x: np.ndarray, w_cmd: np.ndarray, a_tgt: np.ndarray, body: np.ndarray,
         rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, dx: np.ndarray) -> None:
    """State derivative: eqs. 2.5.10, 2.5.15, 2.5.17 (quaternion kinematics), 2.3.4, 2.3.5."""
    nm = rotors.shape[0]
    ns = servos.shape[0]
    omega = x[13 : 13 + nm]
    alpha = x[13 + nm : 13 + nm + ns]
    f = np.empty(3)
    m = np.empty(3)
    _wrench(rotors, omega, alpha, f, m)
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    r = np.empty((3, 3))
    _rotation(qw, qx, qy, qz, r)
    mass = body[B_M]
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = (r[0, 0] * f[0] + r[0, 1] * f[1] + r[0, 2] * f[2]) / mass
    dx[4] = (r[1, 0] * f[0] + r[1, 1] * f[1] + r[1, 2] * f[2]) / mass
    dx[5] = (r[2, 0] * f[0] + r[2, 1] * f[1] + r[2, 2] * f[2]) / mass + body[B_G]
    p, q, rr = x[10], x[11], x[12]
    dx[6] = 0.5 * (-qx * p - qy * q - qz * rr)
    dx[7] = 0.5 * (qw * p + qy * rr - qz * q)
    dx[8] = 0.5 * (qw * q + qz * p - qx * rr)
    dx[9] = 0.5 * (qw * rr + qx * q - qy * p)
    ii = body[B_I : B_I + 9]
    hx = ii[0] * p + ii[1] * q + ii[2] * rr
    hy = ii[3] * p + ii[4] * q + ii[5] * rr
    hz = ii[6] * p + ii[7] * q + ii[8] * rr
    # Euler: I w' = M - w x (I w)   (eq. 2.5.17)
    ex = m[0] - (q * hz - rr * hy)
    ey = m[1] - (rr * hx - p * hz)
    ez = m[2] - (p * hy - q * hx)
    iv = body[B_IINV : B_IINV + 9]
    dx[10] = iv[0] * ex + iv[1] * ey + iv[2] * ez
    dx[11] = iv[3] * ex + iv[4] * ey + iv[5] * ez
    dx[12] = iv[6] * ex + iv[7] * ey + iv[8] * ez
    for i in range(nm):
        dx[13 + i] = motor_speed_rate(omega[i], w_cmd[i], motors[i])
    for j in range(ns):
        dx[13 + nm + j] = servo_angle_rate(alpha[j], a_tgt[j], servos[j])
        dx[13 + nm + ns + j] = 0.0


@njit(cache=True)
def _step(x: np.ndarray, pwm: np.ndarray, dt: float, body: np.ndarray, rotors: np.ndarray,
          motors: np.ndarray, servos: np.ndarray, acc: np.ndarray) -> None:
    """One plant step in place: actuator inputs, RK4, renormalise, ground contact.

    ``acc`` receives the mean NED acceleration (3) and body angular acceleration (3) over
    the step, ground reaction included.
    """
    nm = rotors.shape[0]
    ns = servos.shape[0]
    n = x.shape[0]
    w_cmd = np.empty(nm)
    a_tgt = np.empty(ns)
    for i in range(nm):
        w_cmd[i] = motor_speed_command(pwm[i], motors[i])
    hb = 13 + nm + ns
    for j in range(ns):
        x[hb + j] = servo_hold(pwm[nm + j], x[hb + j], servos[j])
        a_tgt[j] = servo_angle_target(x[hb + j], servos[j])
    v0 = x[3:6].copy()
    w0 = x[10:13].copy()
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    _rhs(x, w_cmd, a_tgt, body, rotors, motors, servos, k1)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    _rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k2)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    _rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k3)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    _rhs(xt, w_cmd, a_tgt, body, rotors, motors, servos, k4)
    for i in range(n):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn
    for i in range(13, 13 + nm):
        if x[i] < 0.0:
            x[i] = 0.0
    _ground_contact(x)
    for i in range(3):
        acc[i] = (x[3 + i] - v0[i]) / dt
        acc[3 + i] = (x[10 + i] - w0[i]) / dt


@njit(cache=True)
def _ground_contact(x: np.ndarray) -> None:
    """Ground at z = 0 (NED): a vehicle that would pass through it rests on it, level, at
    rest, keeping its heading; one moving up (taking off) is left free."""
    if x[2] < 0.0:
        return
    x[2] = 0.0
    if x[5] < 0.0:
        return
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    x[6] = math.cos(0.5 * yaw)
    x[7] = 0.0
    x[8] = 0.0
    x[9] = math.sin(0.5 * yaw)
    for i in (3, 4, 5, 10, 11, 12):
        x[i] = 0.0


@njit(cache=True)
def _step_n(x: np.ndarray, pwm: np.ndarray, dt: float, nsteps: int, body: np.ndarray,
            rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray, acc: np.ndarray) -> None:
    for _ in range(nsteps):
        _step(x, pwm, dt, body, rotors, motors, servos, acc)


@njit(cache=True)
def _step_batch(xb: np.ndarray, pwmb: np.ndarray, dt: float, nsteps: int, body: np.ndarray,
                rotors: np.ndarray, motors: np.ndarray, servos: np.ndarray,
                accb: np.ndarray) -> None:
    for b in range(xb.shape[0]):
        for _ in range(nsteps):
            _step(xb[b], pwmb[b], dt, body, rotors, motors, servos, accb[b])


# --------------------------------------------------------------------------- conversions


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of S = Sz(yaw) Sy(pitch) Sx(roll), eq. 2.5.5."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) in rad of a body->NED quaternion (w, x, y, z), ZYX order."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body->NED rotation matrix of quaternion (w, x, y, z)."""
    r = np.empty((3, 3))
    _rotation(float(q[0]), float(q[1]), float(q[2]), float(q[3]), r)
    return r


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """S(phi, theta, psi) of eq. 2.5.9 (with the corrected row 1, column 2 entry)."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cs, ss = math.cos(yaw), math.sin(yaw)
    return np.array([
        [ct * cs, cs * st * sf - cf * ss, sf * ss + cf * cs * st],
        [ct * ss, cf * cs + sf * st * ss, cf * st * ss - cs * sf],
        [-st, ct * sf, cf * ct],
    ])


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """T(phi, theta) of eq. 2.5.12: Euler rates = T @ (p, q, r)."""
    sf, cf = math.sin(roll), math.cos(roll)
    tt, sec = math.tan(pitch), 1.0 / math.cos(pitch)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]])


# --------------------------------------------------------------------------- public API


def forces_moments(
    v: Vehicle | PlantArrays, motor_speeds: np.ndarray, servo_angles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Body force (N) and moment (N m) of the rotors, eqs. 2.4.1 / 2.5.14 / 2.5.16.

    Gravity is not included (eq. 2.4.1c's m g belongs to the inertial frame, eq. 2.5.15).
    """
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    f = np.empty(3)
    m = np.empty(3)
    _wrench(
        arr.rotors,
        np.asarray(motor_speeds, dtype=np.float64),
        np.asarray(servo_angles, dtype=np.float64).reshape(-1),
        f,
        m,
    )
    return f, m


def thrust_directions(v: Vehicle | PlantArrays, servo_angles: np.ndarray) -> np.ndarray:
    """Unit-thrust direction of every rotor (n_motors x 3), body axes."""
    arr = v if isinstance(v, PlantArrays) else PlantArrays(v)
    out = np.empty((arr.n_motors, 3))
    alpha = np.asarray(servo_angles, dtype=np.float64).reshape(-1)
    for i in range(arr.n_motors):
        _thrust_direction(arr.rotors[i], alpha, out[i])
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
        self.vehicle = vehicle
        self.arrays = PlantArrays(vehicle)
        self.dt = float(dt)
        self.time = 0.0
        self.state = initial_state(self.arrays)
        self._acc = np.zeros(6)
        self._acc[:] = 0.0
        self._pwm = np.zeros(vehicle.n_actuators)

    def reset(
        self,
        position: tuple[float, float, float] = (0.0, 0.0, 0.0),
        euler: tuple[float, float, float] = (0.0, 0.0, 0.0),
        velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
        at_trim: bool = False,
    ) -> None:
        """Set the state; ``at_trim`` spins the motors at hover speed (servos at trim)."""
        speeds = None
        servo_pwm = None
        if at_trim:
            from tiltquad_px4.linear import hover_trim  # local: linear builds on dynamics

            t = hover_trim(self.vehicle)
            speeds = t.omega
            servo_pwm = t.pwm[self.vehicle.n_motors :]
        self.state = initial_state(
            self.arrays, position, euler, velocity, rates, speeds, servo_pwm
        )
        self.time = 0.0
        self._acc[:] = 0.0

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt`` with the actuator commands ``pwm`` (us) held."""
        self._pwm[:] = pwm
        a = self.arrays
        _step_n(self.state, self._pwm, self.dt, int(n), a.body, a.rotors, a.motors, a.servos,
                self._acc)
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
    def on_ground(self) -> bool:
        return bool(self.state[2] >= 0.0)

    def specific_force(self) -> np.ndarray:
        """What an ideal accelerometer at the CG reads: R^T (a - g), body FRD (eq. 2.6.1)."""
        g = np.array([0.0, 0.0, self.vehicle.gravity])
        return self.rotation.T @ (self.acceleration - g)


class BatchPlant:
    """``n`` copies of one vehicle stepped together; row b of ``state`` is vehicle b.

    Each vehicle follows exactly the same arithmetic as :class:`Plant`.
    """

    def __init__(self, vehicle: Vehicle, n: int, dt: float = 0.001):
        self.vehicle = vehicle
        self.arrays = PlantArrays(vehicle)
        self.dt = float(dt)
        self.time = 0.0
        self.state = np.tile(initial_state(self.arrays), (n, 1))
        self.acc = np.zeros((n, 6))

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        """Advance every vehicle ``n`` steps; ``pwm`` is (n_vehicles, n_actuators) us."""
        a = self.arrays
        pwm = np.ascontiguousarray(pwm, dtype=np.float64)
        _step_batch(self.state, pwm, self.dt, int(n), a.body, a.rotors, a.motors, a.servos,
                    self.acc)
        self.time += n * self.dt
