"""Foxglove's well-known message schemas used in a recording, JSON-encoded.

Foxglove's 3D panel draws frames, scene entities and poses from channels whose schema is named
``foxglove.FrameTransforms``, ``foxglove.SceneUpdate`` or ``foxglove.PosesInFrame``; with JSON
encoding their schemas are JSON schemas with the fields of Foxglove's message definitions
(``schemas/jsonschema`` of the foxglove-sdk repository). Times are ``{"sec", "nsec"}``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["REQUIRED", "SCENE_TOPICS", "WELL_KNOWN", "WELL_KNOWN_PREFIX", "stamp"]

#: schema name prefix of Foxglove's well-known schemas
WELL_KNOWN_PREFIX = "foxglove."
#: the topics of a recording's 3D view and their well-known schema names
SCENE_TOPICS = {"/tf": "FrameTransforms", "/scene": "SceneUpdate",
                "/trajectory": "PosesInFrame", "/reference/path": "PosesInFrame"}


def _obj(props: dict[str, Any], title: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "required": list(props)}
    if title:
        out["title"] = title
    return out


def _num() -> dict[str, Any]:
    return {"type": "number"}


_TIME = _obj({"sec": {"type": "integer", "minimum": 0},
              "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
_VECTOR3 = _obj({k: _num() for k in "xyz"})
_QUATERNION = _obj({k: _num() for k in "xyzw"})
_POSE = _obj({"position": _VECTOR3, "orientation": _QUATERNION})
_COLOR = _obj({k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"})
_CUBE = _obj({"pose": _POSE, "size": _VECTOR3, "color": _COLOR})
_CYLINDER = _obj({"pose": _POSE, "size": _VECTOR3, "bottom_scale": _num(),
                  "top_scale": _num(), "color": _COLOR})
_LINE = _obj({"type": {"type": "integer", "enum": [0, 1, 2],
                       "description": "0 line strip, 1 line loop, 2 line list"},
              "pose": _POSE, "thickness": _num(), "scale_invariant": {"type": "boolean"},
              "points": {"type": "array", "items": _VECTOR3}, "color": _COLOR,
              "colors": {"type": "array", "items": _COLOR},
              "indices": {"type": "array", "items": {"type": "integer"}}})
_ENTITY = {
    "type": "object",
    "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": _TIME, "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": _obj({"key": {"type": "string"},
                                                     "value": {"type": "string"}})},
        "cubes": {"type": "array", "items": _CUBE},
        "cylinders": {"type": "array", "items": _CYLINDER},
        "lines": {"type": "array", "items": _LINE},
        **{k: {"type": "array"} for k in ("arrows", "spheres", "triangles", "texts", "models")},
    },
    "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked"],
}
_TRANSFORM = _obj({"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                   "child_frame_id": {"type": "string"}, "translation": _VECTOR3,
                   "rotation": _QUATERNION})


def _schema(name: str, body: dict[str, Any], description: str) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            **body, "title": WELL_KNOWN_PREFIX + name, "description": description}


#: the JSON schema of each well-known schema used, by name (without the prefix)
WELL_KNOWN: dict[str, dict[str, Any]] = {
    "FrameTransforms": _schema("FrameTransforms", _obj({
        "transforms": {"type": "array", "items": _TRANSFORM}}),
        "An array of FrameTransform messages"),
    "SceneUpdate": _schema("SceneUpdate", _obj({
        "deletions": {"type": "array", "items": _obj({"timestamp": _TIME,
                                                      "type": {"type": "integer"},
                                                      "id": {"type": "string"}})},
        "entities": {"type": "array", "items": _ENTITY}}),
        "An update to the entities displayed in a 3D scene"),
    "PosesInFrame": _schema("PosesInFrame", _obj({
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": _POSE}}),
        "An array of timestamped poses for an object or reference frame in 3D space"),
}

#: fields every message of a well-known schema carries (Foxglove's message definitions)
REQUIRED: dict[str, tuple[str, ...]] = {
    name: tuple(s["required"]) for name, s in WELL_KNOWN.items()}


def stamp(t_ns: int) -> dict[str, int]:
    """A Foxglove ``Time`` from nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}
