"""The airframes' rate and attitude gain block: PX4 parameters and the header that explains them.

The gains come from :func:`tiltquad_px4.gnc.px4_gains.design_px4_gains` on the allocation the
airframe sets up (modern: the Custom effectiveness; legacy: the normalised mixer), so each
airframe carries the gains of the loop PX4 will close on that vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tiltquad_px4.gnc.px4_gains import AXES, GainDesign, design_px4_gains
from tiltquad_px4.model.vehicle import Vehicle

__all__ = ["GainBlock", "gain_block", "gain_values", "margin_table"]

#: PX4 parameter-name prefixes of the three rate axes
RATE_PREFIX = {"roll": "MC_ROLLRATE", "pitch": "MC_PITCHRATE", "yaw": "MC_YAWRATE"}
ATTITUDE_NAME = {"roll": "MC_ROLL_P", "pitch": "MC_PITCH_P", "yaw": "MC_YAW_P"}


@dataclass(frozen=True)
class GainBlock:
    """What an airframe writes: parameter values (empty for PX4's defaults) and header lines."""

    values: tuple[tuple[str, float], ...]  #: (PX4 parameter, value) in writing order
    head: tuple[str, ...]  #: comment lines for the airframe header
    design: GainDesign


def gain_values(d: GainDesign) -> tuple[tuple[str, float], ...]:
    """MC_*RATE_P/I/D/K and MC_*_P of every axis, then IMU_GYRO_CUTOFF and IMU_DGYRO_CUTOFF
    (``mc_rate_control_params.c``, ``mc_att_control_params.c``, ``imu_gyro_parameters.c``)."""
    out: list[tuple[str, float]] = []
    for ax in AXES:
        g = d.designed[ax].gains
        pre = RATE_PREFIX[ax]
        out += [(f"{pre}_P", g.p), (f"{pre}_I", g.i), (f"{pre}_D", g.d), (f"{pre}_K", g.k)]
    out += [(ATTITUDE_NAME[ax], d.designed[ax].gains.attitude_p) for ax in AXES]
    out += [("IMU_GYRO_CUTOFF", d.timing.gyro_cutoff_hz),
            ("IMU_DGYRO_CUTOFF", d.timing.dgyro_cutoff_hz)]
    return tuple(out)


def _f(x: float, digits: int = 3) -> str:
    return "inf" if math.isinf(x) else ("-" if math.isnan(x) else f"{x:.{digits}g}")


def margin_table(d: GainDesign) -> list[str]:
    """Per axis: gains, then rate-loop and attitude-loop crossover (rad/s), phase margin (deg)
    and gain margin (dB), designed and PX4's defaults."""
    rows = ["axis  gains          P       I        D    K  att P |  rate wc   PM   GM |"
            "  att wc   PM   GM"]
    for ax in AXES:
        for label, ad in (("designed", d.designed[ax]), ("default", d.default[ax])):
            g, r, a = ad.gains, ad.rate, ad.attitude
            rows.append(f"{ax:5s} {label:8s} {g.p:7.4g} {g.i:7.4g} {g.d:8.4g} {g.k:4.3g} "
                        f"{g.attitude_p:6.3g} | {_f(r.crossover_rad_s):>8s} "
                        f"{_f(r.phase_margin_deg):>4s} {_f(r.gain_margin_db):>4s} | "
                        f"{_f(a.crossover_rad_s):>7s} {_f(a.phase_margin_deg):>4s} "
                        f"{_f(a.gain_margin_db):>4s}")
    return rows


def _method_head(d: GainDesign, px4: str) -> list[str]:
    t, tg = d.timing, d.targets
    how = "Custom effectiveness above" if px4 == "modern" else "normalised mixer"
    return [
        "Rate and attitude gains (tiltquad_px4/gnc/px4_gains.py; tiltquad-px4 control "
        "px4-gains),",
        "  designed on the model with PX4's loop structure: per axis the inertia, the torque "
        "of one unit",
        f"  of command through the {how}, the motors' and servos' first-order lags,",
        f"  a {t.rate_hz:g} Hz rate loop (SITL's gyro rate; a faster loop only adds margin) "
        f"with {t.delay_samples} period",
        f"  of delay, the gyro low-pass (IMU_GYRO_CUTOFF {t.gyro_cutoff_hz:g} Hz, 2nd order) "
        "and the D-term",
        f"  low-pass (IMU_DGYRO_CUTOFF {t.dgyro_cutoff_hz:g} Hz), both PX4's defaults. "
        f"Targets: phase margin {tg.rate_phase_margin_deg:g} deg",
        f"  (rate loop) and {tg.attitude_phase_margin_deg:g} deg (attitude loop), gain "
        f"margins {tg.gain_margin_db:g} dB.",
        "  Margins on the model (wc rad/s, PM deg, GM dB), designed and PX4's defaults:",
    ]


def gain_block(v: Vehicle, px4: str, keep_defaults: bool) -> GainBlock:
    """The gain parameters and header lines of a ``px4`` ("modern" or "legacy") airframe;
    with ``keep_defaults`` no parameter, only the margins PX4's defaults give."""
    d = design_px4_gains(v, "legacy" if px4 == "legacy" else "modern")
    head = _method_head(d, px4) + ["    " + r for r in margin_table(d)]
    if keep_defaults:
        head += ["  Generated with --px4-default-gains: the airframe keeps PX4's defaults."]
        return GainBlock((), tuple(head), d)
    head += ["  --px4-default-gains keeps PX4's defaults instead."]
    return GainBlock(gain_values(d), tuple(head), d)
