"""Built-in missions of the stand-in, timed on simulated time (deterministic) -- TEST STAND-IN.

``hover``: arm when ready, take off to 2 m, hold 10 s, land.
``takeoff-hold``: arm, take off to 2 m and hover until the simulator stops (a companion
takes over from there).
``yaw``: as hover, then the thesis' flight-test yaw manoeuvre (section 5.3) in hold: yaw +90 deg
and back, then a full turn in four quick 90 deg steps, hold, land.
"""

from __future__ import annotations

import math


class Mission:
    def __init__(self, name: str, autopilot) -> None:
        if name not in ("hover", "yaw", "takeoff-hold"):
            raise SystemExit(f"unknown mission {name!r} (hover, yaw, takeoff-hold)")
        self.name = name
        self.ap = autopilot
        self.phase = "wait-ready"
        self.t_phase = 0.0
        self.done = False
        self.hover_start: float | None = None
        self.steps: list[tuple[float, float]] = []     # (duration, yaw offset deg)
        if name == "yaw":
            self.steps = [(4.0, 90.0), (4.0, 0.0), (1.5, 90.0), (1.5, 180.0), (1.5, 270.0),
                          (1.5, 360.0), (3.0, 360.0)]
        self.yaw0 = 0.0

    def _next(self, phase: str, t: float) -> None:
        self.phase = phase
        self.t_phase = t

    def tick(self, t: float) -> None:
        ap = self.ap
        dt = t - self.t_phase
        if self.phase == "wait-ready":
            if ap.ready():
                self._next("arm", t)
        elif self.phase == "arm":
            if ap.arm(True):
                self._next("takeoff", t)
        elif self.phase == "takeoff":
            if dt > 0.5 and ap.mode == "hold" and not ap.landed and ap.takeoff_alt:
                self._next("hover", t)
                self.hover_start = t
                self.yaw0 = ap.yaw_sp
            elif dt > 0.5 and ap.takeoff_alt is None:
                ap.takeoff(ap.home_lla[2] + 2.0)
        elif self.phase == "hover":
            if self.name == "takeoff-hold":
                return                       # hovers until the simulator stops
            if dt >= 10.0:
                self._next("steps", t)
                self.step_index = 0
        elif self.phase == "steps":
            if self.step_index >= len(self.steps):
                ap.land()
                self._next("land", t)
                return
            dur, off = self.steps[self.step_index]
            ap.yaw_sp = self.yaw0 + math.radians(off)
            ap.yaw_sp = (ap.yaw_sp + math.pi) % (2 * math.pi) - math.pi
            if dt >= dur:
                self.step_index += 1
                self.t_phase = t
        elif self.phase == "land":
            if not ap.armed:
                self.done = True
                self._next("done", t)
