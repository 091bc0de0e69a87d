"""Limit cycles: a sustained oscillation in the last seconds of a run (the demo's verdicts).

A loop that settles leaves, after its last reference change, a signal that drifts slowly or
sits still; a loop that limit-cycles (a servo dead band inside an integrating loop, too little
phase margin) keeps swinging about a mean with a fixed period.  The test here: over the last
``window_s`` of a signal, with its straight-line trend removed (slow convergence is not an
oscillation), the peak-to-peak swing exceeds a tolerance and the residual crosses zero at least
``4`` times (two full periods).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["MIN_CROSSINGS", "Oscillation", "run_limit_cycles", "sustained_oscillation",
           "YAW_TOLERANCE_DEG"]

#: yaw swing [deg peak to peak] beyond which a sustained oscillation is a limit cycle
YAW_TOLERANCE_DEG = 0.5
#: crossings of the detrended mean: two full periods
MIN_CROSSINGS = 4


@dataclass(frozen=True)
class Oscillation:
    """A sustained oscillation found in one signal."""

    signal: str
    peak_to_peak: float
    frequency_hz: float
    unit: str

    def describe(self) -> str:
        """One line: what oscillates, how much, how fast."""
        return (f"{self.signal} limit cycle: {self.peak_to_peak:.3g} {self.unit} peak to peak "
                f"at {self.frequency_hz:.2g} Hz")


def sustained_oscillation(t: np.ndarray, y: np.ndarray, tolerance: float, window_s: float = 5.0
                          ) -> tuple[float, float] | None:
    """(peak-to-peak, frequency [Hz]) of an oscillation over the last ``window_s``, or None.

    ``y`` is detrended by a least-squares line over the window; an oscillation counts when its
    peak-to-peak exceeds ``tolerance`` and the residual changes sign ``MIN_CROSSINGS`` times.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = t >= t[-1] - window_s
    if np.count_nonzero(sel) < 8:
        return None
    tw, yw = t[sel], y[sel]
    resid = yw - np.polyval(np.polyfit(tw - tw[0], yw, 1), tw - tw[0])
    ptp = float(np.ptp(resid))
    signs = np.sign(resid[np.abs(resid) > 0.1 * ptp])
    crossings = int(np.count_nonzero(signs[1:] != signs[:-1]))
    if ptp <= tolerance or crossings < MIN_CROSSINGS:
        return None
    return ptp, crossings / 2.0 / float(tw[-1] - tw[0])


def run_limit_cycles(run_mcap: str | Path, servo_dead_band_us: float,
                     window_s: float = 5.0) -> list[Oscillation]:
    """Limit cycles of the true yaw and of every servo's PWM in a run's last ``window_s``.

    A servo whose compensated command toggles between two neighbouring held values (one dead
    band apart) is quantising, not cycling; the tolerance is two dead bands.
    """
    from tiltquad_px4.recording import read_recording

    rec = read_recording(run_mcap, topics=["/truth/state", "/actuators/pwm"])
    out = []
    tr = rec["/truth/state"]
    yaw = np.degrees(np.unwrap(np.asarray(tr["yaw"], dtype=float)))
    found = sustained_oscillation(tr["t"], yaw, YAW_TOLERANCE_DEG, window_s)
    if found is not None:
        out.append(Oscillation("yaw", found[0], found[1], "deg"))
    pwm = rec["/actuators/pwm"]
    servos = np.atleast_2d(np.asarray(pwm["servo_us"], dtype=float))
    for j in range(servos.shape[1]):
        found = sustained_oscillation(pwm["t"], servos[:, j], 2.0 * servo_dead_band_us,
                                      window_s)
        if found is not None:
            out.append(Oscillation(f"servo {j + 1} PWM", found[0], found[1], "us"))
    return out
