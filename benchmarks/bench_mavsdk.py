"""The companion's MAVLink library: pymavlink, the native ``mavsdk`` 4.x binding and
``mavsdk-grpc``, on CPU and latency per set-point against a PX4-like peer on 127.0.0.1.

Run:  python benchmarks/bench_mavsdk.py [--cycles 500] [--results FILE]
One set-point is what the companion sends each cycle: the offboard set-point
(SET_POSITION_TARGET_LOCAL_NED with z, x/y acceleration and yaw) and the four servo values
(MAV_CMD_DO_SET_ACTUATOR).  Per library:

- pymavlink: the two messages packed and sent in Python; latency = DO_SET_ACTUATOR -> its
  COMMAND_ACK.
- mavsdk (native 4.x, C++ MAVSDK in-process through ctypes): the set-point through
  MavlinkDirect.send_message (the Offboard plugin has no z-position-plus-x/y-acceleration
  set-point); the servos through MavlinkDirect.send_command (one COMMAND_LONG, waits for the
  ack: the latency) and, for comparison, Action.set_actuator (MAVSDK sends one command per
  actuator, four acknowledged round trips).
- mavsdk-grpc (Python asyncio client + the mavsdk_server process): Offboard.
  set_acceleration_ned (the nearest set-point it has) and Action.set_actuator x 4; CPU of
  both processes.

CPU per set-point = process CPU (plus the server's for gRPC) over the cycles.  Target: the
chosen library (native mavsdk) <= 0.5 ms CPU per set-point on this machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MAVLINK20", "1")

from _px4_peer import free_udp_port, peer  # noqa: E402
from _results import Target, add_results_option, write_results  # noqa: E402

TARGETS = [Target("mavsdk_native_cpu_ms", "<=", 0.5)]
SETPOINT = {"time_boot_ms": 0, "target_system": 1, "target_component": 1,
            "coordinate_frame": 1, "type_mask": 2363, "x": 0.0, "y": 0.0, "z": -2.0,
            "vx": 0.0, "vy": 0.0, "vz": 0.0, "afx": 0.3, "afy": -0.1, "afz": 0.0,
            "yaw": 0.0, "yaw_rate": 0.0}
VALUES = [0.01, -0.02, 0.03, -0.04]


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else float("nan")


def run_pymavlink(port: int, cycles: int) -> dict:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                      source_component=191)
    conn.wait_heartbeat(timeout=10)
    sp = dict(SETPOINT)
    lat, c0 = [], time.process_time()
    for _ in range(cycles):
        conn.mav.set_position_target_local_ned_send(*sp.values())
        t = time.perf_counter()
        conn.mav.command_long_send(1, 1, 187, 0, *VALUES, float("nan"), float("nan"), 0.0)
        if conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is not None:
            lat.append(time.perf_counter() - t)
    cpu = (time.process_time() - c0) / cycles
    conn.close()
    return {"cpu_ms": cpu * 1e3, "latency_ms": _median(lat) * 1e3, "acked": len(lat)}


def run_native(port: int, cycles: int) -> dict:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = sdk.first_autopilot(10.0)
    if system is None:
        raise SystemExit("native mavsdk: no autopilot heard")
    direct, action = MavlinkDirect(system), Action(system)
    sp = MavlinkMessage("SET_POSITION_TARGET_LOCAL_NED", target_system_id=1,
                        target_component_id=1, fields_json=json.dumps(SETPOINT))
    cmd = {"target_system": 1, "target_component": 1, "command": 187, "confirmation": 0,
           **{f"param{i + 1}": v for i, v in enumerate(VALUES)}, "param5": 0.0,
           "param6": 0.0, "param7": 0.0}
    cmd_msg = MavlinkMessage("COMMAND_LONG", target_system_id=1, target_component_id=1,
                             fields_json=json.dumps(cmd))
    lat, c0 = [], time.process_time()
    for _ in range(cycles):
        direct.send_message(sp)
        t = time.perf_counter()
        direct.send_command(cmd_msg)
        lat.append(time.perf_counter() - t)
    cpu = (time.process_time() - c0) / cycles
    n = max(cycles // 5, 1)
    lat4, c1 = [], time.process_time()
    for _ in range(n):
        t = time.perf_counter()
        for i, v in enumerate(VALUES):
            action.set_actuator(i + 1, v)
        lat4.append(time.perf_counter() - t)
    cpu4 = (time.process_time() - c1) / n
    return {"cpu_ms": cpu * 1e3, "latency_ms": _median(lat) * 1e3,
            "set_actuator_x4_cpu_ms": cpu4 * 1e3, "set_actuator_x4_latency_ms":
            _median(lat4) * 1e3}


def _cpu_of(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_grpc(port: int, cycles: int) -> dict:
    from mavsdk_grpc import System
    from mavsdk_grpc.offboard import AccelerationNed

    async def go() -> dict:
        drone = System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
        async for state in drone.core.connection_state():
            if state.is_connected:
                break
        server = drone._server_process.pid if getattr(drone, "_server_process", None) \
            else None
        s0 = _cpu_of(server) if server else 0.0
        lat, c0 = [], time.process_time()
        for _ in range(cycles):
            await drone.offboard.set_acceleration_ned(AccelerationNed(0.3, -0.1, 0.0))
            t = time.perf_counter()
            for i, v in enumerate(VALUES):
                await drone.action.set_actuator(i + 1, v)
            lat.append(time.perf_counter() - t)
        cpu = time.process_time() - c0 + ((_cpu_of(server) - s0) if server else 0.0)
        return {"cpu_ms": cpu / cycles * 1e3, "latency_ms": _median(lat) * 1e3,
                "server_cpu_counted": server is not None}

    return asyncio.run(go())


def measure(fn, cycles: int) -> dict:
    """``fn(port, cycles)`` against a peer (heartbeats and acknowledgements only)."""
    with peer(telemetry=False) as port:
        return fn(port, cycles)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=500, help="set-points per library")
    add_results_option(ap, "bench_mavsdk")
    args = ap.parse_args()
    fig = {}
    for name, fn in (("pymavlink", run_pymavlink), ("mavsdk_native", run_native),
                     ("mavsdk_grpc", run_grpc)):
        r = measure(fn, args.cycles if name != "mavsdk_grpc" else args.cycles // 5)
        print(f"{name:14s} " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else
                                         f"{k} {v}" for k, v in r.items()))
        fig.update({f"{name}_{k}": (round(v, 4) if isinstance(v, float) else v)
                    for k, v in r.items()})
    ok = write_results(args.results, "bench_mavsdk", fig, TARGETS, {"cycles": args.cycles})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
