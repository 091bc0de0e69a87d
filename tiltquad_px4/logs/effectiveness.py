"""The torque effectiveness of a PX4 log's rotors, from the log's own control-allocation
parameters (PX4 >= v1.14).

PX4's ``ActuatorEffectivenessRotors::computeEffectivenessMatrix``: a rotor at position
``p`` (``CA_ROTORn_PX/PY/PZ``, m) thrusting along the unit axis ``a``
(``CA_ROTORn_AX/AY/AZ``) with thrust coefficient ``CT`` (``CA_ROTORn_CT``) and moment ratio
``KM`` (``CA_ROTORn_KM``) produces the moment ``CT (p x a) - CT KM a`` per unit command.
An output drives rotor ``i`` when its output function is ``101 + i`` (``PWM_MAIN_FUNCn`` /
``PWM_AUX_FUNCn``; PX4's ``src/lib/mixer_module/output_functions.yaml``: Motor 1 is 101).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tiltquad_px4.logs.flightlog import FlightLog

__all__ = ["MOTOR_FUNCTION_FIRST", "output_effectiveness", "rotor_moment"]

#: PX4 output function of Motor 1 (Motor i+1 is 101 + i)
MOTOR_FUNCTION_FIRST = 101


def _num(p: dict[str, Any], name: str, default: float) -> float:
    v = p.get(name)
    return float(v) if isinstance(v, (int, float)) else default


def rotor_moment(p: dict[str, Any], i: int) -> np.ndarray:
    """Roll, pitch, yaw moment of rotor ``i`` per unit command (PX4's effectiveness column)."""
    pos = np.array([_num(p, f"CA_ROTOR{i}_P{c}", 0.0) for c in "XYZ"])
    axis = np.array([_num(p, f"CA_ROTOR{i}_A{c}", d) for c, d in zip("XYZ", (0.0, 0.0, -1.0),
                                                                    strict=True)])
    norm = float(np.linalg.norm(axis))
    axis = axis / norm if norm > 0 else np.array([0.0, 0.0, -1.0])
    ct = _num(p, f"CA_ROTOR{i}_CT", 0.0)
    km = _num(p, f"CA_ROTOR{i}_KM", 0.0)
    return ct * np.cross(pos, axis) - ct * km * axis


def output_effectiveness(log: FlightLog) -> dict[str, dict[str, float]]:
    """Output name -> its roll/pitch/yaw moment per unit command, for the outputs whose
    function is a motor of the log's ``CA_ROTOR_COUNT`` rotors; empty when the log does not
    configure them (PX4 before v1.14, other autopilots)."""
    p = log.parameters
    count = p.get("CA_ROTOR_COUNT")
    if not isinstance(count, (int, float)) or count <= 0:
        return {}
    out: dict[str, dict[str, float]] = {}
    for o in log.outputs:
        grp = "MAIN" if o.instance == 0 else "AUX"
        func = p.get(f"PWM_{grp}_FUNC{o.channel}")
        if not isinstance(func, (int, float)):
            continue
        rotor = int(func) - MOTOR_FUNCTION_FIRST
        if 0 <= rotor < int(count):
            m = rotor_moment(p, rotor)
            out[o.name] = {"roll": float(m[0]), "pitch": float(m[1]), "yaw": float(m[2])}
    return out
