"""PX4's HIL_ACTUATOR_CONTROLS ``controls[]`` -> PWM of our actuators (PX4's pwm_out_sim).

Two eras:

- **modern** (PX4 v1.14+, control allocation): ``controls[i]`` is the output of channel
  ``PWM_MAIN_FUNC<i+1>`` (SITL) or ``HIL_ACT_FUNC<i+1>`` (HITL).  Function 101..112 = Motor1..12
  in 0..1, 201..215 = Servo1..15 in -1..1, 301..306 = Actuator Set 1..6 (servo 1..6 of a
  companion-tilts airframe) in -1..1.  The map is read from the generated airframe file or
  given explicitly.
- **legacy** (PX4 <= v1.13, mixer files): ``controls[i]`` is mixer output i;
  ``pwm_out_sim`` sends motors as (pwm-1000)/1000 in 0..1 and the others as (pwm-1500)/500 in
  -1..1, i.e. the first ``n_motors`` outputs are motors and the rest servos, in the mixer's
  output order.

Either way a motor value 0..1 spans our motor's ``pwm_min..pwm_max`` and a servo value -1..1
spans ``pwm_min..pwm_trim..pwm_max``.  Disarmed (mode bit 128 clear) motors get ``pwm_min``
(stopped) and servos their trim.  NaN and out-of-range values are clamped (NaN -> the
disarmed value of that channel) or the whole message rejected, and counted either way.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError

__all__ = ["N_CONTROLS", "ActuatorCommands", "ControlCounters", "OutputMap",
           "airframe_mixer", "read_airframe"]

#: number of controls[] in HIL_ACTUATOR_CONTROLS
N_CONTROLS = 16
#: PX4 output functions (src/lib/mixer_module/output_functions.yaml)
FUNC_MOTOR1 = 101
FUNC_SERVO1 = 201
#: "Peripheral via Actuator Set 1": servo k of a companion-tilts airframe (-1..1)
FUNC_ACTUATOR_SET1 = 301

_PARAM_RE = re.compile(
    r"^\s*param\s+(?:set-default|set)\s+(?P<name>[A-Z0-9_]+)\s+(?P<value>\S+)")
_MIXER_RE = re.compile(r"^\s*set\s+MIXER\s+(?P<name>\S+)")


def read_airframe(path: Path) -> str:
    """The text of airframe file ``path`` (of ``--airframe``); :class:`UserError` when it
    cannot be read or is not text."""
    try:
        return path.read_text()
    except UnicodeDecodeError:
        raise UserError(f"--airframe {path}: not a text file (a PX4 airframe is a shell "
                        f"script)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read airframe: {exc.strerror}") from exc


def airframe_mixer(text: str) -> str | None:
    """The ``MIXER`` a legacy airframe sets (its last ``set MIXER``, comments ignored)."""
    mixer = None
    for line in text.splitlines():
        m = _MIXER_RE.match(line.split("#", 1)[0])
        if m:
            mixer = m["name"]
    return mixer


@dataclass(frozen=True)
class OutputMap:
    """Which ``controls[]`` index drives each actuator (motors first, then servos).

    Parameters
    ----------
    era : {"modern", "legacy"}
        PX4 with output functions or PX4 with mixer files.
    channels : tuple of int
        ``channels[a]`` = index in controls[] of actuator ``a`` (vehicle actuator order).
    n_motors : int
        The first ``n_motors`` actuators are motors (0..1), the rest servos (-1..1).
    source : str
        Where the map came from (file name or "default"), for messages.
    """

    era: str
    channels: tuple[int, ...]
    n_motors: int
    source: str = "default"

    def __post_init__(self) -> None:
        if self.era not in ("modern", "legacy"):
            raise UserError(f"{self.source}: PX4 era must be 'modern' or 'legacy', "
                            f"not {self.era!r}")
        bad = [c for c in self.channels if not 0 <= c < N_CONTROLS]
        if bad:
            raise UserError(f"{self.source}: channel {bad[0]} is outside 0..{N_CONTROLS - 1}")
        if len(set(self.channels)) != len(self.channels):
            raise UserError(f"{self.source}: two actuators share a channel: "
                            f"{','.join(str(c) for c in self.channels)}")

    @classmethod
    def identity(cls, n_motors: int, n_servos: int, era: str = "modern") -> OutputMap:
        """Motors on channels 0..n_motors-1, servos right after (the generated layout)."""
        return cls(era, tuple(range(n_motors + n_servos)), n_motors, "default")

    @classmethod
    def parse(cls, text: str, n_motors: int, n_servos: int, era: str = "modern") -> OutputMap:
        """A map given as comma-separated channel numbers, one per actuator, 0-based."""
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if len(parts) != n_motors + n_servos:
            raise UserError(f"--channel-map: needs {n_motors + n_servos} channels (motors "
                            f"then servos), got {len(parts)}")
        try:
            chans = tuple(int(p) for p in parts)
        except ValueError as exc:
            raise UserError(f"--channel-map: not an integer list: {text!r}") from exc
        return cls(era, chans, n_motors, "--channel-map")

    @classmethod
    def from_airframe(cls, path: str | Path, n_motors: int, n_servos: int) -> OutputMap:
        """Read the map from a PX4 airframe file.

        A modern airframe sets ``PWM_MAIN_FUNCn`` (or ``HIL_ACT_FUNCn``) = 101.. / 201..; a
        legacy airframe sets ``MIXER`` and (optionally) ``MAV_TYPE`` and uses mixer outputs in
        order (motors first).
        """
        path = Path(path)
        text = read_airframe(path)
        funcs: dict[int, tuple[int, int]] = {}     # channel -> (function, line)
        for lineno, line in enumerate(text.splitlines(), 1):
            m = _PARAM_RE.match(line.split("#", 1)[0])
            if m:
                name, value = m["name"], m["value"]
                fm = re.fullmatch(r"(?:PWM_MAIN|HIL_ACT)_FUNC(\d+)", name)
                if fm:
                    try:
                        funcs[int(fm[1]) - 1] = (int(value), lineno)
                    except ValueError as exc:
                        raise UserError(f"{path}:{lineno}: {name} is not an integer: "
                                        f"{value!r}") from exc
        mixer = airframe_mixer(text)
        if funcs:
            channels: list[int | None] = [None] * (n_motors + n_servos)
            for ch, (func, lineno) in sorted(funcs.items()):
                if not 0 <= ch < N_CONTROLS:
                    raise UserError(f"{path}:{lineno}: output channel {ch + 1} is beyond "
                                    f"{N_CONTROLS}")
                if FUNC_MOTOR1 <= func < FUNC_MOTOR1 + n_motors:
                    a = func - FUNC_MOTOR1
                elif FUNC_SERVO1 <= func < FUNC_SERVO1 + n_servos:
                    a = n_motors + func - FUNC_SERVO1
                elif FUNC_ACTUATOR_SET1 <= func < FUNC_ACTUATOR_SET1 + n_servos:
                    a = n_motors + func - FUNC_ACTUATOR_SET1
                else:
                    continue
                if channels[a] is not None:
                    raise UserError(f"{path}:{lineno}: function {func} is assigned twice")
                channels[a] = ch
            missing = [i for i, c in enumerate(channels) if c is None]
            if missing:
                a = missing[0]
                func = FUNC_MOTOR1 + a if a < n_motors else FUNC_SERVO1 + a - n_motors
                raise UserError(f"{path}: no PWM_MAIN_FUNCn = {func} (actuator {a + 1} of "
                                f"{n_motors} motors + {n_servos} servos has no output)")
            return cls("modern", tuple(int(c) for c in channels), n_motors, str(path))
        if mixer is not None:
            return cls("legacy", tuple(range(n_motors + n_servos)), n_motors, str(path))
        raise UserError(f"{path}: neither PWM_MAIN_FUNCn parameters (modern PX4) nor "
                        f"'set MIXER' (legacy PX4): cannot tell the output map")


@dataclass
class ControlCounters:
    """Bad controls seen, by kind."""

    messages: int = 0
    nan_values: int = 0
    out_of_range_values: int = 0
    rejected_messages: int = 0
    first_problem: str = ""


@dataclass
class ActuatorCommands:
    """Turns ``controls[]`` into PWM for the plant, with the vehicle's PWM ranges.

    Parameters
    ----------
    vehicle : Vehicle
        Gives the motor and servo PWM ranges and trims.
    output_map : OutputMap
        Which channel drives which actuator.
    bad_controls : {"clamp", "reject"}
        ``clamp``: out-of-range values are clamped, NaN/inf take the channel's disarmed value;
        ``reject``: a message with any such value is dropped (the previous command holds).
    """

    vehicle: object
    output_map: OutputMap
    bad_controls: str = "clamp"
    counters: ControlCounters = field(default_factory=ControlCounters)

    def __post_init__(self) -> None:
        if self.bad_controls not in ("clamp", "reject"):
            raise UserError(f"bad_controls must be 'clamp' or 'reject', not "
                            f"{self.bad_controls!r}")
        v = self.vehicle
        nm = self.output_map.n_motors
        motors = [r.motor for r in v.rotors]
        self._lo = np.array([m.pwm_min for m in motors] + [s.pwm_min for s in v.servos], float)
        self._hi = np.array([m.pwm_max for m in motors] + [s.pwm_max for s in v.servos], float)
        self._mid = np.array([m.pwm_min for m in motors] + [s.pwm_trim for s in v.servos], float)
        self._is_motor = np.arange(len(self._lo)) < nm
        self._chan = np.array(self.output_map.channels, dtype=int)
        self.disarmed_pwm = self._mid.copy()          # motors at pwm_min, servos at trim
        # pwm = mid + u * (up if u >= 0 else down): motors mid = min, up = max - min (u 0..1);
        # servos mid = trim, up = max - trim, down = trim - min (u -1..1)
        self._ulo = np.where(self._is_motor, 0.0, -1.0)
        self._up = self._hi - self._mid
        self._down = np.where(self._is_motor, 0.0, self._mid - self._lo)
        self._chan_list = [int(c) for c in self._chan]
        self._ulo_list = [float(x) for x in self._ulo]
        self._mid_list = [float(x) for x in self._mid]
        self._up_list = [float(x) for x in self._up]
        self._down_list = [float(x) for x in self._down]
        self.pwm = self.disarmed_pwm.copy()
        self.armed = False

    def apply(self, controls, mode: int) -> np.ndarray:
        """Update and return the PWM command from one HIL_ACTUATOR_CONTROLS.

        Returns the (n_actuators,) PWM in us that the plant should hold until the next message.
        """
        c = self.counters
        c.messages += 1
        self.armed = bool(int(mode) & 128)
        if not self.armed:
            self.pwm = self.disarmed_pwm.copy()
            return self.pwm
        u = [float(controls[ch]) for ch in self._chan_list]
        lo = self._ulo_list
        # NaN fails both comparisons, inf fails one: one pass finds every bad value
        if not all(lo[i] - 1e-6 <= x <= 1.000001 for i, x in enumerate(u)):
            ua = np.array(u)
            if self._bad(ua):                    # rejected: the previous command holds
                return self.pwm
            u = [x if math.isfinite(x) else 0.0 for x in u]
        mid, up, down = self._mid_list, self._up_list, self._down_list
        self.pwm = np.array([mid[i] + (min(x, 1.0) * up[i] if x >= 0.0
                                       else max(x, lo[i]) * down[i]) for i, x in enumerate(u)])
        return self.pwm

    def _bad(self, u: np.ndarray) -> bool:
        """Count NaN / out-of-range values; True when the message is rejected."""
        c = self.counters
        lo = self._ulo
        finite = np.isfinite(u)
        c.nan_values += int((~finite).sum())
        c.out_of_range_values += int(((u < lo - 1e-6) | (u > 1.0 + 1e-6))[finite].sum())
        if not c.first_problem:
            i = next(i for i in range(len(u)) if not math.isfinite(u[i])
                     or u[i] < lo[i] - 1e-6 or u[i] > 1 + 1e-6)
            names = list(getattr(self.vehicle, "actuator_names", []))
            name = names[i] if i < len(names) else f"actuator {i + 1}"
            c.first_problem = (f"controls[{self._chan[i]}] ({name}) = {float(u[i]):g} "
                               f"outside {lo[i]:g}..1")
        if self.bad_controls == "reject":
            c.rejected_messages += 1
            return True
        return False

    def controls_for(self, pwm) -> np.ndarray:
        """Inverse map: the controls[] that produce ``pwm`` (for tests and the stand-in)."""
        pwm = np.asarray(pwm, dtype=float)
        out = np.zeros(N_CONTROLS)
        motor = (pwm - self._lo) / (self._hi - self._lo)
        servo = np.where(pwm >= self._mid, (pwm - self._mid) / np.maximum(self._hi - self._mid,
                                                                         1e-9),
                         (pwm - self._mid) / np.maximum(self._mid - self._lo, 1e-9))
        out[self._chan] = np.where(self._is_motor, motor, servo)
        return out
