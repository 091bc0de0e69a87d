"""The identified vehicle: the base vehicle with the identified KT, KQ, inertia diagonal and
time constants, and its TOML file with a comment on every identified value."""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from tiltquad_px4.model.vehicle import Vehicle, vehicle_to_toml

__all__ = ["identified_vehicle", "identified_toml"]


def identified_vehicle(base: Vehicle, kt: float, kq: float, inertia_diag: np.ndarray,
                       tau_motor: float, tau_servo: float | None, name: str | None = None
                       ) -> Vehicle:
    """``base`` with every propeller's KT and KQ, the inertia diagonal (products kept) and
    every motor's and servo's time constant replaced."""
    inertia = np.array(base.inertia_matrix, dtype=float)
    inertia[np.diag_indices(3)] = inertia_diag
    rotors = tuple(dataclasses.replace(
        r, propeller=dataclasses.replace(r.propeller, kt=float(kt), kq=float(kq)),
        motor=dataclasses.replace(r.motor, time_constant=float(tau_motor)))
        for r in base.rotors)
    servos = tuple(dataclasses.replace(s, time_constant=float(tau_servo))
                   for s in base.servos) if tau_servo is not None else base.servos
    return dataclasses.replace(
        base, name=name or f"{base.name}-identified", rotors=rotors, servos=servos,
        inertia_matrix=tuple(tuple(float(x) for x in row) for row in inertia))


def _note(values: dict, key: str, logs: str) -> str:
    e = values[key]
    half = 0.5 * (e.hi - e.lo)
    return (f"  # identified: {e.value:.5g} +- {half:.2g} {e.unit} (95 %, jackknife), "
            f"from {logs}")


def identified_toml(vehicle: Vehicle, values: dict, logs: list[str], base_name: str,
                    header: list[str]) -> str:
    """The TOML text of the identified ``vehicle``: a header, then each identified line
    (kt, kq, inertia, time constants) with its estimate, 95 % interval and logs."""
    src = ", ".join(logs)
    text = vehicle_to_toml(vehicle)
    out = [f"# Identified by tiltquad-px4 model identify from {src};",
           f"# every value not marked 'identified' is the base vehicle {base_name}'s.",
           *[f"# {h}" for h in header], ""]
    section = ""
    for line in text.splitlines():
        m = re.match(r"\[(\w+)", line)
        if m:
            section = m.group(1)
        key = line.split("=", 1)[0].strip() if "=" in line else ""
        note = ""
        if section == "" and key == "inertia":
            note = "  # identified: " + ", ".join(
                f"{k} {values[k].value:.5g} +- {0.5 * (values[k].hi - values[k].lo):.2g}"
                for k in ("Ixx", "Iyy", "Izz")) + f" kg m^2 (95 %), from {src}"
        elif section == "propellers" and key == "kt":
            note = _note(values, "KT", src)
        elif section == "propellers" and key == "kq":
            note = _note(values, "KQ", src)
        elif section == "motors" and key == "time_constant":
            note = _note(values, "motor time constant", src)
        elif section == "servos" and key == "time_constant":
            note = _note(values, "servo time constant", src)
        out.append(line + note)
    return "\n".join(out) + "\n"
