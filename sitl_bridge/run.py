"""A scripted PX4 SITL run: PX4, the bridge and the flight script together (``sitl run``).

:func:`run_sitl` starts the bridge (``python -m tiltquad_px4 sitl bridge``), then PX4 SITL in
a private working folder (:mod:`sitl_bridge.px4run`), and flies the manoeuvre
(:func:`sitl_bridge.flight.fly`) in a thread while it watches PX4, the bridge and the
wall-clock limit: PX4 exiting, the bridge exiting or the limit ends the run at once.  Then
it stops both, keeps what they recorded and writes ``run.json``.  The output folder holds
(only the files that exist are listed in ``run.json``'s ``files``):

``<DIR>.ulg``
    PX4's ULog, named after the run's folder (PX4 names it by its clock, which in lockstep
    starts at the same date every run; further logs of the run are ``<DIR>-2.ulg``, ...).
``px4-console.log``
    PX4's console.
``bridge.mcap``
    The bridge's recording (truth, sensors, PX4's controls, lockstep).
``airframe/``, ``report/``, ``run.json``
    The generated airframe (no ``--airframe``), the flight report, the run's summary.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from sitl_bridge import px4run
from sitl_bridge.config import BridgeConfig, Home, check_number
from sitl_bridge.flight_thread import FlightThread
from sitl_bridge.maneuvers import get_maneuver
from tiltquad_px4.errors import UserError

__all__ = ["CONSOLE_NAME", "MCAP_NAME", "RUN_NAME", "STOP_RESERVE_S", "RunOptions", "RunResult",
           "console_tail", "generated_airframe", "pick_client", "run_sitl"]

#: file names in the output folder (PX4's ULog: :func:`sitl_bridge.px4run.ulog_name`)
MCAP_NAME = "bridge.mcap"
CONSOLE_NAME = "px4-console.log"
RUN_NAME = "run.json"
#: wall seconds of ``timeout_s`` kept to stop PX4 and the bridge (at most a quarter of it)
STOP_RESERVE_S = 3.0


@dataclass(frozen=True)
class RunOptions:
    """What a scripted SITL run needs (the ``sitl run`` options; times in s, rates in Hz).

    ``speed`` is the real-time factor cap (0: as fast as PX4 goes); ``timeout_s`` caps the
    whole run, stopping PX4 and the bridge included; ``netns``: run in a private network
    namespace when one can be made.
    """

    px4: str
    vehicle: str = "aliv3"
    airframe: str | None = None
    mixers: tuple[str, ...] = ()
    maneuver: str = "flight-test"
    out: str = "sitl-out"
    client: str = "auto"
    instance: int = 0
    seed: int = 0
    home: str | None = None
    speed: float = 0.0
    gps_correlation_time_s: float = 30.0
    sensor_rate_hz: float = 250.0
    plant_dt: float = 0.001
    stall_timeout_s: float = 10.0
    channel_map: str | None = None
    legacy: bool = False
    netns: bool = True
    timeout_s: float = 600.0
    keep_workdir: bool = False
    live_port: int | None = None    #: the bridge's --live server (None: none)
    report: bool = True
    gps: bool = True                #: False: --no-gps
    mocap_port: int | None = None   #: the bridge's --mocap-port (None: no motion capture)
    mocap_noise_m: float = 0.002
    mocap_latency_s: float = 0.01
    companion: bool = False         #: the companion-tilts airframe and the companion process
    classic_only: bool = False      #: level-translation: the classic flight only
    kill_companion_s: float | None = None   #: SIGKILL it this long after it engaged
    leave_offboard_s: float | None = None   #: switch PX4 to Hold this long after it engaged

    def __post_init__(self) -> None:
        check_number("--timeout", self.timeout_s, above=0)
        if not 0 <= self.instance <= 9:
            raise UserError("--instance: 0..9 for 'sitl run'")
        self.bridge_config()
        from sitl_bridge.translation_run import check_companion_options

        check_companion_options(self)

    def bridge_config(self) -> BridgeConfig:
        """The bridge's parameters these options give: the bridge's own checks, made here
        before anything starts (:class:`UserError` naming the option)."""
        return BridgeConfig(
            instance=self.instance, seed=self.seed, sensor_rate_hz=self.sensor_rate_hz,
            plant_dt=self.plant_dt, speed=self.speed, stall_timeout_s=self.stall_timeout_s,
            gps_correlation_time_s=self.gps_correlation_time_s,
            home=Home() if self.home is None else Home.parse(self.home), gps=self.gps,
            mocap_port=self.mocap_port, mocap_noise_m=self.mocap_noise_m,
            mocap_latency_s=self.mocap_latency_s)

    def mocap_words(self) -> list[str]:
        """The ``--no-gps`` / ``--mocap-*`` words of these options (run and bridge alike)."""
        words = [] if self.gps else ["--no-gps"]
        if self.mocap_port is not None:
            words += ["--mocap-port", str(self.mocap_port), "--mocap-noise",
                      repr(self.mocap_noise_m), "--mocap-latency", repr(self.mocap_latency_s)]
        return words

    def argv(self) -> list[str]:
        """The ``sitl run`` words that give these options (the run in a namespace)."""
        words = ["--px4", self.px4, "--vehicle", self.vehicle, "--maneuver", self.maneuver,
                 "--out", self.out, "--client", self.client, "--instance", str(self.instance),
                 "--seed", str(self.seed), "--speed", repr(self.speed),
                 "--gps-correlation-time", repr(self.gps_correlation_time_s),
                 "--rate", repr(self.sensor_rate_hz), "--plant-dt", repr(self.plant_dt),
                 "--stall-timeout", repr(self.stall_timeout_s), "--timeout", repr(self.timeout_s)]
        for option, value in (("--airframe", self.airframe), ("--home", self.home),
                              ("--channel-map", self.channel_map)):
            if value is not None:
                words += [option, value]
        for m in self.mixers:
            words += ["--mixer", m]
        words += self.mocap_words()
        if self.live_port is not None:
            words += ["--live", "--live-port", str(self.live_port)]
        for flag, on in (("--legacy", self.legacy), ("--no-netns", not self.netns),
                         ("--keep-workdir", self.keep_workdir), ("--no-report", not self.report),
                         ("--companion", self.companion),
                         ("--no-companion", self.classic_only)):
            if on:
                words.append(flag)
        for option, number in (("--kill-companion-at", self.kill_companion_s),
                               ("--leave-offboard-at", self.leave_offboard_s)):
            if number is not None:
                words += [option, repr(number)]
        return words


@dataclass
class RunResult:
    """How a run ended: exit status (0 flown and landed, 1 failed, 130 interrupted), what
    happened in words, and ``run.json``'s content (None when it was not written)."""

    code: int
    outcome: str
    record: dict | None = None
    run_json: Path | None = None


def run_sitl(opts: RunOptions, progress: Callable[[str], None] | None = None) -> RunResult:
    """Run PX4 SITL against the bridge, fly ``opts.maneuver``, stop both; see the module.

    Bad options (a missing build, a bad airframe, an output folder that cannot be written)
    raise :class:`UserError` before anything starts.
    """
    say = progress or (lambda m: None)
    t0 = time.monotonic()
    build = px4run.Px4Build.locate(opts.px4)
    airframe = _check_files(opts)
    get_maneuver(opts.maneuver)
    _output_folder(opts.out)
    if opts.netns and os.environ.get(px4run.NETNS_ENV) != "1":
        ok, prefix, why = px4run.netns_available()
        if ok:
            return _run_in_namespace(opts, prefix, t0, say)
        say(f"NOTE: cannot create a private network namespace ({why}); PX4 runs in this "
            f"machine's network and binds its MAVLink UDP ports (18570+i, 14580+i, ...) on "
            f"0.0.0.0. Use --no-netns to silence this note.")
    return _Run(opts, build, airframe, say, t0).run()


def _check_files(opts: RunOptions) -> px4run.Airframe | None:
    """Read the vehicle, the airframe, the output map and the mixers as the bridge and PX4
    will (:class:`UserError` naming the file or option); returns the airframe."""
    from sitl_bridge.outputs import OutputMap
    from tiltquad_px4.model.vehicle import load_vehicle
    from tiltquad_px4.px4.mixer_file import read_mixer_file

    vehicle = load_vehicle(opts.vehicle)
    airframe = px4run.Airframe.read(opts.airframe) if opts.airframe else None
    if opts.channel_map is not None:
        OutputMap.parse(opts.channel_map, vehicle.n_motors, vehicle.n_servos)
    elif airframe is not None:
        OutputMap.from_airframe(airframe.path, vehicle.n_motors, vehicle.n_servos)
    for mixer in opts.mixers:
        read_mixer_file(mixer)
    return airframe


def _output_folder(out: str) -> Path:
    """Make the output folder; UserError naming ``--out`` when it cannot be written."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create the folder {exc.filename}: "
                        f"{exc.strerror or exc}") from exc
    if not os.access(path, os.W_OK | os.X_OK):
        raise UserError(f"--out {out}: the folder is not writable")
    return path


def _run_in_namespace(opts: RunOptions, prefix: list[str], t0: float, say) -> RunResult:
    """The same run in a private network namespace (only loopback), within what is left
    of the wall-clock limit."""
    say("running PX4, the bridge and the flight script in a private network namespace "
        "(only loopback is reachable)")
    left = opts.timeout_s - (time.monotonic() - t0)
    argv = [sys.executable, "-m", "tiltquad_px4", "sitl", "run",
            *replace(opts, timeout_s=max(left, 0.1)).argv()]
    env = dict(os.environ, **{px4run.NETNS_ENV: "1"})
    child = subprocess.Popen(px4run.netns_command(prefix, argv), env=env)
    while True:
        try:
            code = child.wait()
            break
        except KeyboardInterrupt:
            # the child got the same Ctrl-C: let it stop PX4, collect the logs
            say("interrupted: waiting for the run to stop PX4 and collect the logs")
    path = Path(opts.out) / RUN_NAME
    record = None
    if code != 2 and path.is_file():
        import json

        record = json.loads(path.read_text())
    outcome = record.get("outcome", "") if record else f"the run exited with status {code}"
    return RunResult(code, outcome, record, path if record else None)


def pick_client(name: str, instance: int, say: Callable[[str], None]):
    """The flight script's MAVLink client on PX4's API link (UDP 14540+instance)."""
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
        say("MAVSDK (mavsdk-grpc) not installed: flying with pymavlink")
    return PymavlinkClient(f"udpin:127.0.0.1:{url_port}", system_id=instance + 1)


def generated_airframe(vehicle: str, legacy: bool, build: px4run.Px4Build, folder: Path,
                       say: Callable[[str], None], companion: bool = False):
    """No ``--airframe``: generate the SITL airframe (and, for PX4 <= v1.13, its 8-output
    main mixer) of ``vehicle`` for the build's PX4 generation into ``folder``.

    ``tiltquad-px4 mixer generate`` runs as a child process: the run itself then never
    loads the model's allocation (numba), which would slow its exit.  Returns the
    :class:`~sitl_bridge.px4run.Airframe` and the mixer files.
    """
    legacy_era = legacy or build.legacy
    era = "legacy" if legacy_era else "modern"
    if companion and legacy_era:
        raise UserError("--companion: needs PX4 >= v1.14 (Actuator Set outputs); this build "
                        "is PX4 <= v1.13" if build.legacy else "--companion: not with --legacy")
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "mixer", "generate",
                        "--vehicle", vehicle, "--out", str(folder), "--px4", era,
                        "--layout", "main8"] + (["--companion-tilts"] if companion else []),
                       capture_output=True, text=True)
    if r.returncode != 0:
        why = (r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
        raise UserError(f"--vehicle {vehicle}: no SITL airframe generated "
                        f"({why.removeprefix('tiltquad-px4: error: ')})")
    files = [Path(line) for line in r.stdout.splitlines() if line.strip()]
    frames = folder / "airframes" / ("legacy" if legacy_era else
                                     "companion" if companion else "") / "init.d-posix" / \
        "airframes"
    airframe = px4run.Airframe.read(next(f for f in files if f.parent == frames))
    mixers = tuple(f for f in files if f.suffix == ".mix")
    why = ("the build has etc/mixers/: PX4 <= v1.13" if build.legacy else
           "--legacy" if legacy else "the build has no etc/mixers/: PX4 >= v1.14")
    say(f"no --airframe: generated the {era} SITL airframe of vehicle {vehicle} ({why}): "
        f"{airframe.path}" + (f" with {', '.join(str(m) for m in mixers)}" if mixers else ""))
    return airframe, mixers


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def console_tail(path: Path, n: int = 6, errors: bool = False) -> list[str]:
    """The last ``n`` lines of PX4's console (``errors``: of its ERROR lines, when any), with
    the terminal colour codes PX4 writes (``px4_log.cpp``) removed."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return []
    lines = [ln.rstrip() for ln in _ANSI.sub("", text).splitlines() if ln.strip()]
    if errors:
        wrong = [ln for ln in lines if "ERROR" in ln or "error" in ln.lower()]
        lines = wrong or lines
    return lines[-n:]


@dataclass
class _Outcome:
    """How the flight phase ended: ``kind`` (landed, flight failed, PX4 failed to start,
    PX4 died, bridge stopped, wall-clock limit, interrupted), its words, the exit status."""

    kind: str
    text: str
    code: int
    report: object = None
    console: list[str] = field(default_factory=list)


class _Run:
    """One run here (in this network): processes, output files, the outcome."""

    def __init__(self, opts: RunOptions, build, airframe, say, t0: float) -> None:
        self.opts, self.build, self.airframe, self.say, self.t0 = opts, build, airframe, say, t0
        self.out = Path(opts.out)
        self.deadline = t0 + opts.timeout_s
        self.flight_end = self.deadline - min(STOP_RESERVE_S, opts.timeout_s / 4)
        self.maneuver = get_maneuver(opts.maneuver)
        self.mixers = tuple(Path(m) for m in opts.mixers)
        self.bridge = self.px4 = self.client = self.console = None
        self.outcome = _Outcome("interrupted", "interrupted", 130)
        self.ulogs: list[tuple[Path, Path]] = []
        self.bridge_summary = None
        self.phase = None                       # the level-translation phase, if any

    def left(self, until: float | None = None) -> float:
        """Wall seconds left until ``until`` (default: the end of the flight phase)."""
        return (self.flight_end if until is None else until) - time.monotonic()

    def run(self) -> RunResult:
        if self.airframe is None:
            self.airframe, generated = generated_airframe(
                self.opts.vehicle, self.opts.legacy, self.build, self.out / "airframe", self.say,
                self.opts.companion)
            self.mixers = self.mixers or generated
        work = Path(tempfile.mkdtemp(prefix="tiltquad-sitl-"))
        try:
            px4run.prepare_workdir(self.build, self.airframe, work, self.mixers)
            self.say(f"PX4 working folder {work}")
            self._start_bridge(work)
            self._start_px4(work)
            self.outcome = self._fly()
        except KeyboardInterrupt:
            self.say("interrupted: stopping PX4 and the bridge")
            self.outcome = _Outcome("interrupted", "interrupted", 130)
        finally:
            self._stop(work)
            self._collect(work)
        return self._finish()

    # -- starting -----------------------------------------------------------------------------
    def _start_bridge(self, work: Path) -> None:
        opts = self.opts
        ready = work / "bridge.ready"
        cmd = [sys.executable, "-m", "tiltquad_px4", "sitl", "bridge",
               "--vehicle", opts.vehicle, "--instance", str(opts.instance),
               "--seed", str(opts.seed), "--rate", repr(opts.sensor_rate_hz),
               "--gps-correlation-time", repr(opts.gps_correlation_time_s),
               "--plant-dt", repr(opts.plant_dt), "--stall-timeout", repr(opts.stall_timeout_s),
               "--speed", repr(opts.speed), "--record", str(self.out / MCAP_NAME),
               "--summary", str(work / "bridge.json"), "--ready-file", str(ready),
               "--accept-timeout", repr(max(1.0, min(60.0, self.left())))]
        cmd += opts.mocap_words()
        for option, value in (("--home", opts.home), ("--channel-map", opts.channel_map),
                              ("--airframe", str(self.airframe.path))):
            if value is not None:
                cmd += [option, value]
        if opts.legacy:
            cmd.append("--legacy")
        if opts.live_port is not None:
            cmd += ["--live", "--live-port", str(opts.live_port)]
        self.bridge = subprocess.Popen(cmd)
        if not px4run.wait_for_file(ready, max(0.1, min(60.0, self.left())), self.bridge):
            raise UserError("the bridge did not start (see its messages above)")

    def _start_px4(self, work: Path) -> None:
        self.console = open(self.out / CONSOLE_NAME, "wb")  # noqa: SIM115 - closed in _stop
        cmd = px4run.px4_command(self.build, work, self.opts.instance)
        self.say(f"starting PX4: {' '.join(cmd)}")
        self.px4 = subprocess.Popen(cmd, cwd=work, env=px4run.px4_environment(self.airframe),
                                    stdout=self.console, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        self.say(f"PX4 started (pid {self.px4.pid})")

    # -- flying -------------------------------------------------------------------------------
    def _fly(self) -> _Outcome:
        """Fly in a thread; end at once when PX4 or the bridge exits or time is up."""
        from sitl_bridge.translation_run import translation_phase

        m = self.maneuver
        self.phase = translation_phase(self.opts, m, self.out, self.airframe.path)
        self.client = pick_client("pymavlink" if self.phase else self.opts.client,
                                  self.opts.instance, self.say)
        self.say(f"flight client: {self.client.name}; manoeuvre {m.name}: {m.description}")
        flight = FlightThread(self.client, m, self.say, self.flight_end, self.phase)
        flight.start()
        try:
            while not flight.done.wait(0.02):
                ended = self._watch(flight.connected.is_set())
                if ended is not None:
                    return ended
        finally:
            flight.stop()
        if flight.report is not None:
            return _Outcome("landed", "landed", 0, flight.report)
        if self.left() <= 0:
            phase = (flight.error or "").split(":")[0]
            return _Outcome("wall-clock limit", f"wall-clock limit (--timeout) reached in the "
                            f"phase '{phase}'", 1)
        return _Outcome("flight failed", f"flight failed: {flight.error}", 1)

    def _watch(self, connected: bool) -> _Outcome | None:
        """PX4 or the bridge gone, or the wall-clock limit reached: the outcome, else None."""
        console = self.out / CONSOLE_NAME
        if self.px4.poll() is not None:
            status = px4run.exit_status(self.px4.returncode)
            if not connected:
                return _Outcome("PX4 failed to start", f"PX4 failed to start ({status} "
                                "before its MAVLink API link came up)", 1,
                                console=console_tail(console, 8, errors=True))
            return _Outcome("PX4 died", f"PX4 died mid-flight ({status})", 1,
                            console=console_tail(console))
        if self.bridge.poll() is not None:
            return _Outcome("bridge stopped", "the bridge stopped while PX4 ran "
                            f"({px4run.exit_status(self.bridge.returncode)}; see its "
                            "messages above)", 1)
        if self.left() < -0.5:          # the flight thread did not end at its limit
            return _Outcome("wall-clock limit", "wall-clock limit (--timeout) reached", 1)
        return None

    # -- stopping -----------------------------------------------------------------------------
    def _stop(self, work: Path) -> None:
        """Close the client, stop PX4 (SIGINT: it closes its log) and the bridge, within
        what is left of the wall-clock limit."""
        if self.phase is not None and self.phase.companion is not None:
            self.phase.companion.stop()
        if self.client is not None:
            self.client.close()
        if self.px4 is not None:
            grace = max(0.5, min(10.0, self.left(self.deadline) - 1.5))
            px4run.stop_process(self.px4, "PX4", grace, progress=self.say)
        if self.console is not None:
            self.console.close()
        if self.bridge is not None:
            self._stop_bridge(work / "bridge.json")

    def _stop_bridge(self, summary: Path) -> None:
        """After PX4 disconnected the bridge closes its recording, writes its summary and
        ends: wait for the summary (not for the interpreter's exit), else stop it."""
        wait = 15.0 if self.outcome.code == 0 else 2.0
        end = time.monotonic() + max(0.5, min(wait, self.left(self.deadline) - 0.5))
        while self.bridge.poll() is None and not summary.exists() and time.monotonic() < end:
            time.sleep(0.01)
        if summary.exists() or self.bridge.poll() is not None:
            try:
                self.bridge.wait(0.2)
            except subprocess.TimeoutExpired:
                pass                  # ending: its session is over and recorded
        else:
            import signal

            px4run.stop_process(self.bridge, "bridge", 0.5, progress=self.say,
                                first=signal.SIGTERM)

    def _collect(self, work: Path) -> None:
        import json

        self.ulogs = px4run.collect_ulogs(work, self.out)
        summary = work / "bridge.json"
        self.bridge_summary = json.loads(summary.read_text()) if summary.exists() else None
        if not self.opts.keep_workdir:
            shutil.rmtree(work, ignore_errors=True)

    # -- results ------------------------------------------------------------------------------
    def _finish(self) -> RunResult:
        import json

        o = self.outcome
        if o.kind != "landed":
            self.say(o.text)
            for line in o.console:
                self.say(f"  PX4 console: {line}")
        report_dir = self._report()
        record = self._record(report_dir)
        if self.phase is not None:
            from sitl_bridge.translation_run import finish_translation

            record["translation"] = finish_translation(self.phase, self.out, self.opts,
                                                       self.say)
        path = self.out / RUN_NAME
        path.write_text(json.dumps(record, indent=2) + "\n")
        ulogs = [str(d) for _, d in self.ulogs]
        mcap = record["mcap"]
        self.say(f"ULog: {', '.join(ulogs) or 'none found'}; MCAP: {mcap or 'none written'}; "
                 f"summary {path}")
        report = o.report
        if report is not None:
            self.say(f"hover: altitude error <= {report.hover_altitude_error_max_m:.3f} m, "
                     f"horizontal drift <= {report.hover_horizontal_drift_max_m:.3f} m")
            if report.offboard_excursion_max_m is not None:
                self.say(f"offboard steps: up to {report.offboard_excursion_max_m:.2f} m "
                         f"from where they began (PX4 holds no position in attitude offboard)")
        return RunResult(o.code, o.text, record, path)

    def _record(self, report_dir: Path | None) -> dict:
        """run.json: the run's files (those that exist), the flight, the bridge's sessions."""
        o = self.outcome
        mcap = self.out / MCAP_NAME
        files = [p for p in (*(d for _, d in self.ulogs), mcap, self.out / CONSOLE_NAME,
                             self.airframe.path if self.opts.airframe is None else None,
                             report_dir / "index.html" if report_dir else None)
                 if p is not None and p.exists()]
        return {"maneuver": self.maneuver.name, "px4": str(self.build.binary),
                "airframe": str(self.airframe.path) if self.airframe else None,
                "network_namespace": os.environ.get(px4run.NETNS_ENV) == "1",
                "ulog": [str(d) for _, d in self.ulogs],
                "ulog_px4_names": [str(s.relative_to(s.parents[2])) for s, _ in self.ulogs],
                "mcap": str(mcap) if mcap.exists() else None,
                "flight": o.report.as_dict() if o.report else None,
                "bridge": self.bridge_summary,
                "report": str(report_dir / "index.html") if report_dir else None,
                "outcome": o.text, "exit_code": o.code,
                "px4_exit": (px4run.exit_status(self.px4.returncode)
                             if self.px4 is not None else None),
                "px4_console_tail": o.console,
                "files": [str(p) for p in files] + [str(self.out / RUN_NAME)],
                "wall_time_s": time.monotonic() - self.t0}

    def _report(self) -> Path | None:
        """``log report`` of PX4's ULog and our MCAP into ``report/`` after a flight (None,
        with a note, when not written: the flight's result stands either way)."""
        files = [str(d) for _, d in self.ulogs]
        mcap = self.out / MCAP_NAME
        files += [str(mcap)] if mcap.exists() else []
        if not self.opts.report or not self.ulogs:
            return None
        folder = self.out / "report"
        words = ["log", "report", *files, "--out", str(folder), "--jobs", "1"]
        left = self.left(self.deadline)
        if self.outcome.kind not in ("landed", "flight failed") or left < 1.0:
            why = "no time left" if left < 1.0 else self.outcome.kind
            self.say(f"no flight report ({why}); write it with: tiltquad-px4 {' '.join(words)}")
            return None
        self.say(f"writing the flight report to {folder}")
        try:
            r = subprocess.run([sys.executable, "-m", "tiltquad_px4", *words], timeout=left)
        except subprocess.TimeoutExpired:
            self.say("report not written: the wall-clock limit (--timeout) was reached")
            return None
        if r.returncode != 0:
            self.say(f"report not written: 'log report' exited with status {r.returncode}")
            return None
        return folder
