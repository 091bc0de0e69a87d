"""The demo: generate the PX4 files, run the thesis scenarios, compare with the thesis.

Writes into one folder: ``px4/`` (generated mixers and airframes), ``scenarios/<name>/``
(run.mcap, metrics.json, PNG plots of every built-in scenario), ``mixer-in-the-loop/``
(the flight test flown by the PX4-style cascade in position mode through the generated mixer
files),
``estimation-seeds/seed-N/`` (the estimation scenario over several seeds for tables 4.2/4.3),
``table.md`` and ``summary.json`` (thesis target / thesis result / ours) and ``index.html``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tiltquad_px4.sim.demo_page import demo_page, value_text
from tiltquad_px4.sim.scenarios import BUILTIN, load_scenario
from tiltquad_px4.sim.simulator import SimConfig

__all__ = ["BaroNoise", "build_summary", "ESTIMATION_RULE", "Job",
           "LIMIT_CYCLE_RUNS", "MIXER_SCENARIO", "run_demo", "TABLE_4_2", "TABLE_4_3",
           "table_markdown"]

#: thesis table 4.2 (attitude EKF error; the "RMSE [deg^2]" column read as printed)
TABLE_4_2 = {"roll": {"rmse": 0.114, "mean": 0.242, "max": 0.551},
             "pitch": {"rmse": 0.161, "mean": 0.233, "max": 0.306},
             "yaw": {"rmse": 0.245, "mean": 0.416, "max": 0.612}}
#: thesis table 4.3 (altitude KF error)
TABLE_4_3 = {"vertical_velocity": {"rmse": 0.141, "mean": 0.019, "max": 0.509},
             "altitude": {"rmse": 0.027, "mean": 0.003, "max": 0.075}}


@dataclass(frozen=True)
class Job:
    """One simulator run of the demo."""

    label: str
    scenario: str
    out: str
    seed: int
    controller: str
    plots: bool
    attitude_rate: float = 40.0
    png: bool = False


_STATE: dict[str, Any] = {}
#: the runs whose last seconds are checked for a limit cycle (yaw, servo PWM)
LIMIT_CYCLE_RUNS = ("attitude-steps", "position-hold", "flight-test", "mixer-in-the-loop")
#: flown through the generated mixer: the section 5.3 flight test in position mode (a PX4
#: mixer has roll, pitch, yaw and thrust only, no lateral force: attitude steps cannot hold
#: position through it)
MIXER_SCENARIO = "flight-test"


def _init_worker(vehicle: Any, lin: Any, mixer_files: tuple[str | None, str | None],
                 vehicle_spec: str) -> None:
    _STATE.update(vehicle=vehicle, lin=lin, mixer_files=mixer_files, spec=vehicle_spec)


def _run_job(job: Job) -> tuple[Job, dict, float]:
    from tiltquad_px4.sim.run import run_to_folder

    t0 = time.perf_counter()
    v = _STATE["vehicle"]
    mixer = None
    if job.controller == "cascade":
        from tiltquad_px4.sim.mixer_loop import mixer_for

        main, aux = _STATE["mixer_files"]
        mixer = mixer_for(_STATE["spec"], v, main, aux)
    cfg = SimConfig(controller=job.controller, attitude_rate=job.attitude_rate)
    m = run_to_folder(v, load_scenario(job.scenario), job.out, seed=job.seed, config=cfg,
                      mixer=mixer, plots=job.plots, progress=False, linear_model=_STATE["lin"],
                      png=job.png and job.plots)
    if job.label in LIMIT_CYCLE_RUNS:
        from tiltquad_px4.sim.limit_cycle import run_limit_cycles

        db = max((s.dead_band_us for s in v.servos), default=0.0)
        m["limit_cycles"] = [o.describe() for o in run_limit_cycles(Path(job.out) / "run.mcap",
                                                                    db)]
    return job, m, time.perf_counter() - t0


def _warm_up(vehicle: Any, lin: Any) -> None:
    """Compile the numba kernels once in this process (the workers fork from it)."""
    import dataclasses

    from tiltquad_px4.sim.simulator import Simulation

    t0 = time.perf_counter()
    _say("  compiling the simulator kernels (numba; cached after the first run) ...")
    sc = dataclasses.replace(load_scenario("position-hold"), duration=0.1)
    Simulation(vehicle, sc, SimConfig(), linear_model=lin).run()
    from tiltquad_px4.pages.render import preload

    preload()                   # the page templates and BokehJS, shared by the forked workers
    _say(f"  compiled in {time.perf_counter() - t0:.1f} s")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_demo(out_dir: str | Path = "tiltquad-demo", vehicle_spec: str = "aliv3",
             seeds: int = 10, jobs: int = 2, png: bool = False) -> dict:
    """Run everything and write the folder; returns the summary dict (summary.json).
    Each run's folder gets its interactive summary.html; with ``png`` also PNG figures."""
    from tiltquad_px4.model.linear import linearize
    from tiltquad_px4.model.vehicle import load_vehicle

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vehicle = load_vehicle(vehicle_spec)
    _say(f"tiltquad-px4 demo: vehicle {vehicle.name} -> {out}/")
    generated, main_mix, aux_mix = _generate_px4_files(vehicle_spec, out)
    lin = linearize(vehicle)
    _warm_up(vehicle, lin)
    job_list = _jobs(out, seeds, with_mixer=main_mix is not None, png=png)
    results = _run_jobs(job_list, (vehicle, lin, (main_mix, aux_mix), vehicle_spec), jobs)
    summary = build_summary(results, seeds, BaroNoise.of(vehicle))
    summary["generated_px4_files"] = generated
    summary["wall_time_s"] = round(time.perf_counter() - t_start, 1)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    (out / "table.md").write_text(table_markdown(summary["table"]) + "\n", encoding="utf-8")
    (out / "index.html").write_text(demo_page(summary, results, out, _page_runs()),
                                    encoding="utf-8")
    _say(f"  wrote {out}/index.html, table.md, summary.json in {summary['wall_time_s']} s")
    return summary


def _generate_px4_files(vehicle_spec: str, out: Path) -> tuple[list[str], str | None,
                                                                 str | None]:
    """The PX4 files into ``out/px4``: (paths written, main mixer, aux mixer)."""
    from tiltquad_px4.px4.generate import generate

    paths = generate(vehicle_spec, out / "px4", px4="both", layout="main4+aux4")
    mains = [p for p in paths if p.name.endswith(".main.mix") and "main8" not in p.name]
    auxs = [p for p in paths if p.name.endswith(".aux.mix")]
    _say(f"  generated {len(paths)} PX4 files (mixers, airframes) in {out}/px4")
    return ([str(p.relative_to(out)) for p in paths], str(mains[0]) if mains else None,
            str(auxs[0]) if auxs else None)


def _page_runs() -> list[tuple[str, Path]]:
    """The runs the index page shows: (label, folder relative to the demo's folder)."""
    return [(n, Path("scenarios") / n) for n in BUILTIN] + [
        ("mixer-in-the-loop", Path("mixer-in-the-loop") / MIXER_SCENARIO)]


def _jobs(out: Path, seeds: int, with_mixer: bool, png: bool = False) -> list[Job]:
    """Every built-in scenario, the mixer-in-the-loop flight and the estimation seeds."""
    job_list = [Job(n, n, str(out / "scenarios" / n), 0, "lqr", True, png=png)
                for n in BUILTIN]
    if with_mixer:
        job_list.append(Job("mixer-in-the-loop", MIXER_SCENARIO,
                            str(out / "mixer-in-the-loop" / MIXER_SCENARIO), 0, "cascade",
                            True, attitude_rate=100.0, png=png))
    return job_list + [Job(f"estimation seed {s}", "estimation",
                           str(out / "estimation-seeds" / f"seed-{s}"), s, "lqr", False)
                       for s in range(1, seeds + 1)]


def _run_jobs(job_list: list[Job], init: tuple, jobs: int) -> dict[str, dict]:
    """Run the jobs (in ``jobs`` forked workers when > 1), with a progress line each."""
    results: dict[str, dict] = {}
    n = len(job_list)

    def done(k: int, job: Job, m: dict, dt: float) -> None:
        results[job.label] = m
        _say(f"  [{k:2d}/{n}] {job.label:34s} {dt:5.1f} s ({m['real_time_factor']}x real time)")

    if jobs > 1:
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp
        with ctx.Pool(jobs, initializer=_init_worker, initargs=init) as pool:
            for k, (job, m, dt) in enumerate(pool.imap_unordered(_run_job, job_list), 1):
                done(k, job, m, dt)
    else:
        _init_worker(*init)
        for k, job in enumerate(job_list, 1):
            done(k, *_run_job(job))
    return results


# ------------------------------------------------------------------------- the comparison

def _steps(m: dict, signal: str) -> list[dict]:
    return [s for s in m["steps"] if s["signal"] == signal]


def _worst(m: dict, signal: str, key: str) -> float:
    vals = [s[key] for s in _steps(m, signal)]
    if not vals:
        return math.nan
    if any(v is None for v in vals):
        return math.inf            # never reached / never settled
    return float(max(vals))


def _row(quantity: str, target: str, thesis: str, ours: float, unit: str, ok: bool | None,
         faithful: float | None = None, reason: str = "") -> dict:
    """One table row; ``reason`` says in one line why it fails (how it is judged if it passes
    and has no thesis target)."""
    return {"quantity": quantity, "thesis_target": target, "thesis_result": thesis,
            "ours_thesis_faithful": faithful, "ours": ours, "unit": unit,
            "pass": ok, "reason": reason}


def _limit(quantity: str, target: str, thesis: str, ours: float, unit: str, bound: float,
           inclusive: bool = False) -> dict:
    """A row that passes when ``ours`` is below ``bound`` (<= if ``inclusive``)."""
    ok = ours <= bound if inclusive else ours < bound
    rel = "<=" if inclusive else "<"
    got = "never reached or settled" if not math.isfinite(ours) else f"{ours:.3g} {unit}"
    return _row(quantity, target, thesis, ours, unit, ok,
                reason="" if ok else f"{got}, needs {rel} {bound:g} {unit}")


def _cycles(m: dict) -> list[str]:
    return list(m.get("limit_cycles") or [])


def _mean_over_seeds(results: dict, seeds: int, family: str, group: str, axis: str | None,
                     stat: str) -> float:
    vals = []
    for s in range(1, seeds + 1):
        m = results.get(f"estimation seed {s}")
        if m is None:
            continue
        g = m["estimation_by_estimator"][family][group]
        g = g[axis] if axis else g
        v = g[stat]
        vals.append(abs(v) if stat == "mean" else v)
    return float(np.mean(vals)) if vals else math.nan


@dataclass(frozen=True)
class BaroNoise:
    """The barometer's per-sample noise and quantisation as altitude (for the table's reasons)."""

    sigma_m: float
    resolution_m: float
    rate_hz: float

    @classmethod
    def of(cls, vehicle: Any) -> BaroNoise:
        """From the vehicle's barometer (pressure gradient of the standard atmosphere at sea
        level, 12.0 Pa/m)."""
        b = vehicle.sensors.barometer
        grad = 12.0
        return cls(b.noise_rms / grad, b.resolution / grad, b.rate)


ESTIMATION_RULE = "judged: ours below the thesis' value and below our thesis-faithful filters"


def _step_rows(results: dict) -> list[dict]:
    rows = []
    att = results["attitude-steps"]
    for sig in ("roll", "pitch"):
        rows.append(_limit(f"{sig} step rise time (worst step)", "< 1 s", "met (fig. 4.1)",
                           _worst(att, sig, "rise_time_s"), "s", 1.0))
        rows.append(_limit(f"{sig} step settling time, 2 %", "< 3 s", "met (fig. 4.1)",
                           _worst(att, sig, "settling_time_s"), "s", 3.0))
    rows.append(_limit("yaw step rise time", "< 3 s", "met (fig. 4.1)",
                       _worst(att, "yaw", "rise_time_s"), "s", 3.0))
    rows.append(_limit("yaw step settling time, 2 %", "< 10 s", "met (fig. 4.1)",
                       _worst(att, "yaw", "settling_time_s"), "s", 10.0))
    alt = results["altitude-step"]
    rows.append(_limit("altitude step rise time", "< 3 s", "met (fig. 4.2)",
                       _worst(alt, "z", "rise_time_s"), "s", 3.0))
    rows.append(_limit("altitude step settling time, 2 %", "< 10 s", "met (fig. 4.2)",
                       _worst(alt, "z", "settling_time_s"), "s", 10.0))
    pos = results["position-steps"]
    for sig, fig in (("x", "4.4"), ("y", "4.5")):
        rows.append(_limit(f"{sig} step rise time", "< 5 s", f"met (fig. {fig})",
                           _worst(pos, sig, "rise_time_s"), "s", 5.0))
        rows.append(_limit(f"{sig} step settling time, 2 %", "< 10 s", f"met (fig. {fig})",
                           _worst(pos, sig, "settling_time_s"), "s", 10.0))
        # "none": no excursion beyond the 2 % settling band (the servo dead band and integer
        # PWM leave a residual of about 1 cm on a 1 m step however damped the loop is)
        rows.append(_limit(f"{sig} step overshoot", "none (< 2 % band)", f"none (fig. {fig})",
                           _worst(pos, sig, "overshoot_pct"), "%", 2.0))
    return rows


def _hold_rows(results: dict) -> list[dict]:
    d = max(results["position-hold"]["drift_m"], results["attitude-steps"]["drift_m"])
    rows = [_limit("x/y drift during attitude manoeuvres", "small",
                   "about 0.2 m (figs. 4.6, 4.7)", d, "m", 0.2, inclusive=True)]
    held = [results[k]["drift_m"] for k in ("full-system", "flight-test")
            if results.get(k, {}).get("drift_m") is not None]
    if held:
        r = _limit("x/y held through the full system and flight test runs", "-",
                   "position held (figs. 4.10, 5.7)", max(held), "m", 0.3, inclusive=True)
        r["reason"] = r["reason"] or "judged: within fig. 4.11's 0.3 m"
        rows.append(r)
    cyc = [f"{k}: {c}" for k in ("attitude-steps", "position-hold", "flight-test")
           for c in _cycles(results.get(k, {}))]
    rows.append(_row("no limit cycle in the last 5 s (yaw, servo PWM; attitude-steps, "
                     "position-hold, flight-test)", "settled", "settled (figs. 4.1, 4.6)",
                     float(len(cyc)), "found", not cyc,
                     reason="; ".join(cyc) if cyc else
                     "judged: detrended yaw within 0.5 deg, servo PWM within 2 dead bands"))
    unf = results["unfavourable-start"]
    stab = max(_worst(unf, "roll", "settling_time_s"), _worst(unf, "pitch", "settling_time_s"))
    rows.append(_limit("unfavourable start: roll/pitch settled", "stable", "a few seconds "
                       "(fig. 4.11)", stab, "s", 5.0))
    for r in (_limit("unfavourable start: altitude drop", "-", "0.5 m (fig. 4.11)",
                     unf["altitude_drop_m"], "m", 0.5, inclusive=True),
              _limit("unfavourable start: x/y excursion", "-", "within 0.3 m (fig. 4.11)",
                     unf["drift_m"], "m", 0.3, inclusive=True)):
        r["reason"] = r["reason"] or "judged: no worse than the thesis' figure"
        rows.append(r)
    return rows


def _estimation_rows(results: dict, seeds: int, baro: BaroNoise | None) -> list[dict]:
    rows = []
    for axis in ("roll", "pitch", "yaw"):
        for stat, key in (("rmse", "rmse"), ("mean", "mean_abs"), ("max", "max_abs")):
            ref = TABLE_4_2[axis][stat]
            ours = _mean_over_seeds(results, seeds, "improved", "angle", axis, key)
            faithful = _mean_over_seeds(results, seeds, "thesis", "angle", axis, key)
            rows.append(_estimation_row(f"attitude estimation {axis} {stat} error (table 4.2)",
                                        ref, "deg", ours, faithful, None))
    for group, unit in (("vertical_velocity", "m/s"), ("altitude", "m")):
        for stat, key in (("rmse", "rmse"), ("mean", "mean"), ("max", "max_abs")):
            ref = TABLE_4_3[group][stat]
            ours = _mean_over_seeds(results, seeds, "improved", group, None, key)
            faithful = _mean_over_seeds(results, seeds, "thesis", group, None, key)
            name = "vertical velocity" if group == "vertical_velocity" else "altitude"
            lab = "|mean| (bias)" if stat == "mean" else stat
            rows.append(_estimation_row(f"{name} estimation {lab} error (table 4.3)", ref, unit,
                                        ours, faithful, baro if group == "altitude" else None))
    return rows


def _estimation_row(quantity: str, ref: float, unit: str, ours: float, faithful: float,
                    baro: BaroNoise | None) -> dict:
    ok = ours < ref and ours < faithful
    if ok:
        reason = ESTIMATION_RULE
    elif ours >= ref and baro is not None:
        reason = (f"{ours:.3g} {unit} >= the thesis' {ref:g} {unit}: limited by the "
                  f"barometer's noise bound ({baro.sigma_m:.2g} m rms noise and "
                  f"{baro.resolution_m:.2g} m steps per {baro.rate_hz:g} Hz sample)")
    elif ours >= ref:
        reason = f"{ours:.3g} {unit} >= the thesis' {ref:g} {unit}"
    else:
        reason = f"{ours:.3g} {unit} >= our thesis-faithful filter's {faithful:.3g} {unit}"
    return _row(quantity, "-", f"{ref:g} {unit}", ours, unit, ok, faithful, reason)


def _flight_test_rows(results: dict) -> list[dict]:
    ft = results.get("flight-test")
    if ft is None or "estimation_by_estimator" not in ft:
        return []
    est = ft["estimation_by_estimator"]
    ours = est["improved"]["angle"]["yaw"]["rmse"]
    faithful = est["thesis"]["angle"]["yaw"]["rmse"]
    ok = ours < 2.0
    reason = ("judged: ours within 2 deg rms; Algorithm 1's compass output -sin(yaw) reads "
              "yaw and 180 deg - yaw alike (C = -cos(yaw) = 0 at +-90 deg), so the "
              "thesis-faithful EKF folds the turn back at -90 deg and ends at 180 deg")
    return [_row("flight test 360 deg turn: yaw estimation rmse (section 5.3)", "-",
                 "tracked (fig. 5.7)", ours, "deg", ok, faithful,
                 reason if ok else f"{ours:.3g} deg, needs < 2 deg")]


def _mixer_rows(mil: dict | None) -> list[dict]:
    if mil is None:
        return []
    worst = _worst(mil, "yaw", "settling_time_s")
    cyc = _cycles(mil)
    yaw_row = _limit("generated mixer in the loop: yaw steps settled, no limit cycle "
                     "(cascade, position mode)", "< 10 s, settled", "flown (section 5.3)",
                     worst, "s", 10.0)
    if cyc:
        yaw_row["pass"] = False
        yaw_row["reason"] = "; ".join(([yaw_row["reason"]] if yaw_row["reason"] else []) + cyc)
    hold = _limit("generated mixer in the loop: x/y held in position mode (cascade)",
                  "within 0.3 m", "flown (section 5.3)", mil["drift_m"], "m", 0.3,
                  inclusive=True)
    return [yaw_row, hold]


def build_summary(results: dict, seeds: int, baro: BaroNoise | None = None) -> dict:
    """The thesis target / thesis result / ours table and the per-scenario metrics."""
    rows = (_step_rows(results) + _hold_rows(results)
            + _estimation_rows(results, seeds, baro) + _flight_test_rows(results)
            + _mixer_rows(results.get("mixer-in-the-loop")))
    return {"seeds": seeds, "table": [_clean_row(r) for r in rows],
            "passed": sum(1 for r in rows if r["pass"]), "rows": len(rows),
            "scenarios": {k: v for k, v in results.items() if not k.startswith("estimation ")}}


def _clean_row(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
    return out


def table_markdown(rows: list[dict]) -> str:
    """The comparison table as Markdown (a ``|`` inside a cell is escaped, as GFM tables need)."""
    out = ["| quantity | thesis target | thesis result | ours, thesis-faithful estimators | "
           "ours | pass | why |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        f = "" if r["ours_thesis_faithful"] is None else value_text(r["ours_thesis_faithful"],
                                                                    r["unit"])
        ours = value_text(r["ours"], r["unit"])
        cells = [r["quantity"], r["thesis_target"], r["thesis_result"], f, ours,
                 "yes" if r["pass"] else "NO", r.get("reason", "")]
        out.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(out)
