"""The compliant landing gear of the vehicle file: static deflection m g / (n k), a drop that
follows the mass-spring-damper solution (no bounce), Coulomb friction, a tilted touch-down
levelled by the legs, hover untouched, and the [landing_gear] table's validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.dynamics import BatchPlant, Plant
from tiltquad_px4.model.linear import hover_trim
from tiltquad_px4.model.vehicle import parse_vehicle, vehicle_to_dict

OFF = np.array([1000.0] * 4 + [1500.0] * 4)


def _gear(v):
    g = v.landing_gear
    n = len(g.legs)
    return n, g.stiffness, g.damping


def _mean_acceleration_from_rest(v, depth: float, dt: float) -> float:
    """Mean vertical acceleration over ``dt`` of the legs' spring-damper released at rest
    ``depth`` into the ground: (z'(dt) - 0) / dt of m z'' = m g - n k d - n c z'
    (under-damped), in closed form."""
    n, k, c = _gear(v)
    w = math.sqrt(n * k / v.mass)
    zeta = n * c / (2.0 * math.sqrt(n * k * v.mass))
    wd = w * math.sqrt(1.0 - zeta * zeta)
    e0 = depth - v.mass * v.gravity / (n * k)            # from the equilibrium depth
    b = zeta * w * e0 / wd
    return math.exp(-zeta * w * dt) * (-zeta * w * b - wd * e0) * math.sin(wd * dt) / dt


def _one_step_acceleration(v, z: float) -> float:
    plant = Plant(v)
    plant.reset(position=(0.0, 0.0, z))
    plant.step(OFF)
    return float(plant.acceleration[2])


def test_rests_at_z_0_on_legs_compressed_by_the_static_deflection(aliv3):
    n, k, _ = _gear(aliv3)
    delta = aliv3.mass * aliv3.gravity / (n * k)
    assert 2e-3 < delta < 5e-3                       # a few mm, as the vehicle file argues
    plant = Plant(aliv3)
    plant.step(OFF, n=3000)
    # at rest within rounding (1 nm, 1e-9 of the 3 mm deflection's scale per step)
    np.testing.assert_allclose(plant.position, 0.0, atol=1e-9)
    np.testing.assert_allclose(plant.velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(plant.specific_force(), [0, 0, -aliv3.gravity], atol=1e-7)
    assert plant.on_ground
    # the feet touch the ground delta above the rest height: free fall above, a reaction below
    assert _one_step_acceleration(aliv3, -delta - 1e-5) == pytest.approx(aliv3.gravity)
    below = _one_step_acceleration(aliv3, -delta + 1e-4)
    assert below == pytest.approx(_mean_acceleration_from_rest(aliv3, 1e-4, 0.001), rel=0.01)


def _analytic_drop(v, v0: float, t: np.ndarray) -> np.ndarray:
    """z(t) of m z'' = m g - n k (z + delta) - n c z' from first touch z = -delta, z' = v0
    (under-damped), delta = m g / (n k)."""
    n, k, c = _gear(v)
    w = math.sqrt(n * k / v.mass)
    zeta = n * c / (2.0 * math.sqrt(n * k * v.mass))
    delta = v.mass * v.gravity / (n * k)
    wd = w * math.sqrt(1.0 - zeta * zeta)
    a, b = -delta, (v0 - zeta * w * delta) / wd
    return np.exp(-zeta * w * t) * (a * np.cos(wd * t) + b * np.sin(wd * t))


def test_a_drop_follows_the_spring_damper_and_does_not_bounce(aliv3):
    n, k, _ = _gear(aliv3)
    delta = aliv3.mass * aliv3.gravity / (n * k)
    height = 0.2                                     # feet 0.2 m above the ground
    plant = Plant(aliv3)
    plant.reset(position=(0.0, 0.0, -height - delta))
    z = []
    for _ in range(1500):
        plant.step(OFF)
        z.append(plant.position[2])
    z = np.array(z)
    first = int(np.argmax(z > -delta))               # first step with the feet in the ground
    v0 = math.sqrt(2.0 * aliv3.gravity * height)     # free fall: touch-down at t_c, speed v0
    t = (np.arange(first, len(z)) + 1) * plant.dt - math.sqrt(2.0 * height / aliv3.gravity)
    model = _analytic_drop(aliv3, v0, t)
    peak = z.max() + delta
    # the reaction is evaluated once per 1 ms step (omega dt = 0.056): within 5 % of the
    # continuous solution
    assert peak == pytest.approx(model.max() + delta, rel=0.05)
    np.testing.assert_allclose(z[first:], model, atol=0.05 * peak)
    assert z[first:].min() > -delta                  # never leaves the ground again: no bounce
    # the rebound above the rest height is at most what the damping predicts
    rebound = -z[first + int(np.argmax(z[first:])):].min()
    assert rebound <= max(-model.min(), 0.0) + 1e-4
    assert abs(z[-1]) < 1e-5


def test_friction_stops_a_sliding_vehicle_no_faster_than_coulomb(aliv3):
    """Lateral force <= mu N: the stopping distance is at least v^2 / (2 mu g)."""
    plant = Plant(aliv3)
    plant.step(OFF, n=500)                           # settled on its legs
    plant.state[3] = 1.0                             # sliding forwards at 1 m/s
    x0 = plant.position[0]
    plant.step(OFF, n=2000)
    mu = aliv3.landing_gear.friction
    assert abs(plant.velocity[0]) < 1e-6
    assert plant.position[0] - x0 >= 1.0 / (2 * mu * aliv3.gravity) * 0.97
    assert plant.position[0] - x0 <= 1.0 / (2 * mu * aliv3.gravity) * 1.5


def test_a_tilted_touch_down_ends_level_on_all_legs(aliv3):
    plant = Plant(aliv3)
    plant.reset(position=(0.0, 0.0, -0.08), euler=(math.radians(8.0), math.radians(-5.0), 1.0))
    plant.step(OFF, n=3000)
    roll, pitch, yaw = plant.euler
    assert abs(roll) < 1e-4 and abs(pitch) < 1e-4
    assert abs(yaw - 1.0) < math.radians(5.0)        # friction holds the heading
    assert abs(plant.position[2]) < 1e-5             # at rest on all four legs


def test_hover_and_trim_do_not_see_the_gear(aliv3):
    rigid = dataclasses.replace(aliv3, landing_gear=None)
    trim, trim_rigid = hover_trim(aliv3), hover_trim(rigid)
    np.testing.assert_array_equal(trim.pwm, trim_rigid.pwm)
    a, b = Plant(aliv3), Plant(rigid)
    for p in (a, b):
        p.reset(position=(0.0, 0.0, -1.0), trim=trim)
        p.step(trim.pwm, n=2000)
    np.testing.assert_array_equal(a.state, b.state)
    assert abs(a.position[2] + 1.0) < 0.01


def test_batch_plant_lands_like_the_plant(aliv3):
    batch = BatchPlant(aliv3, 3)
    batch.state[:, 2] = [-0.1, -0.2, -0.3]
    single = Plant(aliv3)
    single.reset(position=(0.0, 0.0, -0.2))
    batch.step(np.tile(OFF, (3, 1)), n=800)
    single.step(OFF, n=800)
    np.testing.assert_array_equal(batch.state[1], single.state)


def _doc(aliv3, **gear):
    doc = vehicle_to_dict(aliv3)
    doc["landing_gear"].update(gear)
    return doc


@pytest.mark.parametrize(("change", "message"), [
    ({"legs": [[0.1, 0.1, 0.1], [-0.1, 0.1, 0.1]]}, "landing_gear.legs: must be a list of at"),
    ({"legs": [[0.1, 0, 0.1], [0.2, 0, 0.1], [-0.1, 0, 0.1]]}, "must not all lie on one line"),
    ({"legs": [[0.1, 0.1], [0, 0, 0], [1, 1, 1]]}, "landing_gear.legs[0]: must be a list of 3"),
    ({"stiffness": 0.0}, "landing_gear.stiffness: must be > 0"),
    ({"damping": -1.0}, "landing_gear.damping: must be >= 0"),
    ({"friction": "high"}, "landing_gear.friction: must be a number"),
    ({"spring": 3.0}, "landing_gear.spring: unknown key"),
])
def test_bad_landing_gear_tables_name_the_key(aliv3, change, message):
    with pytest.raises(UserError, match=None) as exc:
        parse_vehicle(_doc(aliv3, **change), "v.toml")
    assert str(exc.value).startswith("v.toml: ") and message in str(exc.value)


def test_missing_gear_key_and_too_stiff_gear_are_user_errors(aliv3):
    doc = vehicle_to_dict(aliv3)
    del doc["landing_gear"]["lateral_damping"]
    with pytest.raises(UserError, match="landing_gear.lateral_damping: missing key"):
        parse_vehicle(doc, "v.toml")
    stiff = parse_vehicle(_doc(aliv3, stiffness=2e6), "v.toml")
    with pytest.raises(UserError, match="landing_gear: too stiff"):
        Plant(stiff)
    assert parse_vehicle(vehicle_to_dict(aliv3), "rt") == aliv3


def test_without_a_gear_the_ground_is_rigid(aliv3):
    doc = vehicle_to_dict(aliv3)
    del doc["landing_gear"]
    rigid = parse_vehicle(doc, "rigid.toml")
    assert rigid.landing_gear is None
    plant = Plant(rigid)
    plant.reset(position=(0.0, 0.0, -0.2))
    plant.step(OFF, n=1000)
    assert plant.position[2] == 0.0 and np.all(plant.velocity == 0.0)


# --------------------------------------------------------------------------- real PX4
# Set TILTQUAD_PX4_BUILD to a PX4 (>= v1.14) SITL build folder to run these.

def px4_build():
    """The PX4 SITL build of TILTQUAD_PX4_BUILD, or skip."""
    import os
    from pathlib import Path

    build = os.environ.get("TILTQUAD_PX4_BUILD")
    if not build or not (Path(build) / "bin" / "px4").is_file():
        pytest.skip("set TILTQUAD_PX4_BUILD to a PX4 SITL build folder")
    return build


def height_error_after_touch_down(out) -> dict[str, float]:
    """PX4's height error (vehicle_local_position z - the plant's z) around the last touch-down
    (the truth's last sample above 5 cm): at touch-down, its worst change within 1 s after it
    (where the rigid ground made the estimate sink 0.5 m), the worst |error| after it, and how
    long after touch-down the log goes on."""
    from pyulog import ULog

    from tiltquad_px4.recording import read_recording

    lp = ULog(str(next(out.glob("*.ulg")))).get_dataset("vehicle_local_position").data
    t, z = lp["timestamp"] / 1e6, lp["z"]
    truth = read_recording(out / "bridge.mcap")["/truth/state"]
    airborne = np.flatnonzero(truth["z"] < -0.05)
    assert airborne.size, "the vehicle never took off"
    touch = truth["t"][airborne[-1]]
    after = t > touch
    err = z[after] - np.interp(t[after], truth["t"], truth["z"])
    first_s = t[after] < touch + 1.0
    return {"at_touch_down": float(err[0]),
            "change_1s": float(np.abs(err[first_s] - err[0]).max()),
            "worst": float(np.abs(err).max()), "logged_s": float(t[-1] - touch)}


def test_real_px4_height_estimate_after_landing(tmp_path):
    """Real PX4 lands on the legs: its height estimate does not sink at touch-down (the rigid
    ground and the last-step IMU made it sink 0.5 m within 1 s) and stays near the truth.

    The GPS error is white (``--gps-correlation-time 0``): the default 30 s correlated GPS
    error moves PX4's estimate in the air and on the ground alike. What remains is the
    barometer-driven estimate error of the air, carried through the touch-down (up to about
    0.1 m with the vehicle's 5 Pa barometer noise).
    """
    import os
    import subprocess
    import sys

    build = px4_build()
    out = tmp_path / "touchdown"
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "sitl", "run", "--px4", build,
                        "--maneuver", "hover", "--out", str(out), "--no-report",
                        "--gps-correlation-time", "0",
                        "--instance", os.environ.get("TILTQUAD_PX4_INSTANCE", "0")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    e = height_error_after_touch_down(out)
    assert e["logged_s"] > 2.0                        # PX4 logged the vehicle landed
    assert e["change_1s"] <= 0.05, e                  # no sink at touch-down
    assert e["worst"] <= 0.15, e
