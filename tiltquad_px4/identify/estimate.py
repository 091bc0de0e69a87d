"""Identification of a vehicle from its logs: the actuator lags, the thrust map, the moment
and force rows of Bv (section 2.8, per us), the inertia diagonal and KQ.

1. Time constants and dead time, with per axis the coefficients KT / I and KQ / I of the
   rotors' moment per unit KT and reaction torque per unit KQ (eqs. 2.5.16-2.5.17): Gauss-
   Newton on the rotational rows (:mod:`tiltquad_px4.identify.lags`).
2. KT: the specific force along body z against the rotors' sum of n_z w^2 over the mass
   (eqs. 2.3.10, 2.5.15); the motor gain from the vehicle file turns PWM into speed.  With
   step 1 it gives the inertia diagonal and KQ.
3. Bv (section 2.8, per us): the linearisation of the identified vehicle, and, model-free,
   the regression of the angular accelerations and specific forces on each actuator's
   deviation from its trim.

Uncertainty throughout is the delete-one-block jackknife (:mod:`tiltquad_px4.identify.lsq`);
what the logs do not determine is refused with the quantity named.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.identify.data import IdentData
from tiltquad_px4.identify.equations import LogEquations
from tiltquad_px4.identify.lags import LagFit, fit_lags
from tiltquad_px4.identify.lsq import BLOCKS, Spread, block_sums, jackknife, solve
from tiltquad_px4.identify.vehicle_out import identified_vehicle
from tiltquad_px4.model.dynamics import PlantArrays
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["AXES", "Estimate", "Identification", "MAX_RELATIVE_INTERVAL", "identify"]

AXES = ("roll", "pitch", "yaw")
#: the widest 95 % interval accepted, relative to the estimate
MAX_RELATIVE_INTERVAL = 0.3
#: the smallest spread (std) of an actuator's command that counts as excited, us
MIN_EXCITATION_US = 2.0
#: the largest condition number of an effectiveness fit's (scaled) normal equations
MAX_CONDITION = 1e4


@dataclass
class Estimate:
    """One identified value with its jackknife standard error and 95 % interval."""

    name: str
    value: float
    se: float
    lo: float
    hi: float
    unit: str

    def to_dict(self) -> dict[str, float | str]:
        """The JSON form."""
        return {"value": self.value, "se": self.se, "lo": self.lo, "hi": self.hi,
                "unit": self.unit}


@dataclass
class Identification:
    """What :func:`identify` found.

    ``bv``: rows p', q', r', u', v', w' (as :data:`tiltquad_px4.model.linear.BV_ROWS`) by
    actuator, per us, of the identified vehicle; ``bv_regression``: the same rows fitted
    model-free; ``vaf``: variance accounted for, %, per fitted signal.
    """

    logs: list[str]
    values: dict[str, Estimate]
    bv: Spread
    bv_regression: Spread
    actuators: list[str]
    trim_pwm: np.ndarray
    vaf: dict[str, float] = field(default_factory=dict)
    condition: dict[str, float] = field(default_factory=dict)
    #: ``t`` (s, the logs one after the other), ``measured`` and ``fitted`` (n, 3) angular
    #: accelerations of the rotational rows, for the report's plots
    series: dict[str, np.ndarray] = field(default_factory=dict)
    #: what was left out and why
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """The JSON form of the report."""
        def plain(a: np.ndarray) -> list:
            return [[None if not np.isfinite(x) else float(x) for x in row] for row in a]

        def rows(s: Spread) -> dict:
            return {"rows": ["p'", "q'", "r'", "u'", "v'", "w'"], "actuators": self.actuators,
                    "value": plain(s.value), "se": plain(s.se), "lo": plain(s.lo),
                    "hi": plain(s.hi), "unit": "rad/s^2 or m/s^2 per us",
                    "null": "an actuator the logs do not excite"}
        return {"logs": self.logs, "values": {k: e.to_dict() for k, e in self.values.items()},
                "bv": rows(self.bv), "bv_regression": rows(self.bv_regression),
                "trim_pwm_us": self.trim_pwm.tolist(), "vaf_percent": self.vaf,
                "condition_number": self.condition, "notes": self.notes}


class _Stack:
    """The equations of every log stacked, with jackknife blocks by time (the logs one
    after the other)."""

    def __init__(self, eqs: list[LogEquations]) -> None:
        self.eqs = eqs
        self.y_rot = np.vstack([e.y_rot for e in eqs])
        self.y_acc = np.vstack([e.y_acc for e in eqs])
        offsets = np.cumsum([0.0] + [e.t_acc[-1] - e.t_acc[0] + 1.0 for e in eqs])
        t_rot = np.concatenate([e.t_rot - e.t_acc[0] + o for e, o in zip(eqs, offsets)])
        t_acc = np.concatenate([e.t_acc - e.t_acc[0] + o for e, o in zip(eqs, offsets)])
        span = offsets[-1]
        self.b_rot = np.minimum((t_rot * BLOCKS / span).astype(int), BLOCKS - 1)
        self.b_acc = np.minimum((t_acc * BLOCKS / span).astype(int), BLOCKS - 1)

    def pwm(self, tau_m: float, tau_s: float, delay: float, squared: bool = False
            ) -> tuple[np.ndarray, np.ndarray]:
        parts = [e.pwm_regressors(tau_m, tau_s, delay, squared) for e in self.eqs]
        return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])

    def wrench(self, tau_m: float, tau_s: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
        parts = [e.wrench_regressors(tau_m, tau_s, delay) for e in self.eqs]
        return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])

    def axis_design(self, theta: np.ndarray) -> list[np.ndarray]:
        """Per axis: moment per unit KT, reaction torque per unit KQ, 1 (the rotational rows
        for lags ``theta`` = log tau_m, log tau_s, dead time)."""
        w = np.vstack([e.moment_regressors(float(np.exp(theta[0])), float(np.exp(theta[1])),
                                           float(theta[2])) for e in self.eqs])
        one = np.ones((w.shape[0], 1))
        return [np.hstack([w[:, [a, 3 + a]], one]) for a in range(3)]


def _with_ones(x: np.ndarray) -> np.ndarray:
    return np.hstack([x, np.ones((x.shape[0], 1))])


def _scale(y: np.ndarray) -> np.ndarray:
    return np.maximum(((y - y.mean(axis=0)) ** 2).sum(axis=0), 1e-300)


def _condition(sums) -> float:
    g = sums.total().gram
    d = np.sqrt(np.maximum(np.diag(g), 1e-300))
    return float(np.linalg.cond(g / np.outer(d, d)))


def _regression_rows(stack: _Stack, lags: tuple[float, float, float], used: list[int]
                     ) -> tuple[Spread, dict[str, float], dict[str, float]]:
    """The moment and force rows of Bv fitted model-free (6 x n_actuators, per us; NaN in
    the columns of actuators not in ``used``), the VAF of each row's fit and the condition
    numbers of the two fits."""
    rot, acc = stack.pwm(*lags, squared=True)
    s_rot = block_sums(_with_ones(rot[:, used]), stack.y_rot, stack.b_rot)
    s_acc = block_sums(_with_ones(acc[:, used]), stack.y_acc, stack.b_acc)

    def rows(b: int | None) -> np.ndarray:
        out = np.full((6, rot.shape[1]), np.nan)
        out[:, used] = np.vstack([solve(s_rot.total(b))[0][:-1].T,
                                  solve(s_acc.total(b))[0][:-1].T])
        return out
    vaf = {}
    for s, y, names in ((s_rot, stack.y_rot, ("p'", "q'", "r'")),
                        (s_acc, stack.y_acc, ("u'", "v'", "w'"))):
        _, ssr = solve(s.total())
        vaf.update({f"Bv regression {nm}": float(100.0 * (1.0 - ssr[i] / _scale(y)[i]))
                    for i, nm in enumerate(names)})
    cond = {"moment rows": _condition(s_rot), "force rows": _condition(s_acc)}
    return jackknife(rows), vaf, cond


#: the physical values in the order :func:`_physical` returns them
PHYSICAL = (("KT", "N s^2"), ("Ixx", "kg m^2"), ("Iyy", "kg m^2"), ("Izz", "kg m^2"),
            ("KQ", "N m s^2"), ("motor time constant", "s"), ("servo time constant", "s"),
            ("dead time", "s"))


def _physical(stack: _Stack, fit: LagFit, mass: float
              ) -> tuple[Spread, list[np.ndarray], dict[str, float]]:
    """KT, Ixx, Iyy, Izz, KQ (inverse-variance mean over the axes) and the lags, jointly
    jackknifed (the spread and the leave-one-block-out replicates), with the VAF of the
    thrust and per-axis moment fits."""
    th = fit.theta
    _, w_acc = stack.wrench(float(np.exp(th[0])), float(np.exp(th[1])), float(th[2]))
    s_kt = block_sums(w_acc[:, 2:3] / mass, stack.y_acc[:, 2], stack.b_acc)

    def raw(b: int | None) -> np.ndarray:
        coef = solve(fit.sums.total(b))[0][:, 0]
        kt = solve(s_kt.total(b))[0][0, 0]
        lag = th.copy()
        lag[fit.active] += coef[9:]
        beta = coef[:9].reshape(3, 3)
        return np.r_[kt, kt / beta[:, 0], kt * beta[:, 1] / beta[:, 0], np.exp(lag[:2]),
                     lag[2]]
    first = jackknife(raw)
    w, spread_kq = _random_effects(first.value[4:7], first.se[4:7])

    def final(b: int | None) -> np.ndarray:
        r = raw(b)
        return np.r_[r[:4], np.dot(w, r[4:7]) / w.sum(), r[7:]]
    reps = [final(b) for b in range(BLOCKS)]
    vaf = {"thrust": float(100 * (1 - solve(s_kt.total())[1][0] / _scale(stack.y_acc)[2]))}
    resid = _axis_residuals(stack, fit, solve(fit.sums.total())[0][:, 0])
    for a in range(3):
        vaf[f"{AXES[a]} moment"] = float(100 * (1 - (resid[a] ** 2).sum()
                                                / _scale(stack.y_rot)[a]))
    spread = jackknife(final)
    if spread_kq > spread.se[4]:          # the axes disagree beyond their own spread
        h = (spread.hi[4] - spread.value[4]) * spread_kq / spread.se[4]
        spread.se[4], spread.lo[4], spread.hi[4] = (spread_kq, spread.value[4] - h,
                                                    spread.value[4] + h)
    return spread, reps, vaf


def _random_effects(values: np.ndarray, se: np.ndarray) -> tuple[np.ndarray, float]:
    """Weights of a random-effects mean (DerSimonian-Laird) of per-axis estimates of one
    quantity, and its standard error: when the axes disagree beyond their standard errors,
    the disagreement counts as uncertainty of the mean."""
    w0 = 1.0 / np.maximum(se, 1e-300) ** 2
    mean = np.dot(w0, values) / w0.sum()
    q = float(np.dot(w0, (values - mean) ** 2))
    tau2 = max(0.0, (q - (values.size - 1)) / (w0.sum() - (w0 ** 2).sum() / w0.sum()))
    w = 1.0 / (np.maximum(se, 1e-300) ** 2 + tau2)
    return w, float(np.sqrt(1.0 / w.sum()))


def _series(stack: _Stack, fit: LagFit) -> dict[str, np.ndarray]:
    """Measured and fitted angular accelerations of the rotational rows."""
    resid = _axis_residuals(stack, fit, solve(fit.sums.total())[0][:, 0])
    offsets = np.cumsum([0.0] + [e.t_acc[-1] - e.t_acc[0] + 1.0 for e in stack.eqs])
    t = np.concatenate([e.t_rot - e.t_acc[0] + o for e, o in zip(stack.eqs, offsets)])
    return {"t": t, "measured": stack.y_rot,
            "fitted": stack.y_rot - np.column_stack(resid)}


def _axis_residuals(stack: _Stack, fit: LagFit, coef: np.ndarray) -> list[np.ndarray]:
    """Per axis: the rotational rows' residuals of the final fit, rad/s^2."""
    x = stack.axis_design(fit.theta)
    return [stack.y_rot[:, a] - x[a] @ coef[3 * a : 3 * a + 3] for a in range(3)]


def _model_rows(base: Vehicle, phys: Spread, reps: list[np.ndarray]) -> Spread:
    """Bv of the identified vehicle, jackknifed through the physical replicates."""
    def bv(vals: np.ndarray) -> np.ndarray:
        v = identified_vehicle(base, vals[0], vals[4], vals[1:4], vals[5],
                               vals[6] if base.servos else None)
        return linearize(v).Bv
    full = bv(phys.value)
    return jackknife(lambda b: full if b is None else bv(reps[b]))


def _collinear(stack: _Stack, lags: tuple[float, float, float], used: list[int],
               names: list[str]) -> list[str]:
    """The actuators whose regressor the others explain to R^2 > 0.999."""
    rot, _ = stack.pwm(*lags, squared=True)
    x = _with_ones(rot[:, used])
    out = []
    for j, i in enumerate(used):
        others = np.delete(x, j, axis=1)
        coef = np.linalg.lstsq(others, x[:, j], rcond=None)[0]
        resid = x[:, j] - others @ coef
        if resid.var() < 1e-3 * max(x[:, j].var(), 1e-300):
            out.append(names[i])
    return out or [names[i] for i in used]


def _estimate(name: str, s: Spread, unit: str, i: int) -> Estimate:
    return Estimate(name, float(s.value[i]), float(s.se[i]), float(s.lo[i]), float(s.hi[i]),
                    unit)


def _check_excitation(stack: _Stack, vehicle: Vehicle) -> tuple[list[int], list[str]]:
    """The actuators whose command varies enough, and notes on the servos that do not;
    refuses when a motor hardly varies (or no servo does) in the airborne data."""
    _, acc = stack.pwm(vehicle.rotors[0].motor.time_constant,
                       vehicle.servos[0].time_constant if vehicle.servos else 0.1, 0.0)
    spread = acc.std(axis=0)
    used, notes = [], []
    for i, (name, s) in enumerate(zip(vehicle.actuator_names, spread)):
        why = (f"{name}: the logs do not excite it (its command varies by {s:.2f} us rms; at "
               f"least {MIN_EXCITATION_US:g} us needed)")
        if s >= MIN_EXCITATION_US:
            used.append(i)
        elif i < vehicle.n_motors:
            raise UserError(why + ": fly the identification manoeuvre")
        else:
            notes.append(why + "; its Bv columns are left out of the regression")
    if vehicle.servos and len(used) == vehicle.n_motors:
        raise UserError("servo time constant: the logs excite no servo; fly the "
                        "identification manoeuvre")
    return used, notes


def _check_interval(e: Estimate) -> None:
    half = 0.5 * (e.hi - e.lo)
    if not np.isfinite(half) or half > MAX_RELATIVE_INTERVAL * abs(e.value):
        raise UserError(f"{e.name}: the logs do not determine it: {e.value:.4g} +- "
                        f"{half:.2g} {e.unit} (95 %), wider than "
                        f"{100 * MAX_RELATIVE_INTERVAL:.0f} % of the estimate")


def identify(datas: list[IdentData], vehicle: Vehicle) -> Identification:
    """Identify ``vehicle``'s lags, thrust map, Bv rows, inertia diagonal and KQ from the
    logs ``datas`` (geometry, mass, motor gain and servo gains as in ``vehicle``).

    Raises UserError naming the quantity when the logs do not determine it.
    """
    arrays = PlantArrays(vehicle)
    stack = _Stack([LogEquations(d, vehicle, arrays) for d in datas])
    used, notes = _check_excitation(stack, vehicle)
    tau_s0 = vehicle.servos[0].time_constant if vehicle.servos else 0.1
    theta0 = np.array([np.log(vehicle.rotors[0].motor.time_constant), np.log(tau_s0), 0.0])
    fit = fit_lags(stack.axis_design, stack.y_rot, stack.b_rot, theta0,
                   [0, 1, 2] if vehicle.servos else [0, 2])
    phys, reps, vaf = _physical(stack, fit, vehicle.mass)
    lags = (float(phys.value[5]), float(phys.value[6]), float(phys.value[7]))
    bv_reg, vaf_reg, cond = _regression_rows(stack, lags, used)
    if cond["moment rows"] > MAX_CONDITION:
        names = _collinear(stack, lags, used, vehicle.actuator_names)
        notes.append(f"Bv regression: {', '.join(names)} move together (condition number "
                     f"{cond['moment rows']:.3g} > {MAX_CONDITION:g}), so their columns "
                     "cannot be told apart model-free; only the identified model's Bv is "
                     "given")
        nan = np.full_like(bv_reg.value, np.nan)
        bv_reg = Spread(nan, nan, nan, nan)
    values = {nm: _estimate(nm, phys, unit, i) for i, (nm, unit) in enumerate(PHYSICAL)
              if vehicle.servos or nm != "servo time constant"}
    for e in values.values():
        if e.name != "dead time":
            _check_interval(e)
    bv = _model_rows(vehicle, phys, reps)
    trim = np.median(np.vstack([e.trim for e in stack.eqs]), axis=0)
    return Identification([d.name for d in datas], values, bv, bv_reg, vehicle.actuator_names,
                          trim, {**vaf, **vaf_reg}, cond, _series(stack, fit), notes)
