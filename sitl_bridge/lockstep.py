"""When the simulator must wait for PX4 (PX4's SimulatorMavlink.cpp, PX4's lockstep_scheduler).

Real PX4 SITL (lockstep scheduler) behaves like this:

- its first HIL_ACTUATOR_CONTROLS comes only after about 1 s of simulated time, so the
  simulator free-runs until then;
- afterwards it answers at most at IMU_INTEG_RATE (250 Hz, one reply per 4000 us of simulated
  time), each reply carrying the ``time_usec`` of the HIL_SENSOR that triggered it.  With a
  sensor step below 4000 us it answers only every n-th message, so waiting for one reply per
  message would deadlock.

:class:`LockstepPolicy` therefore waits after sending the sensor message of time ``t`` only
when a reply is *due*: PX4 has started answering and ``t - last_reply >= reply_period``.  With a
4000 us step that is every message; with 1000 us every 4th.  Should PX4 answer at another phase,
the newest reply resets the count, so the policy follows PX4's phase instead of stalling.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LockstepPolicy", "LockstepStall"]


class LockstepStall(RuntimeError):
    """No actuator message within the stall timeout while one was due."""

    def __init__(self, step: int, sim_time_us: int, timeout_s: float, why: str = "") -> None:
        self.step = step
        self.sim_time_us = sim_time_us
        self.timeout_s = timeout_s
        super().__init__(
            f"lockstep stall: no HIL_ACTUATOR_CONTROLS within {timeout_s:g} s (wall) after "
            f"step {step} (simulated time {sim_time_us / 1e6:.3f} s)" + (f": {why}" if why
                                                                          else ""))


@dataclass
class LockstepPolicy:
    """Bookkeeping of PX4's replies; decides whether the simulator must wait.

    Parameters
    ----------
    reply_period_us : int
        PX4's shortest reply interval (1 / IMU_INTEG_RATE).
    """

    reply_period_us: int = 4000
    started: bool = False
    last_reply_us: int = -1
    replies: int = 0
    stale_replies: int = 0

    def on_reply(self, time_usec: int) -> None:
        """Record one HIL_ACTUATOR_CONTROLS (its time_usec echoes a HIL_SENSOR)."""
        self.replies += 1
        if time_usec > self.last_reply_us:
            self.last_reply_us = int(time_usec)
        else:
            self.stale_replies += 1
        self.started = True

    def must_wait(self, sent_time_us: int) -> bool:
        """After sending the sensors of ``sent_time_us``: is PX4's reply due before stepping?"""
        return self.started and sent_time_us - self.last_reply_us >= self.reply_period_us

    def restart(self) -> None:
        """Free-run again until PX4 answers (after a stall with ``stall_action=continue``)."""
        self.started = False
