"""The vehicle in Foxglove's 3D panel: frames, a simple scene, the trajectory and the reference.

:class:`VehicleScene` watches the messages of a run (the true state, the servo PWM commands,
the references) and derives the well-known messages of :mod:`.wellknown` from them:

* ``/tf`` (``foxglove.FrameTransforms``): ``map`` (z up) -> ``world`` (NED) -> ``body`` (FRD,
  the true position and attitude) -> ``rotor/<name>`` (at the rotor's position, its z axis
  along the rotor's thrust direction for the servos' steady-state angles: eq. 2.3.5 for the
  angle of a PWM command and :func:`~tiltquad_px4.model.dynamics.thrust_direction`, eq. 2.5.14
  or the gimbal composition, for the direction);
* ``/scene`` (``foxglove.SceneUpdate``): the body as a cube, the arms as lines, each rotor's
  disc as a cylinder in its frame;
* ``/trajectory`` and ``/reference/path`` (``foxglove.PosesInFrame`` in ``world``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tiltquad_px4.model.actuators import servo_angle_target, servo_hold, servo_row
from tiltquad_px4.model.dynamics import PlantArrays, thrust_direction
from tiltquad_px4.model.rotations import quaternion_of
from tiltquad_px4.recording.wellknown import SCENE_TOPICS, stamp

__all__ = ["SCENE_TOPICS", "SceneRates", "VehicleScene", "euler_quaternion", "arc_quaternion"]


#: rotation of the NED world frame in the z-up ``map`` frame: 180 degrees about x
_MAP_TO_NED = {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0}
_ZERO = {"x": 0.0, "y": 0.0, "z": 0.0}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@dataclass(frozen=True)
class SceneRates:
    """How often (simulated time) the scene's messages are written.

    Parameters
    ----------
    transform_hz : float
        ``/tf``.
    scene_period_s : float
        ``/scene`` (drawn again so a seek anywhere shows it).
    path_sample_hz : float
        Samples of the trajectory and the reference path.
    path_period_s : float
        ``/trajectory`` and ``/reference/path``.
    path_max : int
        Most recent samples kept in a path.
    """

    transform_hz: float = 25.0
    scene_period_s: float = 1.0
    path_sample_hz: float = 5.0
    path_period_s: float = 1.0
    path_max: int = 3000


def euler_quaternion(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    """Quaternion of Euler ZYX angles (the body -> NED rotation, eq. 2.5.5) in Foxglove's
    ``{x, y, z, w}`` form."""
    w, x, y, z = quaternion_of(float(roll), float(pitch), float(yaw))
    return {"x": x, "y": y, "z": z, "w": w}


def arc_quaternion(d: tuple[float, float, float]) -> dict[str, float]:
    """The shortest rotation taking the z axis onto the direction of ``d``.

    ``d`` need not be a unit vector (eq. 2.5.14's direction is not one away from small
    angles: its norm is sqrt(cos(phi)^2 + sin(phi)^2 cos(theta)^2)).
    """
    norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    ux, uy, uz = d[0] / norm, d[1] / norm, d[2] / norm
    w = 1.0 + uz
    if w < 1e-9:                       # d = -z: half a turn about x
        return {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0}
    n = math.sqrt(2.0 * w)             # |(-uy, ux, 0, 1 + uz)| for a unit u
    return {"x": -uy / n, "y": ux / n, "z": 0.0, "w": w / n}


def _pose(x: float, y: float, z: float, q: dict[str, float]) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": q}


class VehicleScene:
    """Foxglove frames, scene and paths of one vehicle from a run's messages.

    Parameters
    ----------
    vehicle : Vehicle
    rates : SceneRates, optional
    """

    def __init__(self, vehicle: Any, rates: SceneRates | None = None) -> None:
        self.rates = rates or SceneRates()
        self.arrays = PlantArrays(vehicle)
        self.rotors = [(f"rotor/{r.name}", tuple(map(float, r.position)), r.propeller.radius,
                        r.spin) for r in vehicle.rotors]
        self.servo_rows = [servo_row(s) for s in vehicle.servos]
        self.alpha = np.zeros(len(self.servo_rows))
        self.ref = {k: math.nan for k in ("x", "y", "z", "yaw")}
        self.trajectory: list[dict[str, Any]] = []
        self.reference: list[dict[str, Any]] = []
        self._next = {"tf": 0, "scene": 0, "sample": 0, "path": 0}
        self._first_due = 0
        self._servo_us: Any = [float(sv.pwm_trim) for sv in vehicle.servos]
        self.rotor_directions()   # compile the model's kernels now, not in the run's first step

    # -- inputs -----------------------------------------------------------------------------
    def observe(self, topic: str, t_ns: int, values: Any) -> list[tuple[str, int, dict]]:
        """Take one recorded message; returns the scene messages due: (topic, ns, message)."""
        if topic == "/actuators/pwm":
            self._servo_us = values.get("servo_us")       # angles computed when drawn
        elif topic == "/reference":
            for k in self.ref:
                v = values.get(k)
                if v is not None and not math.isnan(v):
                    self.ref[k] = float(v)
        elif topic == "/truth/state":
            return self._state(t_ns, values)
        return []

    def _servos(self) -> None:
        servo_us, self._servo_us = self._servo_us, None
        if servo_us is None:
            return
        for j, (pwm, row) in enumerate(zip(servo_us, self.servo_rows)):
            if pwm is not None and not math.isnan(pwm):
                self.alpha[j] = servo_angle_target(servo_hold(float(pwm), -1e9, row), row)

    def _due(self, key: str, t_ns: int, period_s: float) -> bool:
        if t_ns < self._next[key]:
            return False
        self._next[key] = t_ns + max(1, round(period_s * 1e9))
        return True

    def _state(self, t_ns: int, s: Any) -> list[tuple[str, int, dict]]:
        if t_ns < self._first_due:
            return []
        try:
            x, y, z = float(s["x"]), float(s["y"]), float(s["z"])
            roll, pitch, yaw = float(s["roll"]), float(s["pitch"]), float(s["yaw"])
        except (KeyError, TypeError):
            return []
        if not all(map(math.isfinite, (x, y, z, roll, pitch, yaw))):
            return []
        q = euler_quaternion(roll, pitch, yaw)
        r = self.rates
        out: list[tuple[str, int, dict]] = []
        if self._due("scene", t_ns, r.scene_period_s):
            out.append(("/scene", t_ns, self.scene_update(t_ns)))
        if self._due("tf", t_ns, 1.0 / r.transform_hz):
            out.append(("/tf", t_ns, self.transforms(t_ns, (x, y, z), q)))
        if self._due("sample", t_ns, 1.0 / r.path_sample_hz):
            self._sample(x, y, z, q)
        if self._due("path", t_ns, r.path_period_s):
            out.append(("/trajectory", t_ns, self._path(t_ns, self.trajectory)))
            out.append(("/reference/path", t_ns, self._path(t_ns, self.reference)))
        self._first_due = min(self._next.values())
        return out

    def _sample(self, x: float, y: float, z: float, q: dict[str, float]) -> None:
        self.trajectory.append(_pose(x, y, z, q))
        ref = self.ref
        if not any(math.isnan(ref[k]) for k in ("x", "y", "z")):
            yaw = 0.0 if math.isnan(ref["yaw"]) else ref["yaw"]
            self.reference.append(_pose(ref["x"], ref["y"], ref["z"],
                                        euler_quaternion(0.0, 0.0, yaw)))
        n = self.rates.path_max
        for path in (self.trajectory, self.reference):
            if len(path) > n:
                del path[: len(path) - n]

    # -- outputs ----------------------------------------------------------------------------
    def rotor_directions(self) -> list[tuple[float, float, float]]:
        """Unit thrust direction of each rotor (body FRD) at the current servo angles."""
        self._servos()
        rows = self.arrays.rotors
        return [thrust_direction(rows, i, self.alpha, 0) for i in range(len(self.rotors))]

    def transforms(self, t_ns: int, pos: tuple[float, float, float],
                   q: dict[str, float]) -> dict[str, Any]:
        """``foxglove.FrameTransforms``: map -> world -> body -> every rotor."""
        ts = stamp(t_ns)
        tfs = [
            {"timestamp": ts, "parent_frame_id": "map", "child_frame_id": "world",
             "translation": _ZERO, "rotation": _MAP_TO_NED},
            {"timestamp": ts, "parent_frame_id": "world", "child_frame_id": "body",
             "translation": {"x": pos[0], "y": pos[1], "z": pos[2]}, "rotation": q},
        ]
        for (frame, p, _, _), d in zip(self.rotors, self.rotor_directions()):
            tfs.append({"timestamp": ts, "parent_frame_id": "body", "child_frame_id": frame,
                        "translation": {"x": p[0], "y": p[1], "z": p[2]},
                        "rotation": arc_quaternion(d)})
        return {"transforms": tfs}

    def scene_update(self, t_ns: int) -> dict[str, Any]:
        """``foxglove.SceneUpdate``: the body cube and arms, a disc per rotor."""
        ts, forever = stamp(t_ns), {"sec": 0, "nsec": 0}
        origin = _pose(0.0, 0.0, 0.0, _IDENTITY)
        grey = {"r": 0.3, "g": 0.3, "b": 0.35, "a": 1.0}
        arms = [pt for _, p, _, _ in self.rotors
                for pt in (_ZERO, {"x": p[0], "y": p[1], "z": p[2]})]
        body = {"timestamp": ts, "frame_id": "body", "id": "body", "lifetime": forever,
                "frame_locked": True, "metadata": [],
                "cubes": [{"pose": origin, "size": {"x": 0.12, "y": 0.12, "z": 0.05},
                           "color": grey}],
                "lines": [{"type": 2, "pose": origin, "thickness": 0.02,
                           "scale_invariant": False, "points": arms, "color": grey,
                           "colors": [], "indices": []}],
                "cylinders": []}
        entities = [body]
        for frame, _, radius, spin in self.rotors:
            color = ({"r": 0.1, "g": 0.6, "b": 0.9, "a": 0.6} if spin == "ccw"
                     else {"r": 0.95, "g": 0.5, "b": 0.1, "a": 0.6})
            entities.append({
                "timestamp": ts, "frame_id": frame, "id": frame, "lifetime": forever,
                "frame_locked": True, "metadata": [], "cubes": [], "lines": [],
                "cylinders": [{"pose": origin,
                               "size": {"x": 2 * radius, "y": 2 * radius, "z": 0.01},
                               "bottom_scale": 1.0, "top_scale": 1.0, "color": color}]})
        return {"deletions": [], "entities": entities}

    @staticmethod
    def _path(t_ns: int, poses: list[dict[str, Any]]) -> dict[str, Any]:
        return {"timestamp": stamp(t_ns), "frame_id": "world", "poses": list(poses)}
