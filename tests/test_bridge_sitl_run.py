"""``tiltquad-px4 sitl run`` end to end over real TCP/UDP on loopback, with the PX4 TEST
STAND-IN as ``bin/px4`` of a SITL build folder: the generated modern airframe, take-off to
2 m, hover 10 s within 0.2 m, the thesis' yaw manoeuvre (offboard attitude), land; PX4's
ULog and our MCAP are left in --out."""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from tests.px4_standin.harness import REPO, fake_build, sitl_run
from tiltquad_px4.recording import read_recording

MODERN = REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"


def check_flight(out: Path, maneuver: str) -> dict:
    run = json.loads((out / "run.json").read_text())
    f = run["flight"]
    assert f["landed"] and f["maneuver"] == maneuver
    ph = f["phases"]
    truth = read_recording(out / "bridge.mcap")["/truth/state"]
    t, height = truth["t"], -truth["z"]
    hover = (t > ph["takeoff_done"] + 1.0) & (t < ph["hover_done"])
    assert ph["hover_done"] - ph["takeoff_done"] >= 10.0
    assert np.abs(height[hover] - 2.0).max() <= 0.2            # hover 10 s within 0.2 m
    assert f["hover_altitude_error_max_m"] <= 0.2
    assert height.max() < 2.5 and abs(truth["z"][-1]) < 1e-3   # landed, on its legs
    controls = read_recording(out / "bridge.mcap")["/px4/actuator_controls"]
    assert controls["mode"][-1] == 1 and 129 in set(controls["mode"])   # armed, then disarmed
    assert len(run["ulog"]) == 1
    b = run["bridge"][0]
    assert b["end_reason"] == "PX4 disconnected" and b["stalls"] == 0
    assert b["link"]["bad_data"] == 0 and b["replies"] > 0
    # one thread's CPU time cannot exceed the wall time it ran for
    assert 0 < b["cpu_us_per_step"] <= 1e6 * b["wall_time_s"] / b["steps"]
    ulog = ULog(run["ulog"][0])
    arming = ulog.get_dataset("vehicle_status").data["arming_state"]
    assert 2 in arming and arming[-1] == 1
    return run


def test_sitl_run_modern_airframe_yaw_manoeuvre(tmp_path):
    """No --airframe: the run generates the vehicle's SITL airframe for the build's PX4
    generation (no etc/mixers/: v1.14+), the same bytes as the committed one, and flies it."""
    build = fake_build(tmp_path / "build")
    out = tmp_path / "out"
    r = sitl_run(tmp_path, "--px4", str(build), "--maneuver", "yaw",
                 "--out", str(out), "--client", "pymavlink")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "no --airframe: generated the modern SITL airframe of vehicle aliv3" in r.stderr
    used = out / "airframe" / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"
    assert used.read_bytes() == MODERN.read_bytes()
    run = check_flight(out, "yaw")
    assert run["airframe"] == str(used)
    # PX4's log/<date>/<time>.ulg, the same name every lockstep run, kept as DIR/<DIR>.ulg
    assert run["ulog"] == [str(out / f"{out.name}.ulg")]
    assert re.fullmatch(r"log/\d{4}-\d\d-\d\d/\d\d_\d\d_\d\d\.ulg", run["ulog_px4_names"][0])
    assert run["outcome"] == "landed" and run["exit_code"] == 0
    assert set(run["files"]) == {str(out / n) for n in (
        f"{out.name}.ulg", "bridge.mcap", "px4-console.log", "report/index.html", "run.json")} | {
        str(used)}
    # the flight report ('log report') of both logs, PX4's ULog and our MCAP
    assert run["report"] == str(out / "report" / "index.html")
    logs = json.loads((out / "report" / "metrics.json").read_text())["logs"]
    assert sorted(Path(e["file"]).suffix for e in logs) == [".mcap", ".ulg"]
    for e in logs:
        assert e["error"] is None and (out / "report" / e["report"]).is_file()
    ulog = next(e["metrics"] for e in logs if e["file"].endswith(".ulg"))
    assert ulog["segments"]["armed"] and ulog["integrity"]["ok"]
    lockstep = next(e["metrics"] for e in logs if e["file"].endswith(".mcap"))["lockstep"]
    bridge = run["bridge"][0]
    assert abs(lockstep["replies"] - bridge["replies"]) <= 1      # the session's own count
    assert abs(lockstep["steps"] - bridge["steps"]) <= 1
    if "private network namespace" in r.stderr:
        assert run["network_namespace"] is True
    else:
        assert "cannot create a private network namespace" in r.stderr
    # the yaw manoeuvre: +90 deg, back, then the full turn in 90 deg steps (thesis 5.3)
    yaw = run["flight"]["yaw_tracking"]
    base = yaw[1]["yaw_ref_deg"]                        # the "back to 0 deg" step
    assert [round(y["yaw_ref_deg"] - base) % 360 for y in yaw] == [90, 0, 90, 180, 270, 0]
    assert max(y["yaw_error_end_deg"] for y in yaw) < 10.0    # 1 s steps of 90 deg
    assert yaw[-1]["yaw_error_end_deg"] < 3.0 and yaw[1]["yaw_error_end_deg"] < 3.0
    truth = read_recording(out / "bridge.mcap")["/truth/state"]
    turned = np.unwrap(truth["yaw"])
    assert math.degrees(turned.max() - turned.min()) > 350.0     # a full turn happened
    assert "/bridge/lockstep" in read_recording(out / "bridge.mcap")
    console = (out / "px4-console.log").read_text()
    assert "14100_aliv3" in console                     # PX4 found our airframe by its number


@pytest.mark.skipif(subprocess.run(["true"]).returncode != 0, reason="no shell")
def test_px4_command_line_shape(tmp_path):
    from sitl_bridge.px4run import Px4Build, px4_command

    build = Px4Build.locate(fake_build(tmp_path / "b"))
    cmd = px4_command(build, tmp_path / "w", 3)
    assert cmd[1:] == ["-d", "-i", "3", "-w", str(tmp_path / "w"), "-s",
                       "etc/init.d-posix/rcS", str(tmp_path / "w" / "etc")]


def test_without_airframe_a_v113_build_gets_the_legacy_airframe_and_its_mixer(tmp_path):
    """A build with etc/mixers/ is PX4 <= v1.13: the generated airframe is the legacy SITL one
    (MIXER tilt_quad_main8) and its 8-output main mixer goes with it."""
    from sitl_bridge.px4run import Px4Build
    from sitl_bridge.run import generated_airframe

    root = fake_build(tmp_path / "build")
    build = Px4Build.locate(root)
    assert not build.legacy
    (root / "etc" / "mixers").mkdir()
    assert build.legacy
    said = []
    airframe, mixers = generated_airframe("aliv3", False, build, tmp_path / "gen", said.append)
    assert "generated the legacy SITL airframe" in said[0] and "PX4 <= v1.13" in said[0]
    legacy = REPO / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3"
    assert airframe.path.read_bytes() == legacy.read_bytes()
    assert (airframe.autostart, airframe.model, airframe.mixer) == (14100, "aliv3",
                                                                    "tilt_quad_main8")
    assert [m.name for m in mixers] == ["tilt_quad_main8.main.mix"]
    assert mixers[0].read_bytes() == (REPO / "mixers" / "tilt_quad_main8.main.mix").read_bytes()
