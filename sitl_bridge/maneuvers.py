"""Scripted manoeuvres for ``sitl run``: take-off, hover, offboard attitude steps, land.

Each manoeuvre takes off to ``takeoff_alt_m`` (PX4's AUTO.TAKEOFF), hovers ``hover_s`` in
AUTO.LOITER, flies its offboard attitude steps (roll, pitch in deg; yaw in deg relative to the
heading at the start of the steps; the altitude is held by the script through the thrust
setpoint), returns to hold and lands.  Durations are simulated seconds.

- ``hover``: take-off, 10 s hover, land.
- ``yaw``: the thesis' flight-test yaw manoeuvre (section 5.3): yaw +90 deg and back, then a
  full 360 deg turn in four quick 90 deg steps.
- ``attitude-steps``: roll +10 deg, -10 deg, then back (fig. 4.1 style steps, as doublets),
  the same in pitch.

In attitude offboard PX4 holds no position: a single 10 deg step held for 3 s leaves the vehicle
coasting at 5 m/s.  So the attitude steps come as doublets of 1 s steps (the opposite step
takes most of the speed out again), and between them and during the yaw manoeuvre the script
stops the vehicle through small roll/pitch setpoints (``hold`` steps: a velocity loop).
- ``flight-test``: attitude steps, then the yaw manoeuvre.
- ``identification``: for ``model identify``: four rounds of short roll, pitch (8 deg,
  0.4 s each way) and yaw (20 deg) doublets; PX4's allocation turns them into motor and
  servo excursions (see :mod:`sitl_bridge.identification`).
- ``level-translation``: position steps of 2 m in x, 2 m in y and 2 m along the 45 deg
  diagonal (out and back, 10 s each), first with the heading held, then at 90 deg yaw;
  flown by :mod:`sitl_bridge.translation` (PX4 position set-points, or the companion).
"""

from __future__ import annotations

from dataclasses import dataclass

from tiltquad_px4.errors import UserError

__all__ = ["LEVEL_TRANSLATION_STEPS", "MANEUVERS", "AttitudeStep", "Maneuver",
           "TranslationStep", "get_maneuver"]


@dataclass(frozen=True)
class AttitudeStep:
    """Hold an attitude setpoint for ``duration_s`` simulated seconds."""

    duration_s: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    #: roll and pitch from the script's velocity hold (it stops the vehicle, tilting at
    #: most 6 deg) instead of ``roll_deg`` / ``pitch_deg``
    hold: bool = False


@dataclass(frozen=True)
class TranslationStep:
    """Hold a position set-point for ``duration_s``: north, east in m and yaw in deg, from
    where and how the steps began."""

    duration_s: float
    north_m: float = 0.0
    east_m: float = 0.0
    yaw_deg: float = 0.0


def _translation_steps() -> tuple[TranslationStep, ...]:
    """The companion's own table of the steps (one table for both flights)."""
    from tiltquad_px4.companion.setpoints import LEVEL_TRANSLATION

    return tuple(TranslationStep(st.hold_s, st.dx, st.dy, st.dyaw_deg)
                 for st in LEVEL_TRANSLATION)


#: the level-translation steps (``tiltquad_px4.companion.setpoints.LEVEL_TRANSLATION``): x, y,
#: diagonal (out and back), heading held, then a 90 deg turn and the same at 90 deg
LEVEL_TRANSLATION_STEPS = _translation_steps()


@dataclass(frozen=True)
class Maneuver:
    """A scripted flight."""

    name: str
    description: str
    steps: tuple[AttitudeStep, ...] = ()
    takeoff_alt_m: float = 2.0
    hover_s: float = 10.0
    settle_s: float = 3.0
    translation: tuple[TranslationStep, ...] = ()   #: position steps instead of ``steps``

    @property
    def duration_s(self) -> float:
        """Simulated time of the hover, the steps and the settling (without take-off/land)."""
        return (self.hover_s + sum(s.duration_s for s in self.steps + self.translation)
                + self.settle_s)


_YAW = (AttitudeStep(3.0, yaw_deg=90.0, hold=True), AttitudeStep(3.0, yaw_deg=0.0, hold=True),
        AttitudeStep(1.0, yaw_deg=90.0, hold=True), AttitudeStep(1.0, yaw_deg=180.0, hold=True),
        AttitudeStep(1.0, yaw_deg=270.0, hold=True), AttitudeStep(2.0, yaw_deg=360.0, hold=True))
_ATT = (AttitudeStep(1.0, roll_deg=10.0), AttitudeStep(1.0, roll_deg=-10.0),
        AttitudeStep(3.0, hold=True),
        AttitudeStep(1.0, pitch_deg=10.0), AttitudeStep(1.0, pitch_deg=-10.0),
        AttitudeStep(3.0, hold=True))

def _identification_steps() -> tuple[AttitudeStep, ...]:
    from sitl_bridge.identification import IDENTIFICATION_STEPS

    return IDENTIFICATION_STEPS


MANEUVERS: dict[str, Maneuver] = {
    m.name: m for m in (
        Maneuver("hover", "take-off to 2 m, hover 10 s, land"),
        Maneuver("yaw", "hover, yaw +90 deg and back, a full 360 deg turn, land", _YAW),
        Maneuver("attitude-steps", "hover, roll +10/-10 deg and back, pitch +10/-10 deg and "
                 "back, land", _ATT),
        Maneuver("flight-test", "hover, attitude steps, the yaw manoeuvre, land", _ATT + _YAW),
        Maneuver("identification", "hover, roll, pitch and yaw doublets for model identify, "
                 "land", _identification_steps(), hover_s=5.0),
        Maneuver("level-translation", "hover, 2 m position steps in x, y and diagonally, "
                 "heading held and at 90 deg yaw, land", hover_s=5.0,
                 translation=LEVEL_TRANSLATION_STEPS),
    )
}


def get_maneuver(name: str) -> Maneuver:
    """The manoeuvre called ``name`` (:class:`UserError` naming the known ones otherwise)."""
    try:
        return MANEUVERS[name]
    except KeyError:
        raise UserError(f"--maneuver: unknown manoeuvre {name!r}; known: "
                        f"{', '.join(MANEUVERS)}") from None
