"""``tiltquad-px4 control design``: LQR gains, closed-loop poles and margins (thesis 4.1-4.3)."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from tiltquad_px4.cli import add_json_option, add_vehicle_option, command_group, number
from tiltquad_px4.cli.choices import WEIGHT_NAMES
from tiltquad_px4.formatting import text_table

__all__ = ["cmd_design", "design_report", "register"]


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


def _pole(p: list[float]) -> str:
    re, im = p
    return f"{re:.3g}" if abs(im) < 1e-9 else f"{re:.3g}{im:+.3g}j"
