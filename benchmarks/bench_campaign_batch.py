"""Campaign speed: the batched closed loop against the single-run simulator, same samples.

Run:  python benchmarks/bench_campaign_batch.py [--samples N] [--quick] [--results FILE]
Targets: the batched closed loop (plant 1 kHz, sensors, both estimator families, LQR) reaches
>= 1,000,000 vehicle-steps/s, so 1,000 samples of 20 s take <= 60 s; and >= 20x the throughput
of the same samples run one at a time through ``Simulation``, metrics included in both.

The samples carry the spreads of a real build: mass +-5 %, inertia +-15 %, K_T and K_Q +-10 %,
motor and servo time constants +-30 %, sensor noise x0.5-2, a 1-cosine gust up to 3 m/s; the
scenario is the first 20 s of attitude-steps.  Figures: the end-to-end rate (set-up, loop and
metrics), the loop alone (the compiled kernels), the loop with one and with two numba threads,
the plant alone (``BatchPlant``, hover) on the same threads, and the single-run rate on a
subset of the same samples.  The ``*_per_cpu_s`` figures (vehicle-steps per CPU second, one
numba thread) hardly depend on how busy the machine is.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections import defaultdict

import numba
import numpy as np
from _results import Target, add_results_option, write_results

from tiltquad_px4.model.dynamics import BatchPlant
from tiltquad_px4.model.linear import hover_trim, linearize
from tiltquad_px4.model.vehicle import Vehicle, load_vehicle
from tiltquad_px4.model.wind import Wind
from tiltquad_px4.sim import batch, batch_kernels
from tiltquad_px4.sim.run_metrics import run_metrics
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

DURATION = 20.0


def sample(v: Vehicle, rng: np.random.Generator) -> tuple[Vehicle, float, Wind]:
    """One vehicle of the spreads above, its noise scale and its gust."""
    u = rng.uniform
    tau = u(0.7, 1.3)
    rotors = tuple(dataclasses.replace(
        r, propeller=dataclasses.replace(r.propeller, kt=r.propeller.kt * u(0.9, 1.1),
                                         kq=r.propeller.kq * u(0.9, 1.1)),
        motor=dataclasses.replace(r.motor, time_constant=r.motor.time_constant * tau))
        for r in v.rotors)
    servos = tuple(dataclasses.replace(s, time_constant=s.time_constant * u(0.7, 1.3))
                   for s in v.servos)
    k = u(0.85, 1.15)
    inertia = tuple(tuple(x * k for x in row) for row in v.inertia_matrix)
    out = dataclasses.replace(v, mass=v.mass * u(0.95, 1.05), inertia_matrix=inertia,
                              rotors=rotors, servos=servos)
    gust = Wind(gust_speed=u(0.0, 3.0), gust_from_deg=u(0.0, 360.0), gust_start=u(2.0, 15.0),
                gust_duration=u(0.5, 3.0))
    return out, float(np.exp(u(np.log(0.5), np.log(2.0)))), gust


class LoopTimer:
    """Wall time spent inside the compiled kernels (wraps ``advance_batch``)."""

    def __init__(self) -> None:
        self.seconds = self.cpu_seconds = 0.0
        self._inner = batch_kernels.advance_batch

    def __call__(self, *args) -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        self._inner(*args)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.process_time() - c0


def run_batch(sc, nominal, samples, seeds, cpu: dict | None = None) -> tuple[float, float]:
    """(wall s end to end, wall s in the kernels) of one simulate_batch call; ``cpu``
    receives the CPU seconds of both (all threads of the process)."""
    timer = LoopTimer()
    batch.bk.advance_batch = timer
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        batch.simulate_batch(sc, [s[0] for s in samples], seeds,
                             noise_scale=[s[1] for s in samples],
                             wind=[s[2] for s in samples], nominal=nominal)
        wall = time.perf_counter() - t0
        if cpu is not None:
            cpu["total"], cpu["loop"] = time.process_time() - c0, timer.cpu_seconds
    finally:
        batch.bk.advance_batch = timer._inner
    return wall, timer.seconds


def plant_only(v: Vehicle, n: int, steps: int) -> tuple[float, float]:
    """Vehicle-steps per wall second and per CPU second of the plant alone (BatchPlant,
    the same numba threads)."""
    bp = BatchPlant(v, n)
    pwm = np.tile(hover_trim(v).pwm, (n, 1))
    bp.step(pwm, 10)
    t0, c0 = time.perf_counter(), time.process_time()
    bp.step(pwm, steps)
    return (n * steps / (time.perf_counter() - t0), n * steps / (time.process_time() - c0))


def run_single(sc, nominal, samples, seeds) -> float:
    """Wall s of the same samples one at a time through Simulation, metrics included."""
    lin = linearize(nominal)
    t0 = time.perf_counter()
    for (v, scale, wind), seed in zip(samples, seeds):
        cols: dict = defaultdict(lambda: defaultdict(list))

        def sink(ch, t, msg, cols=cols):
            c = cols[ch]
            c["t"].append(t)
            for k, x in msg.items():
                c[k].append(x)

        sim = Simulation(batch.with_noise_scale(v, scale), sc, SimConfig(), seed=seed,
                         wind=wind, model_vehicle=nominal, linear_model=lin)
        sim.run(sink)
        run_metrics({ch: {k: np.asarray(x) for k, x in c.items()} for ch, c in cols.items()},
                    sc, {})
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000, help="batch size (default 1000)")
    ap.add_argument("--single", type=int, default=8,
                    help="samples run one at a time for the comparison (default 8)")
    ap.add_argument("--quick", action="store_true", help="200 samples, 4 single runs")
    add_results_option(ap, "bench_campaign_batch")
    args = ap.parse_args()
    n, n_single = (200, 4) if args.quick else (args.samples, args.single)
    v = load_vehicle("aliv3")
    sc = dataclasses.replace(load_scenario("attitude-steps"), duration=DURATION)
    rng = np.random.default_rng(2024)
    samples = [sample(v, rng) for _ in range(n)]
    seeds = list(range(n))
    steps = DURATION * 1000.0
    print("compiling (cached after the first run) ...", file=sys.stderr)
    run_batch(dataclasses.replace(sc, duration=0.1), v, samples[:2], seeds[:2])
    threads, plant, cpu = {}, {}, {}
    n_thr = min(n, 200)
    for k in (1, 2):
        numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
        _, loop = run_batch(sc, v, samples[:n_thr], seeds[:n_thr], cpu if k == 1 else None)
        threads[k] = n_thr * steps / loop
        plant[k], plant_cpu = plant_only(v, n_thr, int(steps) // 4)
        if k == 1:
            cpu["plant"] = plant_cpu
        print(f"{k} thread(s), {n_thr} samples: loop alone {threads[k] / 1e6:.2f} M, plant "
              f"alone {plant[k] / 1e6:.2f} M vehicle-steps/s")
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    wall, loop = run_batch(sc, v, samples, seeds)
    rate, loop_rate = n * steps / wall, n * steps / loop
    single_wall = run_single(sc, v, samples[:n_single], seeds[:n_single])
    single_rate = n_single * steps / single_wall
    campaign = 1000 * steps / rate
    print(f"batch, {n} samples x {DURATION:g} s: {wall:.1f} s ({loop:.1f} s in the loop)")
    print(f"  end to end {rate / 1e6:.2f} M vehicle-steps/s, loop alone "
          f"{loop_rate / 1e6:.2f} M vehicle-steps/s")
    print(f"single runs, {n_single} samples: {single_wall:.1f} s, "
          f"{single_rate / 1e6:.3f} M vehicle-steps/s")
    print(f"speed-up {rate / single_rate:.1f}x; 1000 x {DURATION:g} s campaign: "
          f"{campaign:.0f} s")
    figures = {"batch_vehicle_steps_per_s": rate, "loop_vehicle_steps_per_s": loop_rate,
               "loop_1_thread_vehicle_steps_per_s": threads[1],
               "loop_2_threads_vehicle_steps_per_s": threads[2],
               "plant_alone_1_thread_vehicle_steps_per_s": plant[1],
               "plant_alone_2_threads_vehicle_steps_per_s": plant[2],
               "plant_alone_per_cpu_s": cpu["plant"],
               "loop_per_cpu_s": n_thr * steps / cpu["loop"],
               "end_to_end_per_cpu_s": n_thr * steps / cpu["total"],
               "single_run_vehicle_steps_per_s": single_rate,
               "speedup_vs_single_runs": rate / single_rate,
               "campaign_1000x20s_wall_s": campaign, "batch_wall_s": wall}
    targets = [Target("batch_vehicle_steps_per_s", ">=", 1e6),
               Target("speedup_vs_single_runs", ">=", 20.0),
               Target("campaign_1000x20s_wall_s", "<=", 60.0)]
    ok = write_results(args.results, "bench_campaign_batch", figures, targets,
                       {"samples": n, "single_samples": n_single, "duration_s": DURATION,
                        "numba_threads": numba.config.NUMBA_NUM_THREADS,
                        "numba_threading_layer": numba.threading_layer()})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
