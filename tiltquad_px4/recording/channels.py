"""The channels of a recording: fields, units, the channel table and their JSON schemas."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["CHANNELS", "FORMAT_VERSION", "METADATA_NAME", "SCHEMA_PREFIX", "Channel", "Field",
           "json_schema"]

#: schema name prefix of our channels
SCHEMA_PREFIX = "tiltquad_px4."
#: name of the MCAP metadata record holding the recorder's metadata
METADATA_NAME = "tiltquad_px4.recording"
#: version of the channel layout below
FORMAT_VERSION = "1"


@dataclass(frozen=True)
class Field:
    """One field of a channel.

    Parameters
    ----------
    kind : {"number", "integer", "array"}
        JSON type; arrays are lists of numbers (read back as 2-D arrays).
    unit : str
        Unit, stated in the schema description.
    size : int or None
        Expected length of an array field (``None``: any length).
    """

    kind: str
    unit: str = ""
    size: int | None = None


@dataclass(frozen=True)
class Channel:
    """A recording channel: topic, schema name, description and fields."""

    topic: str
    schema: str
    description: str
    fields: Mapping[str, Field]


def _state_fields() -> dict[str, Field]:
    out = {k: Field("number", "rad") for k in ("roll", "pitch", "yaw")}
    out.update({k: Field("number", "m (NED)") for k in ("x", "y", "z")})
    out.update({k: Field("number", "m/s (NED)") for k in ("vx", "vy", "vz")})
    out.update({k: Field("number", "rad/s (body FRD)") for k in ("p", "q", "r")})
    return out


_CHANNEL_LIST = [
    Channel("/truth/state", "VehicleState", "True vehicle state (Euler ZYX angles, NED)",
            _state_fields()),
    Channel("/estimate/state", "VehicleState", "Estimated vehicle state (Euler ZYX, NED)",
            _state_fields()),
    Channel("/reference", "Reference", "Controller references (any subset of the fields)",
            {**{k: Field("number", "rad") for k in ("roll", "pitch", "yaw")},
             **{k: Field("number", "m (NED)") for k in ("x", "y", "z")}}),
    Channel("/actuators/pwm", "ActuatorPwm", "Actuator commands as PWM pulse widths",
            {"motor_us": Field("array", "us"), "servo_us": Field("array", "us")}),
    Channel("/sensors/imu", "Imu", "IMU sample (body FRD)",
            {"accel": Field("array", "m/s^2", 3), "gyro": Field("array", "rad/s", 3)}),
    Channel("/sensors/baro", "Barometer", "Barometer sample",
            {"pressure_pa": Field("number", "Pa"), "temperature_c": Field("number", "degC")}),
    Channel("/sensors/mag", "Magnetometer", "Magnetometer sample (body FRD)",
            {"field": Field("array", "gauss", 3)}),
    Channel("/sensors/gps", "Gps", "GPS fix",
            {"lat_deg": Field("number", "deg"), "lon_deg": Field("number", "deg"),
             "alt_m": Field("number", "m AMSL"), "vn": Field("number", "m/s"),
             "ve": Field("number", "m/s"), "vd": Field("number", "m/s"),
             "fix_type": Field("integer", "")}),
    Channel("/px4/actuator_controls", "Px4ActuatorControls",
            "HIL_ACTUATOR_CONTROLS received from PX4 (controls -1..1 or 0..1)",
            {"controls": Field("array", "", 16), "mode": Field("integer", ""),
             "flags": Field("integer", "")}),
    Channel("/bridge/lockstep", "Lockstep", "Lockstep bookkeeping of the HIL/SITL bridge per "
            "sensor step (replies: PX4's replies received so far)",
            {"step": Field("integer", ""), "sim_time_us": Field("integer", "us"),
             "wall_wait_s": Field("number", "s"), "replies": Field("integer", "")}),
]

#: all channels of a recording, by topic
CHANNELS: dict[str, Channel] = {c.topic: c for c in _CHANNEL_LIST}


def json_schema(channel: Channel) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a channel's messages."""
    props: dict[str, Any] = {}
    for name, f in channel.fields.items():
        desc = f"{name} [{f.unit}]" if f.unit else name
        if f.kind == "array":
            prop: dict[str, Any] = {"type": "array", "items": {"type": ["number", "null"]}}
            if f.size is not None:
                prop["minItems"] = prop["maxItems"] = f.size
        elif f.kind == "integer":
            prop = {"type": ["integer", "null"]}
        else:
            prop = {"type": ["number", "null"]}
        prop["description"] = desc
        props[name] = prop
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": SCHEMA_PREFIX + channel.schema,
        "description": channel.description,
        "type": "object",
        "properties": props,
        "additionalProperties": False,
    }
