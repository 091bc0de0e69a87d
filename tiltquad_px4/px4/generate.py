"""PX4 configuration files from a vehicle's hover allocation (legacy mixers and airframes,
modern control-allocation airframes and a QGroundControl parameter file).

Every file starts with comments that say how it was made: the vehicle file and its SHA-256,
the method (pseudo-inverse and normalisation, see :mod:`tiltquad_px4.model.allocation`), the
unrounded numbers and, for the modern files, what PX4's Custom effectiveness cannot express.
The output is deterministic (no dates, numbers cleaned of round-off noise), so it can be
regenerated and compared byte for byte.

Legacy mixer units: every output of a simple mixer is -1..1 over [PWM_MIN, PWM_MAX]. A motor's
PX4 unit is 0..1 over the same range, so its coefficients are twice the normalised allocation
and thrust 0..1 maps to -1..1 (``S: 0 3 0 2N -10000 -10000 10000``): the motor uses its full
PWM range, as PX4's own multirotor mixer does. A servo's unit already is -1..1.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.allocation import (
    AXES,
    AXIS_ROWS,
    Allocation,
    allocate,
    allocate_px4_custom,
    clean,
    hover_signal,
    per_thrust_setpoint,
    relative_thrust,
    thrust_model_factor,
)
from tiltquad_px4.model.rotations import cross
from tiltquad_px4.model.vehicle import Vehicle, builtin_vehicles, load_vehicle
from tiltquad_px4.px4.mixer_file import parse_mixer_text

if TYPE_CHECKING:
    from tiltquad_px4.px4.gain_params import GainBlock

__all__ = ["AXIS_TEXT", "comment_lines", "file_stem", "generate", "gps_delay_lines",
           "ground_effect_lines", "hover_thrust", "HoverThrust", "LAYOUTS", "matrix_lines",
           "param_lines", "qgc_params_file", "source_lines",
           "legacy_airframe_text", "LEGACY_AUTOSTART", "legacy_mixer_text", "load_vehicle_source",
           "modern_airframe_text", "MODERN_AUTOSTART", "modern_config", "ModernConfig",
           "MPC_THR_HOVER_RANGE", "Param", "params_text", "PX4_RATE_LOOP_DT", "PX4_TARGETS",
           "PX4_YAW_TQ_CUTOFF_HZ", "PX4_YAWRATE_P", "servo_role", "sitl_gps_delay_ms",
           "SITL_GROUND_EFFECT", "SITL_ONLY_MODERN", "VehicleSource", "yaw_loop", "YawLoop"]

LAYOUTS = ("main4+aux4", "main8")
PX4_TARGETS = ("legacy", "modern", "both")
LEGACY_AUTOSTART = 4100  #: PX4's Tilt-Quadrotor airframe number (legacy)
MODERN_AUTOSTART = 14100  #: in PX4's "multicopter with tilt" range (14xxx)
#: PX4 output functions (``output_functions.yaml``)
FUNC_MOTOR1, FUNC_SERVO1 = 101, 201
INT32, REAL32 = 6, 9  #: MAV_PARAM_TYPE of a QGC .params line
AXIS_TEXT = {(1.0, 0.0, 0.0): "x", (0.0, 1.0, 0.0): "y", (0.0, 0.0, 1.0): "z"}
#: PX4's default yaw-rate P gain (MC_YAWRATE_P, v1.13 and v1.16), kept by the airframes
PX4_YAWRATE_P = 0.2
#: PX4's default yaw torque low-pass (MC_YAW_TQ_CUTOFF, Hz; v1.16+), disabled by the airframes
PX4_YAW_TQ_CUTOFF_HZ = 2.0
#: PX4's rate-loop period in SITL (the 250 Hz gyro), s
PX4_RATE_LOOP_DT = 0.004
#: range of MPC_THR_HOVER in PX4's parameter definition
MPC_THR_HOVER_RANGE = (0.1, 0.8)


@dataclass(frozen=True)
class HoverThrust:
    """Hover thrust in PX4's units (``MPC_THR_HOVER``) from the model trim."""

    signal: float  #: mean motor control signal at hover, 0..1 over [pwm_min, pwm_max]
    factor: float  #: PX4's thrust model THR_MDL_FAC (0: thrust set-point = signal)
    value: float  #: MPC_THR_HOVER, clamped to PX4's range
    unclamped: float


def hover_thrust(a: Allocation, factor: float) -> HoverThrust:
    """MPC_THR_HOVER = relative thrust at the hover trim under PX4's thrust model (PX4's
    definition: the collective thrust set-point that hovers; with THR_MDL_FAC f the motor's
    relative thrust is ``f x^2 + (1 - f) x`` of its signal x)."""
    x0 = float(np.mean(hover_signal(a)))
    t = float(relative_thrust(x0, factor))
    lo, hi = MPC_THR_HOVER_RANGE
    return HoverThrust(x0, factor, round(min(hi, max(lo, t)), 3), t)


@dataclass(frozen=True)
class YawLoop:
    """PX4's yaw-rate loop (P term only) on the servo-driven yaw of the vehicle."""

    torque_per_unit: float  #: N m per unit yaw command (s_yaw)
    izz: float  #: kg m^2
    servo_tau: float  #: s, the slowest yaw servo's time constant
    servo_rate: float  #: rad/s, the slowest yaw servo's rate limit
    crossover: float  #: rad/s, with the yaw torque filter off
    phase_margin: float  #: deg, filter off
    crossover_filtered: float  #: rad/s, with PX4's default 2 Hz yaw torque filter
    phase_margin_filtered: float  #: deg


def _loop_margin(k: float, lags: list[float], delay: float) -> tuple[float, float]:
    w = np.logspace(-1, 3, 20001)
    mag = k / w
    phase = -90.0 - np.degrees(w * delay)
    for tau in lags:
        mag = mag / np.sqrt(1.0 + (w * tau) ** 2)
        phase = phase - np.degrees(np.arctan(w * tau))
    i = int(np.argmin(np.abs(mag - 1.0)))
    return float(w[i]), float(180.0 + phase[i])


def yaw_loop(v: Vehicle, a: Allocation, c: Allocation) -> YawLoop:
    """Crossover and phase margin of PX4's yaw-rate P loop ``MC_YAWRATE_P * s_yaw / (Izz s)``
    through the yaw servos' first-order lag (eq. 2.3.5) and the rate loop's one-sample
    delay, with and without PX4's yaw torque low-pass (a first-order filter at
    MC_YAW_TQ_CUTOFF)."""
    yaw_servos = [s for s, row in zip(v.servos, c.matrix[v.n_motors:]) if abs(row[2]) > 1e-3]
    tau = max((s.time_constant for s in yaw_servos), default=0.0)
    rate = min((s.rate_limit for s in yaw_servos), default=float("inf"))
    s_yaw = float(c.command_wrench[2])
    izz = float(v.inertia[2, 2])
    k = PX4_YAWRATE_P * s_yaw / izz
    lags = [tau] if tau > 0 else []
    wc, pm = _loop_margin(k, lags, PX4_RATE_LOOP_DT)
    wf, pf = _loop_margin(k, lags + [1.0 / (2 * np.pi * PX4_YAW_TQ_CUTOFF_HZ)],
                          PX4_RATE_LOOP_DT)
    return YawLoop(s_yaw, izz, tau, rate, wc, pm, wf, pf)


@dataclass(frozen=True)
class VehicleSource:
    """Where a vehicle came from, for the file headers."""

    spec: str  #: what the user passed (built-in name or path)
    description: str  #: e.g. "built-in vehicle aliv3 (tiltquad_px4/vehicles/aliv3.toml)"
    sha256: str


def load_vehicle_source(spec: str) -> tuple[Vehicle, VehicleSource]:
    """Load a vehicle and describe its file (built-in name or TOML path)."""
    v = load_vehicle(spec)
    if spec in builtin_vehicles():
        data = resources.files("tiltquad_px4").joinpath("vehicles", f"{spec}.toml").read_bytes()
        desc = f"built-in vehicle {spec} (tiltquad_px4/vehicles/{spec}.toml)"
    else:
        data = Path(spec).read_bytes()
        desc = f"vehicle file {spec}"
    return v, VehicleSource(spec, desc, hashlib.sha256(data).hexdigest())


def _g(x: float, digits: int = 6) -> str:
    """Deterministic signed number, no negative zero."""
    x = float(x) + 0.0
    if x == 0:
        return "0"
    return f"{x:+.{digits}g}"


def _n(x: float, digits: int = 6) -> str:
    """A number for prose (no forced sign)."""
    return f"{float(x):.{digits}g}"


def matrix_lines(m: np.ndarray, rows: list[str], cols: list[str], digits: int = 6) -> list[str]:
    """A matrix as aligned text lines, row and column names included."""
    cells = [[_g(x, digits) for x in r] for r in m]
    w = max([len(c) for r in cells for c in r] + [len(c) for c in cols])
    rw = max(len(r) for r in rows)
    out = [" " * rw + "  " + "  ".join(c.rjust(w) for c in cols)]
    out += [r.ljust(rw) + "  " + "  ".join(c.rjust(w) for c in row) for r, row in zip(rows, cells)]
    return out


def file_stem(name: str) -> str:
    """A vehicle name as a PX4 file-name part (lower case, [a-z0-9_])."""
    s = re.sub(r"[^a-z0-9_]+", "_", name.lower()).strip("_")
    return s or "vehicle"


def servo_role(v: Vehicle, servo: str) -> str:
    """E.g. "tilts rotor 2 about x"."""
    for r in v.rotors:
        for t in r.tilts:
            if t.servo == servo:
                ax = AXIS_TEXT.get(tuple(float(a) for a in t.axis),
                                   "(" + ", ".join(f"{a:g}" for a in t.axis) + ")")
                return f"tilts rotor {r.name} about {ax}"
    return "servo"


# ------------------------------------------------------------------------ header blocks


def source_lines(src: VehicleSource, command: str) -> list[str]:
    """Header lines: the vehicle file, its SHA-256 and the command that regenerates."""
    return [
        f"Generated by tiltquad-px4 (mixer generate) from the {src.description},",
        f"  sha256 {src.sha256}.",
        f"Regenerate: {command}",
        "Do not edit by hand: change the vehicle file and regenerate.",
    ]


def _method_lines(a: Allocation) -> list[str]:
    cols = ", ".join(a.actuator_names)
    out = [
        "Method (tiltquad_px4/model/allocation.py):",
        "  1. Effectiveness at hover: the vehicle model linearised at its hover trim",
        "     (thesis eqs. 2.4.1, 2.5.14, 2.8.6, 2.8.12 with eq. 2.8.15 corrected), per PX4",
        "     actuator unit: motors 0..1 over [PWM_MIN, PWM_MAX] (us per unit = max - min),",
        "     servos -1..1 over [PWM_MIN, PWM_MAX] (us per unit = (max - min) / 2).",
        "  2. Axes roll, pitch, yaw torque (Mx, My, Mz) and thrust T = -Fz"
        + ("; Fx, Fy held at 0." if a.lateral else " (lateral forces not used)."),
        "  3. P = pseudo-inverse of that 4 x n matrix (minimum-norm, "
        + ("equal weights" if np.all(a.weights == 1) else "weights "
           + " ".join(_g(w) for w in a.weights)) + ").",
        "  4. Normalisation as PX4's px_generate_mixers.py: N = P / scale, with roll and pitch",
        "     sharing max(|P_roll|, |P_pitch|) / sqrt(n_motors / 2) over the motor rows, yaw",
        "     scaled to a largest |coefficient| of 1, thrust to a mean motor coefficient of 1.",
        f"     One unit of command = roll {_g(a.command_wrench[0])} N m, pitch "
        f"{_g(a.command_wrench[1])} N m,",
        f"     yaw {_g(a.command_wrench[2])} N m, thrust {_g(a.command_wrench[3])} N.",
        "Unrounded numbers:",
        f"  actuators: {cols}",
        "  us per unit: " + " ".join(_g(x) for x in a.us_per_unit),
        "  hover trim PWM (us): " + " ".join(f"{x:.3f}" for x in a.trim_pwm),
        "  effectiveness per unit (Mx, My, Mz in N m; Fx, Fy, Fz in N):",
    ]
    out += ["    " + ln for ln in matrix_lines(a.effectiveness, ["Mx", "My", "Mz", "Fx", "Fy",
                                                                  "Fz"], list(a.actuator_names))]
    out.append("  scale (divisors of the P columns roll, pitch, yaw, thrust): "
               + " ".join(_g(x) for x in a.scale))
    out.append("  N, normalised allocation (PX4 units per unit command):")
    out += ["    " + ln for ln in matrix_lines(a.matrix, list(a.actuator_names), list(AXES))]
    return out


def _coupling_lines(a: Allocation, title: str, effectiveness: np.ndarray | None = None
                    ) -> list[str]:
    c = clean(a.coupling(effectiveness), 1.0)
    out = [title]
    out += ["    " + ln for ln in matrix_lines(np.round(c, 6) + 0.0, ["Mx", "My", "Mz", "T"],
                                               list(AXES))]
    return out


def comment_lines(lines: list[str]) -> list[str]:
    """Lines as shell comments (``# ``), trailing blanks removed."""
    return [("# " + ln).rstrip() for ln in lines]


# ------------------------------------------------------------------------ legacy mixers


def _legacy_coefficients(a: Allocation, i: int) -> tuple[list[float], float]:
    """Output-unit coefficients (roll, pitch, yaw, thrust) and output offset of actuator i."""
    n = a.matrix[i]
    if a.kinds[i] == "motor":
        return [2.0 * x for x in n], -1.0
    half = (a.pwm_max[i] - a.pwm_min[i]) / 2.0
    centre = (a.pwm_max[i] + a.pwm_min[i]) / 2.0
    return list(n), (a.trim_pwm[i] - centre) / half


def _effect(a: Allocation, i: int, j: int) -> str:
    """What actuator i does for a unit command on axis j, as shares of unit commands."""
    w = a.effectiveness[:, i] * a.matrix[i, j]
    share = np.array([w[0], w[1], w[2], -w[5]]) / a.command_wrench
    parts = [f"{AXIS_ROWS[k]} {share[k] * 100:+.2f}%" for k in range(4) if abs(share[k]) >= 5e-5]
    if not parts:
        return "effect below 0.005% of every unit command"
    return "gives " + ", ".join(parts) + " of a unit command"


def _mixer_block(a: Allocation, v: Vehicle, i: int, port: str) -> list[str]:
    name = a.actuator_names[i]
    coefs, offset = _legacy_coefficients(a, i)
    motor = a.kinds[i] == "motor"
    title = f"Motor {name[5:]} ({name})" if motor else f"Servo {name} ({servo_role(v, name)})"
    lines = ["", f"{title}, {port}"]
    body: list[str] = []
    dropped: list[str] = []
    for j, axis in enumerate(AXES):
        raw = int(round(coefs[j] * 10000))
        factor = "2 x N" if motor else "N"
        if axis == "thrust" and motor:
            if raw == 0:
                dropped.append(f"thrust: 2 x N = {_g(coefs[j])} rounds to 0")
                continue
            body.append(f"# thrust: N = {_g(a.matrix[i, j])}; thrust 0..1 -> output -1..1 "
                        f"(PWM {a.pwm_min[i]:.0f}..{a.pwm_max[i]:.0f} us): scale "
                        f"2 x N = {_g(coefs[j])}, offset -1")
            body.append(f"S: 0 3 {0:6d} {raw:6d} {-10000:6d} {-10000:6d} {10000:6d}")
            continue
        if raw == 0:
            if coefs[j] != 0:
                dropped.append(f"{axis}: {factor} = {_g(coefs[j])} rounds to 0")
            continue
        value = f"N = {_g(a.matrix[i, j])}" + (f", 2 x N = {_g(coefs[j])}" if motor else "")
        body.append(f"# {axis}: {value} unrounded; {_effect(a, i, j)}")
        body.append(f"S: 0 {j} {raw:6d} {raw:6d} {0:6d} {-10000:6d} {10000:6d}")
    if not any(ln.startswith("S:") for ln in body):
        body = ["# no command moves this actuator: it holds its hover trim",
                f"S: 0 3 {0:6d} {0:6d} {0:6d} {-10000:6d} {10000:6d}"]
    off = 0 if motor else int(round(offset * 10000))
    n_s = sum(ln.startswith("S:") for ln in body)
    lines.append(f"M: {n_s}")
    if not motor and off:
        lines.append(f"# output offset: hover trim {a.trim_pwm[i]:.3f} us = {_g(offset)}")
    lines.append(f"O: {10000:6d} {10000:6d} {off:6d} {-10000:6d} {10000:6d}")
    lines += body
    lines += [f"# left out: {d}" for d in dropped]
    return lines


def legacy_mixer_text(v: Vehicle, src: VehicleSource, a: Allocation, actuators: list[int],
                      ports: list[str], title: str, layout_note: list[str], command: str) -> str:
    """A legacy simple-mixer file for the given actuators on the given output ports."""
    lines = [title, "=" * len(title), ""]
    head = source_lines(src, command) + [""] + layout_note + [""] + _method_lines(a)
    head += [""] + _coupling_lines(
        a, "Decoupling on the model (rows: axis produced / unit-command wrench; columns: "
        "command):")
    head += ["", "Legacy output units: every output is -1..1 over [PWM_MIN, PWM_MAX] "
             "(pwm = v*(max-min)/2 + (max+min)/2).",
             "A motor's coefficient is 2 x N (its PX4 unit 0..1 spans the same PWM range), "
             "so thrust 0..1",
             "drives it over its full range; a servo's is N. Coefficients are N rounded to "
             "1/10000; the",
             "per-line comments give the unrounded value."]
    lines += comment_lines(head)
    lines.append("")
    for i, port in zip(actuators, ports):
        label = a.actuator_names[i] if a.kinds[i] == "servo" else f"motor {a.actuator_names[i][5:]}"
        role = f" ({servo_role(v, a.actuator_names[i])})" if a.kinds[i] == "servo" else ""
        lines.append(f"# @output {port} {label}{role}")
    for i, port in zip(actuators, ports):
        lines += _mixer_block(a, v, i, port)
    text = "\n".join(lines) + "\n"
    parse_mixer_text(text, title)  # a generated file must pass our own checker
    return text


# ---------------------------------------------------------------------- legacy airframes


def _outputs_comment(v: Vehicle, a: Allocation, ports: list[str]) -> list[str]:
    out = []
    for i, port in enumerate(ports):
        if a.kinds[i] == "motor":
            out.append(f"@output {port} motor {a.actuator_names[i][5:]}")
        else:
            name = a.actuator_names[i]
            out.append(f"@output {port} servo {name} ({servo_role(v, name)})")
    return out


def legacy_airframe_text(v: Vehicle, src: VehicleSource, a: Allocation, mixer: str,
                         layout: str, command: str, sitl: bool,
                         gains: GainBlock | None = None) -> str:
    """Legacy (PX4 <= v1.13) airframe script in the style of the thesis' Appendix A.1;
    ``gains`` (:class:`~tiltquad_px4.px4.gain_params.GainBlock`) adds the rate and attitude
    gains."""
    nm = a.n_motors
    if layout == "main8":
        ports = [f"MAIN{k + 1}" for k in range(len(a.kinds))]
    else:
        ports = [f"MAIN{k + 1}" for k in range(nm)] + [f"AUX{k + 1}" for k in
                                                       range(len(a.kinds) - nm)]
    what = "SITL (init.d-posix, v1.12/v1.13)" if sitl else "hardware (init.d/airframes)"
    head = ["", f"@name Tilt-Quadrotor {v.name}", "", "@type Tilt-Quad", "@class Copter", ""]
    head += _outputs_comment(v, a, ports)
    head += ["", "@maintainer tiltquad-px4 (generated; put the vehicle's maintainer here)", ""]
    head += source_lines(src, command)
    head += [f"Legacy PX4 (<= v1.13) airframe, {what}, layout {layout}:",
             f"mixer {mixer}.main.mix"
             + (f" + {mixer}.aux.mix" if layout == "main4+aux4" else " (motors and servos)")
             + f"; SYS_AUTOSTART {LEGACY_AUTOSTART if not sitl else MODERN_AUTOSTART}.",
             "Copy the mixer files to etc/mixers/ (SD card) or ROMFS/px4fmu_common/mixers/."]
    if sitl:
        head += ["Legacy SITL: PX4_SIM_MODEL=" + file_stem(v.name) + " makes rcS source this "
                 "file; the AUX mixer",
                 "never reaches the simulator, so motors and servos share the 8-output main "
                 "mixer.", "SYS_CTRL_ALLOC must be 0 (mixer path)."]
    hover = hover_thrust(a, 0.0)
    head += ["", "Flight parameters:",
             f"  MPC_THR_HOVER {_n(hover.value)}: the hover trim's motor signal x0 = (PWM0 - "
             "pwm_min) / (pwm_max - pwm_min)",
             f"    = {_n(hover.signal)}; a simple mixer has no thrust model (thrust 0..1 maps "
             "linearly onto",
             "    the motors' PWM range), so the hover thrust set-point is x0 itself. PX4's "
             "default 0.5",
             "    makes the vehicle sink after take-off until the hover thrust estimator "
             "catches up."]
    if sitl:
        head += ["  SITL only (not in the hardware airframe): SIM_BAT_MIN_PCT 100 keeps the "
                 "simulated battery",
                 "    full (PX4's battery simulator drains it while armed) and COM_LOW_BAT_ACT 0 "
                 "makes a",
                 "    battery warning a warning only, so a simulated battery cannot end a "
                 "test flight",
                 "    with a return-to-launch right after take-off."]
        head += gps_delay_lines(v) + ground_effect_lines()
    head += [""] + list(gains.head) if gains else []
    lines = ["#!/bin/sh"] + comment_lines(head) + ["", ". ${R}etc/init.d/rc.mc_defaults", ""]
    if sitl:
        lines += ["param set-default MAV_TYPE 2", "param set-default SYS_CTRL_ALLOC 0"]
    lines += [f"param set-default MPC_THR_HOVER {_param_float(hover.value)}"]
    lines += param_lines(_gain_params(gains))
    if sitl:
        lines += ["param set-default SIM_BAT_MIN_PCT 100", "param set-default COM_LOW_BAT_ACT 0",
                  f"param set EKF2_GPS_DELAY {sitl_gps_delay_ms(v)}",
                  *param_lines((SITL_GROUND_EFFECT,))]
    lines += ["", "# Set mixer", f"set MIXER {mixer}"]
    if layout == "main4+aux4":
        lines += [f"set MIXER_AUX {mixer}",
                  "set PWM_OUT " + "".join(str(k + 1) for k in range(nm)),
                  "set PWM_AUX_OUT " + "".join(str(k + 1) for k in range(len(a.kinds) - nm))]
    else:
        lines += ["set PWM_OUT " + "".join(str(k + 1) for k in range(len(a.kinds)))]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------ modern files


@dataclass(frozen=True)
class Param:
    name: str
    value: float | int
    type: int  #: INT32 or REAL32

    def text(self) -> str:
        if self.type == INT32:
            return str(int(self.value))
        return _param_float(float(self.value))


#: SITL airframes only: no barometer ground-effect dead zone (the simulated barometer has no
#: ground effect), see ground_effect_lines
SITL_GROUND_EFFECT = Param("EKF2_GND_EFF_DZ", 0.0, REAL32)
#: modern SITL airframe only: height from the barometer (no GNSS altitude), see the header
SITL_ONLY_MODERN = (Param("EKF2_GPS_CTRL", 5, INT32), SITL_GROUND_EFFECT)


def _param_float(x: float) -> str:
    x = float(np.float32(x)) + 0.0
    s = f"{x:.7g}"
    return "0" if s in ("0", "-0") else s


@dataclass(frozen=True)
class ModernConfig:
    """The modern (v1.14+) representation and what it does to the vehicle."""

    alloc: Allocation  #: the full allocation (legacy mixers use this one)
    custom: Allocation  #: the allocation PX4's Custom effectiveness leads to
    params_ca: tuple[Param, ...]
    params_out: tuple[Param, ...]  #: PWM_MAIN_* output functions and limits
    params_hil: tuple[Param, ...]  #: HIL_ACT_FUNCn
    emitted_effectiveness: np.ndarray  #: 6 x n, the matrix PX4 builds from params_ca
    params_tune: tuple[Param, ...]  #: MC_YAW_TQ_CUTOFF, THR_MDL_FAC, MPC_THR_HOVER
    hover: HoverThrust
    yaw: YawLoop
    full_effectiveness: np.ndarray  #: 6 x n, the model's, motors per unit thrust set-point


def modern_config(v: Vehicle, a: Allocation) -> ModernConfig:
    """CA parameters whose Custom effectiveness (rotors + torque-only surfaces) makes PX4's
    pseudo-inverse reproduce :func:`allocate_px4_custom` (see the module docstring).

    Rotor i: PX4 builds ``ct (p x axis)`` and ``ct axis``; with the physical position p and
    thrust axis, ``CT = T_i / s_rp`` (T_i = N per unit motor command, s_rp = N m per unit
    roll/pitch command) gives the torque rows divided by s_rp. Servo j: ``TRQ_R/P = M / s_rp``,
    ``TRQ_Y = Mz / s_yaw``. PX4's Custom does not normalise roll/pitch/yaw, so these units make
    its allocation equal to the normalised one, and only its thrust normalisation applies.
    """
    factor = thrust_model_factor(v)
    c = allocate_px4_custom(v, a, factor)
    full = per_thrust_setpoint(a, a.effectiveness, factor)
    emitted = np.zeros_like(c.effectiveness)
    params: list[Param] = [Param("CA_AIRFRAME", 9, INT32), Param("MAV_TYPE", 2, INT32),
                           Param("CA_ROTOR_COUNT", v.n_motors, INT32)]
    params += _rotor_params(v, c, full, emitted)
    params += _servo_params(a, c, emitted)
    outs, hil = _output_params(a)
    hover = hover_thrust(a, factor)
    tune = (Param("MC_YAW_TQ_CUTOFF", 0.0, REAL32), Param("THR_MDL_FAC", factor, REAL32),
            Param("MPC_THR_HOVER", hover.value, REAL32))
    return ModernConfig(a, c, tuple(params), tuple(outs), tuple(hil), clean(emitted), tune,
                        hover, yaw_loop(v, a, c), clean(full))


def _rotor_params(v: Vehicle, c, full: np.ndarray, emitted: np.ndarray) -> list[Param]:
    """CA_ROTORk_P*, _A*, _CT, _KM of each rotor; fills the rotors' columns of ``emitted``
    with what PX4's ActuatorEffectivenessRotors builds from them (``ct (p x axis)``,
    ``ct axis``)."""
    s, e_rep = c.command_wrench, c.effectiveness
    pos = np.array([r.position for r in v.rotors], float)
    params: list[Param] = []
    for k, r in enumerate(v.rotors):
        f = e_rep[3:6, k]
        thrust = float(np.linalg.norm(f))
        if thrust == 0:
            raise UserError(f"vehicle {v.name}: rotor {r.name} gives no thrust at hover")
        axis = f / thrust
        ct = thrust / s[0]
        km = float(full[2, k] - e_rep[2, k]) / thrust / float(-axis[2]) \
            if abs(axis[2]) > 1e-9 else 0.0
        for ax, val in zip("XYZ", pos[k]):
            params.append(Param(f"CA_ROTOR{k}_P{ax}", float(val), REAL32))
        for ax, val in zip("XYZ", axis):
            params.append(Param(f"CA_ROTOR{k}_A{ax}", float(val) + 0.0, REAL32))
        params.append(Param(f"CA_ROTOR{k}_CT", ct, REAL32))
        params.append(Param(f"CA_ROTOR{k}_KM", km, REAL32))
        emitted[0:3, k] = ct * cross(pos[k], axis)
        emitted[3:6, k] = ct * axis
    return params


def _servo_params(a: Allocation, c, emitted: np.ndarray) -> list[Param]:
    """CA_SV_CS_COUNT and each servo's torque-only surface (type 12, TRQ_R/P/Y, TRIM), as
    PX4's ActuatorEffectivenessControlSurfaces reads them; fills their ``emitted`` columns."""
    s, e_rep = c.command_wrench, c.effectiveness
    servos = [i for i, kd in enumerate(a.kinds) if kd == "servo"]
    params = [Param("CA_SV_CS_COUNT", len(servos), INT32)]
    for j, i in enumerate(servos):
        trq = e_rep[0:3, i] / np.array([s[0], s[1], s[2]])
        half = (a.pwm_max[i] - a.pwm_min[i]) / 2.0
        trim = (a.trim_pwm[i] - (a.pwm_max[i] + a.pwm_min[i]) / 2.0) / half
        params.append(Param(f"CA_SV_CS{j}_TYPE", 12, INT32))
        for ax, val in zip("RPY", trq):
            params.append(Param(f"CA_SV_CS{j}_TRQ_{ax}", float(val), REAL32))
        params.append(Param(f"CA_SV_CS{j}_TRIM", float(trim) + 0.0, REAL32))
        emitted[0:3, i] = trq
    return params


def _output_params(a: Allocation) -> tuple[list[Param], list[Param]]:
    """PWM_MAIN_FUNCn / HIL_ACT_FUNCn (Motor k, Servo k) and PWM_MAIN_MIN/MAX/DISn."""
    servos = [i for i, kd in enumerate(a.kinds) if kd == "servo"]
    outs: list[Param] = []
    hil: list[Param] = []
    for n, kd in enumerate(a.kinds):
        func = FUNC_MOTOR1 + n if kd == "motor" else FUNC_SERVO1 + servos.index(n)
        outs.append(Param(f"PWM_MAIN_FUNC{n + 1}", func, INT32))
        hil.append(Param(f"HIL_ACT_FUNC{n + 1}", func, INT32))
    for n, kd in enumerate(a.kinds):
        dis = 900 if kd == "motor" else int(round(a.trim_pwm[n]))
        outs += [Param(f"PWM_MAIN_MIN{n + 1}", int(a.pwm_min[n]), INT32),
                 Param(f"PWM_MAIN_MAX{n + 1}", int(a.pwm_max[n]), INT32),
                 Param(f"PWM_MAIN_DIS{n + 1}", dis, INT32)]
    return outs, hil


def _modern_head(v: Vehicle, src: VehicleSource, mc: ModernConfig, command: str,
                 gains: GainBlock | None = None) -> list[str]:
    a, c = mc.alloc, mc.custom
    out = source_lines(src, command) + [
        "",
        "Modern PX4 (>= v1.14) control allocation: CA_AIRFRAME 9 (Custom), rotors plus the",
        "servos as custom (type 12) torque-only control surfaces; outputs by function",
        f"(Motor1..{a.n_motors} = {FUNC_MOTOR1}.., Servo1.. = {FUNC_SERVO1}..).",
        "",
        "How the parameters are chosen (tiltquad_px4/px4/generate.py, modern_config):",
        "  PX4's Custom effectiveness builds, per rotor, moment CT (p x axis) and thrust",
        "  CT axis, and per surface the torque (TRQ_R, TRQ_P, TRQ_Y); it does not normalise",
        "  roll/pitch/yaw, and scales thrust by the mean thrust norm. With the physical",
        "  positions and thrust axes, CT = (N per unit motor thrust set-point) / s_rp and",
        "  TRQ = (N m per unit servo command) / (s_rp for roll and pitch, s_yaw for yaw),",
        f"  s_rp = {_g(c.command_wrench[0])} N m, s_yaw = {_g(c.command_wrench[2])} N m "
        "(one unit of command, as in the legacy mixers),",
        "  so PX4's pseudo-inverse gives the normalised allocation N below (torque commands",
        "  keep the meaning they have on a PX4 multicopter). CT is therefore in 1/m, not N.",
        "  A motor's PX4 unit is its thrust set-point (0..1), which PX4 turns into the",
        f"  control signal through THR_MDL_FAC = {_g(mc.hover.factor)} (below); the rotor "
        "columns are the model's",
        "  per-signal effectiveness divided by that model's slope at the hover signal.",
        "",
        "What this representation cannot express:",
        "  - servo columns are torque-only in PX4: the lateral forces a tilt creates are not",
        "    in PX4's matrix (PX4's multicopter controllers command torque and thrust only);",
        "  - Custom ignores the rotors' KM reaction torque (CA_ROTORn_KM is written for",
        "    reference only), so yaw comes from the servo columns alone and PX4 does not",
        "    cancel the yaw that a roll or pitch command makes through the rotors' drag;",
        "  - the matrix is constant (linearised at hover, servos at trim).",
        "Emitted effectiveness (what PX4 builds from these parameters; rows Mx, My, Mz,",
        "Fx, Fy, Fz per PX4 unit, in normalised command units):",
    ]
    out += ["    " + ln for ln in matrix_lines(mc.emitted_effectiveness,
                                                ["Mx", "My", "Mz", "Fx", "Fy", "Fz"],
                                                list(a.actuator_names))]
    out.append("N, the allocation PX4 computes from it (PX4 units per unit command):")
    out += ["    " + ln for ln in matrix_lines(c.matrix, list(a.actuator_names), list(AXES))]
    coup = c.coupling(mc.full_effectiveness)
    rank = int(np.linalg.matrix_rank(coup, tol=1e-6))
    out += _coupling_lines(c, "On the full model (with KM and tilt forces) this allocation "
                           "gives", mc.full_effectiveness)
    out.insert(len(out) - 5, "(rows: axis produced / unit-command wrench; columns: command):")
    verdict = "controllable on all four axes" if rank == 4 else "NOT controllable on all axes"
    off = np.abs(coup - np.diag(np.diag(coup)))
    out.append(f"  rank {rank} of 4: {verdict};")
    out.append(f"  largest cross-coupling {_g(float(off.max()), 3)} of a unit command "
               "(the rate loop removes it).")
    out += [""] + _tuning_lines(v, mc, gains is not None and bool(gains.values))
    out += [""] + list(gains.head) if gains else []
    return out


def _tuning_lines(v: Vehicle, mc: ModernConfig, designed: bool = False) -> list[str]:
    """Why MC_YAW_TQ_CUTOFF, THR_MDL_FAC and MPC_THR_HOVER have the values they have."""
    y, h = mc.yaw, mc.hover
    x0_pwm = [float(p) for p, kd in zip(mc.alloc.trim_pwm, mc.alloc.kinds) if kd == "motor"]
    m0 = v.rotors[0].motor
    return [
        "Flight parameters (everything else keeps PX4's multicopter defaults):",
        "  MC_YAW_TQ_CUTOFF 0: PX4 v1.16+ low-passes the yaw torque set-point at 2 Hz by",
        "    default (against the torque of rotor acceleration when yaw comes from rotor",
        "    speeds). Here yaw comes from the tilt servos, which already lag: first order,",
        f"    tau = {_n(y.servo_tau, 3)} s, rate limit {_n(np.degrees(y.servo_rate), 4)} deg/s. "
        "With PX4's default",
        f"    MC_YAWRATE_P {PX4_YAWRATE_P:g} and s_yaw = {_n(y.torque_per_unit)} N m, "
        f"Izz = {_n(y.izz, 4)} kg m^2 the yaw-rate",
        f"    loop (P term, {PX4_RATE_LOOP_DT * 1e3:g} ms loop delay) crosses over at "
        f"{_n(y.crossover_filtered, 3)} rad/s with a phase margin of",
        f"    {_n(y.phase_margin_filtered, 2)} deg with the filter (PX4 v1.16.1 SITL: "
        "yaw wobble, servo jitter) and at",
        f"    {_n(y.crossover, 3)} rad/s with {_n(y.phase_margin, 2)} deg without it, as "
        "on PX4 v1.13 (which has no such filter).",
        *(["    So the filter is off; the yaw gains are designed with the other axes' "
           "(below). A PX4",
           "    without the parameter (v1.14, v1.15) reports it as not found and flies the "
           "same way."] if designed else
          ["    So the filter is off and PX4's default yaw gains (MC_YAWRATE_P/I/D, MC_YAW_P)",
           "    are kept: they give the same loop as the legacy mixers. A PX4 without the",
           "    parameter (v1.14, v1.15) reports it as not found and flies the same way."]),
        f"  THR_MDL_FAC {_n(h.factor)}: PX4's thrust model rel_thrust = f x^2 + (1 - f) x "
        "fitted to the",
        f"    model's static thrust T = kt (Kd (pwm - {_n(m0.pwm_zero)}))^2 (eqs. 2.3.4, "
        "2.3.10) over the running",
        "    range (least squares, relative to pwm_min..pwm_max).",
        f"  MPC_THR_HOVER {_n(h.value)}: relative thrust at the hover trim, f x0^2 + "
        f"(1 - f) x0 with",
        f"    x0 = (PWM0 - pwm_min) / (pwm_max - pwm_min) = {_n(h.signal)} (PWM0 = "
        f"{_n(float(np.mean(x0_pwm)), 5)} us)"
        + (f"; clamped from {_n(h.unclamped)} to PX4's range" if h.value != round(
            h.unclamped, 3) else "") + ".",
        "    PX4's default 0.5 makes the vehicle sink after take-off until the hover",
        "    thrust estimator catches up.",
    ]


def sitl_gps_delay_ms(v: Vehicle) -> int:
    """EKF2_GPS_DELAY for the simulated receiver: the delay of the GPS model, in ms."""
    return int(round(v.sensors.gps.delay * 1000.0))


def gps_delay_lines(v: Vehicle) -> list[str]:
    """Header lines on the SITL airframes' EKF2_GPS_DELAY (the vehicle's GPS delay)."""
    ms = sitl_gps_delay_ms(v)
    return [f"    EKF2_GPS_DELAY {ms}: the simulated receiver reports the truth of {ms} ms "
            "earlier (the",
            "    vehicle's GPS delay). Set with param set: PX4 v1.16's px4-rc.mavlinksim "
            "sets the default",
            "    to 10 ms after the airframe is read (v1.13 keeps 110 ms). With 10 ms, PX4 "
            "v1.16.1's position",
            "    estimate was off by 0.57 m (std) in the flight-test manoeuvre, with the "
            "true delay by 0.17 m",
            "    (velocity 0.10 -> 0.03 m/s)."]


def ground_effect_lines() -> list[str]:
    """Header lines on the SITL airframes' EKF2_GND_EFF_DZ 0."""
    return ["    EKF2_GND_EFF_DZ 0: PX4's default dead zone of 4 m ignores the barometer's "
            "negative innovations",
            "    while the land detector reports ground effect (take-off, landing), for the "
            "pressure rise under",
            "    real rotors near the ground. The simulated barometer has no ground effect, so "
            "the dead zone",
            "    only let the height estimate run high in the climb: PX4 v1.16.1 hovered 0.12 m "
            "below its",
            "    set-point (true 1.84 m at 2 m), with 0 at 1.985-2.023 m. (PX4 v1.13 ends "
            "0.1-0.2 m either way",
            "    for another reason: it estimates a barometer bias against the noisy GNSS "
            "altitude.)"]


def _gain_params(gains: GainBlock | None) -> tuple[Param, ...]:
    """The rate and attitude gain parameters of a GainBlock (none for PX4's defaults)."""
    return tuple(Param(n, x, REAL32) for n, x in gains.values) if gains else ()


def param_lines(params: tuple[Param, ...]) -> list[str]:
    """``param set-default NAME VALUE`` lines of PX4's startup scripts."""
    return [f"param set-default {p.name} {p.text()}" for p in params]


def modern_airframe_text(v: Vehicle, src: VehicleSource, mc: ModernConfig, command: str,
                         sitl: bool, gains: GainBlock | None = None) -> str:
    """Modern airframe script for ``init.d/airframes`` (hardware) or ``init.d-posix/airframes``
    (SITL: found by PX4_SIM_MODEL); ``gains`` as in :func:`legacy_airframe_text`."""
    a = mc.alloc
    head = ["", f"@name Tilt-Quadrotor {v.name} (control allocation)", "", "@type Tilt-Quad",
            "@class Copter", ""]
    k_servo = 0
    for i, kd in enumerate(a.kinds):
        if kd == "motor":
            head.append(f"@output Motor{i + 1} motor {a.actuator_names[i][5:]}")
        else:
            k_servo += 1
            name = a.actuator_names[i]
            head.append(f"@output Servo{k_servo} {name} ({servo_role(v, name)})")
    head += ["", "@maintainer tiltquad-px4 (generated; put the vehicle's maintainer here)", ""]
    if sitl:
        head += ["SITL airframe: put it in ROMFS/px4fmu_common/init.d-posix/airframes/ (and "
                 "its CMakeLists.txt);",
                 f"PX4_SIM_MODEL={file_stem(v.name)} or PX4_SYS_AUTOSTART={MODERN_AUTOSTART} "
                 "selects it.", "In SITL the output functions are PWM_MAIN_FUNCn.", ""]
    else:
        head += ["Hardware airframe (init.d/airframes). PWM_MAIN_FUNCn drive the board's "
                 "outputs; HIL_ACT_FUNCn the same", "functions in HITL.", ""]
    head += _modern_head(v, src, mc, command, gains)
    if sitl:
        gps = v.sensors.gps
        head += ["  SITL only (not in the hardware airframe or the .params file):",
                 "    EKF2_GPS_CTRL 5 (lon/lat and 3D velocity, no GNSS altitude): the "
                 "simulated GPS's",
                 f"    altitude has white noise of {_n(gps.position_noise[2])} m (1 sigma) "
                 f"per fix at {_n(gps.rate)} Hz, which PX4 v1.16 fuses",
                 "    by default (bit 1) and which made the hover wander by about +-0.1 m at "
                 "0.2 Hz;",
                 "    height then comes from the barometer, as with PX4 v1.13's defaults."]
        head += gps_delay_lines(v) + ground_effect_lines()
    lines = ["#!/bin/sh"] + comment_lines(head) + ["", ". ${R}etc/init.d/rc.mc_defaults", ""]
    lines += param_lines(mc.params_ca)
    lines += ["", "# Flight parameters (see the header)"]
    lines += param_lines(mc.params_tune + _gain_params(gains))
    lines += modern_tail_lines(v, mc.params_out, mc.params_hil, sitl)
    return "\n".join(lines) + "\n"


def modern_tail_lines(v: Vehicle, params_out: tuple[Param, ...], params_hil: tuple[Param, ...],
                      sitl: bool) -> list[str]:
    """The end of a modern airframe: the SITL-only estimator settings (SITL), the outputs
    (SITL: the functions only) and the HITL outputs (hardware)."""
    lines: list[str] = []
    if sitl:
        lines += ["", "# SITL only (see the header)"]
        lines += param_lines(SITL_ONLY_MODERN)
        lines += [f"param set EKF2_GPS_DELAY {sitl_gps_delay_ms(v)}"]
    lines += ["", "# Outputs"]
    if sitl:
        return lines + param_lines(tuple(p for p in params_out if "FUNC" in p.name))
    return lines + param_lines(params_out) + ["", "# HITL outputs"] + param_lines(params_hil)


def params_text(v: Vehicle, src: VehicleSource, mc: ModernConfig, command: str,
                gains: GainBlock | None = None) -> str:
    """QGroundControl parameter file (tab-separated: vehicle id, component id, name, value,
    MAV_PARAM_TYPE); ``gains`` as in :func:`legacy_airframe_text`."""
    return qgc_params_file(
        f"tiltquad-px4 control allocation parameters for {v.name} (PX4 >= v1.14).", src,
        command, "See the airframe file for the method and what the representation cannot "
        "express.", mc.params_ca + mc.params_tune + _gain_params(gains) + mc.params_out
        + mc.params_hil)


def qgc_params_file(title: str, src: VehicleSource, command: str, see: str,
                    params: tuple[Param, ...]) -> str:
    """A QGroundControl parameter file: the commented head (``title``, the source, how to
    load it, ``see``), then one tab-separated line per parameter (vehicle id, component id,
    name, value, MAV_PARAM_TYPE)."""
    head = ["Onboard parameters for Vehicle 1", "", title]
    head += source_lines(src, command)
    head += ["Load in QGroundControl (Parameters > Tools > Load from file), then reboot.",
             see, "", "Vehicle-Id Component-Id Name Value Type"]
    lines = comment_lines(head)
    lines += [f"1\t1\t{p.name}\t{p.text()}\t{p.type}" for p in params]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------ write all


def generate(spec: str, out_dir: str | Path, px4: str = "both", layout: str = "main4+aux4",
             mixer_name: str = "tilt_quad", lateral: bool = False,
             default_gains: bool = False, mocap: bool = False,
             companion_tilts: bool = False) -> list[Path]:
    """Write the PX4 files for vehicle ``spec`` under ``out_dir``; return the paths written.

    Layout of ``out_dir``: ``mixers/`` (legacy mixers), ``airframes/legacy/init.d/airframes``
    and ``airframes/legacy/init.d-posix/airframes`` (legacy airframes),
    ``airframes/init.d/airframes``, ``airframes/init.d-posix/airframes`` and
    ``airframes/<vehicle>.params`` (modern). Files of other targets are left alone. The
    airframes carry the rate and attitude gains designed on the model
    (:mod:`tiltquad_px4.px4.gain_params`), or keep PX4's with ``default_gains``. With
    ``mocap`` every airframe and ``.params`` also gets EKF2's motion-capture settings.
    ``companion_tilts``: instead, the companion airframes and ``.params`` under
    ``airframes/companion/`` (:mod:`tiltquad_px4.px4.companion_airframe`; PX4's default
    gains: their allocation differs from the one the gains are designed on).

    Raises
    ------
    UserError
        For a bad option, an unloadable vehicle or a rank-deficient vehicle.
    """
    if px4 not in PX4_TARGETS:
        raise UserError(f"--px4: expected one of {', '.join(PX4_TARGETS)}, got '{px4}'")
    if layout not in LAYOUTS:
        raise UserError(f"--layout: expected one of {', '.join(LAYOUTS)}, got '{layout}'")
    if not re.fullmatch(r"[a-z0-9_]+", mixer_name):
        raise UserError(f"--mixer-name: use lower-case letters, digits and '_', got "
                        f"'{mixer_name}'")
    v, src = load_vehicle_source(spec)
    a = allocate(v, lateral=lateral)
    out = Path(out_dir)
    files: dict[Path, str] = {}
    from tiltquad_px4.px4.gain_params import gain_block

    opts = (" --lateral-forces" if lateral else "") + (" --px4-default-gains" if default_gains
                                                       else "")
    if companion_tilts:
        from tiltquad_px4.px4.companion_airframe import companion_files

        if px4 == "legacy":
            raise UserError("--companion-tilts: needs PX4 >= v1.14 (Actuator Set outputs); "
                            "not with --px4 legacy")
        cmd = f"tiltquad-px4 mixer generate --vehicle {spec} --out DIR --companion-tilts" + (
            " --lateral-forces" if lateral else "")
        files.update(companion_files(v, src, a, out, cmd))
    elif px4 in ("legacy", "both"):
        cmd = (f"tiltquad-px4 mixer generate --vehicle {spec} --out DIR --px4 legacy "
               f"--layout {layout}" + (f" --mixer-name {mixer_name}"
                                       if mixer_name != "tilt_quad" else "") + opts)
        files.update(_legacy_files(v, src, a, out, layout, mixer_name, cmd,
                                   gain_block(v, "legacy", default_gains)))
    if px4 in ("modern", "both") and not companion_tilts:
        cmd = f"tiltquad-px4 mixer generate --vehicle {spec} --out DIR --px4 modern" + opts
        files.update(_modern_files(v, src, a, out, cmd, gain_block(v, "modern", default_gains)))
    if mocap:                           # EKF2 on motion capture (tiltquad_px4.px4.mocap)
        from tiltquad_px4.px4.mocap import apply_mocap

        apply_mocap(files)
    for path, text in files.items():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return sorted(files)


def _legacy_files(v: Vehicle, src: VehicleSource, a: Allocation, out: Path, layout: str,
                  mixer_name: str, cmd: str, gains: GainBlock | None = None) -> dict[Path, str]:
    """The legacy mixers and airframe of one layout (main4+aux4 for hardware, main8 for SITL,
    which sends only the main outputs to the simulator)."""
    motors = list(range(a.n_motors))
    servos = list(range(a.n_motors, len(a.kinds)))
    files: dict[Path, str] = {}
    if layout == "main4+aux4":
        note = [f"Layout main4+aux4: motors on MAIN1-{len(motors)} ({mixer_name}.main.mix), "
                f"tilt servos on AUX1-{len(servos)} ({mixer_name}.aux.mix)."]
        files[out / "mixers" / f"{mixer_name}.main.mix"] = legacy_mixer_text(
            v, src, a, motors, [f"MAIN{k + 1}" for k in range(len(motors))],
            f"Tilt-Quadrotor mixer for PX4FMU (1/2): motors of {v.name}", note, cmd)
        if servos:
            files[out / "mixers" / f"{mixer_name}.aux.mix"] = legacy_mixer_text(
                v, src, a, servos, [f"AUX{k + 1}" for k in range(len(servos))],
                f"Tilt-Quadrotor mixer for PX4FMU (2/2): tilt servos of {v.name}", note, cmd)
        files[out / "airframes" / "legacy" / "init.d" / "airframes" /
              f"{LEGACY_AUTOSTART}_tiltquadrotor"] = legacy_airframe_text(
            v, src, a, mixer_name, layout, cmd, sitl=False, gains=gains)
        return files
    name8 = f"{mixer_name}_main8"
    n = len(a.kinds)
    if n > 16:
        raise UserError(f"vehicle {v.name}: {n} actuators do not fit the 16 main outputs")
    note = [f"Layout main8: all {n} actuators on MAIN1-{n} in one file ({name8}.main.mix)"
            ": legacy SITL",
            "sends only the main outputs to the simulator."]
    files[out / "mixers" / f"{name8}.main.mix"] = legacy_mixer_text(
        v, src, a, motors + servos, [f"MAIN{k + 1}" for k in range(n)],
        f"Tilt-Quadrotor mixer for PX4FMU: motors and tilt servos of {v.name}", note, cmd)
    files[out / "airframes" / "legacy" / "init.d-posix" / "airframes" /
          f"{MODERN_AUTOSTART}_{file_stem(v.name)}"] = legacy_airframe_text(
        v, src, a, name8, layout, cmd, sitl=True, gains=gains)
    return files


def _modern_files(v: Vehicle, src: VehicleSource, a: Allocation, out: Path,
                  cmd: str, gains: GainBlock | None = None) -> dict[Path, str]:
    """The modern (control allocation) airframes, hardware and SITL, and the ``.params``."""
    stem = file_stem(v.name)
    mc = modern_config(v, a)
    hw = out / "airframes" / "init.d" / "airframes" / f"{MODERN_AUTOSTART}_{stem}_tiltquad"
    sitl = out / "airframes" / "init.d-posix" / "airframes" / f"{MODERN_AUTOSTART}_{stem}"
    return {hw: modern_airframe_text(v, src, mc, cmd, sitl=False, gains=gains),
            sitl: modern_airframe_text(v, src, mc, cmd, sitl=True, gains=gains),
            out / "airframes" / f"{stem}.params": params_text(v, src, mc, cmd, gains)}
