"""The whole companion (a subprocess, over real MAVLink UDP on 127.0.0.1) against the PX4
stand-in flying our simulator through the bridge: it waits for PX4, engages OFFBOARD once
airborne, translates 1 m on the tilt servos with a level core, and when the pilot selects
position mode it returns the servos to trim and stops commanding them (the stand-in keeps
Actuator Set values as PX4's FunctionActuatorSet does, so only the trim command brings them
back)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from sitl_bridge import BridgeConfig
from tests.px4_standin.harness import REPO, BridgeThread, start_standin
from tiltquad_px4.recording import read_recording

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402


def _pilot_selects_position_mode(port: int) -> None:
    """A ground station's DO_SET_MODE POSCTL to the stand-in's GCS link (18570 + offset)."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(3):
            s.sendto(mav.command_long_encode(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0).pack(mav),
                     ("127.0.0.1", port))
            time.sleep(0.05)


@pytest.mark.timeout(180)
def test_companion_translates_on_the_servos_and_gives_way_to_the_pilot(aliv3, tmp_path):
    rec = tmp_path / "bridge.mcap"
    bt = BridgeThread(aliv3, BridgeConfig(port=0, speed=1.0, duration_s=36.0,
                                          stall_timeout_s=20.0, record_path=str(rec)))
    proc = start_standin(bt.port, tmp_path / "wd", PX4_STANDIN_MISSION="takeoff-hold",
                         PX4_STANDIN_SERVOS_ACTUATOR_SET="1")
    udp = 20000 + bt.port % 20000                # the stand-in's UDP offset (harness)
    log = tmp_path / "companion.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    comp = subprocess.Popen(
        [sys.executable, "-m", "tiltquad_px4", "companion", "--connect",
         f"udpin://127.0.0.1:{14540 + udp}", "--maneuver", "step-x", "--engage",
         "--duration", "28", "--record", str(log)],
        env=env, stderr=subprocess.PIPE, text=True)
    lines: list[tuple[float, str]] = []
    reader = threading.Thread(target=lambda: lines.extend(
        (time.monotonic(), ln.rstrip()) for ln in comp.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + 100.0
    while not any("companion: active" in ln for _, ln in lines):
        assert time.monotonic() < deadline and comp.poll() is None, lines
        time.sleep(0.1)
    time.sleep(10.0)                              # 10 s of the 1 m step
    _pilot_selects_position_mode(18570 + udp)
    assert comp.wait(60) == 0
    reader.join(10)
    bt.join(90.0)
    out, _ = proc.communicate(timeout=30)
    assert bt.error is None, f"{bt.error}\n{out}"
    err = "\n".join(ln for _, ln in lines)
    states = [ln.split()[1] for _, ln in lines if ln.startswith("companion: ")
              and ln.split()[1] in ("waiting", "ready", "active", "trim", "stopped")]
    # waits for PX4, engages once airborne, gives way when the pilot leaves OFFBOARD (trim,
    # then no new OFFBOARD request), trims again and stops at --duration
    assert states[0] == "waiting" and "active" in states, err
    after = states[states.index("active"):]
    assert after[:3] == ["active", "trim", "ready"] and after[-1] == "stopped", err
    requests = [t for t, ln in lines if "asking PX4 for OFFBOARD" in ln]
    t_active = next(t for t, ln in lines if "companion: active" in ln)
    assert requests and max(requests) < t_active, err
    acks = int(err.rsplit(" actuator acks", 1)[0].rsplit(" ", 1)[1])
    assert acks > 100, err                       # every DO_SET_ACTUATOR acknowledged

    c = read_recording(log)
    state = c["/companion/state"]
    active = state["state"] == 2
    assert active.sum() > 50 * 8                 # about 10 s of active control
    t_on, t_off = state["t"][active][0], state["t"][active][-1]
    x0 = c["/reference"]["x"][0] - 1.0           # step-x: 1 m north of the engage point

    b = read_recording(rec)
    truth = b["/truth/state"]
    t = truth["t"]
    # the bridge's clock and the companion's differ by their start: align on the engage
    t_on_b = t[np.argmax(np.abs(b["/actuators/pwm"]["servo_us"][:, 2] - 1500.0) > 3.0)]
    shift = t_on_b - t_on
    sel = (t > t_on_b + 1.0) & (t < t_off + shift)
    assert np.max(np.abs(np.degrees(truth["roll"][sel]))) < 2.0
    assert np.max(np.abs(np.degrees(truth["pitch"][sel]))) < 2.0
    late = (t > t_on_b + 8.0) & (t < t_off + shift)
    assert abs(np.mean(truth["x"][late]) - (x0 + 1.0)) < 0.25, np.mean(truth["x"][late]) - x0
    servo = b["/actuators/pwm"]["servo_us"]
    ts = b["/actuators/pwm"]["t"]
    during = (ts > t_on_b + 0.2) & (ts < t_on_b + 3.0)
    # theta2, theta4 (servos 3, 4) carry the +x force: tilted, the same way, away from trim
    assert np.max(np.abs(servo[during, 2] - 1500.0)) > 10.0
    assert np.all(np.sign(servo[during, 2] - 1500.0) == np.sign(servo[during, 3] - 1500.0))
    given_way = ts > t_off + shift + 1.0
    assert given_way.any() and np.allclose(servo[given_way], 1500.0, atol=1.0)
