"""Flight control of the stand-in -- TEST STAND-IN.

Position P -> velocity PI -> thrust vector (PX4's multicopter position controller structure,
written here because the project has no position controller for PX4), then the project's
PX4-style attitude/rate cascade (:class:`tiltquad_px4.gnc.control.CascadeController`) and the
project's generated mixer (``mixers/tilt_quad_main8.main.mix`` evaluated by
:mod:`tiltquad_px4.px4.mixer_file`), as PX4 would run them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tiltquad_px4.gnc.control import CascadeController, CascadeGains
from tiltquad_px4.model.rotations import cross, quaternion_from_matrix
from tiltquad_px4.px4.mixer_file import read_mixer_file

#: the generated 8-output mixer of the built-in ALIV3
DEFAULT_MIXER = Path(__file__).resolve().parents[2] / "mixers" / "tilt_quad_main8.main.mix"


class FastMixer:
    """The parsed mixer file's simple mixers evaluated in one vectorised step.

    Same formula as :meth:`tiltquad_px4.px4.mixer_file.MixerFile.evaluate` (each input scaled
    and clamped, summed, output scaled and clamped), in double precision; reads group 0
    indices 0-3 (roll, pitch, yaw, thrust), other controls are 0.
    """

    def __init__(self, mixer_file) -> None:
        rows, idx, sc = [], [], []
        out = []
        for j, m in enumerate(mixer_file.mixers):
            out.append(m.output.values if hasattr(m, "output") else (1, 1, 0, 0, 0))
            for c in getattr(m, "inputs", ()):
                rows.append(j)
                idx.append(c.index if c.group == 0 and c.index < 4 else 4)
                sc.append(c.scaler.values)
        self.n_outputs = len(mixer_file.mixers)
        self.rows = np.array(rows, dtype=int)
        self.idx = np.array(idx, dtype=int)
        self.sc = np.array(sc, dtype=float).reshape(-1, 5)
        self.out = np.array(out, dtype=float)

    def __call__(self, roll: float, pitch: float, yaw: float, thrust: float) -> np.ndarray:
        u = np.clip(np.array([roll, pitch, yaw, thrust, 0.0]), -1.0, 1.0)
        x = u[self.idx]
        s = self.sc
        y = np.clip(np.where(x < 0, x * s[:, 0], x * s[:, 1]) + s[:, 2], s[:, 3], s[:, 4])
        total = np.bincount(self.rows, weights=y, minlength=self.n_outputs)
        o = self.out
        return np.clip(np.where(total < 0, total * o[:, 0], total * o[:, 1]) + o[:, 2],
                       o[:, 3], o[:, 4])


class ThrustModel:
    """Normalised thrust command u (mixer input 0..1, motors at PWM_MIN + u range) <-> N."""

    def __init__(self, vehicle) -> None:
        self.rotors = [(r.propeller.kt, r.motor) for r in vehicle.rotors]
        m = self.rotors[0][1]
        self.n = len(self.rotors)
        self.kt = self.rotors[0][0]
        self.gain, self.pwm_zero = m.gain, m.pwm_zero
        self.pwm_min, self.pwm_max = m.pwm_min, m.pwm_max
        self.hover = self.command(vehicle.mass * vehicle.gravity)

    def command(self, thrust_n: float) -> float:
        """u giving ``thrust_n`` in steady state (T = n kt w^2, w = gain (pwm - pwm_zero))."""
        w = math.sqrt(max(thrust_n, 0.0) / (self.n * self.kt))
        pwm = w / self.gain + self.pwm_zero
        return min(max((pwm - self.pwm_min) / (self.pwm_max - self.pwm_min), 0.0), 1.0)


class FlightController:
    """Position loops (here) + the project's attitude/rate cascade + the generated mixer."""

    def __init__(self, vehicle, mixer_path: str | Path = DEFAULT_MIXER) -> None:
        self.mass = float(vehicle.mass)
        self.g = float(vehicle.gravity)
        self.thrust_model = ThrustModel(vehicle)
        self.cascade = CascadeController(CascadeGains(hover_thrust=self.thrust_model.hover))
        self.mixer_file = read_mixer_file(mixer_path)
        self.mixer = FastMixer(self.mixer_file)
        self.pos_p = np.array([0.6, 0.6, 1.2])
        self.vel_p = np.array([1.2, 1.2, 4.0])
        self.vel_i = np.array([0.2, 0.2, 1.5])
        self.vel_max = np.array([1.0, 1.0, 1.0])
        self.tilt_max = math.radians(25.0)
        self.reset()

    def reset(self) -> None:
        self.vel_int = np.zeros(3)
        self.cascade.reset()

    def position(self, pos, vel, pos_sp, yaw_sp: float, dt: float, vz_sp_override=None,
                 acc_xy=None):
        """Position/velocity loops -> (attitude quaternion setpoint, thrust command 0..1).

        ``acc_xy``: an offboard x/y acceleration set-point with no x/y position or velocity
        set-point; as PX4's PositionControl (``_velocityControl``: NaN set-points add nothing
        through ``ControlMath::addIfNotNanVector3f``, the NaN velocity error leaves the x/y
        integral unchanged) it passes straight to the thrust direction."""
        vel_sp = np.clip(self.pos_p * (np.asarray(pos_sp) - pos), -self.vel_max, self.vel_max)
        if vz_sp_override is not None:
            vel_sp[2] = vz_sp_override
        err = vel_sp - vel
        if acc_xy is not None:
            err[0:2] = 0.0
        self.vel_int = np.clip(self.vel_int + err * dt, -2.0, 2.0)
        acc_sp = self.vel_p * err + self.vel_i * self.vel_int
        if acc_xy is not None:
            acc_sp[0:2] = acc_xy
        f = self.mass * (acc_sp - np.array([0.0, 0.0, self.g]))     # NED force wanted
        if f[2] > -0.1 * self.mass * self.g:
            f[2] = -0.1 * self.mass * self.g
        horiz = math.hypot(f[0], f[1])
        max_h = -f[2] * math.tan(self.tilt_max)
        if horiz > max_h:
            f[0] *= max_h / horiz
            f[1] *= max_h / horiz
        norm = float(np.linalg.norm(f))
        z_b = -f / norm
        x_c = np.array([math.cos(yaw_sp), math.sin(yaw_sp), 0.0])
        y_b = cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        x_b = cross(y_b, z_b)
        q_sp = quaternion_from_matrix(np.column_stack([x_b, y_b, z_b]))
        return q_sp, self.thrust_model.command(norm)

    def outputs(self, q, rates, q_sp, thrust: float, dt: float) -> list[float]:
        """The project's cascade (attitude P, rate PID) and the mixer -> outputs -1..1."""
        c = self.cascade
        torque = c.rates(rates, c.attitude(q, q_sp), dt)
        return list(self.mixer(float(torque[0]), float(torque[1]), float(torque[2]),
                               float(thrust)))
