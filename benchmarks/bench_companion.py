"""The companion's loop: rate and CPU per cycle against a PX4-like peer on 127.0.0.1.

Run:  python benchmarks/bench_companion.py [--seconds 10] [--rate 50] [--results FILE]
Targets: the loop holds >= 50 Hz (paced at ``--rate``; timing within 1 %) with <= 1 ms of
CPU per cycle on this machine (a Raspberry Pi class computer is about 4x slower).

The peer (``benchmarks/_px4_peer.py``, its own process) plays PX4's side of the MAVLink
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
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MAVLINK20", "1")

from _px4_peer import peer  # noqa: E402
from _results import Target, add_results_option, write_results  # noqa: E402

TARGETS = [Target("loop_rate_hz", ">=", 49.5), Target("cpu_per_cycle_ms", "<=", 1.0)]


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
    add_results_option(ap, "bench_companion")
    args = ap.parse_args()
    from tiltquad_px4.companion.connection import parse_connection
    from tiltquad_px4.companion.lateral import safe_lateral_force
    from tiltquad_px4.companion.runner import CompanionConfig, run_companion
    from tiltquad_px4.companion.setpoints import MANEUVERS, ScriptedSource
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle("aliv3")
    with peer(telemetry=True) as port, tempfile.TemporaryDirectory() as d:
        cfg = CompanionConfig(parse_connection(f"udpin://127.0.0.1:{port}"), args.rate,
                              safe_lateral_force(v), args.seconds,
                              record_path=str(Path(d) / "companion.mcap"))
        res = run_companion(v, cfg, ScriptedSource(MANEUVERS["step-x"], "step-x"),
                            threading.Event())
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
