"""The companion's lateral law in our simulator (no PX4): a 1 m step flown on the tilt
servos with the core within 1 deg of level (the issue's CI acceptance), the servos moving as
the thesis' horizontal motion (eqs. 2.4.5-2.4.6: theta2 = theta4)."""

from __future__ import annotations

import numpy as np

from tiltquad_px4.companion.in_sim import companion_mixer
from tiltquad_px4.sim.scenarios import load_scenario
from tiltquad_px4.sim.simulator import SimConfig, Simulation

STEP = ('name = "companion-step"\ndescription = "1 m step in x"\nduration = 10.0\n'
        '[initial]\nposition = [0.0, 0.0, -1.0]\n[[step]]\ntime = 1.0\nsignal = "x"\n'
        'value = 1.0\n')


def test_one_metre_step_with_a_level_core(aliv3, tmp_path):
    path = tmp_path / "step.toml"
    path.write_text(STEP)
    rows: dict[str, list] = {"/truth/state": [], "/actuators/pwm": []}

    def sink(channel, t, msg):
        if channel in rows:
            rows[channel].append((t, msg))

    sim = Simulation(aliv3, load_scenario(str(path)), SimConfig(controller="cascade"),
                     seed=1, mixer=companion_mixer(aliv3))
    sim.run(sink)
    t = np.array([r[0] for r in rows["/truth/state"]])
    roll = np.degrees([r[1]["roll"] for r in rows["/truth/state"]])
    pitch = np.degrees([r[1]["pitch"] for r in rows["/truth/state"]])
    x = np.array([r[1]["x"] for r in rows["/truth/state"]])
    z = np.array([r[1]["z"] for r in rows["/truth/state"]])
    flying = t > 0.5
    assert np.max(np.abs(roll[flying])) <= 1.0 and np.max(np.abs(pitch[flying])) <= 1.0
    assert abs(np.mean(x[t > 8.0]) - 1.0) < 0.05           # arrived
    assert np.max(np.abs(z[flying] + 1.0)) < 0.1            # PX4's altitude hold
    servo = np.array([r[1]["servo_us"] for r in rows["/actuators/pwm"]])
    ts = np.array([r[0] for r in rows["/actuators/pwm"]])
    push = (ts > 1.1) & (ts < 1.5)          # accelerating
    # +x force: theta2 = theta4 below trim (a negative tilt, eq. 2.4.5 with u' > 0), phi at trim
    assert np.all(servo[push, 2] < 1495) and np.allclose(servo[push, 2], servo[push, 3], atol=6)
    assert np.allclose(servo[push, 0:2], 1500.0, atol=6)
