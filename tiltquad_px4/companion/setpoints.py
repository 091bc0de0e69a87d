"""Set-point sources of the companion: a scripted manoeuvre, a TOML waypoint list, or
SET_POSITION_TARGET_LOCAL_NED forwarded from a ground station.

Scripted and waypoint set-points are relative to where the vehicle was (NED position and
yaw) when the companion took control; forwarded ones are PX4's local NED frame as sent.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

from tiltquad_px4.companion.lateral import Setpoint
from tiltquad_px4.errors import UserError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["ForwardedSource", "LEVEL_TRANSLATION", "MANEUVERS", "Origin", "read_waypoints",
           "ScriptedSource", "Step", "WAYPOINT_KEYS"]


@dataclass(frozen=True)
class Step:
    """One held set-point, relative to the origin: metres north/east (NED x, y), metres up,
    yaw change (deg), held for ``hold_s`` seconds."""

    label: str
    dx: float
    dy: float
    hold_s: float = 10.0
    dup: float = 0.0
    dyaw_deg: float = 0.0


_D = 2.0 / math.sqrt(2.0)
#: the level-core lateral steps: 2 m in x, 2 m in y, a 2 m 45 deg diagonal, each and back,
#: first with the yaw held, then the same with the vehicle yawed by 90 deg; each held 10 s
LEVEL_TRANSLATION: tuple[Step, ...] = tuple(
    s for yaw in (0.0, 90.0) for s in (
        *([Step("yaw 90 deg", 0.0, 0.0, 10.0, 0.0, yaw)] if yaw else []),
        Step(f"x +2 m, yaw {yaw:g}", 2.0, 0.0, 10.0, 0.0, yaw),
        Step(f"back, yaw {yaw:g}", 0.0, 0.0, 10.0, 0.0, yaw),
        Step(f"y +2 m, yaw {yaw:g}", 0.0, 2.0, 10.0, 0.0, yaw),
        Step(f"back, yaw {yaw:g}", 0.0, 0.0, 10.0, 0.0, yaw),
        Step(f"diagonal 45 deg 2 m, yaw {yaw:g}", _D, _D, 10.0, 0.0, yaw),
        Step(f"back, yaw {yaw:g}", 0.0, 0.0, 10.0, 0.0, yaw)))

#: scripted manoeuvres by name
MANEUVERS: dict[str, tuple[Step, ...]] = {
    "level-translation": LEVEL_TRANSLATION,
    "hover": (Step("hold", 0.0, 0.0, 10.0),),
    "step-x": (Step("x +1 m", 1.0, 0.0, 10.0),),
}


@dataclass(frozen=True)
class Origin:
    """Where the vehicle was when the companion took control (NED m, yaw rad)."""

    x: float
    y: float
    z: float
    yaw: float

    def place(self, step: Step) -> Setpoint:
        """The absolute set-point of ``step`` (its offsets are in the NED frame)."""
        return Setpoint(self.x + step.dx, self.y + step.dy, self.z - step.dup,
                        self.yaw + math.radians(step.dyaw_deg))


class ScriptedSource:
    """Steps held one after the other from the moment the companion takes control."""

    def __init__(self, steps: tuple[Step, ...] | list[Step], name: str = "waypoints") -> None:
        self.steps = tuple(steps)
        self.name = name
        self.duration = sum(s.hold_s for s in self.steps)

    def step_at(self, t: float) -> tuple[int, Step]:
        """Index and step in force ``t`` s after the start (the last one after the end)."""
        end = 0.0
        for i, s in enumerate(self.steps):
            end += s.hold_s
            if t < end:
                return i, s
        return len(self.steps) - 1, self.steps[-1]

    def setpoint(self, t: float, origin: Origin) -> Setpoint:
        """The set-point ``t`` s after the start."""
        return origin.place(self.step_at(t)[1])

    def done(self, t: float) -> bool:
        """All steps were held."""
        return t >= self.duration


class ForwardedSource:
    """The newest SET_POSITION_TARGET_LOCAL_NED of a ground station (PX4 local NED frame):
    its x, y and, where given, z and yaw (otherwise the origin's)."""

    name = "forwarded"
    duration = math.inf

    def __init__(self) -> None:
        self.latest: tuple[float, float, float | None, float | None] | None = None

    def on_message(self, m) -> None:
        """Take a SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, x and y given)."""
        mask = int(m.type_mask)
        if int(m.coordinate_frame) != 1 or mask & 0b11:
            return
        vals = (float(m.x), float(m.y), None if mask & 4 else float(m.z),
                None if mask & 1024 else float(m.yaw))
        if all(v is None or math.isfinite(v) for v in vals):
            self.latest = vals

    def setpoint(self, t: float, origin: Origin) -> Setpoint:
        """The forwarded set-point, or the origin before the first one."""
        if self.latest is None:
            return Setpoint(origin.x, origin.y, origin.z, origin.yaw)
        x, y, z, yaw = self.latest
        return Setpoint(x, y, origin.z if z is None else z, origin.yaw if yaw is None else yaw)

    def done(self, t: float) -> bool:
        """Never: it follows the ground station until stopped."""
        return False


#: keys of a ``[[waypoint]]`` table: required x, y; optional up, yaw_deg, hold_s
WAYPOINT_KEYS = ("x", "y", "up", "yaw_deg", "hold_s")


def _number(path: Path, where: str, key: str, value, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise UserError(f"{path}: {where}.{key}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise UserError(f"{path}: {where}.{key}: must be > 0, got {value!r}")
    return float(value)


def read_waypoints(path: str | Path) -> ScriptedSource:
    """The ``[[waypoint]]`` list of a TOML file (see the companion guide for the format).

    Raises
    ------
    UserError
        A missing or unreadable file, bad TOML, an unknown key or a bad value; the message
        names the file and the key.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such waypoint file") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: not a TOML file: {exc}") from None
    unknown = [k for k in data if k != "waypoint"]
    if unknown:
        raise UserError(f"{path}: {unknown[0]}: unknown key (expected [[waypoint]] tables)")
    wps = data.get("waypoint")
    if not isinstance(wps, list) or not wps or not all(isinstance(w, dict) for w in wps):
        raise UserError(f"{path}: waypoint: expected at least one [[waypoint]] table")
    steps = []
    for i, w in enumerate(wps):
        where = f"waypoint[{i}]"
        bad = [k for k in w if k not in WAYPOINT_KEYS]
        if bad:
            raise UserError(f"{path}: {where}.{bad[0]}: unknown key (known: "
                            f"{', '.join(WAYPOINT_KEYS)})")
        for k in ("x", "y"):
            if k not in w:
                raise UserError(f"{path}: {where}.{k}: missing")
        steps.append(Step(f"waypoint {i}", _number(path, where, "x", w["x"]),
                          _number(path, where, "y", w["y"]),
                          _number(path, where, "hold_s", w.get("hold_s", 10.0), positive=True),
                          _number(path, where, "up", w.get("up", 0.0)),
                          _number(path, where, "yaw_deg", w.get("yaw_deg", 0.0))))
    return ScriptedSource(steps, name=str(path))
