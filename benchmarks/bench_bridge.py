"""Bridge throughput: lockstep steps/s over TCP on 127.0.0.1 and the bridge's own cost per step.

Run:  python benchmarks/bench_bridge.py [--sim-seconds 10] [--repeat 3] [--px4 BUILD]
      [--results FILE]
Targets: bridge cost <= 100 us per lockstep step (MAVLink encoding/decoding, socket,
lockstep bookkeeping) and bridge + plant >= 2,500 steps/s (10x real time at 250 Hz), so that
PX4, not the bridge, sets the pace; with recording on, bridge + plant >= 4,500 steps/s
against the lean peer; with ``--px4 BUILD`` (a PX4 SITL build folder), ``sitl run`` against
real PX4 >= 3,000 lockstep steps/s with recording on.

Each configuration runs ``--repeat`` times and the best figures are reported (the machine is
shared; CPU time per step of the same code varies by a factor of two with load).
Measured in the same run:
1. the plant alone (4 x 1 ms RK4 steps per 4 ms sensor period) and plant + sensor models;
2. the bridge (in this process) against the reference peer (the PX4 TEST STAND-IN, its own
   process) over TCP, lean (protocol only: what the bridge can do) and full (estimator,
   controllers, mixer: what a Python autopilot lets it do), with and without recording.
The bridge's CPU time per step comes from this process's CPU time (the bridge thread is the
only busy one); its own cost = CPU per step - plant - sensor models (- recording).

Baselines measured in the same run, to read the figures against the machine:
3. the TCP floor: a bare round trip of the same byte counts with a peer process that does no
   work, i.e. what any simulator pays per lockstep step for its socket on this machine;
4. the lean run again with this process and the peer pinned to one CPU (strict alternation:
   no cross-CPU wake-up), where the machine allows it.  On a virtual machine a wake-up of an
   idle CPU is expensive and makes every following microsecond of Python slower;
5. the same session loop with PX4's part played by the bridge's own thread over TCP (no other
   CPU to wake, no idle CPU): what the bridge's code costs on this CPU when nothing halts it.
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from _results import Target, add_results_option, write_results  # noqa: E402

from sitl_bridge import BridgeConfig  # noqa: E402
from sitl_bridge.config import Home  # noqa: E402
from sitl_bridge.feed import SensorFeed  # noqa: E402
from tests.px4_standin.harness import BridgeThread, start_standin  # noqa: E402
from tiltquad_px4.model.dynamics import Plant  # noqa: E402
from tiltquad_px4.model.linear import hover_trim  # noqa: E402
from tiltquad_px4.model.vehicle import load_vehicle  # noqa: E402


def plant_alone(v, n: int) -> tuple[float, float]:
    """us per sensor period: plant only, plant + sensor models."""
    pwm = np.round(hover_trim(v).pwm)
    p = Plant(v, 0.001)
    p.step(pwm, 4)
    t0 = time.perf_counter()
    for _ in range(n):
        p.step(pwm, 4)
    plant_us = (time.perf_counter() - t0) / n * 1e6
    feed = SensorFeed(v, Home(), np.random.default_rng(0))
    t0 = time.perf_counter()
    for k in range(n):
        p.step(pwm, 4)
        feed.sample(p, 4000 * (k + 1))
    both_us = (time.perf_counter() - t0) / n * 1e6
    return plant_us, both_us


def message_costs(v, n: int = 3000) -> dict[str, float]:
    """us per call: pack HIL_SENSOR, pack HIL_STATE_QUATERNION, parse an actuator message,
    map controls to PWM."""
    from sitl_bridge.link import MavlinkLink, mavlink2
    from sitl_bridge.outputs import ActuatorCommands, OutputMap

    link = MavlinkLink(peer_system_id=1)
    px4 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = px4.hil_actuator_controls_encode(4000, [0.5] * 16, 129, 1).pack(px4)
    acts = ActuatorCommands(v, OutputMap.identity(v.n_motors, v.n_servos))
    p = Plant(v, 0.001)
    acc, gyro, mag = np.array([0.0, 0.0, -9.81]), np.zeros(3), np.array([0.2, 0.0, 0.3])
    jobs = {
        "pack HIL_SENSOR": lambda: link.hil_sensor(4000, acc, gyro, mag, 1000.0, 100.0, 15.0,
                                                   7 | 56 | 448 | 6656),
        "pack HIL_STATE_QUATERNION": lambda: link.hil_state_quaternion(
            4000, p.quaternion, p.rates, 38.7, -9.1, 100.0, p.velocity, acc),
        "parse HIL_ACTUATOR_CONTROLS": lambda: link.feed(msg),
        "controls -> PWM": lambda: acts.apply([0.5] * 16, 129),
    }
    out = {}
    for name, fn in jobs.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out[name] = (time.perf_counter() - t0) / n * 1e6
    return out


_ECHO_PEER = """
import socket, sys
c = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
reply = b"r" * int(sys.argv[2])
while c.recv(65536):
    c.sendall(reply)
"""


def tcp_floor(n: int = 5000, send_bytes: int = 140, reply_bytes: int = 81,
              cpu: int | None = None) -> dict:
    """CPU of this process per bare TCP round trip with a do-nothing peer process (the sizes
    of one sensor period: HIL_SENSOR + HIL_STATE_QUATERNION out, HIL_ACTUATOR_CONTROLS back)."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    peer = subprocess.Popen([sys.executable, "-c", _ECHO_PEER, str(srv.getsockname()[1]),
                             str(reply_bytes)])
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    old = _pin(cpu, peer.pid)
    try:
        msg = b"s" * send_bytes
        for _ in range(200):
            conn.sendall(msg)
            conn.recv(65536)
        c0, r0, w0 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF), \
            time.perf_counter()
        for _ in range(n):
            conn.sendall(msg)
            conn.recv(65536)
        cpu_s, wall = time.process_time() - c0, time.perf_counter() - w0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
    finally:
        _unpin(old)
        conn.close()
        srv.close()
        peer.wait(timeout=10)
    return {"cpu_us": cpu_s / n * 1e6, "kernel_us": (r1.ru_stime - r0.ru_stime) / n * 1e6,
            "round_trips_per_s": n / wall}


def _pin(cpu: int | None, peer_pid: int | None):
    """Pin the calling thread (and the peer process) to ``cpu``; returns the old affinity
    (None: nothing pinned).  Threads started afterwards inherit it."""
    if cpu is None:
        return None
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {cpu})
    if peer_pid is not None:
        os.sched_setaffinity(peer_pid, {cpu})
    return old


def _unpin(old) -> None:
    if old is not None:
        os.sched_setaffinity(0, old)


def through_bridge(v, sim_s: float, lean: bool, record: bool, workdir: Path,
                   cpu: int | None = None) -> dict:
    rec = str(workdir / f"bench-{lean}-{record}.mcap") if record else None
    cfg = BridgeConfig(port=0, speed=0.0, free_run_speed=0.0, duration_s=sim_s + 1.0,
                       stall_timeout_s=20.0, record_path=rec)
    old = _pin(cpu, None)                  # before the bridge thread starts: it inherits it
    bt = BridgeThread(v, cfg)
    extra = {"PX4_STANDIN_LEAN": "1"} if lean else {}
    proc = start_standin(bt.port, workdir / f"wd-{lean}-{record}", **extra)
    if cpu is not None:
        os.sched_setaffinity(proc.pid, {cpu})
    # measure from the first reply (lockstep engaged) to the end
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        p = bt.bridge.plant
        if p is not None and p.time >= 1.05:
            break
        time.sleep(0.001)
    t_sim0 = bt.bridge.plant.time
    c0, r0, wall0 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF), \
        time.perf_counter()
    bt.join(600.0)
    cpu_s, wall = time.process_time() - c0, time.perf_counter() - wall0
    system = resource.getrusage(resource.RUSAGE_SELF).ru_stime - r0.ru_stime
    _unpin(old)
    proc.communicate(timeout=30)
    s = bt.sessions[0]
    steps = (s.sim_time_s - t_sim0) / 0.004
    return {"steps_per_s": steps / wall, "bridge_cpu_us": cpu_s / steps * 1e6,
            "kernel_us": system / steps * 1e6,
            "replies": s.replies, "stalls": s.stalls}


def same_thread(v, sim_s: float) -> dict:
    """The bridge's session loop where this thread also plays PX4 over TCP on 127.0.0.1.

    After each sensor message the loop's ``_send`` reads it on PX4's end of the connection and
    writes the HIL_ACTUATOR_CONTROLS reply there, so the lockstep wait finds it at once: the
    same code path (session loop, MAVLink, lockstep, controls -> PWM, TCP system calls) with no
    other CPU to wake.  PX4's part (its recv, packing the reply, its send) is timed in the
    hook and left out.
    """
    from sitl_bridge.link import mavlink2
    from sitl_bridge.server import Bridge, Session

    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    px4_end = socket.create_connection(srv.getsockname())
    conn, _ = srv.accept()
    srv.close()
    for s in (conn, px4_end):
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    px4 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    reply = px4.hil_actuator_controls_encode(0, [0.0] * 16, 129, 1)
    t_engage_us = 1_000_000
    clock = {"peer_s": 0.0, "cpu0": None, "steps0": 0}

    class PeerInThread(Session):
        def _send(self, data: bytes) -> None:
            super()._send(data)
            if self.t_us < t_engage_us:                  # PX4 not answering yet
                px4_end.recv(65536)
                return
            if clock["cpu0"] is None:
                clock["cpu0"], clock["steps0"] = time.thread_time(), self.step
            t0 = time.perf_counter()
            px4_end.recv(65536)
            reply.time_usec = self.t_us
            px4_end.sendall(reply.pack(px4))
            clock["peer_s"] += time.perf_counter() - t0

    cfg = BridgeConfig(port=0, speed=0.0, free_run_speed=0.0, duration_s=1.0 + sim_s,
                       stall_timeout_s=5.0, record_path=None, wait_for_heartbeat_s=0.0)
    session = PeerInThread(Bridge(v, cfg), conn, None)
    session.heartbeat_seen = True
    try:
        session._loop(time.monotonic())
        cpu_s = time.thread_time() - clock["cpu0"]
    finally:
        conn.close()
        px4_end.close()
    steps = session.step - clock["steps0"]
    return {"cpu_us": cpu_s / steps * 1e6, "peer_us": clock["peer_s"] / steps * 1e6,
            "replies": session.policy.replies}


def plant_baseline(v, repeat: int) -> dict:
    """Best plant and plant + sensor model costs per sensor period, and the message costs."""
    runs = [plant_alone(v, 5000) for _ in range(repeat)]
    plant_us = min(r[0] for r in runs)
    both_us = min(r[1] for r in runs)
    print(f"plant alone:             {plant_us:7.1f} us per 4 ms period "
          f"({1e6 / plant_us:8.0f} steps/s)")
    print(f"plant + sensor models:   {both_us:7.1f} us per period "
          f"({1e6 / both_us:8.0f} steps/s)")
    costs = message_costs(v)
    for name, us in costs.items():
        print(f"  {name:28s} {us:6.1f} us")
    return {"plant_us_per_period": plant_us, "plant_sensors_us_per_period": both_us,
            "message_costs_us": costs}


def bridge_runs(v, args, tmp: Path, both_us: float) -> dict:
    """The lockstep runs through the bridge: lean and full peer, recording off and on."""
    out = {}
    for lean, record in ((True, False), (True, True), (False, True)):
        rs = [through_bridge(v, args.sim_seconds, lean, record, tmp)
              for _ in range(args.repeat)]
        r = min(rs, key=lambda x: x["bridge_cpu_us"])
        r["steps_per_s"] = max(x["steps_per_s"] for x in rs)
        own = r["bridge_cpu_us"] - both_us
        key = f"{'lean' if lean else 'full'}_recording_{'on' if record else 'off'}"
        name = f"{'lean' if lean else 'full'} peer, recording {'on ' if record else 'off'}"
        print(f"{name}: {r['steps_per_s']:7.0f} lockstep steps/s; bridge process "
              f"{r['bridge_cpu_us']:6.1f} us CPU/step -> bridge + plant capacity "
              f"{1e6 / r['bridge_cpu_us']:6.0f} steps/s; bridge's own cost "
              f"{own:6.1f} us/step, of it {r['kernel_us']:5.1f} us in the kernel (TCP) "
              f"(stalls {r['stalls']})")
        out[key] = {**r, "own_cost_us": own, "capacity_steps_per_s": 1e6 / r["bridge_cpu_us"]}
        if lean and not record:
            each = sorted(x["bridge_cpu_us"] - both_us for x in rs)
            out[key]["own_cost_each_run_us"] = each
            print(f"  own cost of each of the {len(rs)} runs: "
                  f"{', '.join(f'{x:.1f}' for x in each)} us/step (the best is the code's "
                  f"cost; the spread is the shared machine)")
    return out


def one_cpu_baseline(v, args, tmp: Path, both_us: float) -> dict | None:
    """The lean run and the TCP floor with the bridge and the peer pinned to one CPU."""
    if not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2:
        return None
    cpu = min(os.sched_getaffinity(0))
    rs = [through_bridge(v, args.sim_seconds, True, False, tmp, cpu=cpu)
          for _ in range(args.repeat)]
    r = min(rs, key=lambda x: x["bridge_cpu_us"])
    f1 = min((tcp_floor(cpu=cpu) for _ in range(args.repeat)), key=lambda x: x["cpu_us"])
    steps = max(x["steps_per_s"] for x in rs)
    own = r["bridge_cpu_us"] - both_us
    print(f"lean peer, recording off, bridge and peer on CPU {cpu}: "
          f"{steps:7.0f} lockstep steps/s; bridge process "
          f"{r['bridge_cpu_us']:6.1f} us CPU/step; bridge's own cost "
          f"{own:6.1f} us/step (TCP floor on one CPU {f1['cpu_us']:5.1f} us)")
    return {"cpu": cpu, "steps_per_s": steps, "bridge_cpu_us": r["bridge_cpu_us"],
            "own_cost_us": own, "tcp_floor_cpu_us": f1["cpu_us"]}


def baselines(v, args, tmp: Path, both_us: float, lean_own: float) -> dict:
    """TCP floor, one-CPU run and same-thread session loop (see the module docstring)."""
    floor = min((tcp_floor() for _ in range(args.repeat)), key=lambda x: x["cpu_us"])
    print(f"baseline, TCP floor of this machine (bare round trip, do-nothing peer): "
          f"{floor['cpu_us']:6.1f} us CPU/step, of it {floor['kernel_us']:5.1f} us in the "
          f"kernel ({floor['round_trips_per_s']:6.0f} round trips/s)")
    print(f"  -> the lean bridge above the socket floor: {lean_own - floor['cpu_us']:6.1f} "
          f"us/step (MAVLink, lockstep bookkeeping, controls -> PWM)")
    out: dict = {"tcp_floor": floor, "lean_above_tcp_floor_us": lean_own - floor["cpu_us"],
                 "one_cpu": one_cpu_baseline(v, args, tmp, both_us)}
    rs = [same_thread(v, args.sim_seconds) for _ in range(args.repeat)]
    r = min(rs, key=lambda x: x["cpu_us"] - x["peer_us"])
    own = r["cpu_us"] - r["peer_us"] - both_us
    print(f"baseline, the same session loop with PX4's reply written by the bridge's own "
          f"thread (TCP, no other CPU to wake): {own:6.1f} "
          f"us/step own cost ({r['cpu_us']:6.1f} us CPU/step, of it PX4's part "
          f"{r['peer_us']:5.1f} us and plant + sensors {both_us:5.1f} us)")
    out["same_thread"] = {**r, "own_cost_us": own}
    return out


TARGETS = [Target("lean_own_cost_us", "<=", 100.0),
           Target("lean_capacity_steps_per_s", ">=", 2500.0),
           Target("lean_recording_on_capacity_steps_per_s", ">=", 4500.0)]
PX4_TARGET = Target("px4_steps_per_s", ">=", 3000.0)


def real_px4(build: str, instance: int, workdir: Path, repeat: int) -> dict:
    """``tiltquad-px4 sitl run`` against a real PX4 SITL build (recording on, no report):
    the best lockstep speed of ``repeat`` runs and the bridge thread's CPU per step."""
    import json

    runs = []
    for k in range(repeat):
        out = workdir / f"px4-{k}"
        cmd = [sys.executable, "-m", "tiltquad_px4", "sitl", "run", "--px4", build, "--out",
               str(out), "--instance", str(instance), "--no-report"]
        subprocess.run(cmd, env=dict(os.environ, PYTHONPATH=str(REPO)), check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)
        try:
            doc = json.loads((out / "run.json").read_text(encoding="utf-8"))
            runs.append({"outcome": doc["outcome"], **{key: doc["bridge"][0][key] for key in (
                "steps", "steps_per_second", "cpu_us_per_step", "stalls")},
                "wait_for_px4_us_per_step": _mean_wait_us(out / "bridge.mcap")})
        except (OSError, ValueError, KeyError, IndexError):
            runs.append({"outcome": "no run.json or no session"})
    flown = [r for r in runs if "steps_per_second" in r]
    if not flown:
        print(f"real PX4 ({build}): no session in {repeat} runs: {runs}")
        return {"px4_runs": runs}
    best = max(flown, key=lambda r: r["steps_per_second"])
    wall_us = 1e6 / best["steps_per_second"]
    print(f"real PX4 SITL, sitl run with recording: {best['steps_per_second']:7.0f} lockstep "
          f"steps/s ({wall_us:5.0f} us per step, of it the bridge thread "
          f"{best['cpu_us_per_step']:5.0f} us CPU and {best['wait_for_px4_us_per_step']:5.0f} "
          f"us waiting for PX4's reply; the rest: the free run before lockstep and time "
          f"runnable but not scheduled) -> "
          f"{'PASS' if best['steps_per_second'] >= PX4_TARGET.limit else 'FAIL'} "
          f"(target >= {PX4_TARGET.limit:.0f})")
    return {"px4_steps_per_s": best["steps_per_second"],
            "px4_bridge_cpu_us_per_step": best["cpu_us_per_step"],
            "px4_wait_us_per_step": best["wait_for_px4_us_per_step"],
            "px4_wall_us_per_step": wall_us, "px4_runs": runs}


def _mean_wait_us(mcap: Path) -> float:
    """Mean wall time per step the bridge waited for PX4's reply (its /bridge/lockstep)."""
    from tiltquad_px4.recording import read_recording

    wait = np.asarray(read_recording(mcap)["/bridge/lockstep"]["wall_wait_s"], dtype=float)
    return float(np.nanmean(wait) * 1e6)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=10.0,
                    help="simulated seconds per bridge run (default 10)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs per configuration; the best is reported (the machine is "
                         "shared: CPU time per step varies with load)")
    ap.add_argument("--px4", default=None, metavar="BUILD",
                    help="also fly 'sitl run' against this PX4 SITL build folder")
    ap.add_argument("--instance", type=int, default=1,
                    help="PX4 instance of the --px4 runs (default 1)")
    add_results_option(ap, "bench_bridge")
    args = ap.parse_args()
    v = load_vehicle("aliv3")
    import fastcrc  # noqa: F401  pymavlink uses it for the CRC when installed
    from pymavlink.dialects.v20 import common

    print(f"pymavlink CRC: {'fastcrc' if common.mcrf4xx is not None else 'pure Python'}")
    fig = plant_baseline(v, args.repeat)
    both_us = fig["plant_sensors_us_per_period"]
    with tempfile.TemporaryDirectory() as tmp:
        fig["runs"] = bridge_runs(v, args, Path(tmp), both_us)
        lean = fig["runs"]["lean_recording_off"]
        fig["lean_own_cost_us"] = lean["own_cost_us"]
        fig["lean_capacity_steps_per_s"] = lean["capacity_steps_per_s"]
        fig["lean_steps_per_s"] = lean["steps_per_s"]
        rec_on = fig["runs"]["lean_recording_on"]
        fig["lean_recording_on_capacity_steps_per_s"] = rec_on["capacity_steps_per_s"]
        fig["lean_recording_on_steps_per_s"] = rec_on["steps_per_s"]
        fig["baselines"] = baselines(v, args, Path(tmp), both_us, lean["own_cost_us"])
        if args.px4:
            fig.update(real_px4(args.px4, args.instance, Path(tmp), args.repeat))
    targets = TARGETS + ([PX4_TARGET] if args.px4 else [])
    ok = write_results(args.results, "bench_bridge", fig, targets,
                       {"sim_seconds": args.sim_seconds, "repeat": args.repeat,
                        "px4": args.px4})
    print("targets: " + ", ".join(f"{t.figure} {t.op} {t.limit:g}" for t in targets)
          + f": {'all met' if ok else 'NOT all met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK20", "1")
    sys.exit(main())
