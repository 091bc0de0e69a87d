"""Campaign throughput: the single-run path against the campaign engine, same samples.

Run:  python benchmarks/bench_campaign.py [--quick] [--samples N] [--batch-samples M]
      [--results FILE]

Flies N samples of the built-in aliv3-robustness campaign (attitude-steps) three ways in the
same run: the bare single-run loop (``Simulation.run`` with no recording, one sample after
the other: the fastest one-at-a-time path), the sequential engine (``run_chunk``: the
single-run path with its MCAP, metrics.json and envelope, as ``sim campaign`` flies a
sample) and the batch engine (the batched closed loop, M samples in one chunk). Figures:
vehicle-steps per second (samples x plant steps / wall time) of each, and the time a
1,000-sample campaign of 20 s samples would take.
Targets: the batch engine >= 1,000,000 vehicle-steps/s and >= 20x the bare single-run path.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from _results import Target, add_results_option, write_results

from tiltquad_px4.campaign import load_campaign
from tiltquad_px4.campaign.engine import EngineSpec, run_chunk, sample_vehicle_doc
from tiltquad_px4.campaign.sampling import draw_samples
from tiltquad_px4.model.vehicle import load_vehicle, parse_vehicle, vehicle_to_dict
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

SCENARIO = "attitude-steps"
CAMPAIGN_SAMPLES, CAMPAIGN_SECONDS = 1000, 20.0


def _bare(spec: EngineSpec, indices: list[int]) -> float:
    """Wall time of the samples through Simulation.run, nothing recorded."""
    sc = load_scenario(SCENARIO)
    t0 = time.perf_counter()
    for s in draw_samples(spec.campaign, spec.vehicle_doc, indices):
        v = parse_vehicle(sample_vehicle_doc(spec, s), "sample")
        Simulation(v, sc, SimConfig(), seed=s.seed).run(None)
    return time.perf_counter() - t0


def _engine(spec: EngineSpec, indices: list[int]) -> float:
    t0 = time.perf_counter()
    run_chunk(spec, indices)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 samples")
    ap.add_argument("--samples", type=int, default=6,
                    help="samples of the two single-run paths (default 6)")
    ap.add_argument("--batch-samples", type=int, default=128,
                    help="samples of the batch engine, one chunk (default 128)")
    add_results_option(ap, "bench_campaign")
    args = ap.parse_args()
    n = 2 if args.quick else max(1, args.samples)
    c = dataclasses.replace(load_campaign("aliv3-robustness"), scenarios=(SCENARIO,))
    spec = EngineSpec(c, "sequential", vehicle_to_dict(load_vehicle("aliv3")))
    run_chunk(spec, [n + 1])                       # warm-up: numba cache, imports
    steps = n * load_scenario(SCENARIO).duration * SimConfig().plant_rate
    idx = list(range(n))
    rates = {"bare_single_run": steps / _bare(spec, idx),
             "sequential_engine": steps / _engine(spec, idx)}
    nb = 8 if args.quick else max(1, args.batch_samples)
    bspec = dataclasses.replace(spec, engine="batch")
    run_chunk(bspec, [nb + 1])                     # warm-up: the batch kernels' cache
    rates["batch_engine"] = steps / n * nb / _engine(bspec, list(range(nb)))
    print(f"{n} samples of {SCENARIO}, plant {SimConfig().plant_rate:g} Hz")
    print(f"{'path':20s} {'vehicle-steps/s':>16s} {'1,000 x 20 s campaign':>22s}")
    fig: dict = {"samples": n, "batch_samples": nb}
    for name, r in rates.items():
        camp = CAMPAIGN_SAMPLES * CAMPAIGN_SECONDS * SimConfig().plant_rate / r
        print(f"{name:20s} {r:16,.0f} {camp:20.0f} s")
        fig[f"{name}_vehicle_steps_per_s"] = r
        fig[f"{name}_campaign_1000x20s_s"] = camp
    fig["sequential_vs_bare"] = rates["sequential_engine"] / rates["bare_single_run"]
    fig["batch_vs_bare"] = rates["batch_engine"] / rates["bare_single_run"]
    targets = [Target("batch_engine_vehicle_steps_per_s", ">=", 1e6),
               Target("batch_vs_bare", ">=", 20.0)]
    ok = write_results(args.results, "bench_campaign", fig, targets,
                       {"quick": args.quick, "scenario": SCENARIO})
    for t in targets:
        print(f"{t.figure} = {fig[t.figure]:,.2f} (target {t.op} {t.limit:,g})")
    print("OK" if ok else "BELOW TARGET")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
