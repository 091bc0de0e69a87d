"""``tiltquad-px4 sitl``: the MAVLink HIL/SITL bridge and scripted PX4 SITL runs.

``sitl bridge`` serves our plant to PX4 on TCP 127.0.0.1:4560+instance; ``sitl run`` starts a
PX4 SITL build (in a private network namespace where possible) against the bridge, flies a
manoeuvre through MAVSDK or pymavlink and leaves PX4's ULog and our MCAP in ``--out``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import signal
import sys
from pathlib import Path
from typing import Any

from tiltquad_px4.cli import (
    add_vehicle_option,
    command_group,
    number,
    output_folder,
    path_word,
    seed,
)
from tiltquad_px4.cli.choices import MANEUVER_NAMES
from tiltquad_px4.cli.sim import add_live_options, live_port

__all__ = ["cmd_bridge", "cmd_run", "register", "RUN_EPILOG"]


def _say(msg: str) -> None:
    print(f"sitl: {msg}", file=sys.stderr, flush=True)


def _add_common(p: argparse.ArgumentParser) -> None:
    add_vehicle_option(p)
    p.add_argument("--instance", type=number(0, 9, integer=True), default=0,
                   help="PX4 instance: TCP port 4560+N, MAV_SYS_ID N+1 (default 0)")
    p.add_argument("--seed", type=seed, default=0,
                   help="sensor noise seed, 0..4294967295 (default 0)")
    p.add_argument("--home", default=None, metavar="LAT,LON[,ALT]",
                   help="home position, deg and m AMSL (default: the thesis' lab in Lisbon, "
                        "38.737,-9.139,100)")
    p.add_argument("--speed", type=number(0), default=None,
                   help="real-time factor cap (0 = as fast as PX4 goes; default 1 for "
                        "'bridge', 0 for 'run')")
    p.add_argument("--gps-correlation-time", type=number(0), default=30.0, metavar="S",
                   help="correlation time of the simulated GPS position error in s (default "
                        "30, as jMAVSim; 0 = white noise)")
    p.add_argument("--no-gps", action="store_true",
                   help="send no HIL_GPS (flights on motion capture)")
    p.add_argument("--mocap-port", type=number(1, 65535, integer=True), default=None,
                   metavar="PORT", help="send the simulated motion-capture pose stream to UDP "
                                        "127.0.0.1:PORT (docs/formats/mocap.md)")
    p.add_argument("--mocap-noise", type=number(0, 1), default=0.002, metavar="M",
                   help="its position noise, m 1 sigma (default 0.002)")
    p.add_argument("--mocap-latency", type=number(0, 1), default=0.01, metavar="S",
                   help="its latency, s (default 0.01)")
    p.add_argument("--rate", type=number(1, 1e4), default=250.0,
                   help="HIL_SENSOR (IMU) rate in Hz (default 250, what PX4 expects)")
    p.add_argument("--plant-dt", type=number(1e-6, 0.1), default=0.001,
                   help="internal plant step in s (default 0.001)")
    p.add_argument("--stall-timeout", type=number(1e-3), default=10.0,
                   help="wall seconds without a due HIL_ACTUATOR_CONTROLS before a lockstep "
                        "stall is reported (default 10)")
    p.add_argument("--channel-map", default=None, metavar="C1,C2,...",
                   help="controls[] index (0-based) of each actuator, motors then servos "
                        "(overrides the airframe's map)")
    p.add_argument("--legacy", action="store_true",
                   help="PX4 <= v1.13 conventions (mixer outputs) when no airframe tells")
    add_live_options(p)


def register(sub: Any) -> None:
    ssub = command_group(sub, "sitl", "MAVLink HIL/SITL bridge to PX4 and scripted SITL runs")
    _add_bridge(ssub)
    _add_run(ssub)


def _add_bridge(ssub: Any) -> None:
    p = ssub.add_parser("bridge", help="serve the plant to PX4 SITL over TCP (PX4 connects)",
                        description="TCP server on HOST:PORT+INSTANCE that PX4 SITL connects "
                        "to; lockstep by default. Ctrl-C stops it and closes the recording.")
    _add_common(p)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=number(0, 65535, integer=True), default=4560,
                   help="base TCP port (default 4560)")
    p.add_argument("--airframe", default=None, metavar="FILE", type=path_word("an airframe file"),
                   help="PX4 airframe file to read the output map from (PWM_MAIN_FUNCn, or "
                        "'set MIXER' for legacy PX4)")
    p.add_argument("--free-run", action="store_true",
                   help="free-running real time instead of lockstep (PX4 built without "
                        "lockstep)")
    p.add_argument("--stall-action", choices=("error", "continue"), default="error",
                   help="on a lockstep stall: stop with an error (default) or report and "
                        "free-run until PX4 answers")
    p.add_argument("--on-disconnect", choices=("exit", "wait"), default="exit",
                   help="when PX4 disconnects: exit (default) or wait for a new connection")
    p.add_argument("--duration", type=number(0, 1e6, above=True), default=None,
                   help="stop after this many simulated seconds, at most 1e6 (simulated time "
                        "starts when PX4 connects)")
    p.add_argument("--record", default=None, metavar="FILE",
                   help="MCAP recording (default: bridge-YYYYmmdd-HHMMSS.mcap here)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--record-every", type=number(1, integer=True), default=1,
                   help="record the state/sensor channels every N-th step (default 1)")
    p.add_argument("--bad-controls", choices=("clamp", "reject"), default="clamp",
                   help="NaN/out-of-range controls: clamp (default) or reject the message")
    p.add_argument("--gps-rate", type=number(0, 1e4, above=True), default=None,
                   help="HIL_GPS rate in Hz (default: the vehicle's GPS rate)")
    p.add_argument("--no-noise", action="store_true",
                   help="noise-free sensors (PX4 rejects them as stale: for tests only)")
    p.add_argument("--accept-timeout", type=number(0, above=True), default=None,
                   help="give up when PX4 has not connected within this many seconds")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="write a JSON summary of the sessions to FILE")
    p.add_argument("--ready-file", default=None, metavar="FILE", help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_bridge)


RUN_EPILOG = """\
files in --out DIR (run.json lists those that exist under "files"):
  DIR.ulg          PX4's ULog named after the run's folder (runs/hover/hover.ulg), copied
                   from PX4's log/ (in lockstep PX4 names every log 2026-01-01/00_00_01.ulg;
                   run.json "ulog_px4_names"); more: DIR-2.ulg, ...
  px4-console.log  PX4's console
  bridge.mcap      the bridge's recording (truth, sensors, PX4's controls, lockstep)
  airframe/        the generated airframe (no --airframe)
  report/          the flight report ('log report' of DIR.ulg and bridge.mcap)
  run.json         outcome, exit_code, files, flight, the bridge's sessions, wall_time_s

--timeout caps the whole run, stopping PX4 and the bridge included. The run ends at once
when PX4 or the bridge exits (the outcome and PX4's last console lines are printed).
exit status: 0 flown and landed, 1 the flight failed or PX4/the bridge stopped or
--timeout was reached, 2 bad options, 130 interrupted.
"""


def _add_run(ssub: Any) -> None:
    p = ssub.add_parser("run", help="run a PX4 SITL build against the bridge and fly a "
                        "manoeuvre",
                        description="Start PX4 SITL (PATH = build folder or its bin/px4) in a "
                        "temporary working folder with our airframe, start the bridge, wait "
                        "for a healthy estimate, arm and fly the manoeuvre, land, stop both "
                        "and leave PX4's ULog and our MCAP in --out.",
                        epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_common(p)
    p.add_argument("--px4", required=True, metavar="PATH",
                   help="PX4 SITL build folder (e.g. PX4-Autopilot/build/px4_sitl_default) "
                        "or its bin/px4")
    p.add_argument("--airframe", default=None, metavar="FILE", type=path_word("an airframe file"),
                   help="generated airframe NNNNN_model to install for PX4 (also gives the "
                        "output map; default: generate --vehicle's SITL airframe for the "
                        "build, legacy when it has etc/mixers/, into DIR/airframe/)")
    p.add_argument("--mixer", action="append", default=[], metavar="FILE",
                   type=path_word("a mixer file"),
                   help="legacy PX4: the mixer file the airframe's MIXER names "
                        "(NAME.main.mix; default: next to the airframe); repeatable")
    p.add_argument("--maneuver", default="flight-test", choices=list(MANEUVER_NAMES),
                   help="manoeuvre to fly (default flight-test)")
    p.add_argument("--out", default="sitl-out", metavar="DIR", type=output_folder,
                   help="output folder (default sitl-out)")
    p.add_argument("--client", choices=("auto", "mavsdk", "pymavlink"), default="auto",
                   help="MAVLink client of the flight script: MAVSDK (mavsdk-grpc, extra "
                        "'sitl') or pymavlink; auto = MAVSDK when installed")
    p.add_argument("--no-netns", action="store_true",
                   help="do not use a private network namespace")
    p.add_argument("--timeout", type=number(1), default=600.0,
                   help="wall-clock limit of the whole run in s (default 600)")
    p.add_argument("--keep-workdir", action="store_true",
                   help="keep PX4's temporary working folder")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the flight report (DIR/report/: 'log report' of PX4's "
                        "ULog and our MCAP)")
    p.add_argument("--companion", action="store_true",
                   help="level-translation: only the flight with 'tiltquad-px4 companion' "
                        "beside PX4 (companion-tilts airframe); default both flights")
    p.add_argument("--no-companion", action="store_true",
                   help="level-translation: only the classic flight (PX4 alone)")
    p.add_argument("--kill-companion-at", type=number(0, above=True), default=None, metavar="S",
                   help="with --companion: SIGKILL the companion S simulated seconds after "
                        "it engaged OFFBOARD (safety test)")
    p.add_argument("--leave-offboard-at", type=number(0, above=True), default=None, metavar="S",
                   help="with --companion: switch PX4 to Hold S simulated seconds after the "
                        "companion engaged OFFBOARD (safety test)")
    p.set_defaults(func=cmd_run)


# -- sitl bridge ----------------------------------------------------------------------------
def _output_map(args, vehicle):
    from sitl_bridge.outputs import OutputMap

    era = "legacy" if args.legacy else "modern"
    if args.channel_map is not None:
        return OutputMap.parse(args.channel_map, vehicle.n_motors, vehicle.n_servos, era)
    if getattr(args, "airframe", None):
        return OutputMap.from_airframe(args.airframe, vehicle.n_motors, vehicle.n_servos)
    return OutputMap.identity(vehicle.n_motors, vehicle.n_servos, era)


def _check_bridge_options(args) -> None:
    """Refuse an unwritable recording or summary at start (before PX4 connects); the
    numbers are checked by their argparse types."""
    from sitl_bridge.config import check_new_file

    for option, path in (("--record", _record_path(args)),
                         ("--summary", args.summary), ("--ready-file", args.ready_file)):
        if path is not None:
            check_new_file(option, path)


def _record_path(args) -> str | None:
    """--record, or its default bridge-YYYYmmdd-HHMMSS.mcap (None: --no-record)."""
    if args.no_record:
        return None
    if args.record is None:
        args.record = _dt.datetime.now().strftime("bridge-%Y%m%d-%H%M%S.mcap")
    return args.record


def _bridge_config(args):
    from sitl_bridge import BridgeConfig, Home

    record = _record_path(args)
    return BridgeConfig(
        host=args.host, port=args.port, instance=args.instance, lockstep=not args.free_run,
        sensor_rate_hz=args.rate, plant_dt=args.plant_dt,
        speed=1.0 if args.speed is None else args.speed, stall_timeout_s=args.stall_timeout,
        stall_action=args.stall_action, on_disconnect=args.on_disconnect,
        duration_s=args.duration, seed=args.seed, noise=not args.no_noise,
        gps_rate_hz=args.gps_rate, home=Home.parse(args.home) if args.home else Home(),
        gps_correlation_time_s=args.gps_correlation_time,
        bad_controls=args.bad_controls, record_path=record, record_every=args.record_every,
        gps=not args.no_gps, mocap_port=args.mocap_port, mocap_noise_m=args.mocap_noise,
        mocap_latency_s=args.mocap_latency)


def cmd_bridge(args) -> int:
    from sitl_bridge import Bridge, LockstepStall
    from tiltquad_px4.model.vehicle import load_vehicle

    _check_bridge_options(args)
    vehicle = load_vehicle(args.vehicle)
    cfg = _bridge_config(args)
    bridge = Bridge(vehicle, cfg, _output_map(args, vehicle), progress=_say,
                    live_port=live_port(args))
    host, port = bridge.listen()
    _say(f"listening on {host}:{port} ({'lockstep' if cfg.lockstep else 'free-running'}, "
         f"{cfg.sensor_rate_hz:g} Hz sensors, outputs {bridge.output_map.era} "
         f"{','.join(map(str, bridge.output_map.channels))})")
    if args.ready_file:
        _write_whole(args.ready_file, f"{host}:{port}\n")
    code = 0
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        sessions = bridge.serve(accept_timeout_s=args.accept_timeout)
    except LockstepStall:
        sessions = bridge.sessions
        code = 1
    except _Terminated:
        _say("stopped (SIGTERM)")
        sessions = bridge.sessions
        code = 128 + signal.SIGTERM
    finally:
        signal.signal(signal.SIGTERM, previous)
        bridge.close()
        if args.summary:
            _write_whole(args.summary, json.dumps(
                [_session_dict(s) for s in bridge.sessions], indent=2) + "\n")
    for s in sessions:
        _say(f"session: {s.end_reason}; {s.steps} steps, {s.sim_time_s:.2f} s simulated in "
             f"{s.wall_time_s:.2f} s ({s.steps_per_second:.0f} steps/s; bridge CPU "
             f"{s.cpu_us_per_step:.0f} us/step), {s.replies} replies, "
             f"ignored {sum(v for k, v in s.link.items() if k not in ('accepted',))} "
             f"link items {s.link}, controls {s.controls}; recording {s.recording}")
    if not sessions:
        code = code or 1
    return code


class _Terminated(KeyboardInterrupt):
    """SIGTERM: the bridge stops as on Ctrl-C (the recording is closed), without the
    'interrupted' of a user's Ctrl-C."""


def _terminate(signum, frame) -> None:
    raise _Terminated


def _write_whole(path: str, text: str) -> None:
    """Write ``text`` whole or not at all (``sitl run`` reads the file as soon as it exists)."""
    tmp = Path(f"{path}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _session_dict(s) -> dict:
    from dataclasses import asdict

    d = asdict(s)
    d["steps_per_second"] = s.steps_per_second
    d["cpu_us_per_step"] = s.cpu_us_per_step
    return d


# -- sitl run -------------------------------------------------------------------------------
def _run_options(args):
    from sitl_bridge.run import RunOptions

    return RunOptions(
        px4=args.px4, vehicle=args.vehicle, airframe=args.airframe, mixers=tuple(args.mixer),
        maneuver=args.maneuver, out=args.out, client=args.client, instance=args.instance,
        seed=args.seed, home=args.home, speed=0.0 if args.speed is None else args.speed,
        gps_correlation_time_s=args.gps_correlation_time, sensor_rate_hz=args.rate,
        plant_dt=args.plant_dt, stall_timeout_s=args.stall_timeout,
        channel_map=args.channel_map, legacy=args.legacy, netns=not args.no_netns,
        timeout_s=args.timeout, keep_workdir=args.keep_workdir, report=not args.no_report,
        live_port=live_port(args), gps=not args.no_gps, mocap_port=args.mocap_port,
        mocap_noise_m=args.mocap_noise, mocap_latency_s=args.mocap_latency,
        companion=args.companion, classic_only=args.no_companion,
        kill_companion_s=args.kill_companion_at, leave_offboard_s=args.leave_offboard_at)


def cmd_run(args) -> int:
    from sitl_bridge.run import run_sitl
    from sitl_bridge.translation_run import (
        COMPANION_MANEUVER,
        real_time_for_companion,
        run_level_translation,
    )

    opts = _run_options(args)
    if opts.maneuver == COMPANION_MANEUVER and not (opts.companion or opts.classic_only):
        return run_level_translation(opts, progress=_say).code
    return run_sitl(real_time_for_companion(opts), progress=_say).code
