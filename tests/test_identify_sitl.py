"""End to end on real PX4 SITL: the bridge flies a changed vehicle while PX4 flies the nominal
ALIV3 airframe (logging its allocator outputs at full rate), ``sitl run --maneuver
identification``; ``model identify`` on the bridge's recording recovers the changes, and on
PX4's own ULog it either does too or refuses with the quantity named.

Needs a PX4 SITL build: set ``TILTQUAD_PX4_BUILD`` to its ``build/px4_sitl_default``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.test_identify_truth import TOLERANCE, changed_vehicle
from tiltquad_px4.cli import main
from tiltquad_px4.model.vehicle import load_vehicle

BUILD = os.environ.get("TILTQUAD_PX4_BUILD", "")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (BUILD and (Path(BUILD) / "bin" / "px4").is_file()),
                       reason="TILTQUAD_PX4_BUILD does not point at a PX4 SITL build"),
]


@pytest.mark.timeout(1200)
def test_identification_flight_on_real_px4(tmp_path, capsys) -> None:
    truth = changed_vehicle(11, tmp_path / "changed.toml")
    airframe = tmp_path / "14100_aliv3"
    nominal = (REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3").read_text()
    airframe.write_text(nominal + "param set SDLOG_PROFILE 17\n")
    out = tmp_path / "flight"
    assert main(["sitl", "run", "--px4", BUILD, "--maneuver", "identification", "--vehicle",
                 str(tmp_path / "changed.toml"), "--airframe", str(airframe), "--instance",
                 "5", "--out", str(out), "--no-report"]) == 0
    assert main(["model", "identify", str(out / "bridge.mcap"), "--out",
                 str(tmp_path / "bridge.toml"), "--report", str(tmp_path / "rb")]) == 0
    values = json.loads((tmp_path / "rb" / "identification.json").read_text())["values"]
    for name, tol in TOLERANCE.items():
        assert abs(values[name]["value"] / truth[name] - 1) <= tol, (name, values[name])
    capsys.readouterr()
    ulog = next(out.glob("*.ulg"))
    code = main(["model", "identify", str(ulog), "--out", str(tmp_path / "ulog.toml")])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err
    if code == 2:
        assert err.strip().splitlines()[-1].startswith("tiltquad-px4: error: ")
    else:
        kt = load_vehicle(tmp_path / "ulog.toml").rotors[0].propeller.kt
        assert abs(kt / truth["KT"] - 1) <= TOLERANCE["KT"]
