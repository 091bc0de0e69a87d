"""Closed-loop simulator (thesis section 2.7), scenarios, recordings and the sim/control CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tiltquad_px4.cli import main
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.recording import read_recording
from tiltquad_px4.sim.run import run_to_folder
from tiltquad_px4.sim.scenarios import BUILTIN, load_scenario
from tiltquad_px4.sim.simulator import SimConfig

THESIS_SCENARIOS = ["attitude-steps", "altitude-step", "altitude-under-attitude-steps",
                   "position-steps", "position-hold", "estimation", "full-system",
                   "unfavourable-start", "flight-test"]

ROLL_STEP = """
name = "roll-step"
description = "short roll step"
duration = 4.0
[initial]
position = [0.0, 0.0, -1.0]
[[step]]
time = 0.5
signal = "roll"
value = 10.0
[metrics]
drift = true
altitude_drop = true
estimation = true
"""


@pytest.fixture(scope="module")
def aliv3():
    v = load_vehicle("aliv3")
    return v, linearize(v)


@pytest.fixture()
def roll_step(tmp_path: Path) -> Path:
    p = tmp_path / "roll.toml"
    p.write_text(ROLL_STEP)
    return p


def test_builtin_scenarios_are_the_thesis_list():
    assert list(BUILTIN) == THESIS_SCENARIOS
    unf = load_scenario("unfavourable-start")
    assert np.degrees(unf.initial_euler[:2]).tolist() == pytest.approx([-15.0, 15.0])
    ft = load_scenario("flight-test")
    assert math.degrees(ft.rate_limits["yaw"]) == pytest.approx(200.0)
    assert max(math.degrees(s.value) for s in ft.steps) == pytest.approx(360.0)


@pytest.mark.parametrize("text,needle", [
    ('name = "x"\nduration = 2.0\n[[step]]\ntime = 1.0\nsignal = "altitude"\nvalue = 1.0\n',
     "step[0].signal"),
    ('name = "x"\nduration = 2.0\n[[step]]\ntime = 5.0\nsignal = "roll"\nvalue = 1.0\n',
     "step[0].time"),
    ('name = "x"\nduration = 2.0\ncolour = "red"\n', "colour"),
    ('name = "x"\n', "duration"),
    ('name = "x"\nduration = = 2\n', "bad.toml"),
])
def test_bad_scenario_files_name_the_file_and_key(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(UserError) as exc:
        load_scenario(p)
    assert "bad.toml" in str(exc.value) and needle in str(exc.value)


def test_roll_step_run_writes_recording_and_metrics(aliv3, roll_step, tmp_path):
    v, lin = aliv3
    m = run_to_folder(v, load_scenario(roll_step), tmp_path / "out", seed=3, plots=False,
                      progress=False, linear_model=lin)
    on_disk = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert on_disk["steps"] == m["steps"]
    (step,) = m["steps"]
    assert step["signal"] == "roll" and step["reference"] == pytest.approx(10.0)
    for k in ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error"):
        assert k in step
    assert step["rise_time_s"] < 1.0 and step["settling_time_s"] < 3.0     # section 4.3
    assert m["drift_m"] <= 0.2 and m["altitude_drop_m"] < 0.2
    for k in ("angle", "altitude", "vertical_velocity"):
        assert set(m["estimation"][k]) >= {"rmse", "mean_abs", "max_abs"}
    rec = read_recording(tmp_path / "out" / "run.mcap")
    assert rec.closed
    for topic in ("/truth/state", "/estimate/state", "/reference", "/actuators/pwm",
                  "/sensors/imu", "/sensors/baro", "/sensors/mag", "/estimate/improved",
                  "/estimate/accel_aided", "/estimate/thesis"):
        assert len(rec[topic]["t"]) > 10, topic
    assert set(m["estimation_by_estimator"]) == {"thesis", "improved", "accel_aided"}
    assert np.all(np.isfinite(rec["/estimate/improved"]["thrust_scale_error"]))
    truth = rec["/truth/state"]
    assert set(truth) >= {"roll", "pitch", "yaw", "x", "y", "z", "p", "q", "r"}
    assert truth["t"][-1] == pytest.approx(4.0, abs=0.02)
    assert rec["/actuators/pwm"]["motor_us"].shape[1] == 4
    assert rec["/actuators/pwm"]["servo_us"].shape[1] == 4
    # the recorded truth reaches the reference: 10 deg after the step
    assert math.degrees(truth["roll"][-1]) == pytest.approx(10.0, abs=0.5)
    # the barometer reads eq. 2.6.6 at the hover height (1 m up: about 12 Pa below p0)
    p = rec["/sensors/baro"]["pressure_pa"]
    assert np.mean(p) == pytest.approx(101325.0 - 12.0, abs=3.0)


def test_same_seed_same_run_other_seed_other_noise(aliv3, roll_step, tmp_path):
    v, lin = aliv3
    sc = load_scenario(roll_step)
    a = run_to_folder(v, sc, tmp_path / "a", seed=7, plots=False, progress=False,
                      linear_model=lin)
    b = run_to_folder(v, sc, tmp_path / "b", seed=7, plots=False, progress=False,
                      linear_model=lin)
    c = run_to_folder(v, sc, tmp_path / "c", seed=8, plots=False, progress=False,
                      linear_model=lin)
    assert a["steps"] == b["steps"] and a["estimation"] == b["estimation"]
    assert a["estimation"] != c["estimation"]


def test_unfavourable_start_meets_the_thesis_figures(aliv3, tmp_path):
    """Fig. 4.11: from roll -15 deg, pitch +15 deg: stable within 5 s, altitude drop
    <= 0.5 m, x/y within 0.3 m (nonlinear model, sensor noise, improved estimators)."""
    v, lin = aliv3
    m = run_to_folder(v, load_scenario("unfavourable-start"), tmp_path, seed=1, plots=False,
                      progress=False, linear_model=lin)
    for s in m["steps"]:
        assert s["settling_time_s"] is not None and s["settling_time_s"] < 5.0
    assert m["altitude_drop_m"] <= 0.5
    assert m["drift_m"] <= 0.3


def test_mixer_in_the_loop_hovers_and_steps(aliv3, roll_step, tmp_path):
    """The PX4-style cascade through the generated ALIV3 mixer files flies a roll step."""
    from tiltquad_px4.sim.mixer_loop import mixer_for

    v, lin = aliv3
    mixer = mixer_for("aliv3", v, out_dir=tmp_path / "px4")
    # the generated mixer at the hover thrust command gives the hover trim PWM
    cmd = np.array([0.0, 0.0, 0.0, mixer.hover_thrust(lin.trim.pwm)])
    np.testing.assert_allclose(mixer(cmd)[:4], lin.trim.pwm[:4], atol=1.0)
    cfg = SimConfig(controller="cascade", attitude_rate=100.0)
    m = run_to_folder(v, load_scenario(roll_step), tmp_path / "out", config=cfg, mixer=mixer,
                      plots=False, progress=False, linear_model=lin)
    (step,) = m["steps"]
    assert step["rise_time_s"] < 1.0 and step["settling_time_s"] < 3.0
    rec = read_recording(tmp_path / "out" / "run.mcap")
    assert abs(rec["/truth/state"]["z"][-1] + 1.0) < 0.2


def test_cli_sim_run_and_errors(roll_step, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["sim", "run", str(roll_step), "--out", str(out), "--seed", "2",
                 "--no-plots", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["seed"] == 2 and (out / "metrics.json").exists()
    assert main(["sim", "run", "no-such-scenario", "--out", str(out)]) == 2
    assert "no-such-scenario" in capsys.readouterr().err
    assert main(["sim", "run", str(roll_step), "--out", str(out),
                 "--attitude-rate", "33"]) == 2
    assert "attitude_rate" in capsys.readouterr().err


def test_ctrl_c_leaves_a_readable_recording(roll_step, tmp_path, monkeypatch):
    import tiltquad_px4.sim.run as sim_run

    def interrupting(label):
        def show(frac):
            if frac > 0.4:
                raise KeyboardInterrupt
        return show

    monkeypatch.setattr(sim_run, "_progress_printer", interrupting)
    out = tmp_path / "stopped"
    assert main(["sim", "run", str(roll_step), "--out", str(out), "--no-plots"]) == 130
    rec = read_recording(out / "run.mcap")
    assert rec.closed
    t = rec["/truth/state"]["t"]
    assert 1.0 < t[-1] < 3.0


def test_cli_control_design_json(capsys):
    assert main(["control", "design", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert set(rep["subsystems"]) == {"attitude", "altitude", "position"}
    assert all(p[0] < 0 for p in rep["closed_loop_poles"])
    pm = [m["phase_margin_deg"] for m in rep["margins"]["per_actuator"].values()]
    assert min(x for x in pm if x is not None) > 45


def test_vehicle_without_lateral_force_is_refused_by_the_lqr(roll_step, tmp_path, capsys):
    veh = Path(__file__).resolve().parent / "data" / "quad_all_tilt_y.toml"
    assert main(["sim", "run", str(roll_step), "--out", str(tmp_path), "--vehicle", str(veh),
                 "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "position LQR" in err and "quad-all-tilt-y" in err
