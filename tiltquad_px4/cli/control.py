"""``tiltquad-px4 control design``: LQR gains, closed-loop poles and margins (thesis 4.1-4.3)."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from tiltquad_px4.cli import add_json_option, add_vehicle_option, command_group, number
from tiltquad_px4.cli.choices import WEIGHT_NAMES
from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table

__all__ = ["cmd_design", "cmd_px4_gains", "design_report", "model_step", "px4_gains_report",
           "register"]


def register(sub: Any) -> None:
    csub = command_group(sub, "control", "controller design: LQR gains, poles, margins")
    p = csub.add_parser(
        "design", help="design the attitude, altitude and position LQRs and report them",
        description="LQR on the thesis' sub-states (attitude [p q r roll pitch yaw], altitude "
                    "[vz z], position [vx vy x y]) of the linear model at hover; prints gains "
                    "(us per state unit), closed-loop poles and loop-at-a-time margins at each "
                    "actuator with the actuator lags and the sampling delay.")
    add_vehicle_option(p)
    p.add_argument("--weights", choices=WEIGHT_NAMES, default="tuned",
                   help="weight set (default tuned; thesis-separate = eqs. 4.3.2-4.3.4, "
                        "thesis-estimators = eq. 4.5.1, thesis-bryson = eq. 4.3.1)")
    p.add_argument("--rate", type=number(1.0, 10000.0), default=40.0, metavar="HZ",
                   help="control rate for the delay in the margins, 1..10000 Hz (default "
                        "40 Hz: 1.5 periods of zero-order hold and gyro averaging)")
    p.add_argument("--ideal", action="store_true",
                   help="margins of the ideal loop (no actuator lag, no delay)")
    add_json_option(p)
    p.set_defaults(func=cmd_design)
    _add_px4_gains(csub)


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def design_report(vehicle: Any, weights_name: str, rate: float, ideal: bool) -> dict:
    """Gains, poles and margins of one weight set as a JSON-ready dict."""
    import numpy as np

    from tiltquad_px4.gnc.control import WEIGHT_SETS, design_lqr, loop_margins
    from tiltquad_px4.model.linear import linearize

    lin = linearize(vehicle)
    w = WEIGHT_SETS[weights_name]
    d = design_lqr(lin.A, lin.B, w)
    names = list(vehicle.actuator_names)
    taus = None if ideal else np.array([r.motor.time_constant for r in vehicle.rotors]
                                       + [s.time_constant for s in vehicle.servos])
    delay = 0.0 if ideal else 1.0 / rate
    margins = loop_margins(d, names, taus, delay_s=delay)
    subs = {}
    for s in d.subsystems:
        subs[s.name] = {
            "states": s.state_names,
            "Q_diag": np.diag(s.Q).tolist(), "R_diag": np.diag(s.R).tolist(),
            "K": {a: dict(zip(s.state_names, row.tolist())) for a, row in zip(names, s.K)},
            "poles": [[p.real, p.imag] for p in np.sort_complex(s.poles)],
        }
    return {
        "vehicle": vehicle.name, "weights": weights_name, "source": w.source,
        "subsystems": subs,
        "closed_loop_poles": [[p.real, p.imag] for p in np.sort_complex(d.closed_loop_poles())],
        "margins": {"actuator_lag": not ideal, "delay_s": delay,
                    "per_actuator": {m.actuator: {"gain_margin_db": _num(m.gain_margin_db),
                                                  "phase_margin_deg": _num(m.phase_margin_deg),
                                                  "crossover_rad_s": _num(m.crossover_rad_s)}
                                     for m in margins}},
    }


def cmd_design(args: argparse.Namespace) -> int:
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle(args.vehicle)
    rep = design_report(v, args.weights, args.rate, args.ideal)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    print(f"LQR design for {rep['vehicle']}, weights {rep['weights']} ({rep['source']})")
    for name, s in rep["subsystems"].items():
        print(f"\n{name}: states {' '.join(s['states'])}")
        print("  Q diag " + " ".join(f"{q:g}" for q in s["Q_diag"])
              + f", R = {s['R_diag'][0]:g} I")
        print("  K [us per unit]  " + "".join(f"{n:>9s}" for n in s["states"]))
        for a, row in s["K"].items():
            print(f"  {a:16s} " + "".join(f"{row[n]:9.2f}" for n in s["states"]))
        print("  poles " + ", ".join(_pole(p) for p in s["poles"]))
    print("\nfull closed loop poles: " + ", ".join(_pole(p) for p in rep["closed_loop_poles"]))
    m = rep["margins"]
    how = "ideal loop" if not m["actuator_lag"] else \
        f"with actuator lags and {m['delay_s'] * 1000:.0f} ms delay"
    print(f"\nloop-at-a-time margins at each actuator ({how}):")
    rows = [[a, "inf" if x["gain_margin_db"] is None else f"{x['gain_margin_db']:.1f}",
             "inf" if x["phase_margin_deg"] is None else f"{x['phase_margin_deg']:.1f}",
             "-" if x["crossover_rad_s"] is None else f"{x['crossover_rad_s']:.2f}"]
            for a, x in m["per_actuator"].items()]
    table = text_table(["actuator", "gain margin dB", "phase margin deg", "crossover rad/s"],
                       rows)
    print("\n".join("  " + line for line in table.splitlines()))
    return 0


def _add_px4_gains(csub: Any) -> None:
    p = csub.add_parser(
        "px4-gains", help="design PX4's rate and attitude gains from the model, with margins",
        description="PX4's multicopter rate loop K (P e + I int e - D w_dot) and attitude P "
                    "on each axis of the model (inertia, torque per unit command through the "
                    "allocation PX4 runs, motor and servo lags, the loop's rate, delay and "
                    "gyro and D-term filters); prints the gains, the crossover, phase and gain "
                    "margins of both loops, and those of PX4's default gains on the same model.")
    add_vehicle_option(p)
    p.add_argument("--px4", choices=("modern", "legacy"), default="modern",
                   help="the allocation PX4 runs: modern control allocation (v1.14+, default) "
                        "or legacy mixer (v1.13)")
    p.add_argument("--rate", type=number(50.0, 2000.0), default=250.0, metavar="HZ",
                   help="rate-loop rate, the gyro's publication rate, 50..2000 Hz "
                        "(default 250 Hz: SITL's gyro)")
    p.add_argument("--gyro-cutoff", type=number(0.0, 1000.0), default=40.0, metavar="HZ",
                   help="IMU_GYRO_CUTOFF to design for, 0 = off (default 40 Hz, PX4's)")
    p.add_argument("--dgyro-cutoff", type=number(0.0, 1000.0), default=20.0, metavar="HZ",
                   help="IMU_DGYRO_CUTOFF to design for, 0 = off (default 20 Hz, PX4's)")
    add_json_option(p)
    p.set_defaults(func=cmd_px4_gains)


def px4_gains_report(d: Any) -> dict:
    """A :class:`~tiltquad_px4.gnc.px4_gains.GainDesign` as a JSON-ready dict."""
    from dataclasses import asdict

    from tiltquad_px4.px4.gain_params import gain_values

    def axis(ad: Any) -> dict:
        return {"gains": asdict(ad.gains),
                "rate_loop": {k: _num(x) for k, x in asdict(ad.rate).items()},
                "attitude_loop": {k: _num(x) for k, x in asdict(ad.attitude).items()}}

    return {"vehicle": d.vehicle, "timing": asdict(d.timing), "targets": asdict(d.targets),
            "plants": {ax: asdict(ad.plant) for ax, ad in d.designed.items()},
            "designed": {ax: axis(ad) | {"model_step": model_step(ad, d.timing)}
                         for ax, ad in d.designed.items()},
            "px4_default": {ax: axis(ad) | {"model_step": model_step(ad, d.timing)}
                            for ax, ad in d.default.items()},
            "params": dict(gain_values(d))}


def model_step(ad: Any, timing: Any) -> dict:
    """Rise time (10-90 %) and overshoot of the model's attitude step (``sim.metrics``)."""
    from tiltquad_px4.gnc.px4_loops import attitude_step
    from tiltquad_px4.sim.metrics import step_response

    t, y = attitude_step(ad.plant, ad.gains, timing)
    m = step_response(t, y, 0.0, 0.0, 1.0, t_end=3.0)
    return {"rise_time_s": _num(m.rise_time_s), "overshoot_pct": _num(m.overshoot_pct)}


def cmd_px4_gains(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tiltquad_px4.gnc.px4_gains import PX4_DEFAULT_TIMING, design_px4_gains
    from tiltquad_px4.model.vehicle import load_vehicle
    from tiltquad_px4.px4.gain_params import gain_values, margin_table

    v = load_vehicle(args.vehicle)
    t = replace(PX4_DEFAULT_TIMING, rate_hz=args.rate, gyro_cutoff_hz=args.gyro_cutoff,
                dgyro_cutoff_hz=args.dgyro_cutoff)
    try:
        d = design_px4_gains(v, args.px4, t)
    except ValueError as exc:
        raise UserError(f"--vehicle {args.vehicle}: {exc}") from None
    rep = px4_gains_report(d)
    if args.json:
        print(json.dumps({"px4": args.px4, **rep}, indent=2))
        return 0
    tg = d.targets
    print(f"PX4 rate and attitude gains for {d.vehicle} ({args.px4} allocation): "
          f"{t.rate_hz:g} Hz loop, {t.delay_samples} period delay, gyro low-pass "
          f"{_hz(t.gyro_cutoff_hz)}, D-term low-pass {_hz(t.dgyro_cutoff_hz)}")
    print(f"targets: rate-loop phase margin {tg.rate_phase_margin_deg:g} deg, attitude loop "
          f"{tg.attitude_phase_margin_deg:g} deg, gain margins {tg.gain_margin_db:g} dB")
    for ax, ad in d.designed.items():
        pl = ad.plant
        parts = ", ".join(f"{c:.4g} N m (lag {tau:g} s)"
                          for c, tau in zip(pl.torques, pl.time_constants))
        print(f"  {ax:5s} inertia {pl.inertia:.4g} kg m^2; one unit of command: {parts}")
    print("\ngains and margins (crossover wc rad/s, phase margin PM deg, gain margin GM dB):")
    print("\n".join("  " + r for r in margin_table(d)))
    print("\nthe model's attitude step (10-90 % rise time, overshoot), designed / default:")
    for ax in d.designed:
        a, b = rep["designed"][ax]["model_step"], rep["px4_default"][ax]["model_step"]
        print(f"  {ax:5s} {_step_text(a)} / {_step_text(b)}")
    print("\nparameters (mixer generate writes them into the airframes):")
    print("\n".join(f"  {n} {x:.7g}" for n, x in gain_values(d)))
    return 0


def _hz(x: float) -> str:
    return f"{x:g} Hz" if x > 0 else "off"


def _step_text(m: dict) -> str:
    rise = "never 90 %" if m["rise_time_s"] is None else f"{m['rise_time_s']:.3f} s"
    return f"{rise}, {m['overshoot_pct'] or 0.0:.1f} %"


def _pole(p: list[float]) -> str:
    re, im = p
    return f"{re:.3g}" if abs(im) < 1e-9 else f"{re:.3g}{im:+.3g}j"
