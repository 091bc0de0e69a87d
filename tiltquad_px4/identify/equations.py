"""The equations identification fits, from one log: measured angular accelerations and
specific forces against the regressors the actuator model makes of the PWM history.

Rotational rows (one per pair of neighbouring IMU intervals): the difference of the mean
rates over the mean interval, an angular acceleration (rad/s^2), less the gyroscopic term
w x (I w) of eq. 2.5.17 with the base inertia.  Translational rows (one per interval): the
mean specific force (m/s^2) moved from the IMU to the CG (eq. 2.6.2's lever-arm terms).
"""

from __future__ import annotations

import numpy as np

from tiltquad_px4.identify.actuators import (
    actuator_pwm_states,
    box_means,
    fine_grid,
    ramp_means,
    rotor_wrench_units,
)
from tiltquad_px4.identify.data import IdentData
from tiltquad_px4.model.actuators import M_GAIN, M_ZERO
from tiltquad_px4.model.dynamics import PlantArrays
from tiltquad_px4.model.rotations import cross
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["LogEquations"]


class LogEquations:
    """One log's measured rows and, for trial actuator parameters, their regressors.

    Attributes
    ----------
    y_rot : ndarray
        (n_rot, 3) angular accelerations p', q', r', rad/s^2.
    y_acc : ndarray
        (n_acc, 3) specific force at the CG, body FRD, m/s^2.
    trim : ndarray
        (n_actuators,) the median command of the airborne part, us (the regressors'
        origin).
    """

    def __init__(self, data: IdentData, vehicle: Vehicle, arrays: PlantArrays) -> None:
        self.data, self.arrays = data, arrays
        e, g, ok = data.t_imu, data.gyro, data.airborne
        self.t_f = fine_grid(e[0], e[-1])
        T = np.diff(e)
        tbar = 0.5 * (T[:-1] + T[1:])
        self.rot_rows = np.nonzero(ok[:-1] & ok[1:])[0]
        self.acc_rows = np.nonzero(ok)[0]
        inertia = vehicle.inertia
        w_pair = 0.5 * (g[:-1] + g[1:])
        gyro_term = np.linalg.solve(inertia, cross(w_pair, w_pair @ inertia.T).T).T
        self.y_rot = ((g[1:] - g[:-1]) / tbar[:, None] - gyro_term)[self.rot_rows]
        mid = 0.5 * (e[:-1] + e[1:])
        wdot = np.gradient(g, mid, axis=0)
        r = np.asarray(vehicle.sensors.accelerometer.position, float)
        lever = cross(wdot, r) + cross(g, cross(g, r))
        self.y_acc = (data.accel - lever)[self.acc_rows]
        k = np.searchsorted(data.t_pwm, mid[self.acc_rows], side="right") - 1
        self.trim = np.median(data.pwm[np.clip(k, 0, data.t_pwm.size - 1)], axis=0)
        self.t_rot = mid[self.rot_rows]
        self.t_acc = mid[self.acc_rows]

    def states(self, tau_m: float, tau_s: float, delay: float, with_pwm: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Motor speeds, servo angles and actuator states in us on the fine grid."""
        d = self.data
        return actuator_pwm_states(self.arrays, d.t_pwm, d.pwm, self.t_f, tau_m, tau_s, delay,
                                   with_pwm)

    def rot_regressors(self, x: np.ndarray) -> np.ndarray:
        """Fine-grid signals ``x`` under the rotational rows' weights."""
        return ramp_means(self.t_f, x, self.data.t_imu)[self.rot_rows]

    def acc_regressors(self, x: np.ndarray) -> np.ndarray:
        """Fine-grid signals ``x`` as the translational rows' interval means."""
        return box_means(self.t_f, x, self.data.t_imu)[self.acc_rows]

    def pwm_regressors(self, tau_m: float, tau_s: float, delay: float, squared: bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Actuator states less the trim, us: (rotational rows, translational rows).

        ``squared``: the motors' states as the speed squared, scaled to us at the trim
        (thrust and torque go with w^2, eqs. 2.3.10-2.3.11), so the lag search is not
        misled by the linearisation."""
        w, _, u = self.states(tau_m, tau_s, delay)
        u = u - self.trim
        if squared:
            m = self.arrays.motors
            w0 = np.maximum(m[:, M_GAIN] * (self.trim[: w.shape[1]] - m[:, M_ZERO]), 1.0)
            u[:, : w.shape[1]] = (w * w - w0 * w0) / (2.0 * w0 * m[:, M_GAIN])
        return self.rot_regressors(u), self.acc_regressors(u)

    def moment_regressors(self, tau_m: float, tau_s: float, delay: float) -> np.ndarray:
        """The rotational rows' moment per unit KT (3) and reaction torque per unit KQ (3)."""
        w, a, _ = self.states(tau_m, tau_s, delay, with_pwm=False)
        return self.rot_regressors(rotor_wrench_units(self.arrays, w, a)[:, 3:])

    def wrench_regressors(self, tau_m: float, tau_s: float, delay: float
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Unit-coefficient rotor force and moments (see
        :func:`~tiltquad_px4.identify.actuators.rotor_wrench_units`): (rotational rows,
        translational rows)."""
        w, a, _ = self.states(tau_m, tau_s, delay, with_pwm=False)
        units = rotor_wrench_units(self.arrays, w, a)
        return self.rot_regressors(units), self.acc_regressors(units)
