"""The whole companion (a subprocess, over real MAVLink UDP on 127.0.0.1) against the PX4
stand-in flying our simulator through the bridge: it waits for PX4, engages OFFBOARD once
airborne, translates 1 m on the tilt servos with a level core, and on its end returns the
servos to trim (the stand-in keeps Actuator Set values as PX4's FunctionActuatorSet does)."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from sitl_bridge import BridgeConfig
from tests.px4_standin.harness import REPO, BridgeThread, start_standin
from tiltquad_px4.recording import read_recording


@pytest.mark.timeout(180)
def test_companion_translates_on_the_servos_and_trims_at_the_end(aliv3, tmp_path):
    rec = tmp_path / "bridge.mcap"
    bt = BridgeThread(aliv3, BridgeConfig(port=0, speed=1.0, duration_s=34.0,
                                          stall_timeout_s=20.0, record_path=str(rec)))
    proc = start_standin(bt.port, tmp_path / "wd", PX4_STANDIN_MISSION="takeoff-hold",
                         PX4_STANDIN_SERVOS_ACTUATOR_SET="1")
    udp = 20000 + bt.port % 20000                # the stand-in's UDP offset (harness)
    log = tmp_path / "companion.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    comp = subprocess.run(
        [sys.executable, "-m", "tiltquad_px4", "companion", "--connect",
         f"udpin://127.0.0.1:{14540 + udp}", "--maneuver", "step-x", "--engage",
         "--duration", "26", "--record", str(log)],
        env=env, capture_output=True, text=True, timeout=120)
    bt.join(90.0)
    out, _ = proc.communicate(timeout=30)
    assert bt.error is None, f"{bt.error}\n{out}"
    assert comp.returncode == 0, comp.stderr
    err = comp.stderr
    assert "companion: waiting" in err and "asking PX4 for OFFBOARD" in err
    assert "companion: active" in err and "companion: trim" in err, err
    acks = int(err.rsplit(" actuator acks", 1)[0].rsplit(" ", 1)[1])
    assert acks > 100, err                       # every DO_SET_ACTUATOR acknowledged

    c = read_recording(log)
    state = c["/companion/state"]
    active = state["state"] == 2
    assert active.sum() > 50 * 8                 # at least 8 s of active control
    t_on = state["t"][active][0]
    t_off = state["t"][active][-1]
    ref = c["/reference"]
    x0 = ref["x"][0] - 1.0                       # step-x: 1 m north of the engage point

    b = read_recording(rec)
    truth = b["/truth/state"]
    t = truth["t"]
    sel = (t > t_on + 1.0) & (t < t_off)
    assert np.max(np.abs(np.degrees(truth["roll"][sel]))) < 3.0
    assert np.max(np.abs(np.degrees(truth["pitch"][sel]))) < 3.0
    late = (t > t_on + 8.0) & (t < t_off)
    assert abs(np.mean(truth["x"][late]) - (x0 + 1.0)) < 0.25, np.mean(truth["x"][late]) - x0
    servo = b["/actuators/pwm"]["servo_us"]
    ts = b["/actuators/pwm"]["t"]
    during = (ts > t_on + 1.0) & (ts < t_on + 4.0)
    # theta2, theta4 (servos 3, 4) carry the +x force: tilted, the same way, away from trim
    assert np.max(np.abs(servo[during, 2] - 1500.0)) > 10.0
    assert np.all(np.sign(servo[during, 2] - 1500.0) == np.sign(servo[during, 3] - 1500.0))
    after = ts > t_off + 1.0
    assert after.any() and np.allclose(servo[after], 1500.0, atol=1.0)
    assert not math.isnan(float(np.mean(truth["z"][late])))
