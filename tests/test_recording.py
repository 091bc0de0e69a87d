"""The MCAP recording format: round trip, schemas, validation, crash survival."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from tiltquad_px4.errors import UserError
from tiltquad_px4.recording import CHANNELS, Recorder, read_recording

REPO = Path(__file__).resolve().parents[1]


def _write_run(path: Path, n: int = 200) -> np.ndarray:
    t = np.arange(n) * 0.001
    with Recorder(path, metadata={"vehicle": "aliv3", "seed": 3}) as rec:
        for i, ti in enumerate(t):
            rec.write("/truth/state", ti, {"roll": np.sin(ti), "pitch": 0.1, "yaw": -0.2,
                                           "x": 1.0, "y": 2.0, "z": -3.0, "vx": 0.0,
                                           "vy": 0.0, "vz": 0.0, "p": i, "q": 0.0, "r": 0.0})
            if i % 10 == 0:
                rec.write("/actuators/pwm", ti, {"motor_us": [1500 + i, 1600, 1700, 1800],
                                                 "servo_us": np.array([1500.0] * 4)})
                rec.write("/reference", ti, {"roll": 0.2})
    return t


def test_round_trip_values_times_and_metadata(tmp_path):
    path = tmp_path / "run.mcap"
    t = _write_run(path)
    data = read_recording(path)
    assert data.closed and data.problems == []
    assert data.metadata["vehicle"] == "aliv3" and data.metadata["seed"] == "3"
    st = data["/truth/state"]
    np.testing.assert_allclose(st["t"], t, atol=1e-12)
    np.testing.assert_allclose(st["roll"], np.sin(t))
    np.testing.assert_array_equal(st["p"], np.arange(len(t)))
    pwm = data["/actuators/pwm"]
    assert pwm["motor_us"].shape == (20, 4) and pwm["servo_us"].shape == (20, 4)
    np.testing.assert_array_equal(pwm["motor_us"][:, 0], 1500 + np.arange(0, 200, 10))
    assert set(data["/reference"]) == {"t", "roll"}


def test_log_time_is_simulated_ns_and_schemas_are_jsonschema(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path) as rec:
        rec.write("/sensors/imu", 1.2345678901, {"accel": [0, 0, -9.81], "gyro": [0, 0, 0]})
        rec.write("/sensors/baro", 2.0, {"pressure_pa": 101325.0, "temperature_c": 15.0})
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        summary = reader.get_summary()
    schema, channel, message = msgs[0]
    assert message.log_time == message.publish_time == 1234567890
    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    js = json.loads(schema.data)
    assert js["properties"]["accel"]["type"] == "array"
    assert json.loads(message.data) == {"accel": [0.0, 0.0, -9.81], "gyro": [0.0, 0.0, 0.0]}
    assert summary.statistics.message_count == 2


def test_every_channel_has_the_documented_fields():
    assert set(CHANNELS["/truth/state"].fields) == {
        "roll", "pitch", "yaw", "x", "y", "z", "vx", "vy", "vz", "p", "q", "r"}
    assert set(CHANNELS["/sensors/gps"].fields) == {
        "lat_deg", "lon_deg", "alt_m", "vn", "ve", "vd", "fix_type"}
    assert set(CHANNELS["/bridge/lockstep"].fields) == {
        "step", "sim_time_us", "wall_wait_s", "replies"}
    assert CHANNELS["/px4/actuator_controls"].fields["controls"].size == 16


def test_nan_is_written_as_null_and_read_back_as_nan(tmp_path):
    path = tmp_path / "nan.mcap"
    with Recorder(path) as rec:
        rec.write("/reference", 0.0, {"roll": float("nan"), "pitch": 0.5})
        rec.write("/sensors/mag", 0.0, {"field": [0.2, np.nan, 0.4]})
    with open(path, "rb") as f:
        raw = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
    assert raw[0] == {"roll": None, "pitch": 0.5}
    assert raw[1] == {"field": [0.2, None, 0.4]}
    data = read_recording(path)
    assert np.isnan(data["/reference"]["roll"][0]) and data["/reference"]["pitch"][0] == 0.5
    assert np.isnan(data["/sensors/mag"]["field"][0, 1])


def test_infinities_are_refused_and_nan_next_to_them_is_still_null(tmp_path):
    """JSON has no infinity: an infinite value is an error, never a silent wrong number
    (inf - inf is NaN: a message holding both infinities must not pass as 'has a NaN')."""
    inf = float("inf")
    with Recorder(tmp_path / "inf.mcap") as rec:
        with pytest.raises(ValueError, match="JSON"):
            rec.write("/reference", 0.0, {"roll": inf, "pitch": -inf})
        with pytest.raises(ValueError, match="JSON"):
            rec.write("/sensors/mag", 0.0, {"field": [inf, -inf, 0.0]})
        rec.write("/reference", 0.1, {"roll": float("nan"), "pitch": 1e308, "yaw": 1e308})
    data = read_recording(tmp_path / "inf.mcap")
    assert np.isnan(data["/reference"]["roll"][0]) and data["/reference"]["yaw"][0] == 1e308


def test_unknown_topic_or_field_is_a_programming_error(tmp_path):
    with Recorder(tmp_path / "x.mcap") as rec:
        with pytest.raises(ValueError, match="unknown recording topic"):
            rec.write("/truth/stat", 0.0, {"roll": 0.0})
        with pytest.raises(ValueError, match="unknown field 'rol'"):
            rec.write("/truth/state", 0.0, {"rol": 0.0})
    with pytest.raises(ValueError, match="closed"):
        rec.write("/truth/state", 0.0, {"roll": 0.0})


def test_exception_inside_context_still_leaves_a_closed_file(tmp_path):
    path = tmp_path / "exc.mcap"
    with pytest.raises(KeyboardInterrupt):
        with Recorder(path) as rec:
            for i in range(50):
                rec.write("/truth/state", i * 0.01, {"roll": 0.1 * i})
            raise KeyboardInterrupt
    data = read_recording(path)
    assert data.closed
    assert len(data["/truth/state"]["roll"]) == 50


_KILLED_WRITER = r"""
import os, signal, sys
from tiltquad_px4.recording import Recorder
rec = Recorder(sys.argv[1], chunk_size=2048, flush_interval_s=1e9)
for i in range(3000):
    rec.write("/truth/state", i * 0.001, {"roll": i * 1e-3, "pitch": 0.0})
rec.flush()
for i in range(3000, 3010):          # still in the open chunk when killed
    rec.write("/truth/state", i * 0.001, {"roll": i * 1e-3, "pitch": 0.0})
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_hard_killed_writer_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(path)], env=env,
                          capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    data = read_recording(path)
    assert not data.closed
    assert any("not closed" in p for p in data.problems)
    roll = data["/truth/state"]["roll"]
    assert len(roll) == 3000          # everything flushed before the kill
    np.testing.assert_allclose(roll, np.arange(3000) * 1e-3)
    assert data.end_time_s == pytest.approx(2.999)


def test_truncated_file_reads_complete_chunks(tmp_path):
    path = tmp_path / "full.mcap"
    with Recorder(path, chunk_size=1024) as rec:
        for i in range(2000):
            rec.write("/truth/state", i * 0.001, {"roll": float(i)})
    raw = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) // 2])
    data = read_recording(cut)
    assert not data.closed
    roll = data["/truth/state"]["roll"]
    assert 100 < len(roll) < 2000
    np.testing.assert_array_equal(roll, np.arange(len(roll)))   # a clean prefix


def test_foreign_json_with_nan_literals_is_read_and_broken_json_is_reported(tmp_path):
    """Python's json module writes NaN/Infinity literals (not strict JSON): an MCAP of another
    tool holding them still reads; a message that is no JSON at all is named as a problem."""
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/foreign", "json", sid)
        for i, data in enumerate((json.dumps({"a": float("nan"), "b": 1.5}),
                                  json.dumps({"a": 2.0, "b": float("inf")}), "{not json")):
            w.add_message(cid, log_time=i * 1000, data=data.encode(), publish_time=i * 1000)
        w.finish()
    rec = read_recording(path)
    a, b = rec["/foreign"]["a"], rec["/foreign"]["b"]
    assert np.isnan(a[0]) and a[1] == 2.0 and b[0] == 1.5 and b[1] == np.inf
    assert rec.problems == ["undecodable JSON message on /foreign"]


def test_bad_files_raise_user_errors_naming_the_file(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="empty.mcap: empty file"):
        read_recording(empty)
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello world, not an mcap")
    with pytest.raises(UserError, match="junk.mcap: not an MCAP"):
        read_recording(junk)
    with pytest.raises(UserError, match="missing.mcap: cannot open"):
        read_recording(tmp_path / "missing.mcap")


def test_extra_channels(tmp_path):
    from tiltquad_px4.recording import Channel, Field

    extra = Channel("/estimate/thesis", "VehicleState", "thesis-faithful estimators",
                    {"roll": Field("number", "rad"), "gyro_bias": Field("array", "rad/s", 3)})
    path = tmp_path / "extra.mcap"
    with Recorder(path, extra_channels=[extra]) as rec:
        rec.write("/estimate/thesis", 0.5, {"roll": 0.25, "gyro_bias": [0.0, 0.01, -0.01]})
        with pytest.raises(ValueError, match="unknown field"):
            rec.write("/estimate/thesis", 0.5, {"pitch": 0.0})
    data = read_recording(path)
    assert data["/estimate/thesis"]["roll"][0] == 0.25
    assert data["/estimate/thesis"]["gyro_bias"].shape == (1, 3)


def test_ragged_and_partial_messages_read_back_with_nan(tmp_path):
    path = tmp_path / "ragged.mcap"
    with Recorder(path) as rec:
        rec.write("/actuators/pwm", 0.0, {"motor_us": [1500, 1501]})
        rec.write("/actuators/pwm", 0.1, {"motor_us": [1502, 1503, 1504], "servo_us": [1]})
        rec.write("/actuators/pwm", 0.2, {"servo_us": [2, 3]})
        rec.write("/sensors/gps", 0.0, {"fix_type": 3, "lat_deg": 38.7})
        rec.write("/sensors/gps", 0.2, {"fix_type": 3})
    d = read_recording(path)
    m = d["/actuators/pwm"]["motor_us"]
    np.testing.assert_array_equal(m, [[1500, 1501, np.nan], [1502, 1503, 1504],
                                      [np.nan, np.nan, np.nan]])
    np.testing.assert_array_equal(d["/actuators/pwm"]["servo_us"],
                                  [[np.nan, np.nan], [1, np.nan], [2, 3]])
    gps = d["/sensors/gps"]
    assert gps["fix_type"].dtype == np.int64 and list(gps["fix_type"]) == [3, 3]
    assert gps["lat_deg"][0] == 38.7 and np.isnan(gps["lat_deg"][1])
