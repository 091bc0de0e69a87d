"""PX4's rate/attitude loop model (gnc.px4_loops) against analytic truth and against an
independent time-domain simulation of PX4's controller code on the continuous plant; the
design (gnc.px4_gains) keeps its margins; ``control px4-gains`` and ``mixer generate`` write
the same numbers."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import REPO
from tiltquad_px4.gnc.px4_gains import (
    AXES,
    PX4_DEFAULT_GAINS,
    PX4_DEFAULT_TIMING,
    axis_plants,
    design_px4_gains,
    evaluate,
)
from tiltquad_px4.gnc.px4_loops import (
    AxisGains,
    AxisPlant,
    LoopTiming,
    attitude_step,
    margins,
    rate_loop,
)
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.sim.metrics import step_response


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tiltquad_px4", *args], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


# --------------------------------------------------------------------- analytic truth


def test_pure_inertia_with_p_gain_has_the_sampled_integrators_crossover_and_phase():
    """Plant c/(I s), held for one period T, no delay, no filter, P only: the loop is
    K P (c/I) T / (z - 1), so |L| = 1 at wc = (2/T) asin(K P c T / (2 I)) and the phase there
    is -90 deg - wc T / 2 (the hold's half period)."""
    plant = AxisPlant("roll", 0.04, (2.0,), (0.0,))
    timing = LoopTiming(rate_hz=1000.0, delay_samples=0, attitude_delay_samples=0,
                        gyro_cutoff_hz=0.0, dgyro_cutoff_hz=0.0)
    g = AxisGains(p=0.4, i=0.0, d=0.0, k=1.5)
    w = np.logspace(-1, math.log10(math.pi * 1000 * 0.999), 4000)
    m = margins(rate_loop(plant, g, timing, w), w)
    t = 1e-3
    wc = 2 / t * math.asin(1.5 * 0.4 * 2.0 / 0.04 * t / 2)
    assert m.crossover_rad_s == pytest.approx(wc, rel=1e-3)
    assert wc == pytest.approx(30.0, rel=0.01)           # ~ K P c / I, the continuous value
    assert m.phase_margin_deg == pytest.approx(90 - math.degrees(wc * t / 2), abs=0.05)


def test_first_order_actuator_lag_adds_its_phase_at_the_crossover():
    """c/((tau s + 1) I s) with P: |L| = 1 where K P c/I = w sqrt(1 + (w tau)^2); at a fast
    loop the phase margin is 90 - atan(w tau) less the hold's and the delay's w T / 2 + w T."""
    plant = AxisPlant("roll", 0.0367, (9.0,), (0.05,))
    timing = LoopTiming(rate_hz=2000.0, delay_samples=1, gyro_cutoff_hz=0.0,
                        dgyro_cutoff_hz=0.0)
    g = AxisGains(p=0.1, i=0.0, d=0.0)
    w = np.logspace(-1, math.log10(math.pi * 2000 * 0.999), 6000)
    m = margins(rate_loop(plant, g, timing, w), w)
    kb = 0.1 * 9.0 / 0.0367
    wc = math.sqrt((-1 + math.sqrt(1 + 4 * (kb * 0.05) ** 2)) / (2 * 0.05 ** 2))
    assert m.crossover_rad_s == pytest.approx(wc, rel=0.005)
    pm = 90 - math.degrees(math.atan(wc * 0.05) + wc * 1.5 / 2000)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.3)


# ------------------------------------------------------- independent time-domain check


def _simulate(plant: AxisPlant, g: AxisGains, timing: LoopTiming, gain: float = 1.0,
              extra_delay: float = 0.0, seconds: float = 4.0, sub: int = 40,
              angle_sp: float | None = None) -> np.ndarray:
    """PX4's rate controller written out as its C++ does it (LowPassFilter2p direct form II,
    backward difference, AlphaFilter, integral after the output), sampled at the loop rate,
    on the continuous plant (RK4 substeps), from an initial rate of 0.1 rad/s with a zero
    set-point; ``gain`` scales the controller, ``extra_delay`` (s) delays the actuator input.
    With ``angle_sp`` the attitude P closes the outer loop on the angle sampled
    ``attitude_delay_samples`` earlier, from rest. Returns the true rate (the angle with
    ``angle_sp``) at each sample."""
    fs, t = timing.rate_hz, 1.0 / timing.rate_hz
    ohm = math.tan(math.pi * timing.gyro_cutoff_hz / fs)
    c = 1 + 2 * math.cos(math.pi / 4) * ohm + ohm ** 2
    b0, a1, a2 = ohm ** 2 / c, 2 * (ohm ** 2 - 1) / c, (1 - 2 * math.cos(math.pi / 4) * ohm
                                                       + ohm ** 2) / c
    alpha = t / (1 / (2 * math.pi * timing.dgyro_cutoff_hz) + t)
    taus, cs = np.array(plant.time_constants), np.array(plant.torques)
    x = np.zeros(len(taus))                     # actuator torques
    rate = 0.1 if angle_sp is None else 0.0
    angle, angles = 0.0, [0.0] * (timing.attitude_delay_samples + 1)
    d1 = d2 = rate / (1 + a1 + a2)              # filter at rest at the initial rate
    prev_f, accel_f, integ = rate, 0.0, 0.0
    h = t / sub
    n_delay = int(round(extra_delay / h))
    pending = [0.0] * (timing.delay_samples * sub + n_delay + 1)
    out = []
    for _ in range(int(seconds * fs)):
        d0 = rate - d1 * a1 - d2 * a2
        filt = b0 * d0 + 2 * b0 * d1 + b0 * d2
        d2, d1 = d1, d0
        accel_f += alpha * ((filt - prev_f) / t - accel_f)
        prev_f = filt
        rate_sp = 0.0 if angle_sp is None else g.attitude_p * (angle_sp - angles[0])
        err = rate_sp - filt
        u = gain * g.k * (g.p * err + integ - g.d * accel_f)
        integ += gain * g.k * g.i * err * t
        for _k in range(sub):
            pending.append(u)
            cmd = pending.pop(0)

            def f(xx, cmd=cmd):
                return (cs * cmd - xx) / taus, xx.sum() / plant.inertia
            k1x, k1w = f(x)
            k2x, k2w = f(x + h / 2 * k1x)
            k3x, k3w = f(x + h / 2 * k2x)
            k4x, k4w = f(x + h * k3x)
            x = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            angle += h * rate + h * h / 6 * (k1w + k2w + k3w)
            rate += h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
        angles = angles[1:] + [angle]
        out.append(rate if angle_sp is None else angle)
    return np.array(out)


def _growth(y: np.ndarray, fs: float) -> float:
    """Ratio of the oscillation's amplitude in the last second to that in the second before."""
    n = int(fs)
    return float(np.abs(y[-n:]).max() / np.abs(y[-2 * n:-n]).max())


@pytest.mark.parametrize("which", ["default", "designed"])
def test_margins_match_a_time_domain_simulation_of_px4s_controller(which):
    """ALIV3's roll rate loop: the loop gain times the computed gain margin, or the extra
    delay the phase margin allows at the crossover (PM / wc), is where the simulated loop turns
    from decaying to growing."""
    v = load_vehicle("aliv3")
    plant = axis_plants(v)["roll"]
    g = PX4_DEFAULT_GAINS["roll"] if which == "default" else \
        design_px4_gains(v).designed["roll"].gains
    m = evaluate(plant, g, PX4_DEFAULT_TIMING).rate
    fs = PX4_DEFAULT_TIMING.rate_hz
    gm = 10 ** (m.gain_margin_db / 20)
    assert _growth(_simulate(plant, g, PX4_DEFAULT_TIMING, gain=gm * 0.93), fs) < 1.0
    assert _growth(_simulate(plant, g, PX4_DEFAULT_TIMING, gain=gm * 1.07), fs) > 1.0
    dt = math.radians(m.phase_margin_deg) / m.crossover_rad_s
    assert _growth(_simulate(plant, g, PX4_DEFAULT_TIMING, extra_delay=dt * 0.9), fs) < 1.0
    assert _growth(_simulate(plant, g, PX4_DEFAULT_TIMING, extra_delay=dt * 1.1), fs) > 1.0


@pytest.mark.parametrize("which", ["default", "designed"])
def test_the_models_attitude_step_matches_the_time_domain_simulation(which):
    """The step ``attitude_step`` takes from the closed loop's frequency response is the
    simulated loop's (PX4's controller code on the continuous plant), sample by sample."""
    v = load_vehicle("aliv3")
    plant = axis_plants(v)["pitch"]
    g = PX4_DEFAULT_GAINS["pitch"] if which == "default" else \
        design_px4_gains(v).designed["pitch"].gains
    t, y = attitude_step(plant, g, PX4_DEFAULT_TIMING, seconds=8.0)
    sim = _simulate(plant, g, PX4_DEFAULT_TIMING, angle_sp=1.0, seconds=3.0)
    # the angle at the sample is the simulation's after that period's substeps: one sample on
    assert np.abs(y[1:len(sim) + 1] - sim).max() < 0.002
    rise = step_response(t, y, 0.0, 0.0, 1.0, t_end=3.0).rise_time_s
    assert (rise < 0.2) == (which == "designed")


# ---------------------------------------------------------------------------- design


def _changed_vehicle(tmp_path):
    text = (REPO / "tiltquad_px4" / "vehicles" / "aliv3.toml").read_text()
    text = text.replace("inertia = [0.0367,", "inertia = [0.045875,", 1)
    text = re.sub(r"^name = .*$", 'name = "aliv3_changed"', text, count=1, flags=re.M)
    text = text.replace("time_constant = 0.05 ", "time_constant = 0.07 ", 1)
    path = tmp_path / "changed.toml"
    path.write_text(text)
    v = load_vehicle(str(path))
    assert v.inertia[0, 0] == pytest.approx(1.25 * 0.0367)
    assert {r.motor.time_constant for r in v.rotors} == {0.07}
    return path


@pytest.mark.parametrize("px4", ["modern", "legacy"])
def test_design_keeps_the_targets_and_px4s_parameter_ranges(px4, tmp_path):
    for spec in ("aliv3", str(_changed_vehicle(tmp_path))):
        d = design_px4_gains(load_vehicle(spec), px4)
        for ax in AXES:
            ad = d.designed[ax]
            assert ad.rate.phase_margin_deg >= 49.5 and ad.attitude.phase_margin_deg >= 59.5
            assert ad.rate.gain_margin_db >= 6.0 and ad.attitude.gain_margin_db >= 6.0
            g = ad.gains
            assert 0.01 <= g.p <= 0.6 and 0 <= g.d <= 0.01 and 0.01 <= g.k <= 5.0
            assert 0 < g.attitude_p <= 12
        # PX4's defaults on the same model: roll/pitch rate loops below the 45 deg target
        assert d.default["pitch"].rate.phase_margin_deg < 45


def test_slower_motors_lower_the_default_gains_margin_and_the_design_restores_it(tmp_path):
    nominal = design_px4_gains(load_vehicle("aliv3"))
    changed = design_px4_gains(load_vehicle(str(_changed_vehicle(tmp_path))))
    assert changed.designed["roll"].plant.time_constants == (0.07,)
    assert changed.default["roll"].rate.phase_margin_deg < \
        nominal.default["roll"].rate.phase_margin_deg
    assert changed.designed["roll"].rate.phase_margin_deg >= 49.5


def test_a_faster_loop_gives_more_margin_to_the_same_gains():
    plant = axis_plants(load_vehicle("aliv3"))["roll"]
    g = PX4_DEFAULT_GAINS["roll"]
    slow = evaluate(plant, g, PX4_DEFAULT_TIMING).rate
    fast = evaluate(plant, g, replace(PX4_DEFAULT_TIMING, rate_hz=1000.0)).rate
    assert fast.phase_margin_deg > slow.phase_margin_deg + 3


# ------------------------------------------------------------------------------ CLI


def test_cli_px4_gains_json_and_the_airframes_carry_the_same_parameters(tmp_path):
    r = cli("control", "px4-gains", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    for ax in AXES:
        assert rep["designed"][ax]["rate_loop"]["phase_margin_deg"] >= 45
        assert rep["designed"][ax]["attitude_loop"]["phase_margin_deg"] >= 45
    assert rep["params"]["MC_ROLLRATE_P"] == rep["designed"]["roll"]["gains"]["p"]
    out = tmp_path / "gen"
    assert cli("mixer", "generate", "--out", str(out), "--px4", "modern").returncode == 0
    frame = (out / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3").read_text()
    written = dict(re.findall(r"^param set-default (MC_\w+|IMU_D?GYRO_CUTOFF) (\S+)$", frame,
                              flags=re.M))
    assert set(written) - set(rep["params"]) == {"MC_YAW_TQ_CUTOFF"}      # set before
    assert set(rep["params"]) <= set(written)
    for name, value in rep["params"].items():
        assert float(written[name]) == pytest.approx(value, rel=1e-6)
    committed = REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"
    assert committed.read_text() == frame
    text = cli("control", "px4-gains")
    assert text.returncode == 0 and "MC_ROLLRATE_P" in text.stdout and "designed" in text.stdout


def test_px4_default_gains_leaves_the_gains_out_and_says_so(tmp_path):
    out = tmp_path / "gen"
    r = cli("mixer", "generate", "--out", str(out), "--px4-default-gains")
    assert r.returncode == 0, r.stderr
    frames = [out / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3",
              out / "airframes" / "legacy" / "init.d" / "airframes" / "4100_tiltquadrotor"]
    for f in frames:
        text = f.read_text()
        assert not re.search(r"^param set-default (MC_(?!YAW_TQ)|IMU_)", text, flags=re.M)
        assert "--px4-default-gains" in text
    assert "MC_ROLLRATE" not in (out / "airframes" / "aliv3.params").read_text().split(
        "Vehicle-Id")[-1]


def test_bad_vehicle_is_a_one_line_error():
    r = cli("control", "px4-gains", "--vehicle", "no-such-vehicle.toml")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
