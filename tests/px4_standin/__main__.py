"""``px4`` TEST STAND-IN executable: PX4 SITL's command line, our stand-in autopilot inside.

    px4 [-h] [-d] [-t TEST_DATA] [-s STARTUP] [-i INSTANCE] [-w WORKING_DIR] [DATA_PATH]

As PX4: changes to WORKING_DIR, links ``etc`` -> DATA_PATH unless ``etc`` exists, needs the
startup file (default ``etc/init.d-posix/rcS``), finds the airframe
``etc/init.d-posix/airframes/<PX4_SYS_AUTOSTART>_*`` or ``*_<PX4_SIM_MODEL>``, connects to the
simulator on TCP 4560+INSTANCE (host PX4_SIM_HOSTNAME, default localhost), opens its MAVLink UDP
links once the first HIL_SENSOR arrived and logs to ``log/YYYY-MM-DD/HH_MM_SS.ulg``.
SIGINT/SIGTERM stop it cleanly.

Stand-in only (not PX4): PX4_STANDIN_VEHICLE (vehicle for its controller, default aliv3),
PX4_STANDIN_SIM_PORT (simulator port instead of 4560+i), PX4_STANDIN_UDP_OFFSET (added to
every MAVLink UDP port), PX4_STANDIN_MISSION (hover | yaw: fly a built-in mission on
simulated time, for deterministic tests), PX4_STANDIN_LEGACY=1 (v1.13 output conventions),
PX4_STANDIN_LEAN=1 (protocol only, no autopilot: the benchmark's lean peer).
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import select
import signal
import sys
from pathlib import Path

from tests.px4_standin.autopilot import StandInAutopilot, read_output_functions
from tests.px4_standin.mavlink_api import Telemetry, UdpLink
from tests.px4_standin.mission import Mission
from tests.px4_standin.simlink import ReplyGate, SimulatorLink, connect
from tests.px4_standin.ulog import ULogWriter
from tiltquad_px4.model.vehicle import load_vehicle


def _info(text: str) -> None:
    print(f"INFO  [px4-standin] {text}", flush=True)


def _err(text: str) -> None:
    print(f"ERROR [px4-standin] {text}", file=sys.stderr, flush=True)


def _usage() -> None:
    print(__doc__)


def parse(argv: list[str]) -> dict:
    """PX4's options ``hdt:s:i:w:`` and an optional data path."""
    opts = {"d": False, "t": None, "s": "etc/init.d-posix/rcS", "i": 0, "w": None, "data": None}
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "-h":
            opts["h"] = True
        elif a == "-d":
            opts["d"] = True
        elif a in ("-t", "-s", "-i", "-w"):
            if i + 1 >= len(argv):
                raise SystemExit(f"option {a} needs a value")
            opts[a[1]] = argv[i + 1]
            i += 1
        elif a.startswith("-"):
            raise SystemExit(f"unrecognized flag {a}")
        else:
            opts["data"] = a
        i += 1
    opts["i"] = int(opts["i"])
    return opts


def find_airframe(autostart: str | None, model: str | None) -> Path | None:
    folder = Path("etc/init.d-posix/airframes")
    if not folder.is_dir():
        return None
    for f in sorted(folder.iterdir()):
        num, _, name = f.name.partition("_")
        if (autostart and num == autostart) or (model and name == model):
            return f
    return None


def main(argv: list[str] | None = None) -> int:
    opts = parse(sys.argv[1:] if argv is None else argv)
    if opts.get("h"):
        _usage()
        return 0
    _info("TEST STAND-IN for PX4 SITL (not PX4)")
    if opts["w"]:
        Path(opts["w"]).mkdir(parents=True, exist_ok=True)
        os.chdir(opts["w"])
    if opts["data"] and not Path("etc").exists():
        os.symlink(os.path.abspath(opts["data"]), "etc")
    if not Path(opts["s"]).is_file():
        _err(f"Error opening startup file, does not exist: {opts['s']}")
        return 1
    instance = opts["i"]
    env = os.environ
    airframe = find_airframe(env.get("PX4_SYS_AUTOSTART"), env.get("PX4_SIM_MODEL"))
    legacy = env.get("PX4_STANDIN_LEGACY") == "1"
    functions = None
    if airframe is not None:
        _info(f"airframe {airframe}")
        text = airframe.read_text()
        functions = read_output_functions(airframe) or None
        legacy = legacy or (functions is None and "set MIXER" in text)
    else:
        _info("no airframe found: default outputs (motors 1.., servos after)")
    vehicle = load_vehicle(env.get("PX4_STANDIN_VEHICLE", "aliv3"))
    mixer = env.get("PX4_STANDIN_MIXER")
    if mixer is None and legacy and airframe is not None:
        m = re.search(r"^\s*set\s+MIXER\s+(\S+)", airframe.read_text(), re.M)
        if m and Path(f"etc/mixers/{m[1]}.main.mix").is_file():
            mixer = f"etc/mixers/{m[1]}.main.mix"       # as v1.13's rc.interface loads it
    _info(f"mixer {mixer or 'generated ALIV3 main8 (control allocation equivalent)'}")
    ap = StandInAutopilot(vehicle, functions, legacy=legacy, mixer_path=mixer)
    system_id = instance + 1
    ap.params.values["MAV_SYS_ID"] = float(system_id)
    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    host = env.get("PX4_SIM_HOSTNAME", "localhost")
    port = int(env.get("PX4_STANDIN_SIM_PORT", 4560 + instance))
    _info(f"Waiting for simulator to accept connection on TCP port {port}")
    try:
        sock = connect(host, port, timeout_s=float(env.get("PX4_STANDIN_CONNECT_TIMEOUT", 60)))
    except OSError as exc:
        _err(f"simulator connection failed: {exc}")
        return 1
    _info(f"Simulator connected on TCP port {port}.")
    sim = SimulatorLink(sock, system_id)
    sim.handshake()
    gate = ReplyGate()
    off = int(env.get("PX4_STANDIN_UDP_OFFSET", 0))
    links: list[UdpLink] = []
    telem = None
    mission = Mission(env["PX4_STANDIN_MISSION"], ap) if env.get("PX4_STANDIN_MISSION") else None
    stamp = _dt.datetime.now(_dt.timezone.utc)
    log_path = Path("log") / stamp.strftime("%Y-%m-%d") / (stamp.strftime("%H_%M_%S") + ".ulg")
    ulog = ULogWriter(log_path, params=ap.params.values)
    _info(f"Opened full log file: {log_path}")
    lean = env.get("PX4_STANDIN_LEAN") == "1"     # protocol only (benchmarks)
    n_sensor = n_replies = 0
    last_log_t = -1.0
    next_hb_t = 600.0
    exit_code = 0
    try:
        while not stop["flag"]:
            rlist = [sock] + [lk.sock for lk in links]
            try:
                r, _, _ = select.select(rlist, [], [], 1.0)
            except InterruptedError:
                continue
            if not r:
                _info("poll timeout 0, 22")      # what PX4 prints when sensors stop
                continue
            if sock in r:
                msgs = sim.receive(0.0)
                if msgs is None:
                    _info("simulator disconnected")
                    break
                for m in msgs:
                    kind = m.get_msgId()
                    if kind == 107:                      # HIL_SENSOR
                        if getattr(m, "id", 0) != 0:
                            continue
                        n_sensor += 1
                        if lean:
                            ap.t = m.time_usec / 1e6
                        else:
                            ap.on_hil_sensor(m)
                        t = ap.t
                        if gate.should_reply(m.time_usec):
                            sim.send(sim.actuator_controls(m.time_usec, ap.controls(), ap.armed))
                            n_replies += 1
                        if t >= next_hb_t:
                            next_hb_t += 600.0
                            sim.send(sim.heartbeat(ap.armed))
                        if not links:
                            links = [UdpLink(14580 + instance + off, 14540 + instance + off,
                                             system_id),
                                     UdpLink(18570 + instance + off, 14550 + off, system_id)]
                            telem = Telemetry(ap, links, system_id)
                            _info("MAVLink links up (127.0.0.1)")
                        telem.tick(t)
                        if mission is not None:
                            mission.tick(t)
                        if t - last_log_t >= 0.02:
                            last_log_t = t
                            _log(ulog, ap, m.time_usec)
                    elif kind == 113:                    # HIL_GPS
                        ap.on_hil_gps(m)
            for lk in links:
                if lk.sock in r:
                    for m in lk.receive():
                        try:
                            telem.handle(lk, m)
                        except (ValueError, TypeError, OverflowError) as exc:
                            _err(f"bad {m.get_type()} ignored: {exc}")
            while ap.messages and len(ap.messages) > getattr(main, "_logged", 0):
                idx = getattr(main, "_logged", 0)
                main._logged = idx + 1
                ulog.log(int(ap.t * 1e6), ap.messages[idx])
                _info(ap.messages[idx])
            if mission is not None and mission.done and env.get("PX4_STANDIN_EXIT_AFTER_MISSION"):
                _info("mission complete")
                break
    finally:
        ulog.close()
        sock.close()
        for lk in links:
            lk.close()
        _info(f"exiting: {n_sensor} HIL_SENSOR, {n_replies} HIL_ACTUATOR_CONTROLS, "
              f"stale sensors: {','.join(ap.sensors_stale) or 'none'}")
    return exit_code


def _log(ulog: ULogWriter, ap, t_us: int) -> None:
    est = ap.est
    ulog.write("vehicle_attitude", t_us, *est.q)
    p, v = est.position, est.velocity
    ulog.write("vehicle_local_position", t_us, *p, *v, float(est.euler[2]))
    nav = {"takeoff": 17, "hold": 4, "land": 18, "offboard": 14}[ap.mode]
    ulog.write("vehicle_status", t_us, 2 if ap.armed else 1, nav)
    pwm = ap.pwm if ap.armed else [900.0] * len(ap.pwm)
    ulog.write("actuator_outputs", t_us, len(pwm), *pwm + [0.0] * (16 - len(pwm)))


if __name__ == "__main__":
    sys.exit(main())
