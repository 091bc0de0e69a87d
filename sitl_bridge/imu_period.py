"""The IMU truth averaged over a sensor period: what a real IMU's filter and PX4's integration
see, instead of the last plant step alone.

A sensor period (4 ms) is several plant steps (1 ms). PX4 integrates each HIL_SENSOR sample
over the whole period, so a short event inside it (a touch-down's reaction, a servo's kick)
must reach PX4 as its mean over the period: the mean specific force in body axes
(eq. 2.6.1's R^T (a - g), one term per plant step), the mean body rate and the mean angular
acceleration (the rate change over the period divided by its length).
"""

from __future__ import annotations

import numpy as np

from tiltquad_px4.model.dynamics import Plant, step_mean

__all__ = ["PeriodImu", "PeriodImuPlant"]


class PeriodImu:
    """The IMU truth of the last :meth:`PeriodImuPlant.step` call, with the names the sensor
    models read from a plant (:class:`tiltquad_px4.model.sensors.Accelerometer`)."""

    __slots__ = ("values",)

    def __init__(self) -> None:
        self.values = np.zeros(9)

    def specific_force_floats(self) -> tuple[float, float, float]:
        """Mean specific force over the period, body FRD, m/s^2 (eq. 2.6.1)."""
        return tuple(self.values[0:3].tolist())  # type: ignore[return-value]

    @property
    def rates(self) -> np.ndarray:
        """Mean body rates over the period, rad/s."""
        return self.values[3:6]

    @property
    def angular_acceleration(self) -> np.ndarray:
        """Mean body angular acceleration over the period, rad/s^2."""
        return self.values[6:9]


class PeriodImuPlant(Plant):
    """:class:`~tiltquad_px4.model.dynamics.Plant` whose :meth:`step` also keeps the IMU
    truth averaged over the call's ``n`` steps (one sensor period) in :attr:`period_imu`."""

    def __init__(self, vehicle, dt: float = 0.001) -> None:
        super().__init__(vehicle, dt)
        self.period_imu = PeriodImu()

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        """Advance ``n`` steps of ``dt`` with ``pwm`` (us) held; average the IMU truth."""
        body, rotors, motors, servos = self._params
        if type(pwm) is not np.ndarray or pwm.dtype != np.float64:
            self._pwm[:] = pwm
            pwm = self._pwm
        step_mean(self.state, pwm, self.dt, n, body, rotors, motors, servos, self._acc,
                  self._ws, self.period_imu.values)
        self.time += n * self.dt
