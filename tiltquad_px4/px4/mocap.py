"""EKF2's settings for flying on motion capture (``mixer generate --mocap``): external vision
(MAVLink ODOMETRY from the companion, :mod:`tiltquad_px4.companion.mocap`) as the position,
height and yaw source, GPS and magnetometer off.

Parameter names and values are PX4 v1.17's (``src/modules/ekf2/params_external_vision.yaml``,
``params_gnss.yaml``, ``params_magnetometer.yaml``, ``module.yaml``); they exist unchanged since
v1.14.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["MOCAP_PARAMS", "MocapParam", "apply_mocap", "mocap_airframe_lines",
           "mocap_params_lines"]


@dataclass(frozen=True)
class MocapParam:
    """One EKF2 parameter, its MAV_PARAM_TYPE (6 int32, 9 float) and why it is set."""

    name: str
    value: str
    type: int
    why: str


MOCAP_PARAMS = (
    MocapParam("EKF2_EV_CTRL", "11", 6, "fuse vision horizontal position (bit 0), vertical "
               "position (bit 1) and yaw (bit 3); no velocity (the poses carry none)"),
    MocapParam("EKF2_HGT_REF", "3", 6, "height reference: vision (a flat lab floor)"),
    MocapParam("EKF2_GPS_CTRL", "0", 6, "no GNSS aiding (indoors)"),
    MocapParam("EKF2_MAG_TYPE", "5", 6, "no magnetometer fusion: yaw comes from vision (the "
               "lab's steel and motors disturb the field)"),
    MocapParam("EKF2_EV_NOISE_MD", "0", 6, "observation noise from the message's covariances, "
               "EKF2_EVP_NOISE / EKF2_EVA_NOISE as lower bounds"),
    MocapParam("EKF2_EVP_NOISE", "0.01", 9, "lower bound of the position noise, m (PX4's "
               "minimum; motion capture is millimetre-accurate)"),
    MocapParam("EKF2_EVA_NOISE", "0.05", 9, "lower bound of the angle noise, rad (PX4's "
               "minimum)"),
    MocapParam("EKF2_EV_DELAY", "10", 9, "capture-to-EKF delay, ms (the companion's latency "
               "plus the link's; measure it on the vehicle)"),
)


def mocap_airframe_lines() -> list[str]:
    """The lines appended to an airframe script: the reasons, then ``param set-default``."""
    lines = ["", "# Motion capture (mixer generate --mocap): EKF2 on external vision"]
    lines += [f"#   {p.name} {p.value}: {p.why}" for p in MOCAP_PARAMS]
    lines += [f"param set-default {p.name} {p.value}" for p in MOCAP_PARAMS]
    return lines


def mocap_params_lines() -> list[str]:
    """The ``.params`` file rows (vehicle 1, component 1, name, value, type)."""
    return [f"1\t1\t{p.name}\t{p.value}\t{p.type}" for p in MOCAP_PARAMS]


def apply_mocap(files: dict[Path, str]) -> None:
    """Add the motion-capture settings to every modern and legacy airframe script (the ones
    starting with ``#!/bin/sh``) and every ``.params`` file of ``files``, in place."""
    for path, text in files.items():
        if path.suffix == ".params":
            files[path] = text + "\n".join(mocap_params_lines()) + "\n"
        elif text.startswith("#!/bin/sh"):
            files[path] = text + "\n".join(mocap_airframe_lines()) + "\n"
