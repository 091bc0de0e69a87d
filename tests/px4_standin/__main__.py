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
    ap = _autopilot(env)
    ap.params.values["MAV_SYS_ID"] = float(instance + 1)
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
    _StandIn(ap, sock, instance, env).serve(stop)
    return 0


def _autopilot(env) -> StandInAutopilot:
    """The autopilot of the airframe PX4_SYS_AUTOSTART / PX4_SIM_MODEL names: its output
    functions, legacy or modern conventions, the mixer v1.13's rc.interface would load."""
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
    if env.get("PX4_STANDIN_SERVOS_ACTUATOR_SET") == "1" and functions is None:
        functions = {i: 101 + i for i in range(4)}          # servos on Actuator Set 1..
        functions.update({4 + j: 301 + j for j in range(4)})
        _info("servo outputs: Peripheral via Actuator Set 1-4 (functions 301-304)")
    vehicle = load_vehicle(env.get("PX4_STANDIN_VEHICLE", "aliv3"))
    mixer = env.get("PX4_STANDIN_MIXER")
    if mixer is None and legacy and airframe is not None:
        m = re.search(r"^\s*set\s+MIXER\s+(\S+)", airframe.read_text(), re.M)
        if m and Path(f"etc/mixers/{m[1]}.main.mix").is_file():
            mixer = f"etc/mixers/{m[1]}.main.mix"       # as v1.13's rc.interface loads it
    _info(f"mixer {mixer or 'generated ALIV3 main8 (control allocation equivalent)'}")
    return StandInAutopilot(vehicle, functions, legacy=legacy, mixer_path=mixer)


class _StandIn:
    """The connected stand-in: the simulator link, the MAVLink UDP links, the ULog."""

    def __init__(self, ap: StandInAutopilot, sock, instance: int, env) -> None:
        self.ap, self.sock, self.instance, self.env = ap, sock, instance, env
        self.system_id = instance + 1
        self.sim = SimulatorLink(sock, self.system_id)
        self.sim.handshake()
        self.gate = ReplyGate()
        self.off = int(env.get("PX4_STANDIN_UDP_OFFSET", 0))
        self.links: list[UdpLink] = []
        self.telem = None
        self.mission = Mission(env["PX4_STANDIN_MISSION"], ap) \
            if env.get("PX4_STANDIN_MISSION") else None
        stamp = _dt.datetime.now(_dt.timezone.utc)
        log_path = Path("log") / stamp.strftime("%Y-%m-%d") / (stamp.strftime("%H_%M_%S")
                                                               + ".ulg")
        self.ulog = ULogWriter(log_path, params=ap.params.values)
        _info(f"Opened full log file: {log_path}")
        self.lean = env.get("PX4_STANDIN_LEAN") == "1"     # protocol only (benchmarks)
        self.n_sensor = self.n_replies = self.logged = 0
        self.last_log_t = -1.0
        self.next_hb_t = 600.0

    def serve(self, stop: dict) -> None:
        """Until SIGINT/SIGTERM, the simulator's disconnect or the mission's end."""
        ap = self.ap
        try:
            while not stop["flag"]:
                try:
                    r, _, _ = select.select([self.sock] + [lk.sock for lk in self.links],
                                            [], [], 1.0)
                except InterruptedError:
                    continue
                if not r:
                    _info("poll timeout 0, 22")      # what PX4 prints when sensors stop
                    continue
                if self.sock in r and not self._on_simulator():
                    _info("simulator disconnected")
                    break
                self._on_api(r)
                self._log_messages()
                if self.mission is not None and self.mission.done and \
                        self.env.get("PX4_STANDIN_EXIT_AFTER_MISSION"):
                    _info("mission complete")
                    break
        finally:
            self.ulog.close()
            self.sock.close()
            for lk in self.links:
                lk.close()
            _info(f"exiting: {self.n_sensor} HIL_SENSOR, {self.n_replies} "
                  f"HIL_ACTUATOR_CONTROLS, stale sensors: {','.join(ap.sensors_stale) or 'none'}")

    def _on_simulator(self) -> bool:
        """Handle the simulator's messages; False when it disconnected."""
        msgs = self.sim.receive(0.0)
        if msgs is None:
            return False
        for m in msgs:
            kind = m.get_msgId()
            if kind == 107 and getattr(m, "id", 0) == 0:      # HIL_SENSOR
                self._on_sensor(m)
            elif kind == 113:                                 # HIL_GPS
                self.ap.on_hil_gps(m)
        return True

    def _on_sensor(self, m) -> None:
        ap, sim = self.ap, self.sim
        self.n_sensor += 1
        if self.lean:
            ap.t = m.time_usec / 1e6
        else:
            ap.on_hil_sensor(m)
        t = ap.t
        if self.gate.should_reply(m.time_usec):
            sim.send(sim.actuator_controls(m.time_usec, ap.controls(), ap.armed))
            self.n_replies += 1
        if t >= self.next_hb_t:
            self.next_hb_t += 600.0
            sim.send(sim.heartbeat(ap.armed))
        if not self.links:
            i, off, sid = self.instance, self.off, self.system_id
            self.links = [UdpLink(14580 + i + off, 14540 + i + off, sid),
                          UdpLink(18570 + i + off, 14550 + off, sid)]
            self.telem = Telemetry(ap, self.links, sid)
            _info("MAVLink links up (127.0.0.1)")
        self.telem.tick(t)
        if self.mission is not None:
            self.mission.tick(t)
        if t - self.last_log_t >= 0.02:
            self.last_log_t = t
            _log(self.ulog, ap, m.time_usec)

    def _on_api(self, readable: list) -> None:
        for lk in self.links:
            if lk.sock in readable:
                for m in lk.receive():
                    try:
                        self.telem.handle(lk, m)
                    except (ValueError, TypeError, OverflowError) as exc:
                        _err(f"bad {m.get_type()} ignored: {exc}")

    def _log_messages(self) -> None:
        """The autopilot's new messages into the ULog and the console."""
        ap = self.ap
        while len(ap.messages) > self.logged:
            text = ap.messages[self.logged]
            self.logged += 1
            self.ulog.log(int(ap.t * 1e6), text)
            _info(text)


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
