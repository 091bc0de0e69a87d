"""The demo's comparison table (thesis targets of section 4.3, tables 4.2 and 4.3)."""

from __future__ import annotations

import copy

import pytest

from tiltquad_px4.sim.demo import TABLE_4_2, TABLE_4_3, build_summary, table_markdown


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
