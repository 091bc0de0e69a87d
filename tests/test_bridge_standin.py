"""The reference peer (PX4 TEST STAND-IN) reproduces what a real PX4 SITL does
(as real PX4 SITL builds do) and the bridge copes with it over TCP: late first reply, the
250 Hz reply cap with a 1 kHz sensor step, stale constant sensors; lockstep is deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_bridge import BridgeConfig
from tests.px4_standin.harness import BridgeThread, start_standin
from tiltquad_px4.recording import read_recording


def _run(aliv3, tmp_path, name: str, mission: str | None = "hover", **cfg):
    rec = tmp_path / f"{name}.mcap"
    base = dict(port=0, speed=0.0, free_run_speed=5.0, stall_timeout_s=10.0,
                record_path=str(rec))
    base.update(cfg)
    bt = BridgeThread(aliv3, BridgeConfig(**base))
    extra = {"PX4_STANDIN_MISSION": mission} if mission else {}
    proc = start_standin(bt.port, tmp_path / f"{name}-wd", **extra)
    bt.join(60.0)
    out, _ = proc.communicate(timeout=20)
    assert bt.error is None, f"{bt.error}\n{out}"
    return bt.sessions[0], rec, out


def test_late_first_reply_and_one_reply_per_4ms_step(aliv3, tmp_path):
    s, _, out = _run(aliv3, tmp_path, "a", mission=None, duration_s=2.0)
    assert 1.0 <= s.first_reply_time_s <= 1.01            # about 1 s of simulated time
    assert s.steps == 500 and s.stalls == 0
    assert s.replies == pytest.approx(500 - 250, abs=2)     # then one reply per message
    assert "TEST STAND-IN" in out


def test_1khz_sensor_step_gets_every_4th_reply_without_stall(aliv3, tmp_path):
    s, _, _ = _run(aliv3, tmp_path, "b", mission=None, duration_s=2.4, sensor_rate_hz=1000.0)
    assert s.end_reason == "duration reached" and s.stalls == 0
    assert s.steps == 2400
    assert s.replies == pytest.approx((2400 - 1000) / 4, abs=2)   # 250 Hz cap


def test_constant_sensors_are_stale_and_the_vehicle_never_arms(aliv3, tmp_path):
    s, rec, out = _run(aliv3, tmp_path, "c", duration_s=4.5, noise=False)   # ready ~3 s
    assert "stale sensors: accel,gyro,mag,baro" in out
    r = read_recording(rec)
    assert np.all(r["/px4/actuator_controls"]["mode"] == 1)      # never armed
    assert np.abs(r["/truth/state"]["z"]).max() < 1e-9        # at rest on its legs (rounding)


def test_lockstep_is_deterministic_for_a_seed(aliv3, tmp_path):
    runs = {}
    for name, seed in (("d1", 7), ("d2", 7), ("d3", 8)):
        s, rec, _ = _run(aliv3, tmp_path, name, duration_s=4.6, seed=seed)
        runs[name] = read_recording(rec)["/truth/state"]
    a, b, c = runs["d1"], runs["d2"], runs["d3"]
    assert a["z"].min() < -0.3                                    # it did take off
    for k in ("x", "y", "z", "roll", "pitch", "yaw"):
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(a["z"], c["z"])
