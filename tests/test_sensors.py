"""Sensor models, thesis eqs. 2.6.2 (accelerometer), 2.6.4 (gyro), 2.6.5 (mag), 2.6.6 (baro).

The sensor configurations are the Pixhawk 1 datasheet rows of the parameter sheet (section 3.4),
written here in SI units so the tests do not depend on the vehicle loader.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tiltquad_px4.model.sensors import (
    Accelerometer,
    Barometer,
    Gps,
    Gyroscope,
    Magnetometer,
    altitude_from_pressure,
    pressure_at_altitude,
)

G0 = 9.81
DEG = np.pi / 180.0

ACCEL = SimpleNamespace(position=(0.0, 0.0, -0.05), range=2 * G0,
                        noise_density=400e-6 * G0, bandwidth=500.0,
                        resolution=0.061e-3 * G0, rate=1000.0)
GYRO = SimpleNamespace(range=250 * DEG, noise_density=0.005 * DEG, bandwidth=500.0,
                       resolution=0.008 * DEG, rate=1000.0, bias=(0.01, -0.02, 0.005))
MAG = SimpleNamespace(range=2.0, noise_rms=5e-3, resolution=0.244e-3, rate=100.0,
                      field_ned=(0.265, -0.011, 0.346))
BARO = SimpleNamespace(range_min=1000.0, range_max=120000.0, noise_rms=5.0, resolution=6.5,
                       rate=20.0, sea_level_pressure=101325.0)
GPS = SimpleNamespace(rate=10.0, delay=0.2, position_noise=(0.5, 0.5, 1.0), velocity_noise=0.1)


def rot_z(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_accelerometer_level_at_rest_reads_minus_g():
    acc = Accelerometer(ACCEL, np.random.default_rng(1))
    n = 5000
    f = np.tile([0.0, 0.0, -G0], (n, 1))
    a = acc.sample(f, np.zeros((n, 3)), np.zeros((n, 3)))
    assert a.shape == (n, 3)
    np.testing.assert_allclose(a.mean(axis=0), [0.0, 0.0, -G0], atol=0.005)


def test_accelerometer_lever_arm_centripetal_and_tangential():
    cfg = SimpleNamespace(**{**vars(ACCEL), "position": (0.1, 0.0, 0.0)})
    acc = Accelerometer(cfg, np.random.default_rng(2))
    # spinning at 2 rad/s about z: Omega x (Omega x r) = -w^2 r = (-0.4, 0, 0)
    np.testing.assert_allclose(acc.ideal(np.zeros(3), np.array([0.0, 0.0, 2.0]), np.zeros(3)),
                               [-0.4, 0.0, 0.0], atol=1e-12)
    # angular acceleration 1 rad/s^2 about z: Omega_dot x r = (0, 0.1, 0)
    np.testing.assert_allclose(acc.ideal(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 1.0])),
                               [0.0, 0.1, 0.0], atol=1e-12)


def test_accelerometer_noise_matches_density_times_sqrt_bandwidth():
    acc = Accelerometer(ACCEL, np.random.default_rng(3))
    n = 40000
    a = acc.sample(np.tile([0.0, 0.0, -G0], (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)))
    expected = 400e-6 * G0 * np.sqrt(500.0)          # 0.0877 m/s^2
    np.testing.assert_allclose(a.std(axis=0), expected, rtol=0.03)


def test_accelerometer_quantisation_and_saturation():
    acc = Accelerometer(ACCEL, np.random.default_rng(4))
    a = acc.sample(np.array([0.3, -1.0, -G0]), np.zeros(3), np.zeros(3))
    steps = a / ACCEL.resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    big = acc.sample(np.array([100.0, -100.0, -G0]), np.zeros(3), np.zeros(3))
    assert big[0] == pytest.approx(2 * G0, abs=ACCEL.resolution)
    assert big[1] == pytest.approx(-2 * G0, abs=ACCEL.resolution)
    assert np.all(np.abs(big) <= 2 * G0 + ACCEL.resolution / 2)


def test_gyroscope_bias_noise_quantisation_saturation():
    gyro = Gyroscope(GYRO, np.random.default_rng(5))
    n = 40000
    w = gyro.sample(np.tile([0.1, 0.2, -0.3], (n, 1)))
    np.testing.assert_allclose(w.mean(axis=0), np.array([0.1, 0.2, -0.3]) + GYRO.bias, atol=1e-4)
    np.testing.assert_allclose(w.std(axis=0), 0.005 * DEG * np.sqrt(500.0), rtol=0.05)
    steps = w / GYRO.resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    sat = gyro.sample(np.array([10.0, -10.0, 0.0]))
    assert sat[0] <= 250 * DEG + GYRO.resolution and sat[0] > 249 * DEG
    assert sat[1] >= -250 * DEG - GYRO.resolution and sat[1] < -249 * DEG


def test_magnetometer_is_the_field_rotated_into_body():
    mag = Magnetometer(MAG, np.random.default_rng(6))
    n_, e_, d_ = MAG.field_ned
    # yaw 90 deg (nose east): body x sees the east component, body y minus the north one
    np.testing.assert_allclose(mag.ideal(rot_z(np.pi / 2)), [e_, -n_, d_], atol=1e-12)
    # roll 90 deg (right wing down): body y sees down, body z sees minus east
    np.testing.assert_allclose(mag.ideal(rot_x(np.pi / 2)), [n_, d_, -e_], atol=1e-12)
    n = 20000
    m = mag.sample(np.broadcast_to(rot_z(0.3), (n, 3, 3)))
    np.testing.assert_allclose(m.mean(axis=0), rot_z(0.3).T @ MAG.field_ned, atol=2e-4)
    np.testing.assert_allclose(m.std(axis=0), 5e-3, rtol=0.05)


def test_barometer_eq_2_6_6_at_home_altitude():
    baro = Barometer(BARO, np.random.default_rng(7), home_altitude=100.0)
    # ISA: 100 m above sea level is 100129 Pa (standard atmosphere table)
    assert baro.ideal(0.0) == pytest.approx(100129.4, abs=1.0)
    # 10 m up (z = -10 NED) lowers the pressure by about 119 Pa
    assert baro.ideal(0.0) - baro.ideal(-10.0) == pytest.approx(119.1, abs=1.0)
    p = baro.sample(np.zeros(20000))
    assert p.mean() == pytest.approx(100129.4, abs=0.5)
    # sigma: 5 Pa noise convolved with a 6.5 Pa quantiser (uniform: step^2/12)
    assert p.std() == pytest.approx(np.sqrt(25.0 + 6.5**2 / 12), rel=0.05)
    np.testing.assert_allclose(p / 6.5, np.round(p / 6.5), atol=1e-6)
    assert baro.altitude(baro.ideal(-12.5)) == pytest.approx(12.5, abs=1e-6)
    assert altitude_from_pressure(pressure_at_altitude(850.0, 101325.0), 101325.0) == \
        pytest.approx(850.0, abs=1e-6)
    # saturation at the low end of the range (1000 Pa is ~31 km)
    assert Barometer(BARO, np.random.default_rng(8)).sample(-40000.0) == pytest.approx(1000.0,
                                                                                       abs=6.5)


def test_gps_delay_and_noise():
    quiet = SimpleNamespace(**{**vars(GPS), "position_noise": (0.0, 0.0, 0.0),
                               "velocity_noise": 0.0})
    gps = Gps(quiet, np.random.default_rng(9), home=(38.737, -9.139, 50.0))
    fixes = []
    for k in range(100):
        t = k * 0.01
        fix = gps.sample(t, np.array([t, 2 * t, 0.0]), np.array([1.0, 2.0, 0.0]))
        fixes.append((t, fix))
    assert all(f is None for t, f in fixes if t < 0.2 - 1e-9)
    t, last = fixes[-1]
    np.testing.assert_allclose(last.position_ned, [t - 0.2, 2 * (t - 0.2), 0.0], atol=1e-9)
    # 1 m north is 1/111 km of latitude; altitude is home altitude minus down
    assert (last.latitude_deg - 38.737) * 111319.5 == pytest.approx(t - 0.2, rel=1e-3)
    assert last.altitude_m == pytest.approx(50.0)
    noisy = Gps(GPS, np.random.default_rng(10))
    errs = []
    for k in range(3000):
        fix = noisy.sample(k * 0.1, np.zeros(3), np.zeros(3))
        if fix is not None:
            errs.append(fix.position_ned)
    np.testing.assert_allclose(np.std(errs, axis=0), GPS.position_noise, rtol=0.08)


def _gps_errors(correlation_time: float, n: int, seed: int = 11) -> np.ndarray:
    gps = Gps(GPS, np.random.default_rng(seed), correlation_time=correlation_time)
    errs = [gps.sample(k * 0.1, np.zeros(3), np.zeros(3)) for k in range(n)]
    return np.array([f.position_ned for f in errs if f is not None])


def _autocorrelation(x: np.ndarray, lag: int) -> np.ndarray:
    x = x - x.mean(axis=0)
    return (x[:-lag] * x[lag:]).mean(axis=0) / x.var(axis=0)


def test_gps_position_error_is_gauss_markov_with_its_correlation_time():
    """Correlated: stationary sigma = position_noise, autocorrelation exp(-lag / tau) (at one
    fix and at tau); white (tau 0): no correlation, and the same draws as before."""
    tau = 5.0
    e = _gps_errors(tau, 200_000)                              # 20,000 s of 10 Hz fixes
    np.testing.assert_allclose(e.std(axis=0), GPS.position_noise, rtol=0.06)
    np.testing.assert_allclose(_autocorrelation(e, 1), np.exp(-0.1 / tau), atol=0.002)
    np.testing.assert_allclose(_autocorrelation(e, 50), np.exp(-1.0), atol=0.05)
    w = _gps_errors(0.0, 20_000)
    np.testing.assert_allclose(_autocorrelation(w, 1), 0.0, atol=0.03)
    rng = np.random.default_rng(11)                         # white: sigma * N(0, 1) per fix
    first = np.asarray(GPS.position_noise) * rng.standard_normal(3)
    np.testing.assert_array_equal(w[0], first)
    with pytest.raises(ValueError, match="correlation_time"):
        Gps(GPS, np.random.default_rng(0), correlation_time=-1.0)


def test_same_seed_same_readings():
    a1 = Gyroscope(GYRO, np.random.default_rng(42)).sample(np.zeros((10, 3)))
    a2 = Gyroscope(GYRO, np.random.default_rng(42)).sample(np.zeros((10, 3)))
    np.testing.assert_array_equal(a1, a2)


def test_suite_from_the_aliv3_file_reads_a_plant_at_rest():
    from tiltquad_px4.model.dynamics import Plant
    from tiltquad_px4.model.sensors import SensorSuite
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle("aliv3")
    s = SensorSuite.from_vehicle(v, np.random.default_rng(0), home_altitude=100.0)
    p = Plant(v)
    p.reset(position=(0.0, 0.0, 0.0))
    p.step(np.array([1000.0] * 4 + [1500.0] * 4), 5)          # motors off, on the ground
    acc = np.mean([s.accelerometer.measure(p) for _ in range(2000)], axis=0)
    np.testing.assert_allclose(acc, [0.0, 0.0, -v.gravity], atol=0.01)
    assert s.accelerometer.rate == 1000.0 and s.magnetometer.rate == 100.0
    assert s.barometer.rate == 20.0
    np.testing.assert_allclose(np.mean([s.magnetometer.measure(p) for _ in range(500)], axis=0),
                               v.sensors.magnetometer.field_ned, atol=1e-3)
    assert np.mean([s.barometer.measure(p) for _ in range(500)]) == pytest.approx(100129.4,
                                                                                  abs=1.0)


def test_single_sample_measure_equals_the_array_model():
    """measure() (plain floats, one sample) gives what sample() (arrays) gives for the same
    truth and the same noise draws, at random states, in saturation and with NaN."""
    from tiltquad_px4.model.dynamics import Plant
    from tiltquad_px4.model.vehicle import load_vehicle

    v = load_vehicle("aliv3")
    p = Plant(v)
    rng = np.random.default_rng(7)
    sensors = [(Accelerometer, ACCEL,
                lambda s: s.sample(p.specific_force(), p.rates, p.angular_acceleration)),
               (Gyroscope, GYRO, lambda s: s.sample(p.rates)),
               (Magnetometer, MAG, lambda s: s.sample(p.rotation)),
               (Barometer, BARO, lambda s: s.sample(p.position[2]))]
    for trial in range(200):
        q = rng.normal(size=4)
        p.state[6:10] = q / np.linalg.norm(q)
        scale = 100.0 if trial % 10 == 0 else 3.0           # every 10th: beyond the ranges
        p.state[0:6] = rng.normal(size=6) * scale
        p.state[10:13] = rng.normal(size=3) * scale
        p._acc[:] = rng.normal(size=6) * scale
        if trial == 199:
            p.state[10] = np.nan
        for cls, cfg, reference in sensors:
            fast, slow = cls(cfg, np.random.default_rng(trial)), cls(cfg,
                                                                     np.random.default_rng(trial))
            got, want = fast.measure(p), reference(slow)
            if cls is Magnetometer:      # R^T N by matrix product vs. plain floats: 1 ulp apart
                np.testing.assert_allclose(got, want, rtol=0, atol=MAG.resolution * 1.001)
            else:
                np.testing.assert_array_equal(got, want)
