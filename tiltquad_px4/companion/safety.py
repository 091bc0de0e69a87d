"""The companion's safety state machine: when it may command the servos and when not.

States: ``waiting`` (no heartbeat, not armed, or no estimate: nothing but a stream of
hold set-points once PX4 is heard, so that OFFBOARD can be entered), ``ready`` (armed with
an estimate: it streams set-points and, with ``engage``, asks for OFFBOARD once airborne),
``active`` (PX4 armed in OFFBOARD: the lateral law commands the servos), ``trim`` (PX4
disarmed or left OFFBOARD, or the companion stops: the servos are sent their trim
``TRIM_REPEATS`` times, then the companion stops commanding them), ``stopped`` (stop asked
and trim sent: the program exits).

PX4 entry rule (``src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp``):
OFFBOARD is available only while ``offboard_control_mode`` is newer than COM_OF_LOSS_T, so
set-points stream before the switch.  A pilot who leaves OFFBOARD keeps control: ``engage``
does not take it back (only the pilot selecting OFFBOARD again does).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Action", "HEARTBEAT_TIMEOUT_S", "Px4Status", "Safety", "STATES",
           "ENGAGE_RETRY_S", "TRIM_REPEATS"]

STATES = ("waiting", "ready", "active", "trim", "stopped")
#: PX4 is gone when no heartbeat came for this long (PX4 sends 1 Hz at least)
HEARTBEAT_TIMEOUT_S = 3.0
#: how many cycles the trim values are sent after the servos are released
TRIM_REPEATS = 5
#: seconds between OFFBOARD requests with ``engage``
ENGAGE_RETRY_S = 1.0
#: an estimate older than this is no estimate, s
ESTIMATE_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class Px4Status:
    """What the companion knows of PX4 at one instant (ages in s, None: never received)."""

    heartbeat_age: float | None
    estimate_age: float | None
    armed: bool
    offboard: bool
    airborne: bool


@dataclass(frozen=True)
class Action:
    """What to send this cycle."""

    state: str
    stream_setpoints: bool     #: SET_POSITION_TARGET_LOCAL_NED
    command_servos: bool       #: DO_SET_ACTUATOR with the law's values
    send_trim: bool            #: DO_SET_ACTUATOR with the trim values
    request_offboard: bool     #: DO_SET_MODE OFFBOARD
    run_law: bool              #: the lateral law's cycle (integrators run only then)


class Safety:
    """The state machine; :meth:`update` once per cycle."""

    def __init__(self, engage: bool = False) -> None:
        self.engage = engage
        self.state = "waiting"
        self.trim_left = 0
        self.stop_requested = False
        self.last_request: float | None = None
        self.was_active = False

    def stop(self) -> None:
        """Ask to stop (signal, ``--duration``): trim, then ``stopped``."""
        self.stop_requested = True

    def update(self, now: float, px4: Px4Status) -> Action:
        """The state and action of this cycle at time ``now`` (s, monotonic)."""
        heard = px4.heartbeat_age is not None and px4.heartbeat_age < HEARTBEAT_TIMEOUT_S
        estimate = px4.estimate_age is not None and px4.estimate_age < ESTIMATE_TIMEOUT_S
        if self.state == "stopped":
            return Action("stopped", False, False, False, False, False)
        if self.state == "active" and (not heard or not px4.armed or not px4.offboard
                                       or not estimate):
            self.state, self.trim_left = "trim", TRIM_REPEATS
            if heard and px4.armed and not px4.offboard:
                self.engage = False          # the pilot took over: do not take it back
        if self.stop_requested and self.state != "trim":
            self.state, self.trim_left = ("trim", TRIM_REPEATS) if heard else ("stopped", 0)
            if self.state == "stopped":
                return Action("stopped", False, False, False, False, False)
        if self.state == "trim":
            if self.trim_left > 0:
                self.trim_left -= 1
                return Action("trim", heard and estimate, False, True, False, False)
            self.state = "stopped" if self.stop_requested else "waiting"
            if self.stop_requested:
                return Action("stopped", False, False, False, False, False)
        if heard and px4.armed and px4.offboard and estimate:
            self.state = "active"
            self.was_active = True
            return Action("active", True, True, False, False, True)
        if heard and px4.armed and estimate:
            self.state = "ready"
            ask = self.engage and px4.airborne and (
                self.last_request is None or now - self.last_request >= ENGAGE_RETRY_S)
            if ask:
                self.last_request = now
            return Action("ready", True, False, False, ask, False)
        self.state = "waiting"
        return Action("waiting", heard and estimate, False, False, False, False)
