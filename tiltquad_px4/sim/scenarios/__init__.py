"""Simulation scenarios: the thesis' test cases (figures 4.1-4.11, section 5.3), built in as TOML
files in this package and loadable from a user's TOML file with the same keys.

A scenario file::

    name = "attitude-steps"
    description = "..."
    duration = 40.0                 # s
    figure = "4.1"                  # optional, the thesis figure it reproduces
    [initial]
    position = [0.0, 0.0, -1.0]     # m NED (hovering 1 m up)
    euler_deg = [0.0, 0.0, 0.0]     # roll, pitch, yaw
    [[step]]                        # a reference change
    time = 1.0                      # s
    signal = "roll"                 # roll, pitch, yaw (deg) or x, y, z (m, NED)
    value = 10.0
    [rate_limit]                    # optional reference rate limits (deg/s or m/s)
    yaw = 200.0
    [metrics]                       # what metrics.json reports besides the step records
    drift = true                    # drift_m: max x/y distance from the reference
    altitude_drop = true            # altitude_drop_m: max height below the reference
    estimation = true               # estimation.<angle|altitude|vertical_velocity>
    [wind]                          # optional: steady wind, Dryden turbulence, 1-cosine gust
    speed = 3.0                     # m/s, the mean wind (W20)
    from_deg = 90.0                 # it blows from the east
    turbulence = true               # Dryden (MIL-F-8785C low altitude)
    gust_speed = 2.0                # m/s, peak of a 1-cosine gust
    gust_start = 5.0                # s
    gust_duration = 2.0             # s
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.wind import Wind

__all__ = ["ANGLE_SIGNALS", "BUILTIN", "Excitation", "EXCITATION_KINDS", "load_scenario",
           "MAX_EXCITATION_US", "parse_scenario", "parse_wind", "ReferenceStep", "Scenario",
           "scenario_text", "SIGNALS", "TOOL_SCENARIOS"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SIGNALS = ("roll", "pitch", "yaw", "x", "y", "z")
ANGLE_SIGNALS = ("roll", "pitch", "yaw")

#: the built-in scenarios, in the order of the thesis' figures
BUILTIN = (
    "attitude-steps", "altitude-step", "altitude-under-attitude-steps", "position-steps",
    "position-hold", "estimation", "full-system", "unfavourable-start", "flight-test",
)
#: built-in scenarios that serve a tool rather than a thesis figure (``model identify``)
TOOL_SCENARIOS = ("identification",)
#: actuator excitation shapes: a doublet (+a then -a, ``width`` each) or a linear chirp
EXCITATION_KINDS = ("doublet", "chirp")
#: the largest actuator excitation a scenario may add, us
MAX_EXCITATION_US = 200.0


@dataclass(frozen=True)
class ReferenceStep:
    """A reference change: ``signal`` goes to ``value`` (rad or m) at ``time`` (s)."""

    time: float
    signal: str
    value: float


@dataclass(frozen=True)
class Excitation:
    """An additive PWM excitation of one actuator, repeated ``repeat`` times every ``period``.

    ``kind`` "doublet": +amplitude for ``width`` s, then -amplitude for ``width`` s;
    "chirp": amplitude sin(2 pi f t) with f rising linearly from ``f0_hz`` to ``f1_hz`` over
    ``width`` s.
    """

    actuator: str
    kind: str
    start: float
    width: float
    amplitude_us: float
    repeat: int = 1
    period: float = 0.0
    f0_hz: float = 0.5
    f1_hz: float = 5.0

    def offset(self, t: float) -> float:
        """The PWM offset at time ``t``, us."""
        k = 0 if self.period <= 0 else int((t - self.start) // self.period)
        if t < self.start or k >= self.repeat:
            return 0.0
        tau = t - self.start - k * self.period
        if self.kind == "doublet":
            if tau < self.width:
                return self.amplitude_us
            return -self.amplitude_us if tau < 2 * self.width else 0.0
        if tau >= self.width:
            return 0.0
        rate = (self.f1_hz - self.f0_hz) / self.width
        return self.amplitude_us * math.sin(2 * math.pi * (self.f0_hz * tau
                                                            + 0.5 * rate * tau * tau))


@dataclass(frozen=True)
class Scenario:
    """One simulated test: initial condition, reference changes, what to measure."""

    name: str
    description: str
    duration: float
    initial_position: tuple[float, float, float]
    initial_euler: tuple[float, float, float]            # rad
    steps: tuple[ReferenceStep, ...]
    rate_limits: dict[str, float] = field(default_factory=dict)   # rad/s or m/s
    drift: bool = False
    altitude_drop: bool = False
    estimation: bool = False
    figure: str = ""
    source: str = ""
    wind: Wind | None = None                             # the [wind] table, None: calm
    excitations: tuple[Excitation, ...] = ()

    def initial_reference(self) -> dict[str, float]:
        """Reference values at t = 0: hold the initial position, level, initial yaw."""
        x, y, z = self.initial_position
        return {"roll": 0.0, "pitch": 0.0, "yaw": self.initial_euler[2], "x": x, "y": y, "z": z}


def _fail(src: str, key: str, msg: str) -> UserError:
    return UserError(f"{src}: {key}: {msg}")


def _number(src: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(src, key, f"expected a finite number, got {value!r}")
    return float(value)


def _vec3(src: str, key: str, value: object) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise _fail(src, key, f"expected a list of 3 numbers, got {value!r}")
    a, b, c = (_number(src, f"{key}[{i}]", v) for i, v in enumerate(value))
    return (a, b, c)


def parse_scenario(data: dict, src: str) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML ``data``; ``src`` names the file in errors."""
    known = {"name", "description", "duration", "figure", "initial", "step", "rate_limit",
             "metrics", "source", "wind", "excitation"}
    for key in data:
        if key not in known:
            raise _fail(src, key, f"unknown key (expected one of {', '.join(sorted(known))})")
    for key in ("name", "duration"):
        if key not in data:
            raise _fail(src, key, "missing")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise _fail(src, "name", "expected a non-empty string")
    duration = _number(src, "duration", data["duration"])
    if duration <= 0:
        raise _fail(src, "duration", "must be > 0")
    pos, eul = _initial(data, src)
    steps = _steps(data, src, duration)
    limits = _rate_limits(data, src)
    met = _metric_flags(data, src)
    wind = parse_wind(data["wind"], src, duration) if "wind" in data else None
    return Scenario(
        name=name, description=str(data.get("description", "")), duration=duration,
        initial_position=pos, initial_euler=eul, steps=tuple(steps), rate_limits=limits,
        drift=bool(met.get("drift", False)), altitude_drop=bool(met.get("altitude_drop", False)),
        estimation=bool(met.get("estimation", False)), figure=str(data.get("figure", "")),
        source=str(data.get("source", "")), wind=wind,
        excitations=tuple(_excitations(data, src, duration)))


#: keys of a [wind] table: (kind, lower bound, strict)
_WIND_KEYS = {"speed": ("number", 0.0, False), "from_deg": ("number", None, False),
              "turbulence": ("bool", None, False), "sigma": ("number", 0.0, False),
              "altitude": ("number", 0.0, True), "gust_speed": ("number", 0.0, False),
              "gust_from_deg": ("number", None, False), "gust_start": ("number", 0.0, False),
              "gust_duration": ("number", 0.0, True), "length": ("number", 0.0, False)}


def parse_wind(table: object, src: str, duration: float | None = None,
               key: str = "wind") -> Wind:
    """A [wind] table into :class:`~tiltquad_px4.model.wind.Wind` (speeds m/s, angles deg,
    times s); the gust's direction defaults to the wind's, its start must lie in the run."""
    if not isinstance(table, dict):
        raise _fail(src, key, "expected a table")
    values: dict = {}
    for k, v in table.items():
        if k not in _WIND_KEYS:
            raise _fail(src, f"{key}.{k}", f"unknown key (expected one of "
                        f"{', '.join(_WIND_KEYS)})")
        kind, low, strict = _WIND_KEYS[k]
        if kind == "bool":
            if not isinstance(v, bool):
                raise _fail(src, f"{key}.{k}", "expected true or false")
            values[k] = v
            continue
        x = _number(src, f"{key}.{k}", v)
        if low is not None and (x < low or (strict and x <= low)):
            raise _fail(src, f"{key}.{k}", f"must be {'>' if strict else '>='} {low:g}")
        values[k] = x
    values.setdefault("gust_from_deg", values.get("from_deg", 0.0))
    start = values.get("gust_start", 0.0)
    if duration is not None and start >= duration:
        raise _fail(src, f"{key}.gust_start", f"{start:g} s is outside the run "
                    f"(0 .. {duration:g} s)")
    return Wind(**values)


def _initial(data: dict, src: str) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """[initial]: NED position (default 1 m up) and Euler angles (deg in the file, rad out)."""
    init = data.get("initial", {})
    if not isinstance(init, dict):
        raise _fail(src, "initial", "expected a table")
    for key in init:
        if key not in ("position", "euler_deg"):
            raise _fail(src, f"initial.{key}", "unknown key (expected position, euler_deg)")
    pos = _vec3(src, "initial.position", init.get("position", [0.0, 0.0, -1.0]))
    eul = tuple(math.radians(v) for v in _vec3(src, "initial.euler_deg",
                                                 init.get("euler_deg", [0.0, 0.0, 0.0])))
    return pos, eul


def _steps(data: dict, src: str, duration: float) -> list[ReferenceStep]:
    """[[step]]: reference steps inside the run, angles in rad, in time order."""
    steps = []
    raw_steps = data.get("step", [])
    if not isinstance(raw_steps, list):
        raise _fail(src, "step", "expected an array of tables ([[step]])")
    for i, s in enumerate(raw_steps):
        key = f"step[{i}]"
        if not isinstance(s, dict):
            raise _fail(src, key, "expected a table")
        for k in s:
            if k not in ("time", "signal", "value"):
                raise _fail(src, f"{key}.{k}", "unknown key (expected time, signal, value)")
        for k in ("time", "signal", "value"):
            if k not in s:
                raise _fail(src, f"{key}.{k}", "missing")
        sig = s["signal"]
        if sig not in SIGNALS:
            raise _fail(src, f"{key}.signal", f"{sig!r} is not one of {', '.join(SIGNALS)}")
        t = _number(src, f"{key}.time", s["time"])
        if not 0.0 <= t < duration:
            raise _fail(src, f"{key}.time", f"{t:g} s is outside the run (0 .. {duration:g} s)")
        val = _number(src, f"{key}.value", s["value"])
        steps.append(ReferenceStep(t, sig, math.radians(val) if sig in ANGLE_SIGNALS else val))
    steps.sort(key=lambda st: st.time)
    return steps


_EXC_KEYS = ("actuator", "kind", "start", "width", "amplitude_us", "repeat", "period", "f0_hz",
             "f1_hz")


def _excitations(data: dict, src: str, duration: float) -> list[Excitation]:
    """[[excitation]]: additive actuator PWM excitations (the actuator's name is checked
    against the vehicle when the run starts)."""
    raw = data.get("excitation", [])
    if not isinstance(raw, list):
        raise _fail(src, "excitation", "expected an array of tables ([[excitation]])")
    out = []
    for i, e in enumerate(raw):
        key = f"excitation[{i}]"
        if not isinstance(e, dict):
            raise _fail(src, key, "expected a table")
        for k in e:
            if k not in _EXC_KEYS:
                raise _fail(src, f"{key}.{k}", f"unknown key (expected {', '.join(_EXC_KEYS)})")
        for k in ("actuator", "start", "width", "amplitude_us"):
            if k not in e:
                raise _fail(src, f"{key}.{k}", "missing")
        if not isinstance(e["actuator"], str) or not e["actuator"]:
            raise _fail(src, f"{key}.actuator", "expected an actuator name (motor1, phi2, ..)")
        kind = e.get("kind", "doublet")
        if kind not in EXCITATION_KINDS:
            raise _fail(src, f"{key}.kind", f"{kind!r} is not one of "
                        f"{', '.join(EXCITATION_KINDS)}")
        num = {k: _number(src, f"{key}.{k}", e[k]) for k in _EXC_KEYS[2:] if k in e}
        repeat = num.get("repeat", 1.0)
        if repeat < 1 or repeat != int(repeat):
            raise _fail(src, f"{key}.repeat", "must be a whole number >= 1")
        exc = Excitation(e["actuator"], kind, num["start"], num["width"], num["amplitude_us"],
                         int(repeat), num.get("period", 0.0), num.get("f0_hz", 0.5),
                         num.get("f1_hz", 5.0))
        _check_excitation(src, key, exc, duration)
        out.append(exc)
    return out


def _check_excitation(src: str, key: str, e: Excitation, duration: float) -> None:
    """Ranges of one excitation: inside the run, at most MAX_EXCITATION_US, no overlap of
    its own repeats."""
    if not 0.0 <= e.start < duration:
        raise _fail(src, f"{key}.start", f"{e.start:g} s is outside the run (0 .. {duration:g} s)")
    if e.width <= 0:
        raise _fail(src, f"{key}.width", "must be > 0")
    if not 0 < abs(e.amplitude_us) <= MAX_EXCITATION_US:
        raise _fail(src, f"{key}.amplitude_us", f"{e.amplitude_us:g} us is outside "
                    f"(0, {MAX_EXCITATION_US:g}] in magnitude")
    length = 2 * e.width if e.kind == "doublet" else e.width
    if e.repeat > 1 and e.period < length:
        raise _fail(src, f"{key}.period", f"{e.period:g} s is shorter than one {e.kind} "
                    f"({length:g} s)")
    if not 0 < e.f0_hz <= e.f1_hz:
        raise _fail(src, f"{key}.f0_hz", "expected 0 < f0_hz <= f1_hz")


def _rate_limits(data: dict, src: str) -> dict[str, float]:
    """[rate_limit]: positive rate limits per signal (deg/s in the file for angles, rad/s out)."""
    limits = {}
    raw_lim = data.get("rate_limit", {})
    if not isinstance(raw_lim, dict):
        raise _fail(src, "rate_limit", "expected a table")
    for sig, val in raw_lim.items():
        if sig not in SIGNALS:
            raise _fail(src, f"rate_limit.{sig}", f"not one of {', '.join(SIGNALS)}")
        v = _number(src, f"rate_limit.{sig}", val)
        if v <= 0:
            raise _fail(src, f"rate_limit.{sig}", "must be > 0")
        limits[sig] = math.radians(v) if sig in ANGLE_SIGNALS else v
    return limits


def _metric_flags(data: dict, src: str) -> dict:
    """[metrics]: which optional metrics the run reports (true/false each)."""
    met = data.get("metrics", {})
    if not isinstance(met, dict):
        raise _fail(src, "metrics", "expected a table")
    for k, v in met.items():
        if k not in ("drift", "altitude_drop", "estimation"):
            raise _fail(src, f"metrics.{k}", "unknown key (expected drift, altitude_drop, "
                        "estimation)")
        if not isinstance(v, bool):
            raise _fail(src, f"metrics.{k}", "expected true or false")
    return met


def scenario_text(name_or_path: str | Path) -> tuple[str, str]:
    """The TOML text of a built-in scenario or a scenario file, and its name for messages."""
    s = str(name_or_path)
    if s in BUILTIN or s in TOOL_SCENARIOS:
        text = resources.files(__package__).joinpath(f"{s}.toml").read_text(encoding="utf-8")
        return text, f"{s}.toml (built-in)"
    path = Path(s)
    if not path.is_file():
        raise UserError(f"{s}: no such scenario (built-in: "
                        f"{', '.join(BUILTIN + TOOL_SCENARIOS)}) or file")
    return path.read_text(encoding="utf-8"), str(path)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a scenario TOML file; raises UserError on bad input."""
    text, src = scenario_text(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{src}: {exc}") from None
    return parse_scenario(data, src)
