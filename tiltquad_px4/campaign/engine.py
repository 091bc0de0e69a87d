"""Engines that fly chunks of campaign samples: ``run_chunk(spec, indices) -> rows``.

``sequential`` is the single-run path: one :class:`~tiltquad_px4.sim.simulator.Simulation`
per sample and scenario through :func:`~tiltquad_px4.sim.run.run_to_folder` into a
temporary folder, so its metrics are exactly ``sim run``'s (metrics.json) for the sample's
vehicle file and seed. ``batch`` hands a whole chunk to the batched closed loop
(``tiltquad_px4.sim.batch.simulate_batch``), which advances the samples together in compiled
code. Both return one flat row per sample and scenario (:func:`result_row`); the chunk is
drawn from its indices where it runs, so a sample's row does not depend on the chunk, the
process or the machine.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from typing import Any

from tiltquad_px4.campaign.criteria import evaluate, flight_envelope
from tiltquad_px4.campaign.sampling import Sample, apply_draws, draw_samples, scale_sensor_noise
from tiltquad_px4.campaign.spec import ENGINES, Campaign
from tiltquad_px4.errors import UserError

__all__ = ["EngineSpec", "VOLATILE_METRICS", "flatten", "result_row",
           "nominal_vehicle", "run_chunk", "sample_vehicle_doc", "sample_wind", "to_wind"]

#: metrics.json keys that measure the machine, not the flight: left out of the rows
VOLATILE_METRICS = ("real_time_factor", "wall_time_s")


@dataclass(frozen=True)
class EngineSpec:
    """What a worker needs to fly samples: the campaign, the engine, the nominal vehicle."""

    campaign: Campaign
    engine: str
    vehicle_doc: dict[str, Any]

    def check(self) -> None:
        """UserError for an unknown engine."""
        if self.engine not in ENGINES:
            raise UserError(f"--engine: {self.engine!r} is not one of {', '.join(ENGINES)}")


def flatten(metrics: dict, prefix: str = "metric.") -> dict[str, Any]:
    """metrics.json as flat columns: nested keys dotted, step ``i`` as ``step<i>.<signal>.``."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if k in VOLATILE_METRICS:
            continue
        if k == "steps":
            for i, s in enumerate(v):
                out.update(flatten({f: x for f, x in s.items() if f != "signal"},
                                   f"{prefix}step{i}.{s['signal']}."))
        elif isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        elif isinstance(v, (bool, int, float, str)) or v is None:
            out[prefix + k] = math.nan if v is None else v
    return out


def sample_wind(campaign: Campaign, sample: Sample) -> dict[str, Any]:
    """The sample's wind: the campaign's ``[wind]`` with the drawn ``wind.*`` values."""
    wind = campaign.wind.as_dict()
    for k, v in sample.values.items():
        if k.startswith("wind."):
            wind[k[5:]] = max(0.0, v) if k != "wind.direction_deg" else v
    return wind


def sample_vehicle_doc(spec: EngineSpec, sample: Sample, *, with_noise: bool = True) -> dict:
    """The vehicle TOML document of a sample (its sensor noise scaled with ``with_noise``)."""
    doc = apply_draws(spec.vehicle_doc, spec.campaign, sample)
    doc["name"] = f"{doc.get('name', 'vehicle')}-sample-{sample.index}"
    if with_noise and "noise_scale" in sample.values:
        scale_sensor_noise(doc, sample.values["noise_scale"])
    return doc


def result_row(spec: EngineSpec, sample: Sample, scenario: str, metrics: dict) -> dict:
    """One row of results.parquet: sample, seed, parameters, metrics, margins, pass/fail."""
    c = spec.campaign
    margins = evaluate(metrics, c.criteria_for(scenario))
    row: dict[str, Any] = {"sample": sample.index, "scenario": scenario, "seed": sample.seed,
                           "engine": spec.engine}
    row.update({f"param.{k}": float(v) for k, v in sample.values.items()})
    row.update(flatten(metrics))
    for name, m in margins.items():
        row[f"margin.{name}"] = m
        row[f"pass.{name}"] = bool(m <= 1.0) if not math.isnan(m) else None
    judged = [m for m in margins.values() if not math.isnan(m)]
    row["worst_margin"] = max(judged, default=0.0)
    row["pass"] = all(m <= 1.0 for m in judged)
    return row


def to_wind(d: dict[str, Any]) -> Any:
    """The wind model's :class:`~tiltquad_px4.model.wind.Wind` of a campaign wind dict: the
    steady wind, plus Dryden turbulence of intensity ``gust_amplitude`` (scale length
    ``gust_length``) or a 1-cosine gust of peak ``gust_amplitude`` from the wind's direction,
    lasting the time the mean wind (at least 1 m/s) takes to carry ``gust_length``."""
    from tiltquad_px4.model.wind import Wind

    base = {"speed": float(d["steady_speed"]), "from_deg": float(d["direction_deg"])}
    amp = float(d["gust_amplitude"])
    if d["gust"] == "dryden" and amp > 0.0:
        return Wind(**base, turbulence=True, sigma=amp, length=float(d["gust_length"]))
    if d["gust"] == "1-cosine" and amp > 0.0:
        return Wind(**base, gust_speed=amp, gust_from_deg=base["from_deg"],
                    gust_start=float(d["gust_start"]),
                    gust_duration=float(d["gust_length"]) / max(base["speed"], 1.0))
    return Wind(**base)


def nominal_vehicle(spec: EngineSpec) -> Any:
    """The campaign's vehicle as its file gives it: the design the autopilot flies with
    (trim, LQR, thrust model) on every sample's plant."""
    from tiltquad_px4.model.vehicle import parse_vehicle

    return parse_vehicle(spec.vehicle_doc, spec.campaign.vehicle)


def _sequential(spec: EngineSpec, samples: list[Sample], scenarios: dict) -> list[dict]:
    from dataclasses import replace

    from tiltquad_px4.gnc.control import WEIGHT_SETS
    from tiltquad_px4.model.vehicle import parse_vehicle
    from tiltquad_px4.recording import read_recording
    from tiltquad_px4.sim.run import run_to_folder
    from tiltquad_px4.sim.simulator import SimConfig

    config = SimConfig(weights=WEIGHT_SETS[spec.campaign.weights])
    nominal = nominal_vehicle(spec)
    rows = []
    for s in samples:
        vehicle = parse_vehicle(sample_vehicle_doc(spec, s), f"sample {s.index}")
        wind = to_wind(sample_wind(spec.campaign, s))
        for name, scenario in scenarios.items():
            with tempfile.TemporaryDirectory(prefix="tiltquad-campaign-") as tmp:
                metrics = run_to_folder(vehicle, replace(scenario, wind=wind), tmp, seed=s.seed,
                                        config=config, plots=False, progress=False,
                                        model_vehicle=nominal)
                crit = spec.campaign.criteria_for(name)
                metrics.update(flight_envelope(read_recording(f"{tmp}/run.mcap"), vehicle, crit))
            rows.append(result_row(spec, s, name, metrics))
    return rows


def _batch(spec: EngineSpec, samples: list[Sample], scenarios: dict) -> list[dict]:
    from tiltquad_px4.gnc.control import WEIGHT_SETS
    from tiltquad_px4.model.vehicle import parse_vehicle
    from tiltquad_px4.sim.batch import simulate_batch
    from tiltquad_px4.sim.simulator import SimConfig

    c = spec.campaign
    vehicles = [parse_vehicle(sample_vehicle_doc(spec, s), f"sample {s.index}")
                for s in samples]
    seeds = [s.seed for s in samples]
    wind = [to_wind(sample_wind(c, s)) for s in samples]
    config = SimConfig(weights=WEIGHT_SETS[c.weights])
    rows = []
    for name, scenario in scenarios.items():
        crit = c.criteria_for(name)
        metrics = simulate_batch(
            scenario, vehicles, seeds, wind=wind, nominal=nominal_vehicle(spec), config=config,
            extra=lambda rec, i, crit=crit: flight_envelope(rec, vehicles[i], crit))
        rows += [result_row(spec, s, name, m) for s, m in zip(samples, metrics)]
    return rows


def run_chunk(spec: EngineSpec, indices: list[int]) -> list[dict]:
    """The rows of the samples ``indices`` (every scenario of the campaign), on ``spec``'s
    engine. Runs anywhere the package is installed (a Dask worker included)."""
    from tiltquad_px4.sim.scenarios import load_scenario

    samples = draw_samples(spec.campaign, spec.vehicle_doc, indices)
    scenarios = {name: load_scenario(name) for name in spec.campaign.scenarios}
    fly = _batch if spec.engine == "batch" else _sequential
    return fly(spec, samples, scenarios)
