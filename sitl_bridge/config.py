"""Parameters of a bridge run (dataclasses; every field has a documented meaning)."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

from tiltquad_px4.errors import UserError

__all__ = ["LISBON_LAB", "BridgeConfig", "Home", "check_number", "check_new_file"]

#: the thesis' laboratory, IST Lisbon (latitude N, longitude E, altitude m AMSL, approximate)
LISBON_LAB = (38.737, -9.139, 100.0)

#: the command-line option of each :class:`BridgeConfig` field (errors name both)
_OPTIONS = {"host": "--host", "port": "--port", "instance": "--instance",
           "sensor_rate_hz": "--rate", "plant_dt": "--plant-dt", "speed": "--speed",
           "stall_timeout_s": "--stall-timeout", "stall_action": "--stall-action",
           "on_disconnect": "--on-disconnect", "duration_s": "--duration", "seed": "--seed",
           "gps_rate_hz": "--gps-rate", "gps_correlation_time_s": "--gps-correlation-time",
           "bad_controls": "--bad-controls", "record_every": "--record-every",
           "mocap_port": "--mocap-port", "mocap_noise_m": "--mocap-noise",
           "mocap_latency_s": "--mocap-latency"}


def check_number(option: str, value: float | None, *, above: float | None = None,
                 at_least: float | None = None) -> None:
    """Refuse a non-finite ``value`` of command-line ``option`` (None passes), or one not
    ``> above`` / ``>= at_least``, with a :class:`UserError` naming the option."""
    if value is None:
        return
    if not math.isfinite(value):
        raise UserError(f"{option} {value}: not a finite number")
    if above is not None and not value > above:
        raise UserError(f"{option} {value:g}: must be > {above:g}")
    if at_least is not None and not value >= at_least:
        raise UserError(f"{option} {value:g}: must be >= {at_least:g}")


def check_new_file(option: str, path: str) -> None:
    """Refuse a file ``path`` (of command-line ``option``) that cannot be written: its folder
    missing or not writable, or ``path`` itself a folder (:class:`UserError`)."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise UserError(f"{option} {path}: is a folder, not a file")
    if not os.path.isdir(folder):
        raise UserError(f"{option} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: the folder {folder} is not writable")


#: an IPv4 address or a host name (RFC 1123 letters, digits, hyphens and dots)
_HOST = re.compile(r"[A-Za-z0-9][A-Za-z0-9.-]{0,252}")


@dataclass(frozen=True)
class Home:
    """Where the vehicle starts: geodetic origin of the NED frame."""

    latitude_deg: float = LISBON_LAB[0]
    longitude_deg: float = LISBON_LAB[1]
    altitude_m: float = LISBON_LAB[2]

    def __post_init__(self) -> None:
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise UserError(f"home latitude {self.latitude_deg} is outside -90..90 deg")
        if not -180.0 <= self.longitude_deg <= 180.0:
            raise UserError(f"home longitude {self.longitude_deg} is outside -180..180 deg")
        if not -500.0 <= self.altitude_m <= 9000.0:
            raise UserError(f"home altitude {self.altitude_m} m is outside -500..9000 m")

    @classmethod
    def parse(cls, text: str) -> Home:
        """``LAT,LON[,ALT]`` in degrees and metres (the ``--home`` option)."""
        try:
            parts = [float(p) for p in text.split(",")]
        except ValueError as exc:
            raise UserError(f"--home: expected LAT,LON[,ALT] numbers, got {text!r}") from exc
        if len(parts) not in (2, 3):
            raise UserError(f"--home: expected LAT,LON[,ALT], got {text!r}")
        try:
            return cls(*parts)
        except UserError as exc:
            raise UserError(f"--home {text}: {exc}") from None

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.latitude_deg, self.longitude_deg, self.altitude_m)


@dataclass
class BridgeConfig:
    """Everything a bridge run needs besides the vehicle.

    Parameters
    ----------
    host, port, instance : str, int, int
        TCP server address; the port is ``port + instance`` (PX4: 4560 + px4_instance).
    lockstep : bool
        Lockstep (PX4's default SITL) or free-running real time.
    sensor_rate_hz : float
        HIL_SENSOR (IMU) rate; PX4 expects 250 Hz.
    plant_dt : float
        Internal plant step [s]; the sensor period must be a whole number of plant steps.
    reply_period_us : int
        Shortest interval between PX4's actuator replies (1 / IMU_INTEG_RATE = 4000 us).
    speed : float
        Real-time factor cap: of the free-running mode, and of lockstep once PX4 answers
        (0 = as fast as possible: PX4 sets the pace).
    free_run_speed : float
        Real-time factor of lockstep's free run before PX4's first reply (PX4 needs about
        1 s of simulated sensors before it answers; running far ahead of its start-up would
        hand it a backlog).  0 = unpaced.
    free_run_max_s : float
        Longest lockstep free run: past this simulated time without PX4's first reply the
        bridge waits for it (up to the stall timeout).  Real PX4 first answers after about
        1 s (v1.13: 0.5 s); the bound keeps the bridge from running far ahead of PX4, so the
        run does not depend on how fast PX4 starts (lockstep determinism).  0 = no bound.
    stall_timeout_s : float
        Wall time to wait for a due actuator message before a lockstep stall is reported.
    stall_action : {"error", "continue"}
        On a stall: stop the run with an error, or report it and go on free-running.
    on_disconnect : {"exit", "wait"}
        When PX4 disconnects: end the run, or close the recording and wait for a new connection.
    duration_s : float or None
        Stop after this much simulated time (None: run until PX4 disconnects / Ctrl-C).
    seed : int
        Seed of the sensor noise.
    noise : bool
        Sensor noise on (PX4 flags perfectly constant sensors as stale: keep it on).
    gps_rate_hz, gps_fix_delay_s : float
        HIL_GPS rate (default: the vehicle's GPS rate) and the time to the first 3D fix.
    gps_correlation_time_s : float
        Correlation time of the HIL_GPS position error, a Gauss-Markov process with the
        vehicle's ``position_noise`` as its standard deviation (default 30 s, as jMAVSim's GPS:
        a real receiver's error wanders slowly; PX4 v1.17 corrects its home altitude against
        the GPS altitude after take-off and moved home by 1.7 m with white noise). 0 gives
        white noise, the simulator's model (its altitude estimator is designed for it).
    home : Home
        Geodetic origin (default: the thesis' lab in Lisbon).
    peer_system_id : int or None
        PX4's MAV_SYS_ID (default instance + 1); messages from other systems are ignored.
    wait_for_heartbeat_s : float
        How long to wait for PX4's first HEARTBEAT before sending sensors anyway.
    bad_controls : {"clamp", "reject"}
        What to do with NaN or out-of-range controls.
    record_path : str or None
        MCAP recording path (None: no recording).
    record_every : int
        Record the state/sensor channels every n-th step (PX4 replies are all recorded).
    gps : bool
        False: no HIL_GPS (``--no-gps``, flights on motion capture).
    mocap_port : int or None
        Send the simulated motion-capture pose stream to UDP 127.0.0.1:port (None: off).
    mocap_noise_m, mocap_latency_s : float
        Its position noise (m, 1 sigma; attitude noise / 1 m in rad) and latency (s).
    """

    host: str = "127.0.0.1"
    port: int = 4560
    instance: int = 0
    lockstep: bool = True
    sensor_rate_hz: float = 250.0
    plant_dt: float = 0.001
    reply_period_us: int = 4000
    speed: float = 1.0
    free_run_speed: float = 1.0
    free_run_max_s: float = 2.0
    stall_timeout_s: float = 10.0
    stall_action: str = "error"
    on_disconnect: str = "exit"
    duration_s: float | None = None
    seed: int = 0
    noise: bool = True
    gps_rate_hz: float | None = None
    gps_fix_delay_s: float = 0.5
    gps_correlation_time_s: float = 30.0
    home: Home = field(default_factory=Home)
    peer_system_id: int | None = None
    wait_for_heartbeat_s: float = 2.0
    bad_controls: str = "clamp"
    record_path: str | None = None
    record_every: int = 1
    gps: bool = True
    mocap_port: int | None = None
    mocap_noise_m: float = 0.002
    mocap_latency_s: float = 0.01

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            option = _OPTIONS.get(name)
            if option is None:
                raise UserError(f"bridge option {name}: {why}")
            same = option.lstrip("-").replace("-", "_") == name
            raise UserError(f"{option}: {why}" if same else f"{option} ({name}): {why}")

        for name in ("sensor_rate_hz", "plant_dt", "speed", "free_run_speed", "free_run_max_s",
                     "stall_timeout_s", "gps_correlation_time_s", "gps_fix_delay_s"):
            if not math.isfinite(getattr(self, name)):
                bad(name, f"{getattr(self, name)} is not a finite number")
        for name in ("duration_s", "gps_rate_hz"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                bad(name, f"{value} is not a finite number > 0")
        if not _HOST.fullmatch(self.host):
            bad("host", f"{self.host!r} is not an IPv4 address or host name (e.g. 127.0.0.1)")
        if not 0 <= self.seed <= 2**32 - 1:
            bad("seed", f"{self.seed} is outside 0..{2**32 - 1}")
        if not 0 <= self.instance <= 100:
            bad("instance", f"{self.instance} is outside 0..100")
        if self.port == 0:
            pass                                  # any free port (tests); see Bridge.listen()
        elif not 1 <= self.port + self.instance <= 65535:
            bad("port", f"{self.port} + instance {self.instance} is not a TCP port")
        if self.sensor_rate_hz <= 0:
            bad("sensor_rate_hz", "must be > 0")
        if self.plant_dt <= 0:
            bad("plant_dt", "must be > 0")
        n = self.sensor_period_s / self.plant_dt
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            bad("sensor_rate_hz", f"sensor period {self.sensor_period_s * 1e3:g} ms is not a "
                f"whole number of plant steps of {self.plant_dt * 1e3:g} ms (--plant-dt)")
        if abs(self.sensor_period_s * 1e6 - round(self.sensor_period_s * 1e6)) > 1e-6:
            bad("sensor_rate_hz", "sensor period must be a whole number of microseconds")
        if self.speed < 0:
            bad("speed", "must be >= 0")
        if self.free_run_speed < 0:
            bad("free_run_speed", "must be >= 0")
        if self.free_run_max_s < 0:
            bad("free_run_max_s", "must be >= 0")
        if self.stall_timeout_s <= 0:
            bad("stall_timeout_s", "must be > 0")
        if self.stall_action not in ("error", "continue"):
            bad("stall_action", "must be 'error' or 'continue'")
        if self.on_disconnect not in ("exit", "wait"):
            bad("on_disconnect", "must be 'exit' or 'wait'")
        if self.bad_controls not in ("clamp", "reject"):
            bad("bad_controls", "must be 'clamp' or 'reject'")
        if self.record_every < 1:
            bad("record_every", "must be >= 1")
        if not self.gps_correlation_time_s >= 0:
            bad("gps_correlation_time_s", "must be >= 0 (0: white noise)")
        if self.mocap_port is not None and not 1 <= self.mocap_port <= 65535:
            bad("mocap_port", f"{self.mocap_port} is not a UDP port (1..65535)")
        for name in ("mocap_noise_m", "mocap_latency_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                bad(name, f"{getattr(self, name)} is not a finite number >= 0")

    def mocap_stream(self):
        """The simulated motion-capture stream of ``--mocap-port`` (None: off)."""
        if self.mocap_port is None:
            return None
        import numpy as np

        from sitl_bridge.mocap_stream import MocapStream

        return MocapStream(self.mocap_port, np.random.default_rng([self.seed, 1]),
                           noise_m=self.mocap_noise_m, latency_s=self.mocap_latency_s)

    @property
    def sensor_period_s(self) -> float:
        return 1.0 / self.sensor_rate_hz

    @property
    def sensor_period_us(self) -> int:
        return int(round(1e6 / self.sensor_rate_hz))

    @property
    def substeps(self) -> int:
        """Plant steps per sensor period."""
        return int(round(self.sensor_period_s / self.plant_dt))

    @property
    def tcp_port(self) -> int:
        return 0 if self.port == 0 else self.port + self.instance

    @property
    def px4_system_id(self) -> int:
        return self.peer_system_id if self.peer_system_id is not None else self.instance + 1
