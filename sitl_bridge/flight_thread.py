"""The scripted flight in a thread, so that whoever runs it can stop it at once.

:class:`FlightThread` connects the client and runs :func:`sitl_bridge.flight.fly` in a daemon
thread; the caller watches PX4 and the bridge meanwhile and calls :meth:`FlightThread.stop`
when either exits.  Every telemetry read of the flight checks the stop flag, so a flight
that is only reading ends within one read; one blocked in a client call is left behind (it
is a daemon thread) and its messages are no longer passed on.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from sitl_bridge.flight import FlightError, FlightReport, fly
from sitl_bridge.maneuvers import Maneuver

__all__ = ["CONNECT_TIMEOUT_S", "FlightThread"]

#: longest wait for PX4's HEARTBEAT on its API link
CONNECT_TIMEOUT_S = 60.0


class FlightThread:
    """Connect ``client`` and fly ``maneuver`` until the wall-clock time ``wall_end``
    (``time.monotonic()``); ``say`` receives the flight's progress messages."""

    def __init__(self, client, maneuver: Maneuver, say: Callable[[str], None],
                 wall_end: float, phase: Callable | None = None) -> None:
        self.client, self.maneuver, self._say, self.wall_end = client, maneuver, say, wall_end
        self.phase = phase                      # flown instead of the attitude steps
        self.connected = threading.Event()      # PX4's API link is up
        self.done = threading.Event()           # the flight ended (report or error)
        self.report: FlightReport | None = None
        self.error: str | None = None
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flight", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, join_s: float = 0.5) -> None:
        """Ask the flight to end and wait up to ``join_s`` for it."""
        self._stopped.set()
        self._thread.join(join_s)

    def _alive(self) -> bool:
        return not self._stopped.is_set()

    def _progress(self, msg: str) -> None:
        if not self._stopped.is_set():
            self._say(msg)

    def _run(self) -> None:
        try:
            left = self.wall_end - time.monotonic()
            self.client.connect(timeout_s=max(0.1, min(CONNECT_TIMEOUT_S, left)),
                                alive=self._alive)
            self.connected.set()
            self.report = fly(self.client, self.maneuver, progress=self._progress,
                              alive=self._alive, phase=self.phase,
                              wall_timeout_s=max(0.1, self.wall_end - time.monotonic()))
        except FlightError as exc:
            self.error = str(exc)
        except Exception as exc:  # noqa: BLE001 - e.g. the client's socket closed under it
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.done.set()
