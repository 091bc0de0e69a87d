"""The ``identification`` manoeuvre of ``sitl run``: doublets that make a log informative for
``model identify``.

Stock PX4 takes no direct servo commands in offboard attitude control, so the servos are
excited through PX4's control allocation (the airframe's ``CA_SV_CS*_TRQ_*``): yaw doublets
swing the theta servos against each other (their yaw torque), roll and pitch doublets move
the motors differentially and the phi servos by their small pitch torque.  Each doublet is
short (0.4 s each way) so the vehicle barely moves; a velocity hold between them stops any
drift.
"""

from __future__ import annotations

from sitl_bridge.maneuvers import AttitudeStep

__all__ = ["IDENTIFICATION_STEPS", "ROUNDS"]

ROUNDS = 4
_HALF_S = 0.4
_TILT_DEG = 8.0
_YAW_DEG = 20.0


def _round() -> tuple[AttitudeStep, ...]:
    h, a, y = _HALF_S, _TILT_DEG, _YAW_DEG
    return (AttitudeStep(h, roll_deg=a), AttitudeStep(h, roll_deg=-a),
            AttitudeStep(2.0, hold=True),
            AttitudeStep(h, pitch_deg=a), AttitudeStep(h, pitch_deg=-a),
            AttitudeStep(2.0, hold=True),
            AttitudeStep(2 * h, yaw_deg=y, hold=True), AttitudeStep(2 * h, yaw_deg=-y, hold=True),
            AttitudeStep(2.0, yaw_deg=0.0, hold=True))


#: the manoeuvre's offboard steps: ROUNDS rounds of roll, pitch and yaw doublets
IDENTIFICATION_STEPS: tuple[AttitudeStep, ...] = _round() * ROUNDS
