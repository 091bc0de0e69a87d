"""The in-memory flight-log model every reader fills and every analysis reads.

A :class:`FlightLog` holds named :class:`Signal` s (numpy arrays, time in seconds from a
common origin, units stated), the parameters, the logged text messages, an inventory of the
file's topics/messages and an :class:`Integrity` verdict (truncation, corruption).

Standard signal names (readers fill what the file has):

============================  ===============================  =========================
name                          columns                          unit
============================  ===============================  =========================
``attitude``                  roll, pitch, yaw                 rad (estimate)
``attitude_setpoint``         roll, pitch, yaw                 rad
``rates``                     p, q, r                          rad/s (body FRD)
``rates_setpoint``            p, q, r                          rad/s
``torque_setpoint``           roll, pitch, yaw                 normalised -1..1
``thrust_setpoint``           thrust                           normalised 0..1
``outputs``                   one per output channel           us (PWM)
``motors`` / ``servos``       control[i]                       normalised
``armed``                     armed                            0/1
``nav_state``                 nav_state                        PX4 nav state / mode number
``in_air``                    in_air                           0/1
``gyro`` / ``accel``          x, y, z                          rad/s, m/s^2 (raw IMU)
``truth_attitude``            roll, pitch, yaw                 rad (simulation truth)
``position``                  x, y, z                          m NED (estimate)
``truth_position``            x, y, z                          m NED (simulation truth)
============================  ===============================  =========================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["TILTQUAD_OUTPUT_NAMES", "FlightLog", "Integrity", "OutputChannel", "Signal",
           "TopicInfo", "euler_from_quaternion"]


@dataclass
class Signal:
    """A sampled signal.

    Attributes
    ----------
    t : ndarray
        Sample times, s from the log's origin (increasing).
    values : ndarray
        ``(n,)`` or ``(n, k)`` samples.
    columns : tuple of str
        Column names (one per column of a 2-D ``values``).
    unit : str
        Unit of the values.
    source : str
        Topic/message it came from.
    """

    t: np.ndarray
    values: np.ndarray
    columns: tuple[str, ...]
    unit: str
    source: str

    def column(self, name: str) -> np.ndarray:
        """One column by name."""
        v = self.values
        if v.ndim == 1:
            if name != self.columns[0]:
                raise KeyError(name)
            return v
        return v[:, self.columns.index(name)]

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass
class OutputChannel:
    """One actuator output channel of the ``outputs`` signal.

    Attributes
    ----------
    index : int
        Column in ``outputs`` (0-based, over all instances/ports in order).
    name : str
        Display name (``motor1``.. ``theta4`` for the tilt-quad, else ``out<instance>.<ch>``).
    instance : int
        actuator_outputs instance / SERVO_OUTPUT_RAW port.
    channel : int
        1-based channel within that instance.
    """

    index: int
    name: str
    instance: int
    channel: int


@dataclass
class TopicInfo:
    """Inventory entry: a topic/message type, its sample count and mean rate."""

    name: str
    count: int
    rate_hz: float
    first_s: float = math.nan
    last_s: float = math.nan


@dataclass
class Integrity:
    """Whether the file is complete and consistent.

    Attributes
    ----------
    truncated : bool
        The file ends inside a record, or data stops well before the file does.
    corrupt : bool
        Invalid records, timestamps going backwards or the reader's corruption flag.
    good_until_s : float
        Time up to which data is trustworthy (NaN when the whole log is good).
    notes : list of str
        Human-readable findings, most important first.
    gaps : list of (float, float)
        Unreadable regions of a damaged file between readable data, s (from the last sample
        before to the first sample after); the analyses leave them out.
    """

    truncated: bool = False
    corrupt: bool = False
    good_until_s: float = math.nan
    notes: list[str] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when nothing is wrong."""
        return not (self.truncated or self.corrupt)

    def flag(self, note: str, t_s: float = math.nan, truncated: bool = False,
             corrupt: bool = False) -> None:
        """Record a finding; ``t_s`` lowers ``good_until_s``."""
        self.notes.append(note)
        self.truncated |= truncated
        self.corrupt |= corrupt
        if math.isfinite(t_s):
            self.good_until_s = t_s if math.isnan(self.good_until_s) else min(
                self.good_until_s, t_s)

    def to_dict(self) -> dict[str, object]:
        """``ok``, ``truncated``, ``corrupt``, ``good_until_s`` (None when the whole log is
        good), ``notes`` and ``gaps``, as in ``metrics.json`` and ``log info --json``."""
        return {"ok": self.ok, "truncated": self.truncated, "corrupt": self.corrupt,
                "good_until_s": None if math.isnan(self.good_until_s)
                else float(self.good_until_s), "notes": list(self.notes),
                "gaps": [[float(a), float(b)] for a, b in self.gaps]}


@dataclass
class FlightLog:
    """A flight log, whatever its file format.

    Attributes
    ----------
    path : Path
    format : str
        ``"ulog"``, ``"tlog"`` or ``"mcap"``.
    software : str
        Autopilot and version (e.g. ``"PX4 v1.14.3"``).
    vehicle_type : str
        E.g. ``"multirotor"``, ``"fixed-wing"``, ``"vtol"``, ``"tilt-quad"``.
    airframe : str
        Airframe identification (SYS_AUTOSTART, HEARTBEAT type, recording metadata).
    tiltquad : bool
        The airframe is ours: outputs are named motors 1-4 then phi2, phi4, theta2, theta4.
    duration_s : float
        From the first to the last timestamp.
    start_time_us : int
        Absolute time of the origin in the file's own clock (us).
    signals : dict
        Name -> :class:`Signal`.
    outputs : list of OutputChannel
        Description of the columns of ``signals["outputs"]``.
    parameters : dict
        Parameter name -> value (initial values).
    messages : list of (float, str, str)
        Logged text messages: time s, level, text.
    topics : list of TopicInfo
        Everything the file holds.
    integrity : Integrity
    mode_names : dict
        Flight-mode number (``nav_state`` value) -> name.
    output_limits : dict
        Output index -> (lower us, upper us, where they come from), when the file states
        them (a log exported by this package); else they follow from the parameters.
    output_disarmed : dict
        Output index -> disarmed PWM, us, stated with ``output_limits``.
    """

    path: Path
    format: str
    software: str = ""
    vehicle_type: str = ""
    airframe: str = ""
    tiltquad: bool = False
    duration_s: float = math.nan
    start_time_us: int = 0
    signals: dict[str, Signal] = field(default_factory=dict)
    outputs: list[OutputChannel] = field(default_factory=list)
    parameters: dict[str, float | int | str] = field(default_factory=dict)
    messages: list[tuple[float, str, str]] = field(default_factory=list)
    topics: list[TopicInfo] = field(default_factory=list)
    integrity: Integrity = field(default_factory=Integrity)
    mode_names: dict[float, str] = field(default_factory=dict)
    output_limits: dict[int, tuple[float, float, str]] = field(default_factory=dict)
    output_disarmed: dict[int, float] = field(default_factory=dict)

    def has(self, *names: str) -> bool:
        """True when every named signal is present and non-empty."""
        return all(n in self.signals and len(self.signals[n]) > 0 for n in names)

    def add(self, name: str, t: np.ndarray, values: np.ndarray, columns: tuple[str, ...],
            unit: str, source: str) -> None:
        """Add a signal, sorting by time and dropping non-finite times."""
        t = np.asarray(t, dtype=float)
        values = np.asarray(values, dtype=float)
        ok = np.isfinite(t)
        if not ok.all():
            t, values = t[ok], values[ok]
        if t.size > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t, values = t[order], values[order]
        self.signals[name] = Signal(t, values, tuple(columns), unit, source)


#: actuator names of the tilt-quad, in actuator order
TILTQUAD_OUTPUT_NAMES = ("motor1", "motor2", "motor3", "motor4", "phi2", "phi4", "theta2", "theta4")


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX, rad) of body->NED quaternions ``(n, 4)`` in (w, x, y, z) order.

    The formulas of :func:`tiltquad_px4.model.rotations.euler_of` on whole columns (no
    numba: a log reader has no loop to compile); NaN stays NaN, a sine of pitch beyond +-1
    (rounding) is clipped.
    """
    w, x, y, z = np.asarray(q, dtype=float).reshape(-1, 4).T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])
