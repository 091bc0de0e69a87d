"""The demo's comparison table (thesis targets of section 4.3, tables 4.2 and 4.3), its verdicts
on a hover that drifts or limit-cycles, and the generated mixer in the loop holding position."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest

from tiltquad_px4.recording import Recorder
from tiltquad_px4.sim.demo import TABLE_4_2, TABLE_4_3, build_summary, table_markdown
from tiltquad_px4.sim.limit_cycle import run_limit_cycles, sustained_oscillation


def _step(signal, rise, settle, overshoot=0.0):
    return {"signal": signal, "initial": 0.0, "reference": 1.0, "rise_time_s": rise,
            "settling_time_s": settle, "overshoot_pct": overshoot, "steady_state_error": 0.0,
            "unit": "deg"}


def _est(angle, alt, vz, mean_alt=0.001, mean_vz=0.0):
    axes = {k: {"rmse": angle, "mean_abs": angle, "max_abs": 2 * angle, "mean": 0.0}
            for k in ("roll", "pitch", "yaw")}
    return {"angle": axes,
            "altitude": {"rmse": alt, "mean_abs": alt, "max_abs": 2 * alt, "mean": mean_alt},
            "vertical_velocity": {"rmse": vz, "mean_abs": vz, "max_abs": 2 * vz,
                                  "mean": mean_vz}}


@pytest.fixture()
def results():
    r = {
        "attitude-steps": {"steps": [_step("roll", 0.3, 1.0), _step("pitch", 0.3, 1.0),
                                     _step("yaw", 1.0, 3.0)], "drift_m": 0.05},
        "altitude-step": {"steps": [_step("z", 1.5, 5.0)]},
        "position-steps": {"steps": [_step("x", 3.0, 6.0), _step("y", 3.0, 6.0)]},
        "position-hold": {"steps": [], "drift_m": 0.1},
        "unfavourable-start": {"steps": [_step("roll", 0.3, 1.0), _step("pitch", 0.3, 1.0)],
                               "altitude_drop_m": 0.1, "drift_m": 0.1},
    }
    for s in (1, 2):
        r[f"estimation seed {s}"] = {"estimation_by_estimator": {
            "improved": _est(0.05 * s, 0.01, 0.01), "thesis": _est(1.0, 0.3, 1.4, -0.01, 0.02)}}
    return r


def test_rows_pass_when_targets_are_met(results):
    s = build_summary(results, seeds=2)
    assert s["passed"] == s["rows"]
    md = table_markdown(s["table"])
    assert md.splitlines()[0].startswith("| quantity | thesis target | thesis result |")
    # estimation rows quote the thesis tables and average the seeds (0.05 and 0.10 -> 0.075)
    roll_rmse = next(r for r in s["table"] if r["quantity"].startswith(
        "attitude estimation roll rmse"))
    assert roll_rmse["thesis_result"] == f"{TABLE_4_2['roll']['rmse']:g} deg"
    assert roll_rmse["ours"] == pytest.approx(0.075)
    assert roll_rmse["ours_thesis_faithful"] == pytest.approx(1.0)
    alt = next(r for r in s["table"] if r["quantity"].startswith("altitude estimation rmse"))
    assert alt["thesis_result"] == f"{TABLE_4_3['altitude']['rmse']:g} m"


def test_rows_fail_on_missed_targets(results):
    bad = copy.deepcopy(results)
    bad["attitude-steps"]["steps"][0]["rise_time_s"] = 1.2           # roll rise >= 1 s
    bad["altitude-step"]["steps"][0]["settling_time_s"] = None       # never settled
    bad["position-steps"]["steps"][1]["overshoot_pct"] = 3.0         # y beyond the 2 % band
    bad["unfavourable-start"]["altitude_drop_m"] = 0.6               # > 0.5 m
    for s in (1, 2):                                                 # worse than table 4.3
        bad[f"estimation seed {s}"]["estimation_by_estimator"]["improved"]["altitude"][
            "rmse"] = 0.03
    rows = {r["quantity"]: r for r in build_summary(bad, seeds=2)["table"]}
    assert not rows["roll step rise time (worst step)"]["pass"]
    assert not rows["altitude step settling time, 2 %"]["pass"]
    assert rows["altitude step settling time, 2 %"]["ours"] is None
    assert not rows["y step overshoot"]["pass"] and rows["x step overshoot"]["pass"]
    assert not rows["unfavourable start: altitude drop"]["pass"]
    assert not rows["altitude estimation rmse error (table 4.3)"]["pass"]


G = 9.80665
IZZ = 0.0504                 # ALIV3 yaw inertia [kg m^2]
NM_PER_US = 2 * 1.46622 / 500  # two tilt servos' yaw moment per us (generated mixer's header)
DEAD_BAND_US = 5.0


def yaw_loop(dead_band_us: float, duration: float = 20.0, dt: float = 0.01):
    """A 30 deg yaw step: attitude P -> rate PI -> servo PWM held inside a hysteresis dead band
    (section 2.7.2) -> first-order servo (0.1 s) -> yaw moment, Izz psi'' = M (eq. 2.5.17)."""
    psi = rate = moment = integ = held = 0.0
    t_out, psi_out, pwm_out = [], [], []
    for k in range(int(duration / dt)):
        t = k * dt
        ref = math.radians(30.0) if t >= 1.0 else 0.0
        e = 3.0 * (ref - psi) - rate
        integ += 40.0 * e * dt
        cmd = 60.0 * e + integ
        if abs(cmd - held) > dead_band_us:
            held = float(round(cmd))
        for _ in range(10):
            moment += (NM_PER_US * held - moment) / 0.1 * dt / 10
            rate += moment / IZZ * dt / 10
            psi += rate * dt / 10
        t_out.append(t)
        psi_out.append(psi)
        pwm_out.append(1500.0 + held)
    return np.array(t_out), np.array(psi_out), np.array(pwm_out)


def _record(path, t, yaw, servo_pwm):
    with Recorder(path) as rec:
        for tk, y, p in zip(t, yaw, servo_pwm):
            rec.write("/truth/state", float(tk), {"roll": 0.0, "pitch": 0.0, "yaw": float(y)})
            rec.write("/actuators/pwm", float(tk), {"motor_us": [1619.0] * 4,
                                                    "servo_us": [1500.0, 1500.0, p, 3000 - p]})
    return path


def test_the_dead_band_limit_cycle_is_found_and_the_linear_loop_passes(tmp_path):
    t, y, p = yaw_loop(DEAD_BAND_US)
    found = sustained_oscillation(t, np.degrees(y), 0.5)
    assert found is not None and found[0] > 1.0 and 0.2 < found[1] < 3.0
    cycles = run_limit_cycles(_record(tmp_path / "cyc.mcap", t, y, p), DEAD_BAND_US)
    assert {c.signal for c in cycles} >= {"yaw", "servo 3 PWM", "servo 4 PWM"}
    t, y, p = yaw_loop(0.0)
    assert abs(math.degrees(y[-1]) - 30.0) < 0.5          # it settles
    assert run_limit_cycles(_record(tmp_path / "ok.mcap", t, y, p), DEAD_BAND_US) == []


def _mixer_run(drift_m: float, cycles: list[str]) -> dict:
    steps = [{"signal": "yaw", "initial": 0.0, "reference": 90.0, "rise_time_s": 0.5,
              "settling_time_s": 2.0, "overshoot_pct": 0.5, "steady_state_error": 0.0,
              "unit": "deg"}]
    return {"steps": steps, "drift_m": drift_m, "limit_cycles": cycles}


def test_the_mixer_rows_fail_a_drifting_or_cycling_hover(results, tmp_path):
    # a hover 1 deg off level through a mixer without lateral force drifts as g tan(1 deg) t^2/2
    drift = 0.5 * G * math.tan(math.radians(1.0)) * 24.0 ** 2
    t, y, p = yaw_loop(DEAD_BAND_US)
    cycles = [c.describe() for c in run_limit_cycles(_record(tmp_path / "c.mcap", t, y, p),
                                                     DEAD_BAND_US)]
    good = copy.deepcopy(results)
    good["mixer-in-the-loop"] = _mixer_run(0.01, [])
    rows = {r["quantity"]: r for r in build_summary(good, seeds=2)["table"]}
    hold = "generated mixer in the loop: x/y held in position mode (cascade)"
    yaw = next(k for k in rows if k.startswith("generated mixer in the loop: yaw"))
    assert rows[hold]["pass"] and rows[yaw]["pass"]
    bad = copy.deepcopy(results)
    bad["mixer-in-the-loop"] = _mixer_run(drift, cycles)
    bad["position-hold"]["limit_cycles"] = cycles
    rows = {r["quantity"]: r for r in build_summary(bad, seeds=2)["table"]}
    assert not rows[hold]["pass"] and "needs <= 0.3 m" in rows[hold]["reason"]
    assert not rows[yaw]["pass"] and "yaw limit cycle" in rows[yaw]["reason"]
    lc = next(r for r in rows.values() if r["quantity"].startswith("no limit cycle"))
    assert not lc["pass"] and lc["reason"].startswith("position-hold: yaw limit cycle")
    every = build_summary(bad, seeds=2)["table"]
    assert all(r["reason"] for r in every if not r["pass"])
    assert all(r["reason"].startswith("judged") for r in every
               if r["pass"] and r["thesis_target"] == "-")


def test_mixer_in_the_loop_holds_position(aliv3, tmp_path):
    """The cascade in position mode through the generated mixer files: a 90 deg yaw step."""
    from tiltquad_px4.model.linear import linearize
    from tiltquad_px4.sim.mixer_loop import mixer_for
    from tiltquad_px4.sim.run import run_to_folder
    from tiltquad_px4.sim.scenarios import parse_scenario
    from tiltquad_px4.sim.simulator import SimConfig

    lin = linearize(aliv3)
    sc = parse_scenario({"name": "yaw-hold", "duration": 8.0,
                         "initial": {"position": [0.0, 0.0, -1.0]},
                         "step": [{"time": 1.0, "signal": "yaw", "value": 90.0}],
                         "rate_limit": {"yaw": 200.0}, "metrics": {"drift": True}}, "test")
    m = run_to_folder(aliv3, sc, tmp_path / "run", config=SimConfig(controller="cascade",
                      attitude_rate=100.0), mixer=mixer_for("aliv3", aliv3,
                      out_dir=tmp_path / "px4"), plots=False, progress=False, linear_model=lin)
    assert m["drift_m"] <= 0.3
    (step,) = m["steps"]
    assert step["settling_time_s"] is not None and step["settling_time_s"] < 5.0
    assert run_limit_cycles(tmp_path / "run" / "run.mcap", DEAD_BAND_US, window_s=3.0) == []


def test_table_markdown_keeps_seven_columns_when_a_cell_has_a_bar():
    """GitHub-flavoured Markdown splits table cells at every unescaped ``|``."""
    row = {"quantity": "altitude estimation |mean| (bias) error", "thesis_target": "-",
           "thesis_result": "0.003 m", "ours_thesis_faithful": 0.0105, "ours": 0.0186,
           "unit": "m", "pass": False, "reason": "barometer noise"}
    line = table_markdown([row]).splitlines()[-1]
    cells = re.split(r"(?<!\\)\|", line)[1:-1]
    assert len(cells) == 7
    assert cells[0].strip() == r"altitude estimation \|mean\| (bias) error"
