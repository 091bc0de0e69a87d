"""Log readers and analyses against values computed here directly from pyulog / pymavlink."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyulog import ULog

from tiltquad_px4.errors import UserError
from tiltquad_px4.logs import detect_format, load_log
from tiltquad_px4.logs.analysis import analyse

BIG = "px4ulogtests__14_19_29.ulg"          # PX4 v1.7.3, actuator_controls_0
NEW = "pyulog__sample_px4_events.ulg"       # PX4 v1.15, actuator_motors + torque setpoints
FW = "foxglove-mcap__test_ulog.ulg"         # PX4 v1.14.3, actuator_outputs instance 1 only
SMALL = "pyulog__sample_log_small.ulg"      # PX4 v1.11.2, outputs instances 0 and 1
TLOG = "uavlogviewer__vtol.tlog"


@pytest.fixture(scope="module")
def logs_dir(shared_dir):
    return shared_dir / "data" / "logs"


@pytest.fixture(scope="module")
def big(logs_dir):
    path = logs_dir / BIG
    return ULog(str(path)), load_log(path)


def _armed_mask(ulog: ULog, t_us: np.ndarray) -> np.ndarray:
    """Armed (arming_state == 2) at each time, each status sample holding until the next."""
    st = ulog.get_dataset("vehicle_status").data
    idx = np.searchsorted(st["timestamp"], t_us, side="right") - 1
    armed = np.zeros(t_us.shape, dtype=bool)
    ok = idx >= 0
    armed[ok] = st["arming_state"][idx[ok]] == 2
    return armed


def test_duration_matches_pyulog_for_every_ulog(logs_dir):
    for name in (BIG, NEW, FW, SMALL):
        u = ULog(str(logs_dir / name))
        log = load_log(logs_dir / name)
        assert log.format == "ulog"
        assert log.duration_s == pytest.approx((u.last_timestamp - u.start_timestamp) / 1e6,
                                               abs=1e-6), name


def test_pwm_mean_and_max_of_a_channel_match_pyulog(big):
    u, log = big
    ao = u.get_dataset("actuator_outputs", 0).data
    armed = _armed_mask(u, ao["timestamp"])
    v = ao["output[2]"][armed].astype(float)          # float32 in the log
    m = analyse(log).to_dict()
    a = m["actuators"][2]
    assert a["index"] == 2 and a["name"] == "out3" and a["channel"] == 3
    assert a["mean_us"] == pytest.approx(float(np.mean(v)), rel=1e-9)
    assert a["max_us"] == pytest.approx(float(np.max(v)), rel=1e-9)
    assert a["min_us"] == pytest.approx(float(np.min(v)), rel=1e-9)
    assert a["std_us"] == pytest.approx(float(np.std(v)), rel=1e-9)
    assert m["window"]["kind"] == "armed"


def test_roll_rmse_by_hand_matches(big):
    u, log = big
    att = u.get_dataset("vehicle_attitude").data
    sp = u.get_dataset("vehicle_attitude_setpoint").data
    w, x, y, z = (att[f"q[{i}]"].astype(float) for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    # setpoint held from each sample to the next (this log's q_d is valid)
    qd = np.column_stack([sp[f"q_d[{i}]"].astype(float) for i in range(4)])
    assert np.all(np.linalg.norm(qd, axis=1) > 0.5)
    roll_sp_all = np.arctan2(2 * (qd[:, 0] * qd[:, 1] + qd[:, 2] * qd[:, 3]),
                             1 - 2 * (qd[:, 1] ** 2 + qd[:, 2] ** 2))
    t = att["timestamp"]
    k = np.searchsorted(sp["timestamp"], t, side="right") - 1
    keep = (k >= 0) & _armed_mask(u, t) & (t <= sp["timestamp"][-1])
    err = roll_sp_all[k[keep]] - roll[keep]
    rmse = math.degrees(math.sqrt(np.mean(err ** 2)))
    m = analyse(log).to_dict()["attitude"]["roll"]
    assert m["samples"] == int(keep.sum())
    assert m["rmse_deg"] == pytest.approx(rmse, rel=1e-9)
    assert m["max_abs_error_deg"] == pytest.approx(math.degrees(np.max(np.abs(err))), rel=1e-9)
    assert set(m) >= {"rmse_deg", "max_abs_error_deg", "lag_s"}


def test_both_px4_generations_are_read(logs_dir, big):
    _, old = big
    assert old.signals["torque_setpoint"].source.startswith("actuator_controls_0")
    assert old.signals["thrust_setpoint"].source == "actuator_controls_0.control[3]"
    assert old.software.startswith("PX4 v1.7.3")
    new = load_log(logs_dir / NEW)
    u = ULog(str(logs_dir / NEW), ["vehicle_torque_setpoint", "actuator_motors"])
    tq = u.get_dataset("vehicle_torque_setpoint").data
    assert new.signals["torque_setpoint"].source == "vehicle_torque_setpoint.xyz"
    np.testing.assert_array_equal(new.signals["torque_setpoint"].values[:, 2], tq["xyz[2]"])
    assert new.signals["motors"].values.shape == (len(u.get_dataset("actuator_motors")
                                                      .data["timestamp"]), 4)
    assert new.software.startswith("PX4 v1.15.0")


def test_actuator_outputs_every_instance(logs_dir):
    fw = load_log(logs_dir / FW)                   # only instance 1 in this file
    assert {o.instance for o in fw.outputs} == {1}
    assert "servos" in fw.signals and fw.vehicle_type == "fixed-wing"
    small = load_log(logs_dir / SMALL)             # instances 0 and 1
    assert {o.instance for o in small.outputs} == {0, 1}
    u = ULog(str(logs_dir / SMALL), ["actuator_outputs"])
    ao1 = u.get_dataset("actuator_outputs", 1).data
    col = [o.index for o in small.outputs if o.instance == 1 and o.channel == 1][0]
    sig = small.signals["outputs"]
    np.testing.assert_allclose(
        sig.values[:, col],
        np.interp(sig.t, (ao1["timestamp"] - u.start_timestamp) / 1e6, ao1["output[0]"],
                  left=np.nan, right=np.nan))      # NaN outside that instance's samples


def test_segmentation_arming_and_modes(big):
    u, log = big
    st = u.get_dataset("vehicle_status").data
    seg = analyse(log).to_dict()["segments"]
    armed_from = (st["timestamp"][np.argmax(st["arming_state"] == 2)] - u.start_timestamp) / 1e6
    assert seg["armed"][0][0] == pytest.approx(armed_from)
    names = [md["mode"] for md in seg["modes"]]
    assert "AUTO_TAKEOFF" in names and "AUTO_RTL" in names     # nav_state 17 and 5


def test_parameters_and_messages(big):
    u, log = big
    assert log.parameters["SYS_AUTOSTART"] == u.initial_parameters["SYS_AUTOSTART"] == 4010
    assert len(log.messages) == len(u.logged_messages)
    assert not log.tiltquad


def test_tlog_against_pymavlink(logs_dir):
    from pymavlink import mavutil

    path = logs_dir / TLOG
    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    times, s1, att_n, hb = [], [], 0, []
    while (msg := mlog.recv_match()) is not None:
        if msg.get_type() == "BAD_DATA":
            continue
        times.append(msg._timestamp)
        if msg.get_type() == "SERVO_OUTPUT_RAW":
            s1.append((msg._timestamp, msg.servo3_raw))
        elif msg.get_type() == "ATTITUDE":
            att_n += 1
        elif msg.get_type() == "HEARTBEAT" and msg.type != 6:
            hb.append((msg._timestamp, bool(msg.base_mode & 128)))
    log = load_log(path)
    assert log.format == "tlog"
    assert log.duration_s == pytest.approx(max(times) - min(times), abs=1e-6)
    assert len(log.signals["attitude"]) == att_n
    # servo 3 over the armed time (each HEARTBEAT holds until the next)
    hb_t = np.array([h[0] for h in hb])
    hb_a = np.array([h[1] for h in hb])
    st = np.array([s[0] for s in s1])
    k = np.searchsorted(hb_t, st, side="right") - 1
    armed = (k >= 0) & hb_a[np.maximum(k, 0)]
    v = np.array([s[1] for s in s1], dtype=float)[armed]
    a = [x for x in analyse(log).to_dict()["actuators"] if x["channel"] == 3][0]
    assert a["mean_us"] == pytest.approx(v.mean(), rel=1e-9)
    assert a["max_us"] == pytest.approx(v.max(), rel=1e-9)
    assert a["limits_us"] == [1000.0, 2000.0] or a["limits_source"] != "SERVO3_MIN/MAX"


def test_foreign_mcap_gives_its_inventory(logs_dir):
    log = load_log(logs_dir / "rosbag2__talker.mcap")
    counts = {t.name: t.count for t in log.topics}
    assert counts == {"/rosout": 10, "/topic": 10}
    assert log.duration_s == pytest.approx(4.531, abs=1e-3)
    assert not log.signals


def test_not_a_log_and_empty_files(tmp_path):
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="empty.ulg: empty file"):
        load_log(empty)
    text = tmp_path / "notes.ulg"
    text.write_text("these are not flight data\n")
    with pytest.raises(UserError, match="notes.ulg: not a flight log"):
        detect_format(text)
    with pytest.raises(UserError, match="cannot open"):
        load_log(tmp_path / "absent.tlog")
