"""Vehicle description: typed, validated parameters loaded from a TOML file; no physics.

A vehicle is a rigid body with a list of rotors. Each rotor has a position, a spin direction, a
propeller (eqs. 2.3.10-2.3.11), a motor (eq. 2.3.4) and zero, one or two tilt axes, each driven
by a named servo (eq. 2.3.5). The built-in ALIV3 (``aliv3``) is one instance, shipped as
``tiltquad_px4/vehicles/aliv3.toml``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError

__all__ = ["Accelerometer", "Barometer", "builtin_vehicles", "Drag", "Gps", "Gyroscope",
           "LandingGear", "load_vehicle", "Magnetometer", "Motor", "parse_vehicle", "Propeller",
           "Rotor", "Sensors", "Servo", "SPINS", "Tilt", "TILT_MODELS", "Vec3", "Vehicle",
           "vehicle_to_dict", "vehicle_to_toml"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Vec3 = tuple[float, float, float]

TILT_MODELS = ("none", "thesis", "gimbal")
SPINS = ("cw", "ccw")


@dataclass(frozen=True)
class Propeller:
    """Fixed-pitch propeller: T = kt w^2, Q = kq w^2 (eqs. 2.3.10-2.3.11)."""

    name: str
    kt: float  #: thrust coefficient, N s^2
    kq: float  #: torque coefficient, N m s^2
    radius: float  #: m


@dataclass(frozen=True)
class Motor:
    """DC motor and ESC: first-order speed response to PWM (eq. 2.3.4, section 2.7.1)."""

    name: str
    pwm_min: float  #: us, saturation
    pwm_max: float  #: us, saturation
    pwm_zero: float  #: us; steady state w = gain (pwm - pwm_zero)
    dead_zone_us: float  #: us; below this PWM the motor is stopped
    gain: float  #: Kd, rad/s per us
    time_constant: float  #: tau, s
    pwm_resolution: float  #: us (1 = integer PWM; 0 = continuous)


@dataclass(frozen=True)
class Servo:
    """Tilt servo: first-order angle response to PWM with limits (eq. 2.3.5, section 2.7.2)."""

    name: str
    pwm_min: float  #: us
    pwm_max: float  #: us
    pwm_trim: float  #: us at zero angle
    gain: float  #: Ks, rad per us (its sign sets the direction)
    angle_min_deg: float
    angle_max_deg: float
    dead_band_us: float  #: command changes smaller than this are ignored
    time_constant: float  #: tau, s
    rate_limit_deg_s: float  #: datasheet speed
    pwm_resolution: float  #: us

    @property
    def angle_min(self) -> float:
        """Lower angle limit, rad."""
        return math.radians(self.angle_min_deg)

    @property
    def angle_max(self) -> float:
        """Upper angle limit, rad."""
        return math.radians(self.angle_max_deg)

    @property
    def rate_limit(self) -> float:
        """Rate limit, rad/s."""
        return math.radians(self.rate_limit_deg_s)


@dataclass(frozen=True)
class Tilt:
    """One tilt axis of a rotor (body frame unit vector) and the servo that drives it."""

    servo: str
    axis: Vec3


@dataclass(frozen=True)
class Rotor:
    """A motor-propeller set at ``position`` (m, FRD from the CG)."""

    name: str
    position: Vec3
    thrust_axis: Vec3  #: thrust direction at zero tilt (unit, body frame)
    spin: str  #: "cw" or "ccw" seen from above; a "ccw" rotor yaws the body right
    propeller: Propeller
    motor: Motor
    tilt_model: str  #: "none", "thesis" (eq. 2.5.14) or "gimbal" (exact rotations)
    tilts: tuple[Tilt, ...]


@dataclass(frozen=True)
class Accelerometer:
    """Accelerometer (eq. 2.6.2); noise per sample = noise_density * sqrt(bandwidth)."""

    position: Vec3  #: m, FRD from the CG (lever arm)
    range: float  #: m/s^2, symmetric saturation
    noise_density: float  #: m/s^2/sqrt(Hz)
    bandwidth: float  #: Hz
    resolution: float  #: m/s^2
    rate: float  #: Hz


@dataclass(frozen=True)
class Gyroscope:
    """Gyroscope (eq. 2.6.4)."""

    range: float  #: rad/s
    noise_density: float  #: rad/s/sqrt(Hz)
    bandwidth: float  #: Hz
    resolution: float  #: rad/s
    rate: float  #: Hz
    bias: Vec3  #: rad/s


@dataclass(frozen=True)
class Magnetometer:
    """Magnetometer (eq. 2.6.5)."""

    range: float  #: gauss
    noise_rms: float  #: gauss
    resolution: float  #: gauss
    rate: float  #: Hz
    field_ned: Vec3  #: earth field at the site, gauss, NED


@dataclass(frozen=True)
class Barometer:
    """Barometer (eq. 2.6.6)."""

    range_min: float  #: Pa
    range_max: float  #: Pa
    noise_rms: float  #: Pa
    resolution: float  #: Pa
    rate: float  #: Hz
    sea_level_pressure: float  #: p0, Pa


@dataclass(frozen=True)
class Gps:
    """GPS receiver: position/velocity with white noise, delivered ``delay`` seconds late."""

    rate: float  #: Hz
    delay: float  #: s
    position_noise: Vec3  #: m, 1 sigma, N E D
    velocity_noise: float  #: m/s, 1 sigma


@dataclass(frozen=True)
class Sensors:
    """The sensor suite of the autopilot (section 2.6, 3.4)."""

    accelerometer: Accelerometer
    gyroscope: Gyroscope
    magnetometer: Magnetometer
    barometer: Barometer
    gps: Gps


@dataclass(frozen=True)
class Drag:
    """Quadratic body drag on the air-relative velocity, per body axis (no moment).

    F_i = -1/2 rho c_d A_i |v_i| v_i for the body axes i = x, y, z (FRD), v the velocity of
    the body relative to the air; ``area`` (A_x, A_y, A_z) [m^2] is the area seen along each
    axis, ``cd`` the drag coefficient, ``air_density`` rho [kg/m^3].  Zero areas: no drag.
    """

    cd: float = 0.0
    area: Vec3 = (0.0, 0.0, 0.0)
    air_density: float = 1.225

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """1/2 rho c_d A_i per body axis [kg/m]."""
        k = 0.5 * self.air_density * self.cd
        return (k * self.area[0], k * self.area[1], k * self.area[2])


@dataclass(frozen=True)
class LandingGear:
    """Compliant legs: a spring-damper along the world vertical at each foot, viscous lateral
    friction capped by Coulomb's law (section 2.5's rigid body resting on its feet).

    The vehicle rests level at z = 0 on legs compressed by the static deflection
    m g / (n_legs stiffness); its feet first touch the ground that much higher.
    """

    legs: tuple[Vec3, ...]  #: m, FRD from the CG: the feet
    stiffness: float  #: N/m, per leg
    damping: float  #: N s/m, per leg
    friction: float  #: Coulomb coefficient: lateral force <= friction * normal force
    lateral_damping: float  #: N s/m, per leg: the viscous lateral force below that cap


@dataclass(frozen=True)
class Vehicle:
    """A complete, validated vehicle description."""

    name: str
    description: str
    mass: float  #: kg
    inertia_matrix: tuple[Vec3, Vec3, Vec3]  #: kg m^2, body frame
    gravity: float  #: m/s^2
    rotors: tuple[Rotor, ...]
    servos: tuple[Servo, ...]
    sensors: Sensors
    drag: Drag = Drag()  #: body drag (the [drag] table; none when absent)
    landing_gear: LandingGear | None = None  #: None: a rigid ground

    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix (3x3), kg m^2."""
        return np.array(self.inertia_matrix, dtype=float)

    @property
    def n_motors(self) -> int:
        return len(self.rotors)

    @property
    def n_servos(self) -> int:
        return len(self.servos)

    @property
    def n_actuators(self) -> int:
        return len(self.rotors) + len(self.servos)

    @property
    def actuator_names(self) -> list[str]:
        """Motors then servos, in output order: ``motor1..motorN`` then the servo names."""
        return [f"motor{r.name}" for r in self.rotors] + [s.name for s in self.servos]

    def servo_index(self, name: str) -> int:
        """Index of servo ``name`` among the servos."""
        for i, s in enumerate(self.servos):
            if s.name == name:
                return i
        raise KeyError(name)


# --------------------------------------------------------------------------- loading


class _Reader:
    """Reads one TOML table, checking types, and reports unknown keys; errors name the key."""

    def __init__(self, source: str, path: str, table: Any):
        self.source = source
        self.path = path
        if not isinstance(table, dict):
            self.fail(path, f"must be a table, got {_tname(table)}")
        self.table = table
        self.used: set[str] = set()

    def fail(self, key: str, problem: str) -> None:
        raise UserError(f"{self.source}: {key}: {problem}")

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def raw(self, name: str) -> Any:
        if name not in self.table:
            self.fail(self.key(name), "missing key")
        self.used.add(name)
        return self.table[name]

    def string(self, name: str) -> str:
        v = self.raw(name)
        if not isinstance(v, str):
            self.fail(self.key(name), f"must be a string, got {_tname(v)}")
        return v

    def choice(self, name: str, options) -> str:
        """A string that must be one of ``options``."""
        v = self.string(name)
        if v not in options:
            self.fail(self.key(name), f"must be one of {', '.join(options)}, got {v!r}")
        return v

    def reference(self, name: str, known, table: str) -> str:
        """A string naming an entry of the ``[table]`` section (``known``: its names)."""
        v = self.string(name)
        if v not in known:
            self.fail(self.key(name), f"no {name} named {v!r} in [{table}]")
        return v

    def number(self, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
        v = self.raw(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(self.key(name), f"must be a number, got {_tname(v)}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(self.key(name), "must be finite")
        if positive and v <= 0:
            self.fail(self.key(name), f"must be > 0, got {v:g}")
        if nonneg and v < 0:
            self.fail(self.key(name), f"must be >= 0, got {v:g}")
        return v

    def vector(self, name: str, n: int = 3, *, unit: bool = False, nonneg: bool = False) -> Vec3:
        v = self.raw(name)
        key = self.key(name)
        if not isinstance(v, list) or len(v) != n:
            self.fail(key, f"must be a list of {n} numbers, got {_tname(v)}")
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                self.fail(key, f"must be a list of {n} finite numbers")
            if nonneg and x < 0:
                self.fail(key, f"entries must be >= 0, got {x:g}")
            out.append(float(x))
        if unit:
            norm = math.sqrt(sum(x * x for x in out))
            if norm < 1e-9:
                self.fail(key, "must be a non-zero direction")
            if abs(norm - 1.0) > 1e-12:
                out = [x / norm for x in out]
        return tuple(out)  # type: ignore[return-value]

    def table_at(self, name: str) -> _Reader:
        return _Reader(self.source, self.key(name), self.raw(name))

    def done(self) -> None:
        extra = sorted(set(self.table) - self.used)
        if extra:
            self.fail(self.key(extra[0]), "unknown key")


def _tname(v: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(v), type(v).__name__
    )


#: the checked reader of one TOML table (errors name the file and the dotted key), for the
#: other TOML files read the same way (campaign files)
TableReader = _Reader


def _read_dataclass(r: _Reader, cls: type, **extra: Any) -> Any:
    """Read the numeric fields of ``cls`` (float or Vec3) from table ``r``."""
    values: dict[str, Any] = dict(extra)
    for f in fields(cls):
        if f.name in values:
            continue
        if f.type in ("Vec3", Vec3):
            values[f.name] = r.vector(f.name)
        else:
            values[f.name] = r.number(f.name)
    r.done()
    return cls(**values)


def _read_propeller(r: _Reader, name: str) -> Propeller:
    p = _read_dataclass(r, Propeller, name=name)
    if p.kt <= 0:
        r.fail(r.key("kt"), f"must be > 0, got {p.kt:g}")
    if p.kq < 0:
        r.fail(r.key("kq"), f"must be >= 0, got {p.kq:g}")
    if p.radius <= 0:
        r.fail(r.key("radius"), f"must be > 0, got {p.radius:g}")
    return p


def _read_motor(r: _Reader, name: str) -> Motor:
    m = _read_dataclass(r, Motor, name=name)
    if m.pwm_min >= m.pwm_max:
        r.fail(r.key("pwm_max"), f"PWM range is empty ({m.pwm_min:g} .. {m.pwm_max:g})")
    if m.gain <= 0:
        r.fail(r.key("gain"), f"must be > 0, got {m.gain:g}")
    if m.time_constant <= 0:
        r.fail(r.key("time_constant"), f"must be > 0, got {m.time_constant:g}")
    if m.pwm_resolution < 0:
        r.fail(r.key("pwm_resolution"), "must be >= 0")
    if not m.pwm_min <= m.dead_zone_us < m.pwm_max:
        r.fail(r.key("dead_zone_us"), "must lie in [pwm_min, pwm_max)")
    return m


def _read_servo(r: _Reader, name: str) -> Servo:
    s = _read_dataclass(r, Servo, name=name)
    if s.pwm_min >= s.pwm_max:
        r.fail(r.key("pwm_max"), f"PWM range is empty ({s.pwm_min:g} .. {s.pwm_max:g})")
    if not s.pwm_min <= s.pwm_trim <= s.pwm_max:
        r.fail(r.key("pwm_trim"), "must lie in [pwm_min, pwm_max]")
    if s.gain == 0:
        r.fail(r.key("gain"), "must not be zero")
    if s.angle_min_deg >= s.angle_max_deg:
        r.fail(
            r.key("angle_max_deg"),
            f"servo range is empty ({s.angle_min_deg:g} .. {s.angle_max_deg:g} deg)",
        )
    for key in ("dead_band_us", "pwm_resolution"):
        if getattr(s, key) < 0:
            r.fail(r.key(key), "must be >= 0")
    for key in ("time_constant", "rate_limit_deg_s"):
        if getattr(s, key) <= 0:
            r.fail(r.key(key), f"must be > 0, got {getattr(s, key):g}")
    return s


def _read_rotor(
    r: _Reader,
    propellers: dict[str, Propeller],
    motors: dict[str, Motor],
    servos: dict[str, Servo],
) -> Rotor:
    name = r.string("name")
    position = r.vector("position")
    thrust_axis = r.vector("thrust_axis", unit=True)
    spin = r.choice("spin", SPINS)
    prop = r.reference("propeller", propellers, "propellers")
    motor = r.reference("motor", motors, "motors")
    model = r.choice("tilt_model", TILT_MODELS)
    raw_tilts = r.raw("tilts")
    if not isinstance(raw_tilts, list):
        r.fail(r.key("tilts"), f"must be a list of tables, got {_tname(raw_tilts)}")
    tilts = []
    for i, t in enumerate(raw_tilts):
        tr = _Reader(r.source, f"{r.key('tilts')}[{i}]", t)
        servo = tr.reference("servo", servos, "servos")
        tilts.append(Tilt(servo=servo, axis=tr.vector("axis", unit=True)))
        tr.done()
    r.done()
    key = r.key("tilts")
    if len(tilts) > 2:
        r.fail(key, "a rotor has at most two tilt axes")
    if model == "none" and tilts:
        r.fail(r.key("tilt_model"), '"none" but the rotor lists tilts; use "gimbal" or "thesis"')
    if model != "none" and not tilts:
        r.fail(key, f'tilt_model is "{model}" but no tilt is listed')
    if model == "thesis":
        axes = [t.axis for t in tilts]
        if axes != [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)] or thrust_axis != (0.0, 0.0, -1.0):
            r.fail(
                key,
                'tilt_model "thesis" (eq. 2.5.14) needs thrust_axis [0, 0, -1] and two tilts, '
                "about [1, 0, 0] (phi) then [0, 1, 0] (theta)",
            )
    return Rotor(
        name=name,
        position=position,
        thrust_axis=thrust_axis,
        spin=spin,
        propeller=propellers[prop],
        motor=motors[motor],
        tilt_model=model,
        tilts=tuple(tilts),
    )


def _read_inertia(r: _Reader) -> tuple[Vec3, Vec3, Vec3]:
    v = r.raw("inertia")
    key = r.key("inertia")
    ok = isinstance(v, list) and all(
        not isinstance(x, bool) and isinstance(x, (int, float)) for x in v
    )
    if ok and len(v) == 3:
        m = np.diag([float(x) for x in v])
    elif (
        isinstance(v, list)
        and len(v) == 3
        and all(isinstance(row, list) and len(row) == 3 for row in v)
        and all(not isinstance(x, bool) and isinstance(x, (int, float)) for row in v for x in row)
    ):
        m = np.array(v, dtype=float)
    else:
        r.fail(key, "must be [Ixx, Iyy, Izz] or a 3x3 list of numbers")
    if not np.all(np.isfinite(m)) or not np.allclose(m, m.T, rtol=0, atol=1e-15):
        r.fail(key, "must be finite and symmetric")
    if np.any(np.diag(m) <= 0) or np.any(np.linalg.eigvalsh(m) <= 0):
        r.fail(key, "must be positive definite (moments of inertia > 0)")
    return tuple(tuple(float(x) for x in row) for row in m)  # type: ignore[return-value]


def parse_vehicle(data: dict[str, Any], source: str) -> Vehicle:
    """Validate a parsed TOML document and build a :class:`Vehicle`.

    Raises
    ------
    UserError
        Naming ``source``, the key and the problem, for an unknown or missing key, a wrong
        type or a non-physical value.
    """
    r = _Reader(source, "", data)
    name = r.string("name")
    description = r.string("description")
    mass = r.number("mass", positive=True)
    inertia = _read_inertia(r)
    gravity = r.number("gravity", positive=True)

    propellers = _named_tables(r, "propellers", _read_propeller)
    motors = _named_tables(r, "motors", _read_motor)
    servos: dict[str, Servo] = {}
    if "servos" in data:
        servos = _named_tables(r, "servos", _read_servo)
    rotors = _read_rotors(r, propellers, motors, servos)
    sensors = _read_sensors(r)
    drag = _read_drag(r) if "drag" in data else Drag()
    gear = _read_landing_gear(r.table_at("landing_gear")) if "landing_gear" in data else None
    b = sensors.barometer
    if b.range_min >= b.range_max:
        r.fail("sensors.barometer.range_max", "barometer range is empty")
    r.done()
    return Vehicle(name=name, description=description, mass=mass, inertia_matrix=inertia,
                   gravity=gravity, rotors=rotors, servos=tuple(servos.values()), sensors=sensors,
                   drag=drag, landing_gear=gear)


def _named_tables(r: _Reader, key: str, read: Any) -> dict[str, Any]:
    """The sub-tables of table ``key``, each read by ``read(reader, name)``; at least one."""
    t = r.table_at(key)
    out = {}
    for n in t.table:
        out[n] = read(t.table_at(n), n)
    t.used.update(t.table)
    t.done()
    if not out:
        r.fail(key, "needs at least one entry")
    return out


def _read_rotors(r: _Reader, propellers: dict[str, Any], motors: dict[str, Any],
                 servos: dict[str, Servo]) -> tuple[Rotor, ...]:
    """The [[rotors]] array: unique names, and every servo driving some rotor's tilt."""
    raw_rotors = r.raw("rotors")
    if not isinstance(raw_rotors, list) or not raw_rotors:
        r.fail("rotors", "must be a non-empty array of tables ([[rotors]])")
    rotors = tuple(
        _read_rotor(_Reader(r.source, f"rotors[{i}]", t), propellers, motors, servos)
        for i, t in enumerate(raw_rotors)
    )
    names = [ro.name for ro in rotors]
    if len(set(names)) != len(names):
        r.fail("rotors", "rotor names must be unique")
    used = {t.servo for ro in rotors for t in ro.tilts}
    for sname in servos:
        if sname not in used:
            r.fail(f"servos.{sname}", "this servo drives no tilt axis of any rotor")
    return rotors


def _read_sensors(r: _Reader) -> Sensors:
    """The [sensors] table; rates, ranges and noise must not be negative (some not zero)."""
    s = r.table_at("sensors")
    sensors = Sensors(
        accelerometer=_read_dataclass(s.table_at("accelerometer"), Accelerometer),
        gyroscope=_read_dataclass(s.table_at("gyroscope"), Gyroscope),
        magnetometer=_read_dataclass(s.table_at("magnetometer"), Magnetometer),
        barometer=_read_dataclass(s.table_at("barometer"), Barometer),
        gps=_read_dataclass(s.table_at("gps"), Gps),
    )
    s.done()
    for sec, obj in vars(sensors).items():
        for f in fields(obj):
            val = getattr(obj, f.name)
            if f.name in ("position", "bias", "field_ned"):
                continue
            vals = val if isinstance(val, tuple) else (val,)
            strictly = f.name in ("range", "rate", "bandwidth", "range_max", "sea_level_pressure")
            for x in vals:
                if x < 0 or (strictly and x <= 0):
                    r.fail(f"sensors.{sec}.{f.name}", f"must be {'>' if strictly else '>='} 0")
    return sensors


def _read_drag(r: _Reader) -> Drag:
    """The optional [drag] table: c_d >= 0, areas >= 0 [m^2], air density > 0 [kg/m^3]."""
    t = r.table_at("drag")
    d = Drag(cd=t.number("cd", nonneg=True), area=t.vector("area", nonneg=True),
             air_density=t.number("air_density", positive=True))
    t.done()
    return d
def _read_landing_gear(r: _Reader) -> LandingGear:
    """The [landing_gear] table: at least three feet, not all on one line; a stiff spring,
    the rest >= 0."""
    raw = r.raw("legs")
    key = r.key("legs")
    if not isinstance(raw, list) or len(raw) < 3:
        r.fail(key, f"must be a list of at least 3 feet [x, y, z], got {_tname(raw)}")
    legs = []
    for i, leg in enumerate(raw):
        lr = _Reader(r.source, "", {f"{key}[{i}]": leg})
        legs.append(lr.vector(f"{key}[{i}]"))
    xy = np.array(legs)[:, :2]
    if np.linalg.matrix_rank(xy - xy.mean(axis=0), tol=1e-6) < 2:
        r.fail(key, "the feet must not all lie on one line (seen from above)")
    gear = LandingGear(legs=tuple(legs), stiffness=r.number("stiffness", positive=True),
                       damping=r.number("damping", nonneg=True),
                       friction=r.number("friction", nonneg=True),
                       lateral_damping=r.number("lateral_damping", nonneg=True))
    r.done()
    return gear


def builtin_vehicles() -> list[str]:
    """Names of the vehicles shipped with the package."""
    files = resources.files("tiltquad_px4").joinpath("vehicles").iterdir()
    return sorted(p.name[:-5] for p in files if p.name.endswith(".toml"))


def load_vehicle(spec: str | Path) -> Vehicle:
    """Load a built-in vehicle by name (e.g. ``"aliv3"``) or a vehicle TOML file by path.

    Raises
    ------
    UserError
        If the vehicle is unknown, the file unreadable, or its content invalid.
    """
    spec = str(spec)
    if spec in builtin_vehicles():
        res = resources.files("tiltquad_px4").joinpath("vehicles", f"{spec}.toml")
        return parse_vehicle(_parse_toml(res.read_text(encoding="utf-8"), spec), spec)
    path = Path(spec)
    if not path.is_file():
        raise UserError(
            f"{spec}: no such vehicle file, and not a built-in vehicle "
            f"({', '.join(builtin_vehicles())})"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{spec}: cannot read: {exc}") from None
    return parse_vehicle(_parse_toml(text, spec), spec)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: not valid TOML: {exc}") from None


# --------------------------------------------------------------------------- writing


def vehicle_to_dict(v: Vehicle) -> dict[str, Any]:
    """The TOML document (as a dict) that :func:`parse_vehicle` reads back to ``v``."""
    inertia = np.array(v.inertia_matrix)
    if np.count_nonzero(inertia - np.diag(np.diag(inertia))) == 0:
        inertia_out: Any = [float(x) for x in np.diag(inertia)]
    else:
        inertia_out = [list(row) for row in v.inertia_matrix]

    def plain(obj: Any, skip: tuple[str, ...] = ("name",)) -> dict[str, Any]:
        out = {}
        for f in fields(obj):
            if f.name in skip:
                continue
            val = getattr(obj, f.name)
            out[f.name] = list(val) if isinstance(val, tuple) else val
        return out

    props = {r.propeller.name: plain(r.propeller) for r in v.rotors}
    motors = {r.motor.name: plain(r.motor) for r in v.rotors}
    doc: dict[str, Any] = {
        "name": v.name,
        "description": v.description,
        "mass": v.mass,
        "inertia": inertia_out,
        "gravity": v.gravity,
        "propellers": props,
        "motors": motors,
    }
    if v.servos:
        doc["servos"] = {s.name: plain(s) for s in v.servos}
    doc["rotors"] = [
        {
            "name": r.name,
            "position": list(r.position),
            "thrust_axis": list(r.thrust_axis),
            "spin": r.spin,
            "propeller": r.propeller.name,
            "motor": r.motor.name,
            "tilt_model": r.tilt_model,
            "tilts": [{"servo": t.servo, "axis": list(t.axis)} for t in r.tilts],
        }
        for r in v.rotors
    ]
    doc["sensors"] = {k: plain(s, skip=()) for k, s in vars(v.sensors).items()}
    if v.drag != Drag():
        doc["drag"] = plain(v.drag, skip=())
    if v.landing_gear is not None:
        g = plain(v.landing_gear, skip=())
        g["legs"] = [list(leg) for leg in v.landing_gear.legs]
        doc["landing_gear"] = g
    return doc


def vehicle_to_toml(v: Vehicle) -> str:
    """A complete TOML text for ``v`` (loads back to an equal vehicle)."""
    import tomli_w

    return tomli_w.dumps(vehicle_to_dict(v))
