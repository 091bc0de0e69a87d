"""Compiled kernels of the batched closed loop: one attitude period of one sample, and a batch
of samples over a stretch of periods (numba ``prange`` over the samples).

The arithmetic follows :class:`tiltquad_px4.sim.simulator.Simulation` step for step: the plant
(:func:`tiltquad_px4.model.dynamics._step`, RK4 with the body drag in the wind), the sensors of
section 2.6 (noise, saturation, quantisation; the normal deviates are drawn outside, per sample,
in the order the single run draws them), the attitude estimators (Algorithm 1 and the
quaternion complementary filter), the three altitude filters (eqs. 4.4.15-4.4.17, the
accelerometer-aided and the model-aided KF with delayed GPS fusion), the LQR of eq. 4.1.1 with
its tilt feed-forward and the servo dead-band compensator.

Every sample owns one row of each array; its estimator state is a flat row laid out by the
``E_*`` offsets, its sensor and filter constants a row laid out by the ``P_*`` offsets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from tiltquad_px4.gnc.model_aided import filter_period as _kfm_period
from tiltquad_px4.gnc.model_aided import propagate_covariance
from tiltquad_px4.gnc.model_aided import propagate_thrust as _propagate
from tiltquad_px4.gnc.model_aided import scalar_update as _scalar_update
from tiltquad_px4.model.dynamics import B_WIND
from tiltquad_px4.model.dynamics import plant_step as _step
from tiltquad_px4.model.rotations import cross3, euler_of, hamilton, rotation_into

__all__ = ["advance_batch", "E_LEN", "EST_ACCEL", "EST_IMPROVED", "EST_THESIS", "EST_TRUTH",
           "H_LEN", "N_EST_TRACE", "N_TRUTH_TRACE", "P_LEN", "SCHED_BARO", "SCHED_IMU",
           "SCHED_MAG", "TC_ESTIMATE", "TC_OFF", "TC_REFERENCE"]

EST_IMPROVED, EST_ACCEL, EST_THESIS, EST_TRUTH = 0, 1, 2, 3
TC_ESTIMATE, TC_REFERENCE, TC_OFF = 0, 1, 2
SCHED_IMU, SCHED_MAG, SCHED_BARO = 1, 2, 4

# estimator / loop state row
E_Q, E_BIAS, E_QF_T = 0, 4, 7
E_EKF_X, E_EKF_P = 8, 11
E_KFT_X, E_KFT_P = 20, 22
E_KFA_X, E_KFA_P = 26, 29
E_KFM_X, E_KFM_P, E_KFM_T = 38, 42, 58
E_W_PREV, E_V_PREV, E_BARO_H, E_MAG, E_HAS_MAG, E_STARTED = 59, 62, 64, 65, 68, 69
E_THESIS, E_IMPR, E_ALT_TH, E_X_EST, E_A_NED = 70, 73, 76, 78, 90
E_ACC_M, E_GYR_M, E_W_EST, E_ACC_CG, E_NEW_BARO = 93, 96, 99, 102, 105
E_LEN = 106

# sensor and filter constants row
(P_ACC_SIG, P_ACC_RNG, P_ACC_RES, P_ACC_POS, P_GYR_SIG, P_GYR_RNG, P_GYR_RES, P_GYR_BIAS,
 P_MAG_SIG, P_MAG_RNG, P_MAG_RES, P_FIELD, P_FIELD_DIR, P_HFIELD, P_BARO_SIG, P_BARO_MIN,
 P_BARO_MAX, P_BARO_RES, P_P0, P_HOME, P_GPS_SZ, P_GPS_SV, P_KFT_R, P_KFA_R, P_KFA_Q,
 P_KFM_RB, P_KFM_AD2, P_KFM_Q, P_GPS_RH, P_GPS_RV, P_G, P_QF_KMAG, P_QF_KACC, P_QF_KBIAS,
 P_QF_GATE, P_QF_T0, P_QF_BOOST, P_EKF_Q, P_EKF_R) = (
    0, 1, 2, 3, 6, 7, 8, 9, 12, 13, 14, 15, 18, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31,
    32, 33, 34, 35, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 50)
P_LEN = 58

#: model-aided KF history entry: x (4), P (16), f_m, dt, y_acc, y_baro, has_baro
H_LEN = 25
#: truth trace: roll, pitch, yaw, x, y, z, vx, vy, vz, p, q, r
N_TRUTH_TRACE = 12
#: estimate trace: (roll, pitch, yaw, z, vz) of /estimate/state, thesis, improved, accel_aided
N_EST_TRACE = 20


@njit(cache=True, inline='always')
def _finish(x: float, lo: float, hi: float, res: float) -> float:
    """Saturate and quantise (section 2.7.4), as np.round(np.clip(x, lo, hi) / res) * res."""
    x = lo if x < lo else (hi if x > hi else x)
    return np.rint(x / res) * res if res > 0.0 else x


@njit(cache=True)
def _plant_period(b, xs, acc, pwm, dt, ntick, step0, n_rec, bodyb, rotorsb, motorsb,
                  servosb, ws, truth, truth_tr) -> None:
    """The plant over one attitude period, the truth of every step in ``truth[b]``; truth
    samples at the record rate into ``truth_tr[b]``."""
    x, tr, u, a, w = xs[b], truth[b], pwm[b], acc[b], ws[b]
    body, rotors, motors, servos = bodyb[b], rotorsb[b], motorsb[b], servosb[b]
    for k in range(ntick):
        _step(x, u, dt, body, rotors, motors, servos, a, w)
        for i in range(13):
            tr[k, i] = x[i]
        for i in range(6):
            tr[k, 13 + i] = a[i]
        s = step0 + k + 1
        if s % n_rec == 0:
            j = s // n_rec - 1
            if j < truth_tr.shape[1]:
                r, p, y = euler_of(x[6], x[7], x[8], x[9])
                out = truth_tr[b, j]
                out[0], out[1], out[2] = r, p, y
                for i in range(9):
                    out[3 + i] = x[i] if i < 6 else x[4 + i]


@njit(cache=True)
def _sense(e, sp, tr, sched, noise, z0, g, R) -> int:
    """The period's IMU means, newest magnetometer and barometer into ``e``; consumes the
    normal deviates from ``noise[z0:]`` in the single run's order (accelerometer, gyro,
    magnetometer, barometer) and returns the next offset."""
    n = sched.shape[0]
    n_imu = 0
    for i in range(n):
        if sched[i] & SCHED_IMU:
            n_imu += 1
    za, zg = z0, z0 + 3 * n_imu
    z = z0 + 6 * n_imu
    rx, ry, rz = sp[P_ACC_POS], sp[P_ACC_POS + 1], sp[P_ACC_POS + 2]
    am = np.zeros(3)
    gm = np.zeros(3)
    for i in range(n):
        if not sched[i] & SCHED_IMU:
            continue
        rotation_into(tr[i, 6], tr[i, 7], tr[i, 8], tr[i, 9], R)
        ax, ay, az = tr[i, 13], tr[i, 14], tr[i, 15] - g
        p, q, r = tr[i, 10], tr[i, 11], tr[i, 12]
        dp, dq, dr = tr[i, 16], tr[i, 17], tr[i, 18]
        cx, cy, cz = cross3(p, q, r, rx, ry, rz)
        wx, wy, wz = cross3(p, q, r, cx, cy, cz)
        ex, ey, ez = cross3(dp, dq, dr, rx, ry, rz)
        f = (R[0, 0] * ax + R[1, 0] * ay + R[2, 0] * az + ex + wx,
             R[0, 1] * ax + R[1, 1] * ay + R[2, 1] * az + ey + wy,
             R[0, 2] * ax + R[1, 2] * ay + R[2, 2] * az + ez + wz)
        w = (p, q, r)
        for j in range(3):
            am[j] += _finish(f[j] + sp[P_ACC_SIG] * noise[za + j], -sp[P_ACC_RNG],
                             sp[P_ACC_RNG], sp[P_ACC_RES])
            gm[j] += _finish(w[j] + sp[P_GYR_BIAS + j] + sp[P_GYR_SIG] * noise[zg + j],
                             -sp[P_GYR_RNG], sp[P_GYR_RNG], sp[P_GYR_RES])
        za += 3
        zg += 3
    for j in range(3):
        e[E_ACC_M + j] = am[j] / n_imu
        e[E_GYR_M + j] = gm[j] / n_imu
    for i in range(n):
        if sched[i] & SCHED_MAG:
            z = _mag_sample(e, sp, tr, i, noise, z, R)
    e[E_NEW_BARO] = 0.0
    for i in range(n):
        if sched[i] & SCHED_BARO:
            pr = sp[P_P0] * (1.0 - (sp[P_HOME] - tr[i, 2]) / 44330.0) ** 5.255
            pr = _finish(pr + sp[P_BARO_SIG] * noise[z], sp[P_BARO_MIN], sp[P_BARO_MAX],
                         sp[P_BARO_RES])
            z += 1
            e[E_BARO_H] = 44330.0 * (1.0 - (pr / sp[P_P0]) ** (1.0 / 5.255)) - sp[P_HOME]
            e[E_NEW_BARO] = 1.0
    if e[E_HAS_MAG] == 0.0:
        z = _mag_sample(e, sp, tr, n - 1, noise, z, R)
    return z


@njit(cache=True)
def _mag_sample(e, sp, tr, i, noise, z, R) -> int:
    """One magnetometer reading at step ``i`` of the period (eq. 2.6.5) into e[E_MAG]."""
    rotation_into(tr[i, 6], tr[i, 7], tr[i, 8], tr[i, 9], R)
    for j in range(3):
        m = (R[0, j] * sp[P_FIELD] + R[1, j] * sp[P_FIELD + 1] + R[2, j] * sp[P_FIELD + 2])
        e[E_MAG + j] = _finish(m + sp[P_MAG_SIG] * noise[z + j], -sp[P_MAG_RNG],
                               sp[P_MAG_RNG], sp[P_MAG_RES])
    e[E_HAS_MAG] = 1.0
    return z + 3


@njit(cache=True)
def _lever_arm(e, sp, tick_dt) -> None:
    """Bias-corrected rates and the accelerometer moved to the CG (eq. 2.6.2 inverted)."""
    wx = e[E_GYR_M] - e[E_BIAS]
    wy = e[E_GYR_M + 1] - e[E_BIAS + 1]
    wz = e[E_GYR_M + 2] - e[E_BIAS + 2]
    if e[E_STARTED] != 0.0:
        al = ((wx - e[E_W_PREV]) / tick_dt, (wy - e[E_W_PREV + 1]) / tick_dt,
              (wz - e[E_W_PREV + 2]) / tick_dt)
    else:
        al = (0.0, 0.0, 0.0)
    e[E_W_PREV], e[E_W_PREV + 1], e[E_W_PREV + 2] = wx, wy, wz
    e[E_W_EST], e[E_W_EST + 1], e[E_W_EST + 2] = wx, wy, wz
    rx, ry, rz = sp[P_ACC_POS], sp[P_ACC_POS + 1], sp[P_ACC_POS + 2]
    c1 = cross3(al[0], al[1], al[2], rx, ry, rz)
    c2 = cross3(wx, wy, wz, rx, ry, rz)
    c3 = cross3(wx, wy, wz, c2[0], c2[1], c2[2])
    for j in range(3):
        e[E_ACC_CG + j] = e[E_ACC_M + j] - c1[j] - c3[j]
    e[E_STARTED] = 1.0


@njit(cache=True)
def _rotate_q(e, vx, vy, vz) -> None:
    """q <- q * exp(v / 2), renormalised (rotations.rotate_by_vector) on e[E_Q]."""
    ang = math.sqrt(vx * vx + vy * vy + vz * vz)
    if ang < 1e-12:
        return
    s = math.sin(ang / 2) / ang
    w, x, y, z = hamilton(e[E_Q], e[E_Q + 1], e[E_Q + 2], e[E_Q + 3], math.cos(ang / 2),
                          s * vx, s * vy, s * vz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    e[E_Q], e[E_Q + 1], e[E_Q + 2], e[E_Q + 3] = w / n, x / n, y / n, z / n


@njit(cache=True)
def _qf_update(e, sp, dt, R) -> None:
    """QuaternionAttitudeFilter.update with the period's mean gyro, the CG accelerometer,
    the newest magnetometer and the NED acceleration; Euler angles into e[E_IMPR]."""
    boost = sp[P_QF_BOOST] if e[E_QF_T] < sp[P_QF_T0] else 1.0
    e[E_QF_T] += dt
    _rotate_q(e, (e[E_GYR_M] - e[E_BIAS]) * dt, (e[E_GYR_M + 1] - e[E_BIAS + 1]) * dt,
              (e[E_GYR_M + 2] - e[E_BIAS + 2]) * dt)
    rotation_into(e[E_Q], e[E_Q + 1], e[E_Q + 2], e[E_Q + 3], R)
    mx, my, mz = e[E_MAG], e[E_MAG + 1], e[E_MAG + 2]
    mn = math.sqrt(mx * mx + my * my + mz * mz)
    fd = (sp[P_FIELD_DIR], sp[P_FIELD_DIR + 1], sp[P_FIELD_DIR + 2])
    bx, by, bz = (R[0, 0] * fd[0] + R[1, 0] * fd[1] + R[2, 0] * fd[2],
                  R[0, 1] * fd[0] + R[1, 1] * fd[1] + R[2, 1] * fd[2],
                  R[0, 2] * fd[0] + R[1, 2] * fd[1] + R[2, 2] * fd[2])
    k = boost * sp[P_QF_KMAG]
    c = cross3(mx / mn, my / mn, mz / mn, bx, by, bz)
    ex, ey, ez = 0.0 + k * c[0], 0.0 + k * c[1], 0.0 + k * c[2]
    ax, ay, az = e[E_ACC_CG], e[E_ACC_CG + 1], e[E_ACC_CG + 2]
    an = math.sqrt(ax * ax + ay * ay + az * az)
    fx, fy, fz = -e[E_A_NED], -e[E_A_NED + 1], sp[P_G] - e[E_A_NED + 2]
    rn = math.sqrt(fx * fx + fy * fy + fz * fz)
    if abs(an - rn) < sp[P_QF_GATE]:
        fx, fy, fz = fx / rn, fy / rn, fz / rn
        gx, gy, gz = (R[0, 0] * fx + R[1, 0] * fy + R[2, 0] * fz,
                      R[0, 1] * fx + R[1, 1] * fy + R[2, 1] * fz,
                      R[0, 2] * fx + R[1, 2] * fy + R[2, 2] * fz)
        k = boost * sp[P_QF_KACC]
        c = cross3(-ax / an, -ay / an, -az / an, gx, gy, gz)
        ex, ey, ez = ex + k * c[0], ey + k * c[1], ez + k * c[2]
    if boost == 1.0:
        e[E_BIAS] -= sp[P_QF_KBIAS] * ex * dt
        e[E_BIAS + 1] -= sp[P_QF_KBIAS] * ey * dt
        e[E_BIAS + 2] -= sp[P_QF_KBIAS] * ez * dt
    _rotate_q(e, ex * dt, ey * dt, ez * dt)
    e[E_IMPR], e[E_IMPR + 1], e[E_IMPR + 2] = euler_of(e[E_Q], e[E_Q + 1], e[E_Q + 2],
                                                       e[E_Q + 3])


@njit(cache=True)
def _inv3(a: np.ndarray, out: np.ndarray) -> None:
    """Inverse of a 3 x 3 matrix by cofactors."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det


@njit(cache=True)
def _ekf_update(e, sp, dt) -> None:
    """ThesisAttitudeEkf.update (Algorithm 1, eq. 4.4.14) in information form: the gyro rows
    of eq. 4.4.13 carry no state (zero rows of C), the other five update x and P; the
    result equals the 8 x 8 gain form of the single run up to rounding."""
    g = sp[P_G]
    psi0 = e[E_EKF_X + 2]
    xm = np.empty(3)
    for j in range(3):
        xm[j] = e[E_EKF_X + j] + dt * e[E_GYR_M + j]
    pm = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            pm[i, j] = e[E_EKF_P + 3 * i + j] + (sp[P_EKF_Q + i] if i == j else 0.0)
    mx, my, mz = e[E_MAG], e[E_MAG + 1], e[E_MAG + 2]
    mn = math.sqrt(mx * mx + my * my + mz * mz)
    nx = -mx / mn
    phi_m = math.atan2(my / mn, mz / mn)
    th_m = math.asin(-1.0 if nx < -1.0 else (1.0 if nx > 1.0 else nx))
    c7 = -math.cos(xm[2])
    d0, d1, d2 = xm[0], xm[1], xm[2] - psi0
    # rows 0, 1, 5, 6, 7 of C and their innovations
    rows = np.zeros((5, 3))
    rows[0, 1] = -g
    rows[1, 0] = g
    rows[2, 0] = 1.0
    rows[3, 1] = 1.0
    rows[4, 2] = c7
    inn = np.array([-e[E_ACC_M] + g * d1, -e[E_ACC_M + 1] - g * d0, phi_m - d0, th_m - d1,
                    my / sp[P_HFIELD] - c7 * d2 + math.sin(psi0)])
    rv = np.array([sp[P_EKF_R], sp[P_EKF_R + 1], sp[P_EKF_R + 5], sp[P_EKF_R + 6],
                   sp[P_EKF_R + 7]])
    info = np.empty((3, 3))
    _inv3(pm, info)
    for k in range(5):
        for i in range(3):
            for j in range(3):
                info[i, j] += rows[k, i] * rows[k, j] / rv[k]
    pp = np.empty((3, 3))
    _inv3(info, pp)
    for i in range(3):
        acc = 0.0
        for k in range(5):
            hk = 0.0
            for j in range(3):
                hk += pp[i, j] * rows[k, j]
            acc += hk * inn[k] / rv[k]
        e[E_EKF_X + i] = xm[i] + acc
    e[E_EKF_X + 2] = (e[E_EKF_X + 2] + math.pi) % (2 * math.pi) - math.pi
    for i in range(3):
        for j in range(3):
            e[E_EKF_P + 3 * i + j] = pp[i, j]
    for j in range(3):
        e[E_THESIS + j] = e[E_EKF_X + j]


@njit(cache=True)
def _kf_thesis(e, sp, dt, height) -> None:
    """ThesisAltitudeKf.update (eqs. 4.4.15-4.4.17): x = [z_dot, z], y = barometric z."""
    x0, x1 = e[E_KFT_X], dt * e[E_KFT_X] + e[E_KFT_X + 1]
    p00, p01, p10, p11 = e[E_KFT_P], e[E_KFT_P + 1], e[E_KFT_P + 2], e[E_KFT_P + 3]
    # A P A^T + Q with A = [[1, 0], [dt, 1]], Q = diag(45, 0.5)
    a00 = p00 + 45.0
    a01 = dt * p00 + p01
    a10 = dt * p00 + p10
    a11 = dt * (dt * p00 + p01) + (dt * p10 + p11) + 0.5
    s = a11 + sp[P_KFT_R]
    k0, k1 = a01 / s, a11 / s
    innov = height - x1
    e[E_KFT_X], e[E_KFT_X + 1] = x0 + k0 * innov, x1 + k1 * innov
    e[E_KFT_P], e[E_KFT_P + 1] = a00 - k0 * a10, a01 - k0 * a11
    e[E_KFT_P + 2], e[E_KFT_P + 3] = a10 - k1 * a10, a11 - k1 * a11
    e[E_ALT_TH], e[E_ALT_TH + 1] = e[E_KFT_X], e[E_KFT_X + 1]


@njit(cache=True)
def _kf_accel(e, sp, a_down, dt, has_baro) -> None:
    """AcceleratedAltitudeKf.predict and, with a new barometer reading, correct."""
    x = e[E_KFA_X:E_KFA_X + 3]
    P = e[E_KFA_P:E_KFA_P + 9].reshape((3, 3))
    a_up = -(a_down - x[2])
    h0, v0 = x[0], x[1]
    x[0] = h0 + v0 * dt + 0.5 * a_up * dt * dt
    x[1] = v0 + a_up * dt
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    G = np.array([0.5 * dt * dt, dt, 0.0])
    Pn = np.zeros((3, 3))
    propagate_covariance(F, P, Pn)
    for i in range(3):
        for j in range(3):
            P[i, j] = Pn[i, j] + sp[P_KFA_Q] * G[i] * G[j] * (1.0 / dt)
    if has_baro:
        s = P[0, 0] + sp[P_KFA_R]
        k = np.array([P[0, 0] / s, P[1, 0] / s, P[2, 0] / s])
        innov = e[E_BARO_H] - x[0]
        p0 = np.array([P[0, 0], P[0, 1], P[0, 2]])
        for i in range(3):
            x[i] += k[i] * innov
            for j in range(3):
                P[i, j] -= k[i] * p0[j]


@njit(cache=True)
def _kf_model(e, sp, fm_up, dt, y_acc, has_baro, hist, n_done, depth) -> None:
    """ModelAidedAltitudeKf.update, its history kept in the ring ``hist`` (``depth`` + 1
    periods) when ``depth`` >= 0 (GPS fusion on)."""
    x = e[E_KFM_X:E_KFM_X + 4]
    P = e[E_KFM_P:E_KFM_P + 16].reshape((4, 4))
    q = sp[P_KFM_Q:P_KFM_Q + 3]
    yb = e[E_BARO_H] if has_baro else 0.0
    _kfm_period(x, P, fm_up, dt, y_acc, yb, has_baro, sp[P_G], q, sp[P_KFM_AD2] / dt,
                sp[P_KFM_RB])
    e[E_KFM_T] += dt
    if depth >= 0:
        h = hist[n_done % (depth + 1)]
        h[0:4] = x
        h[4:20] = e[E_KFM_P:E_KFM_P + 16]
        h[20], h[21], h[22], h[23], h[24] = fm_up, dt, y_acc, yb, 1.0 if has_baro else 0.0


@njit(cache=True)
def _kf_model_gps(e, sp, hist, n_done, depth, height, climb) -> None:
    """ModelAidedAltitudeKf.correct_gps: the fix updates the state of ``depth`` periods ago,
    the periods since run again (exact delayed fusion)."""
    n_slot = depth + 1
    h0 = hist[(n_done - depth) % n_slot]
    x = h0[0:4].copy()
    P = h0[4:20].copy().reshape((4, 4))
    H = np.zeros(4)
    H[0] = 1.0
    _scalar_update(x, P, H, height - x[0], sp[P_GPS_RH])
    H[0] = 0.0
    H[1] = 1.0
    _scalar_update(x, P, H, climb - x[1], sp[P_GPS_RV])
    h0[0:4] = x
    h0[4:20] = P.ravel()
    q = sp[P_KFM_Q:P_KFM_Q + 3]
    for j in range(1, n_slot):
        h = hist[(n_done - depth + j) % n_slot]
        dt = h[21]
        _kfm_period(x, P, h[20], dt, h[22], h[23], h[24] != 0.0, sp[P_G], q,
                    sp[P_KFM_AD2] / dt, sp[P_KFM_RB])
        h[0:4] = x
        h[4:20] = P.ravel()
    e[E_KFM_X:E_KFM_X + 4] = x
    e[E_KFM_P:E_KFM_P + 16] = P.ravel()


@njit(cache=True)
def _controller_state(e, tr, est) -> None:
    """x_est of the configured estimator (x/y velocity and position ideal, section 4.4)."""
    xt = tr[tr.shape[0] - 1]
    xe = e[E_X_EST:E_X_EST + 12]
    if est == EST_TRUTH:
        r, p, y = euler_of(xt[6], xt[7], xt[8], xt[9])
        rates = (xt[10], xt[11], xt[12])
        h, vz_up = -xt[2], -xt[5]
    elif est == EST_THESIS:
        r, p, y = e[E_THESIS], e[E_THESIS + 1], e[E_THESIS + 2]
        rates = (e[E_GYR_M], e[E_GYR_M + 1], e[E_GYR_M + 2])
        h, vz_up = e[E_ALT_TH + 1], e[E_ALT_TH]
    else:
        r, p, y = e[E_IMPR], e[E_IMPR + 1], e[E_IMPR + 2]
        rates = (e[E_GYR_M] - e[E_BIAS], e[E_GYR_M + 1] - e[E_BIAS + 1],
                 e[E_GYR_M + 2] - e[E_BIAS + 2])
        o = E_KFA_X if est == EST_ACCEL else E_KFM_X
        h, vz_up = e[o], e[o + 1]
    xe[0], xe[1], xe[2] = rates
    xe[3], xe[4], xe[5] = xt[3], xt[4], -vz_up
    xe[6], xe[7], xe[8] = r, p, y
    xe[9], xe[10], xe[11] = xt[0], xt[1], -h


@njit(cache=True)
def _control(e, ref, alt_tick, ref_changed, tc, trim, k_rest, k_alt, ff, u_alt, u_ff,
             pwm, pwm_min, pwm_max, dbc, dbc_held, nm) -> None:
    """The LQR's PWM for the coming period (eq. 4.1.1, the simulator's _control)."""
    xe = e[E_X_EST:E_X_EST + 12]
    err = np.empty(12)
    for i in range(12):
        err[i] = xe[i] - ref[i]
    err[8] = (err[8] + math.pi) % (2 * math.pi) - math.pi
    na = pwm.shape[0]
    if alt_tick:
        for a in range(na):
            acc = 0.0
            for i in range(12):
                acc += k_alt[a, i] * err[i]
            u_alt[a] = -acc
    if tc == TC_ESTIMATE or (tc == TC_REFERENCE and ref_changed):
        for a in range(na):
            acc = 0.0
            for i in range(12):
                xf = (xe[i] if i == 6 or i == 7 else 0.0) if tc == TC_ESTIMATE else ref[i]
                acc += ff[a, i] * xf
            u_ff[a] = acc
    for a in range(na):
        acc = 0.0
        for i in range(12):
            acc += k_rest[a, i] * err[i]
        u = trim[a] + u_ff[a] - acc + u_alt[a]
        pwm[a] = pwm_min[a] if u < pwm_min[a] else (pwm_max[a] if u > pwm_max[a] else u)
    if dbc.shape[0]:
        for j in range(na - nm):
            held = dbc_held[j]
            d = pwm[nm + j] - held
            ad = abs(d)
            if ad > dbc[j]:
                out = pwm[nm + j]
            elif ad >= 0.5 * dbc[j]:
                out = held + np.sign(d) * (dbc[j] + 1.0)
            else:
                out = held
            out = np.rint(out)
            if abs(out - held) > dbc[j]:
                dbc_held[j] = out
            pwm[nm + j] = out


@njit(cache=True)
def _estimate(e, sp, tr, tick_dt, est, R, pwm, tm, hist, n_done, depth) -> None:
    """Attitude (both families) and altitude (the three filters) estimation of one period,
    as the simulator's _estimate up to the GPS fix; ``tm`` is the thrust model's state and
    parameters (kt, mass, rotors, motors, servos, w, held, angles, mean_angles, out)."""
    last = tr.shape[0] - 1
    for j in range(2):
        e[E_A_NED + j] = (tr[last, 3 + j] - e[E_V_PREV + j]) / tick_dt
        e[E_V_PREV + j] = tr[last, 3 + j]
    _ekf_update(e, sp, tick_dt)
    _qf_update(e, sp, tick_dt, R)
    if est == EST_TRUTH:
        rotation_into(tr[last, 6], tr[last, 7], tr[last, 8], tr[last, 9], R)
    else:
        rotation_into(e[E_Q], e[E_Q + 1], e[E_Q + 2], e[E_Q + 3], R)
    wx, wy, wz = e[E_W_EST], e[E_W_EST + 1], e[E_W_EST + 2]
    ax, ay, az = e[E_ACC_CG], e[E_ACC_CG + 1], e[E_ACC_CG + 2]
    c = cross3(wx, wy, wz, ax, ay, az)
    h = 0.5 * tick_dt
    a_down = R[2, 0] * (ax - c[0] * h) + R[2, 1] * (ay - c[1] * h) + R[2, 2] * (az - c[2] * h)
    a_down += sp[P_G]
    has_baro = e[E_NEW_BARO] != 0.0
    _kf_accel(e, sp, a_down, tick_dt, has_baro)
    kt, mass, rotors, motors, servos, w, held, angles, mean_angles, out = tm
    _propagate(pwm, tick_dt, 25, kt, mass, rotors, motors, servos, w, held, angles,
               mean_angles, out)
    c = cross3(wx, wy, wz, out[0], out[1], out[2])
    f_up = -(R[2, 0] * (out[0] - c[0] * h) + R[2, 1] * (out[1] - c[1] * h)
             + R[2, 2] * (out[2] - c[2] * h))
    _kf_model(e, sp, f_up, tick_dt, sp[P_G] - a_down, has_baro, hist, n_done, depth)


@njit(cache=True)
def _record(e, pwm, est_tr, pwm_tr) -> None:
    """The period's estimates (four channels of roll, pitch, yaw, z, vz) and PWM."""
    xe = E_X_EST
    vals = (e[xe + 6], e[xe + 7], e[xe + 8], e[xe + 11], e[xe + 5],
            e[E_THESIS], e[E_THESIS + 1], e[E_THESIS + 2], -e[E_ALT_TH + 1], -e[E_ALT_TH],
            e[E_IMPR], e[E_IMPR + 1], e[E_IMPR + 2], -e[E_KFM_X], -e[E_KFM_X + 1],
            e[E_IMPR], e[E_IMPR + 1], e[E_IMPR + 2], -e[E_KFA_X], -e[E_KFA_X + 1])
    for i in range(N_EST_TRACE):
        est_tr[i] = vals[i]
    for a in range(pwm.shape[0]):
        pwm_tr[a] = pwm[a]


@njit(cache=True, parallel=True)
def advance_batch(state, params, tm_shared, sched, run, noise, noise_off, gps_noise, k0, k1,
                  traces) -> None:
    """Advance every sample over the attitude periods k0..k1-1 (prange over the samples).

    state: (xs, acc, ws, truth, E, pwm, u_alt, u_ff, dbc_held, tm_w, tm_held, tm_angles,
    tm_mean, tm_out, hist, gpsbuf, rot); params: (bodyb, rotorsb, motorsb, servosb, SP, trim,
    k_rest, k_alt, ff, wind); tm_shared: the thrust model's (kt, mass, rotors, motors,
    servos); sched: (imu/mag/baro bits per step, refs, ref_changed, alt_tick, gps_call,
    gps_fix, gps_fixno, kfm_ok); run: (ntick, dt, tick_dt, alt_dt, n_rec, est, tc, depth, nm,
    pwm_min, pwm_max, dbc); noise: the chunk's normal deviates per sample, period k's from
    noise_off[k - k0]; traces: (truth_tr, est_tr, pwm_tr).
    """
    xs, acc, ws, truth, E, pwm, u_alt, u_ff, dbc_held = state[:9]
    tm_w, tm_held, tm_angles, tm_mean, tm_out, hist, gpsbuf, rot = state[9:]
    bodyb, rotorsb, motorsb, servosb, SP, trim, k_rest, k_alt, ff, wind = params
    kt, mass, rotors, motors, servos = tm_shared
    steps, refs, ref_changed, alt_tick, gps_call, gps_fix, gps_fixno, kfm_ok = sched
    ntick, dt, tick_dt, alt_dt, n_rec, est, tc, depth, nm, pwm_min, pwm_max, dbc = run
    truth_tr, est_tr, pwm_tr = traces
    for b in prange(xs.shape[0]):
        e, sp, R = E[b], SP[b], rot[b]
        tm = (kt, mass, rotors, motors, servos, tm_w[b], tm_held[b], tm_angles[b],
              tm_mean[b], tm_out[b])
        for k in range(k0, k1):
            if wind.shape[1]:
                for j in range(3):
                    bodyb[b, B_WIND + j] = wind[b, k, j]
            _plant_period(b, xs, acc, pwm, dt, ntick, k * ntick, n_rec, bodyb, rotorsb,
                          motorsb, servosb, ws, truth, truth_tr)
            tr = truth[b]
            _sense(e, sp, tr, steps[k], noise[b], noise_off[k - k0], sp[P_G], R)
            _lever_arm(e, sp, tick_dt)
            _estimate(e, sp, tr, tick_dt, est, R, pwm[b], tm, hist[b], k + 1, depth)
            c = gps_call[k]
            if c >= 0:
                gpsbuf[b, c, 0] = tr[ntick - 1, 2]
                gpsbuf[b, c, 1] = tr[ntick - 1, 5]
                f = gps_fix[k]
                if f >= 0 and kfm_ok[k]:
                    n = gps_fixno[k]
                    z = gpsbuf[b, f, 0] + sp[P_GPS_SZ] * gps_noise[b, 6 * n + 2]
                    vz = gpsbuf[b, f, 1] + sp[P_GPS_SV] * gps_noise[b, 6 * n + 5]
                    _kf_model_gps(e, sp, hist[b], k + 1, depth, -z, -vz)
            if alt_tick[k]:
                _kf_thesis(e, sp, alt_dt, e[E_BARO_H])
            _controller_state(e, tr, est)
            _control(e, refs[k], alt_tick[k], ref_changed[k], tc, trim[b], k_rest[b],
                     k_alt[b], ff[b], u_alt[b], u_ff[b], pwm[b], pwm_min, pwm_max, dbc,
                     dbc_held[b], nm)
            _record(e, pwm[b], est_tr[b, k], pwm_tr[b, k])
