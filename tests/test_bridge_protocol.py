"""The bridge over real TCP on 127.0.0.1 against a hand-written PX4 client: handshake,
message rates, lockstep as a real PX4 behaves (SimulatorMavlink.cpp), stalls,
disconnects, garbage, bad controls, port in use."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest

from sitl_bridge import BridgeConfig, LockstepStall
from sitl_bridge.outputs import OutputMap
from tests.px4_standin.harness import BridgeThread, FakePx4
from tiltquad_px4.errors import UserError
from tiltquad_px4.recording import read_recording


def _cfg(**kw) -> BridgeConfig:
    base = dict(port=0, speed=0.0, free_run_speed=0.0, free_run_max_s=0.0, stall_timeout_s=2.0,
                wait_for_heartbeat_s=2.0)
    base.update(kw)
    return BridgeConfig(**base)


def _sensors_until(px4: FakePx4, t_us: int) -> list:
    out = []
    while True:
        m = px4.recv(3.0)
        assert m is not None, f"bridge stopped sending before {t_us} us"
        out.append(m)
        if m.get_type() == "HIL_SENSOR" and m.time_usec >= t_us:
            return out


def _answer_until_closed(px4: FakePx4, t_us: int, controls: list) -> None:
    """Answer every HIL_SENSOR with the same armed controls until the bridge stops."""
    if not px4.raw(px4.controls(t_us, controls, armed=True)):
        return
    for m in px4.sensor_messages(2.0):
        if not px4.raw(px4.controls(m.time_usec, controls, armed=True)):
            return


def test_handshake_rates_and_free_run(aliv3, tmp_path):
    bt = BridgeThread(aliv3, _cfg(duration_s=2.0, record_path=str(tmp_path / "r.mcap")))
    px4 = FakePx4(bt.port)
    msgs = _sensors_until(px4, 2_000_000)      # never answering: the bridge free-runs
    bt.join()
    px4.close()
    kinds = [m.get_type() for m in msgs]
    assert "HEARTBEAT" in kinds                 # answers PX4's heartbeat
    ack = next(m for m in msgs if m.get_type() == "COMMAND_ACK")
    assert ack.command == 511 and ack.result == 0
    sensors = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
    t = np.array([m.time_usec for m in sensors])
    assert t[0] == 4000 and np.all(np.diff(t) == 4000)          # 250 Hz, simulated clock
    flags = np.array([m.fields_updated for m in sensors])
    assert np.all(flags & 63 == 63)                              # IMU in every message
    mag = [m for m in sensors if m.fields_updated & 448 == 448]
    baro = [m for m in sensors if m.fields_updated & 6656 == 6656]
    s = aliv3.sensors
    assert len(mag) == pytest.approx(2.0 * s.magnetometer.rate, abs=2)
    assert len(baro) == pytest.approx(2.0 * s.barometer.rate, abs=2)
    assert all(m.fields_updated & ~(63 | 448 | 6656) == 0 for m in sensors)  # whole groups
    gps = [m for m in msgs if m.get_type() == "HIL_GPS"]
    assert len(gps) == pytest.approx((2.0 - s.gps.delay) * s.gps.rate, abs=1)  # delay line
    state = [m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION"]
    assert len(state) == pytest.approx(2.0 / 0.005, rel=0.05)     # the interval PX4 asked
    rec = read_recording(tmp_path / "r.mcap")
    assert len(rec["/truth/state"]["t"]) == len(sensors)
    assert "/bridge/lockstep" in rec


def test_recording_keeps_every_reply_and_every_lockstep_step(aliv3, tmp_path):
    """The reply and wait records are written after the next sensor send: none may be lost,
    neither when PX4 hangs up nor when the run reaches its duration."""
    for ending in ("disconnect", "duration"):
        path = tmp_path / f"{ending}.mcap"
        duration = 1.5 if ending == "duration" else None
        bt = BridgeThread(aliv3, _cfg(duration_s=duration, record_path=str(path)))
        px4 = FakePx4(bt.port)
        n = 0
        for m in px4.sensor_messages(2.0):
            if ending == "disconnect" and m.time_usec >= 1_500_000:
                break
            if not px4.raw(px4.controls(m.time_usec, [0.0] * 16, armed=False)):
                break
            n += 1
        px4.close()
        bt.join()
        s = bt.sessions[0]
        rec = read_recording(path)
        assert rec.closed and not rec.problems
        controls = rec["/px4/actuator_controls"]
        assert len(controls["t"]) == s.replies and np.all(np.diff(controls["t"]) > 0)
        lockstep = rec["/bridge/lockstep"]
        assert lockstep["step"][0] == 1 and np.all(np.diff(lockstep["step"]) == 1)
        assert lockstep["replies"][-1] == s.replies
        if ending == "duration":                 # the last step's record too
            assert s.end_reason == "duration reached" and lockstep["step"][-1] == s.steps
        else:                                    # the last wait was cut by the hang-up
            assert s.end_reason == "PX4 disconnected" and s.replies == n
            assert lockstep["step"][-1] == s.steps - 1


def test_lockstep_waits_for_due_reply(aliv3):
    bt = BridgeThread(aliv3, _cfg(duration_s=3.0, free_run_speed=10.0))
    px4 = FakePx4(bt.port)
    _sensors_until(px4, 1_000_000)              # free run until PX4 "starts"
    m = px4.recv_type("HIL_SENSOR")
    t = m.time_usec
    px4.raw(px4.controls(t, [0.0] * 16, armed=False))
    # from now on the bridge must wait for a reply to each 4 ms message: drain what was sent
    # before our reply arrived, then it must stop
    sent = [x.time_usec for x in px4.sensor_messages(0.3)]
    assert sent, "no message after the first reply"
    last = sent[-1]
    assert px4.recv_type("HIL_SENSOR", 0.5) is None             # waiting: lockstep
    for _ in range(50):
        px4.raw(px4.controls(last, [0.0] * 16, armed=False))
        m = px4.recv_type("HIL_SENSOR", 2.0)
        assert m.time_usec == last + 4000                        # exactly one step per reply
        last = m.time_usec
        assert px4.recv_type("HIL_SENSOR", 0.02) is None
    px4.close()
    bt.join()


def test_sensor_step_below_reply_period_does_not_deadlock(aliv3):
    # 1 kHz sensors: PX4 answers only every 4th message (section 9)
    bt = BridgeThread(aliv3, _cfg(sensor_rate_hz=1000.0, duration_s=2.5, free_run_speed=10.0))
    px4 = FakePx4(bt.port)
    last_reply = None
    n = 0
    for m in px4.sensor_messages(3.0):
        n += 1
        t = m.time_usec
        if t >= 1_000_000 and (last_reply is None or t - last_reply >= 4000):
            if not px4.raw(px4.controls(t, [0.0] * 16, armed=False)):
                break
            last_reply = t
    px4.close()
    bt.join()
    assert bt.error is None
    s = bt.sessions[0]
    assert s.end_reason == "duration reached" and s.stalls == 0
    assert n == 2500 and s.replies == pytest.approx(1500 / 4, abs=2)


def test_stall_is_reported_with_step_and_time(aliv3, tmp_path):
    bt = BridgeThread(aliv3, _cfg(stall_timeout_s=0.3, free_run_speed=10.0,
                                  record_path=str(tmp_path / "s.mcap")))
    px4 = FakePx4(bt.port)
    m = _sensors_until(px4, 1_200_000)[-1]
    px4.raw(px4.controls(m.time_usec, [0.0] * 16, armed=False))   # start, then go silent
    bt.join(10.0)
    px4.close()
    assert isinstance(bt.error, LockstepStall)
    text = str(bt.error)
    assert f"step {bt.error.step}" in text and "simulated time" in text
    assert bt.error.sim_time_us == bt.error.step * 4000 >= m.time_usec
    assert any("lockstep stall" in x for x in bt.messages)
    rec = read_recording(tmp_path / "s.mcap")             # closed properly on the error
    assert rec["/truth/state"]["t"][-1] == pytest.approx(bt.error.sim_time_us / 1e6)


def test_disconnect_closes_recording_and_waits_for_next(aliv3, tmp_path):
    bt = BridgeThread(aliv3, _cfg(on_disconnect="wait", record_path=str(tmp_path / "run.mcap")),
                      accept_timeout_s=1.0)
    for _ in range(2):
        px4 = FakePx4(bt.port)
        _sensors_until(px4, 200_000)
        px4.close()
    bt.join(20.0)
    assert [s.end_reason for s in bt.sessions] == ["PX4 disconnected"] * 2
    for name in ("run.mcap", "run-2.mcap"):
        rec = read_recording(tmp_path / name)
        assert rec["/truth/state"]["t"][-1] >= 0.2


def test_garbage_and_other_systems_are_ignored_and_counted(aliv3):
    bt = BridgeThread(aliv3, _cfg(duration_s=1.5))
    px4 = FakePx4(bt.port)
    _sensors_until(px4, 400_000)
    rng = np.random.default_rng(3)
    px4.raw(px4.controls(400_000, [1.0] * 16, armed=True, system_id=42))   # another system
    px4.raw(rng.integers(0, 256, 2000, dtype=np.uint8).tobytes())
    _sensors_until(px4, 1_500_000)
    bt.join()
    px4.close()
    s = bt.sessions[0]
    assert s.end_reason == "duration reached"
    assert s.link["bad_data"] >= 1 and s.link["other_system"] == 1
    assert s.controls["messages"] == 0                 # the other system's controls unused
    assert max(s.final_position[2], 0.0) < 1e-9          # at rest on its legs, z = 0


@pytest.mark.parametrize("policy", ["clamp", "reject"])
def test_nan_and_out_of_range_controls(aliv3, policy):
    bt = BridgeThread(aliv3, _cfg(bad_controls=policy, duration_s=1.5, free_run_speed=10.0))
    px4 = FakePx4(bt.port)
    m = _sensors_until(px4, 1_000_000)[-1]
    bad = [math.nan, 1.7, 0.2, -0.4] + [2.0, -3.0, 0.0, 0.0] + [0.0] * 8
    _answer_until_closed(px4, m.time_usec, bad)
    px4.close()
    bt.join()
    assert bt.error is None
    s = bt.sessions[0]
    c = s.controls
    assert c["nan_values"] == c["messages"] and c["out_of_range_values"] == 4 * c["messages"]
    pwm = np.array(bt.sessions[0].final_pwm)
    if policy == "clamp":
        assert c["rejected_messages"] == 0
        assert pwm[:4] == pytest.approx([1000.0, 2000.0, 1200.0, 1000.0])  # NaN: stop
        assert pwm[4:6] == pytest.approx([2000.0, 1000.0])
    else:
        assert c["rejected_messages"] == c["messages"] > 0
        assert list(pwm[:4]) == [1000.0] * 4                      # previous (disarmed) held
    assert any("bad controls" in x for x in bt.messages)


def test_port_in_use_is_a_clear_error(aliv3):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen(1)
    port = holder.getsockname()[1]
    try:
        from sitl_bridge import Bridge

        with pytest.raises(UserError, match=rf"127.0.0.1:{port}: TCP port already in use"):
            Bridge(aliv3, BridgeConfig(port=port)).listen()
    finally:
        holder.close()


def test_channel_map_applies(aliv3):
    # servo theta4 on channel 0, motor1 on channel 7 ...: a reversed map
    omap = OutputMap("modern", tuple(range(7, -1, -1)), 4)
    bt = BridgeThread(aliv3, _cfg(duration_s=1.5, free_run_speed=10.0), output_map=omap)
    px4 = FakePx4(bt.port)
    m = _sensors_until(px4, 1_000_000)[-1]
    ctl = [0.0] * 16
    ctl[7] = 0.5            # motor 1
    ctl[0] = -1.0           # servo theta4
    _answer_until_closed(px4, m.time_usec, ctl)
    px4.close()
    bt.join()
    pwm = np.array(bt.sessions[0].final_pwm)
    assert pwm[0] == 1500.0 and pwm[7] == 1000.0 and pwm[1] == 1000.0 and pwm[4] == 1500.0


def test_free_running_real_time_mode(aliv3):
    import time as _time

    bt = BridgeThread(aliv3, _cfg(lockstep=False, speed=4.0, duration_s=1.0))
    px4 = FakePx4(bt.port)
    t0 = _time.monotonic()
    full = [1.0] * 4 + [0.0] * 12
    n = 0
    for m in px4.sensor_messages(2.0):
        n += 1
        if n % 10 == 0 and not px4.raw(px4.controls(m.time_usec, full, armed=True)):
            break
    wall = _time.monotonic() - t0
    px4.close()
    bt.join()
    s = bt.sessions[0]
    assert s.end_reason == "duration reached" and s.stalls == 0
    assert wall >= 0.2                         # paced: 1 s simulated at 4x real time
    assert s.replies > 0 and s.final_position[2] < 0.0    # controls applied as they came
