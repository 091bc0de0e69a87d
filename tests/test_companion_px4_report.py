"""The level-translation figures on a flight whose answers are known in closed form: a
first-order approach to each 2 m target (time constant tau: 90 % of the step at
tau ln 10, into the 0.2 m band at tau ln(2 / 0.2)), a core tilt and a servo deflection that
peak at known values, and a companion killed while its servos sit at a known PWM that PX4
keeps (Actuator Set outputs hold their last value) until disarm returns the trim.
No PX4: the recording and the script's log are written here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_bridge.maneuvers import LEVEL_TRANSLATION_STEPS, get_maneuver
from sitl_bridge.translation_report import flight_figures, translation_page
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.recording import Recorder

TAU = 0.8


def _flight(tmp_path, kill_at: float | None = None):
    steps = LEVEL_TRANSLATION_STEPS[:4]
    origin = {"t": 10.0, "north": 0.5, "east": -0.3, "down": -2.0, "yaw": 0.0}
    log_steps, t = [], 10.0
    for k, st in enumerate(steps):
        log_steps.append({"step": k, "t_start": t, "t_end": t + st.duration_s,
                          "north": origin["north"] + st.north_m,
                          "east": origin["east"] + st.east_m, "down": -2.0, "yaw": 0.0})
        t += st.duration_s
    samples, pos = [], np.array([origin["north"], origin["east"]])
    path = tmp_path / "bridge.mcap"
    with Recorder(path, metadata={"vehicle": "aliv3"}) as rec:
        for st in log_steps:
            start = pos.copy()
            for i in range(int((st["t_end"] - st["t_start"]) / 0.004)):
                tt = i * 0.004
                goal = np.array([st["north"], st["east"]])
                pos = goal + (start - goal) * math.exp(-tt / TAU)
                ts = st["t_start"] + tt
                roll = math.radians(3.0) * math.exp(-tt / TAU) if st["step"] == 2 else 0.0
                rec.write("/truth/state", ts, {"roll": roll, "pitch": 0.0, "yaw": 0.0,
                                               "x": pos[0] + 0.4, "y": pos[1], "z": -2.0})
                phi = 1500.0 + (200.0 if kill_at and ts >= kill_at else
                                120.0 * math.exp(-tt / TAU))
                rec.write("/actuators/pwm", ts, {"motor_us": [1600.0] * 4,
                                                 "servo_us": [phi, phi, 1500.0, 1500.0]})
                if i % 25 == 0:
                    samples.append([ts, pos[0], pos[1], -2.0 - 0.03 * math.sin(ts), roll,
                                    0.0, 0.0])
        rec.write("/actuators/pwm", t + 1.0, {"motor_us": [1000.0] * 4,
                                              "servo_us": [1500.0] * 4})
    events = {"killed": kill_at, "offboard_done": kill_at + 5.0} if kill_at else {}
    return path, {"mode": "companion", "origin": origin, "steps": log_steps,
                  "samples": samples, "events": events}


def test_step_figures_match_the_first_order_response(tmp_path):
    path, log = _flight(tmp_path)
    ff = flight_figures(path, log, load_vehicle("aliv3"))
    assert [s.distance_m for s in ff.steps] == pytest.approx([2.0, 2.0, 2.0, 2.0])
    for s in ff.steps:
        assert s.rise_time_s == pytest.approx(TAU * math.log(10), abs=0.1)
        assert s.settling_time_s == pytest.approx(TAU * math.log(2.0 / 0.2), abs=0.1)
        assert s.altitude_error_max_m == pytest.approx(0.03, abs=0.002)
    assert ff.steps[2].max_abs_roll_deg == pytest.approx(3.0, abs=0.01)
    assert ff.steps[0].servo_max_deflection_deg["phi2"] == pytest.approx(
        120 * 60 / 500, rel=1e-3)                       # Ks = 60 deg per 500 us
    assert ff.summary["max_abs_roll_deg"] == pytest.approx(3.0, abs=0.01)
    assert ff.summary["steps_not_settled"] == 0 and not ff.safety
    page = translation_page({"companion": ff})
    assert "max |roll| of the core" in page and "<table" in page


def test_a_step_that_never_settles_is_reported_so(tmp_path):
    path, log = _flight(tmp_path)
    log["steps"][1]["north"] += 0.5           # a target the vehicle never reaches
    ff = flight_figures(path, log, load_vehicle("aliv3"))
    assert ff.steps[1].settling_time_s is None and ff.summary["settling_time_max_s"] is None
    assert ff.summary["steps_not_settled"] == 1


def test_safety_figures_after_a_kill(tmp_path):
    kill = 10.0 + 21.0
    path, log = _flight(tmp_path, kill_at=kill)
    f = flight_figures(path, log, load_vehicle("aliv3")).safety
    assert f["event"] == "killed" and f["t_s"] == kill
    # killed 1 s into the y step: 2 e^(-1/tau) from the target, which it then reaches
    assert f["max_distance_m"] == pytest.approx(2.0 * math.exp(-1.0 / TAU), abs=0.01)
    assert f["max_tilt_deg"] == pytest.approx(3.0 * math.exp(-1.0 / TAU), abs=0.01)
    assert f["servo_us_at_event"][0] == f["servo_us_end_of_watch"][0] == pytest.approx(1700.0)
    assert f["servo_us_last"] == [1500.0] * 4               # disarmed: the trim
    assert f["servo_trim_after_s"] == pytest.approx(50.0 + 1.0 - kill, abs=0.01)


def test_the_level_translation_manoeuvre_is_2_m_steps_out_and_back():
    m = get_maneuver("level-translation")
    lateral = [s for s in m.translation if math.hypot(s.north_m, s.east_m) > 0]
    assert len(lateral) == 6
    assert all(math.hypot(s.north_m, s.east_m) == pytest.approx(2.0) for s in lateral)
    assert {s.yaw_deg for s in m.translation} == {0.0, 90.0}
    assert all(s.duration_s >= 8.0 for s in m.translation)


def test_the_companions_steps_are_placed_on_px4s_clock_when_the_clocks_drift(tmp_path):
    """The simulation runs 10 % slower than the companion's clock: its reference changes
    are found at the PX4 times its estimate matches the script's."""
    from sitl_bridge.translation_report import companion_steps
    from tiltquad_px4.companion.record import COMPANION_CHANNELS

    def sim_time(tc: float) -> float:           # PX4's clock from the companion's
        return 31.0 + 1.1 * (tc - 1.0)

    targets = [(1.0, 2.0), (11.0, 0.0), (21.0, 2.0)]     # companion time, north target
    def north(ts: float) -> float:              # the vehicle: first order to each target
        x = 0.0
        for tc, goal in targets:
            t0 = sim_time(tc)
            if ts < t0:
                break
            x = goal + (x - goal) * math.exp(-(min(ts, sim_time(tc + 10)) - t0) / TAU)
        return x

    path = tmp_path / "companion.mcap"
    with Recorder(path, metadata={"vehicle": "aliv3"}, extra_channels=COMPANION_CHANNELS) as rec:
        for i in range(1550):
            tc = i * 0.02
            rec.write("/companion/state", tc, {"state": 2 if tc >= 1.0 else 1, "armed": 1,
                                               "offboard": int(tc >= 1.0), "airborne": 1})
            rec.write("/estimate/state", tc, {"x": north(sim_time(tc)), "y": 0.0, "z": -2.0,
                                              "roll": 0.0, "pitch": 0.0, "yaw": 0.0})
            if tc >= 1.0:
                goal = [g for t, g in targets if t <= tc + 1e-9][-1]
                rec.write("/reference", tc, {"x": goal, "y": 0.0, "z": -2.0, "yaw": 0.0})
    ts = np.arange(31.0, 31.0 + 1.1 * 30.0, 0.05)
    samples = np.array([[t, north(t), 0.0, -2.0, 0, 0, 0] for t in ts])
    steps = companion_steps(path, 31.0, samples)
    assert [s["north"] for s in steps] == [2.0, 0.0, 2.0]
    for s, (tc, _) in zip(steps, targets):
        assert s["t_start"] == pytest.approx(sim_time(tc), abs=0.1)
