"""``tiltquad-px4 companion``: the lateral loop beside PX4 on the companion computer."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tiltquad_px4.cli import add_vehicle_option, number, output_file, path_word

__all__ = ["cmd_companion", "MANEUVER_NAMES", "register"]

#: the scripted manoeuvres (kept here so ``--help`` needs no library import)
MANEUVER_NAMES = ("level-translation", "hover", "step-x")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "companion", help="the companion program: tilt servos over MAVLink, PX4 keeps a level "
                          "core",
        description="Run the lateral loop beside PX4: from PX4's estimate and a set-point, the "
                    "lateral force comes from the tilt servos (MAV_CMD_DO_SET_ACTUATOR) while "
                    "PX4 holds altitude, yaw and a level core (OFFBOARD set-points). Stops on "
                    "SIGINT/SIGTERM or --duration with the servos back at trim.")
    p.add_argument("--connect", required=True, metavar="URL",
                   help="PX4's MAVLink link: udpin://0.0.0.0:14540, udpout://HOST:PORT, "
                        "tcp://HOST:PORT or serial:///dev/ttyAMA0:921600")
    add_vehicle_option(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--maneuver", choices=MANEUVER_NAMES,
                     help="a scripted manoeuvre (level-translation: 2 m x, 2 m y, 45 deg "
                          "diagonal, with yaw held and at 90 deg yaw, each held 10 s)")
    src.add_argument("--waypoints", type=path_word("a waypoint TOML file"), metavar="FILE",
                     help="a TOML file of [[waypoint]] tables (x, y, up, yaw_deg, hold_s)")
    src.add_argument("--forward-setpoints", action="store_true",
                     help="follow SET_POSITION_TARGET_LOCAL_NED from a ground station (on "
                          "the same link, or --gcs)")
    p.add_argument("--gcs", metavar="URL",
                   help="a second link the ground station's set-points arrive on (with "
                        "--forward-setpoints)")
    p.add_argument("--rate", type=number(1.0, 1000.0), default=50.0, metavar="HZ",
                   help="loop rate, 1..1000 Hz (default 50)")
    p.add_argument("--max-lateral-force", type=number(0.0), metavar="N",
                   help="bound of the servos' lateral force, N (default: m g tan 6 deg, what "
                        "PX4's position hold balances with a 6 deg core tilt if the "
                        "companion stops)")
    p.add_argument("--duration", type=number(0.0, above=True), metavar="S",
                   help="stop after S seconds (default: until SIGINT/SIGTERM)")
    p.add_argument("--engage", action="store_true",
                   help="switch PX4 to OFFBOARD once it is armed and airborne (default: wait "
                        "for the pilot to select OFFBOARD)")
    p.add_argument("--record", type=output_file, metavar="FILE.mcap",
                   help="the companion's log: set-points, estimate, force demand, servo "
                        "commands, blend, state")
    p.add_argument("--mocap", metavar="SPEC",
                   help="forward motion-capture poses to PX4 as ODOMETRY (pose source SPEC)")
    p.add_argument("--px4-servos", metavar="NAME[,NAME...]", default="",
                   help="tilt servos PX4 keeps (its airframe's Servo outputs, e.g. theta2,theta4 "
                        "of the ALIV3's --companion-tilts airframe): their share of the force "
                        "goes to the core (default: none, the companion drives every servo)")
    p.set_defaults(func=cmd_companion)


def _source(args: argparse.Namespace):
    from tiltquad_px4.companion.setpoints import (
        MANEUVERS,
        ForwardedSource,
        ScriptedSource,
        read_waypoints,
    )

    if args.maneuver is not None:
        return ScriptedSource(MANEUVERS[args.maneuver], name=args.maneuver)
    if args.waypoints is not None:
        return read_waypoints(args.waypoints)
    return ForwardedSource()


def cmd_companion(args: argparse.Namespace) -> int:
    import signal
    import threading

    from tiltquad_px4.companion.connection import parse_connection
    from tiltquad_px4.companion.lateral import safe_lateral_force
    from tiltquad_px4.companion.runner import CompanionConfig, run_companion
    from tiltquad_px4.errors import UserError
    from tiltquad_px4.model.vehicle import load_vehicle

    endpoint = parse_connection(args.connect, "--connect")
    gcs = parse_connection(args.gcs, "--gcs") if args.gcs is not None else None
    if gcs is not None and not args.forward_setpoints:
        raise UserError("--gcs: only used with --forward-setpoints")
    vehicle = load_vehicle(args.vehicle)
    source = _source(args)
    force = safe_lateral_force(vehicle) if args.max_lateral_force is None \
        else args.max_lateral_force
    px4_servos = tuple(n.strip() for n in args.px4_servos.split(",") if n.strip())
    unknown = [n for n in px4_servos if n not in [s.name for s in vehicle.servos]]
    if unknown:
        raise UserError(f"--px4-servos: vehicle {vehicle.name} has no servo {unknown[0]!r} "
                        f"(its servos: {', '.join(s.name for s in vehicle.servos)})")
    cfg = CompanionConfig(endpoint, args.rate, force, args.duration, args.engage,
                          None if args.record is None else str(args.record), gcs, args.mocap,
                          px4_servos)
    stop = threading.Event()

    def on_signal(signum, frame) -> None:
        stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    say(f"companion: {vehicle.name}, {endpoint.url}, {source.name}, {args.rate:g} Hz, "
        f"servo force bound {force:.2f} N")
    try:
        res = run_companion(vehicle, cfg, source, stop, say)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    say(f"companion: {res.cycles} cycles in {res.wall_s:.1f} s ({res.rate_hz:.1f} Hz), "
        f"{res.cpu_per_cycle_s * 1e3:.3f} ms CPU per cycle, {res.active_cycles} active, "
        f"{res.servo_limited_cycles} servo-limited, {res.actuator_acks} actuator acks")
    return 0
