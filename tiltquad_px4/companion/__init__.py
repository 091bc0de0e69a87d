"""The companion program: the lateral loop beside PX4, the tilt servos over MAVLink.

PX4 keeps the motors, the altitude, the yaw and a level core; the companion owns the tilt
servos (thesis section 2.4.3: the +-x and +-y motions through the tilts) and sends them with
MAV_CMD_DO_SET_ACTUATOR.
"""

__all__: list[str] = []
