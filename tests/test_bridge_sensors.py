"""HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION content checked against the model over TCP:
at rest level accel ~ (0, 0, -9.81) m/s^2, pressure = ISA at the home altitude (eq. 2.6.6),
mag = configured NED field rotated into the body (eq. 2.6.5); all motors full -> the plant
climbs and the pressure falls (PX4's SimulatorMavlink.cpp)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_bridge import BridgeConfig, Home
from tests.px4_standin.harness import BridgeThread, FakePx4
from tiltquad_px4.model.dynamics import Plant
from tiltquad_px4.model.rotations import rotation_from_euler


def _collect(px4: FakePx4, until_us: int, reply_from_us: int | None = None, controls=None):
    """All messages until ``until_us``; optionally answer each sensor message with controls."""
    out = {"HIL_SENSOR": [], "HIL_GPS": [], "HIL_STATE_QUATERNION": []}
    while True:
        m = px4.recv(3.0)
        if m is None:
            return out
        k = m.get_type()
        if k in out:
            out[k].append(m)
        if k == "HIL_SENSOR":
            if reply_from_us is not None and m.time_usec >= reply_from_us:
                if not px4.raw(px4.controls(m.time_usec, controls, armed=True)):
                    return out
            if m.time_usec >= until_us:
                return out


def _cfg(**kw) -> BridgeConfig:
    base = dict(port=0, speed=0.0, free_run_speed=0.0, free_run_max_s=0.0)
    base.update(kw)
    return BridgeConfig(**base)


def _isa_hpa(alt_m: float, p0: float) -> float:
    return p0 * (1.0 - alt_m / 44330.0) ** 5.255 / 100.0


def test_at_rest_level(aliv3):
    home = Home(38.737, -9.139, 100.0)
    bt = BridgeThread(aliv3, _cfg(duration_s=1.0, home=home))
    px4 = FakePx4(bt.port)
    got = _collect(px4, 1_000_000)
    bt.join()
    px4.close()
    s = aliv3.sensors
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in got["HIL_SENSOR"]])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, -aliv3.gravity], abs=0.02)
    assert acc.std(axis=0).min() > 0                                  # noisy (not stale)
    gyro = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in got["HIL_SENSOR"]])
    assert np.abs(gyro.mean(axis=0) - np.asarray(s.gyroscope.bias)).max() < 0.005
    mags = [m for m in got["HIL_SENSOR"] if m.fields_updated & 448 == 448]
    mag = np.array([[m.xmag, m.ymag, m.zmag] for m in mags]).mean(axis=0)
    assert mag == pytest.approx(np.asarray(s.magnetometer.field_ned), abs=0.003)  # level, yaw 0
    baros = [m for m in got["HIL_SENSOR"] if m.fields_updated & 6656 == 6656]
    p = np.mean([m.abs_pressure for m in baros])
    assert p == pytest.approx(_isa_hpa(100.0, s.barometer.sea_level_pressure), abs=0.03)
    assert np.mean([m.pressure_alt for m in baros]) == pytest.approx(100.0, abs=0.3)
    assert all(10.0 < m.temperature < 20.0 for m in baros)
    gps = got["HIL_GPS"]
    assert np.mean([m.lat for m in gps]) / 1e7 == pytest.approx(38.737, abs=2e-5)
    assert np.mean([m.lon for m in gps]) / 1e7 == pytest.approx(-9.139, abs=2e-5)
    assert np.mean([m.alt for m in gps]) / 1e3 == pytest.approx(100.0, abs=0.5)
    assert gps[-1].fix_type == 3 and gps[-1].satellites_visible == 10
    st = got["HIL_STATE_QUATERNION"]
    assert list(st[-1].attitude_quaternion) == pytest.approx([1, 0, 0, 0], abs=1e-6)
    assert st[-1].lat == 387370000 and st[-1].alt == 100000


def test_mag_rotates_with_the_body(aliv3):
    euler = (0.0, 0.0, np.radians(90.0))

    def rotated(vehicle, dt):
        p = Plant(vehicle, dt)
        p.reset(euler=euler)
        return p

    bt = BridgeThread(aliv3, _cfg(duration_s=0.5),
                      plant_factory=rotated)
    px4 = FakePx4(bt.port)
    got = _collect(px4, 500_000)
    bt.join()
    px4.close()
    mags = [m for m in got["HIL_SENSOR"] if m.fields_updated & 448 == 448]
    mag = np.array([[m.xmag, m.ymag, m.zmag] for m in mags]).mean(axis=0)
    R = rotation_from_euler(*euler)                     # body -> NED
    expected = R.T @ np.asarray(aliv3.sensors.magnetometer.field_ned)
    assert mag == pytest.approx(expected, abs=0.003)
    assert abs(mag[1]) > 0.2                             # the north component moved to -y body


def test_full_throttle_climbs_and_pressure_falls(aliv3):
    bt = BridgeThread(aliv3, _cfg(free_run_speed=10.0, duration_s=3.0))
    px4 = FakePx4(bt.port)
    full = [1.0] * 4 + [0.0] * 12                          # all motors full, servos centred
    got = _collect(px4, 3_000_000, reply_from_us=1_000_000, controls=full)
    bt.join()
    px4.close()
    baros = [m for m in got["HIL_SENSOR"] if m.fields_updated & 6656 == 6656]
    t = np.array([m.time_usec for m in baros]) / 1e6
    p = np.array([m.abs_pressure for m in baros])
    before, late = p[t < 1.0].mean(), p[t > 2.8].mean()
    z = bt.sessions[0].final_position[2]
    assert z < -3.0                                        # climbed several metres
    assert late < before - 0.3                             # hPa: about 0.12 hPa per metre
    assert late == pytest.approx(before - 0.12 * -z, rel=0.25)
    st = got["HIL_STATE_QUATERNION"]
    assert st[-1].alt / 1000.0 == pytest.approx(100.0 - z, abs=0.3)   # last msg <= 1 step old
    assert st[-1].vz < -100                                # cm/s, climbing (NED)


def test_noise_off_gives_constant_readings(aliv3):
    bt = BridgeThread(aliv3, _cfg(duration_s=0.4, noise=False))
    px4 = FakePx4(bt.port)
    got = _collect(px4, 400_000)
    bt.join()
    px4.close()
    acc = {(m.xacc, m.yacc, m.zacc) for m in got["HIL_SENSOR"][5:]}
    assert len(acc) == 1                                  # what PX4 flags as stale
