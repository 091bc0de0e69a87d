"""Our MCAP recordings through the log tools: same metrics as the ULog they were made from,
step responses of a simulated-style run, export round trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader

from tiltquad_px4.cli import main
from tiltquad_px4.logs import load_log
from tiltquad_px4.logs.analysis import analyse
from tiltquad_px4.recording import Recorder

NEW = "pyulog__sample_px4_events.ulg"
SHIFT = 1.0     # recordings start at t >= 0; the ULog has samples slightly before its origin


@pytest.fixture(scope="module")
def ulog(shared_dir):
    log = load_log(shared_dir / "data" / "logs" / NEW)
    return log, analyse(log)


def test_ulog_and_our_mcap_give_the_same_metrics(tmp_path, ulog):
    log, an = ulog
    (a, b), = an.window.intervals             # one armed interval in this log

    def inside(t):
        return (t >= a) & (t <= b)

    path = tmp_path / "from_ulog.mcap"
    att, sp = log.signals["attitude"], log.signals["attitude_setpoint"]
    rates = log.signals["rates"]
    out = log.signals["outputs"]
    with Recorder(path, metadata={"vehicle": "quad", "source": NEW}) as rec:
        for t, (r, p, y) in zip(att.t, att.values, strict=True):
            if inside(t):
                rec.write("/estimate/state", t + SHIFT, {"roll": r, "pitch": p, "yaw": y})
        for t, (p, q, r) in zip(rates.t, rates.values, strict=True):
            if inside(t):
                rec.write("/estimate/state", t + SHIFT, {"p": p, "q": q, "r": r})
        for t, (r, p, y) in zip(sp.t, sp.values, strict=True):
            rec.write("/reference", t + SHIFT, {"roll": r, "pitch": p, "yaw": y})
        for t, v in zip(out.t, out.values, strict=True):
            if inside(t):
                rec.write("/actuators/pwm", t + SHIFT, {"motor_us": v[:4], "servo_us": []})
    mlog = load_log(path)
    assert mlog.format == "mcap" and mlog.integrity.ok
    mm = analyse(mlog).to_dict()
    mu = an.to_dict()
    assert mm["window"]["kind"] == "all"
    for ax in ("roll", "pitch", "yaw"):
        for k in ("rmse_deg", "max_abs_error_deg", "mean_abs_error_deg", "lag_s", "samples"):
            assert mm["attitude"][ax][k] == pytest.approx(mu["attitude"][ax][k], rel=1e-9,
                                                         abs=1e-12), (ax, k)
    for i in range(4):
        for k in ("min_us", "mean_us", "max_us", "std_us"):
            assert mm["actuators"][i][k] == pytest.approx(mu["actuators"][i][k], rel=1e-12)
    assert mm["actuators"][0]["name"] == "motor1"


def test_steps_of_a_simulated_run_are_measured(tmp_path):
    """A recording like the simulator's: roll step 0 -> 10 deg at 2 s with a first-order
    response (tau 0.25 s) and a yaw step 170 -> -170 deg across the wrap at 8 s."""
    tau = 0.25
    path = tmp_path / "sim.mcap"
    with Recorder(path, metadata={"vehicle": "aliv3", "scenario": "attitude-steps"}) as rec:
        for i in range(14000):
            t = i * 0.001
            ref_roll = math.radians(10) if t >= 2 else 0.0
            roll = math.radians(10) * (1 - math.exp(-(t - 2) / tau)) if t >= 2 else 0.0
            yaw_deg = 170 + (20 * (1 - math.exp(-(t - 8) / tau)) if t >= 8 else 0.0)
            yaw = math.radians((yaw_deg + 180) % 360 - 180)
            rec.write("/truth/state", t, {"roll": roll, "pitch": 0.0, "yaw": yaw})
            if i % 10 == 0:
                rec.write("/reference", t, {"roll": ref_roll, "pitch": 0.0,
                                            "yaw": math.radians(-170 if t >= 8 else 170)})
                rec.write("/actuators/pwm", t, {"motor_us": [1619.0] * 4,
                                                "servo_us": [1500.0] * 4})
    out = tmp_path / "rep"
    assert main(["log", "report", str(path), "--out", str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    steps = {s["signal"]: s for s in m["steps"]}
    assert set(steps) == {"roll", "yaw"}
    r = steps["roll"]
    assert r["t_step_s"] == pytest.approx(2.0) and r["reference"] == pytest.approx(10.0)
    assert r["rise_time_s"] == pytest.approx(tau * math.log(9), rel=0.01)
    assert r["settling_time_s"] == pytest.approx(tau * math.log(50), rel=0.01)
    assert r["overshoot_pct"] == pytest.approx(0.0, abs=0.1)
    y = steps["yaw"]
    assert y["reference"] == pytest.approx(-170.0)
    assert y["rise_time_s"] == pytest.approx(tau * math.log(9), rel=0.01)
    assert [a["name"] for a in m["actuators"]] == ["motor1", "motor2", "motor3", "motor4",
                                                   "phi2", "phi4", "theta2", "theta4"]


def test_export_to_mcap_round_trip(tmp_path, shared_dir, ulog, capsys):
    src = shared_dir / "data" / "logs" / NEW
    dst = tmp_path / "events.mcap"
    assert main(["log", "export", str(src), "--to", "mcap", "--out", str(dst)]) == 0
    with open(dst, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        schemas = summary.schemas
    assert "/ulog/vehicle_attitude" in topics and "/log/attitude" in topics
    ch = topics["/ulog/vehicle_attitude"]
    assert schemas[ch.schema_id].encoding == "jsonschema" and ch.message_encoding == "json"
    counts = summary.statistics.channel_message_counts
    from pyulog import ULog

    u = ULog(str(src), ["vehicle_attitude"])
    assert counts[ch.id] == len(u.get_dataset("vehicle_attitude").data["timestamp"])
    # the exported file reports like the original
    _, an = ulog
    m2 = analyse(load_log(dst)).to_dict()
    for ax in ("roll", "pitch", "yaw"):
        assert m2["attitude"][ax]["rmse_deg"] == pytest.approx(
            an.to_dict()["attitude"][ax]["rmse_deg"], rel=1e-9)
    assert [a["mean_us"] for a in m2["actuators"]] == pytest.approx(
        [a["mean_us"] for a in an.to_dict()["actuators"]], rel=1e-12)
    assert m2["duration_s"] == pytest.approx(an.to_dict()["duration_s"])


def test_export_to_csv(tmp_path, shared_dir, ulog):
    """CSV and MCAP exports share one time origin: this log's vehicle_status has a sample
    0.22 s before the log's start, so both count from that sample."""
    log, _ = ulog
    src = shared_dir / "data" / "logs" / NEW
    out = tmp_path / "csv"
    assert main(["log", "export", str(src), "--to", "csv", "--out", str(out)]) == 0
    rows = (out / "outputs.csv").read_text().splitlines()
    assert rows[0].startswith("t_s,out1 [us]")
    assert len(rows) - 1 == len(log.signals["outputs"])
    t, first = rows[1].split(",")[:2]
    earliest = min(float(s.t[0]) for s in log.signals.values() if len(s))
    assert earliest == pytest.approx(-0.22)
    assert float(t) == pytest.approx(log.signals["outputs"].t[0] - earliest, abs=1e-9)
    assert float(first) == log.signals["outputs"].values[0, 0]
    assert np.isfinite(float(rows[-1].split(",")[1]))
    mcap = tmp_path / "x.mcap"
    assert main(["log", "export", str(src), "--to", "mcap", "--out", str(mcap)]) == 0
    with open(mcap, "rb") as f:
        first_ns = next(m.log_time for _, c, m in make_reader(f).iter_messages()
                        if c.topic == "/log/outputs")
    assert first_ns / 1e9 == pytest.approx(float(t), abs=1e-9)
    armed = (out / "armed.csv").read_text().splitlines()[1].split(",")[0]
    assert float(armed) == 0.0                   # the earliest sample is the origin


def test_estimation_error_and_lockstep_of_a_bridge_style_recording(tmp_path):
    path = tmp_path / "bridge.mcap"
    with Recorder(path, metadata={"vehicle": "aliv3", "run": "hil"}) as rec:
        for i in range(2000):
            t = i * 0.004
            rec.write("/truth/state", t, {"roll": 0.1, "pitch": 0.0, "yaw": 3.1})
            rec.write("/estimate/state", t, {"roll": 0.1 + (0.01 if i % 2 else -0.01),
                                             "pitch": 0.0, "yaw": -3.1})
            rec.write("/bridge/lockstep", t, {"step": i + 1, "sim_time_us": int(t * 1e6),
                                              "wall_wait_s": 0.001 * (i % 3),
                                              "replies": max(i - 249, 0)})  # count so far
    m = analyse(load_log(path)).to_dict()
    est = m["estimation"]
    assert est["roll"]["rmse_deg"] == pytest.approx(math.degrees(0.01), rel=1e-6)
    # 3.1 vs -3.1 rad are 0.083 rad apart across the wrap, not 6.2
    assert est["yaw"]["max_abs_deg"] == pytest.approx(math.degrees(2 * math.pi - 6.2), rel=1e-6)
    ls = m["lockstep"]
    assert ls["steps"] == 2000 and ls["replies"] == 1750     # PX4 silent the first second
    assert ls["wall_wait_max_s"] == pytest.approx(0.002)
    assert ls["sim_time_s"] == pytest.approx(7.996)


def test_position_estimate_error_is_measured_from_the_aligned_origins(tmp_path):
    """Estimate and truth with different origins (as PX4's EKF and the simulator's reference):
    the offset over the window's first 0.5 s is removed and reported; what builds up after
    it (here a height estimate running 0.12 m high from t = 2 s) is the error."""
    path = tmp_path / "sim.mcap"
    offset = np.array([0.3, -0.2, 0.05])
    with Recorder(path) as rec:
        for i in range(1000):                          # 4 s at 250 Hz
            t = i * 0.004
            truth = np.array([0.5 * t, 0.0, -min(t, 2.0)])
            drift = np.array([0.0, 0.0, -0.12 if t >= 2.0 else 0.0])
            est = truth + offset + drift
            rec.write("/truth/state", t, dict(zip(("x", "y", "z"), truth.tolist()),
                                              roll=0.0, pitch=0.0, yaw=0.0))
            rec.write("/estimate/state", t, dict(zip(("x", "y", "z"), est.tolist()),
                                                 roll=0.0, pitch=0.0, yaw=0.0))
    m = analyse(load_log(path)).to_dict()
    pos = m["position_estimation"]
    for k, ax in enumerate("xyz"):
        assert pos[ax]["offset_m"] == pytest.approx(offset[k], abs=1e-9)
    assert pos["x"]["max_abs_m"] < 1e-9 and pos["y"]["max_abs_m"] < 1e-9
    assert pos["z"]["max_abs_m"] == pytest.approx(0.12, abs=1e-9)
    assert pos["z"]["rmse_m"] == pytest.approx(0.12 * math.sqrt(0.5), rel=0.01)  # half the time
    # the truth alone (a simulator run without estimate) has nothing to compare
    alone = tmp_path / "truth.mcap"
    with Recorder(alone) as rec:
        rec.write("/truth/state", 0.0, {"x": 0.0, "y": 0.0, "z": 0.0})
    assert analyse(load_log(alone)).to_dict()["position_estimation"] == {}


def test_log_report_of_a_simulator_run_matches_its_own_metrics(tmp_path):
    """The simulator's metrics.json and `log report --attitude truth` of its run.mcap use the
    one metric code path: the same step responses."""
    from tiltquad_px4.model.vehicle import load_vehicle
    from tiltquad_px4.sim.run import run_to_folder
    from tiltquad_px4.sim.scenarios import load_scenario

    sim = run_to_folder(load_vehicle("aliv3"), load_scenario("attitude-steps"), tmp_path / "sim",
                        plots=False, progress=False)
    out = tmp_path / "rep"
    assert main(["log", "report", str(tmp_path / "sim" / "run.mcap"), "--out", str(out),
                 "--no-plots", "--attitude", "truth"]) == 0
    ours = json.loads((out / "metrics.json").read_text())["steps"]
    theirs = sim["steps"]
    assert [(s["signal"], s["t_step_s"]) for s in ours] == \
        [(s["signal"], pytest.approx(s["t_step_s"])) for s in theirs]
    for a, b in zip(ours, theirs, strict=True):
        assert a["reference"] == pytest.approx(b["reference"], abs=1e-9)
        assert a["rise_time_s"] == pytest.approx(b["rise_time_s"], rel=1e-9)
        assert a["overshoot_pct"] == pytest.approx(b["overshoot_pct"], rel=1e-6, abs=1e-9)


def test_vibration_spectrum_of_a_known_sine(tmp_path):
    """Gyro x: 0.2 rad/s at 25 Hz sampled at 250 Hz: the peak and the RMS (A / sqrt 2)."""
    path = tmp_path / "vib.mcap"
    with Recorder(path, metadata={"vehicle": "aliv3"}) as rec:
        for i in range(2500):
            t = i / 250.0
            rec.write("/sensors/imu", t, {"gyro": [0.2 * math.sin(2 * math.pi * 25 * t), 0, 0],
                                          "accel": [0, 0, -9.81]})
    vib = analyse(load_log(path)).to_dict()["vibration"]["gyro"]
    assert vib["sample_rate_hz"] == pytest.approx(250.0)
    assert vib["axes"]["x"]["peak_hz"] == pytest.approx(25.0, abs=0.5)
    assert vib["axes"]["x"]["rms"] == pytest.approx(0.2 / math.sqrt(2), rel=0.03)
    assert vib["axes"]["y"]["rms"] == pytest.approx(0.0, abs=1e-9)


def test_saturation_imbalance_and_axis_actuators(tmp_path):
    """Known PWM: motor1 at the upper limit a quarter of the time, motor3 50 us below motor1
    on average, phi2 following the roll rate, theta4 the yaw rate."""
    rng = np.random.default_rng(5)
    path = tmp_path / "act.mcap"
    n = 4000
    with Recorder(path, metadata={"vehicle": "aliv3"}) as rec:
        for i in range(n):
            t = i * 0.005
            p, r = math.sin(1.3 * t), math.cos(0.7 * t + 0.4)
            m1 = 2000.0 if i % 4 == 0 else 1600.0 + rng.normal(0, 5)
            rec.write("/estimate/state", t, {"roll": 0.0, "pitch": 0.0, "yaw": 0.0,
                                             "p": p, "q": 0.0, "r": r})
            rec.write("/actuators/pwm", t, {
                "motor_us": [m1, 1650.0, m1 - 50.0, 1650.0],
                "servo_us": [1500 + 200 * p, 1500.0 + rng.normal(0, 1), 1500.0,
                             1500 - 150 * r]})
    m = analyse(load_log(path)).to_dict()
    acts = {a["name"]: a for a in m["actuators"]}
    assert acts["motor1"]["upper_fraction"] == pytest.approx(0.25)
    assert acts["motor1"]["saturation_fraction"] == pytest.approx(0.25)
    assert acts["motor2"]["saturation_fraction"] == 0.0
    assert acts["motor1"]["limits_us"] == [1000.0, 2000.0]
    imb = {tuple(d["pair"]): d for d in m["imbalance"]}
    assert imb[("motor1", "motor3")]["mean_difference_us"] == pytest.approx(50.0)
    carriers = {ax: [r["name"] for r in rows] for ax, rows in m["axis_actuators"].items()}
    assert carriers["roll"][0] == "phi2"
    assert carriers["yaw"][0] == "theta4"
    assert m["correlations"]["phi2"]["roll_rate"] == pytest.approx(1.0, abs=1e-9)
    assert m["correlations"]["theta4"]["yaw_rate"] == pytest.approx(-1.0, abs=1e-9)
