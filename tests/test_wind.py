"""Wind and body drag: the drag formula at trim, the Dryden forms of MIL-F-8785C (variance,
spectrum, scale lengths), the 1-cosine gust, and the validation of [drag] and [wind] tables."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.dynamics import Plant, drag_force
from tiltquad_px4.model.linear import hover_trim
from tiltquad_px4.model.vehicle import Drag, load_vehicle, parse_vehicle, vehicle_to_dict
from tiltquad_px4.model.wind import Wind, dryden_lengths, dryden_sigmas, wind_series
from tiltquad_px4.sim.scenarios import parse_scenario

FT = 0.3048


def test_steady_wind_at_trim_gives_the_drag_formula(aliv3):
    """Hovering at rest in a 3 m/s wind from the north: the air moves south, the body feels
    -1/2 rho cd A_x |u| u along x with u = +3 m/s, and accelerates by that over the mass."""
    rho, cd, ax = aliv3.drag.air_density, aliv3.drag.cd, aliv3.drag.area[0]
    expected = -0.5 * rho * cd * ax * 3.0 * 3.0
    f = drag_force(aliv3, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([-3.0, 0, 0]))
    assert f[0] == pytest.approx(expected, rel=1e-12)
    assert f[1] == 0.0 and f[2] == 0.0
    trim = hover_trim(aliv3)
    plant = Plant(aliv3)
    plant.reset(position=(0.0, 0.0, -1.0), trim=trim)
    plant.set_wind(np.array([-3.0, 0.0, 0.0]))
    plant.step(trim.pwm, 1)
    assert plant.acceleration[0] == pytest.approx(expected / aliv3.mass, rel=1e-3)
    # the same wind from the east pushes the body west, along -y with A_y
    f = drag_force(aliv3, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0, -3.0, 0]))
    assert f[1] == pytest.approx(-0.5 * rho * cd * aliv3.drag.area[1] * 9.0, rel=1e-12)


def test_calm_hover_trim_does_not_depend_on_drag(aliv3):
    no_drag = dataclasses.replace(aliv3, drag=Drag())
    a, b = hover_trim(aliv3), hover_trim(no_drag)
    np.testing.assert_array_equal(a.pwm, b.pwm)
    plant = Plant(aliv3)
    plant.reset(trim=a, position=(0.0, 0.0, -1.0))
    plant.step(a.pwm, 1)
    ref = Plant(no_drag)
    ref.reset(trim=b, position=(0.0, 0.0, -1.0))
    ref.step(b.pwm, 1)
    np.testing.assert_array_equal(plant.state, ref.state)


def test_dryden_low_altitude_scales_follow_mil_f_8785c():
    h_ft = 50.0
    su, sv, sw = dryden_sigmas(10.0, h_ft * FT)
    assert sw == pytest.approx(1.0)                    # 0.1 W20
    assert su == pytest.approx(1.0 / (0.177 + 0.000823 * 50.0) ** 0.4) and sv == su
    lu, lv, lw = dryden_lengths(h_ft * FT)
    assert lw == pytest.approx(50.0 * FT)
    assert lu == pytest.approx(50.0 / (0.177 + 0.000823 * 50.0) ** 1.2 * FT) and lv == lu
    # below 10 ft the model's lower bound holds
    assert dryden_lengths(0.5) == dryden_lengths(10 * FT)


def _psd_u(w, sigma, L, V):
    return sigma ** 2 * 2 * L / (math.pi * V) / (1 + (L * w / V) ** 2)


def _psd_w(w, sigma, L, V):
    x = (L * w / V) ** 2
    return sigma ** 2 * L / (math.pi * V) * (1 + 3 * x) / (1 + x) ** 2


def test_dryden_series_have_the_standards_variance_and_spectrum():
    """A long series of each component against sigma^2 and the Dryden spectra (one-sided,
    rad/s) written out here from MIL-F-8785C."""
    wind = Wind(speed=5.0, from_deg=0.0, turbulence=True, altitude=15 * FT)
    dt, n = 0.025, 400_000
    s = wind_series(wind, n, dt, np.random.default_rng(1))
    su, _, sw = dryden_sigmas(5.0, 15 * FT)
    lu, _, lw = dryden_lengths(15 * FT)
    u = s[:, 0] - s[:, 0].mean()                    # along the wind (from the north: x)
    v = s[:, 1]
    w = s[:, 2]
    assert s[:, 0].mean() == pytest.approx(-5.0, abs=0.1)
    assert np.var(u) == pytest.approx(su ** 2, rel=0.08)
    assert np.var(v) == pytest.approx(su ** 2, rel=0.08)
    assert np.var(w) == pytest.approx(sw ** 2, rel=0.08)
    f, pu = welch(u, fs=1 / dt, nperseg=8192)
    _, pw = welch(w, fs=1 / dt, nperseg=8192)
    om = 2 * math.pi * f
    # Welch gives a one-sided density per Hz; per rad/s divide by 2 pi
    band = (om > 0.05) & (om < 5.0)
    ratio_u = (pu[band] / (2 * math.pi)) / _psd_u(om[band], su, lu, 5.0)
    ratio_w = (pw[band] / (2 * math.pi)) / _psd_w(om[band], sw, lw, 5.0)
    assert np.median(ratio_u) == pytest.approx(1.0, abs=0.1)
    assert np.median(ratio_w) == pytest.approx(1.0, abs=0.1)


def test_one_cosine_gust_shape_and_direction():
    wind = Wind(gust_speed=3.0, gust_from_deg=90.0, gust_start=1.0, gust_duration=2.0)
    s = wind_series(wind, 201, 0.02, np.random.default_rng(0))
    t = np.arange(201) * 0.02
    assert np.all(s[t < 1.0 - 1e-9] == 0.0) and np.all(s[t > 3.0 + 1e-9] == 0.0)
    mid = int(round(2.0 / 0.02))
    # from the east: the air moves west, -y
    assert s[mid, 1] == pytest.approx(-3.0) and s[mid, 0] == pytest.approx(0.0, abs=1e-12)
    quarter = int(round(1.5 / 0.02))
    assert s[quarter, 1] == pytest.approx(-1.5)


def test_drag_table_is_validated_and_round_trips(aliv3):
    doc = vehicle_to_dict(aliv3)
    assert parse_vehicle(doc, "x.toml") == aliv3
    bad = dict(doc, drag={**doc["drag"], "cd": -1.0})
    with pytest.raises(UserError, match=r"drag\.cd.*>= 0"):
        parse_vehicle(bad, "x.toml")
    bad = dict(doc, drag={**doc["drag"], "spam": 1.0})
    with pytest.raises(UserError, match=r"drag\.spam.*unknown"):
        parse_vehicle(bad, "x.toml")
    no_drag = {k: v for k, v in doc.items() if k != "drag"}
    assert parse_vehicle(no_drag, "x.toml").drag == Drag()
    assert load_vehicle("aliv3").drag.area == (0.03, 0.03, 0.05)


@pytest.mark.parametrize("table, needle", [
    ({"speed": -1.0}, r"wind\.speed: must be >= 0"),
    ({"spam": 1.0}, r"wind\.spam: unknown key"),
    ({"turbulence": 1}, r"wind\.turbulence: expected true or false"),
    ({"gust_speed": 2.0, "gust_start": 50.0}, r"wind\.gust_start: 50 s is outside"),
    ({"gust_duration": 0.0}, r"wind\.gust_duration: must be > 0"),
])
def test_bad_wind_tables_name_the_key(table, needle):
    with pytest.raises(UserError, match=needle):
        parse_scenario({"name": "w", "duration": 10.0, "wind": table}, "w.toml")


def test_scenario_wind_table_is_read():
    sc = parse_scenario({"name": "w", "duration": 10.0, "wind": {
        "speed": 3.0, "from_deg": 90.0, "turbulence": True, "gust_speed": 2.0,
        "gust_start": 5.0}}, "w.toml")
    assert sc.wind == Wind(speed=3.0, from_deg=90.0, turbulence=True, gust_speed=2.0,
                           gust_from_deg=90.0, gust_start=5.0)
