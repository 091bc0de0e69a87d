"""The analysis rules on logs built here from the real shared logs: the window is the log's own
span, readable data after a damaged region is analysed, exports keep the analysis, saturation
is time in the air at the log's own limits, the actuators carrying each axis follow their
motion, tracking without the settling after set-point steps."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from tests.test_logs_integrity import _data_of, _messages, _subscriptions
from tiltquad_px4.logs import load_log
from tiltquad_px4.logs.analysis import analyse
from tiltquad_px4.logs.export import export_mcap
from tiltquad_px4.recording import Recorder

NEW = "pyulog__sample_px4_events.ulg"       # PX4 v1.15 SITL quad
V614 = "foxglove-mcap__test_ulog.ulg"       # PX4 v1.14 on a Pixhawk 6C
OLD = "px4ulogtests__14_19_29.ulg"          # PX4 v1.7 SITL quad, 6 outputs
SMALL = "pyulog__sample_log_small.ulg"      # PX4 v1.11 standard VTOL


def _logs(shared_dir: Path) -> Path:
    return shared_dir / "data" / "logs"


def _rebuild(raw: bytes, drop: set[int], retime: dict[int, int]) -> bytes:
    """The ULog with the messages at offsets ``drop`` left out and the timestamps of the data
    messages at offsets ``retime`` replaced."""
    out = bytearray(raw[:16])
    for pos, size, _typ in _messages(raw):
        if pos in drop:
            continue
        msg = bytearray(raw[pos:pos + 3 + size])
        if pos in retime:
            struct.pack_into("<Q", msg, 5, retime[pos])
        out += msg
    return bytes(out)


def test_a_stray_sample_before_the_start_does_not_stretch_the_window(tmp_path, shared_dir):
    """No arming state (vehicle_status left out) and one land-detector sample 5 s before the
    log's start: the window is the log's own, 0 to its last timestamp."""
    raw = (_logs(shared_dir) / NEW).read_bytes()
    subs = _subscriptions(raw)
    status = {pos for pos, _ in _data_of(raw, subs["vehicle_status"])}
    t0 = ULog(str(_logs(shared_dir) / NEW), ["vehicle_attitude"]).start_timestamp
    first_ld = _data_of(raw, subs["vehicle_land_detected"])[0][0]
    path = tmp_path / "stray.ulg"
    path.write_bytes(_rebuild(raw, status, {first_ld: t0 - 5_000_000}))
    log = load_log(path)
    assert float(log.signals["in_air"].t[0]) == pytest.approx(-5.0)
    u = ULog(str(path))
    duration = (u.last_timestamp - u.start_timestamp) / 1e6
    an = analyse(log)
    assert an.window.kind == "all"
    assert an.window.intervals == [(0.0, pytest.approx(duration))]
    assert an.window.duration_s == pytest.approx(duration)


def test_data_after_a_damaged_region_is_analysed(tmp_path, shared_dir):
    """300 bytes of garbage in the middle: the walk resumes at the next intact message (the
    original's framing says where), the gap is named in the integrity and left out of the
    window, and the flight after it is still analysed."""
    raw = (_logs(shared_dir) / NEW).read_bytes()
    mid = len(raw) // 2
    buf = bytearray(raw)
    buf[mid:mid + 300] = b"\xff" * 300
    path = tmp_path / "garbage.ulg"
    path.write_bytes(bytes(buf))
    resume = min(pos for pos, _, _ in _messages(raw) if pos >= mid + 300)
    t0 = ULog(str(_logs(shared_dir) / NEW), ["vehicle_attitude"]).start_timestamp
    t_resume = (struct.unpack_from("<Q", raw, resume + 5)[0] - t0) / 1e6
    log = load_log(path)
    integ = log.integrity
    assert integ.corrupt and math.isnan(integ.good_until_s)
    note = next(n for n in integ.notes if "resumes" in n)
    assert f"resumes at byte {resume}, {t_resume:.3f} s" in note
    (a, b), = integ.gaps
    assert b == pytest.approx(t_resume) and a < b
    assert integ.to_dict()["gaps"] == [[a, b]]
    att = log.signals["attitude"].t
    assert np.sum(att > b) > 100 and np.sum(att < a) > 100      # both sides read
    an = analyse(log)
    assert all(not (lo < b and hi > a) for lo, hi in an.window.intervals)
    assert an.window.intervals[-1][1] == pytest.approx(an.segments.armed[-1][1])
    assert an.attitude["roll"].samples > 0


@pytest.mark.parametrize("name", [NEW, V614, OLD, SMALL, "mavlink_log__tlog_data_0.tlog",
                                  "uavlogviewer__vtol.tlog"])
def test_the_export_of_a_log_is_analysed_as_the_original(tmp_path, shared_dir, name):
    """Saturation, limits, imbalance, modes and every other metric of the MCAP export equal
    the original's (only the file and its format differ)."""
    log = load_log(_logs(shared_dir) / name)
    original = analyse(log).to_dict()
    out = tmp_path / "export.mcap"
    export_mcap(log, out)
    exported = analyse(load_log(out)).to_dict()
    assert exported["format"] == "mcap"
    for d in (original, exported):
        del d["file"], d["format"]
    assert _same(original, exported), name


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)
    return a == b


def test_the_export_carries_the_logs_own_limits_and_mode_names(tmp_path, shared_dir):
    """The v1.14 log's PWM_AUX_MINn/MAXn (not the model vehicle's) and PX4's nav_state names
    survive the export."""
    log = load_log(_logs(shared_dir) / V614)
    out = tmp_path / "export.mcap"
    export_mcap(log, out)
    m = analyse(load_log(out)).to_dict()
    params = ULog(str(_logs(shared_dir) / V614)).initial_parameters
    lims = {a["name"]: tuple(a["limits_us"]) for a in m["actuators"]}
    assert lims["out1"] == (params["PWM_AUX_MIN1"], params["PWM_AUX_MAX1"]) == (1150, 2150)
    assert lims["out4"] == (params["PWM_AUX_MIN4"], params["PWM_AUX_MAX4"])
    modes = {s["mode"] for s in m["segments"]["modes"]}
    assert modes and all(not x.startswith("mode ") for x in modes)


def test_a_cut_foreign_mcap_gives_the_time_its_good_data_ends(tmp_path, shared_dir):
    """A ROS 2 bag (CDR, not decoded) cut short: the time of the last message read, never
    "nan s"."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    raw = (_logs(shared_dir) / "rosbag2__topics_and_services.mcap").read_bytes()
    for frac in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(raw[:int(len(raw) * frac)])
        times: list[int] = []
        with open(cut, "rb") as f:
            try:
                for r in StreamReader(f, emit_chunks=True).records:
                    inner = breakup_chunk(r) if type(r).__name__ == "Chunk" else [r]
                    times += [x.log_time for x in inner if isinstance(x, Message)]
            except Exception:           # the cut tail
                pass
        if not times:
            continue
        log = load_log(cut)
        expect = (max(times) - min(times)) / 1e9
        assert log.integrity.truncated
        note = next(n for n in log.integrity.notes if "good data ends" in n)
        assert "nan" not in note and f"good data ends at {expect:.3f} s" in note
        assert log.integrity.good_until_s == pytest.approx(expect)


def test_saturation_is_time_in_the_air_at_the_logs_own_limits(shared_dir):
    """PX4 v1.15 SITL: the motors sit at pwm_out_sim's 1000 us minimum armed on the ground, so
    only the in-air samples count, and none of them is at 1000 or 2000 us (pyulog's own read
    of actuator_outputs and vehicle_land_detected)."""
    u = ULog(str(_logs(shared_dir) / NEW), ["actuator_outputs", "vehicle_land_detected",
                                            "vehicle_status"])
    ao = u.get_dataset("actuator_outputs").data
    ld = u.get_dataset("vehicle_land_detected").data
    st = u.get_dataset("vehicle_status").data
    t_ao = ao["timestamp"]
    airborne = ld["timestamp"][ld["landed"] == 0]
    landed_again = ld["timestamp"][(ld["landed"] == 1) & (ld["timestamp"] > airborne[0])]
    armed_end = st["timestamp"][(st["arming_state"] != 2) & (st["timestamp"] > airborne[0])]
    t_end = min(landed_again[0], armed_end[0]) if armed_end.size else landed_again[0]
    in_air = (t_ao >= airborne[0]) & (t_ao <= t_end)
    assert np.any(ao["output[0]"][~in_air] <= 1000.5)          # idle on the ground
    m = analyse(load_log(_logs(shared_dir) / NEW)).to_dict()
    for k, a in enumerate(m["actuators"][:4]):
        v = ao[f"output[{k}]"][in_air]
        assert a["limits_us"] == [1000.0, 2000.0]
        assert a["limits_source"] == "PX4 SITL pwm_out_sim range"
        assert a["saturation_samples"] == int(in_air.sum())
        assert a["saturation_fraction"] == pytest.approx(
            float(np.mean((v <= 1001.0) | (v >= 1999.0))))
        assert a["saturation_fraction"] == 0.0


def test_an_output_parked_at_its_disarmed_value_is_not_saturated(shared_dir):
    """v1.14 on a Pixhawk: AUX4 sits at its PWM_AUX_DIS4 (1000 us) in the air, below its
    PWM_AUX_MIN4 (1100 us): not driven, so not saturated; a VTOL's pusher parked at PWM_MIN
    through the hover likewise."""
    m = analyse(load_log(_logs(shared_dir) / V614)).to_dict()
    out4 = next(a for a in m["actuators"] if a["name"] == "out4")
    assert out4["limits_us"] == [1100.0, 1900.0] and out4["min_us"] == 1000.0
    assert out4["saturation_fraction"] in (None, 0.0)
    small = analyse(load_log(_logs(shared_dir) / SMALL)).to_dict()
    pusher = next(a for a in small["actuators"] if a["name"] == "out0.3")
    assert pusher["min_us"] == pusher["max_us"] == 950.0 == pusher["limits_us"][0]
    assert pusher["saturation_fraction"] == 0.0


def test_outputs_that_did_not_move_are_unused_and_carry_no_axis(shared_dir):
    """PX4 v1.7 SITL quad: outputs 5 and 6 hold 1500 us all flight (pyulog's read)."""
    u = ULog(str(_logs(shared_dir) / OLD), ["actuator_outputs"])
    ao = u.get_dataset("actuator_outputs").data
    still = {f"out{k + 1}" for k in range(6) if np.ptp(ao[f"output[{k}]"]) == 0}
    assert still == {"out5", "out6"}
    m = analyse(load_log(_logs(shared_dir) / OLD)).to_dict()
    assert set(m["unused_actuators"]) == still
    carried = {r["name"] for rows in m["axis_actuators"].values() for r in rows}
    assert not carried & still


def test_axis_carriers_agree_with_the_logs_effectiveness(shared_dir):
    """PX4 v1.15 quad: every motor found carrying roll or pitch moves the way the log's own
    rotor geometry says (CA_ROTORn_PX/PY: roll -CT*PY, pitch CT*PX for a rotor thrusting
    along -z), and roll is carried at all (thrust's share removed)."""
    log = load_log(_logs(shared_dir) / NEW)
    p = log.parameters
    m = analyse(log).to_dict()
    assert m["axis_actuators"]["roll"] and m["axis_actuators"]["pitch"]
    for ax, arm in (("roll", "PY"), ("pitch", "PX")):
        for row in m["axis_actuators"][ax]:
            n = int(row["name"][3:])
            k = p[f"PWM_MAIN_FUNC{n}"] - 101         # output function Motor k+1 = rotor k
            eff = p[f"CA_ROTOR{k}_CT"] * p[f"CA_ROTOR{k}_{arm}"] * (-1 if ax == "roll" else 1)
            assert row["effectiveness"] == pytest.approx(eff)
            assert np.sign(row["correlation"]) == np.sign(eff), (ax, row)
    assert set(m["axis_effectiveness"]) == {"out1", "out2", "out3", "out4"}


def test_tracking_without_the_settling_after_steps(tmp_path):
    """A recording whose yaw set-point jumps 90 deg twice and whose estimate follows with a
    0.5 s first-order lag: the plain RMSE is dominated by the jumps, the settled RMSE is the
    1 deg offset left, and each step ends 1 deg short."""

    path = tmp_path / "yaw.mcap"
    dt, tau = 0.01, 0.5
    y = 0.0
    with Recorder(path, metadata={"vehicle": "aliv3"}) as rec:
        for i in range(2000):
            t = i * dt
            sp = math.radians(90.0) if 5.0 <= t < 12.0 else 0.0
            y += (sp - y) * dt / tau
            rec.write("/reference", t, {"roll": 0.0, "pitch": 0.0, "yaw": sp})
            rec.write("/estimate/state", t, {"roll": 0.0, "pitch": 0.0,
                                             "yaw": y - math.radians(1.0)})
    m = analyse(load_log(path)).to_dict()
    yaw = m["attitude"]["yaw"]
    assert yaw["rmse_deg"] > 10.0
    assert yaw["rmse_settled_deg"] == pytest.approx(1.0, abs=0.05)
    assert yaw["samples_settled"] < yaw["samples"]
    steps = [s for s in m["steps"] if s["signal"] == "yaw"]
    assert [round(s["t_step_s"]) for s in steps] == [5, 12]
    for s in steps:
        assert s["end_error"] == pytest.approx(1.0, abs=0.05)


def _bridge_like_recording(path, heights, motor_us) -> None:
    """A recording as the bridge writes it: the plant's truth (ground at z = 0) and PWM."""
    with Recorder(path, metadata={"vehicle": "aliv3"}) as rec:
        for i, (h, us) in enumerate(zip(heights, motor_us)):
            t = i * 0.01
            rec.write("/truth/state", t, {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "x": 0.0,
                                          "y": 0.0, "z": -h})
            rec.write("/actuators/pwm", t, {"motor_us": [us] * 4, "servo_us": [1500.0] * 4})


def test_recording_saturation_counts_the_air_only(tmp_path):
    """On the ground the motors idle at their minimum (PX4 disarmed or landed): not saturation;
    the same minimum in the air is (the plant's ground is z = 0, in air above 5 cm)."""
    n = 1000
    ground_then_air = np.r_[np.zeros(n // 2), np.full(n // 2, 2.0)]
    idle_on_ground = np.r_[np.full(n // 2, 1000.0), np.full(n // 2, 1600.0)]
    _bridge_like_recording(tmp_path / "a.mcap", ground_then_air, idle_on_ground)
    motors = [a for a in analyse(load_log(tmp_path / "a.mcap")).to_dict()["actuators"]
              if a["name"].startswith("motor")]
    assert motors and all(a["saturation_fraction"] == 0.0 for a in motors)
    assert all(a["saturation_samples"] == n // 2 for a in motors)
    # a quarter of the flight at the lower limit in the air: a quarter saturated
    in_air = np.full(n, 2.0)
    low_in_air = np.r_[np.full(n // 4, 1000.0), np.full(3 * n // 4, 1600.0)]
    _bridge_like_recording(tmp_path / "b.mcap", in_air, low_in_air)
    motors = [a for a in analyse(load_log(tmp_path / "b.mcap")).to_dict()["actuators"]
              if a["name"].startswith("motor")]
    assert all(a["saturation_fraction"] == pytest.approx(0.25, abs=0.01) for a in motors)
