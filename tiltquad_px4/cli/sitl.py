"""``tiltquad-px4 sitl``: the MAVLink HIL/SITL bridge and scripted PX4 SITL runs (issue 5).

``sitl bridge`` serves our plant to PX4 on TCP 127.0.0.1:4560+instance; ``sitl run`` starts a
PX4 SITL build (in a private network namespace where possible) against the bridge, flies a
manoeuvre through MAVSDK or pymavlink and leaves PX4's ULog and our MCAP in ``--out``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from tiltquad_px4.cli import add_vehicle_option
from tiltquad_px4.errors import UserError


def _say(msg: str) -> None:
    print(f"sitl: {msg}", file=sys.stderr, flush=True)


def _add_common(p: argparse.ArgumentParser) -> None:
    add_vehicle_option(p)
    p.add_argument("--instance", type=int, default=0,
                   help="PX4 instance: TCP port 4560+N, MAV_SYS_ID N+1 (default 0)")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    p.add_argument("--home", default=None, metavar="LAT,LON[,ALT]",
                   help="home position, deg and m AMSL (default: the thesis' lab in Lisbon, "
                        "38.737,-9.139,100)")
    p.add_argument("--speed", type=float, default=None,
                   help="real-time factor cap (0 = as fast as PX4 goes; default 1 for "
                        "'bridge', 0 for 'run')")
    p.add_argument("--gps-correlation-time", type=float, default=30.0, metavar="S",
                   help="correlation time of the simulated GPS position error in s (default "
                        "30, as jMAVSim; 0 = white noise)")
    p.add_argument("--rate", type=float, default=250.0,
                   help="HIL_SENSOR (IMU) rate in Hz (default 250, what PX4 expects)")
    p.add_argument("--plant-dt", type=float, default=0.001,
                   help="internal plant step in s (default 0.001)")
    p.add_argument("--stall-timeout", type=float, default=10.0,
                   help="wall seconds without a due HIL_ACTUATOR_CONTROLS before a lockstep "
                        "stall is reported (default 10)")
    p.add_argument("--channel-map", default=None, metavar="C1,C2,...",
                   help="controls[] index (0-based) of each actuator, motors then servos "
                        "(overrides the airframe's map)")
    p.add_argument("--legacy", action="store_true",
                   help="PX4 <= v1.13 conventions (mixer outputs) when no airframe tells")


def register(sub: Any) -> None:
    sitl = sub.add_parser("sitl", help="MAVLink HIL/SITL bridge to PX4 and scripted SITL runs")
    ssub = sitl.add_subparsers(dest="command", metavar="SUBCOMMAND")
    ssub.required = True

    p = ssub.add_parser("bridge", help="serve the plant to PX4 SITL over TCP (PX4 connects)",
                        description="TCP server on HOST:PORT+INSTANCE that PX4 SITL connects "
                        "to; lockstep by default. Ctrl-C stops it and closes the recording.")
    _add_common(p)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=4560, help="base TCP port (default 4560)")
    p.add_argument("--airframe", default=None, metavar="FILE",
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
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many simulated seconds")
    p.add_argument("--record", default=None, metavar="FILE",
                   help="MCAP recording (default: bridge-YYYYmmdd-HHMMSS.mcap here)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--record-every", type=int, default=1,
                   help="record the state/sensor channels every N-th step (default 1)")
    p.add_argument("--bad-controls", choices=("clamp", "reject"), default="clamp",
                   help="NaN/out-of-range controls: clamp (default) or reject the message")
    p.add_argument("--gps-rate", type=float, default=None,
                   help="HIL_GPS rate in Hz (default: the vehicle's GPS rate)")
    p.add_argument("--no-noise", action="store_true",
                   help="noise-free sensors (PX4 rejects them as stale: for tests only)")
    p.add_argument("--accept-timeout", type=float, default=None,
                   help="give up when PX4 has not connected within this many seconds")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="write a JSON summary of the sessions to FILE")
    p.add_argument("--ready-file", default=None, metavar="FILE", help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_bridge)

    p = ssub.add_parser("run", help="run a PX4 SITL build against the bridge and fly a "
                        "manoeuvre",
                        description="Start PX4 SITL (PATH = build folder or its bin/px4) in a "
                        "temporary working folder with our airframe, start the bridge, wait "
                        "for a healthy estimate, arm and fly the manoeuvre, land, stop both "
                        "and leave PX4's ULog and our MCAP in --out.")
    _add_common(p)
    p.add_argument("--px4", required=True, metavar="PATH",
                   help="PX4 SITL build folder (e.g. PX4-Autopilot/build/px4_sitl_default) "
                        "or its bin/px4")
    p.add_argument("--airframe", default=None, metavar="FILE",
                   help="generated airframe NNNNN_model to install for PX4 (also gives the "
                        "output map; default: generate --vehicle's SITL airframe for the "
                        "build, legacy when it has etc/mixers/, into DIR/airframe/)")
    from sitl_bridge.maneuvers import MANEUVERS

    p.add_argument("--mixer", action="append", default=[], metavar="FILE",
                   help="legacy PX4: the mixer file the airframe's MIXER names "
                        "(NAME.main.mix; default: next to the airframe); repeatable")
    p.add_argument("--maneuver", default="flight-test", choices=list(MANEUVERS),
                   help="manoeuvre to fly (default flight-test)")
    p.add_argument("--out", default="sitl-out", metavar="DIR",
                   help="output folder (default sitl-out)")
    p.add_argument("--client", choices=("auto", "mavsdk", "pymavlink"), default="auto",
                   help="MAVLink client of the flight script: MAVSDK (mavsdk-grpc, extra "
                        "'sitl') or pymavlink; auto = MAVSDK when installed")
    p.add_argument("--no-netns", action="store_true",
                   help="do not use a private network namespace")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="wall-clock limit of the whole run in s (default 600)")
    p.add_argument("--keep-workdir", action="store_true",
                   help="keep PX4's temporary working folder")
    p.add_argument("--no-report", action="store_true",
                   help="do not write the flight report (DIR/report/: 'log report' of PX4's "
                        "ULog and our MCAP)")
    p.set_defaults(func=cmd_run)


# -- sitl bridge ----------------------------------------------------------------------------
def _output_map(args, vehicle):
    from sitl_bridge.outputs import OutputMap

    era = "legacy" if args.legacy else "modern"
    if args.channel_map:
        return OutputMap.parse(args.channel_map, vehicle.n_motors, vehicle.n_servos, era)
    if getattr(args, "airframe", None):
        return OutputMap.from_airframe(args.airframe, vehicle.n_motors, vehicle.n_servos)
    return OutputMap.identity(vehicle.n_motors, vehicle.n_servos, era)


def cmd_bridge(args) -> int:
    from sitl_bridge import Bridge, BridgeConfig, Home, LockstepStall
    from tiltquad_px4.model.vehicle import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    record = None
    if not args.no_record:
        record = args.record or _dt.datetime.now().strftime("bridge-%Y%m%d-%H%M%S.mcap")
    cfg = BridgeConfig(
        host=args.host, port=args.port, instance=args.instance, lockstep=not args.free_run,
        sensor_rate_hz=args.rate, plant_dt=args.plant_dt,
        speed=1.0 if args.speed is None else args.speed, stall_timeout_s=args.stall_timeout,
        stall_action=args.stall_action, on_disconnect=args.on_disconnect,
        duration_s=args.duration, seed=args.seed, noise=not args.no_noise,
        gps_rate_hz=args.gps_rate, home=Home.parse(args.home) if args.home else Home(),
        gps_correlation_time_s=args.gps_correlation_time,
        bad_controls=args.bad_controls, record_path=record, record_every=args.record_every)
    bridge = Bridge(vehicle, cfg, _output_map(args, vehicle), progress=_say)
    host, port = bridge.listen()
    _say(f"listening on {host}:{port} ({'lockstep' if cfg.lockstep else 'free-running'}, "
         f"{cfg.sensor_rate_hz:g} Hz sensors, outputs {bridge.output_map.era} "
         f"{','.join(map(str, bridge.output_map.channels))})")
    if args.ready_file:
        Path(args.ready_file).write_text(f"{host}:{port}\n")
    code = 0
    try:
        sessions = bridge.serve(accept_timeout_s=args.accept_timeout)
    except LockstepStall:
        sessions = bridge.sessions
        code = 1
    finally:
        bridge.close()
        if args.summary:
            Path(args.summary).write_text(json.dumps(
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


def _session_dict(s) -> dict:
    from dataclasses import asdict

    d = asdict(s)
    d["steps_per_second"] = s.steps_per_second
    d["cpu_us_per_step"] = s.cpu_us_per_step
    return d


# -- sitl run -------------------------------------------------------------------------------
def _pick_client(name: str, instance: int):
    from sitl_bridge.flight import PymavlinkClient

    url_port = 14540 + instance if instance <= 9 else 14549
    if name in ("auto", "mavsdk"):
        try:
            from sitl_bridge.flight_mavsdk import MavsdkClient, mavsdk_available
        except ImportError:
            mavsdk_available = None
        if mavsdk_available is not None and mavsdk_available():
            return MavsdkClient(f"udpin://127.0.0.1:{url_port}", system_id=instance + 1)
        if name == "mavsdk":
            raise UserError("--client mavsdk: the gRPC MAVSDK package is not installed "
                            "(pip install 'tiltquad-px4[sitl]', i.e. mavsdk-grpc)")
        _say("MAVSDK (mavsdk-grpc) not installed: flying with pymavlink")
    return PymavlinkClient(f"udpin:127.0.0.1:{url_port}", system_id=instance + 1)


def cmd_run(args) -> int:
    from sitl_bridge import px4run
    from sitl_bridge.maneuvers import get_maneuver

    build = px4run.Px4Build.locate(args.px4)
    airframe = px4run.Airframe.read(args.airframe) if args.airframe else None
    maneuver = get_maneuver(args.maneuver)
    if airframe is None:               # its airframe is generated: a bad vehicle fails here
        from tiltquad_px4.model.vehicle import load_vehicle

        load_vehicle(args.vehicle)
    if not 0 <= args.instance <= 9:
        raise UserError("--instance: 0..9 for 'sitl run'")
    if os.environ.get(px4run.NETNS_ENV) != "1" and not args.no_netns:
        ok, prefix, why = px4run.netns_available()
        if ok:
            _say("running PX4, the bridge and the flight script in a private network "
                 "namespace (only loopback is reachable)")
            argv = [sys.executable, "-m", "tiltquad_px4", "sitl", "run"] + _original_args()
            env = dict(os.environ, **{px4run.NETNS_ENV: "1"})
            env["PYTHONPATH"] = os.pathsep.join(
                [str(Path(__file__).resolve().parents[2])] +
                ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
            child = subprocess.Popen(px4run.netns_command(prefix, argv), env=env)
            while True:
                try:
                    return child.wait()
                except KeyboardInterrupt:
                    # the child got the same Ctrl-C: let it stop PX4, collect the logs
                    _say("interrupted: waiting for the run to stop PX4 and collect the logs")
        _say(f"NOTE: cannot create a private network namespace ({why}); PX4 runs in this "
             f"machine's network and binds its MAVLink UDP ports (18570+i, 14580+i, ...) on "
             f"0.0.0.0. Use --no-netns to silence this note.")
    return _run_here(args, build, airframe, maneuver)


def _original_args() -> list[str]:
    argv = sys.argv[1:]
    if "run" in argv:
        argv = argv[argv.index("run") + 1:]
    return argv


def _write_report(files: list[Path], folder: Path) -> Path | None:
    """``log report`` of the run's logs into ``folder`` (None, with a note, if it fails: the
    flight's result stands either way)."""
    from tiltquad_px4.cli import build_parser

    # the options and defaults of 'log report' itself, as a user would type it
    words = ["log", "report", *(str(f) for f in files if f.exists()), "--out", str(folder),
             "--jobs", "1"]
    args = build_parser("log").parse_args(words)
    _say(f"writing the flight report to {folder}")
    try:
        args.func(args)
    except UserError as exc:
        _say(f"report not written: {exc}")
        return None
    return folder


def _generated_airframe(args, build, folder: Path):
    """No --airframe: generate the SITL airframe (and, for PX4 <= v1.13, its 8-output main
    mixer) of --vehicle for the build's PX4 generation into ``folder``."""
    from sitl_bridge import px4run
    from tiltquad_px4.px4.generate import generate

    legacy = args.legacy or build.legacy
    files = generate(args.vehicle, folder, px4="legacy" if legacy else "modern", layout="main8")
    frames = folder / "airframes" / ("legacy" if legacy else "") / "init.d-posix" / "airframes"
    airframe = px4run.Airframe.read(next(f for f in files if f.parent == frames))
    mixers = tuple(f for f in files if f.suffix == ".mix")
    why = ("the build has etc/mixers/: PX4 <= v1.13" if build.legacy else
           "--legacy" if legacy else "the build has no etc/mixers/: PX4 >= v1.14")
    _say(f"no --airframe: generated the {'legacy' if legacy else 'modern'} SITL airframe of "
         f"vehicle {args.vehicle} ({why}): {airframe.path}"
         + (f" with {', '.join(str(m) for m in mixers)}" if mixers else ""))
    return airframe, mixers


def _run_here(args, build, airframe, maneuver) -> int:
    from sitl_bridge import px4run
    from sitl_bridge.flight import FlightError, fly

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mixers = tuple(Path(m) for m in args.mixer)
    if airframe is None:
        airframe, generated = _generated_airframe(args, build, out / "airframe")
        mixers = mixers or generated
    work = Path(tempfile.mkdtemp(prefix="tiltquad-sitl-"))
    try:
        px4run.prepare_workdir(build, airframe, work, mixers)
    except BaseException:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
        raise
    _say(f"PX4 working folder {work}")
    ready = work / "bridge.ready"
    summary = work / "bridge.json"
    bridge_cmd = [sys.executable, "-m", "tiltquad_px4", "sitl", "bridge",
                  "--vehicle", args.vehicle, "--instance", str(args.instance),
                  "--seed", str(args.seed), "--rate", str(args.rate),
                  "--gps-correlation-time", str(args.gps_correlation_time),
                  "--plant-dt", str(args.plant_dt), "--stall-timeout", str(args.stall_timeout),
                  "--speed", str(0.0 if args.speed is None else args.speed),
                  "--record", str(out / "bridge.mcap"), "--summary", str(summary),
                  "--ready-file", str(ready), "--accept-timeout", "60"]
    if args.home:
        bridge_cmd += ["--home", args.home]
    if args.channel_map:
        bridge_cmd += ["--channel-map", args.channel_map]
    if airframe is not None:
        bridge_cmd += ["--airframe", str(airframe.path)]
    if args.legacy:
        bridge_cmd += ["--legacy"]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[2])]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    bridge = px4 = client = None
    code = 1
    report = None
    t0 = time.monotonic()
    try:
        bridge = subprocess.Popen(bridge_cmd, env=env)
        if not px4run.wait_for_file(ready, 60.0, bridge):
            raise UserError("the bridge did not start (see its messages above)")
        px4_log = open(out / "px4-console.log", "wb")  # noqa: SIM115 - closed below
        cmd = px4run.px4_command(build, work, args.instance)
        _say(f"starting PX4: {' '.join(cmd)}")
        px4 = subprocess.Popen(cmd, cwd=work, env=px4run.px4_environment(airframe),
                               stdout=px4_log, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL)
        client = _pick_client(args.client, args.instance)
        _say(f"flight client: {client.name}; manoeuvre {maneuver.name}: {maneuver.description}")

        def alive() -> bool:
            return px4.poll() is None and bridge.poll() is None

        try:
            client.connect(timeout_s=60.0, alive=alive)
            report = fly(client, maneuver, progress=_say, alive=alive,
                         wall_timeout_s=max(10.0, args.timeout - (time.monotonic() - t0)))
            code = 0
        except FlightError as exc:
            _say(f"flight failed: {exc}")
            code = 1
    except KeyboardInterrupt:
        _say("interrupted: stopping PX4 and the bridge")
        code = 130
    finally:
        if client is not None:
            client.close()
        if px4 is not None:
            px4run.stop_process(px4, "PX4", progress=_say)
            px4_log.close()
        if bridge is not None:
            try:             # after a good flight the bridge ends when PX4 disconnects
                bridge.wait(15.0 if code == 0 else 2.0)
            except subprocess.TimeoutExpired:
                px4run.stop_process(bridge, "bridge", progress=_say)
        ulogs = px4run.collect_ulogs(work, out)
        bridge_summary = json.loads(summary.read_text()) if summary.exists() else None
        if not args.keep_workdir:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
    report_dir = None
    if not args.no_report and ulogs:
        report_dir = _write_report(ulogs + [out / "bridge.mcap"], out / "report")
    result = {"maneuver": maneuver.name, "px4": str(build.binary),
              "airframe": str(airframe.path) if airframe else None,
              "network_namespace": os.environ.get(px4run.NETNS_ENV) == "1",
              "ulog": [str(p) for p in ulogs], "mcap": str(out / "bridge.mcap"),
              "flight": report.as_dict() if report else None,
              "bridge": bridge_summary,
              "report": str(report_dir / "index.html") if report_dir else None,
              "wall_time_s": time.monotonic() - t0}
    (out / "run.json").write_text(json.dumps(result, indent=2) + "\n")
    _say(f"ULog: {', '.join(map(str, ulogs)) or 'none found'}; MCAP: {out / 'bridge.mcap'}; "
         f"summary {out / 'run.json'}")
    if report is not None:
        _say(f"hover: altitude error <= {report.hover_altitude_error_max_m:.3f} m, "
             f"horizontal drift <= {report.hover_horizontal_drift_max_m:.3f} m")
        if report.offboard_excursion_max_m is not None:
            _say(f"offboard steps: up to {report.offboard_excursion_max_m:.2f} m from where "
                 f"they began (PX4 holds no position in attitude offboard)")
    if not ulogs and code == 0:
        _say("PX4 left no ULog")
    return code
