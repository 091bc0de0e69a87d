"""The companion's loop: rate and CPU per cycle against a PX4-like peer on 127.0.0.1.

Run:  python benchmarks/bench_companion.py [--seconds 10] [--rate 50] [--results FILE]
Targets: the loop holds >= 50 Hz (paced at ``--rate``; timing within 1 %) with <= 1 ms of
CPU per cycle on this machine (a Raspberry Pi class computer is about 4x slower).

The peer (this script with ``--peer PORT``, its own process) plays PX4's side of the MAVLink
UDP link: HEARTBEAT armed in OFFBOARD, LOCAL_POSITION_NED and ATTITUDE at 50 Hz,
EXTENDED_SYS_STATE in air, COMMAND_ACK for every command.  The companion runs in this process
exactly as ``tiltquad-px4 companion --maneuver step-x --record FILE`` does (set-point,
DO_SET_ACTUATOR and the MCAP log every cycle).  Printed: CPU per cycle (this process), the
rate, the link's send cost per cycle (SET_POSITION_TARGET_LOCAL_NED + DO_SET_ACTUATOR) and the
lateral law alone.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MAVLINK20", "1")

from _results import Target, add_results_option, write_results  # noqa: E402

TARGETS = [Target("loop_rate_hz", ">=", 49.5), Target("cpu_per_cycle_ms", "<=", 1.0)]


def peer(port: int) -> None:
    """PX4's side: telemetry to the companion's port, an ACK for every command."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                      source_component=1)
    mav = conn.mav
    t0 = time.monotonic()
    next_hb = next_tm = t0
    while True:
        now = time.monotonic()
        if now >= next_hb:
            next_hb += 0.5
            mav.heartbeat_send(2, 12, 128 | 1, 6 << 16, 4)        # armed, OFFBOARD
            mav.extended_sys_state_send(0, 2)                       # in air
        if now >= next_tm:
            next_tm += 0.02
            ms = int((now - t0) * 1000)
            mav.local_position_ned_send(ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0)
            mav.attitude_send(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        m = conn.recv_match(blocking=True, timeout=0.005)
        if m is not None and m.get_type() == "COMMAND_LONG":
            mav.command_ack_send(m.command, 0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def law_cost(n: int = 2000) -> float:
    """Seconds of CPU per LateralLaw.update (the physics alone)."""
    import numpy as np

    from tiltquad_px4.companion.lateral import LateralLaw, Setpoint, safe_lateral_force
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle("aliv3")
    law = LateralLaw(v, safe_lateral_force(v))
    pos, vel, sp = np.zeros(3), np.zeros(3), Setpoint(1.0, 0.5, -2.0, 0.0)
    c0 = time.process_time()
    for _ in range(n):
        law.update(pos, vel, 0.0, sp, 0.02)
    return (time.process_time() - c0) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="run length (default 10 s)")
    ap.add_argument("--rate", type=float, default=50.0, help="loop rate (default 50 Hz)")
    ap.add_argument("--peer", type=int, metavar="PORT", help=argparse.SUPPRESS)
    add_results_option(ap, "bench_companion")
    args = ap.parse_args()
    if args.peer is not None:
        peer(args.peer)
        return 0
    from tiltquad_px4.companion.connection import parse_connection
    from tiltquad_px4.companion.lateral import safe_lateral_force
    from tiltquad_px4.companion.runner import CompanionConfig, run_companion
    from tiltquad_px4.companion.setpoints import MANEUVERS, ScriptedSource
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle("aliv3")
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, __file__, "--peer", str(port)])
    try:
        with tempfile.TemporaryDirectory() as d:
            cfg = CompanionConfig(parse_connection(f"udpin://127.0.0.1:{port}"), args.rate,
                                  safe_lateral_force(v), args.seconds,
                                  record_path=str(Path(d) / "companion.mcap"))
            res = run_companion(v, cfg, ScriptedSource(MANEUVERS["step-x"], "step-x"),
                                threading.Event())
    finally:
        proc.terminate()
        proc.wait(10)
    fig = {"loop_rate_hz": round(res.rate_hz, 2),
           "cpu_per_cycle_ms": round(res.cpu_per_cycle_s * 1e3, 4),
           "send_per_cycle_ms": round(res.send_s / max(res.cycles, 1) * 1e3, 4),
           "law_per_cycle_ms": round(law_cost() * 1e3, 4),
           "active_share": round(res.active_cycles / max(res.cycles, 1), 3),
           "actuator_acks": res.actuator_acks, "cycles": res.cycles}
    fig["capacity_hz"] = round(1e3 / fig["cpu_per_cycle_ms"], 0) if fig["cpu_per_cycle_ms"] \
        else None
    print(f"loop rate {fig['loop_rate_hz']:.2f} Hz (asked {args.rate:g}), CPU "
          f"{fig['cpu_per_cycle_ms']:.3f} ms per cycle (capacity {fig['capacity_hz']:.0f} Hz), "
          f"link send {fig['send_per_cycle_ms']:.3f} ms, law {fig['law_per_cycle_ms']:.3f} ms, "
          f"active {fig['active_share']:.0%}, {fig['actuator_acks']} acks")
    ok = write_results(args.results, "bench_companion", fig, TARGETS,
                       {"seconds": args.seconds, "rate_hz": args.rate, "record": True})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
