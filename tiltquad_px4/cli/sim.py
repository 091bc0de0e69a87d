"""``tiltquad-px4 sim``: run a closed-loop scenario into a folder (MCAP, metrics.json, plots)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from tiltquad_px4.cli import (
    add_vehicle_option,
    command_group,
    number,
    output_folder,
    path_word,
    seed,
)
from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table
from tiltquad_px4.gnc.control import WEIGHT_SETS
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.sim.scenarios import BUILTIN, load_scenario
from tiltquad_px4.sim.simulator import CONTROLLERS, ESTIMATORS, TILT_COMPENSATION, SimConfig

__all__ = ["add_live_options", "build_config", "cmd_run", "cmd_scenarios", "live_port",
           "MAX_DURATION_S", "RATE_RANGE_HZ", "register", "summary"]

#: the longest scenario ``sim run`` accepts, s (the thesis' longest is 36 s)
MAX_DURATION_S = 600.0
#: the plant, attitude and altitude rates ``sim run`` accepts, Hz
RATE_RANGE_HZ = (1.0, 100000.0)


def register(sub: Any) -> None:
    ssub = command_group(sub, "sim", "closed-loop simulation: scenarios, MCAP, metrics, plots")

    p = ssub.add_parser(
        "run", help="run one scenario: DIR/run.mcap, DIR/metrics.json and PNG plots",
        description="Run a built-in scenario (" + ", ".join(BUILTIN) + ") or a scenario TOML "
                    "file on the nonlinear model with sensor noise; write DIR/run.mcap, "
                    "DIR/metrics.json and PNG plots.")
    p.add_argument("scenario", type=path_word("a scenario name or TOML file"), metavar="SCENARIO",
                   help=f"built-in scenario name or TOML file (duration at most "
                        f"{MAX_DURATION_S:g} s)")
    p.add_argument("--out", type=output_folder, required=True, metavar="DIR",
                   help="output folder")
    p.add_argument("--seed", type=seed, default=0,
                   help="sensor-noise seed, 0..2^32-1 (default 0)")
    add_vehicle_option(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="lqr",
                   help="lqr (thesis LQRs, default) or cascade (PX4-style attitude/rate "
                        "controller through a generated mixer file)")
    p.add_argument("--mixer", metavar="FILE", type=path_word("a mixer file"),
                   help="PX4 main mixer file for --controller cascade (default: generated "
                        "for the vehicle)")
    p.add_argument("--aux-mixer", metavar="FILE", type=path_word("a mixer file"),
                   help="PX4 aux (servo) mixer file for --controller cascade")
    p.add_argument("--estimator", choices=ESTIMATORS, default="improved",
                   help="estimator in the loop: improved (default: quaternion filter + "
                        "model-aided altitude KF), accel-aided (quaternion filter + "
                        "accelerometer-aided altitude KF), thesis (EKF Algorithm 1 + altitude "
                        "KF) or truth; all are always recorded")
    p.add_argument("--no-gps-altitude", action="store_true",
                   help="model-aided altitude KF without the GPS height and climb rate")
    p.add_argument("--thrust-model-error", type=number(-0.9, 10.0, above=True), default=0.0,
                   metavar="FRACTION",
                   help="relative error of the model-aided KF's thrust model, e.g. 0.1 = "
                        "predicts 10 %% more thrust than the vehicle makes (default 0)")
    p.add_argument("--weights", choices=sorted(WEIGHT_SETS), default="tuned",
                   help="LQR weights (default tuned; thesis-separate = eqs. 4.3.2-4.3.4, "
                        "thesis-estimators = eq. 4.5.1)")
    rate = number(*RATE_RANGE_HZ)
    p.add_argument("--attitude-rate", type=rate, default=40.0, metavar="HZ",
                   help="attitude loop rate (thesis 40 Hz)")
    p.add_argument("--altitude-rate", type=rate, default=20.0, metavar="HZ",
                   help="altitude loop rate (thesis 20 Hz)")
    p.add_argument("--plant-rate", type=rate, default=1000.0, metavar="HZ",
                   help="plant step rate, 1..100000 Hz (default 1000 Hz)")
    p.add_argument("--tilt-compensation", choices=TILT_COMPENSATION, default="estimate",
                   help="rotor counter-tilt keeping the thrust vertical (default estimate)")
    p.add_argument("--companion", action="store_true",
                   help="the companion's lateral law owns the tilt servos (50 Hz) while a "
                        "model of PX4 holds altitude, yaw and a level core (motors only)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true", help="print metrics.json to stdout")
    add_live_options(p)
    p.set_defaults(func=cmd_run)

    p = ssub.add_parser("scenarios", help="list the built-in scenarios")
    p.set_defaults(func=cmd_scenarios)


def add_live_options(p: argparse.ArgumentParser) -> None:
    """``--live`` and ``--live-port``: serve the recording's channels to Foxglove as it runs."""
    from tiltquad_px4.recording.live import DEFAULT_LIVE_PORT

    p.add_argument("--live", action="store_true",
                   help="also serve the run's channels live on a Foxglove WebSocket server "
                        "at ws://127.0.0.1:PORT")
    p.add_argument("--live-port", type=number(0, 65535, integer=True),
                   default=DEFAULT_LIVE_PORT, metavar="PORT",
                   help=f"port of the --live server (default {DEFAULT_LIVE_PORT}; 0: any free)")


def live_port(args: argparse.Namespace) -> int | None:
    """The ``--live`` server's port, or None without ``--live``."""
    return int(args.live_port) if getattr(args, "live", False) else None


def cmd_scenarios(args: argparse.Namespace) -> int:
    for name in BUILTIN:
        sc = load_scenario(name)
        print(f"{name:32s} {sc.duration:5.0f} s  fig. {sc.figure:9s} {sc.description}")
    return 0


def build_config(args: argparse.Namespace) -> SimConfig:
    """SimConfig from the command-line options."""
    return SimConfig(plant_rate=args.plant_rate, attitude_rate=args.attitude_rate,
                     altitude_rate=args.altitude_rate, controller=args.controller,
                     estimator=args.estimator, weights=WEIGHT_SETS[args.weights],
                     tilt_compensation=args.tilt_compensation,
                     altitude_gps=not args.no_gps_altitude,
                     thrust_model_error=args.thrust_model_error)


def cmd_run(args: argparse.Namespace) -> int:
    from tiltquad_px4.sim.run import run_to_folder

    vehicle = load_vehicle(args.vehicle)
    scenario = _scenario(args.scenario)
    config = build_config(args)
    config.check()
    mixer = None
    if args.companion:
        from tiltquad_px4.companion.in_sim import companion_mixer

        if args.mixer or args.aux_mixer:
            raise UserError("--companion: PX4 allocates the motors alone; no --mixer")
        config = dataclasses.replace(config, controller="cascade")
        mixer = companion_mixer(vehicle)
    elif args.controller == "cascade":
        from tiltquad_px4.sim.mixer_loop import mixer_for

        mixer = mixer_for(args.vehicle, vehicle, args.mixer, args.aux_mixer)
    elif args.mixer or args.aux_mixer:
        raise UserError("--mixer/--aux-mixer: only used with --controller cascade")
    metrics = run_to_folder(vehicle, scenario, args.out, seed=args.seed, config=config,
                            mixer=mixer, plots=not args.no_plots, live_port=live_port(args))
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        print(summary(metrics))
    print(f"wrote {args.out}/run.mcap, {args.out}/metrics.json"
          + ("" if args.no_plots else " and PNG plots"), file=sys.stderr)
    return 0


def _scenario(name: str):
    """The scenario ``name``, refused when it is not text or longer than MAX_DURATION_S."""
    try:
        scenario = load_scenario(name)
    except UnicodeDecodeError:
        raise UserError(f"{name}: not a text (TOML) file") from None
    if scenario.duration > MAX_DURATION_S:
        raise UserError(f"{name}: duration: {scenario.duration:g} s is above the maximum "
                        f"{MAX_DURATION_S:g} s of sim run")
    return scenario


def _fmt(v: Any, nd: int = 2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def summary(m: dict) -> str:
    """Short human-readable summary of a metrics dict."""
    out = [f"{m['scenario']}: {m.get('controller')} controller, {m.get('estimator')} estimator, "
           f"seed {m.get('seed')}, {m.get('real_time_factor')}x real time"]
    if m["steps"]:
        rows = [[s["signal"], f"{s['initial']:.2f}", f"{s['reference']:.2f}",
                 _fmt(s["rise_time_s"]), _fmt(s["settling_time_s"]),
                 _fmt(s["overshoot_pct"], 1), _fmt(s["steady_state_error"], 3), s["unit"]]
                for s in m["steps"]]
        table = text_table(["signal", "from", "to", "rise s", "settle s", "overshoot %",
                            "ss error", "unit"], rows, align="lrrrrrrl")
        out += ["  " + line for line in table.splitlines()]
    if "drift_m" in m:
        out.append(f"  drift_m {m['drift_m']:.3f}")
    if "altitude_drop_m" in m:
        out.append(f"  altitude_drop_m {m['altitude_drop_m']:.3f}")
    if "estimation" in m:
        e = m["estimation"]
        out.append(f"  estimation ({e['estimator']}): angle rmse {_fmt(e['angle']['rmse'], 3)} "
                   f"deg, altitude rmse {_fmt(e['altitude']['rmse'], 3)} m, vertical velocity "
                   f"rmse {_fmt(e['vertical_velocity']['rmse'], 3)} m/s")
    return "\n".join(out)
