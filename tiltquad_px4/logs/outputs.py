"""What the log readers share: which actuator outputs carry something, their names, and
whether the airframe is ours (PX4 ``MAV_TYPE``, ``SYS_AUTOSTART``, control allocation)."""

from __future__ import annotations

import numpy as np

from tiltquad_px4.logs.flightlog import TILTQUAD_OUTPUT_NAMES

__all__ = ["MAV_TYPES", "TILTQUAD_AUTOSTARTS", "is_tiltquad_airframe", "on_time_base",
           "output_names", "tiltquad_autostarts", "used_channels"]

#: MAV_TYPE -> vehicle type
MAV_TYPES = {1: "fixed-wing", 2: "quadrotor", 3: "coaxial", 4: "helicopter", 13: "hexarotor",
             14: "octorotor", 15: "tricopter", 19: "vtol (tailsitter duo)",
             20: "vtol (tailsitter quad)", 21: "vtol (tiltrotor)", 22: "vtol (fixed rotor)",
             10: "ground rover", 12: "submarine"}


#: SYS_AUTOSTART of our airframes, ``tiltquad_px4.px4.generate``'s ``LEGACY_AUTOSTART`` and
#: ``MODERN_AUTOSTART`` (the generator imports the model and scipy, which a log reader does
#: not need; a test keeps the two equal)
TILTQUAD_AUTOSTARTS = frozenset({4100, 14100})


def tiltquad_autostarts() -> frozenset[int]:
    """SYS_AUTOSTART numbers of our airframes: the public Tilt-Quadrotor (4100, PX4 PR #9496,
    also what the legacy generator writes) and the generator's modern one (14100)."""
    return TILTQUAD_AUTOSTARTS


def is_tiltquad_airframe(params: dict) -> bool:
    """Our airframe: SYS_AUTOSTART 4100 or 14100, or a Custom control allocation
    (CA_AIRFRAME 9) with 4 rotors and 4 servos as torque control surfaces, which is what the
    project's airframe generator writes."""
    if int(params.get("SYS_AUTOSTART", 0) or 0) in tiltquad_autostarts():
        return True
    return (int(params.get("CA_AIRFRAME", -1)) == 9
            and int(params.get("CA_ROTOR_COUNT", -1)) == 4
            and int(params.get("CA_SV_CS_COUNT", -1)) == 4)


def used_channels(values: np.ndarray, disarmed: float | None = None) -> list[int]:
    """Channels that carry something: not all zero/NaN, and not parked for the whole log at
    a disarmed-style value (<= 950 us, or the channel's disarmed value if given), which is
    where PX4 keeps outputs that have no function."""
    used = []
    for k in range(values.shape[1]):
        col = values[:, k]
        fin = col[np.isfinite(col)]
        if not fin.size or not np.any(fin != 0):
            continue
        if fin.max() == fin.min() and (fin[0] <= 950 or (disarmed is not None
                                                         and fin[0] == disarmed)):
            continue
        used.append(k)
    return used


def output_names(chans: list[tuple[int, int]], tiltquad: bool) -> list[str]:
    """Names of output channels ``(instance, 0-based channel)``: the tilt-quad's first eight,
    else ``out<channel>`` (``out<instance>.<channel>`` when several instances are used)."""
    if tiltquad and len(chans) >= 8:
        return [TILTQUAD_OUTPUT_NAMES[i] if i < 8 else f"out{inst}.{k + 1}"
                for i, (inst, k) in enumerate(chans)]
    multi = len({i for i, _ in chans}) > 1
    return [f"out{inst}.{k + 1}" if multi else f"out{k + 1}" for inst, k in chans]


def on_time_base(t_ref: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` sampled at ``t`` on the time base ``t_ref`` (linear, NaN outside ``t``); ``v``
    itself when the two time bases are the same."""
    if t.size == t_ref.size and np.array_equal(t, t_ref):
        return v
    return np.interp(t_ref, t, v, left=np.nan, right=np.nan)
