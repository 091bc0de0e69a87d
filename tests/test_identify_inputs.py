"""``model identify`` / ``model validate`` on logs that cannot serve, and the scenario
format's actuator excitation: every refusal is one line naming the file or quantity, exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tiltquad_px4.cli import main
from tiltquad_px4.errors import UserError
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.recording import Recorder
from tiltquad_px4.sim.scenarios import Excitation, load_scenario, parse_scenario
from tiltquad_px4.sim.simulator import Simulation


def identify_error(capsys, *argv: str) -> str:
    """Run ``model identify`` expecting exit status 2; its one-line message."""
    assert main(["model", "identify", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("tiltquad-px4: error:") and "Traceback" not in "".join(err)
    return err[-1]


def test_real_logs_of_other_vehicles_are_refused_naming_the_class(shared_dir, capsys,
                                                                  tmp_path) -> None:
    logs = shared_dir / "data" / "logs"
    seen = 0
    for name in ("px4ulogtests__14_19_29.ulg", "pyulog__sample_px4_events.ulg",
                 "pyulog__sample_log_small.ulg", "uavlogviewer__vtol.tlog"):
        msg = identify_error(capsys, str(logs / name), "--out", str(tmp_path / "x.toml"))
        assert name in msg and "another vehicle class" in msg and "motor1" in msg, msg
        seen += 1
    msg = identify_error(capsys, str(logs / "rosbag2__talker.mcap"), "--out",
                         str(tmp_path / "x.toml"))
    assert "no actuator outputs" in msg
    assert seen == 4 and not (tmp_path / "x.toml").exists()


def _record(tmp_path: Path, scenario_toml: str, drop: tuple[str, ...] = ()) -> Path:
    """Simulate a scenario into an MCAP, leaving out the channels ``drop``."""
    import tomllib

    sc = parse_scenario(tomllib.loads(scenario_toml), "test")
    sim = Simulation(load_vehicle("aliv3"), sc, seed=3)
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "run.mcap"
    from tiltquad_px4.sim.run import SIM_CHANNELS

    with Recorder(path, metadata={"vehicle": "aliv3", "scenario": sc.name},
                  extra_channels=SIM_CHANNELS) as rec:
        sim.run(lambda ch, t, m: None if ch in drop else rec.write(ch, t, m))
    return path


def test_a_log_without_imu_is_refused(tmp_path, capsys) -> None:
    path = _record(tmp_path, 'name = "short"\nduration = 2.0\n', drop=("/sensors/imu",))
    msg = identify_error(capsys, str(path), "--out", str(tmp_path / "x.toml"))
    assert "no IMU data" in msg and str(path) in msg


def test_a_log_without_excitation_is_refused_naming_the_actuator(tmp_path, capsys) -> None:
    path = _record(tmp_path, 'name = "hover"\nduration = 24.0\n')
    msg = identify_error(capsys, str(path), "--out", str(tmp_path / "x.toml"))
    assert "the logs do not excite it" in msg and "motor1" in msg
    # too short: less airborne time than identification needs
    short = _record(tmp_path / "s", 'name = "hover"\nduration = 8.0\n')
    msg = identify_error(capsys, str(short), "--out", str(tmp_path / "x.toml"))
    assert "airborne" in msg


def test_a_truncated_log_is_identified_from_its_readable_part_and_says_so(tmp_path,
                                                                          capsys) -> None:
    toml = load_scenario("identification")
    assert toml.excitations and toml.duration >= 60
    assert main(["sim", "run", "identification", "--out", str(tmp_path / "run"),
                 "--no-plots"]) == 0
    data = (tmp_path / "run" / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "x.toml"
    assert main(["model", "identify", str(cut), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "note: cut.mcap:" in err and "readable part" in err
    head = out.read_text().splitlines()[:4]
    assert any("readable part" in line for line in head)
    # the nominal vehicle flew: its values come back
    v = load_vehicle(out)
    assert v.rotors[0].propeller.kt == pytest.approx(1.105e-5, rel=0.01)
    # cut inside the first seconds: nothing left to identify
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[: len(data) // 20])
    assert main(["model", "identify", str(tiny), "--out", str(out)]) == 2


def test_validate_refuses_a_foreign_log(shared_dir, capsys) -> None:
    log = shared_dir / "data" / "logs" / "pyulog__sample_px4_events.ulg"
    assert main(["model", "validate", str(log)]) == 2
    assert "another vehicle class" in capsys.readouterr().err


def _scenario(extra: str) -> str:
    return 'name = "x"\nduration = 10.0\n[[excitation]]\n' + extra


@pytest.mark.parametrize("extra, where", [
    ('actuator = "motor1"\nstart = 1.0\nwidth = 0.2\namplitude_us = 250.0\n', "amplitude_us"),
    ('actuator = "motor1"\nstart = 11.0\nwidth = 0.2\namplitude_us = 20.0\n', "start"),
    ('actuator = "motor1"\nstart = 1.0\nwidth = 0.0\namplitude_us = 20.0\n', "width"),
    ('actuator = "motor1"\nstart = 1.0\nwidth = 0.5\namplitude_us = 20.0\nrepeat = 3\n'
     'period = 0.8\n', "period"),
    ('actuator = "motor1"\nstart = 1.0\nwidth = 0.5\namplitude_us = 20.0\nkind = "step"\n',
     "kind"),
    ('start = 1.0\nwidth = 0.5\namplitude_us = 20.0\n', "actuator"),
    ('actuator = "motor1"\nstart = 1.0\nwidth = 0.5\namplitude_us = 20.0\nshape = 1\n',
     "shape"),
])
def test_bad_excitations_are_refused_naming_the_key(extra: str, where: str) -> None:
    import tomllib

    with pytest.raises(UserError, match=rf"excitation\[0\]\.{where}"):
        parse_scenario(tomllib.loads(_scenario(extra)), "bad.toml")


def test_an_unknown_actuator_is_refused_with_the_vehicle_s_names() -> None:
    import tomllib

    sc = parse_scenario(tomllib.loads(_scenario(
        'actuator = "servo9"\nstart = 1.0\nwidth = 0.2\namplitude_us = 20.0\n')), "x.toml")
    with pytest.raises(UserError, match="servo9.*not an actuator of vehicle aliv3.*theta4"):
        Simulation(load_vehicle("aliv3"), sc)


def test_doublet_and_chirp_shapes() -> None:
    d = Excitation("motor1", "doublet", 1.0, 0.2, 25.0, repeat=2, period=5.0)
    t = np.array([0.99, 1.0, 1.19, 1.21, 1.39, 1.41, 6.1, 6.3, 11.1])
    assert [d.offset(x) for x in t] == [0, 25, 25, -25, -25, 0, 25, -25, 0]
    c = Excitation("phi2", "chirp", 0.0, 4.0, 10.0, f0_hz=0.5, f1_hz=2.5)
    ts = np.linspace(0, 3.999, 4000)
    y = np.array([c.offset(x) for x in ts])
    assert np.abs(y).max() == pytest.approx(10.0, abs=0.01) and c.offset(4.0) == 0.0
    # the instantaneous frequency rises from f0 to f1: zero crossings closer at the end
    zc = ts[1:][np.diff(np.sign(y)) != 0]
    assert np.diff(zc)[-1] < 0.5 * np.diff(zc)[0]


def test_the_identification_scenario_excites_every_actuator_in_the_simulator(tmp_path) -> None:
    sc = load_scenario("identification")
    names = {e.actuator for e in sc.excitations}
    assert names == set(load_vehicle("aliv3").actuator_names)
    assert {s.signal for s in sc.steps} == {"roll", "pitch", "yaw"}
