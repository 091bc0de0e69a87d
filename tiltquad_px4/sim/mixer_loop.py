"""Mixer in the loop: a PX4 legacy mixer file turns normalised commands into actuator PWM.

The cascade controller's roll, pitch, yaw (-1..1) and thrust (0..1) are control group 0,
indices 0-3; the main file's outputs drive the motors, the aux file's the servos, each mapped to
PWM as PX4's output driver does (``pwm_from_output``).  Without files, the mixers are generated
for the vehicle by ``tiltquad_px4.px4.generate`` (as ``tiltquad-px4 mixer generate``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.px4.mixer_file import pwm_from_output, read_mixer_file

__all__ = ["mixer_for", "MixerPwm"]


class MixerPwm:
    """Callable (roll, pitch, yaw, thrust) -> PWM of every actuator through mixer files."""

    def __init__(self, vehicle: Any, main_path: str | Path, aux_path: str | Path | None) -> None:
        self.main = read_mixer_file(main_path)
        self.aux = read_mixer_file(aux_path) if aux_path is not None else None
        n_main = self.main.n_outputs
        n_aux = self.aux.n_outputs if self.aux is not None else 0
        if n_main + n_aux < vehicle.n_actuators:
            raise UserError(f"{main_path}: {n_main} main + {n_aux} aux outputs for "
                            f"{vehicle.n_actuators} actuators of {vehicle.name}")
        lo = [r.motor.pwm_min for r in vehicle.rotors] + [s.pwm_min for s in vehicle.servos]
        hi = [r.motor.pwm_max for r in vehicle.rotors] + [s.pwm_max for s in vehicle.servos]
        self.lo = [int(x) for x in lo]
        self.hi = [int(x) for x in hi]
        self.n = vehicle.n_actuators
        self.n_motors = vehicle.n_motors

    def __call__(self, cmd: np.ndarray) -> np.ndarray:
        controls = {(0, i): float(cmd[i]) for i in range(4)}
        outs = list(self.main.evaluate(controls))
        if self.aux is not None:
            outs += self.aux.evaluate(controls)
        return np.array([pwm_from_output(outs[i], self.lo[i], self.hi[i])
                         for i in range(self.n)], dtype=float)

    def hover_thrust(self, trim_pwm: np.ndarray) -> float:
        """Thrust command whose mean motor PWM is the hover trim PWM (bisection)."""
        nm = self.n_motors
        target = float(np.mean(trim_pwm[:nm]))
        a, b = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (a + b)
            main = self.main.evaluate({(0, 0): 0.0, (0, 1): 0.0, (0, 2): 0.0, (0, 3): mid})
            pwm = np.mean([v * (self.hi[i] - self.lo[i]) / 2 + (self.hi[i] + self.lo[i]) / 2
                           for i, v in enumerate(main[:nm])])
            if pwm < target:
                a = mid
            else:
                b = mid
        return 0.5 * (a + b)


def mixer_for(vehicle_spec: str, vehicle: Any, main: str | None = None, aux: str | None = None,
              out_dir: str | Path | None = None) -> MixerPwm:
    """The mixer-in-the-loop callable from files, or generated for the vehicle."""
    if main is None:
        from tiltquad_px4.px4.generate import generate

        folder = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(
            prefix="tiltquad-mixers-"))
        paths = generate(vehicle_spec, folder, px4="legacy", layout="main4+aux4")
        mains = [p for p in paths if p.name.endswith(".main.mix")]
        auxs = [p for p in paths if p.name.endswith(".aux.mix")]
        if not mains:
            raise UserError(f"vehicle {vehicle.name}: the mixer generator wrote no main mixer")
        main = str(mains[0])
        aux = str(auxs[0]) if auxs else None
    return MixerPwm(vehicle, main, aux)
