"""``tiltquad-px4 companion``'s loop: PX4's link, the safety state machine, the lateral law,
the set-point source and the log, at a fixed rate."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tiltquad_px4.companion.connection import Endpoint
from tiltquad_px4.companion.lateral import LateralLaw, LateralOutput, ServoForceMap, Setpoint
from tiltquad_px4.companion.px4_link import Estimate, Px4Link, Px4Tracker
from tiltquad_px4.companion.safety import STATES, Safety
from tiltquad_px4.companion.servo_map import actuator_set_value
from tiltquad_px4.companion.setpoints import ForwardedSource, Origin
from tiltquad_px4.errors import UserError

__all__ = ["CompanionConfig", "CompanionResult", "run_companion"]


@dataclass(frozen=True)
class CompanionConfig:
    """Options of one companion run (see ``tiltquad-px4 companion --help``)."""

    connect: Endpoint
    rate_hz: float = 50.0
    max_lateral_force: float = 0.0
    duration_s: float | None = None
    engage: bool = False
    record_path: str | None = None
    gcs: Endpoint | None = None
    mocap: str | None = None
    px4_servos: tuple[str, ...] = ()    #: servos PX4 keeps (--px4-servos)


@dataclass
class CompanionResult:
    """What a run did."""

    cycles: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    send_s: float = 0.0          #: wall time in the link's sends
    active_cycles: int = 0
    servo_limited_cycles: int = 0
    states: list[str] = field(default_factory=list)
    actuator_acks: int = 0
    warm_cycles: int = 0         #: cycles of the first second (one-time imports, connection)
    warm_cpu_s: float = 0.0      #: process CPU time they took

    @property
    def rate_hz(self) -> float:
        """Cycles per wall second."""
        return self.cycles / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def cpu_per_cycle_s(self) -> float:
        """Process CPU time per cycle after the first second (the loop's steady cost), s;
        over the whole run when it was shorter."""
        n = self.cycles - self.warm_cycles
        if self.warm_cycles and n > 0:
            return (self.cpu_s - self.warm_cpu_s) / n
        return self.cpu_s / self.cycles if self.cycles else 0.0


class _Loop:
    """The state of one run between cycles."""

    def __init__(self, vehicle, cfg: CompanionConfig, source, say: Callable[[str], None],
                 recorder) -> None:
        self.cfg, self.source, self.say, self.rec = cfg, source, say, recorder
        self.law = LateralLaw(vehicle, cfg.max_lateral_force, servo_map=ServoForceMap.of(
            vehicle, px4_servos=cfg.px4_servos) if cfg.px4_servos else None)
        self.trim = [actuator_set_value(s, 0.0) for s in vehicle.servos]
        self.link = Px4Link(cfg.connect)
        self.link.target = (0, 0)                 # until PX4 is heard
        self.gcs = Px4Link(cfg.gcs) if cfg.gcs is not None else None
        self.tracker = Px4Tracker()
        self.safety = Safety(engage=cfg.engage)
        self.origin: Origin | None = None
        self.t_active = 0.0
        self.step_index = -1
        self.next_heartbeat = 0.0
        self.result = CompanionResult()

    def receive(self, now: float) -> None:
        forwarded = isinstance(self.source, ForwardedSource)
        for link in (self.link, self.gcs):
            if link is None:
                continue
            for m in link.receive():
                if link is self.link:
                    self.tracker.on_message(m, now)
                if forwarded and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    self.source.on_message(m)
        tr = self.tracker
        if tr.system is not None and self.link.target != (tr.system, tr.component):
            self.link.target = (tr.system, tr.component)
            self.link.request_streams(self.cfg.rate_hz)   # PX4 found: the estimate's rate

    def cycle(self, now: float, t_rel: float) -> bool:
        """One cycle; False once stopped."""
        self.receive(now)
        tr, res = self.tracker, self.result
        act = self.safety.update(now, tr.status(now))
        if not res.states or res.states[-1] != act.state:
            res.states.append(act.state)
            self.say(f"companion: {act.state} (PX4 {'armed' if tr.armed else 'disarmed'}, "
                     f"{'OFFBOARD' if tr.offboard else 'not OFFBOARD'})")
        if act.state == "stopped":
            return False
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            self.link.heartbeat()
        e = tr.estimate
        out = sp = None
        if act.run_law:
            if self.origin is None:
                self.origin, self.t_active, self.step_index = \
                    Origin(e.x, e.y, e.z, e.yaw), now, -1
                self.law.reset()
            sp = self.source.setpoint(now - self.t_active, self.origin)
            self._announce_step(now)
            out = self.law.update(np.array([e.x, e.y, e.z]), np.array([e.vx, e.vy, e.vz]),
                                  e.yaw, sp, 1.0 / self.cfg.rate_hz)
            self.link.setpoint(sp.z, sp.yaw, float(out.core_accel[0]), float(out.core_accel[1]))
            self.link.actuators(out.servo_values.tolist())
            res.active_cycles += 1
            res.servo_limited_cycles += int(out.servo_limited)
        else:
            # a new engagement (PX4 left OFFBOARD or disarmed) starts the set-points again;
            # a gap in PX4's telemetry only pauses them (trim meanwhile, same origin)
            if self.origin is not None and not (tr.armed and tr.offboard):
                self.origin = None
                self.law.reset()
            if act.stream_setpoints:
                self.link.setpoint(e.z, e.yaw, 0.0, 0.0)
            if act.send_trim:
                self.link.actuators(self.trim)
            if act.request_offboard:
                self.say("companion: asking PX4 for OFFBOARD")
                self.link.request_offboard()
        if self.rec is not None:
            self._record(t_rel, act.state, e, sp, out)
        return True

    def _announce_step(self, now: float) -> None:
        steps = getattr(self.source, "step_at", None)
        if steps is None:
            return
        i, step = steps(now - self.t_active)
        if i != self.step_index:
            self.step_index = i
            self.say(f"companion: step {i + 1}/{len(self.source.steps)}: {step.label}")

    def _record(self, t: float, state: str, e: Estimate, sp: Setpoint | None,
                out: LateralOutput | None) -> None:
        rec, tr = self.rec, self.tracker
        rec.write("/companion/state", t, {"state": STATES.index(state), "armed": int(tr.armed),
                                          "offboard": int(tr.offboard),
                                          "airborne": int(tr.airborne)})
        if math.isfinite(e.x) and math.isfinite(e.yaw):
            rec.write("/estimate/state", t, {k: getattr(e, k) for k in (
                "roll", "pitch", "yaw", "x", "y", "z", "vx", "vy", "vz")})
        if sp is None or out is None:
            return
        rec.write("/reference", t, {"x": sp.x, "y": sp.y, "z": sp.z, "yaw": sp.yaw})
        a, f, fs, c = out.accel_demand, out.force_body, out.servo_force_body, out.core_accel
        rec.write("/companion/lateral", t, {
            "ax_demand": a[0], "ay_demand": a[1], "fx_demand": f[0], "fy_demand": f[1],
            "fx_servo": fs[0], "fy_servo": fs[1], "ax_core": c[0], "ay_core": c[1],
            "blend": out.blend, "demand_limited": int(out.demand_limited),
            "servo_limited": int(out.servo_limited)})
        rec.write("/companion/servos", t, {"angle": out.servo_angles.tolist(),
                                           "value": out.servo_values.tolist()})

    def close(self) -> None:
        self.result.actuator_acks = self.tracker.acks
        self.result.send_s = self.link.send_s
        for link in (self.link, self.gcs):
            if link is not None:
                link.close()


def run_companion(vehicle, cfg: CompanionConfig, source, stop: threading.Event,
                  say: Callable[[str], None] = lambda text: None) -> CompanionResult:
    """Run until ``stop`` is set or ``cfg.duration_s`` passed, then trim and return.

    ``source`` is a set-point source of :mod:`tiltquad_px4.companion.setpoints`.
    """
    recorder = forwarder = None
    if cfg.mocap is not None:
        try:
            from tiltquad_px4.companion.mocap import MocapForwarder, open_pose_source
        except ImportError:
            raise UserError(f"--mocap {cfg.mocap}: motion capture is not part of this "
                            "installation") from None

        pose_source = open_pose_source(cfg.mocap)
    if cfg.record_path is not None:
        from tiltquad_px4.companion.record import COMPANION_CHANNELS
        from tiltquad_px4.recording.writer import Recorder

        try:
            with open(cfg.record_path, "wb") as fh:
                fh.write(b"\x89MCAP0\r\n")           # a file that takes writes
            recorder = Recorder(cfg.record_path, metadata={
                "vehicle": vehicle.name, "program": "companion", "source": source.name,
                "rate_hz": cfg.rate_hz, "max_lateral_force_n": cfg.max_lateral_force},
                extra_channels=COMPANION_CHANNELS)
        except (OSError, RuntimeError) as exc:
            raise UserError(f"--record {cfg.record_path}: cannot write it "
                            f"({getattr(exc, 'strerror', None) or exc})") from None
    loop = _Loop(vehicle, cfg, source, say, recorder)
    if cfg.mocap is not None:
        forwarder = MocapForwarder(pose_source, loop.link.odometry)
        forwarder.start()
    period = 1.0 / cfg.rate_hz
    start = time.monotonic()
    cpu0, deadline = time.process_time(), start
    try:
        while True:
            now = time.monotonic()
            if stop.is_set() or (cfg.duration_s is not None and now - start >= cfg.duration_s):
                loop.safety.stop()
            if not loop.cycle(now, now - start):
                break
            loop.result.cycles += 1
            if loop.result.cycles == round(cfg.rate_hz):      # one second in
                loop.result.warm_cycles = loop.result.cycles
                loop.result.warm_cpu_s = time.process_time() - cpu0
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                stop.wait(delay) if not loop.safety.stop_requested else time.sleep(delay)
            else:
                deadline = time.monotonic()          # late: do not try to catch up
    finally:
        loop.result.wall_s = time.monotonic() - start
        loop.result.cpu_s = time.process_time() - cpu0
        if forwarder is not None:
            forwarder.stop()
        loop.close()
        if recorder is not None:
            recorder.close()
    return loop.result
