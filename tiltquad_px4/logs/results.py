"""The results of a log's analysis, one dataclass per report section, and their JSON form.

:meth:`Analysis.to_dict` is the one JSON-ready form (the ``metrics.json`` of ``log report``);
each section's ``to_dict`` gives its part with NaN kept, for the HTML tables.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from tiltquad_px4.logs.flightlog import Integrity

__all__ = ["ActuatorStats", "Analysis", "AnalysisWindow", "AngleError", "AxisCarrier",
           "AxisTracking", "Correlations", "Lockstep", "ModeSegment", "MotorImbalance",
           "PositionError", "Segments", "SensorSpectrum", "SpectrumPeak", "StepResult",
           "jsonable"]


def jsonable(obj: Any) -> Any:
    """Recursively turn numpy values and NaN into JSON-ready values (NaN -> None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


class _Fields:
    """A result whose JSON form is its fields in order."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _intervals_s(intervals: list[tuple[float, float]]) -> float:
    return float(sum(b - a for a, b in intervals))


@dataclass
class ModeSegment:
    """A flight mode and the time it was active, s."""

    mode: str
    start_s: float
    end_s: float


@dataclass
class Segments:
    """Armed and in-air intervals (s) and the flight-mode segments."""

    armed: list[tuple[float, float]]
    in_air: list[tuple[float, float]]
    modes: list[ModeSegment]

    @property
    def armed_s(self) -> float:
        """Total armed time, s."""
        return _intervals_s(self.armed)

    @property
    def in_air_s(self) -> float:
        """Total time in the air, s."""
        return _intervals_s(self.in_air)

    def to_dict(self) -> dict[str, Any]:
        return {"armed": [[a, b] for a, b in self.armed],
                "in_air": [[a, b] for a, b in self.in_air],
                "modes": [asdict(m) for m in self.modes],
                "armed_s": self.armed_s, "in_air_s": self.in_air_s}


@dataclass
class AnalysisWindow:
    """The time the analyses cover: ``kind`` ("armed", "all", "all (never armed)") and its
    intervals, s."""

    kind: str
    intervals: list[tuple[float, float]]

    @property
    def duration_s(self) -> float:
        return _intervals_s(self.intervals)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "intervals": [[a, b] for a, b in self.intervals],
                "duration_s": self.duration_s}


@dataclass
class AxisTracking:
    """Tracking of one axis: error statistics in ``unit`` (``"deg"`` or ``"deg_s"``), the lag
    of the estimate behind the setpoint (s; None when they do not correlate) and the number
    of samples compared. None everywhere when fewer than 3 samples could be compared.

    ``rmse_settled`` leaves out the settling time after each setpoint step of the axis (from
    the step to its settling time, or to the end of its window when it never settles), so
    that a few large jumps do not dominate it; ``samples_settled`` counts what it compares.
    Both are None where steps are not detected (rate tracking)."""

    unit: str
    rmse: float | None
    max_abs_error: float | None
    mean_abs_error: float | None
    lag_s: float | None
    samples: int
    rmse_settled: float | None = None
    samples_settled: int | None = None

    def to_dict(self) -> dict[str, Any]:
        u = self.unit
        d = {f"rmse_{u}": self.rmse, f"max_abs_error_{u}": self.max_abs_error,
             f"mean_abs_error_{u}": self.mean_abs_error, "lag_s": self.lag_s,
             "samples": self.samples}
        if self.samples_settled is not None:
            d[f"rmse_settled_{u}"] = self.rmse_settled
            d["samples_settled"] = self.samples_settled
        return d


@dataclass
class StepResult(_Fields):
    """The response to one step of the attitude setpoint (angles in ``unit``); see
    :func:`tiltquad_px4.sim.metrics.step_response`. ``end_error`` is the reference minus the
    estimate at the last sample of the step's window (``window_end_s``)."""

    signal: str
    t_step_s: float | None
    initial: float | None
    reference: float | None
    rise_time_s: float | None
    settling_time_s: float | None
    overshoot_pct: float | None
    steady_state_error: float | None
    peak_time_s: float | None
    unit: str
    window_end_s: float
    end_error: float | None = None


@dataclass
class ActuatorStats(_Fields):
    """PWM statistics of one output channel over the window (None when it has no sample).

    Saturation is the fraction of the samples IN THE AIR (``saturation_samples`` of them;
    the whole window when the log has no landed state) within the tolerance of the lower or
    upper limit, the limits being the ones the log itself configures (``limits_source``):
    idle outputs on the ground, at the disarmed or minimum value, are not saturation, nor
    are samples in the air at a disarmed value outside the limits or an output that sat
    still at its lower limit all the time in the air (not driven).
    """

    index: int
    name: str
    instance: int
    channel: int
    min_us: float | None
    mean_us: float | None
    max_us: float | None
    std_us: float | None
    saturation_fraction: float | None
    lower_fraction: float | None
    upper_fraction: float | None
    samples: int
    limits_us: tuple[float, float]
    limits_source: str
    window: str
    saturation_samples: int = 0


@dataclass
class MotorImbalance(_Fields):
    """Mean PWM difference of two opposite motors, us and % of their mean above idle."""

    pair: tuple[str, str]
    mean_difference_us: float
    relative_pct: float | None


@dataclass
class AxisCarrier:
    """An output that follows an axis command (Pearson correlation) and its moment on the
    axis per unit command where the log configures it (PX4's effectiveness), else None."""

    name: str
    correlation: float
    effectiveness: float | None = None


@dataclass
class Correlations:
    """Correlation of each output with each axis command (``by_output``); per axis the
    outputs with ``|correlation| >= 0.5`` by their motion in the air (``in_air``: thrust's
    share removed from the axis commands' correlations), strongest first; and the outputs
    that did not move in the air (``unused``), which carry no axis; ``effectiveness`` is each
    motor's roll/pitch/yaw moment per unit command from the log's own parameters."""

    by_output: dict[str, dict[str, float | None]] = field(default_factory=dict)
    carriers: dict[str, list[AxisCarrier]] = field(default_factory=dict)
    unused: list[str] = field(default_factory=list)
    in_air: dict[str, dict[str, float | None]] = field(default_factory=dict)
    effectiveness: dict[str, dict[str, float]] = field(default_factory=dict)

    def carriers_dict(self) -> dict[str, list[dict[str, Any]]]:
        return {ax: [asdict(r) for r in rows] for ax, rows in self.carriers.items()}


@dataclass
class SpectrumPeak:
    """The largest PSD peak above 2 Hz of one axis and the RMS over the spectrum."""

    peak_hz: float
    rms: float


@dataclass
class SensorSpectrum:
    """Welch PSD summary of one sensor, or why it was skipped."""

    sample_rate_hz: float = math.nan
    unit: str = ""
    axes: dict[str, SpectrumPeak] = field(default_factory=dict)
    skipped: str | None = None

    def to_dict(self) -> dict[str, Any]:
        if self.skipped is not None:
            return {"skipped": self.skipped}
        return {"sample_rate_hz": self.sample_rate_hz, "unit": self.unit,
                "axes": {ax: asdict(p) for ax, p in self.axes.items()}}


@dataclass
class AngleError(_Fields):
    """Estimated angle against the simulation's truth, deg."""

    rmse_deg: float
    mean_abs_deg: float
    max_abs_deg: float
    samples: int


@dataclass
class PositionError(_Fields):
    """Estimated position against the truth along one NED axis, m, after removing the
    origin offset ``offset_m``."""

    rmse_m: float
    mean_abs_m: float
    max_abs_m: float
    offset_m: float
    samples: int


@dataclass
class Lockstep:
    """Lockstep statistics of a bridge run (None: the recording lacks that column)."""

    messages: int
    steps: float | None = None
    sim_time_s: float | None = None
    wall_wait_mean_s: float | None = None
    wall_wait_max_s: float | None = None
    wall_wait_total_s: float | None = None
    replies: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass
class Analysis:
    """Everything a report shows: the sections' results plus the arrays the plots need
    (``series``) and what could not be analysed (``missing``)."""

    file: str
    format: str
    software: str
    vehicle_type: str
    airframe: str
    duration_s: float
    integrity: Integrity
    segments: Segments
    window: AnalysisWindow
    attitude: dict[str, AxisTracking] = field(default_factory=dict)
    rates: dict[str, AxisTracking] = field(default_factory=dict)
    steps: list[StepResult] = field(default_factory=list)
    actuators: list[ActuatorStats] = field(default_factory=list)
    imbalance: list[MotorImbalance] = field(default_factory=list)
    correlations: Correlations = field(default_factory=Correlations)
    vibration: dict[str, SensorSpectrum] = field(default_factory=dict)
    estimation: dict[str, AngleError] = field(default_factory=dict)
    position_estimation: dict[str, PositionError] = field(default_factory=dict)
    lockstep: Lockstep | None = None
    missing: list[str] = field(default_factory=list)
    series: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready metrics (NaN -> None, numpy values as Python numbers)."""
        return jsonable({
            "file": self.file, "format": self.format, "software": self.software,
            "vehicle_type": self.vehicle_type, "airframe": self.airframe,
            "duration_s": self.duration_s, "integrity": self.integrity.to_dict(),
            "segments": self.segments.to_dict(), "window": self.window.to_dict(),
            "attitude": {ax: t.to_dict() for ax, t in self.attitude.items()},
            "rates": {ax: t.to_dict() for ax, t in self.rates.items()},
            "steps": [s.to_dict() for s in self.steps],
            "actuators": [a.to_dict() for a in self.actuators],
            "imbalance": [d.to_dict() for d in self.imbalance],
            "correlations": self.correlations.by_output,
            "axis_actuators": self.correlations.carriers_dict(),
            "unused_actuators": list(self.correlations.unused),
            "axis_correlations_in_air": self.correlations.in_air,
            "axis_effectiveness": self.correlations.effectiveness,
            "vibration": {n: s.to_dict() for n, s in self.vibration.items()},
            "estimation": {ax: e.to_dict() for ax, e in self.estimation.items()},
            "position_estimation": {ax: e.to_dict()
                                    for ax, e in self.position_estimation.items()},
            "lockstep": self.lockstep.to_dict() if self.lockstep is not None else {},
            "missing": list(self.missing),
        })
