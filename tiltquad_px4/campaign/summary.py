"""summary.html of a campaign and the worst samples' vehicle files (``worst/sample-<i>.toml``).

The page (through :mod:`tiltquad_px4.pages`): the pass rate with its Wilson interval, the
pass rate per scenario and criterion, histograms of the margins and key metrics, the worst
samples each with the ``sim run`` command that replays it, and the sensitivity ranking.
"""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.campaign.analysis import (
    CONFIDENCE,
    by_sample,
    pass_rate,
    sensitivity,
    worst_samples,
)
from tiltquad_px4.campaign.engine import EngineSpec, sample_vehicle_doc, sample_wind
from tiltquad_px4.campaign.sampling import Sample

__all__ = ["HISTOGRAM_COLUMNS", "replay_command", "write_summary", "write_worst_scenario",
           "write_worst_vehicles"]

#: histogrammed columns of results.parquet (those present)
HISTOGRAM_COLUMNS = ("worst_margin", "margin.settle", "margin.rise", "metric.drift_m",
                     "metric.max_tilt_error_deg", "metric.saturation_longest_s",
                     "metric.box_ratio", "metric.altitude_drop_m")
N_WORST = 5


def replay_command(spec: EngineSpec, sample: dict[str, Any], scenario: str, vehicle: Path,
                   design: Path | None = None) -> str:
    """The ``sim run`` command that flies ``sample`` of ``scenario`` again: the sample's
    vehicle file flown with the autopilot designed for ``design`` (the campaign's vehicle).
    ``scenario`` is the scenario file with the sample's wind (:func:`write_worst_scenario`)."""
    words = ["tiltquad-px4", "sim", "run", str(scenario), "--vehicle", str(vehicle),
             "--seed", str(sample["seed"])]
    if design is not None:
        words += ["--design-vehicle", str(design)]
    if spec.campaign.weights != "tuned":
        words += ["--weights", spec.campaign.weights]
    words += ["--out", f"replay-{sample['sample']}-{Path(str(scenario)).stem}"]
    return shlex.join(words)


def _sample_of(record: dict[str, Any]) -> Sample:
    values = {k[6:]: v for k, v in record.items() if k.startswith("param.")}
    return Sample(record["sample"], record["seed"], values, {})


def _toml_loads(text: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:                                       # pragma: no cover - Python 3.10
        import tomli as tomllib
    return tomllib.loads(text)


def write_worst_scenario(spec: EngineSpec, out: Path, sample: dict[str, Any],
                         scenario: str) -> Path:
    """``out/worst/sample-<i>-<scenario>.toml``: the campaign's scenario with the sample's
    wind as its ``[wind]`` table, as both engines flew it."""
    import dataclasses

    import tomli_w

    from tiltquad_px4.campaign.engine import to_wind
    from tiltquad_px4.sim.scenarios import scenario_text

    text, _ = scenario_text(scenario)
    doc = _toml_loads(text)
    doc["wind"] = dataclasses.asdict(to_wind(sample_wind(spec.campaign, _sample_of(sample))))
    path = out / "worst" / f"sample-{sample['sample']}-{Path(scenario).stem}.toml"
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path


def write_worst_vehicles(spec: EngineSpec, out: Path, worst: list[dict[str, Any]]
                         ) -> dict[int, Path]:
    """``out/worst/sample-<i>.toml`` for each worst sample (noise scale included); i -> path."""
    import tomli_w

    from tiltquad_px4.campaign.sampling import draw_samples

    folder = out / "worst"
    folder.mkdir(exist_ok=True)
    paths = {}
    for s in draw_samples(spec.campaign, spec.vehicle_doc, [w["sample"] for w in worst]):
        path = folder / f"sample-{s.index}.toml"
        path.write_text(tomli_w.dumps(sample_vehicle_doc(spec, s)), encoding="utf-8")
        paths[s.index] = path
    (folder / "design.toml").write_text(tomli_w.dumps(spec.vehicle_doc), encoding="utf-8")
    return paths


def _rates_table(rows: list[dict[str, Any]], scenarios: tuple[str, ...]) -> dict:
    crits = sorted({k[5:] for r in rows for k in r if k.startswith("pass.")
                    and r[k] is not None})
    body = []
    for sc in scenarios:
        sel = [r for r in rows if r["scenario"] == sc]
        if not sel:
            continue
        line: list[Any] = [_name(sc), len(sel), _pct(pass_rate(sel).rate)]
        for c in crits:
            judged = [r for r in sel if r.get(f"pass.{c}") is not None]
            line.append(_pct(pass_rate(judged, f"pass.{c}").rate) if judged else "-")
        body.append(line)
    return {"table": {"head": ["scenario", "samples", "pass"] + crits, "rows": body,
                      "left": 1}}


def _name(scenario: str) -> str:
    """A scenario as the page shows it: a built-in name, or a file's name."""
    return Path(scenario).name if scenario.endswith(".toml") else scenario


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.1f} %"


def _figures(rows: list[dict[str, Any]]) -> dict:
    from tiltquad_px4.pages.campaign_figures import metric_histograms

    failed = np.array([not r["pass"] for r in rows])
    cols = {k: np.array([np.nan if r.get(k) is None else r[k] for r in rows], dtype=float)
            for k in HISTOGRAM_COLUMNS if any(r.get(k) is not None for r in rows)}
    fig = metric_histograms(cols, failed)
    return {"histograms": fig} if fig is not None else {}


def _worst_block(spec: EngineSpec, out: Path, samples: list[dict[str, Any]],
                 rows: list[dict[str, Any]]) -> list[dict]:
    worst = worst_samples(samples, N_WORST)
    paths = write_worst_vehicles(spec, out, worst)
    body = []
    for w in worst:
        failed = sorted({k[5:] for r in rows if r["sample"] == w["sample"] for k, v in r.items()
                         if k.startswith("pass.") and v is False})
        wind = sample_wind(spec.campaign, _sample_of(w))
        gust = "-" if wind["gust"] == "none" else f"{wind['gust']} {wind['gust_amplitude']:.2f} m/s"
        body.append([w["sample"], _name(w["worst"]), w["worst_margin"],
                     ", ".join(failed) or "-", gust,
                     replay_command(spec, w, write_worst_scenario(spec, out, w, w["worst"]),
                                    paths[w["sample"]], out / "worst" / "design.toml")])
    return [{"h2": "Worst samples"},
            {"p": "Each replays as one sim run with its vehicle file (drawn parameters and "
                  "sensor noise), its scenario file (the drawn wind), its seed and the "
                  "autopilot designed for the campaign's vehicle (worst/design.toml)."},
            {"table": {"head": ["sample", "scenario", "worst margin", "failed", "wind",
                                "replay"], "rows": body, "left": 2}}]


def _sensitivity_block(samples: list[dict[str, Any]]) -> list[dict]:
    ranking = sensitivity(samples)
    body = [[s.parameter, s.rho_margin, s.rho_fail] for s in ranking]
    return [{"h2": "Sensitivity"},
            {"p": "Spearman rank correlation of each drawn parameter with the sample's worst "
                  "margin and with failing (|rho| near 1: the parameter orders the outcome)."},
            {"table": {"head": ["parameter", "rho (worst margin)", "rho (failing)"],
                       "rows": body, "left": 1}}]


def write_summary(spec: EngineSpec, out: Path, rows: list[dict[str, Any]], outcome: Any) -> Path:
    """Write ``out/summary.html`` (and the worst samples' vehicle files); its path."""
    from tiltquad_px4.pages import render_page

    c = spec.campaign
    samples = by_sample(rows)
    pr = pass_rate(samples)
    text = (f"{pr.passed} of {pr.total} samples pass every criterion of every scenario: "
            f"{_pct(pr.rate)} ({100 * CONFIDENCE:.0f} % Wilson interval {_pct(pr.low)} to "
            f"{_pct(pr.high)}).")
    blocks: list[dict] = [{"banner": "ok" if pr.rate >= 0.95 else "warn" if pr.rate >= 0.5
                           else "bad", "title": "Pass rate.", "text": text}]
    if outcome.interrupted:
        blocks.append({"banner": "warn", "title": "Interrupted.",
                       "text": f"{outcome.samples_done} of {outcome.samples} samples ran."})
    blocks += [{"p": f"{c.description} Vehicle {c.vehicle}, controller weights {c.weights}, "
                     f"seed {c.seed}, engine {spec.engine}, run on {outcome.where}."},
               {"h2": "Pass rate by scenario and criterion"}, _rates_table(rows, c.scenarios)]
    figures = _figures(rows)
    if figures:
        blocks += [{"h2": "Margins and metrics (value over limit; > 1 fails)"},
                   {"plot": "histograms"}]
    blocks += _worst_block(spec, out, samples, rows) + _sensitivity_block(samples)
    blocks += [{"h2": "Drawn parameters"},
               {"table": {"head": ["key", "distribution", "mode", "spread", "sigma", "clip"],
                          "rows": [[p.key, p.distribution,
                                    "relative" if p.relative else "absolute",
                                    p.spread, p.sigma, p.clip] for p in c.parameters],
                          "left": 3}}]
    html = render_page("base.html", {"title": f"Campaign {c.name}", "blocks": blocks,
                                     "figures": figures,
                                     "footer": "Generated by tiltquad-px4 sim campaign."})
    path = out / "summary.html"
    path.write_text(html, encoding="utf-8")
    return path
