"""MAVLink framing of the simulator link (PX4's SimulatorMavlink.cpp) and robustness to garbage."""

from __future__ import annotations

import random

import pytest

from sitl_bridge.link import (
    ACCEL_FIELDS,
    BARO_FIELDS,
    GYRO_FIELDS,
    MAG_FIELDS,
    MavlinkLink,
    mavlink2,
)


def _parse(data: bytes):
    p = mavlink2.MAVLink(None)
    return [m for m in p.parse_buffer(data) or []]


def test_field_groups_are_pxs_tests():
    # PX4 tests (flags & G) == G with these groups (SimulatorMavlink.cpp)
    assert ACCEL_FIELDS == 7 and GYRO_FIELDS == 56 and MAG_FIELDS == 448
    assert BARO_FIELDS == 6656 == 512 + 2048 + 4096


def test_hil_sensor_wire_format():
    link = MavlinkLink()
    data = link.hil_sensor(123456, (0.1, 0.2, -9.8), (0.01, 0.02, 0.03), (0.2, -0.01, 0.35),
                           1001.25, 95.5, 14.4, ACCEL_FIELDS | GYRO_FIELDS | MAG_FIELDS)
    (m,) = _parse(data)
    assert m.get_msgId() == 107 and data[0] == 0xFD          # MAVLink 2 (for the id field)
    assert m.time_usec == 123456
    assert (m.xacc, m.zacc) == pytest.approx((0.1, -9.8))
    assert m.abs_pressure == pytest.approx(1001.25)            # hPa on the wire
    assert m.fields_updated == 7 | 56 | 448
    assert m.id == 0


def test_reused_messages_carry_each_calls_values_and_count_the_sequence():
    link = MavlinkLink()
    frames = [link.hil_sensor(1000 * k, (0.1 * k, 0.0, -9.8), (0.0, 0.0, k / 100), (0.2, 0.0, 0.3),
                              1000.0 + k, 100.0, 15.0, ACCEL_FIELDS | GYRO_FIELDS)
              for k in range(300)]
    frames.append(link.hil_state_quaternion(5, [0.0, 1.0, 0.0, 0.0], (0.1, 0.2, 0.3), 38.7,
                                            -9.1, 100.0, (1.0, 2.0, 3.0), (0.0, 0.0, -9.80665)))
    msgs = _parse(b"".join(frames))
    assert len(msgs) == 301
    assert [m.get_seq() for m in msgs] == [k % 256 for k in range(301)]
    assert [m.time_usec for m in msgs[:300]] == [1000 * k for k in range(300)]
    assert msgs[299].xacc == pytest.approx(29.9) and msgs[299].zgyro == pytest.approx(2.99)
    assert msgs[299].abs_pressure == pytest.approx(1299.0)
    q = msgs[300]
    assert list(q.attitude_quaternion) == [0.0, 1.0, 0.0, 0.0]
    assert (q.vx, q.vy, q.vz, q.zacc) == (100, 200, 300, -1000)     # cm/s and mG
    assert q.ind_airspeed == round(100 * 14 ** 0.5)


def test_hil_gps_units():
    link = MavlinkLink()
    (m,) = _parse(link.hil_gps(10, 3, 38.737, -9.139, 100.5, 0.3, 0.4, (1.0, -0.5, 0.2)))
    assert m.lat == 387370000 and m.lon == -91390000
    assert m.alt == 100500                                      # mm
    assert (m.eph, m.epv) == (30, 40)                           # cm, as PX4 reads them
    assert (m.vn, m.ve, m.vd) == (100, -50, 20)                 # cm/s NED
    assert m.vel == 112 and m.fix_type == 3


def test_garbage_is_counted_never_fatal():
    good_src = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    good = good_src.hil_actuator_controls_encode(4000, [0.5] * 16, 129, 1).pack(good_src)
    bad_crc = bytearray(good)
    bad_crc[20] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = bytes([0x60, 0xEA, 0x00])                  # message id 60000
    link = MavlinkLink(peer_system_id=1)
    rnd = bytes(random.Random(5).randrange(256) for _ in range(500))
    out = []
    for chunk in (bytes(unknown), rnd, bytes(bad_crc),
                  other.heartbeat_encode(0, 12, 0, 0, 0).pack(other), good):
        out += link.feed(chunk)
    c = link.counters
    assert [m.get_type() for m in out] == ["HIL_ACTUATOR_CONTROLS"]
    assert c.accepted == 1
    assert c.bad_data >= 2                      # random bytes and the CRC error
    assert c.unknown == 1
    assert c.other_system == 1
