"""The level-translation phase of ``sitl run``: position steps flown by PX4 alone or by the
companion beside it.

Classic (no companion): the script streams SET_POSITION_TARGET_LOCAL_NED (position and yaw,
``MAV_FRAME_LOCAL_NED``) in OFFBOARD; PX4's position controller tilts the core to move.

Companion: the script starts ``tiltquad-px4 companion --maneuver level-translation --engage``
(:class:`CompanionProcess`), which switches PX4 to OFFBOARD itself and flies the same steps
with the tilt servos; the script only watches, and may SIGKILL the companion or take PX4 out
of OFFBOARD at a given time after it engaged (the safety cases). Either way every telemetry
sample of the phase and the step times are kept in :class:`TranslationLog` for the report
(:mod:`sitl_bridge.translation_report`).
"""

from __future__ import annotations

import math
import signal
import subprocess
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from sitl_bridge.flight import FlightError
from sitl_bridge.maneuvers import TranslationStep

__all__ = ["COMPANION_ENGAGE_S", "CompanionProcess", "POSITION_YAW_MASK", "TranslationLog",
           "TranslationPhase", "companion_link_url"]

#: SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw only (velocity, acceleration
#: and yaw rate ignored: bits 3-8 and 11)
POSITION_YAW_MASK = 0b100111111000
#: simulated seconds the companion has to switch PX4 to OFFBOARD once started
COMPANION_ENGAGE_S = 30.0
#: simulated seconds watched after a kill or after leaving OFFBOARD
OBSERVE_S = 12.0
MAV_FRAME_LOCAL_NED = 1


def companion_link_url(instance: int) -> str:
    """The companion's link to PX4 SITL instance ``instance``: PX4's GCS link
    (``px4-rc.mavlink``: PX4 on UDP 18570+i, 4 MB/s), which sends to 127.0.0.1:14550 until
    it hears from someone else (``mavlink_main.cpp``, ``init_udp``). Every instance sends
    there: a companion run wants the private network namespace."""
    del instance                        # the same port for every instance
    return "udpin://127.0.0.1:14550"


@dataclass
class TranslationLog:
    """What the phase flew: the origin (PX4's local frame), the steps' absolute targets and
    times, the telemetry samples and the events (simulated seconds)."""

    mode: str  #: "classic" or "companion"
    origin: dict = field(default_factory=dict)
    steps: list[dict] = field(default_factory=list)
    samples: list[list[float]] = field(default_factory=list)  #: t, n, e, d, roll, pitch, yaw
    events: dict = field(default_factory=dict)

    def write(self, path: Path) -> None:
        """As JSON (``translation-log.json`` of the run)."""
        import json

        path.write_text(json.dumps(asdict(self)) + "\n")


@dataclass
class CompanionProcess:
    """How to start the companion beside PX4 (``python -m tiltquad_px4 companion``)."""

    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None

    def start(self) -> None:
        log = open(self.log_path, "wb")  # noqa: SIM115 - the child keeps it
        self.proc = subprocess.Popen(self.argv, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        log.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, wait_s: float = 5.0) -> int | None:
        """SIGTERM (the companion sends the trim and exits), then SIGKILL."""
        if self.proc is None:
            return None
        self.signal(signal.SIGTERM)
        try:
            return self.proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def tail(self, n: int = 4) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(lines[-n:])


class TranslationPhase:
    """The phase :func:`sitl_bridge.flight.fly` flies in place of the attitude steps.

    Parameters
    ----------
    steps : tuple of TranslationStep
        Targets relative to where the phase begins (north, east, yaw).
    companion : CompanionProcess, optional
        Start it and let it fly the steps (None: PX4 alone, position set-points).
    kill_after_s, leave_after_s : float, optional
        Simulated seconds after the companion engaged OFFBOARD at which it is SIGKILLed, or
        PX4 is switched to Hold by the script.
    """

    def __init__(self, steps: tuple[TranslationStep, ...], companion: CompanionProcess | None
                 = None, kill_after_s: float | None = None,
                 leave_after_s: float | None = None) -> None:
        self.steps, self.companion = steps, companion
        self.kill_after_s, self.leave_after_s = kill_after_s, leave_after_s
        self.log = TranslationLog("companion" if companion else "classic")

    def __call__(self, w, rep, say: Callable[[str], None]) -> None:
        s = w.client.state
        self.log.origin = {"t": s.sim_time_s, "north": s.north_m, "east": s.east_m,
                           "down": s.down_m, "yaw": s.yaw}
        if not w.client.set_param_int("COM_RCL_EXCEPT", 4):
            say("note: COM_RCL_EXCEPT not confirmed (PX4 may refuse OFFBOARD without RC)")
        if self.companion is None:
            self._classic(w, say)
        else:
            self._with_companion(w, say)
        rep.phases["translation_done"] = s.sim_time_s

    # -- helpers --------------------------------------------------------------------------
    def _sample(self, s) -> None:
        row = [s.sim_time_s, s.north_m, s.east_m, s.down_m, s.roll, s.pitch, s.yaw]
        if not self.log.samples or row[0] > self.log.samples[-1][0]:
            self.log.samples.append(row)

    def _targets(self, t0: float) -> list[dict]:
        o = self.log.origin
        out, t = [], t0
        for k, st in enumerate(self.steps):
            yaw = (o["yaw"] + math.radians(st.yaw_deg) + math.pi) % (2 * math.pi) - math.pi
            out.append({"step": k, "t_start": t, "t_end": t + st.duration_s,
                        "north": o["north"] + st.north_m, "east": o["east"] + st.east_m,
                        "down": o["down"], "yaw": yaw})
            t += st.duration_s
        return out

    def _send(self, client, target: dict) -> None:
        client.conn.mav.set_position_target_local_ned_send(
            int(client.state.sim_time_s * 1000), client.system_id, 1, MAV_FRAME_LOCAL_NED,
            POSITION_YAW_MASK, target["north"], target["east"], target["down"], 0, 0, 0,
            0, 0, 0, target["yaw"], 0)

    # -- classic --------------------------------------------------------------------------
    def _classic(self, w, say) -> None:
        client, s = w.client, w.client.state
        hold = {"north": s.north_m, "east": s.east_m, "down": s.down_m, "yaw": s.yaw}
        for _ in range(10):                   # PX4 needs set-points before OFFBOARD
            self._send(client, hold)
            w.pump("position set-points")
        if not client.start_offboard():
            raise FlightError(f"OFFBOARD refused: {'; '.join(s.messages[-3:])}")
        self.log.events["offboard"] = s.sim_time_s
        say("offboard position steps (PX4 alone)")
        self.log.steps = self._targets(s.sim_time_s)
        for target in self.log.steps:
            target["t_start"] = s.sim_time_s
            while s.sim_time_s - target["t_start"] < target["t_end"] - target["t_start"]:
                self._send(client, target)
                w.pump("translation")
                self._sample(s)
            target["t_end"] = s.sim_time_s
        if not client.stop_offboard():
            raise FlightError("leaving OFFBOARD refused")
        self.log.events["offboard_done"] = s.sim_time_s

    # -- with the companion ---------------------------------------------------------------
    def _with_companion(self, w, say) -> None:
        s, comp, ev = w.client.state, self.companion, self.log.events
        comp.start()
        ev["companion_started"] = s.sim_time_s
        say(f"companion started (pid {comp.proc.pid}); waiting for it to engage OFFBOARD")
        w.wait(lambda: s.mode == "offboard" or not comp.alive(), COMPANION_ENGAGE_S,
               "companion engaging OFFBOARD")
        if s.mode != "offboard":
            raise FlightError(f"the companion exited without engaging OFFBOARD "
                              f"(exit {comp.proc.returncode}): {comp.tail()}")
        t0 = ev["engaged"] = s.sim_time_s
        self.log.steps = self._targets(t0)
        end = self.log.steps[-1]["t_end"] + 2.0
        say("the companion flies the steps")
        while s.sim_time_s < end:
            w.pump("companion translation")
            self._sample(s)
            t = s.sim_time_s - t0
            if self.kill_after_s is not None and "killed" not in ev and t >= self.kill_after_s:
                comp.signal(signal.SIGKILL)
                ev["killed"] = s.sim_time_s
                end = min(end, s.sim_time_s + OBSERVE_S)
                say(f"companion SIGKILLed at {t:.1f} s after it engaged")
            if self.leave_after_s is not None and "left_offboard" not in ev \
                    and t >= self.leave_after_s:
                if not w.client.stop_offboard():
                    raise FlightError("leaving OFFBOARD refused")
                ev["left_offboard"] = s.sim_time_s
                end = min(end, s.sim_time_s + OBSERVE_S)
                say(f"PX4 switched to Hold at {t:.1f} s after the companion engaged")
            if s.mode != "offboard" and "mode_lost" not in ev:
                ev["mode_lost"] = s.sim_time_s
        ev["companion_exit"] = comp.stop()
        ev["companion_log_tail"] = comp.tail()
        if s.mode == "offboard" and not w.client.stop_offboard():
            raise FlightError("leaving OFFBOARD refused")
        ev["offboard_done"] = s.sim_time_s
