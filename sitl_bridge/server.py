"""The bridge: a TCP server PX4 SITL connects to, stepping our plant as PX4's simulator.

PX4 is the TCP client (PX4's SimulatorMavlink.cpp); the bridge listens on ``host:port+instance``
(127.0.0.1:4560 by default), waits for PX4's HEARTBEAT, then each sensor period steps the plant
(``substeps`` plant steps, e.g. 4 x 1 ms), sends the sensor messages of the new time and reads
PX4's answers; in lockstep it waits for PX4's actuator message whenever one is due
(:mod:`sitl_bridge.lockstep`).  Every session is recorded to MCAP, flushed as it goes and closed
on Ctrl-C, on PX4 disconnect and on errors.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sitl_bridge.config import BridgeConfig
from sitl_bridge.feed import SensorFeed
from sitl_bridge.link import (
    CMD_SET_MESSAGE_INTERVAL,
    MSG_COMMAND_LONG,
    MSG_HEARTBEAT,
    MSG_HIL_ACTUATOR_CONTROLS,
    MSG_HIL_STATE_QUATERNION,
    MavlinkLink,
)
from sitl_bridge.lockstep import LockstepPolicy, LockstepStall
from sitl_bridge.outputs import ActuatorCommands, OutputMap
from tiltquad_px4.errors import UserError

__all__ = ["RESULT_ACCEPTED", "RESULT_UNSUPPORTED", "Bridge", "PeerClosed", "Session",
           "SessionSummary"]

#: longest single blocking read in the lockstep wait (the stall timeout is checked between)
_RECV_TIMEOUT_S = 0.1
#: MAV_RESULT
RESULT_ACCEPTED = 0
RESULT_UNSUPPORTED = 3


class PeerClosed(ConnectionError):
    """PX4 closed the TCP connection."""


@dataclass
class SessionSummary:
    """How one PX4 connection went."""

    steps: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    cpu_time_s: float = 0.0        # CPU time of the bridge's thread (plant and sensors included)
    replies: int = 0
    stalls: int = 0
    first_reply_time_s: float | None = None
    end_reason: str = ""
    recording: str | None = None
    link: dict = field(default_factory=dict)
    controls: dict = field(default_factory=dict)
    final_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    final_pwm: tuple[float, ...] = ()

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time_s if self.wall_time_s > 0 else 0.0

    @property
    def cpu_us_per_step(self) -> float:
        """The bridge thread's CPU time per sensor period (who sets the pace: this vs. wall)."""
        return self.cpu_time_s / self.steps * 1e6 if self.steps else 0.0


def _default_plant(vehicle, dt: float):
    from sitl_bridge.imu_period import PeriodImuPlant

    return PeriodImuPlant(vehicle, dt=dt)


class Bridge:
    """Our plant as PX4's simulator over TCP.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle model.
    config : BridgeConfig
        Address, lockstep, rates, recording...
    output_map : OutputMap or None
        controls[] -> actuator map (None: motors on 0..n-1, servos after, modern PX4).
    progress : callable or None
        Receives one-line status messages (the CLI prints them to stderr).
    plant_factory : callable or None
        ``plant_factory(vehicle, dt)`` -> a plant with the
        :class:`tiltquad_px4.model.dynamics.Plant` interface (default: that class).
    live_port : int or None
        Serve each session's recorded channels live on a Foxglove WebSocket server at
        127.0.0.1:``live_port`` (None: no live view), with or without a recording file.
    """

    def __init__(self, vehicle, config: BridgeConfig, output_map: OutputMap | None = None, *,
                 progress: Callable[[str], None] | None = None,
                 plant_factory: Callable | None = None, live_port: int | None = None) -> None:
        self.vehicle = vehicle
        self.live_port = live_port
        self.config = config
        self.output_map = output_map or OutputMap.identity(vehicle.n_motors, vehicle.n_servos)
        self.progress = progress or (lambda msg: None)
        self.plant_factory = plant_factory or _default_plant
        self._server: socket.socket | None = None
        self.sessions: list[SessionSummary] = []
        self.plant = None

    # -- socket -------------------------------------------------------------------------------
    def listen(self) -> tuple[str, int]:
        """Bind and listen; returns the address. A port in use is a :class:`UserError`."""
        cfg = self.config
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind((cfg.host, cfg.tcp_port))
        except (OSError, UnicodeError) as exc:      # UnicodeError: not a host name (idna)
            srv.close()
            if getattr(exc, "errno", None) == errno.EADDRINUSE:
                raise UserError(
                    f"{cfg.host}:{cfg.tcp_port}: TCP port already in use (another simulator "
                    f"or bridge?); stop it or choose another --port/--instance") from exc
            why = getattr(exc, "strerror", None) or exc
            raise UserError(f"--host {cfg.host!r}: cannot listen on TCP port {cfg.tcp_port}: "
                            f"{why}") from exc
        srv.listen(1)
        self._server = srv
        return srv.getsockname()[:2]

    def close(self) -> None:
        """Stop listening."""
        if self._server is not None:
            self._server.close()
            self._server = None

    def serve(self, accept_timeout_s: float | None = None) -> list[SessionSummary]:
        """Accept PX4 connections and run a session for each.

        With ``on_disconnect="exit"`` one session is run; with ``"wait"`` the bridge waits for
        the next connection after a disconnect (until Ctrl-C or ``accept_timeout_s``).
        """
        if self._server is None:
            self.listen()
        cfg = self.config
        n = 0
        try:
            while True:
                self.progress(f"waiting for PX4 on {cfg.host}:{cfg.tcp_port} (TCP)")
                conn = self._accept(accept_timeout_s)
                if conn is None:
                    self.progress("no connection within the accept timeout")
                    break
                n += 1
                path = self._recording_path(n)
                summary = self.run_session(conn, path)
                self.sessions.append(summary)
                if cfg.on_disconnect == "exit" or summary.end_reason != "PX4 disconnected":
                    break
                self.progress("waiting for a new connection (on_disconnect=wait)")
        finally:
            self.close()
        return self.sessions

    def _accept(self, timeout_s: float | None) -> socket.socket | None:
        srv = self._server
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            wait = 0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic()))
            r, _, _ = select.select([srv], [], [], wait)
            if r:
                conn, addr = srv.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.progress(f"PX4 connected from {addr[0]}:{addr[1]}")
                return conn
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def _recording_path(self, n: int) -> str | None:
        p = self.config.record_path
        if p is None or n == 1:
            return p
        path = Path(p)
        return str(path.with_name(f"{path.stem}-{n}{path.suffix}"))

    # -- one session --------------------------------------------------------------------------
    def run_session(self, conn: socket.socket, record_path: str | None = None
                    ) -> SessionSummary:
        """Run the simulation for one PX4 connection until it ends; always closes ``conn``."""
        session = Session(self, conn, record_path)
        try:
            return session.run()
        finally:
            conn.close()


class Session:
    """One PX4 connection: the plant, the sensor feed, lockstep bookkeeping and recording.

    :meth:`Bridge.run_session` makes one per accepted connection and calls :meth:`run`.
    Each sensor period the loop steps the plant, sends the sensor messages of the new time
    (HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION) and, in lockstep, waits for PX4's
    HIL_ACTUATOR_CONTROLS whenever one is due.  Subclasses may override :meth:`_send` to
    see every message the bridge sends (the benchmarks play PX4 there).

    Parameters
    ----------
    bridge : Bridge
        The bridge (vehicle, configuration, output map, progress callback).
    conn : socket.socket
        The connected TCP socket of PX4.
    record_path : str or None
        MCAP recording of this session (None: not recorded).
    """

    def __init__(self, bridge: Bridge, conn: socket.socket, record_path: str | None) -> None:
        cfg = bridge.config
        self.bridge = bridge
        self.cfg = cfg
        self.conn = conn
        self.record_path = record_path
        v = bridge.vehicle
        self.link = MavlinkLink(peer_system_id=cfg.px4_system_id)
        self.plant = bridge.plant_factory(v, cfg.plant_dt)
        bridge.plant = self.plant
        self.feed = SensorFeed(v, cfg.home, np.random.default_rng(cfg.seed), noise=cfg.noise,
                               gps_rate_hz=cfg.gps_rate_hz, gps_fix_delay_s=cfg.gps_fix_delay_s,
                               gps_correlation_time_s=cfg.gps_correlation_time_s, gps=cfg.gps,
                               mocap=cfg.mocap_stream())
        self.actuators = ActuatorCommands(v, bridge.output_map, cfg.bad_controls)
        self.policy = LockstepPolicy(cfg.reply_period_us)
        self.pwm = self.actuators.disarmed_pwm.copy()
        self.heartbeat_seen = False
        self.step = 0
        self.t_us = 0
        self.summary = SessionSummary(recording=record_path)
        self.rec = None
        # records of the critical path (PX4's reply, the wait) are written after the next send,
        # while PX4 computes, instead of between PX4's reply and the next sensor message
        self._deferred: list[tuple[str, float, dict]] = []
        # a blocking socket whose recv gives up after _RECV_TIMEOUT_S (SO_RCVTIMEO): the
        # lockstep wait is then one system call per PX4 message
        conn.setblocking(True)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                        struct.pack("ll", 0, int(_RECV_TIMEOUT_S * 1e6)))
        self._problem_reported = False

    # -- receiving ----------------------------------------------------------------------------
    def _poll(self, timeout_s: float) -> bool:
        """Read what is there (waiting up to ``timeout_s``); handle it. False on timeout."""
        if timeout_s > 0:
            r, _, _ = select.select([self.conn], [], [], timeout_s)
            if not r:
                return False
        return self._receive(socket.MSG_DONTWAIT)

    def _wait_data(self) -> None:
        """Blocking read (at most ``_RECV_TIMEOUT_S``) in one system call, then handle it."""
        self._receive(0)

    def _receive(self, flags: int) -> bool:
        """One ``recv`` with ``flags``; handle every message in it. False if nothing came."""
        try:
            data = self.conn.recv(65536, flags)
        except (BlockingIOError, TimeoutError):
            return False
        except (ConnectionResetError, OSError) as exc:
            raise PeerClosed(str(exc)) from exc
        if not data:
            raise PeerClosed("connection closed")
        for m in self.link.feed(data):
            self._handle(m)
        return True

    def _handle(self, m) -> None:
        mid = m.get_msgId()
        if mid == MSG_HIL_ACTUATOR_CONTROLS:
            self.pwm = self.actuators.apply(m.controls, m.mode)
            self.policy.on_reply(m.time_usec)
            if self.summary.first_reply_time_s is None:
                self.summary.first_reply_time_s = m.time_usec / 1e6
                self.bridge.progress(f"first HIL_ACTUATOR_CONTROLS at simulated "
                                     f"{m.time_usec / 1e6:.3f} s: lockstep engaged"
                                     if self.cfg.lockstep else
                                     f"first HIL_ACTUATOR_CONTROLS at {m.time_usec / 1e6:.3f} s")
            c = self.actuators.counters
            if c.first_problem and not self._problem_reported:
                self._problem_reported = True
                self.bridge.progress(f"bad controls ({self.cfg.bad_controls}): "
                                     f"{c.first_problem}")
            if self.rec is not None:
                self._deferred.append(("/px4/actuator_controls", m.time_usec / 1e6,
                                       {"controls": m.controls, "mode": m.mode,
                                        "flags": m.flags}))
        elif mid == MSG_HEARTBEAT:
            self.heartbeat_seen = True
            self._send(self.link.heartbeat())
        elif mid == MSG_COMMAND_LONG:
            if m.command == CMD_SET_MESSAGE_INTERVAL:
                if int(m.param1) == MSG_HIL_STATE_QUATERNION:
                    self.feed.set_state_interval(m.param2, self.t_us)
                    self._send(self.link.command_ack(m.command, RESULT_ACCEPTED))
                else:
                    self._send(self.link.command_ack(m.command, RESULT_UNSUPPORTED))
            else:
                self._send(self.link.command_ack(m.command, RESULT_UNSUPPORTED))
        else:
            self.link.counters.unhandled += 1

    def _send(self, data: bytes) -> None:
        try:
            self.conn.sendall(data)
        except (BrokenPipeError, ConnectionResetError, OSError) as exc:
            raise PeerClosed(str(exc)) from exc

    # -- the loop -----------------------------------------------------------------------------
    def run(self) -> SessionSummary:
        s = self.summary
        wall0 = time.monotonic()
        cpu0 = time.thread_time()
        try:
            if self.record_path is not None or self.bridge.live_port is not None:
                from tiltquad_px4.recording import Recorder
                from tiltquad_px4.recording.scene import VehicleScene

                self.rec = Recorder(self.record_path, metadata=self._metadata(),
                                    scene=VehicleScene(self.bridge.vehicle),
                                    live_port=self.bridge.live_port)
                if self.rec.live_port is not None:
                    self.bridge.progress(f"live view: ws://127.0.0.1:{self.rec.live_port}")
            self._wait_heartbeat()
            self._loop(wall0)
            s.end_reason = "duration reached"
        except PeerClosed:
            s.end_reason = "PX4 disconnected"
            self.bridge.progress(f"PX4 disconnected at step {self.step} (simulated "
                                 f"{self.t_us / 1e6:.3f} s)")
        except LockstepStall as exc:
            s.end_reason = "lockstep stall"
            self.bridge.progress(str(exc))
            raise
        except KeyboardInterrupt:
            s.end_reason = "interrupted"
            raise
        except BaseException as exc:
            s.end_reason = f"error: {exc}"
            raise
        finally:
            s.wall_time_s = time.monotonic() - wall0
            s.cpu_time_s = time.thread_time() - cpu0
            s.steps = self.step
            s.sim_time_s = self.t_us / 1e6
            s.replies = self.policy.replies
            s.link = self.link.counters.as_dict()
            c = self.actuators.counters
            s.controls = {"messages": c.messages, "nan_values": c.nan_values,
                          "out_of_range_values": c.out_of_range_values,
                          "rejected_messages": c.rejected_messages}
            s.final_position = tuple(float(x) for x in self.plant.position)
            s.final_pwm = tuple(float(x) for x in self.pwm)
            if self.rec is not None:
                try:
                    self._write_deferred()
                finally:
                    self.rec.close()
                if self.record_path is not None:
                    self.bridge.progress(f"recording closed: {self.record_path}")
        return s

    def _metadata(self) -> dict:
        cfg = self.cfg
        return {"source": "sitl_bridge", "vehicle": self.bridge.vehicle.name,
                "seed": cfg.seed, "lockstep": cfg.lockstep, "sensor_rate_hz": cfg.sensor_rate_hz,
                "plant_dt": cfg.plant_dt, "gps_correlation_time_s": cfg.gps_correlation_time_s,
                "home": ",".join(f"{x:g}" for x in cfg.home.as_tuple()),
                "output_era": self.bridge.output_map.era,
                "channels": ",".join(str(c) for c in self.bridge.output_map.channels)}

    def _wait_heartbeat(self) -> None:
        deadline = time.monotonic() + self.cfg.wait_for_heartbeat_s
        while not self.heartbeat_seen:
            left = deadline - time.monotonic()
            if left <= 0:
                self.bridge.progress("no HEARTBEAT from PX4: sending sensors anyway")
                return
            self._poll(min(left, 0.05))

    def _loop(self, wall0: float) -> None:
        """Step, send, record and wait for PX4 until the duration ends (or an exception)."""
        cfg = self.cfg
        plant, feed, link, policy, rec = self.plant, self.feed, self.link, self.policy, self.rec
        n_sub, dt_us, every, lockstep = cfg.substeps, cfg.sensor_period_us, cfg.record_every, \
            cfg.lockstep
        end_us = None if cfg.duration_s is None else int(round(cfg.duration_s * 1e6))
        free_run_max_us = int(round(cfg.free_run_max_s * 1e6))
        pacer = _Pacer(cfg)
        last_progress = time.monotonic()
        nm = self.bridge.vehicle.n_motors
        while end_us is None or self.t_us < end_us:
            plant.step(self.pwm, n=n_sub)
            self.step += 1
            self.t_us = self.step * dt_us
            sample = feed.sample(plant, self.t_us)
            self._send(feed.encode(link, plant, sample))
            record = rec is not None and self.step % every == 0
            if record:
                self._record(sample, nm)
            if self._deferred:
                self._write_deferred()
            if not (lockstep and policy.started):   # in lockstep the wait below reads it
                self._poll(0.0)
            waited = 0.0
            if lockstep and not policy.started and free_run_max_us and \
                    self.t_us >= free_run_max_us:
                waited = self._wait_first_reply()
            if lockstep and policy.must_wait(self.t_us):
                waited = self._wait_reply(record)
            pacer.pace(self, policy.started)
            if record:
                self._deferred.append(("/bridge/lockstep", self.t_us / 1e6, {
                    "step": self.step, "sim_time_us": self.t_us, "wall_wait_s": waited,
                    "replies": policy.replies}))
            now = time.monotonic()
            if now - last_progress >= 5.0:
                last_progress = now
                self._report_progress(now - wall0)

    def _wait_first_reply(self) -> float:
        """Lockstep past the free-run limit: wait for PX4's first reply (stall timeout);
        returns the wall time waited."""
        cfg = self.cfg
        w0 = time.monotonic()
        while not self.policy.started:
            left = cfg.stall_timeout_s - (time.monotonic() - w0)
            if left <= 0:
                self.summary.stalls += 1
                raise LockstepStall(self.step, self.t_us, cfg.stall_timeout_s,
                                    "PX4 has not started answering (free run limit "
                                    f"{cfg.free_run_max_s:g} s)")
            self._poll(left)
        return time.monotonic() - w0

    def _wait_reply(self, record: bool) -> float:
        """Lockstep: wait for PX4's due reply; on a stall raise (``stall_action="error"``)
        or report it and free-run.  Returns the wall time waited."""
        cfg, policy = self.cfg, self.policy
        timeout = cfg.stall_timeout_s
        w0 = time.monotonic()
        while policy.must_wait(self.t_us):
            if time.monotonic() - w0 >= timeout:
                self.summary.stalls += 1
                stall = LockstepStall(self.step, self.t_us, timeout)
                if record:
                    self.rec.write("/bridge/lockstep", self.t_us / 1e6, {
                        "step": self.step, "sim_time_us": self.t_us,
                        "wall_wait_s": timeout, "replies": policy.replies})
                if cfg.stall_action == "error":
                    raise stall
                self.bridge.progress(f"{stall}; free-running until PX4 answers")
                policy.restart()
                break
            self._wait_data()
        return time.monotonic() - w0

    def _report_progress(self, elapsed_s: float) -> None:
        self.bridge.progress(
            f"simulated {self.t_us / 1e6:8.2f} s, {self.step / elapsed_s:7.0f} steps/s, "
            f"{self.policy.replies} replies, armed={self.actuators.armed}, "
            f"z={self.plant.position[2]:+.2f} m")

    def _write_deferred(self) -> None:
        write = self.rec.write
        for topic, t, values in self._deferred:
            write(topic, t, values)
        self._deferred.clear()

    def _record(self, s, nm: int) -> None:
        rec = self.rec
        plant = self.plant
        t = s.time_us / 1e6
        roll, pitch, yaw = plant.euler.tolist()
        x, y, z, vx, vy, vz = plant.state[0:6].tolist()
        p, q, r = plant.rates.tolist()
        rec.write("/truth/state", t, {
            "roll": roll, "pitch": pitch, "yaw": yaw, "x": x, "y": y, "z": z,
            "vx": vx, "vy": vy, "vz": vz, "p": p, "q": q, "r": r})
        pwm = self.pwm.tolist()
        rec.write("/actuators/pwm", t, {"motor_us": pwm[:nm], "servo_us": pwm[nm:]})
        rec.write("/sensors/imu", t, {"accel": list(s.accel), "gyro": list(s.gyro)})
        if s.mag is not None:
            rec.write("/sensors/mag", t, {"field": list(s.mag)})
        if s.pressure_pa is not None:
            rec.write("/sensors/baro", t, {"pressure_pa": s.pressure_pa,
                                           "temperature_c": s.temperature_c})
        if s.gps is not None:
            g = s.gps
            rec.write("/sensors/gps", t, {
                "lat_deg": g.latitude_deg, "lon_deg": g.longitude_deg, "alt_m": g.altitude_m,
                "vn": g.velocity_ned[0], "ve": g.velocity_ned[1], "vd": g.velocity_ned[2],
                "fix_type": 3 if s.time_us >= self.feed.gps_fix_delay_us else 0})


class _Pacer:
    """The real-time factor cap: ``speed`` (lockstep before PX4 answers: ``free_run_speed``),
    its clock restarted whenever lockstep engages or is lost."""

    def __init__(self, cfg: BridgeConfig) -> None:
        self.speed, self.free_run_speed, self.lockstep = (cfg.speed, cfg.free_run_speed,
                                                          cfg.lockstep)
        self.t0_us, self.wall0, self.started = 0, time.monotonic(), False

    def pace(self, session: Session, started: bool) -> None:
        """Wait (reading PX4's messages) until the session's simulated time is due."""
        pace = self.speed if (started or not self.lockstep) else self.free_run_speed
        if started != self.started:                  # restart the pacing clock
            self.started = started
            self.t0_us, self.wall0 = session.t_us, time.monotonic()
        elif pace > 0:
            target = self.wall0 + (session.t_us - self.t0_us) / 1e6 / pace
            while True:
                left = target - time.monotonic()
                if left <= 0:
                    break
                session._poll(left)
