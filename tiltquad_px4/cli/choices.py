"""The fixed choices and defaults of the command line's options, as literal tables.

The parsers are built before any command runs (``--help`` builds all of them), so they must
not import the library modules that define these names (numpy, scipy, numba, or even the
TOML reader of the scenarios). Each table here equals its library original:
``tests/test_cli_startup.py`` compares them.
"""

from __future__ import annotations

__all__ = ["BUILTIN_SCENARIOS", "CONTROLLERS", "DEFAULT_LIVE_PORT", "ESTIMATORS", "LAYOUTS",
           "MANEUVER_NAMES", "PX4_TARGETS", "TILT_COMPENSATION", "WEIGHT_NAMES"]

#: ``sim run SCENARIO``: ``tiltquad_px4.sim.scenarios.BUILTIN``, in the thesis' figure order
BUILTIN_SCENARIOS = (
    "attitude-steps", "altitude-step", "altitude-under-attitude-steps", "position-steps",
    "position-hold", "estimation", "full-system", "unfavourable-start", "flight-test",
)
#: ``sitl run --maneuver``: the names of ``sitl_bridge.maneuvers.MANEUVERS``
MANEUVER_NAMES = ("hover", "yaw", "attitude-steps", "flight-test", "identification",
                  "level-translation")

#: ``--weights``: sorted names of ``tiltquad_px4.gnc.control.WEIGHT_SETS``
WEIGHT_NAMES = ("thesis-bryson", "thesis-estimators", "thesis-separate", "tuned")
#: ``--controller``: ``tiltquad_px4.sim.simulator.CONTROLLERS``
CONTROLLERS = ("lqr", "cascade")
#: ``--estimator``: ``tiltquad_px4.sim.simulator.ESTIMATORS``
ESTIMATORS = ("improved", "accel-aided", "thesis", "truth")
#: ``--tilt-compensation``: ``tiltquad_px4.sim.simulator.TILT_COMPENSATION``
TILT_COMPENSATION = ("estimate", "reference", "off")
#: ``mixer generate --layout``: ``tiltquad_px4.px4.generate.LAYOUTS``
LAYOUTS = ("main4+aux4", "main8")
#: ``mixer generate --px4``: ``tiltquad_px4.px4.generate.PX4_TARGETS``
PX4_TARGETS = ("legacy", "modern", "both")
#: ``--live-port`` default: ``tiltquad_px4.recording.live.DEFAULT_LIVE_PORT``
DEFAULT_LIVE_PORT = 8765
