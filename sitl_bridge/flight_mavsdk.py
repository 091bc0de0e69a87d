"""The flight script's MAVSDK client: MAVSDK-Python's gRPC API (PyPI ``mavsdk-grpc``).

Why this package: PyPI ``mavsdk`` >= 4 is a new native binding with a different API (the old
``mavsdk.action`` imports raise a migration error); the gRPC API that PX4's examples use lives
on as ``mavsdk-grpc`` (``import mavsdk_grpc``), which also ships the ``mavsdk_server`` binary it
starts.  It is the optional extra ``sitl`` (``pip install 'tiltquad-px4[sitl]'``); without it
``sitl run`` flies with pymavlink (:class:`sitl_bridge.flight.PymavlinkClient`).

The asyncio API runs in a background thread; the synchronous methods mirror
:class:`sitl_bridge.flight.PymavlinkClient` so that :func:`sitl_bridge.flight.fly` drives both.
Simulated time comes from the attitude telemetry's ``timestamp_us`` (PX4's time since boot).
"""

from __future__ import annotations

import asyncio
import math
import socket
import threading
import time

from sitl_bridge.flight import FlightError, FlightState

__all__ = ["MavsdkClient", "mavsdk_available"]


def mavsdk_available() -> bool:
    """True when the gRPC MAVSDK package (``mavsdk_grpc``) can be imported."""
    try:
        import mavsdk_grpc  # noqa: F401
    except ImportError:
        return False
    return True


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class MavsdkClient:
    """PX4's API link through MAVSDK (action, offboard, param, telemetry plugins)."""

    name = "mavsdk"

    def __init__(self, address: str = "udpin://127.0.0.1:14540", system_id: int = 1) -> None:
        import logging

        from mavsdk_grpc import System

        # mavsdk_server's own console (e.g. "Sending message failed" before PX4 is known)
        logging.getLogger("mavsdk_server").setLevel(logging.ERROR)
        self.address = address
        self.system_id = system_id
        self.state = FlightState()
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()
        self.drone = System(port=_free_port())
        self._tasks: list = []

    def _run(self, coro, timeout_s: float = 10.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    # -- connection and telemetry ---------------------------------------------------------------
    def connect(self, timeout_s: float, alive=None) -> None:
        async def _connect():
            await self.drone.connect(system_address=self.address)
            async for s in self.drone.core.connection_state():
                if s.is_connected:
                    return

        fut = asyncio.run_coroutine_threadsafe(_connect(), self.loop)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fut.result(0.5)
                break
            except (TimeoutError, asyncio.TimeoutError):
                if alive is not None and not alive():
                    fut.cancel()
                    raise FlightError("PX4 exited before its API link came up") from None
                if time.monotonic() > deadline:
                    fut.cancel()
                    raise FlightError(f"MAVSDK: no PX4 on {self.address} within "
                                      f"{timeout_s:g} s") from None
            except Exception as exc:  # noqa: BLE001 - gRPC/asyncio errors vary
                raise FlightError(f"MAVSDK could not connect to {self.address}: "
                                  f"{exc!r}") from exc
        for coro in (self._attitude(), self._position(), self._armed(), self._health(),
                     self._landed(), self._home(), self._status(), self._altitude(),
                     self._mode()):
            self._tasks.append(asyncio.run_coroutine_threadsafe(coro, self.loop))
        for setter in ("set_rate_attitude_euler", "set_rate_position_velocity_ned",
                       "set_rate_position"):
            try:
                self._run(getattr(self.drone.telemetry, setter)(50.0), 5.0)
            except Exception:          # noqa: BLE001 - a rate request PX4 refuses is harmless
                pass

    async def _attitude(self):
        async for e in self.drone.telemetry.attitude_euler():
            s = self.state
            s.roll, s.pitch, s.yaw = (math.radians(e.roll_deg), math.radians(e.pitch_deg),
                                      math.radians(e.yaw_deg))
            if e.timestamp_us:
                s.sim_time_s = max(s.sim_time_s, e.timestamp_us / 1e6)

    async def _position(self):
        async for pv in self.drone.telemetry.position_velocity_ned():
            s = self.state
            s.north_m, s.east_m = pv.position.north_m, pv.position.east_m
            s.down_m = pv.position.down_m
            s.vn_m_s, s.ve_m_s = pv.velocity.north_m_s, pv.velocity.east_m_s
            s.vz_m_s = pv.velocity.down_m_s

    async def _altitude(self):
        async for p in self.drone.telemetry.position():
            self.state.relative_alt_m = p.relative_altitude_m       # above home

    async def _mode(self):
        names = {"TAKEOFF": "takeoff", "HOLD": "hold", "LAND": "land", "OFFBOARD": "offboard"}
        async for fm in self.drone.telemetry.flight_mode():
            self.state.mode = names.get(getattr(fm, "name", str(fm)), "other")

    async def _armed(self):
        async for a in self.drone.telemetry.armed():
            self.state.armed = bool(a)

    async def _health(self):
        async for h in self.drone.telemetry.health():
            self.state.healthy = bool(h.is_global_position_ok and h.is_armable)
            self.state.home = self.state.home or bool(h.is_home_position_ok)

    async def _landed(self):
        async for ls in self.drone.telemetry.landed_state():
            self.state.landed_state = int(ls.value) if hasattr(ls, "value") else 0

    async def _home(self):
        async for _ in self.drone.telemetry.home():
            self.state.home = True

    async def _status(self):
        async for st in self.drone.telemetry.status_text():
            self.state.messages.append(st.text)

    def pump(self, timeout_s: float = 0.05) -> None:
        """Telemetry arrives in the background: just wait."""
        time.sleep(timeout_s)

    # -- commands -----------------------------------------------------------------------------
    def _try(self, coro, timeout_s: float = 10.0) -> bool:
        try:
            self._run(coro, timeout_s)
        except Exception as exc:      # noqa: BLE001 - ActionError, OffboardError, ParamError...
            self.state.messages.append(f"MAVSDK: {exc}")
            return False
        return True

    def get_param(self, name: str) -> float | None:
        try:
            return float(self._run(self.drone.param.get_param_float(name), 5.0))
        except Exception:              # noqa: BLE001
            return None

    def set_param(self, name: str, value: float) -> None:
        if name == "MIS_TAKEOFF_ALT":
            ok = self._try(self.drone.action.set_takeoff_altitude(float(value)))
        else:
            ok = self._try(self.drone.param.set_param_float(name, float(value)))
        if not ok:
            raise FlightError(f"PX4 did not accept {name} = {value}")

    def set_param_int(self, name: str, value: int) -> bool:
        return self._try(self.drone.param.set_param_int(name, int(value)))

    def arm(self) -> bool:
        return self._try(self.drone.action.arm())

    def takeoff(self, altitude_m: float) -> bool:
        return self._try(self.drone.action.takeoff())

    def land(self) -> bool:
        return self._try(self.drone.action.land())

    def set_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        from mavsdk_grpc.offboard import Attitude

        self._try(self.drone.offboard.set_attitude(Attitude(
            math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(thrust))), 5.0)

    def start_offboard(self) -> bool:
        return self._try(self.drone.offboard.start())

    def stop_offboard(self) -> bool:
        return self._try(self.drone.offboard.stop())

    def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        try:
            self.drone._stop_mavsdk_server()
        except Exception:              # noqa: BLE001 - best effort at shutdown
            pass
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5.0)
