"""The companion's own log: its channels in our MCAP recording format.

Besides the shared ``/reference`` (the set-point) and ``/estimate/state`` (PX4's estimate as
the companion received it), three channels of its own.
"""

from __future__ import annotations

from tiltquad_px4.recording.channels import Channel, Field

__all__ = ["COMPANION_CHANNELS"]

_N = "number"
#: the companion's channels, for ``Recorder(extra_channels=...)``
COMPANION_CHANNELS: tuple[Channel, ...] = (
    Channel("/companion/lateral", "CompanionLateral",
            "Lateral law: demanded acceleration (world), force (body), the servos' share, "
            "the core's share sent to PX4, blend and saturation",
            {"ax_demand": Field(_N, "m/s^2 (NED)"), "ay_demand": Field(_N, "m/s^2 (NED)"),
             "fx_demand": Field(_N, "N (body)"), "fy_demand": Field(_N, "N (body)"),
             "fx_servo": Field(_N, "N (body)"), "fy_servo": Field(_N, "N (body)"),
             "ax_core": Field(_N, "m/s^2 (NED)"), "ay_core": Field(_N, "m/s^2 (NED)"),
             "blend": Field(_N, "servo share 0..1"),
             "demand_limited": Field("integer", "1: demand at its limit"),
             "servo_limited": Field("integer", "1: servos at force bound, range or rate")}),
    Channel("/companion/servos", "CompanionServos",
            "Tilt-servo commands: angles and DO_SET_ACTUATOR values (vehicle servo order)",
            {"angle": Field("array", "rad"), "value": Field("array", "-1..1")}),
    Channel("/companion/state", "CompanionState",
            "Safety state (0 waiting, 1 ready, 2 active, 3 trim, 4 stopped) and PX4's",
            {"state": Field("integer", ""), "armed": Field("integer", ""),
             "offboard": Field("integer", ""), "airborne": Field("integer", "")}),
)
