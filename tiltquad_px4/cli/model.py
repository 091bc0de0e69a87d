"""``tiltquad-px4 model``: show a vehicle, its hover trim and its linear model."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any

from tiltquad_px4.cli import (
    add_json_option,
    add_vehicle_option,
    command_group,
    output_file,
    output_folder,
    path_word,
)
from tiltquad_px4.formatting import text_table

if TYPE_CHECKING:
    import numpy as np

    from tiltquad_px4.model.linear import LinearModel
    from tiltquad_px4.model.vehicle import Vehicle


def register(sub: Any) -> None:
    msub = command_group(sub, "model", "vehicle model: description, hover trim, linear model")

    p = msub.add_parser("show", help="print the vehicle description")
    add_vehicle_option(p)
    p.add_argument("--toml", action="store_true",
                   help="print a complete vehicle TOML that loads back to the same vehicle")
    p.set_defaults(func=cmd_show)

    p = msub.add_parser("trim", help="hover trim: motor speeds and PWM of every actuator")
    add_vehicle_option(p)
    add_json_option(p)
    p.set_defaults(func=cmd_trim)

    p = msub.add_parser("linearize", help="linear model at hover: A, B, Bv, ranks")
    add_vehicle_option(p)
    add_json_option(p)
    p.set_defaults(func=cmd_linearize)
    _register_identification(msub)


def _register_identification(msub: Any) -> None:
    """``model identify`` and ``model validate``."""
    p = msub.add_parser("identify", help="identify the vehicle from flight logs: lags, KT, KQ, "
                        "inertia, Bv rows; write a vehicle TOML")
    p.add_argument("logs", nargs="+", type=path_word("a log file"), metavar="LOG",
                   help="PX4 ULog, MAVLink tlog or tiltquad-px4 MCAP recording")
    p.add_argument("--vehicle", type=path_word("a vehicle name or TOML file"), default="aliv3",
                   metavar="BASE", help="the vehicle the logs are of: geometry, mass, motor "
                   "and servo gains are taken from it (default aliv3)")
    p.add_argument("--out", type=output_file, required=True, metavar="FILE.toml",
                   help="the identified vehicle file to write")
    p.add_argument("--report", type=output_folder, metavar="DIR", default=None,
                   help="also write DIR/identification.json and PNG plots")
    add_json_option(p)
    p.set_defaults(func=cmd_identify)

    p = msub.add_parser("validate", help="replay a log's actuator commands through the model: "
                        "how well it predicts the angular rates and accelerations")
    p.add_argument("log", type=path_word("a log file"), metavar="LOG")
    add_vehicle_option(p)
    p.add_argument("--out", type=output_folder, metavar="DIR", default=None,
                   help="write DIR/validation.json and PNG plots")
    add_json_option(p)
    p.set_defaults(func=cmd_validate)


def _table(rows: list[list[str]], header: list[str]) -> str:
    """Cells as they are, in right-aligned columns (the one table layout)."""
    return text_table(header, [[str(c) for c in r] for r in rows], align="r" * len(header))


def _matrix(m: np.ndarray, rows: list[str], cols: list[str], fmt: str = "{:.4g}") -> str:
    return _table([[r] + [fmt.format(x) for x in row] for r, row in zip(rows, m)], [""] + cols)


def describe(v: Vehicle) -> str:
    """Human-readable description of a vehicle."""
    out = [f"vehicle {v.name}: {v.description}",
           f"mass {v.mass:g} kg, gravity {v.gravity:g} m/s^2",
           "inertia (kg m^2):",
           _matrix(v.inertia, ["x", "y", "z"], ["x", "y", "z"]), "", "rotors:"]
    rows = []
    for r in v.rotors:
        tilts = ", ".join(f"{t.servo} about ({t.axis[0]:g}, {t.axis[1]:g}, {t.axis[2]:g})"
                          for t in r.tilts) or "-"
        rows.append([r.name, "(" + ", ".join(f"{x:g}" for x in r.position) + ")", r.spin,
                     f"{r.propeller.kt:.4g}", f"{r.propeller.kq:.4g}", r.motor.name,
                     r.tilt_model, tilts])
    out.append(_table(rows, ["rotor", "position m", "spin", "KT", "KQ", "motor", "tilt model",
                             "tilts"]))
    if v.servos:
        out += ["", "servos:"]
        out.append(_table(
            [[s.name, f"{s.pwm_min:g}..{s.pwm_max:g}", f"{s.pwm_trim:g}", f"{s.gain:.5g}",
              f"{s.angle_min_deg:g}..{s.angle_max_deg:g}", f"{s.rate_limit_deg_s:g}",
              f"{s.dead_band_us:g}", f"{s.time_constant:g}"] for s in v.servos],
            ["servo", "PWM us", "trim us", "Ks rad/us", "range deg", "rate deg/s",
             "dead band us", "tau s"]))
    motors = {r.motor.name: r.motor for r in v.rotors}
    out += ["", "motors:"]
    out.append(_table(
        [[m.name, f"{m.pwm_min:g}..{m.pwm_max:g}", f"{m.dead_zone_us:g}", f"{m.gain:g}",
          f"{m.time_constant:g}", f"{m.pwm_resolution:g}"] for m in motors.values()],
        ["motor", "PWM us", "dead zone us", "Kd rad/s/us", "tau s", "resolution us"]))
    s = v.sensors
    out += ["", "sensors:",
            f"  accelerometer at {s.accelerometer.position} m, range {s.accelerometer.range:g}"
            f" m/s^2, {s.accelerometer.rate:g} Hz",
            f"  gyroscope range {s.gyroscope.range:g} rad/s, {s.gyroscope.rate:g} Hz",
            f"  magnetometer field {s.magnetometer.field_ned} gauss, {s.magnetometer.rate:g} Hz",
            f"  barometer p0 {s.barometer.sea_level_pressure:g} Pa, {s.barometer.rate:g} Hz",
            f"  gps {s.gps.rate:g} Hz, delay {s.gps.delay:g} s"]
    return "\n".join(out)


def cmd_show(args: argparse.Namespace) -> int:
    from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_toml

    v = load_vehicle(args.vehicle)
    print(vehicle_to_toml(v) if args.toml else describe(v), end="\n" if not args.toml else "")
    return 0


def _trim_json(v: Vehicle, omega: np.ndarray, pwm: np.ndarray, angles: np.ndarray,
               thrust: np.ndarray) -> dict[str, Any]:
    import numpy as np

    return {
        "omega0": float(np.mean(omega)),
        "omega": omega.tolist(),
        "rpm": (omega * 60 / (2 * math.pi)).tolist(),
        "thrust": thrust.tolist(),
        "servo_angles_deg": np.degrees(angles).tolist(),
        "pwm": pwm.tolist(),
        "actuators": v.actuator_names,
    }


def cmd_trim(args: argparse.Namespace) -> int:
    from tiltquad_px4.model.linear import hover_trim
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle(args.vehicle)
    t = hover_trim(v)
    if args.json:
        doc = {"vehicle": v.name, "trim": _trim_json(v, t.omega, t.pwm, t.servo_angles,
                                                     t.thrust)}
        print(json.dumps(doc, indent=2))
        return 0
    print(f"hover trim of {v.name} (level, all forces and moments balanced, eq. 2.8.6)")
    rows = [[f"motor{r.name}", f"{w:.2f}", f"{w * 60 / (2 * math.pi):.0f}", f"{th:.4f}",
             f"{p:.2f}"] for r, w, th, p in zip(v.rotors, t.omega, t.thrust, t.pwm)]
    print(_table(rows, ["actuator", "omega rad/s", "rpm", "thrust N", "PWM us"]))
    if v.servos:
        rows = [[s.name, f"{math.degrees(a):.3f}", f"{p:.2f}"]
                for s, a, p in zip(v.servos, t.servo_angles, t.pwm[v.n_motors:])]
        print()
        print(_table(rows, ["servo", "angle deg", "PWM us"]))
    return 0


def linear_json(v: Vehicle, lin: LinearModel) -> dict[str, Any]:
    """The JSON document of ``model linearize --json``."""
    from tiltquad_px4.model.linear import BV_ROWS, EFFECTIVENESS_ROWS

    t = lin.trim
    return {
        "vehicle": v.name,
        "trim": _trim_json(v, t.omega, t.pwm, t.servo_angles, t.thrust),
        "state_names": list(lin.state_names),
        "input_names": list(lin.input_names),
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "Bv": lin.Bv.tolist(),
        "Bv_rows": BV_ROWS,
        "Bv_units": "rad/s^2 per us (rows p', q', r'), m/s^2 per us (rows u', v', w')",
        "effectiveness": lin.effectiveness.tolist(),
        "effectiveness_rows": EFFECTIVENESS_ROWS,
        "A_numeric": lin.A_numeric.tolist(),
        "B_numeric": lin.B_numeric.tolist(),
        "controllability_rank": lin.controllability_rank,
        "observability_rank": lin.observability_rank,
        "observability_outputs": ["p", "q", "r", "roll", "pitch", "yaw", "z"],
        "bv_analytic_vs_numeric_max_rel_error": lin.bv_analytic_vs_numeric_max_rel_error,
        "a_analytic_vs_numeric_max_abs_error": lin.a_analytic_vs_numeric_max_abs_error,
    }


def cmd_linearize(args: argparse.Namespace) -> int:
    import numpy as np

    from tiltquad_px4.model.linear import BV_ROWS, linearize
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle(args.vehicle)
    lin = linearize(v)
    if args.json:
        print(json.dumps(linear_json(v, lin), indent=2))
        return 0
    t = lin.trim
    names = list(lin.input_names)
    print(f"linear model of {v.name} at hover (section 2.8)\n")
    print("trim (eq. 2.8.16):")
    print(_table([[n, f"{p:.2f}"] for n, p in zip(names, t.pwm)], ["actuator", "PWM us"]))
    print(f"omega0 = {np.mean(t.omega):.2f} rad/s\n")
    print("Bv (eq. 2.8.12; per us of PWM; rows p', q', r' in rad/s^2, u', v', w' in m/s^2):")
    print(_matrix(lin.Bv, BV_ROWS, names, "{:.5g}"))
    print("\nA (eq. 2.8.10 with the gravity coupling), non-zero entries:")
    nz = [[lin.state_names[i] + "'", lin.state_names[j], f"{lin.A[i, j]:.4g}"]
          for i, j in zip(*np.nonzero(lin.A))]
    print(_table(nz, ["row", "column", "value"]))
    print()
    print(f"controllability rank  {lin.controllability_rank} of 12")
    print(f"observability rank    {lin.observability_rank} of 12 "
          "(measured p, q, r, roll, pitch, yaw, z; section 4.2)")
    print(f"Bv analytic vs numerical Jacobian: max relative error "
          f"{lin.bv_analytic_vs_numeric_max_rel_error:.2e}")
    print(f"A analytic vs numerical Jacobian: max abs error "
          f"{lin.a_analytic_vs_numeric_max_abs_error:.2e}")
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from tiltquad_px4.errors import UserError
    from tiltquad_px4.identify.run import identify_logs, summary_table
    from tiltquad_px4.model.vehicle import load_vehicle

    base = load_vehicle(args.vehicle)
    try:
        ident = identify_logs(args.logs, base, args.out, args.report)
    except UserError as exc:
        where = f"{args.out}" + (f" or {args.report}" if args.report else "")
        raise UserError(f"{exc}; nothing written to {where}") from None
    if args.json:
        print(json.dumps(ident.to_dict(), indent=2))
    else:
        print(f"identified {base.name} from {', '.join(ident.logs)} (95 % jackknife intervals)")
        print(summary_table(ident, base))
    print(f"wrote {args.out}" + (f" and {args.report}/" if args.report else ""),
          file=sys.stderr)
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from tiltquad_px4.errors import UserError
    from tiltquad_px4.identify.validate import validate_log, validation_table
    from tiltquad_px4.model.vehicle import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    try:
        result = validate_log(args.log, vehicle, args.out)
    except UserError as exc:
        raise UserError(f"{exc}" + (f"; nothing written to {args.out}" if args.out else "")
                        ) from None
    print(json.dumps(result.to_dict(), indent=2) if args.json else validation_table(result))
    return 0


__all__ = ["register", "add_vehicle_option", "cmd_identify", "cmd_validate", "describe",
           "linear_json"]
