"""HIL_SENSOR's IMU is the mean over the sensor period, over real TCP on 127.0.0.1: a vehicle
dropped onto its legs, tumbling, read by a hand-written PX4 client, against the same plant
stepped 1 ms at a time here (eq. 2.6.1: specific force R^T (a - g) each step, averaged)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sitl_bridge import BridgeConfig
from sitl_bridge.imu_period import PeriodImuPlant
from tests.px4_standin.harness import BridgeThread, FakePx4
from tiltquad_px4.model.dynamics import Plant

START = dict(position=(0.0, 0.0, -0.08), euler=(0.08, -0.05, 0.3), rates=(0.6, -0.4, 0.3))


def _vehicle(aliv3):
    """ALIV3 with its accelerometer at the CG: the reading is the specific force itself."""
    acc = dataclasses.replace(aliv3.sensors.accelerometer, position=(0.0, 0.0, 0.0))
    return dataclasses.replace(aliv3, sensors=dataclasses.replace(aliv3.sensors,
                                                                  accelerometer=acc))


def _dropped(vehicle, dt):
    plant = PeriodImuPlant(vehicle, dt)
    plant.reset(**START)
    return plant


def _received(vehicle, seconds: float) -> list:
    cfg = BridgeConfig(port=0, speed=0.0, free_run_speed=0.0, free_run_max_s=0.0,
                       stall_timeout_s=2.0, wait_for_heartbeat_s=2.0, duration_s=seconds,
                       noise=False)
    bt = BridgeThread(vehicle, cfg, plant_factory=_dropped)
    px4 = FakePx4(bt.port)
    out = []
    while True:
        m = px4.recv(3.0)
        assert m is not None, "the bridge stopped sending"
        if m.get_type() == "HIL_SENSOR":
            out.append(m)
            if m.time_usec >= seconds * 1e6:
                break
    bt.join()
    px4.close()
    return out


def test_hil_sensor_carries_the_period_mean_of_the_plant(aliv3):
    v = _vehicle(aliv3)
    sensors = _received(v, 0.5)
    # the same plant, one 1 ms step at a time, with the bridge's disarmed outputs
    truth = Plant(v)
    truth.reset(**START)
    pwm = np.array([1000.0] * 4 + [1500.0] * 4)
    mean_f, mean_w, last_f = [], [], []
    for _ in sensors:
        f, w = [], []
        for _ in range(4):
            truth.step(pwm)
            f.append(truth.specific_force())
            w.append(truth.rates.copy())
        mean_f.append(np.mean(f, axis=0))
        mean_w.append(np.mean(w, axis=0))
        last_f.append(f[-1])
    mean_f, mean_w, last_f = np.array(mean_f), np.array(mean_w), np.array(last_f)
    sent_f = np.array([(m.xacc, m.yacc, m.zacc) for m in sensors])
    sent_w = np.array([(m.xgyro, m.ygyro, m.zgyro) for m in sensors])
    assert [m.time_usec for m in sensors[:3]] == [4000, 8000, 12000]
    # within the sensors' quantisation (0.6 mm/s^2, 0.14 mrad/s)
    np.testing.assert_allclose(sent_f, mean_f, atol=1e-3)
    np.testing.assert_allclose(sent_w, mean_w, atol=2e-4)
    # the touch-down's reaction varies inside a period: the last step alone is not the mean
    assert np.abs(last_f - mean_f).max() > 1.0
    # velocity change over the run = the integral PX4 makes of the sent specific force
    assert truth.on_ground and np.abs(sent_f[-20:, 2] + v.gravity).max() < 0.05
