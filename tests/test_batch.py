"""The batched closed loop against the single-run simulator, sample by sample.

Tolerance: the plant, the sensors, the in-loop estimators and the LQR of a batch sample follow
the single run's arithmetic and its random streams, so its truth (and every step metric) is
identical; the Algorithm 1 EKF and the accelerometer-aided KF, which only report, are computed
in another (algebraically equal) order, so their error statistics agree to 1e-9 relative.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict

import numpy as np
import pytest

from tiltquad_px4.errors import UserError
from tiltquad_px4.gnc.control import THESIS_WITH_ESTIMATORS, TUNED
from tiltquad_px4.model.wind import Wind
from tiltquad_px4.sim.batch import lqr_controller, simulate_batch, with_noise_scale
from tiltquad_px4.sim.run_metrics import run_metrics
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

RUN_KEYS = {"real_time_factor", "wall_time_s", "weights"}


def _flat(d, prefix=""):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}/{k}"))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = d
    return out


def _single(vehicle, scenario, seed, nominal, config=None, wind=None):
    """One Simulation run, its messages collected as columns, through run_metrics."""
    cols = defaultdict(lambda: defaultdict(list))

    def sink(channel, t, msg):
        c = cols[channel]
        c["t"].append(t)
        for k, v in msg.items():
            c[k].append(v)

    config = config or SimConfig()
    Simulation(vehicle, scenario, config, seed=seed, wind=wind, model_vehicle=nominal).run(sink)
    rec = {ch: {k: np.asarray(v) for k, v in c.items()} for ch, c in cols.items()}
    return run_metrics(rec, scenario, {"estimator": config.estimator})


def _varied(v, mass=1.0, inertia=1.0, kt=1.0, tau=1.0):
    rotors = tuple(dataclasses.replace(
        r, propeller=dataclasses.replace(r.propeller, kt=r.propeller.kt * kt),
        motor=dataclasses.replace(r.motor, time_constant=r.motor.time_constant * tau))
        for r in v.rotors)
    servos = tuple(dataclasses.replace(s, time_constant=s.time_constant * tau) for s in v.servos)
    inert = tuple(tuple(x * inertia for x in row) for row in v.inertia_matrix)
    return dataclasses.replace(v, mass=v.mass * mass, inertia_matrix=inert, rotors=rotors,
                               servos=servos)


@pytest.fixture(scope="module")
def short_steps():
    sc = load_scenario("attitude-steps")
    return dataclasses.replace(sc, duration=6.0)


def test_batch_sample_equals_the_single_run(aliv3, short_steps):
    """A varied plant (mass, inertia, K_T, time constants), noisier sensors and a gusty
    turbulent wind, flown by the nominal design: batch and Simulation agree."""
    plant = _varied(aliv3, mass=1.04, inertia=0.9, kt=0.95, tau=1.3)
    wind = Wind(speed=3.0, from_deg=45.0, turbulence=True, gust_speed=2.0, gust_start=2.0,
                gust_duration=1.5)
    got = simulate_batch(short_steps, [aliv3, plant], [4, 9], noise_scale=[1.0, 1.5],
                         wind=[None, wind], nominal=aliv3)[1]
    want = _single(with_noise_scale(plant, 1.5), short_steps, 9, aliv3, wind=wind)
    fg, fw = _flat(got), _flat(want)
    assert set(fw) <= set(fg)
    for key, w in fw.items():
        g = fg[key]
        if key.startswith("/steps") or "/improved/" in key or key.startswith("/estimation/"):
            assert g == w, key                      # the loop itself: identical
        elif isinstance(w, float):
            assert g == pytest.approx(w, rel=1e-9, abs=1e-12), key
        else:
            assert g == w, key
    roll = got["steps"][0]
    assert roll["signal"] == "roll" and math.isfinite(roll["rise_time_s"])


def test_a_sample_does_not_depend_on_its_batch(aliv3, short_steps):
    """The same (vehicle, seed) alone and third in a batch split into blocks of two."""
    other = _varied(aliv3, mass=0.96, tau=0.7)
    alone = simulate_batch(short_steps, [aliv3], [21], noise_scale=2.0)[0]
    mixed = simulate_batch(short_steps, [other, other, aliv3], [3, 4, 21],
                           noise_scale=[0.5, 1.0, 2.0], nominal=aliv3, block=2)
    fa, fm = _flat(alone), _flat(mixed[2])
    assert {k: v for k, v in fa.items() if k[1:] not in RUN_KEYS} == \
        {k: v for k, v in fm.items() if k[1:] not in RUN_KEYS}
    assert _flat(mixed[0])["/steps[0]/rise_time_s"] != fa["/steps[0]/rise_time_s"]


def test_per_sample_gains_fly_their_own_design(aliv3, short_steps):
    """Halved gains respond slower than the shipped design; the thesis' eq. 4.5.1 weights
    give the single run's result with those weights."""
    shipped = lqr_controller(aliv3, TUNED)
    halved = lqr_controller(aliv3, TUNED, gain_scale=0.5)
    thesis = lqr_controller(aliv3, THESIS_WITH_ESTIMATORS)
    res = simulate_batch(short_steps, [aliv3] * 3, [1, 1, 1],
                         controller=[shipped, halved, thesis])
    assert res[1]["weights"].endswith("gains x0.5")
    assert res[1]["steps"][0]["rise_time_s"] > 1.1 * res[0]["steps"][0]["rise_time_s"]
    want = _single(aliv3, short_steps, 1, aliv3,
                   config=SimConfig(weights=THESIS_WITH_ESTIMATORS))
    assert res[2]["steps"] == want["steps"]


def test_bad_batches_are_refused(aliv3, short_steps):
    with pytest.raises(UserError, match="seeds: 1 seeds for 2 vehicles"):
        simulate_batch(short_steps, [aliv3, aliv3], [1])
    with pytest.raises(UserError, match="LQR only"):
        simulate_batch(short_steps, [aliv3], [1], config=SimConfig(controller="cascade"))
    with pytest.raises(UserError, match="noise_scale: 2 values for 1 samples"):
        simulate_batch(short_steps, [aliv3], [1], noise_scale=[1.0, 2.0])
    with pytest.raises(UserError, match="noise_scale"):
        simulate_batch(short_steps, [aliv3], [1], noise_scale=-1.0)


def test_saturation_time_is_the_longest_stretch_at_a_limit(aliv3):
    """A 10 m position step saturates the pitch servos; the batch's saturation_s equals the
    longest stretch at a limit counted here on the single run's recorded PWM."""
    from tiltquad_px4.sim.scenarios import parse_scenario

    sc = parse_scenario({"name": "dash", "duration": 4.0,
                         "step": [{"time": 0.5, "signal": "x", "value": 10.0}]}, "dash.toml")
    got = simulate_batch(sc, [aliv3], [2], saturation=True)[0]["saturation_s"]
    pwm = []
    Simulation(aliv3, sc, SimConfig(), seed=2).run(
        lambda ch, t, m: pwm.append(m["motor_us"] + m["servo_us"]) if ch == "/actuators/pwm"
        else None)
    pwm = np.array(pwm)
    lo = [r.motor.pwm_min for r in aliv3.rotors] + [s.pwm_min for s in aliv3.servos]
    hi = [r.motor.pwm_max for r in aliv3.rotors] + [s.pwm_max for s in aliv3.servos]
    for j, name in enumerate(aliv3.actuator_names):
        longest = run = 0
        for u in pwm[:, j]:
            run = run + 1 if (u == lo[j] or u == hi[j]) else 0
            longest = max(longest, run)
        assert got[name] == pytest.approx(longest * 0.025), name
    assert got["max"] > 0.2


@pytest.mark.parametrize("config", [
    SimConfig(estimator="thesis", tilt_compensation="reference"),
    SimConfig(estimator="truth", tilt_compensation="off", dead_band_compensation=False),
    SimConfig(estimator="accel-aided", altitude_gps=False),
], ids=["thesis-reference", "truth-off", "accel-aided-no-gps"])
def test_every_estimator_and_option_agrees_with_the_single_run(aliv3, config):
    """With Algorithm 1 in the loop its rounding (another, equal order) feeds back, so the
    loop agrees to 1e-6 relative; with the other estimators to 1e-9."""
    sc = dataclasses.replace(load_scenario("estimation"), duration=4.0)
    got = _flat(simulate_batch(sc, [aliv3], [5], config=config)[0])
    want = _flat(_single(aliv3, sc, 5, aliv3, config=config))
    rel = 1e-6 if config.estimator == "thesis" else 1e-9
    for key, w in want.items():
        if isinstance(w, float):
            assert got[key] == pytest.approx(w, rel=rel, abs=1e-9), key
        else:
            assert got[key] == w, key
    assert "/estimation/angle/rmse" in want
