"""PX4's rate and attitude gains designed from the vehicle model, with their margins.

Plant per axis (:mod:`tiltquad_px4.gnc.px4_loops`): the inertia (thesis eq. 2.5.14) and the
torque one unit of PX4's normalised command makes through the allocation PX4 runs (the hover
effectiveness of thesis eqs. 2.4.1, 2.8.6 and 2.8.12 times the normalised allocation of
:mod:`tiltquad_px4.model.allocation`), split into the motors' share (lag: the motor time
constant, eq. 2.3.4) and the servos' share (lag: the servo time constant, eq. 2.3.5).

Design, per rate axis: for each derivative time ``Td = D / P`` on a grid up to the slowest time
constant of the actuators that make at least a tenth of the torque (the D term's lead then at
most cancels that lag), the largest ``P`` whose loop keeps the phase-margin and gain-margin
targets, with the integral corner a fifth of the crossover (``I = P wc / 5``); the ``Td`` with
the highest crossover wins. Then the attitude
gain: the largest ``MC_*_P`` whose attitude loop (around the closed rate loop) keeps its own
phase-margin target. ``K`` scales P, I and D together only when a gain would leave PX4's
parameter range (``mc_rate_control_params.c``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from tiltquad_px4.gnc.px4_loops import (
    AxisGains,
    AxisLoop,
    AxisPlant,
    LoopMargins,
    LoopTiming,
    margins,
)
from tiltquad_px4.model.allocation import (
    Allocation,
    allocate,
    allocate_px4_custom,
    per_thrust_setpoint,
    thrust_model_factor,
)
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["AXES", "AxisDesign", "DesignTargets", "GainDesign", "PX4_DEFAULT_GAINS",
           "PX4_DEFAULT_TIMING", "PX4_GAIN_RANGES", "axis_plants", "design_axis",
           "design_px4_gains", "evaluate"]

AXES = ("roll", "pitch", "yaw")
#: PX4 v1.17's defaults (mc_rate_control_params.c, mc_att_control_params.c)
PX4_DEFAULT_GAINS = {
    "roll": AxisGains(p=0.15, i=0.2, d=0.003, k=1.0, attitude_p=4.0),
    "pitch": AxisGains(p=0.15, i=0.2, d=0.003, k=1.0, attitude_p=4.0),
    "yaw": AxisGains(p=0.2, i=0.1, d=0.0, k=1.0, attitude_p=2.8),
}
#: PX4 v1.17's IMU_GYRO_CUTOFF and IMU_DGYRO_CUTOFF defaults (imu_gyro_parameters.c), at
#: SITL's 250 Hz gyro
PX4_DEFAULT_TIMING = LoopTiming(rate_hz=250.0, gyro_cutoff_hz=40.0, dgyro_cutoff_hz=20.0)
#: (P max, D max, attitude P max) of each axis' parameter metadata; K is 0.01..5
PX4_GAIN_RANGES = {"roll": (0.5, 0.01, 12.0), "pitch": (0.6, 0.01, 12.0),
                   "yaw": (0.6, 0.01, 5.0)}
_K_MAX = 5.0
_W = np.logspace(-1, math.log10(math.pi * 250.0 * 0.999), 1500)


@dataclass(frozen=True)
class DesignTargets:
    """What the design keeps: phase and gain margins of the rate and attitude loops."""

    rate_phase_margin_deg: float = 50.0
    attitude_phase_margin_deg: float = 60.0
    gain_margin_db: float = 6.0
    integral_ratio: float = 5.0  #: crossover / integral corner


@dataclass(frozen=True)
class AxisDesign:
    """One axis: its plant, the gains and the margins of both loops."""

    plant: AxisPlant
    gains: AxisGains
    rate: LoopMargins
    attitude: LoopMargins


@dataclass(frozen=True)
class GainDesign:
    """Designed gains and PX4's defaults, evaluated on the same model."""

    vehicle: str
    timing: LoopTiming
    targets: DesignTargets
    designed: dict[str, AxisDesign]
    default: dict[str, AxisDesign]


def _grid(timing: LoopTiming) -> np.ndarray:
    nyq = math.pi * timing.rate_hz * 0.999
    return _W if timing.rate_hz == 250.0 else np.logspace(-1, math.log10(nyq), 1500)


def axis_plants(v: Vehicle, px4: str = "modern") -> dict[str, AxisPlant]:
    """The three axes' plants under the allocation PX4 runs: the Custom effectiveness of the
    modern airframes (motors in thrust set-point units through THR_MDL_FAC) or the legacy
    mixer's normalised allocation."""
    a = allocate(v)
    if px4 == "legacy":
        eff, alloc = a.effectiveness, a
    else:
        factor = thrust_model_factor(v)
        alloc = allocate_px4_custom(v, a, factor)
        eff = per_thrust_setpoint(a, a.effectiveness, factor)
    taus = [r.motor.time_constant for r in v.rotors] + [s.time_constant for s in v.servos]
    return {ax: _axis_plant(ax, k, v, alloc, eff, taus) for k, ax in enumerate(AXES)}


def _axis_plant(ax: str, k: int, v: Vehicle, alloc: Allocation, eff: np.ndarray,
                taus: list[float]) -> AxisPlant:
    per = eff[k] * alloc.matrix[:, k]
    groups: dict[float, float] = {}
    for torque, tau in zip(per, taus):
        groups[float(tau)] = groups.get(float(tau), 0.0) + float(torque)
    kept = [(t, c) for t, c in sorted(groups.items()) if abs(c) > 1e-9]
    return AxisPlant(ax, float(v.inertia[k, k]), tuple(c for _, c in kept),
                     tuple(t for t, _ in kept))


def evaluate(plant: AxisPlant, gains: AxisGains, timing: LoopTiming) -> AxisDesign:
    """Margins of the rate and attitude loops of one axis."""
    loop = AxisLoop(plant, timing, _grid(timing))
    return AxisDesign(plant, gains, margins(loop.rate_loop(gains), loop.w),
                      margins(loop.attitude_loop(gains), loop.w))


def _meets(m: LoopMargins, pm: float, gm: float) -> bool:
    return math.isfinite(m.crossover_rad_s) and m.phase_margin_deg >= pm \
        and m.gain_margin_db >= gm


def _rate_design(loop: AxisLoop, td: float,
                 t: DesignTargets) -> tuple[float, AxisGains] | None:
    """The largest P (bisection on log P) meeting the rate targets for this Td."""
    w = loop.w

    def trial(p: float) -> tuple[LoopMargins, AxisGains]:
        wc = margins(loop.rate_loop(AxisGains(p, 0.0, p * td)), w).crossover_rad_s
        g = AxisGains(p, p * (wc if math.isfinite(wc) else 0.0) / t.integral_ratio, p * td)
        return margins(loop.rate_loop(g), w), g

    lo, hi = math.log(1e-4), math.log(50.0)
    best = None
    for _ in range(28):
        mid = 0.5 * (lo + hi)
        m, g = trial(math.exp(mid))
        if _meets(m, t.rate_phase_margin_deg, t.gain_margin_db):
            lo, best = mid, (m.crossover_rad_s, g)
        else:
            hi = mid
    return best


def _attitude_p(loop: AxisLoop, g: AxisGains, t: DesignTargets, p_max: float) -> float:
    lo, hi = 0.0, p_max
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        m = margins(loop.attitude_loop(replace(g, attitude_p=mid)), loop.w)
        if _meets(m, t.attitude_phase_margin_deg, t.gain_margin_db):
            lo = mid
        else:
            hi = mid
    return lo


def _in_range(g: AxisGains, axis: str) -> AxisGains:
    """PX4's parallel gains (K P, K I, K D) as P, I, D within their ranges and the smallest
    K >= 1 (in hundredths) that makes them fit."""
    p_max, d_max, _ = PX4_GAIN_RANGES[axis]
    k = math.ceil(max(1.0, g.p / p_max, g.d / d_max) * 100.0) / 100.0
    return AxisGains(_sig(g.p / k), _sig(g.i / k), _sig(g.d / k), k, g.attitude_p)


def _fits(g: AxisGains, axis: str) -> bool:
    """Whether PX4's parameter ranges can hold these parallel gains (K up to 5)."""
    p_max, d_max, _ = PX4_GAIN_RANGES[axis]
    return g.p <= p_max * _K_MAX and g.d <= d_max * _K_MAX


def _sig(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits (the value written to PX4)."""
    return float(f"{x:.{digits - 1}e}") if x else 0.0


def design_axis(plant: AxisPlant, timing: LoopTiming = PX4_DEFAULT_TIMING,
                targets: DesignTargets = DesignTargets()) -> AxisDesign:
    """Rate and attitude gains of one axis (see the module docstring for the method).

    Raises
    ------
    ValueError
        When no gain meets the targets (e.g. a plant with too much lag for the loop rate).
    """
    loop = AxisLoop(plant, timing, _grid(timing))
    best = None
    total = sum(abs(c) for c in plant.torques)
    lag = max((t for c, t in zip(plant.torques, plant.time_constants)
               if abs(c) >= 0.1 * total), default=0.0)
    grid = np.geomspace(0.002, lag, 14) if lag > 0.002 else np.array([])
    for td in np.concatenate([[0.0], grid]):
        found = _rate_design(loop, float(td), targets)
        if found and _fits(found[1], plant.axis) and (best is None or found[0] > best[0]):
            best = found
    if best is None:
        raise ValueError(f"{plant.axis}: no rate gain meets the margin targets")
    g = _in_range(best[1], plant.axis)
    att_p = _attitude_p(loop, g, targets, PX4_GAIN_RANGES[plant.axis][2])
    return evaluate(plant, replace(g, attitude_p=round(att_p, 3)), timing)


def design_px4_gains(v: Vehicle, px4: str = "modern", timing: LoopTiming = PX4_DEFAULT_TIMING,
                     targets: DesignTargets = DesignTargets()) -> GainDesign:
    """Designed gains of every axis of ``v`` and PX4's defaults, both on the same model."""
    plants = axis_plants(v, px4)
    designed = {ax: design_axis(pl, timing, targets) for ax, pl in plants.items()}
    default = {ax: evaluate(pl, PX4_DEFAULT_GAINS[ax], timing) for ax, pl in plants.items()}
    return GainDesign(v.name, timing, targets, designed, default)
