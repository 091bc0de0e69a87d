"""State estimators (thesis section 4.4): attitude EKF (Algorithm 1), altitude KF (4.4.15-4.4.17),
and improved estimators (quaternion complementary filter with a 3-D magnetometer model and gyro
bias estimation; accelerometer-aided altitude Kalman filter).

Conventions: NED world, FRD body, the accelerometer reads specific force (level at rest
(0, 0, -g)).  The thesis writes its accelerometer as the gravity vector in body axes (eq. 2.6.1),
the opposite sign, so :class:`ThesisAttitudeEkf` negates the reading before using its C matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tiltquad_px4.model.rotations import (
    cross,
    euler_from_quaternion,
    quaternion_from_euler,
    rotate_by_vector,
    rotation_matrix,
)

__all__ = ["AcceleratedAltitudeKf", "ComplementaryGains", "magnetometer_angles", "Q_EKF",
           "Q_KF_ALT", "QuaternionAttitudeFilter", "R_EKF", "R_KF_ALT_PA2", "ThesisAltitudeKf",
           "ThesisAttitudeEkf", "VerticalEstimate"]

#: eq. 4.4.14
Q_EKF = (0.02, 0.02, 5.0)
R_EKF = (0.093, 0.088, 0.245, 0.301, 0.196, 0.054, 0.054, 0.029)
#: eq. 4.4.17
Q_KF_ALT = (45.0, 0.5)
R_KF_ALT_PA2 = 400.0


def magnetometer_angles(mag: np.ndarray) -> tuple[float, float]:
    """Roll and pitch from the magnetometer, eqs. 4.4.10-4.4.11 (on the unit field vector).

    These are the gravity formulas applied to the magnetic field: exact only for a field that
    points straight down (inclination 90 deg).
    """
    n = mag / np.linalg.norm(mag)
    return float(np.arctan2(n[1], n[2])), float(np.arcsin(np.clip(-n[0], -1.0, 1.0)))


class ThesisAttitudeEkf:
    """Attitude EKF exactly as Algorithm 1 with the weights of eq. 4.4.14.

    x = [roll, pitch, yaw], u = gyro [rad/s] (A_d = I, B_d = tau I, eq. 4.4.12);
    y = [a_x, a_y, g_x, g_y, g_z, roll_mag, pitch_mag, compass] (eq. 4.4.13) with the compass
    value the body-y magnetometer component over the horizontal field strength (-sin(yaw) for a
    level vehicle, the output trim of Algorithm 1).

    The compass output is ambiguous, and this is Algorithm 1's, not a wrap: -sin(psi) is the
    same for psi and 180 deg - psi, and its linearisation C(8, 3) = -cos(psi) vanishes at
    +-90 deg.  With Q_psi = 5 rad^2 against R = 0.029 (eq. 4.4.14) the filter follows the
    compass rather than the gyro, so a fast turn through -90 deg is folded back: a 360 deg turn
    at 200 deg/s (section 5.3) ends at 180 deg.
    """

    def __init__(self, dt: float, gravity: float, field_ned: np.ndarray,
                 x0: np.ndarray | None = None) -> None:
        self.dt = float(dt)
        self.g = float(gravity)
        f = np.asarray(field_ned, dtype=float)
        self.horizontal_field = float(np.hypot(f[0], f[1]))
        self.Q = np.diag(Q_EKF)
        self.R = np.diag(R_EKF)
        self.x = np.zeros(3) if x0 is None else np.array(x0, dtype=float)
        self.P = np.eye(3)
        self._D = np.zeros((8, 3))
        self._D[2:5, :] = np.eye(3)

    def update(self, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray) -> np.ndarray:
        """One iteration of Algorithm 1; returns [roll, pitch, yaw] [rad]."""
        psi_prev = self.x[2]
        x0 = np.array([0.0, 0.0, psi_prev])
        y0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -np.sin(psi_prev)])
        # time update (A_d = I)
        x_m = x0 + (self.x - x0) + self.dt * gyro
        P_m = self.P + self.Q
        # linearisation
        C = np.zeros((8, 3))
        C[0, 1] = -self.g
        C[1, 0] = self.g
        C[5, 0] = 1.0
        C[6, 1] = 1.0
        C[7, 2] = -np.cos(x_m[2])
        a = -np.asarray(accel)                        # thesis sign: gravity vector in body axes
        phi_m, theta_m = magnetometer_angles(mag)
        y = np.array([a[0], a[1], gyro[0], gyro[1], gyro[2], phi_m, theta_m,
                      mag[1] / self.horizontal_field])
        # measurement update
        S = C @ P_m @ C.T + self.R
        K = P_m @ C.T @ np.linalg.inv(S)
        innov = y - (C @ (x_m - x0) + self._D @ gyro) - y0
        self.x = x_m + K @ innov
        self.x[2] = (self.x[2] + np.pi) % (2 * np.pi) - np.pi
        self.P = (np.eye(3) - K @ C) @ P_m
        return self.x.copy()


@dataclass(frozen=True)
class ComplementaryGains:
    """Gains of :class:`QuaternionAttitudeFilter` [1/s] and the accelerometer gate [m/s^2]."""

    k_mag: float = 0.5
    k_acc: float = 1.5
    k_bias: float = 0.02
    acc_gate: float = 0.8
    startup_s: float = 1.0        # first seconds with startup_factor times the gains
    startup_factor: float = 6.0


class QuaternionAttitudeFilter:
    """Improved attitude estimator: nonlinear complementary filter on SO(3) (Mahony et al.).

    The gyro (averaged over the update period) propagates a quaternion; the full 3-D
    magnetometer vector against the known NED field (a proper magnetometer model, eq. 2.6.5, not
    the vertical-field formulas 4.4.10-4.4.11) and the accelerometer against gravity correct it,
    the accelerometer only while |a| is within ``acc_gate`` of g (the tilt-rotor makes
    horizontal body forces that bias it).  A gyro bias (eq. 2.6.4) is estimated as well.
    """

    def __init__(self, gravity: float, field_ned: np.ndarray,
                 gains: ComplementaryGains = ComplementaryGains(),
                 euler0: np.ndarray | None = None) -> None:
        self.g = float(gravity)
        f = np.asarray(field_ned, dtype=float)
        self.field_dir = f / np.linalg.norm(f)
        self.gains = gains
        self.q = quaternion_from_euler(*(np.zeros(3) if euler0 is None else euler0))
        self.bias = np.zeros(3)
        self._t = 0.0

    def initialise(self, accel: np.ndarray, mag: np.ndarray,
                   accel_ned: np.ndarray | None = None) -> None:
        """Attitude from one accelerometer and magnetometer reading (TRIAD).

        The accelerometer direction is matched with g - a (``accel_ned`` the NED acceleration
        when known, e.g. a tilted vehicle released at rest accelerates sideways).
        """
        down_b = -accel / np.linalg.norm(accel)           # (g - a) direction seen in body
        m_b = mag / np.linalg.norm(mag)
        down_n = np.array([0.0, 0.0, self.g])
        if accel_ned is not None:
            down_n = down_n - np.asarray(accel_ned, dtype=float)
        down_n = down_n / np.linalg.norm(down_n)
        e_b = cross(down_b, m_b)
        e_b /= np.linalg.norm(e_b)
        e_n = cross(down_n, self.field_dir)
        e_n /= np.linalg.norm(e_n)
        Mb = np.column_stack([down_b, e_b, cross(down_b, e_b)])
        Mn = np.column_stack([down_n, e_n, cross(down_n, e_n)])
        R = Mn @ Mb.T
        w = np.sqrt(max(1.0 + R[0, 0] + R[1, 1] + R[2, 2], 1e-12)) / 2
        self.q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                           (R[1, 0] - R[0, 1]) / (4 * w)])
        self.q /= np.linalg.norm(self.q)

    def update(self, gyro: np.ndarray, accel: np.ndarray, mag: np.ndarray | None,
               dt: float, accel_ned: np.ndarray | None = None) -> np.ndarray:
        """Propagate over ``dt`` with the mean gyro and correct; returns [roll, pitch, yaw].

        ``accel_ned`` is the vehicle's NED acceleration when known (e.g. differentiated
        velocity): the accelerometer then is compared with R^T (a - g) instead of R^T (-g), which
        removes the bias of sustained accelerations.
        """
        gn = self.gains
        boost = gn.startup_factor if self._t < gn.startup_s else 1.0
        self._t += dt
        # propagate with the gyro first: the magnetometer sample is the newest of the period
        self.q = rotate_by_vector(self.q, (gyro - self.bias) * dt)
        R = rotation_matrix(self.q)
        err = np.zeros(3)
        if mag is not None:
            m = mag / np.linalg.norm(mag)
            err += boost * gn.k_mag * cross(m, R.T @ self.field_dir)
        an = np.linalg.norm(accel)
        ref = np.array([0.0, 0.0, self.g])
        if accel_ned is not None:
            ref = ref - accel_ned
        rn = np.linalg.norm(ref)
        if abs(an - rn) < gn.acc_gate:
            err += boost * gn.k_acc * cross(-accel / an, R.T @ (ref / rn))
        if boost == 1.0:
            self.bias -= gn.k_bias * err * dt
        self.q = rotate_by_vector(self.q, err * dt)
        return euler_from_quaternion(self.q)

    @property
    def euler(self) -> np.ndarray:
        """Current [roll, pitch, yaw] estimate [rad]."""
        return euler_from_quaternion(self.q)


class ThesisAltitudeKf:
    """Barometer-only altitude KF, eqs. 4.4.15-4.4.17: x = [z_dot, z] (height up), y = z.

    R_KFalt = 400 Pa^2 is converted to m^2 with the local pressure gradient dp/dh (Pa/m), so the
    measurement is the barometric height (eq. 2.6.6 inverted) as in eq. 4.4.16.
    """

    def __init__(self, dt: float, pressure_gradient_pa_per_m: float, z0: float = 0.0) -> None:
        self.dt = float(dt)
        self.A = np.array([[1.0, 0.0], [self.dt, 1.0]])
        self.C = np.array([[0.0, 1.0]])
        self.Q = np.diag(Q_KF_ALT)
        self.R = R_KF_ALT_PA2 / pressure_gradient_pa_per_m**2
        self.x = np.array([0.0, float(z0)])
        self.P = np.eye(2)

    def update(self, height: float) -> np.ndarray:
        """One predict/correct step with a barometric height [m, up]; returns [z_dot, z]."""
        x = self.A @ self.x
        P = self.A @ self.P @ self.A.T + self.Q
        s = P[1, 1] + self.R
        K = P[:, 1] / s
        self.x = x + K * (height - x[1])
        self.P = P - np.outer(K, P[1, :])
        return self.x.copy()


class VerticalEstimate:
    """Height and climb rate of an altitude filter whose state starts with [h, h_dot] (up)."""

    x: np.ndarray

    @property
    def height(self) -> float:
        """Height above the NED origin [m, up]."""
        return float(self.x[0])

    @property
    def climb_rate(self) -> float:
        """Vertical velocity [m/s, up]."""
        return float(self.x[1])


class AcceleratedAltitudeKf(VerticalEstimate):
    """Improved altitude estimator: KF with the vertical specific force as input.

    x = [h, h_dot, b] (height up, vertical velocity up, accelerometer bias along NED down);
    ``accel_sigma`` is the accelerometer noise density [m/s^2/sqrt(Hz)], ``bias_sigma`` the
    bias random walk [m/s^2/sqrt(s)] (0: a calibrated accelerometer, section 2.6.1);
    input a_up = -(R f + g e_z) (NED vertical acceleration from the rotated accelerometer);
    measurement: barometric height.  The accelerometer removes the velocity lag that the thesis
    attributes to its input-free filter (section 4.4.3).
    """

    def __init__(self, baro_sigma_m: float, accel_sigma: float = 3.9e-3,
                 bias_sigma: float = 0.0, h0: float = 0.0) -> None:
        self.x = np.array([float(h0), 0.0, 0.0])
        self.P = np.diag([1e-4, 1e-4, 1e-6 if bias_sigma > 0 else 0.0])
        self.r = float(baro_sigma_m) ** 2
        self.q_acc = float(accel_sigma) ** 2
        self.q_bias = float(bias_sigma) ** 2

    def predict(self, a_down: float, dt: float) -> None:
        """Propagate with the NED-down acceleration from the accelerometer [m/s^2] over ``dt``."""
        a_up = -(a_down - self.x[2])
        F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        self.x = np.array([self.x[0] + self.x[1] * dt + 0.5 * a_up * dt * dt,
                           self.x[1] + a_up * dt, self.x[2]])
        G = np.array([0.5 * dt * dt, dt, 0.0])
        self.P = F @ self.P @ F.T + self.q_acc * np.outer(G, G) * (1.0 / dt) \
            + np.diag([0.0, 0.0, self.q_bias * dt])

    def correct(self, height: float) -> None:
        """Barometric height update [m, up]."""
        s = self.P[0, 0] + self.r
        K = self.P[:, 0] / s
        self.x = self.x + K * (height - self.x[0])
        self.P = self.P - np.outer(K, self.P[0, :])

