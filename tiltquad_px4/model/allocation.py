"""Control allocation from the hover effectiveness matrix, normalised to PX4's units.

Method (the thesis used Bv of eq. 2.8.12 column by column, section 5.2; this is the
pseudo-inverse that PX4's own allocator and ``px_generate_mixers.py`` use):

1. Effectiveness per PX4 actuator unit: the model's effectiveness (N m or N per us of PWM) times
   the PWM span of one unit: motors 0..1 over [pwm_min, pwm_max] (us per unit = max - min),
   servos -1..1 over [pwm_min, pwm_max] (us per unit = (max - min) / 2).
2. Controlled axes: roll, pitch, yaw torque (Mx, My, Mz) and thrust T = -Fz, optionally also the
   lateral forces Fx, Fy as zero targets (``lateral=True``).
3. Weighted minimum-norm pseudo-inverse ``P = W^-1 B^T (B W^-1 B^T)^-1`` (W = I by default,
   which is what PX4's allocator does), actuators x axes.
4. PX4 normalisation in the style of ``px_generate_mixers.py`` (``normalize_mix_px4``): roll and
   pitch share one scale, ``max(|P_roll|, |P_pitch|) / sqrt(n_motors / 2)`` over the motor rows;
   yaw is scaled so that its largest |coefficient| is 1; thrust so that the mean non-zero
   thrust coefficient is 1 (thrust 0..1 spans each motor's full range). Normalised allocation
   ``N = P / scale``; one unit of a command means ``1 / scale`` N m (or N).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.rotations import cross
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["actuator_units", "allocate", "allocate_px4_custom", "Allocation", "AXES", "AXIS_ROWS",
           "clean", "CLEAN_REL", "hover_signal", "normalisation", "per_thrust_setpoint",
           "px4_custom_effectiveness", "RANK_REL_TOL", "relative_thrust", "thrust_model_factor",
           "thrust_model_slope", "uncontrollable_axes"]

AXES = ("roll", "pitch", "yaw", "thrust")
AXIS_ROWS = ("Mx", "My", "Mz", "T")
#: relative size below which a computed number is noise (cleaned to 0 for deterministic output)
CLEAN_REL = 1e-12
RANK_REL_TOL = 1e-6


@dataclass(frozen=True)
class Allocation:
    """A normalised allocation for one vehicle at hover."""

    vehicle: str
    actuator_names: tuple[str, ...]
    kinds: tuple[str, ...]  #: "motor" or "servo" per actuator
    pwm_min: np.ndarray  #: us per actuator
    pwm_max: np.ndarray
    trim_pwm: np.ndarray  #: hover trim, us
    us_per_unit: np.ndarray  #: PWM us per PX4 actuator unit
    effectiveness: np.ndarray  #: 6 x n, per PX4 unit: Mx, My, Mz (N m), Fx, Fy, Fz (N)
    controlled: np.ndarray  #: 4 x n, per PX4 unit: Mx, My, Mz, T (= -Fz)
    pinv: np.ndarray  #: n x 4, PX4 units per N m / N, before normalisation
    scale: np.ndarray  #: (4,) normalisation divisors of the pinv columns
    matrix: np.ndarray  #: n x 4 normalised allocation (PX4 units per unit command)
    weights: np.ndarray  #: actuator weights of the pseudo-inverse
    lateral: bool  #: Fx, Fy were zero targets

    @property
    def n_motors(self) -> int:
        return self.kinds.count("motor")

    @property
    def command_wrench(self) -> np.ndarray:
        """(4,) N m, N m, N m, N produced by one unit of roll, pitch, yaw, thrust command."""
        return 1.0 / self.scale

    def wrench_per_command(self, effectiveness: np.ndarray | None = None) -> np.ndarray:
        """6 x 4: body wrench (Mx, My, Mz, Fx, Fy, Fz) per unit command, with this allocation
        applied to ``effectiveness`` (default: the vehicle's own, per PX4 unit)."""
        e = self.effectiveness if effectiveness is None else effectiveness
        return e @ self.matrix

    def coupling(self, effectiveness: np.ndarray | None = None) -> np.ndarray:
        """4 x 4: axes produced (rows Mx, My, Mz, T, each divided by its unit-command wrench)
        per unit command (columns roll, pitch, yaw, thrust). The identity is a perfect
        decoupling."""
        w = self.wrench_per_command(effectiveness)
        c = np.vstack([w[0:3], -w[5:6]])
        return c / self.command_wrench[:, None]


def clean(a: np.ndarray, ref: float | None = None) -> np.ndarray:
    """Set numerical noise (|x| < 1e-12 of ``ref``, default the largest |x|) to exactly 0."""
    a = np.array(a, dtype=float)
    r = float(np.max(np.abs(a))) if ref is None else ref
    a[np.abs(a) < CLEAN_REL * max(r, 1e-300)] = 0.0
    return a + 0.0  # no negative zeros


def actuator_units(v: Vehicle) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Kinds, PWM min, PWM max and us per PX4 unit of every actuator (motors then servos)."""
    kinds = tuple(["motor"] * v.n_motors + ["servo"] * v.n_servos)
    lo = np.array([r.motor.pwm_min for r in v.rotors] + [s.pwm_min for s in v.servos], float)
    hi = np.array([r.motor.pwm_max for r in v.rotors] + [s.pwm_max for s in v.servos], float)
    per_unit = np.where(np.array(kinds) == "motor", hi - lo, (hi - lo) / 2.0)
    return kinds, lo, hi, per_unit


def uncontrollable_axes(controlled: np.ndarray) -> list[tuple[str, list[str]]]:
    """For a rank-deficient 4 x n matrix: per missing direction, the axis that cannot be
    controlled and the axes it is tied to (from the left null space, rows made unit-norm)."""
    norms = np.linalg.norm(controlled, axis=1)
    out = []
    dead = [AXES[i] for i in range(4) if norms[i] == 0]
    for name in dead:
        out.append((name, []))
    live = norms > 0
    b = controlled[live] / norms[live, None]
    u, s, _ = np.linalg.svd(b)
    tol = RANK_REL_TOL * (s[0] if s.size else 1.0)
    names = [AXES[i] for i in range(4) if live[i]]
    full = np.zeros(b.shape[0])
    full[: s.size] = s
    for k in range(b.shape[0]):
        if full[k] > tol:
            continue
        w = u[:, k]
        order = np.argsort(-np.abs(w))
        main = names[order[0]]
        tied = [names[j] for j in order[1:] if abs(w[j]) > 0.05 * abs(w[order[0]])]
        out.append((main, tied))
    return out


def allocate(v: Vehicle, effectiveness_us: np.ndarray | None = None, *,
             weights: np.ndarray | None = None, lateral: bool = False,
             trim_pwm: np.ndarray | None = None) -> Allocation:
    """Normalised allocation of ``v`` at hover (see the module docstring for the method).

    Parameters
    ----------
    effectiveness_us
        6 x n, rows Mx, My, Mz (N m/us), Fx, Fy, Fz (N/us); default ``linearize(v)``.
    weights
        Actuator weights of the pseudo-inverse (larger = used less); default all 1.
    lateral
        Also hold Fx and Fy at zero (where the actuators can).

    Raises
    ------
    UserError
        If roll, pitch, yaw and thrust cannot all be controlled (the message names the axis).
    """
    if effectiveness_us is None or trim_pwm is None:
        lin = linearize(v)
        effectiveness_us = lin.effectiveness if effectiveness_us is None else effectiveness_us
        trim_pwm = lin.trim.pwm if trim_pwm is None else trim_pwm
    kinds, lo, hi, per_unit = actuator_units(v)
    e = np.asarray(effectiveness_us, float) * per_unit[None, :]
    c = np.vstack([e[0:3], -e[5:6]])
    rank = np.linalg.matrix_rank(c / np.maximum(np.linalg.norm(c, axis=1), 1e-300)[:, None],
                                 tol=RANK_REL_TOL)
    if rank < 4:
        parts = []
        for main, tied in uncontrollable_axes(c):
            parts.append(main + (f" (it moves only together with {' and '.join(tied)})"
                                 if tied else " (no actuator acts on it)"))
        raise UserError(f"vehicle {v.name}: the effectiveness matrix has rank {rank} of 4 for "
                        f"roll, pitch, yaw and thrust: {'; '.join(parts)} cannot be controlled")
    rows = c
    if lateral:
        for r in (3, 4):
            cand = np.vstack([rows, e[r:r + 1]])
            nrm = np.maximum(np.linalg.norm(cand, axis=1), 1e-300)[:, None]
            if np.linalg.matrix_rank(cand / nrm, tol=RANK_REL_TOL) == cand.shape[0]:
                rows = cand
    w = np.ones(len(kinds)) if weights is None else np.asarray(weights, float)
    if w.shape != (len(kinds),) or np.any(w <= 0):
        raise UserError(f"weights: need {len(kinds)} positive values, got {w.tolist()}")
    winv = np.diag(1.0 / w)
    p_all = winv @ rows.T @ np.linalg.inv(rows @ winv @ rows.T)
    p = clean(p_all[:, 0:4])
    scale = normalisation(p, kinds)
    n = clean(p / scale[None, :])
    return Allocation(
        vehicle=v.name, actuator_names=tuple(v.actuator_names), kinds=kinds, pwm_min=lo,
        pwm_max=hi, trim_pwm=np.asarray(trim_pwm, float), us_per_unit=per_unit,
        effectiveness=clean(e), controlled=clean(c), pinv=p, scale=scale, matrix=n,
        weights=w, lateral=lateral)


def normalisation(p: np.ndarray, kinds: tuple[str, ...]) -> np.ndarray:
    """Column divisors of ``px_generate_mixers.normalize_mix_px4``, adapted to 4 axes and to
    motors plus servos (roll/pitch from the motor rows, yaw from all rows, thrust mean)."""
    motors = np.array(kinds) == "motor"
    rows = p[motors] if motors.any() else p
    nm = rows.shape[0]
    rp = max(np.linalg.norm(rows[:, 0]), np.linalg.norm(rows[:, 1])) / np.sqrt(nm / 2.0)
    if rp == 0:
        rp = max(np.linalg.norm(p[:, 0]), np.linalg.norm(p[:, 1])) / np.sqrt(p.shape[0] / 2.0)
    yaw = float(np.max(np.abs(p[:, 2])))
    t = p[:, 3]
    nz = np.abs(t) > CLEAN_REL * max(float(np.max(np.abs(t))), 1e-300)
    thrust = float(np.sum(t[nz]) / np.count_nonzero(nz))
    return np.array([rp, rp, yaw, thrust])


def px4_custom_effectiveness(alloc: Allocation, positions: np.ndarray) -> np.ndarray:
    """6 x n effectiveness that PX4's Custom airframe (CA_AIRFRAME 9) can represent, in the
    same PX4 units: each rotor gives only the moment of its thrust about the CG, ``p x F``
    (Custom disables the propeller's KM reaction torque), and servos give torque only
    (control surfaces have no force column).

    ``positions`` is n_motors x 3 (m, FRD from the CG)."""
    e = alloc.effectiveness.copy()
    motors = np.flatnonzero(np.array(alloc.kinds) == "motor")
    for k, i in enumerate(motors):
        e[0:3, i] = cross(positions[k], e[3:6, i])
    servos = np.flatnonzero(np.array(alloc.kinds) == "servo")
    e[3:6, servos] = 0.0
    return clean(e)


def hover_signal(alloc: Allocation) -> np.ndarray:
    """Each motor's hover command as PX4's relative control signal, 0..1 over
    [pwm_min, pwm_max]."""
    m = np.array(alloc.kinds) == "motor"
    return (alloc.trim_pwm[m] - alloc.pwm_min[m]) / (alloc.pwm_max[m] - alloc.pwm_min[m])


def thrust_model_slope(signal: np.ndarray | float, factor: float) -> np.ndarray:
    """d(rel_thrust)/d(rel_signal) of PX4's thrust model (``THR_MDL_FAC``):
    ``rel_thrust = factor x^2 + (1 - factor) x``."""
    return 2.0 * factor * np.asarray(signal, float) + (1.0 - factor)


def relative_thrust(signal: np.ndarray | float, factor: float) -> np.ndarray:
    """PX4's thrust model: relative thrust of a relative control signal ``x`` (0..1)."""
    x = np.asarray(signal, float)
    return factor * x * x + (1.0 - factor) * x


def thrust_model_factor(v: Vehicle, samples: int = 201) -> float:
    """PX4's ``THR_MDL_FAC`` that fits the model's static thrust curve (eqs. 2.3.4, 2.3.10:
    ``w = Kd (pwm - pwm_zero)``, ``T = kt w^2``), least squares over the motor's running
    range (pwm >= the dead zone), with thrust and signal relative to their values at
    ``pwm_min`` and ``pwm_max``; clamped to PX4's range 0..1. For a motor with
    ``pwm_zero = pwm_min`` the curve is exactly ``x^2`` and the factor is 1."""
    num = den = 0.0
    for r in v.rotors:
        m = r.motor
        span = m.pwm_max - m.pwm_min
        start = max(m.pwm_min, m.dead_zone_us)
        pwm = np.linspace(start, m.pwm_max, samples)
        x = (pwm - m.pwm_min) / span
        w = np.maximum(pwm - m.pwm_zero, 0.0)
        t_lo = max(m.pwm_min - m.pwm_zero, 0.0) ** 2
        rel = (w ** 2 - t_lo) / ((m.pwm_max - m.pwm_zero) ** 2 - t_lo)
        basis = x * x - x
        num += float(np.sum((rel - x) * basis))
        den += float(np.sum(basis * basis))
    f = num / den if den > 0 else 0.0
    return float(min(1.0, max(0.0, round(f, 3))))


def allocate_px4_custom(v: Vehicle, alloc: Allocation,
                        thrust_model: float = 0.0) -> Allocation:
    """The allocation PX4's Custom effectiveness leads to (see :func:`px4_custom_effectiveness`).

    With ``thrust_model`` (PX4's ``THR_MDL_FAC``) > 0 the motor columns are per unit of PX4's
    motor *thrust* set-point (PX4 turns it into the control signal through its thrust model),
    i.e. the per-signal columns divided by :func:`thrust_model_slope` at hover; roll, pitch
    and yaw keep the normalisation of the per-signal allocation (one unit of command is the
    same torque as with ``thrust_model = 0`` and in the legacy mixers), thrust is normalised
    again (one unit = all motors at full thrust set-point).

    Raises
    ------
    UserError
        If that representation leaves an axis uncontrollable.
    """
    pos = np.array([r.position for r in v.rotors], float)
    e = px4_custom_effectiveness(alloc, pos) / alloc.us_per_unit[None, :]
    base = allocate(v, e, weights=alloc.weights, lateral=False, trim_pwm=alloc.trim_pwm)
    if thrust_model <= 0.0:
        return base
    motors = np.flatnonzero(np.array(alloc.kinds) == "motor")
    e = e.copy()
    e[:, motors] /= thrust_model_slope(hover_signal(alloc), thrust_model)[None, :]
    c = allocate(v, e, weights=alloc.weights, lateral=False, trim_pwm=alloc.trim_pwm)
    scale = np.r_[base.scale[0:3], c.scale[3]]
    return replace(c, scale=scale, matrix=clean(c.pinv / scale[None, :]))


def per_thrust_setpoint(alloc: Allocation, effectiveness: np.ndarray,
                        thrust_model: float) -> np.ndarray:
    """``effectiveness`` (6 x n per PX4 unit of control signal) with its motor columns per unit
    of PX4's thrust set-point under thrust model ``thrust_model``, linearised at hover."""
    e = np.array(effectiveness, float)
    motors = np.flatnonzero(np.array(alloc.kinds) == "motor")
    e[:, motors] /= thrust_model_slope(hover_signal(alloc), thrust_model)[None, :]
    return e
