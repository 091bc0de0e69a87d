"""Vehicle description: loading, TOML round trip and bad-input messages."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.vehicle import load_vehicle, parse_vehicle, vehicle_to_toml

from .conftest import DATA


def test_aliv3_values_match_parameter_sheet(aliv3):
    assert aliv3.mass == 1.903
    assert list(aliv3.inertia.diagonal()) == [0.0367, 0.0262, 0.0504]
    assert aliv3.actuator_names == ["motor1", "motor2", "motor3", "motor4",
                                    "phi2", "phi4", "theta2", "theta4"]
    # rotor 1 front, 2 left, 3 back, 4 right; 1 and 3 spin opposite, so do 2 and 4 (2.4.1)
    assert [r.position for r in aliv3.rotors] == [(0.3, 0, 0), (0, -0.3, 0), (-0.3, 0, 0),
                                                 (0, 0.3, 0)]
    spins = [r.spin for r in aliv3.rotors]
    assert spins[0] != spins[2] and spins[1] != spins[3]
    s = aliv3.servos[0]
    assert s.gain == pytest.approx(1.0472 / 500, rel=1e-4)  # 60 deg per 500 us
    assert s.rate_limit == pytest.approx(4.55, rel=1e-3)  # 0.23 s / 60 deg


def test_toml_round_trip(aliv3):
    text = vehicle_to_toml(aliv3)
    doc = tomllib.loads(text)
    assert doc["mass"] == 1.903
    assert parse_vehicle(doc, "round-trip") == aliv3


@pytest.mark.parametrize("name", ["quad_all_tilt_y.toml", "tricopter_yaw_servo.toml"])
def test_other_vehicles_load_and_round_trip(name):
    v = load_vehicle(DATA / name)
    assert parse_vehicle(tomllib.loads(vehicle_to_toml(v)), "rt") == v


def _broken(tmp_path: Path, old: str, new: str) -> Path:
    text = (DATA / "quad_all_tilt_y.toml").read_text()
    assert old in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    ("old", "new", "key", "problem"),
    [
        ("mass = 1.5", "mass = 1.5\nwingspan = 3", "wingspan", "unknown key"),
        ("mass = 1.5\n", "", "mass", "missing key"),
        ("mass = 1.5", 'mass = "heavy"', "mass", "must be a number"),
        ("mass = 1.5", "mass = 0", "mass", "must be > 0"),
        ("mass = 1.5", "mass = -2.0", "mass", "must be > 0"),
        ("inertia = [0.02, 0.02, 0.04]", "inertia = [0.02, 0.0, 0.04]", "inertia",
         "positive definite"),
        ("angle_max_deg = 45.0", "angle_max_deg = -45.0", "servos.tilt1.angle_max_deg",
         "servo range is empty"),
        ('servo = "tilt3"', 'servo = "tilt9"', "rotors[2].tilts[0].servo",
         "no servo named 'tilt9'"),
        ('spin = "cw"', 'spin = "sideways"', "rotors[0].spin", "must be one of"),
        ("position = [0.25, 0.0, 0.0]", "position = [0.25, 0.0]", "rotors[0].position",
         "list of 3"),
        ("kt = 1.0e-5", "kt = true", "propellers.p9.kt", "must be a number"),
    ],
)
def test_bad_vehicle_files_are_refused_naming_file_and_key(tmp_path, old, new, key, problem):
    path = _broken(tmp_path, old, new)
    with pytest.raises(UserError) as exc:
        load_vehicle(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and problem in msg


def test_not_toml_and_missing_file(tmp_path):
    p = tmp_path / "garbage.toml"
    p.write_text("mass = = 3\n")
    with pytest.raises(UserError, match="not valid TOML.*line 1"):
        load_vehicle(p)
    with pytest.raises(UserError, match="no such vehicle file"):
        load_vehicle(tmp_path / "nope.toml")


def test_cli_bad_vehicle_exits_2_without_traceback(tmp_path):
    path = _broken(tmp_path, "mass = 1.5", "mass = 0")
    proc = subprocess.run(
        [sys.executable, "-m", "tiltquad_px4", "model", "show", "--vehicle", str(path)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"{path}: mass: must be > 0" in proc.stderr


def test_cli_show_toml_loads_back(tmp_path, aliv3):
    proc = subprocess.run(
        [sys.executable, "-m", "tiltquad_px4", "model", "show", "--vehicle", "aliv3", "--toml"],
        capture_output=True, text=True, check=True,
    )
    p = tmp_path / "copy.toml"
    p.write_text(proc.stdout)
    assert load_vehicle(p) == aliv3
