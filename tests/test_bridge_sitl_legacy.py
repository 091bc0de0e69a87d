"""``sitl run`` with the generated legacy (PX4 v1.13) airframe and its 8-output main mixer,
the attitude-step doublets flown through MAVSDK (gRPC, package mavsdk-grpc) against the PX4
TEST STAND-IN, which loads the mixer from etc/mixers/ as v1.13's rc.interface does and sends
legacy controls (motors (pwm-1000)/1000, others (pwm-1500)/500)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from tests.px4_standin.harness import REPO, fake_build, sitl_run
from tests.test_bridge_sitl_run import check_flight
from tiltquad_px4.recording import read_recording

LEGACY = REPO / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3"
MIXER = REPO / "mixers" / "tilt_quad_main8.main.mix"
HAVE_MAVSDK = importlib.util.find_spec("mavsdk_grpc") is not None


@pytest.mark.skipif(not HAVE_MAVSDK, reason="mavsdk-grpc not installed (extra 'sitl')")
def test_sitl_run_legacy_airframe_with_mavsdk(tmp_path):
    build = fake_build(tmp_path / "build")
    out = tmp_path / "out"
    r = sitl_run(tmp_path, "--px4", str(build), "--airframe", str(LEGACY), "--mixer", str(MIXER),
                 "--maneuver", "attitude-steps", "--out", str(out), "--client", "mavsdk",
                 "--no-report")
    assert r.returncode == 0, r.stderr[-3000:]
    run = check_flight(out, "attitude-steps")
    assert run["flight"]["client"] == "mavsdk" and run["report"] is None
    # the doublets, offboard through MAVSDK: each step reached by its end, and the opposite
    # step takes out the speed the first built up (single 10 deg steps of 3 s left the
    # vehicle coasting at 5 m/s, 15-17 m away by the end of the steps)
    steps = run["flight"]["yaw_tracking"]
    ends = [(round(x["roll_end_deg"]), round(x["pitch_end_deg"])) for x in steps]
    for (roll, pitch), ref in zip(ends, [(10, 0), (-10, 0), (0, 0), (0, 10), (0, -10), (0, 0)]):
        assert abs(roll - ref[0]) <= 2 and abs(pitch - ref[1]) <= 2, ends
    assert run["flight"]["offboard_excursion_max_m"] < 5.0
    console = (out / "px4-console.log").read_text()
    assert "etc/mixers/tilt_quad_main8.main.mix" in console      # loaded like v1.13
    c = read_recording(out / "bridge.mcap")["/px4/actuator_controls"]
    armed = np.asarray(c["controls"])[c["mode"] == 129]
    assert np.all(armed[:, 8:] == -1.0)               # v1.13: armed channels without mixer
    hover = armed[len(armed) // 2]
    assert hover[:4] == pytest.approx([0.62] * 4, abs=0.05)      # motors near hover thrust
    assert np.all(np.abs(hover[4:8]) < 0.5)                      # servos near centre


def test_legacy_airframe_without_its_mixer_is_refused(tmp_path):
    build = fake_build(tmp_path / "build")
    r = sitl_run(tmp_path, "--px4", str(build), "--airframe", str(LEGACY), "--no-netns")
    assert r.returncode == 2
    assert "sets MIXER tilt_quad_main8" in r.stderr and "--mixer" in r.stderr
