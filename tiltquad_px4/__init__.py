"""tiltquad-px4: model, PX4 configuration, HIL/SITL bridge and log tools for tilt-rotors.

The public Python API, one name per task a user has (each imported on first use, so that
``import tiltquad_px4`` and the command line start fast)::

    import tiltquad_px4 as tq
    v = tq.load_vehicle("aliv3")                 # a validated vehicle description
    lin = tq.linearize(v)                        # trim, A, B, Bv (thesis section 2.8)
    alloc = tq.allocate(v)                       # effectiveness -> mixer (pseudo-inverse)
    tq.generate("aliv3", "out/")                 # PX4 mixers and airframes
    log = tq.load_log("flight.ulg")              # ULog, tlog or our MCAP -> FlightLog
    result = tq.analyse(log)                     # tracking, actuators, saturation, ...
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> module that defines it
_HOMES = {
    "Vehicle": "tiltquad_px4.model.vehicle",
    "load_vehicle": "tiltquad_px4.model.vehicle",
    "Plant": "tiltquad_px4.model.dynamics",
    "BatchPlant": "tiltquad_px4.model.dynamics",
    "hover_trim": "tiltquad_px4.model.linear",
    "linearize": "tiltquad_px4.model.linear",
    "allocate": "tiltquad_px4.model.allocation",
    "design_lqr": "tiltquad_px4.gnc.control",
    "generate": "tiltquad_px4.px4.generate",
    "read_mixer_file": "tiltquad_px4.px4.mixer_file",
    "load_scenario": "tiltquad_px4.sim.scenarios",
    "Simulation": "tiltquad_px4.sim.simulator",
    "run_to_folder": "tiltquad_px4.sim.run",
    "Recorder": "tiltquad_px4.recording",
    "read_recording": "tiltquad_px4.recording",
    "FlightLog": "tiltquad_px4.logs.flightlog",
    "load_log": "tiltquad_px4.logs",
    "analyse": "tiltquad_px4.logs.analysis",
    "UserError": "tiltquad_px4.errors",
}

__all__ = ["__version__", *sorted(_HOMES)]


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'tiltquad_px4' has no attribute {name!r}")
    return getattr(importlib.import_module(home), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
