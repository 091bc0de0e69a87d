"""Modern PX4 airframes for flying with a companion computer that owns the tilt servos
(``mixer generate --companion-tilts``).

PX4's control allocation gets the motors alone (``CA_AIRFRAME 0``, Multirotor): roll and pitch
from thrust differences, yaw from the rotors' drag torque (``CA_ROTORn_KM``), all at the trim
tilts, from the vehicle's hover effectiveness (thesis eqs. 2.4.1, 2.8.12). The servos are
outputs with the functions "Peripheral via Actuator Set 1..n" (301.., PX4's
``src/lib/mixer_module/output_functions.yaml``), which hold the last value a
MAV_CMD_DO_SET_ACTUATOR gave (``src/lib/mixer_module/functions/FunctionActuatorSet.hpp``);
their disarmed and failsafe values are the trim. The safety parameters make PX4 hold position
on its own when the companion stops (``COM_OBL_RC_ACT``, ``COM_OF_LOSS_T``,
``src/modules/commander/commander_params.c``).

PX4's Multirotor effectiveness (``ActuatorEffectivenessRotors.cpp``) is, per rotor,
moment ``ct (p x a) - ct km a`` and thrust ``ct a``; its pseudo-inverse is normalised by
``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` (roll and pitch share a
scale, yaw by its largest coefficient, thrust by the mean thrust coefficient).
:func:`px4_multirotor_allocation` repeats that computation so the header can show what PX4
will do with the parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.allocation import (
    AXES,
    Allocation,
    allocate,
    clean,
    per_thrust_setpoint,
    thrust_model_factor,
)
from tiltquad_px4.model.rotations import cross
from tiltquad_px4.model.vehicle import Vehicle
from tiltquad_px4.px4.generate import (
    FUNC_MOTOR1,
    FUNC_SERVO1,
    INT32,
    MODERN_AUTOSTART,
    REAL32,
    HoverThrust,
    Param,
    VehicleSource,
    comment_lines,
    file_stem,
    gps_delay_lines,
    ground_effect_lines,
    hover_thrust,
    matrix_lines,
    modern_config,
    modern_tail_lines,
    param_lines,
    qgc_params_file,
    servo_role,
    source_lines,
)

__all__ = ["COMPANION_AUTOSTART", "companion_config", "companion_files", "CompanionConfig",
           "FUNC_ACTUATOR_SET1", "MAX_ACTUATOR_SETS", "OFFBOARD_LOSS_HOLD",
           "OFFBOARD_LOSS_TIMEOUT_S", "companion_airframe_text", "companion_params_text",
           "px4_multirotor_allocation", "servo_set_value", "yaw_servos"]

#: SYS_AUTOSTART of the companion airframes (next to the modern 14100)
COMPANION_AUTOSTART = MODERN_AUTOSTART + 1
#: "Peripheral via Actuator Set 1" and how many PX4 has (output_functions.yaml)
FUNC_ACTUATOR_SET1, MAX_ACTUATOR_SETS = 301, 6
#: COM_OBL_RC_ACT value "Hold mode" (commander_params.c): PX4 loiters where it is
OFFBOARD_LOSS_HOLD = 5
#: COM_OF_LOSS_T, s: PX4's default is 1 s; half of it halves the drift on stuck servos
OFFBOARD_LOSS_TIMEOUT_S = 0.5
#: PX4 zeroes allocation coefficients below this (normalizeControlAllocationMatrix)
_PX4_SMALL = 1e-3
AXIS_COLUMNS = ("roll", "pitch", "yaw", "Fx", "Fy", "Fz")


def _n(x: float, digits: int = 6) -> str:
    """A number for prose."""
    return f"{float(x):.{digits}g}"


def px4_multirotor_allocation(effectiveness: np.ndarray) -> np.ndarray:
    """n x 6 allocation PX4 computes from a 6 x n rotor effectiveness (CA_AIRFRAME 0).

    ``ControlAllocationPseudoInverse.cpp``: ``geninv``; roll and pitch divided by the larger
    of ``sqrt(|col|^2 / (nnz / 2))``; yaw by its column's maximum; each force column by the
    mean of its non-zero |coefficients| (an empty force column takes the z scale); entries
    below 1e-3 set to 0.
    """
    mix = np.linalg.pinv(np.asarray(effectiveness, float))
    scale = np.ones(6)
    rp = []
    for j in (0, 1):
        nnz = int(np.count_nonzero(np.abs(mix[:, j]) > _PX4_SMALL))
        rp.append(np.sqrt(np.sum(mix[:, j] ** 2) / (nnz / 2.0)) if nnz else 1.0)
    scale[0] = scale[1] = max(rp)
    scale[2] = float(np.max(mix[:, 2]))
    scale[5] = 1.0
    for j in (5, 4, 3):
        nz = np.abs(mix[:, j]) > np.finfo(np.float32).eps
        scale[j] = float(np.mean(np.abs(mix[nz, j]))) if nz.any() else scale[5]
    for j in range(6):
        if scale[j] > np.finfo(np.float32).eps:
            mix[:, j] /= scale[j]
    mix[np.abs(mix) < _PX4_SMALL] = 0.0
    return mix + 0.0


def servo_set_value(pwm: float, pwm_min: float, pwm_max: float) -> float:
    """The DO_SET_ACTUATOR value (-1..1) that gives ``pwm`` on an Actuator Set output.

    PX4 maps a non-servo function linearly over [PWM_MIN, PWM_MAX]: the centre parameter
    applies to the Servo functions only (``MixingOutput::output_limit_calc_single``).
    """
    return float(2.0 * (pwm - pwm_min) / (pwm_max - pwm_min) - 1.0)


@dataclass(frozen=True)
class CompanionConfig:
    """The companion airframe's parameters and what PX4 will do with them."""

    alloc: Allocation  #: the full hover allocation (motors and servos)
    px4_servos: tuple[int, ...]  #: actuator indices of the servos PX4 keeps (for yaw)
    companion_servos: tuple[int, ...]  #: actuator indices of the companion's servos
    airframe: int  #: CA_AIRFRAME: 0 (Multirotor, motors alone) or 9 (Custom)
    params_ca: tuple[Param, ...]  #: CA_AIRFRAME, MAV_TYPE, CA_ROTOR*, CA_SV_CS*
    params_tune: tuple[Param, ...]  #: (MC_YAW_TQ_CUTOFF,) THR_MDL_FAC, MPC_THR_HOVER
    params_safety: tuple[Param, ...]  #: COM_OBL_RC_ACT, COM_OF_LOSS_T
    params_out: tuple[Param, ...]  #: PWM_MAIN_FUNC/MIN/MAX/DIS/FAIL
    params_hil: tuple[Param, ...]  #: HIL_ACT_FUNCn
    emitted: np.ndarray  #: 6 x n, what PX4 builds from params_ca (0 columns: not PX4's)
    px4_matrix: np.ndarray  #: n x 4 (roll, pitch, yaw, thrust), what PX4 allocates
    model_wrench: np.ndarray  #: 6 x 4, the model's wrench per unit of each PX4 command
    hover: HoverThrust


def yaw_servos(a: Allocation) -> tuple[int, ...]:
    """Actuator indices of the servos PX4 must keep for yaw: none when the motors alone
    control roll, pitch, yaw and thrust; else the servos whose yaw torque per unit is at
    least a tenth of the largest (ALIV3: theta2, theta4; its opposite rotors spin in opposite
    directions, thesis section 2.4.1, so the rotors' drag torque moves only with roll and
    pitch)."""
    motors = [i for i, kd in enumerate(a.kinds) if kd == "motor"]
    c = a.controlled[:, motors]
    nrm = np.maximum(np.linalg.norm(c, axis=1), 1e-300)[:, None]
    if np.linalg.matrix_rank(c / nrm, tol=1e-6) == 4:
        return ()
    servos = [i for i, kd in enumerate(a.kinds) if kd == "servo"]
    mz = np.abs(a.effectiveness[2, servos])
    if not servos or mz.max() == 0:
        raise UserError(f"vehicle {a.vehicle}: neither the motors nor a servo control yaw "
                        "(no companion airframe)")
    return tuple(i for i, m in zip(servos, mz) if m >= 0.1 * mz.max())


def _rotor_params(v: Vehicle, full: np.ndarray) -> tuple[list[Param], np.ndarray]:
    """CA_ROTORk_* from the model's motor columns (physical, per unit thrust set-point):
    ``CT = |F|``, axis ``F / |F|``, ``KM = -(M - p x F) . a / CT``, and the matrix PX4's
    Multirotor effectiveness builds from them."""
    params = [Param("CA_ROTOR_COUNT", v.n_motors, INT32)]
    emitted = np.zeros((6, v.n_motors))
    for k, r in enumerate(v.rotors):
        f, m = full[3:6, k], full[0:3, k]
        ct = float(np.linalg.norm(f))
        if ct == 0:
            raise UserError(f"vehicle {v.name}: rotor {r.name} gives no thrust at hover")
        axis, pos = f / ct, np.array(r.position, float)
        km = -float(np.dot(m - cross(pos, f), axis)) / ct
        emitted[0:3, k] = ct * cross(pos, axis) - ct * km * axis
        emitted[3:6, k] = ct * axis
        for ax, val in zip("XYZ", pos):
            params.append(Param(f"CA_ROTOR{k}_P{ax}", float(val), REAL32))
        for ax, val in zip("XYZ", axis):
            params.append(Param(f"CA_ROTOR{k}_A{ax}", float(val) + 0.0, REAL32))
        params += [Param(f"CA_ROTOR{k}_CT", ct, REAL32), Param(f"CA_ROTOR{k}_KM", km, REAL32)]
    return params, clean(emitted)


def _multirotor(v: Vehicle, a: Allocation, factor: float):
    """Motors alone (CA_AIRFRAME 0): parameters, emitted matrix, PX4's allocation, tuning."""
    full = per_thrust_setpoint(a, a.effectiveness, factor)
    rotors, emitted_m = _rotor_params(v, full[:, :v.n_motors])
    mix = px4_multirotor_allocation(emitted_m)[:, [0, 1, 2, 5]] * np.array([1, 1, 1, -1.0])
    n = len(a.kinds)
    emitted, matrix = np.zeros((6, n)), np.zeros((n, 4))
    emitted[:, :v.n_motors], matrix[:v.n_motors] = emitted_m, mix
    params = [Param("CA_AIRFRAME", 0, INT32), Param("MAV_TYPE", 2, INT32)] + rotors
    tune = (Param("THR_MDL_FAC", factor, REAL32),)
    return params, emitted, clean(matrix), full, tune


def _custom(v: Vehicle, a: Allocation, keep: tuple[int, ...]):
    """Motors and the yaw servos (CA_AIRFRAME 9, as the modern airframe, without the
    companion's servos): parameters, emitted matrix, PX4's allocation, tuning."""
    e = a.effectiveness.copy()
    drop = [i for i, kd in enumerate(a.kinds) if kd == "servo" and i not in keep]
    e[:, drop] = 0.0
    reduced = allocate(v, e / a.us_per_unit[None, :], weights=a.weights, trim_pwm=a.trim_pwm)
    mc = modern_config(v, reduced)
    # the companion's servos stay surfaces CA_SV_CSk with no torque, so that surface k is
    # Servo k+1 for every servo k (PX4's Custom effectiveness numbers its servos that way)
    params = list(mc.params_ca)
    emitted = mc.emitted_effectiveness.copy()
    emitted[:, drop] = 0.0
    tune = tuple(p for p in mc.params_tune if p.name != "MPC_THR_HOVER")
    return params, clean(emitted), mc.custom.matrix, mc.full_effectiveness, tune


def _output_params(a: Allocation, keep: tuple[int, ...]) -> tuple[list[Param], list[Param]]:
    """Motors on outputs 1..n_motors (Motor1..); servo k (1-based, vehicle order) on the next
    outputs: Actuator Set k for the companion's, Servo k for those PX4 keeps; the trim is a
    servo's disarmed PWM and, for the companion's, its failsafe PWM."""
    outs: list[Param] = []
    hil: list[Param] = []
    for n, kd in enumerate(a.kinds):
        if kd == "motor":
            func = FUNC_MOTOR1 + n
        else:
            func = (FUNC_SERVO1 if n in keep else FUNC_ACTUATOR_SET1) + n - a.n_motors
        outs.append(Param(f"PWM_MAIN_FUNC{n + 1}", func, INT32))
        hil.append(Param(f"HIL_ACT_FUNC{n + 1}", func, INT32))
    for n, kd in enumerate(a.kinds):
        outs += [Param(f"PWM_MAIN_MIN{n + 1}", int(a.pwm_min[n]), INT32),
                 Param(f"PWM_MAIN_MAX{n + 1}", int(a.pwm_max[n]), INT32)]
        if kd == "motor":
            outs.append(Param(f"PWM_MAIN_DIS{n + 1}", 900, INT32))
            continue
        trim = int(round(a.trim_pwm[n]))
        outs.append(Param(f"PWM_MAIN_DIS{n + 1}", trim, INT32))
        if n not in keep:
            outs.append(Param(f"PWM_MAIN_FAIL{n + 1}", trim, INT32))
    return outs, hil


def companion_config(v: Vehicle, a: Allocation) -> CompanionConfig:
    """The companion airframe's parameters for vehicle ``v`` with hover allocation ``a``.

    Raises
    ------
    UserError
        When the vehicle has more servos than PX4 has Actuator Set functions, or nothing
        but the companion's servos could control yaw.
    """
    if v.n_servos > MAX_ACTUATOR_SETS:
        raise UserError(f"vehicle {v.name}: {v.n_servos} servos, but PX4 has "
                        f"{MAX_ACTUATOR_SETS} Actuator Set functions (301-306)")
    factor = thrust_model_factor(v)
    keep = yaw_servos(a)
    if keep:
        params, emitted, matrix, full, tune = _custom(v, a, keep)
    else:
        params, emitted, matrix, full, tune = _multirotor(v, a, factor)
    hover = hover_thrust(a, factor)
    tune += (Param("MPC_THR_HOVER", hover.value, REAL32),)
    safety = (Param("COM_OBL_RC_ACT", OFFBOARD_LOSS_HOLD, INT32),
              Param("COM_OF_LOSS_T", OFFBOARD_LOSS_TIMEOUT_S, REAL32))
    outs, hil = _output_params(a, keep)
    companion = tuple(i for i, kd in enumerate(a.kinds) if kd == "servo" and i not in keep)
    return CompanionConfig(a, keep, companion, 9 if keep else 0, tuple(params), tune, safety,
                           tuple(outs), tuple(hil), emitted, clean(matrix),
                           clean(full @ matrix, 1.0), hover)


# ------------------------------------------------------------------------ file texts


def _thrust_up(w: np.ndarray) -> np.ndarray:
    """Rows Mx, My, Mz, T (= -Fz) of a 6 x m wrench matrix."""
    return np.vstack([w[0:3], -w[5:6]])


def _matrix_head(v: Vehicle, cc: CompanionConfig) -> list[str]:
    """The method and what PX4 computes from the parameters."""
    a = cc.alloc
    mine = [i for i in range(len(a.kinds)) if i < v.n_motors or i in cc.px4_servos]
    names = [a.actuator_names[i] for i in mine]
    if cc.px4_servos:
        kept = ", ".join(a.actuator_names[i] for i in cc.px4_servos)
        out = ["PX4's control allocation: CA_AIRFRAME 9 (Custom), the motors and the yaw "
               f"servos {kept}", "(as in the control-allocation airframe): the motors "
               "alone cannot give yaw, because the", "rotors' drag torque moves only "
               "together with roll and pitch (opposite rotors spin in", "opposite "
               "directions, thesis section 2.4.1). The other servos are the companion's: they",
               "stay surfaces without torque, so that surface k is Servo k+1 for every servo."]
    else:
        out = ["PX4's control allocation: CA_AIRFRAME 0 (Multirotor), the motors alone:",
               "roll and pitch from thrust differences, yaw from the rotors' drag torque,",
               "at the trim tilts; CT = |F| (N), axis = F / |F|, KM = -(M - p x F) . axis / CT",
               "of each rotor's model column (per unit thrust set-point)."]
    out += ["How PX4 builds and inverts it: ActuatorEffectivenessRotors.cpp, "
            "ActuatorEffectivenessControlSurfaces.cpp,",
            "ControlAllocationPseudoInverse.cpp (tiltquad_px4/px4/companion_airframe.py "
            "repeats it).",
            "Emitted effectiveness (rows Mx, My, Mz, Fx, Fy, Fz per PX4 unit):"]
    out += ["    " + ln for ln in matrix_lines(cc.emitted[:, mine], ["Mx", "My", "Mz", "Fx",
                                                                       "Fy", "Fz"], names)]
    out.append("N, the allocation PX4 computes from it (PX4 units per unit command):")
    out += ["    " + ln for ln in matrix_lines(cc.px4_matrix[mine], names, list(AXES))]
    out.append("On the model (tilt forces, rotor drag) one unit of each command gives "
               "(N m; T in N):")
    out += ["    " + ln for ln in matrix_lines(np.round(_thrust_up(cc.model_wrench), 6) + 0.0,
                                                ["Mx", "My", "Mz", "T"], list(AXES))]
    return out


def _servo_head(v: Vehicle, cc: CompanionConfig) -> list[str]:
    a = cc.alloc
    out = ["The companion's servos: DO_SET_ACTUATOR (index 0) param k sets Actuator Set k = "
           "the vehicle's", "servo k; PX4 maps -1..1 linearly onto PWM_MAIN_MIN..MAX (the "
           "centre parameter is for", "Servo functions only, "
           "MixingOutput::output_limit_calc_single):"]
    for i in cc.companion_servos:
        k = i - v.n_motors + 1
        name = a.actuator_names[i]
        trim = servo_set_value(a.trim_pwm[i], a.pwm_min[i], a.pwm_max[i])
        out.append(f"  output {i + 1}: {name} ({servo_role(v, name)}), Actuator Set {k} "
                   f"(function {FUNC_ACTUATOR_SET1 + k - 1}); trim {a.trim_pwm[i]:.0f} us = "
                   f"value {_n(trim + 0.0, 4)}")
    if cc.px4_servos:
        out.append("  (no output has the Actuator Set of a servo PX4 keeps: a value sent "
                   "for it does nothing)")
    return out


def _safety_head() -> list[str]:
    return [
        "When the companion stops (docs/guide/companion-px4.md):",
        "  - an Actuator Set output keeps the last DO_SET_ACTUATOR value while armed",
        "    (FunctionActuatorSet.hpp); it gives the disarmed value (PWM_MAIN_DISn = trim)",
        "    when disarmed, and the failsafe value (PWM_MAIN_FAILn = trim) only on flight",
        "    termination (MixingOutput::limitAndUpdateOutputs);",
        f"  - COM_OBL_RC_ACT {OFFBOARD_LOSS_HOLD} (Hold): without offboard set-points for "
        f"COM_OF_LOSS_T {_n(OFFBOARD_LOSS_TIMEOUT_S)} s",
        "    PX4 loiters where it is, its position loop tilting the core against the",
        "    lateral force the last tilts still give (PX4's default, Position mode, needs",
        "    a pilot: without RC it falls back to NAV_RCL_ACT, failsafe.cpp).",
        "  The companion bounds its lateral force (--max-lateral-force) so that this",
        "  hold needs only a modest core tilt.",
    ]


def companion_airframe_text(v: Vehicle, src: VehicleSource, cc: CompanionConfig, command: str,
                            sitl: bool) -> str:
    """The companion airframe script, hardware (``init.d/airframes``) or SITL
    (``init.d-posix/airframes``)."""
    a = cc.alloc
    head = ["", f"@name Tilt-Quadrotor {v.name} (companion tilts)", "", "@type Quadrotor",
            "@class Copter", ""]
    for i, kd in enumerate(a.kinds):
        name, k = a.actuator_names[i], i + 1 - v.n_motors
        head.append(f"@output Motor{i + 1} motor {name[5:]}" if kd == "motor" else
                    f"@output {'Servo' if i in cc.px4_servos else 'Peripheral'}{k} {name} "
                    f"({servo_role(v, name)})")
    head += ["", "@maintainer tiltquad-px4 (generated; put the vehicle's maintainer here)", ""]
    if sitl:
        head += ["SITL airframe: put it in ROMFS/px4fmu_common/init.d-posix/airframes/;",
                 f"PX4_SIM_MODEL={file_stem(v.name)}_companion or PX4_SYS_AUTOSTART="
                 f"{COMPANION_AUTOSTART} selects it.",
                 "In SITL the outputs have no PWM limits: a servo's -1..1 is its range "
                 "and 0 its trim.", ""]
    else:
        head += ["Hardware airframe (init.d/airframes); HIL_ACT_FUNCn give the same functions "
                 "in HITL.", ""]
    head += source_lines(src, command) + [""] + _matrix_head(v, cc) + [""]
    head += _servo_head(v, cc) + [""] + _safety_head()
    if sitl:
        head += ["", "SITL only: EKF2_GPS_CTRL 5, EKF2_GND_EFF_DZ 0, EKF2_GPS_DELAY as in the "
                 f"{MODERN_AUTOSTART} airframe:"]
        head += gps_delay_lines(v) + ground_effect_lines()
    lines = ["#!/bin/sh"] + comment_lines(head) + ["", ". ${R}etc/init.d/rc.mc_defaults", ""]
    lines += param_lines(cc.params_ca)
    lines += ["", "# Flight parameters (as in the control-allocation airframe)"]
    lines += param_lines(cc.params_tune)
    lines += ["", "# Offboard loss: hold position (see the header)"]
    lines += param_lines(cc.params_safety)
    lines += modern_tail_lines(v, cc.params_out, cc.params_hil, sitl)
    return "\n".join(lines) + "\n"


def companion_params_text(v: Vehicle, src: VehicleSource, cc: CompanionConfig,
                          command: str) -> str:
    """QGroundControl parameter file of the companion airframe (tab-separated)."""
    return qgc_params_file(
        f"tiltquad-px4 companion-tilts parameters for {v.name} (PX4 >= v1.14).", src, command,
        "See the companion airframe file for the method and the offboard-loss design.",
        cc.params_ca + cc.params_tune + cc.params_safety + cc.params_out + cc.params_hil)


def companion_files(v: Vehicle, src: VehicleSource, a: Allocation, out: Path,
                    command: str) -> dict[Path, str]:
    """The companion airframes (hardware, SITL) and ``.params`` under
    ``out/airframes/companion/``."""
    cc = companion_config(v, a)
    stem = f"{file_stem(v.name)}_companion"
    base = out / "airframes" / "companion"
    return {base / "init.d" / "airframes" / f"{COMPANION_AUTOSTART}_{stem}":
            companion_airframe_text(v, src, cc, command, sitl=False),
            base / "init.d-posix" / "airframes" / f"{COMPANION_AUTOSTART}_{stem}":
            companion_airframe_text(v, src, cc, command, sitl=True),
            base / f"{stem}.params": companion_params_text(v, src, cc, command)}
