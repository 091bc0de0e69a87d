"""Closed-loop speed: plant 1 kHz + sensors + estimators + controllers, per scenario.

Run:  python benchmarks/bench_closed_loop.py [--quick] [--results FILE]
Target: the full closed loop for one vehicle >= 20x faster than real time,
printed for every built-in scenario; and in the same run the ratio against the same loop with
the plant integrated step by step by scipy's solve_ivp (RK45 on the model's own compiled
right-hand side, one call per 1 ms plant step, actuator hold rules applied between calls).

Columns: real-time factor of the loop alone (messages dropped), and with the MCAP recording
(``sim run`` writes one); the solve_ivp loop is timed on the first seconds of attitude-steps.

As a user meets it: ``tiltquad-px4 sim run attitude-steps --out DIR`` as a whole process
(interpreter start, imports, numba's cache, the run, the recording read back, metrics.json,
the plots), median of ``--repeat`` runs: target >= 15x real time. Its parts are timed in a
fresh process of their own (CPU time of each phase).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import Target, add_results_option, write_results
from scipy.integrate import solve_ivp

from tiltquad_px4.model.actuators import motor_speed_command, servo_angle_target, servo_hold
from tiltquad_px4.model.dynamics import Plant, rhs
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.recording import Recorder
from tiltquad_px4.sim.run import SIM_CHANNELS
from tiltquad_px4.sim.scenarios import BUILTIN, load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

TARGET = 20.0
TARGET_PROCESS = 15.0
REPO = Path(__file__).resolve().parents[1]

_PARTS = """
import json, sys, tempfile, time
from pathlib import Path
parts, t0 = {}, time.process_time()
def lap(name):
    global t0
    t = time.process_time(); parts[name] = t - t0; t0 = t
import numpy, numba, scipy.linalg, scipy.optimize
lap("import numpy, numba, scipy")
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.recording import Recorder, read_recording
from tiltquad_px4.recording.scene import VehicleScene
from tiltquad_px4.sim.run import SIM_CHANNELS
from tiltquad_px4.sim.run_metrics import run_metrics
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation
lap("import tiltquad_px4")
v, sc = load_vehicle("aliv3"), load_scenario("attitude-steps")
sim = Simulation(v, sc, SimConfig(), seed=0)
lap("vehicle, linear model, numba cache")
sim.run(None)
lap("loop, recording off")
sim = Simulation(v, sc, SimConfig(), seed=0)
out = Path(tempfile.mkdtemp())
t0 = time.process_time()
with Recorder(out / "run.mcap", extra_channels=SIM_CHANNELS, scene=VehicleScene(v)) as rec:
    sim.run(rec.write)
lap("loop, recording on")
parts["recording"] = parts["loop, recording on"] - parts["loop, recording off"]
data = read_recording(out / "run.mcap")
lap("read the recording back")
run_metrics(data, sc, {})
lap("metrics")
from tiltquad_px4.sim.plots import plot_run
plot_run(data, out, sc.name)
lap("PNG plots (matplotlib)")
print(json.dumps(parts))
"""


def whole_process(repeat: int) -> dict:
    """``sim run attitude-steps`` as a whole process: median wall time and CPU, x real time;
    and the CPU time of its phases in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    sim_s = load_scenario("attitude-steps").duration
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeat):
            cmd = [sys.executable, "-m", "tiltquad_px4", "sim", "run", "attitude-steps",
                   "--out", str(Path(d) / f"r{k}")]
            c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
            c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime)
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    parts = json.loads(subprocess.run([sys.executable, "-c", _PARTS], check=True, env=env,
                                      capture_output=True, text=True).stdout.splitlines()[-1])
    print(f"\nsim run attitude-steps as a whole process ({sim_s:g} s simulated), median of "
          f"{repeat}: {wall:.2f} s wall ({sim_s / wall:.1f}x real time), {cpu:.2f} s CPU "
          f"({sim_s / cpu:.1f}x real time on CPU time) -> "
          f"{'PASS' if sim_s / wall >= TARGET_PROCESS else 'FAIL'} (target >= "
          f"{TARGET_PROCESS:g}x)")
    for name, t in parts.items():
        print(f"  {name:36s} {t:6.2f} s CPU")
    return {"process_x_real_time": sim_s / wall, "process_wall_s": wall,
            "process_cpu_s": cpu, "process_cpu_x_real_time": sim_s / cpu,
            "process_parts_cpu_s": parts}


class IvpPlant(Plant):
    """The same plant, integrated by ``scipy.integrate.solve_ivp`` one step at a time."""

    def step(self, pwm: np.ndarray, n: int = 1) -> None:
        a = self.arrays
        nm, ns = a.n_motors, a.n_servos
        x = self.state
        w_cmd = np.array([motor_speed_command(float(pwm[i]), a.motors[i]) for i in range(nm)])
        hb = 13 + nm + ns
        for j in range(ns):
            x[hb + j] = servo_hold(float(pwm[nm + j]), x[hb + j], a.servos[j])
        a_tgt = np.array([servo_angle_target(x[hb + j], a.servos[j]) for j in range(ns)])
        dx = np.empty_like(x)

        def f(_t: float, y: np.ndarray) -> np.ndarray:
            rhs(y, w_cmd, a_tgt, a.body, a.rotors, a.motors, a.servos, dx)
            return dx.copy()

        for _ in range(n):
            v0, w0 = x[3:6].copy(), x[10:13].copy()
            sol = solve_ivp(f, (0.0, self.dt), x, method="RK45", rtol=1e-8, atol=1e-10)
            x[:] = sol.y[:, -1]
            x[6:10] /= np.linalg.norm(x[6:10])
            self._acc[0:3] = (x[3:6] - v0) / self.dt
            self._acc[3:6] = (x[10:13] - w0) / self.dt
            self.time += self.dt


def run(vehicle, lin, scenario, record: bool, plant_cls=Plant, duration: float | None = None):
    sc = scenario
    if duration is not None:
        from dataclasses import replace

        sc = replace(sc, duration=duration)
    sim = Simulation(vehicle, sc, SimConfig(), seed=0, linear_model=lin)
    if plant_cls is not Plant:
        sim.plant = plant_cls(vehicle, dt=sim.plant.dt)
    if record:
        with tempfile.TemporaryDirectory() as d, \
                Recorder(Path(d) / "run.mcap", extra_channels=SIM_CHANNELS) as rec:
            res = sim.run(rec.write)
    else:
        res = sim.run(None)
    return res


def scenario_rates(v, lin, names) -> dict[str, dict[str, float]]:
    """Real-time factor of every scenario, loop alone and with the MCAP recording."""
    print(f"{'scenario':32s} {'sim s':>6s} {'loop x RT':>10s} {'+MCAP x RT':>11s}")
    out = {}
    for name in names:
        sc = load_scenario(name)
        r0 = run(v, lin, sc, False)
        r1 = run(v, lin, sc, True)
        out[name] = {"sim_s": sc.duration, "loop_x_real_time": r0.real_time_factor,
                     "with_mcap_x_real_time": r1.real_time_factor}
        print(f"{name:32s} {sc.duration:6.0f} {r0.real_time_factor:10.1f} "
              f"{r1.real_time_factor:11.1f}")
    return out


def ivp_comparison(v, lin, dur: float) -> dict[str, float]:
    """The solve_ivp loop against ours on the first ``dur`` s of attitude-steps."""
    sc = load_scenario("attitude-steps")
    t0 = time.perf_counter()
    ivp = run(v, lin, sc, False, plant_cls=IvpPlant, duration=dur)
    ivp_wall = time.perf_counter() - t0
    ours = run(v, lin, sc, False, duration=dur)
    print(f"\nsolve_ivp loop (first {dur:g} s of attitude-steps): "
          f"{ivp.real_time_factor:.2f}x real time ({ivp_wall:.1f} s wall)")
    print(f"our loop, same {dur:g} s:                       {ours.real_time_factor:.1f}x real "
          "time")
    speedup = ours.real_time_factor / ivp.real_time_factor
    print(f"speed-up over solve_ivp stepping: {speedup:.0f}x")
    return {"solve_ivp_loop_x_real_time": ivp.real_time_factor,
            "our_loop_same_window_x_real_time": ours.real_time_factor,
            "speedup_vs_solve_ivp_loop": speedup, "solve_ivp_window_s": dur}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="first three scenarios only and a 1 s solve_ivp window")
    ap.add_argument("--repeat", type=int, default=3,
                    help="whole-process runs of sim run attitude-steps (default 3)")
    add_results_option(ap, "bench_closed_loop")
    args = ap.parse_args()
    v = load_vehicle("aliv3")
    lin = linearize(v)
    run(v, lin, load_scenario("altitude-step"), False, duration=0.5)   # warm-up (numba cache)
    per = scenario_rates(v, lin, BUILTIN[:3] if args.quick else BUILTIN)
    fig: dict = ivp_comparison(v, lin, 1.0 if args.quick else 3.0)
    worst = min(r["loop_x_real_time"] for r in per.values())
    fig = {"slowest_loop_x_real_time": worst,
           "slowest_with_mcap_x_real_time": min(r["with_mcap_x_real_time"]
                                                for r in per.values()),
           **fig, "scenarios": per}
    fig.update(whole_process(args.repeat))
    ok = write_results(args.results, "bench_closed_loop", fig,
                       [Target("slowest_loop_x_real_time", ">=", TARGET),
                        Target("process_x_real_time", ">=", TARGET_PROCESS)],
                       {"quick": args.quick, "repeat": args.repeat})
    print(f"\nslowest scenario loop: {worst:.1f}x real time (target >= {TARGET:g}x): "
          f"{'OK' if ok else 'BELOW TARGET'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
