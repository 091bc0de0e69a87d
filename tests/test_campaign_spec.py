"""Campaign files: validation (key and problem named, exit 2), draws and drawn vehicles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from tiltquad_px4.campaign import load_campaign
from tiltquad_px4.campaign.criteria import evaluate, longest_run_s
from tiltquad_px4.campaign.engine import EngineSpec, flatten, sample_vehicle_doc
from tiltquad_px4.campaign.sampling import apply_draws, draw_samples, matching_keys
from tiltquad_px4.campaign.spec import Criteria, parse_campaign
from tiltquad_px4.cli import main
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.vehicle import load_vehicle, parse_vehicle, vehicle_to_dict

MINIMAL = {"name": "t", "scenarios": ["attitude-steps"], "samples": 10}


@pytest.fixture(scope="module")
def doc() -> dict:
    return vehicle_to_dict(load_vehicle("aliv3"))


def _with(**kw) -> dict:
    return {**MINIMAL, **kw}


@pytest.mark.parametrize("data, key, problem", [
    (_with(samples=0), "samples", "must be in 1..1000000"),
    (_with(samples=2.5), "samples", "must be an integer"),
    (_with(scenarios=[]), "scenarios", "non-empty list"),
    (_with(scenarios=["no-such"]), "scenarios", "neither a built-in scenario"),
    (_with(colour="red"), "colour", "unknown key"),
    (_with(parameter=[{"key": "mass", "distribution": "cauchy", "spread": 0.1}]),
     "parameter[0].distribution", "must be one of normal, uniform, log-normal"),
    (_with(parameter=[{"key": "mass", "distribution": "uniform"}]),
     "parameter[0].spread", "missing key"),
    (_with(parameter=[{"key": "mass", "distribution": "uniform", "spread": 1.5}]),
     "parameter[0].spread", "relative spread must be < 1"),
    (_with(parameter=[{"key": "mass", "distribution": "normal", "sigma": 0.5}]),
     "parameter[0].sigma", "must be < 1"),
    (_with(parameter=[{"key": "mass", "distribution": "log-normal", "sigma": 0.1,
                       "mode": "absolute"}]), "parameter[0].mode", "relative"),
    (_with(parameter=[{"key": "wind.speed", "distribution": "uniform", "spread": 0.1}]),
     "parameter[0].key", "no such [wind] key"),
    (_with(parameter=[{"key": "mass", "distribution": "uniform", "spread": 0.1}] * 2),
     "parameter[1].key", "drawn twice"),
    (_with(wind={"gust": "hurricane"}), "wind.gust", "must be one of none, 1-cosine, dryden"),
    (_with(wind={"steady_speed": -1.0}), "wind.steady_speed", "must be >= 0"),
    (_with(controller={"weights": "bogus"}), "controller.weights", "must be one of"),
    (_with(criteria={"position-steps": {}}), "criteria.position-steps",
     "not one of the campaign's scenarios"),
    (_with(criteria={"attitude-steps": {"saturation_max_s": 0}}),
     "criteria.attitude-steps.saturation_max_s", "must be > 0"),
    (_with(criteria={"attitude-steps": {"settle": "yes"}}),
     "criteria.attitude-steps.settle", "true or false"),
])
def test_bad_campaign_names_key_and_problem(data, key, problem):
    with pytest.raises(UserError) as exc:
        parse_campaign(data, "bad.toml")
    msg = str(exc.value)
    assert msg.startswith(f"bad.toml: {key}: ") and problem in msg, msg


def test_bad_file_through_the_cli_exits_2_naming_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nscenarios = ["attitude-steps"]\nsamples = 5\n'
                   '[[parameter]]\nkey = "mass"\ndistribution = "uniform"\nspread = 2.0\n')
    assert main(["sim", "campaign", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{bad}: parameter[0].spread: " in err[0]
    assert "Traceback" not in err[0] and not (tmp_path / "o").exists()


def test_unknown_vehicle_key_is_refused_before_anything_is_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nscenarios = ["attitude-steps"]\nsamples = 5\n'
                   '[[parameter]]\nkey = "servos.*.stiffness"\ndistribution = "uniform"\n'
                   'spread = 0.1\n')
    assert main(["sim", "campaign", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "servos.*.stiffness" in err and "no such number" in err
    assert not (tmp_path / "o").exists()


def test_builtin_campaign_carries_the_spreads_of_a_real_build():
    c = load_campaign("aliv3-robustness")
    assert c.samples == 1000 and c.scenarios == ("attitude-steps", "position-steps")
    spread = {p.key: p for p in c.parameters}
    assert spread["mass"].spread == 0.05 and spread["inertia"].spread == 0.15
    assert spread["propellers.*.kt"].spread == spread["propellers.*.kq"].spread == 0.10
    assert spread["motors.*.time_constant"].spread == 0.30
    assert spread["servos.*.time_constant"].spread == 0.30
    noise = spread["noise_scale"]
    lo, hi = math.exp(-noise.sigma * noise.clip), math.exp(noise.sigma * noise.clip)
    assert lo == pytest.approx(0.5, abs=1e-4) and hi == pytest.approx(2.0, abs=1e-3)
    gust = spread["wind.gust_amplitude"]
    assert c.wind.gust_amplitude + gust.spread == 3.0 and c.wind.gust_amplitude - gust.spread == 0


def test_draws_follow_their_distributions(doc):
    c = parse_campaign(_with(samples=4000, parameter=[
        {"key": "mass", "distribution": "uniform", "spread": 0.05},
        {"key": "inertia", "distribution": "normal", "sigma": 0.1, "clip": 2.0},
        {"key": "noise_scale", "distribution": "log-normal", "sigma": 0.3},
        {"key": "sensors.gyroscope.bias", "distribution": "uniform", "mode": "absolute",
         "spread": 0.01}]), "t.toml")
    s = draw_samples(c, doc, range(4000))
    mass = np.array([x.values["mass"] for x in s]) / doc["mass"]
    assert mass.min() >= 0.95 and mass.max() <= 1.05
    assert np.std(mass) == pytest.approx(0.05 / math.sqrt(3), rel=0.05)   # uniform's sigma
    f = np.array([x.draws["inertia"] for x in s])
    assert f.min() >= 0.8 - 1e-12 and f.max() <= 1.2 + 1e-12            # clipped at 2 sigma
    # clipped: the tails sit on the bounds
    tail = norm.sf(2.0)
    var = (1 - 2 * 2 * norm.pdf(2.0) - 2 * tail) + 4 * 2 * tail
    assert np.std(f) == pytest.approx(0.1 * math.sqrt(var), rel=0.04)
    ln = np.log([x.values["noise_scale"] for x in s])
    assert np.mean(ln) == pytest.approx(0.0, abs=0.02) and np.std(ln) == pytest.approx(0.3,
                                                                                  rel=0.05)
    bias = np.array([x.values["sensors.gyroscope.bias"] for x in s])
    assert np.abs(bias).max() <= 0.01 and np.abs(bias).max() > 0.009


def test_a_sample_is_the_same_in_any_chunk(doc):
    c = load_campaign("aliv3-robustness")
    alone = draw_samples(c, doc, [37])[0]
    among = draw_samples(c, doc, range(30, 40))[7]
    assert alone == among and alone.index == 37
    assert alone.seed != draw_samples(c, doc, [38])[0].seed


def test_drawn_vehicle_has_the_drawn_values_and_loads(doc):
    c = load_campaign("aliv3-robustness")
    spec = EngineSpec(c, "sequential", doc)
    s = draw_samples(c, doc, [3])[0]
    out = sample_vehicle_doc(spec, s)
    v = parse_vehicle(out, "sample")
    assert v.mass == pytest.approx(s.values["mass"])
    assert np.allclose(np.diag(v.inertia), np.array(doc["inertia"]) * s.draws["inertia"])
    tcs = [sv.time_constant for sv in v.servos]
    assert tcs == pytest.approx([s.values["servos.*.time_constant"]] * 4)
    assert len(matching_keys(doc, "servos.*.time_constant")) == 4
    k = s.values["noise_scale"]
    assert v.sensors.barometer.noise_rms == pytest.approx(doc["sensors"]["barometer"]
                                                          ["noise_rms"] * k)
    assert list(v.sensors.gps.position_noise) == pytest.approx(
        [x * k for x in doc["sensors"]["gps"]["position_noise"]])
    untouched = apply_draws(doc, c, s)
    assert untouched["sensors"]["barometer"]["noise_rms"] == doc["sensors"]["barometer"][
        "noise_rms"]                                   # the noise scale is not a vehicle key
    assert doc["mass"] == load_vehicle("aliv3").mass   # the nominal document is unchanged


def test_criteria_margins_against_the_thesis_targets():
    m = {"steps": [{"signal": "roll", "rise_time_s": 0.5, "settling_time_s": 1.5},
                   {"signal": "yaw", "rise_time_s": 2.4, "settling_time_s": None}],
         "max_tilt_error_deg": 2.0, "saturation_longest_s": 0.25, "box_ratio": 0.4}
    crit = Criteria(max_tilt_deg=5.0, saturation_max_s=0.5)
    got = evaluate(m, crit)
    assert got["rise"] == pytest.approx(0.8)           # yaw 2.4 s of its 3 s (section 4.3)
    assert got["settle"] == math.inf                   # yaw never settled
    assert got["max_tilt_deg"] == pytest.approx(0.4)
    assert got["saturation_max_s"] == pytest.approx(0.5)
    assert got["box_margin_m"] == pytest.approx(0.4)
    m["steps"][1]["settling_time_s"] = 9.0
    assert evaluate(m, crit)["settle"] == pytest.approx(0.9)  # yaw: 10 s; roll 1.5/3 = 0.5
    assert math.isnan(evaluate({"steps": []}, crit)["max_tilt_deg"])   # not computed


def test_longest_saturation_run():
    t = np.arange(10) * 0.1
    flag = np.array([0, 1, 1, 0, 1, 1, 1, 0, 0, 1], bool)
    assert longest_run_s(t, flag) == pytest.approx(0.3)
    assert longest_run_s(t, np.zeros(10, bool)) == 0.0


def test_flatten_names_every_step_and_drops_wall_time():
    m = {"scenario": "s", "real_time_factor": 30.0, "wall_time_s": 1.0,
         "steps": [{"signal": "roll", "rise_time_s": 0.4, "settling_time_s": None}],
         "estimation": {"angle": {"rmse": 0.1}}}
    f = flatten(m)
    assert f == {"metric.scenario": "s", "metric.step0.roll.rise_time_s": 0.4,
                 "metric.step0.roll.settling_time_s": f["metric.step0.roll.settling_time_s"],
                 "metric.estimation.angle.rmse": 0.1}
    assert math.isnan(f["metric.step0.roll.settling_time_s"])


def test_example_in_the_format_page_parses(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "docs" / "formats" / "campaign.md").read_text()
    (tmp_path / "example.toml").write_text(text.split("```toml", 1)[1].split("```", 1)[0])
    c = load_campaign(tmp_path / "example.toml")
    assert c.parameters and c.scenarios


def test_campaign_winds_become_the_wind_model_of_both_engines():
    """A campaign's [wind] dict into the wind model: the steady wind always, Dryden with its
    intensity and scale length, a 1-cosine gust lasting gust_length / mean wind."""
    from tiltquad_px4.campaign.engine import to_wind

    base = {"steady_speed": 2.0, "direction_deg": 90.0, "gust_amplitude": 1.5,
            "gust_length": 30.0, "gust_start": 3.0}
    calm = to_wind({**base, "gust": "none"})
    assert (calm.speed, calm.from_deg, calm.turbulence, calm.gust_speed) == (2.0, 90.0, False, 0)
    dry = to_wind({**base, "gust": "dryden"})
    assert dry.turbulence and dry.sigma == 1.5 and dry.length == 30.0 and dry.gust_speed == 0
    gust = to_wind({**base, "gust": "1-cosine"})
    assert not gust.turbulence and gust.gust_speed == 1.5 and gust.gust_from_deg == 90.0
    assert gust.gust_start == 3.0 and gust.gust_duration == pytest.approx(30.0 / 2.0)
    slow = to_wind({**base, "steady_speed": 0.0, "gust": "1-cosine"})
    assert slow.gust_duration == pytest.approx(30.0)          # carried at 1 m/s at least
    assert to_wind({**base, "gust": "dryden", "gust_amplitude": 0.0}).turbulence is False


def test_results_parts_join_across_scenarios_with_different_columns(tmp_path):
    import pyarrow.parquet as pq

    from tiltquad_px4.campaign.results import join_parts, write_part

    write_part(tmp_path, [{"sample": 2, "scenario": "b", "metric.y": 1.0, "pass.x": None}])
    write_part(tmp_path, [{"sample": 0, "scenario": "a", "metric.x": 0.5, "pass.x": True},
                          {"sample": 0, "scenario": "b", "metric.y": 2.0, "pass.x": None}])
    assert join_parts(tmp_path) == 3 and not (tmp_path / "parts").exists()
    rows = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert [(r["sample"], r["scenario"]) for r in rows] == [(0, "a"), (0, "b"), (2, "b")]
    assert rows[0]["metric.y"] is None and rows[2]["metric.y"] == 1.0
    assert rows[0]["pass.x"] is True and rows[1]["pass.x"] is None
