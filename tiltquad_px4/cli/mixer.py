"""``tiltquad-px4 mixer``: check, evaluate, show, compare and generate PX4 mixer files."""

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
    output_folder,
    path_word,
)
from tiltquad_px4.cli.choices import LAYOUTS, PX4_TARGETS
from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table

if TYPE_CHECKING:
    from tiltquad_px4.px4.mixer_file import SimpleMixer

__all__ = ["cmd_check", "cmd_compare", "cmd_eval", "cmd_generate", "cmd_show", "hil_value",
           "PWM_RANGE_US", "register"]


def register(sub: Any) -> None:
    """The ``mixer`` command group."""
    msub = command_group(sub, "mixer", "PX4 legacy mixer files: check, eval, show, compare, "
                         "and generate mixers and airframes from a vehicle")
    _add_check(msub)
    _add_eval(msub)
    _add_show(msub)
    _add_compare(msub)
    _add_generate(msub)


def _add_check(msub: Any) -> None:
    p = msub.add_parser("check", help="check mixer files as PX4 parses them (exit 0 if valid, "
                        "else FILE:LINE: message and exit 2)")
    p.add_argument("files", nargs="+", metavar="FILE", type=path_word("a mixer file"))
    p.add_argument("--quiet", action="store_true", help="print nothing for valid files")
    p.set_defaults(func=cmd_check)


def _add_eval(msub: Any) -> None:
    p = msub.add_parser("eval", help="evaluate a mixer file for given controls: outputs in "
                        "-1..1 and PWM in us")
    p.add_argument("file", metavar="FILE", type=path_word("a mixer file"))
    for name, text in (("roll", "roll torque command, -1..1"),
                       ("pitch", "pitch torque command, -1..1"),
                       ("yaw", "yaw torque command, -1..1"),
                       ("thrust", "thrust command, 0..1")):
        p.add_argument(f"--{name}", type=float, default=0.0, metavar=name[0].upper(),
                       help=f"{text} (control group 0; default 0)")
    p.add_argument("--control", action="append", default=[], metavar="G:I=V",
                   help="any other control input, e.g. 3:5=0.2 for RC AUX1 (repeatable)")
    p.add_argument("--pwm-min", default="1000", metavar="US[,US...]",
                   help="PWM_MIN, one value or one per output (default 1000)")
    p.add_argument("--pwm-max", default="2000", metavar="US[,US...]",
                   help="PWM_MAX, one value or one per output (default 2000)")
    p.add_argument("--pwm-disarmed", default="900", metavar="US[,US...]",
                   help="PWM sent for a null (Z:) mixer output (default 900)")
    p.add_argument("--motors", type=int, default=None, metavar="N",
                   help="the first N outputs are motors (default: the outputs that read the "
                   "thrust control); sets the 'hil' value the legacy simulator link sends")
    add_json_option(p)
    p.set_defaults(func=cmd_eval)


def _add_show(msub: Any) -> None:
    p = msub.add_parser("show", help="table of coefficients per output and control")
    p.add_argument("file", metavar="FILE", type=path_word("a mixer file"))
    add_json_option(p)
    p.set_defaults(func=cmd_show)


def _add_compare(msub: Any) -> None:
    p = msub.add_parser("compare", help="two mixer files side by side, with each difference "
                        "explained")
    p.add_argument("a", metavar="A", type=path_word("a mixer file"))
    p.add_argument("b", metavar="B", type=path_word("a mixer file"))
    p.add_argument("--all", action="store_true", help="list equal coefficients too")
    add_json_option(p)
    p.set_defaults(func=cmd_compare)


def _add_generate(msub: Any) -> None:
    p = msub.add_parser("generate", help="PX4 mixers, airframes and a .params file from a "
                        "vehicle's hover allocation")
    add_vehicle_option(p)
    p.add_argument("--out", type=output_folder, required=True, metavar="DIR",
                   help="output folder; files go to DIR/mixers/ and DIR/airframes/")
    p.add_argument("--px4", choices=PX4_TARGETS, default="both",
                   help="legacy (<= v1.13 mixers + airframes), modern (>= v1.14 control "
                   "allocation airframes + .params) or both (default)")
    p.add_argument("--layout", choices=LAYOUTS, default="main4+aux4",
                   help="legacy outputs: motors on MAIN and servos on AUX (default), or all on "
                   "MAIN1-8 in one mixer (legacy SITL)")
    p.add_argument("--mixer-name", default="tilt_quad", metavar="NAME",
                   help="legacy mixer base name, NAME.main.mix (default tilt_quad)")
    p.add_argument("--lateral-forces", action="store_true",
                   help="also hold the tilts' lateral forces Fx, Fy at zero in the allocation")
    p.add_argument("--px4-default-gains", action="store_true",
                   help="keep PX4's rate and attitude gains (default: write the gains "
                   "'control px4-gains' designs for the vehicle)")
    p.add_argument("--mocap", action="store_true",
                   help="EKF2 on motion capture (external vision position, height and yaw; "
                        "GPS and magnetometer off)")
    p.add_argument("--companion-tilts", action="store_true",
                   help="instead: PX4 >= v1.14 airframes in which PX4 allocates the motors "
                   "alone and the tilt servos are companion outputs (DIR/airframes/companion/)")
    p.set_defaults(func=cmd_generate)


def cmd_check(args: argparse.Namespace) -> int:
    from tiltquad_px4.px4.mixer_file import MixerFileError, read_mixer_file

    failed = False
    for path in args.files:
        try:
            mf = read_mixer_file(path)
        except MixerFileError as exc:
            for d in exc.diagnostics:
                print(str(d), file=sys.stderr)
            failed = True
            continue
        except UserError as exc:
            print(str(exc), file=sys.stderr)
            failed = True
            continue
        for w in mf.warnings:
            print(f"{w.path}:{w.line}: warning: {w.message}", file=sys.stderr)
        if not args.quiet:
            kinds = [m.kind for m in mf.mixers]
            print(f"{path}: ok: {mf.n_outputs} outputs ({kinds.count('simple')} summing, "
                  f"{kinds.count('null')} null), {mf.load_bytes} of 2047 bytes")
    return 2 if failed else 0


def hil_value(pwm: int, motor: bool) -> float:
    """What legacy PX4 SITL/HITL sends in HIL_ACTUATOR_CONTROLS for this PWM (motors
    (pwm - 1000) / 1000 in 0..1, other channels (pwm - 1500) / 500 in -1..1)."""
    if motor:
        return min(1.0, max(0.0, (pwm - 1000) / 1000))
    return min(1.0, max(-1.0, (pwm - 1500) / 500))


#: PX4 keeps PWM limits as uint16 microseconds
PWM_RANGE_US = (0, 65535)


def _per_output(text: str, n: int, name: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",")]
    except ValueError:
        raise UserError(f"--{name}: expected integers in us, got '{text}'") from None
    lo, hi = PWM_RANGE_US
    if any(not lo <= v <= hi for v in vals):
        raise UserError(f"--{name}: expected integers in {lo}..{hi} us, got '{text}'")
    if len(vals) == 1:
        return vals * n
    if len(vals) != n:
        raise UserError(f"--{name}: give one value or {n} (one per output), got {len(vals)}")
    return vals


def _controls(args: argparse.Namespace) -> dict[tuple[int, int], float]:
    from tiltquad_px4.px4.mixer_file import N_CONTROL_GROUPS, N_CONTROL_INDICES

    ctl = {(0, 0): args.roll, (0, 1): args.pitch, (0, 2): args.yaw, (0, 3): args.thrust}
    for name, v in zip(("roll", "pitch", "yaw", "thrust"), ctl.values()):
        if not math.isfinite(v):
            raise UserError(f"--{name} {v}: not a finite number")
    for spec in args.control:
        try:
            key, val = spec.split("=")
            g, i = key.split(":")
            key = (int(g), int(i))
            ctl[key] = float(val)
        except ValueError:
            raise UserError(f"--control: expected G:I=V (e.g. 3:5=0.2), got '{spec}'") from None
        if not (0 <= key[0] < N_CONTROL_GROUPS and 0 <= key[1] < N_CONTROL_INDICES):
            raise UserError(f"--control {spec}: PX4 control groups are 0..{N_CONTROL_GROUPS - 1}"
                            f" and indices 0..{N_CONTROL_INDICES - 1}")
        if not math.isfinite(ctl[key]):
            raise UserError(f"--control {spec}: not a finite number")
    return ctl


def cmd_eval(args: argparse.Namespace) -> int:
    from tiltquad_px4.px4.mixer_file import (
        SimpleMixer,
        control_name,
        pwm_exact,
        pwm_from_output,
        read_mixer_file,
    )

    mf = read_mixer_file(args.file)
    ctl = _controls(args)
    values = mf.evaluate(ctl)
    n = len(values)
    lo = _per_output(args.pwm_min, n, "pwm-min")
    hi = _per_output(args.pwm_max, n, "pwm-max")
    dis = _per_output(args.pwm_disarmed, n, "pwm-disarmed")
    bad = [i + 1 for i in range(n) if lo[i] >= hi[i]]
    if bad:
        raise UserError(f"--pwm-min/--pwm-max: PWM_MIN must be below PWM_MAX (output "
                        f"{bad[0]}: {lo[bad[0] - 1]} >= {hi[bad[0] - 1]})")
    if args.motors is None:
        motor = [isinstance(m, SimpleMixer) and any((c.group, c.index) == (0, 3)
                                                     for c in m.inputs) for m in mf.mixers]
    elif not 0 <= args.motors <= n:
        raise UserError(f"--motors: expected 0..{n}, got {args.motors}")
    else:
        motor = [i < args.motors for i in range(n)]
    outs = []
    for i, v in enumerate(values):
        pwm = pwm_from_output(v, lo[i], hi[i], dis[i])
        outs.append({"output": i + 1, "label": mf.output_label(i), "line": mf.mixers[i].line,
                     "kind": "motor" if motor[i] else "servo",
                     "value": None if math.isnan(v) else v,
                     "pwm": pwm,
                     "pwm_exact": None if math.isnan(v) else pwm_exact(v, lo[i], hi[i]),
                     "hil": hil_value(pwm, motor[i])})
    if args.json:
        json.dump({"file": args.file,
                   "controls": {control_name(*k): v for k, v in sorted(ctl.items())},
                   "outputs": outs}, sys.stdout, indent=2)
        print()
        return 0
    print(f"{args.file}: " + ", ".join(f"{control_name(*k)} {v:g}" for k, v in sorted(ctl.items())))
    rows = [[str(o["output"]), o["label"], o["kind"],
             "null" if o["value"] is None else f"{o['value']:+.4f}", str(o["pwm"]),
             "-" if o["pwm_exact"] is None else f"{o['pwm_exact']:.2f}", f"{o['hil']:+.3f}"]
            for o in outs]
    print(_table(rows, ["out", "label", "kind", "value", "pwm_us", "exact_us", "hil"]))
    return 0


def _scaler_text(s) -> str:
    """A scaler as the table shows it: scale(s), offset and limits when not the defaults."""
    neg, pos, off, lower, upper = s.values
    t = f"{pos:+.4f}" if s.negative == s.positive else f"{neg:+.4f}/{pos:+.4f}"
    if s.offset:
        t += f" off {off:+.4f}"
    if (s.lower, s.upper) != (-10000, 10000):
        t += f" [{lower:+.2f},{upper:+.2f}]"
    return t


def _cell(m: SimpleMixer, g: int, i: int) -> str:
    parts = [_scaler_text(c.scaler) for c in m.inputs if (c.group, c.index) == (g, i)]
    return " + ".join(parts) if parts else "."


def _o_cell(m: SimpleMixer) -> str:
    return "default" if m.output.line is None else _scaler_text(m.output)


def cmd_show(args: argparse.Namespace) -> int:
    from tiltquad_px4.px4.mixer_file import SimpleMixer, control_name, read_mixer_file

    mf = read_mixer_file(args.file)
    used = mf.controls_used()
    if args.json:
        outs = []
        for i, m in enumerate(mf.mixers):
            item: dict[str, Any] = {"output": i + 1, "label": mf.output_label(i),
                                    "line": m.line, "kind": m.kind}
            if isinstance(m, SimpleMixer):
                item["output_scaler"] = dict(zip(("negative", "positive", "offset", "lower",
                                                  "upper"), m.output.values))
                item["inputs"] = [{"group": c.group, "index": c.index, "control": c.name,
                                   **dict(zip(("negative", "positive", "offset", "lower",
                                               "upper"), c.scaler.values))} for c in m.inputs]
            outs.append(item)
        json.dump({"file": args.file, "outputs": outs}, sys.stdout, indent=2)
        print()
        return 0
    header = ["out", "label", "O:"] + [control_name(*k) for k in used]
    rows = []
    for i, m in enumerate(mf.mixers):
        if isinstance(m, SimpleMixer):
            rows.append([str(i + 1), mf.output_label(i), _o_cell(m)]
                        + [_cell(m, g, j) for g, j in used])
        else:
            rows.append([str(i + 1), mf.output_label(i), m.kind] + [""] * len(used))
    print(f"{args.file}: {mf.n_outputs} outputs; coefficients = positive scale (negative/positive "
          "when they differ), '.' = not read")
    print(_table(rows, header))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from tiltquad_px4.px4.mixer_compare import compare, format_comparison
    from tiltquad_px4.px4.mixer_file import read_mixer_file

    a, b = read_mixer_file(args.a), read_mixer_file(args.b)
    c = compare(a, b)
    if args.json:
        json.dump({"a": args.a, "b": args.b, "notes": list(c.notes),
                   "coefficients": [{"output": k.output, "control": k.name,
                                     "group": k.control[0], "index": k.control[1],
                                     "a": k.a, "b": k.b, "differs": k.differs,
                                     "explanation": k.explanation} for k in c.coefficients]},
                  sys.stdout, indent=2)
        print()
        return 0
    print(format_comparison(c, show_all=args.all))
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from tiltquad_px4.px4.generate import generate

    paths = generate(args.vehicle, args.out, px4=args.px4, layout=args.layout,
                     mixer_name=args.mixer_name, lateral=args.lateral_forces,
                     default_gains=args.px4_default_gains, mocap=args.mocap,
                     companion_tilts=args.companion_tilts)
    for p in paths:
        print(p)
    return 0


def _table(rows: list[list[str]], header: list[str]) -> str:
    """Cells as they are, in left-aligned columns (the one table layout)."""
    return text_table(header, [[str(c) for c in r] for r in rows], align="l" * len(header))
