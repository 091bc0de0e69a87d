"""The companion's safety against real PX4 SITL (``TILTQUAD_PX4_BUILD`` = a PX4 >= v1.14
build folder, e.g. PX4-Autopilot/build/px4_sitl_default; skipped without it).

- SIGKILL the companion 2 s into the 2 m y step (the servos deflected to move the vehicle
  sideways): PX4 declares offboard loss after COM_OF_LOSS_T and holds (COM_OBL_RC_ACT 5);
  the vehicle stays within 2 m of where it was and never tilts beyond 30 deg, the servos keep
  their last value while armed (Actuator Set outputs, ``FunctionActuatorSet.hpp``) and are at
  the trim once disarmed (PWM_MAIN_DISn);
- PX4 leaves OFFBOARD at the same moment (the script switches it to Hold): the companion,
  still running, returns its servos to trim within PX4's 1 s HEARTBEAT period (how it learns
  of the mode) and a few cycles.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BUILD = os.environ.get("TILTQUAD_PX4_BUILD")
pytestmark = [pytest.mark.px4, pytest.mark.slow, pytest.mark.timeout(900),
              pytest.mark.skipif(not BUILD, reason="TILTQUAD_PX4_BUILD is not set")]
#: 20 s after engaging the companion's steps reach the y step (x out and back, 10 s each)
Y_STEP_S = 20.0
TRIM_US = 1500.0               # aliv3.toml: every servo's pwm_trim


def _fly(out: Path, *extra: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "sitl", "run", "--px4", BUILD,
                        "--maneuver", "level-translation", "--companion", "--instance", "3",
                        "--out", str(out), "--no-report", "--timeout", "800", *extra],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["flight"]["landed"]
    return json.loads((out / "translation.json").read_text())["companion"]["safety"]


def test_killing_the_companion_mid_translation_leaves_px4_holding(tmp_path):
    f = _fly(tmp_path / "kill", "--kill-companion-at", repr(Y_STEP_S + 2.0))
    assert f["event"] == "killed" and f["observed_s"] >= 10.0
    deflected = [abs(u - TRIM_US) for u in f["servo_us_at_event"][:2]]   # phi2, phi4
    assert min(deflected) >= 20.0, f            # killed while the servos pushed sideways
    assert f["max_distance_m"] <= 2.0 and f["max_tilt_deg"] <= 30.0, f
    # PX4 keeps the last DO_SET_ACTUATOR value (commands sent just before the kill may
    # still arrive: compare from 0.5 s on) until it disarms
    held = f["servo_us_end_of_watch"][:2]
    assert held == pytest.approx(f["servo_us_after_0_5_s"][:2], abs=1)
    assert min(abs(u - TRIM_US) for u in held) >= 20.0, f
    assert f["servo_us_last"] == pytest.approx([TRIM_US] * 4, abs=2)


def test_px4_leaving_offboard_returns_the_servos_to_trim(tmp_path):
    f = _fly(tmp_path / "leave", "--leave-offboard-at", repr(Y_STEP_S + 2.0))
    assert f["event"] == "left_offboard"
    assert min(abs(u - TRIM_US) for u in f["servo_us_at_event"][:2]) >= 20.0, f
    # the companion learns of the mode from PX4's HEARTBEAT, sent at 1 Hz: trim within
    # one heartbeat period and a few cycles
    assert f["servo_trim_after_s"] is not None and f["servo_trim_after_s"] <= 1.2, f
    assert f["max_distance_m"] <= 2.0 and f["max_tilt_deg"] <= 30.0, f
