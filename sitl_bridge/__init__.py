"""MAVLink HIL/SITL bridge: our plant as PX4's simulator (issue 5).

PX4 SITL connects over TCP (127.0.0.1:4560 + instance); the bridge answers its HEARTBEAT and
SET_MESSAGE_INTERVAL, sends HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION, applies
HIL_ACTUATOR_CONTROLS to the plant and keeps lockstep with PX4.  See
:class:`sitl_bridge.server.Bridge`.
"""

from sitl_bridge.config import LISBON_LAB, BridgeConfig, Home
from sitl_bridge.lockstep import LockstepPolicy, LockstepStall
from sitl_bridge.outputs import ActuatorCommands, OutputMap
from sitl_bridge.server import Bridge, Session, SessionSummary

__all__ = ["LISBON_LAB", "ActuatorCommands", "Bridge", "BridgeConfig", "Home",
           "LockstepPolicy", "LockstepStall", "OutputMap", "Session", "SessionSummary"]
