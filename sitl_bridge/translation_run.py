"""``sitl run --maneuver level-translation``: the classic flight and the companion flight,
each a whole ``sitl run`` in its own folder, and the page that puts them side by side.

``DIR/classic/`` is PX4 alone (the control-allocation airframe, position set-points);
``DIR/companion/`` is the companion-tilts airframe with ``tiltquad-px4 companion`` beside PX4
on PX4's GCS link (:func:`sitl_bridge.translation.companion_link_url`). ``DIR/translation.json``
and ``DIR/translation.html`` compare them (:mod:`sitl_bridge.translation_report`).
``--companion`` flies the companion flight alone into DIR, ``--no-companion`` the classic one.
A companion flight runs in real time (``--speed 1`` unless given): the companion keeps time
by its own clock.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from tiltquad_px4.errors import UserError

__all__ = ["COMPANION_MANEUVER", "check_companion_options", "finish_translation",
           "px4_servo_names", "real_time_for_companion", "run_level_translation",
           "translation_phase"]

#: the manoeuvre the companion flies (its own table of the same steps)
COMPANION_MANEUVER = "level-translation"
#: seconds the companion may run beyond the steps (engaging, settling)
COMPANION_SLACK_S = 60.0


def check_companion_options(opts) -> None:
    """--companion / --no-companion / --kill-companion-at / --leave-offboard-at make sense
    together (:class:`UserError` naming the option)."""
    if opts.companion and opts.maneuver != COMPANION_MANEUVER:
        raise UserError(f"--companion: the companion flies --maneuver {COMPANION_MANEUVER} "
                        f"only, not {opts.maneuver}")
    if opts.companion and opts.classic_only:
        raise UserError("--companion and --no-companion exclude each other")
    for option, value in (("--kill-companion-at", opts.kill_companion_s),
                          ("--leave-offboard-at", opts.leave_offboard_s)):
        if value is None:
            continue
        if not opts.companion:
            raise UserError(f"{option}: only with --companion")
        if not value > 0 or value != value:
            raise UserError(f"{option}: a time in s after the companion engaged, > 0; "
                            f"got {value}")


def real_time_for_companion(opts):
    """The options with ``--speed 1`` for a companion flight that gave none: the companion
    keeps time by its own clock (as on a vehicle), so the simulation must run in real time."""
    return replace(opts, speed=1.0) if opts.companion and opts.speed == 0 else opts


def px4_servo_names(airframe: Path, vehicle: str) -> list[str]:
    """The vehicle's servos that ``airframe`` gives Servo functions (201 + k = servo k): PX4
    keeps them, the companion leaves them alone (``--px4-servos``)."""
    import re

    from sitl_bridge.outputs import FUNC_SERVO1, read_airframe
    from tiltquad_px4.model.vehicle import load_vehicle

    servos = [s.name for s in load_vehicle(vehicle).servos]
    funcs = re.findall(r"(?m)^\s*param\s+set(?:-default)?\s+PWM_MAIN_FUNC\d+\s+(\d+)",
                       read_airframe(airframe))
    return [servos[int(f) - FUNC_SERVO1] for f in funcs
            if 0 <= int(f) - FUNC_SERVO1 < len(servos)]


def translation_phase(opts, maneuver, out: Path, airframe: Path | None = None):
    """The :class:`~sitl_bridge.translation.TranslationPhase` of ``maneuver`` (None when it
    has no position steps); the companion leaves the servos ``airframe`` gives PX4."""
    if not maneuver.translation:
        return None
    from sitl_bridge.translation import CompanionProcess, TranslationPhase, companion_link_url

    companion = None
    if opts.companion:
        total = sum(s.duration_s for s in maneuver.translation) + COMPANION_SLACK_S
        argv = [sys.executable, "-m", "tiltquad_px4", "companion",
                "--connect", companion_link_url(opts.instance), "--vehicle", opts.vehicle,
                "--maneuver", COMPANION_MANEUVER, "--engage",
                "--record", str(out / "companion.mcap"), "--duration", repr(total)]
        keep = px4_servo_names(airframe, opts.vehicle) if airframe is not None else []
        argv += ["--px4-servos", ",".join(keep)] if keep else []
        companion = CompanionProcess(argv, out / "companion.log")
    phase = TranslationPhase(maneuver.translation, companion, opts.kill_companion_s,
                             opts.leave_offboard_s)
    if companion is not None:
        from tiltquad_px4.model.vehicle import load_vehicle

        phase.log.events["companion_servos"] = [s.name for s in load_vehicle(opts.vehicle).servos
                                                if s.name not in keep]
    return phase


def finish_translation(phase, out: Path, opts, say: Callable[[str], None]) -> dict | None:
    """After the flight: ``translation-log.json`` and the flight's figures
    (``translation.json``, ``translation.html``); returns the figures' summary."""
    from sitl_bridge.translation_report import flight_figures, write_comparison
    from tiltquad_px4.model.vehicle import load_vehicle

    comp = out / "companion.mcap"
    if phase.companion is not None and comp.exists() and "engaged" in phase.log.events:
        import numpy as np

        from sitl_bridge.translation_report import companion_steps

        steps = companion_steps(comp, phase.log.events["engaged"],
                                np.array(phase.log.samples, float))
        if steps:                       # what the companion commanded, not the plan
            phase.log.steps = steps
            phase.log.events["steps_from"] = comp.name
    phase.log.write(out / "translation-log.json")
    mcap = out / "bridge.mcap"
    if not phase.log.steps or not mcap.exists():
        return None
    ff = flight_figures(mcap, json.loads((out / "translation-log.json").read_text()),
                        load_vehicle(opts.vehicle))
    write_comparison({phase.log.mode: ff}, out)
    s = ff.summary
    say(f"{phase.log.mode}: core max |roll| {s.get('max_abs_roll_deg', float('nan')):.2f} "
        f"deg, |pitch| {s.get('max_abs_pitch_deg', float('nan')):.2f} deg, slowest settling "
        f"{s.get('settling_time_max_s')} s, altitude error <= "
        f"{s.get('altitude_error_max_m', float('nan')):.3f} m")
    if ff.safety:
        f = ff.safety
        say(f"after {f['event']}: within {f['max_distance_m']:.2f} m, tilt <= "
            f"{f['max_tilt_deg']:.1f} deg, servos {f['servo_us_at_event']} -> "
            f"{f['servo_us_end_of_watch']} us")
    return {"summary": s, "safety": ff.safety, "file": str(out / "translation.json")}


def run_level_translation(opts, progress: Callable[[str], None] | None = None):
    """Fly the classic and the companion flight into ``DIR/classic`` and ``DIR/companion``,
    then write the comparison in DIR; the result of the worse flight (exit status)."""
    from sitl_bridge.run import RunResult, run_sitl
    from sitl_bridge.translation_report import FlightFigures, write_comparison

    say = progress or (lambda m: None)
    out = Path(opts.out)
    results, flights = {}, {}
    for mode in ("classic", "companion"):
        say(f"level translation, {mode} flight, into {out / mode}")
        sub = real_time_for_companion(replace(opts, out=str(out / mode),
                                              companion=mode == "companion",
                                              classic_only=mode == "classic"))
        results[mode] = r = run_sitl(sub, progress=say)
        tr = (r.record or {}).get("translation")
        if tr and Path(tr["file"]).exists():
            d = json.loads(Path(tr["file"]).read_text())[mode]
            flights[mode] = _figures_from_dict(FlightFigures, d)
    if flights:
        j, h = write_comparison(flights, out)
        say(f"comparison: {h} ({j})")
    worst = max(results.values(), key=lambda r: r.code)
    return RunResult(worst.code, "; ".join(f"{m}: {r.outcome}" for m, r in results.items()),
                     None, None)


def _figures_from_dict(cls, d: dict):
    from sitl_bridge.translation_report import StepFigures

    return cls(d["mode"], [StepFigures(**s) for s in d["steps"]], d["summary"], d["safety"])
