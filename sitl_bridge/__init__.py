"""MAVLink HIL/SITL bridge: our plant as PX4's simulator.

PX4 SITL connects over TCP (127.0.0.1:4560 + instance); the bridge answers its HEARTBEAT and
SET_MESSAGE_INTERVAL, sends HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION, applies
HIL_ACTUATOR_CONTROLS to the plant and keeps lockstep with PX4.  See
:class:`sitl_bridge.server.Bridge`; scripted PX4 SITL runs: :func:`sitl_bridge.run.run_sitl`.

The names below are imported on first use, so that the run's orchestration
(:mod:`sitl_bridge.run`) does not load the plant (numba) it never steps.
"""

from __future__ import annotations

import importlib

#: public name -> the module that defines it
_EXPORTS = {
    "LISBON_LAB": "sitl_bridge.config", "BridgeConfig": "sitl_bridge.config",
    "Home": "sitl_bridge.config", "LockstepPolicy": "sitl_bridge.lockstep",
    "LockstepStall": "sitl_bridge.lockstep", "ActuatorCommands": "sitl_bridge.outputs",
    "OutputMap": "sitl_bridge.outputs", "Bridge": "sitl_bridge.server",
    "Session": "sitl_bridge.server", "SessionSummary": "sitl_bridge.server",
}

__all__ = sorted(_EXPORTS, key=lambda n: (not n.isupper(), n))


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sitl_bridge' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))
