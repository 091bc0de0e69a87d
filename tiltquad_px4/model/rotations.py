"""Rotation math of the project: quaternions, ZYX Euler angles, rotation matrices (section 2.5).

Conventions (the thesis'): NED world frame, FRD body frame, roll-pitch-yaw in the ZYX order
S = Sz(yaw) Sy(pitch) Sx(roll) (eq. 2.5.5), quaternions body->NED in (w, x, y, z) order (scipy
uses (x, y, z, w)).  Each operation is written once, as a compiled kernel on plain floats that
the plant's kernels inline; the array functions below run those kernels, on one value or, in a
compiled loop, on a batch of rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["body_to_ned", "cross", "cross3", "euler_from_quaternion", "euler_of",
           "euler_rate_matrix", "hamilton", "ned_to_body", "ned_to_body3", "quaternion_error",
           "quaternion_from_euler", "quaternion_from_matrix", "quaternion_of",
           "quaternion_product", "quaternion_rate", "rotate_about", "rotate_by_vector",
           "rotation_derivatives", "rotation_from_euler", "rotation_into", "rotation_matrix",
           "yaw_of"]

# --------------------------------------------------------------------------- kernels


@njit(cache=True, inline='always')
def cross3(ax: float, ay: float, az: float, bx: float, by: float,
           bz: float) -> tuple[float, float, float]:
    """a x b of two 3-vectors given as floats."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, inline='always')
def body_to_ned(qw: float, qx: float, qy: float, qz: float, vx: float, vy: float,
                vz: float) -> tuple[float, float, float]:
    """S v (eq. 2.5.9, body -> NED) with S built from the unit quaternion (w, x, y, z)."""
    return ((1.0 - 2.0 * (qy * qy + qz * qz)) * vx + 2.0 * (qx * qy - qw * qz) * vy
            + 2.0 * (qx * qz + qw * qy) * vz,
            2.0 * (qx * qy + qw * qz) * vx + (1.0 - 2.0 * (qx * qx + qz * qz)) * vy
            + 2.0 * (qy * qz - qw * qx) * vz,
            2.0 * (qx * qz - qw * qy) * vx + 2.0 * (qy * qz + qw * qx) * vy
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * vz)


@njit(cache=True, inline='always')
def ned_to_body3(qw: float, qx: float, qy: float, qz: float, vx: float, vy: float,
                 vz: float) -> tuple[float, float, float]:
    """S^T v (eq. 2.5.9, NED -> body): :func:`body_to_ned` with the transposed matrix."""
    return ((1.0 - 2.0 * (qy * qy + qz * qz)) * vx + 2.0 * (qx * qy + qw * qz) * vy
            + 2.0 * (qx * qz - qw * qy) * vz,
            2.0 * (qx * qy - qw * qz) * vx + (1.0 - 2.0 * (qx * qx + qz * qz)) * vy
            + 2.0 * (qy * qz + qw * qx) * vz,
            2.0 * (qx * qz + qw * qy) * vx + 2.0 * (qy * qz - qw * qx) * vy
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * vz)


@njit(cache=True, inline='always')
def rotation_into(qw: float, qx: float, qy: float, qz: float, r: np.ndarray) -> None:
    """Write the body->NED rotation matrix of a unit quaternion into the 3x3 ``r``
    (equals S of eq. 2.5.9, corrected)."""
    r[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    r[0, 1] = 2.0 * (qx * qy - qw * qz)
    r[0, 2] = 2.0 * (qx * qz + qw * qy)
    r[1, 0] = 2.0 * (qx * qy + qw * qz)
    r[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    r[1, 2] = 2.0 * (qy * qz - qw * qx)
    r[2, 0] = 2.0 * (qx * qz - qw * qy)
    r[2, 1] = 2.0 * (qy * qz + qw * qx)
    r[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)


@njit(cache=True, inline='always')
def quaternion_rate(qw: float, qx: float, qy: float, qz: float, p: float, q: float,
                    r: float) -> tuple[float, float, float, float]:
    """q' = q * (0, p, q, r) / 2: quaternion kinematics with body rates (p, q, r)."""
    return (0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q + qz * p - qx * r),
            0.5 * (qw * r + qx * q - qy * p))


@njit(cache=True, inline='always')
def hamilton(w1: float, x1: float, y1: float, z1: float, w2: float, x2: float, y2: float,
             z2: float) -> tuple[float, float, float, float]:
    """Hamilton product a * b of two quaternions (w, x, y, z) given as floats."""
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


@njit(cache=True, inline='always')
def yaw_of(qw: float, qx: float, qy: float, qz: float) -> float:
    """Yaw (ZYX, rad) of a body->NED quaternion."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@njit(cache=True, inline='always')
def euler_of(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad (ZYX) of a body->NED quaternion; NaN stays NaN."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    return roll, math.asin(s), yaw_of(qw, qx, qy, qz)


@njit(cache=True, inline='always')
def quaternion_of(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of S = Sz(yaw) Sy(pitch) Sx(roll), eq. 2.5.5."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


@njit(cache=True, inline='always')
def rotate_about(kx: float, ky: float, kz: float, angle: float, vx: float, vy: float,
                 vz: float) -> tuple[float, float, float]:
    """Rodrigues' rotation of v about the unit axis k by ``angle`` (right hand)."""
    c = math.cos(angle)
    s = math.sin(angle)
    dot = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
    cx, cy, cz = cross3(kx, ky, kz, vx, vy, vz)
    return vx * c + cx * s + kx * dot, vy * c + cy * s + ky * dot, vz * c + cz * s + kz * dot


# --------------------------------------------------------------------------- batch loops


@njit(cache=True)
def _cross_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = cross3(a[i, 0], a[i, 1], a[i, 2],
                                                 b[i, 0], b[i, 1], b[i, 2])


@njit(cache=True)
def _euler_rows(q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = euler_of(q[i, 0], q[i, 1], q[i, 2], q[i, 3])


@njit(cache=True)
def _rotation_rows(q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        rotation_into(q[i, 0], q[i, 1], q[i, 2], q[i, 3], out[i])


# --------------------------------------------------------------------------- array API


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of (3,) vectors or (n, 3) rows (broadcast against each other)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:  # one vector: plain floats beat array set-up
        ax, ay, az = a.tolist()
        bx, by, bz = b.tolist()
        return np.array(cross3(ax, ay, az, bx, by, bz))
    shape = np.broadcast_shapes(a.shape, b.shape)
    out = np.empty(shape)
    _cross_rows(np.broadcast_to(a, shape).reshape(-1, 3), np.broadcast_to(b, shape).reshape(-1, 3),
                out.reshape(-1, 3))
    return out


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of S = Sz(yaw) Sy(pitch) Sx(roll), eq. 2.5.5."""
    return np.array(quaternion_of(float(roll), float(pitch), float(yaw)))


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) in rad, ZYX, of a body->NED quaternion (w, x, y, z).

    ``q`` is one quaternion (4,) -> (3,), or rows (n, 4) -> (n, 3).  No normalisation: a NaN
    or all-zero quaternion (as logs hold before the estimator starts) gives NaN or zeros
    instead of an error.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        w, x, y, z = q.tolist()
        return np.array(euler_of(w, x, y, z))
    out = np.empty((q.shape[0], 3))
    _euler_rows(q, out)
    return out


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Body->NED rotation matrix of a quaternion (w, x, y, z): (4,) -> (3, 3) or rows
    (n, 4) -> (n, 3, 3)."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        r = np.empty((3, 3))
        w, x, y, z = q.tolist()
        rotation_into(w, x, y, z, r)
        return r
    out = np.empty((q.shape[0], 3, 3))
    _rotation_rows(q, out)
    return out


def ned_to_body(q: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """S^T v (eq. 2.5.9, NED -> body) for the quaternion (w, x, y, z), in plain floats.

    The same entries as :func:`rotation_matrix`, for single vectors where building the matrix
    costs more than the product (sensor readings of one sample).
    """
    qw, qx, qy, qz = q.tolist()
    vx, vy, vz = v.tolist() if isinstance(v, np.ndarray) else v
    return ned_to_body3(qw, qx, qy, qz, vx, vy, vz)


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of two quaternions (w, x, y, z)."""
    w1, x1, y1, z1 = np.asarray(a, dtype=float).tolist()
    w2, x2, y2, z2 = np.asarray(b, dtype=float).tolist()
    return np.array(hamilton(w1, x1, y1, z1, w2, x2, y2, z2))


def rotate_by_vector(q: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """q * exp(rotvec / 2), renormalised: turn a body->NED quaternion by a body rotation
    vector [rad]."""
    ang = math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2)
    if ang < 1e-12:
        return q
    s = math.sin(ang / 2) / ang
    out = quaternion_product(q, np.array([math.cos(ang / 2), s * rotvec[0], s * rotvec[1],
                                          s * rotvec[2]]))
    return out / math.sqrt(out @ out)


def quaternion_error(q: np.ndarray, q_sp: np.ndarray) -> np.ndarray:
    """PX4's attitude error: 2 sign(w) vec(q^-1 * q_sp), body axes [rad] (small-angle ~ angles)
    (PX4 AttitudeControl::update)."""
    w1, x1, y1, z1 = np.asarray(q, dtype=float).tolist()
    w2, x2, y2, z2 = np.asarray(q_sp, dtype=float).tolist()
    w, x, y, z = hamilton(w1, -x1, -y1, -z1, w2, x2, y2, z2)
    s = 2.0 if w >= 0.0 else -2.0
    return np.array([s * x, s * y, s * z])


def quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method: the
    largest of the four candidate components is computed first)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out / np.linalg.norm(out)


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


def rotation_derivatives(roll: float, pitch: float, yaw: float) -> list[np.ndarray]:
    """dS/droll, dS/dpitch, dS/dyaw of S = Sz(yaw) Sy(pitch) Sx(roll) (eq. 2.5.5)."""
    cf, sf, ct, st, cs, ss = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    sx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    sy = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    sz = np.array([[cs, -ss, 0], [ss, cs, 0], [0, 0, 1]])
    dsx = np.array([[0, 0, 0], [0, -sf, -cf], [0, cf, -sf]])
    dsy = np.array([[-st, 0, ct], [0, 0, 0], [-ct, 0, -st]])
    dsz = np.array([[-ss, -cs, 0], [cs, -ss, 0], [0, 0, 0]])
    return [sz @ sy @ dsx, sz @ dsy @ sx, dsz @ sy @ sx]


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """T(phi, theta) of eq. 2.5.12: Euler rates = T @ (p, q, r)."""
    sf, cf = math.sin(roll), math.cos(roll)
    tt, sec = math.tan(pitch), 1.0 / math.cos(pitch)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]])
