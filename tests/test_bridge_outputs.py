"""controls[] -> PWM for modern PX4 (output functions) and legacy PX4 (mixer outputs),
PX4's pwm_out_sim; output maps from the generated airframes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.outputs import ActuatorCommands, OutputMap
from tiltquad_px4.errors import UserError

REPO = Path(__file__).resolve().parents[1]
MODERN = REPO / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3"
LEGACY = REPO / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3"


def test_generated_modern_airframe_map():
    m = OutputMap.from_airframe(MODERN, 4, 4)
    assert m.era == "modern" and m.channels == tuple(range(8))


def test_generated_legacy_airframe_map():
    m = OutputMap.from_airframe(LEGACY, 4, 4)
    assert m.era == "legacy" and m.channels == tuple(range(8))


def test_functions_on_other_channels(tmp_path):
    f = tmp_path / "22001_x"
    lines = ["param set-default PWM_MAIN_FUNC1 203", "param set PWM_MAIN_FUNC3 101",
             "param set-default PWM_MAIN_FUNC4 102  # comment",
             "param set-default PWM_MAIN_FUNC5 103",
             "param set-default PWM_MAIN_FUNC6 104", "param set-default PWM_MAIN_FUNC9 201",
             "param set-default PWM_MAIN_FUNC10 202", "param set-default PWM_MAIN_FUNC11 204",
             "param set-default PWM_MAIN_FUNC12 400"]
    f.write_text("\n".join(lines) + "\n")
    m = OutputMap.from_airframe(f, 4, 4)
    assert m.channels == (2, 3, 4, 5, 8, 9, 0, 10)


def test_missing_function_names_the_file(tmp_path):
    f = tmp_path / "22001_x"
    f.write_text("".join(f"param set-default PWM_MAIN_FUNC{i + 1} {101 + i}\n" for i in range(4)))
    with pytest.raises(UserError, match=r"22001_x: no PWM_MAIN_FUNCn = 201"):
        OutputMap.from_airframe(f, 4, 4)
    f.write_text("param set-default PWM_MAIN_FUNC1 motor\n")
    with pytest.raises(UserError, match=r"22001_x:1: PWM_MAIN_FUNC1 is not an integer"):
        OutputMap.from_airframe(f, 4, 4)
    f.write_text("# nothing\n")
    with pytest.raises(UserError, match="cannot tell the output map"):
        OutputMap.from_airframe(f, 4, 4)


def test_channel_map_option():
    assert OutputMap.parse("7,6,5,4,3,2,1,0", 4, 4).channels == (7, 6, 5, 4, 3, 2, 1, 0)
    with pytest.raises(UserError, match="needs 8 channels"):
        OutputMap.parse("0,1,2", 4, 4)
    with pytest.raises(UserError, match="share a channel"):
        OutputMap.parse("0,0,1,2,3,4,5,6", 4, 4)
    with pytest.raises(UserError, match="outside 0..15"):
        OutputMap.parse("0,1,2,3,4,5,6,16", 4, 4)


def test_modern_scaling_and_disarmed(aliv3):
    a = ActuatorCommands(aliv3, OutputMap.identity(4, 4))
    disarmed = a.apply([0.7] * 16, mode=0x01)
    assert list(disarmed) == [1000.0] * 4 + [1500.0] * 4        # motors stopped, servos trim
    pwm = a.apply([0.0, 0.25, 0.5, 1.0, -1.0, -0.5, 0.5, 1.0] + [0.0] * 8, mode=0x81)
    # motors 0..1 over pwm_min..pwm_max, servos -1..1 over min..trim..max
    assert pwm == pytest.approx([1000, 1250, 1500, 2000, 1000, 1250, 1750, 2000])
    assert a.controls_for(pwm)[:8] == pytest.approx([0, 0.25, 0.5, 1, -1, -0.5, 0.5, 1])


def test_legacy_values_match_pwm_out_sim(aliv3):
    # legacy pwm_out_sim: motors (pwm-1000)/1000, others (pwm-1500)/500 with fixed 1000/2000
    a = ActuatorCommands(aliv3, OutputMap.identity(4, 4, "legacy"))
    sim_pwm = np.array([1100, 1619, 1800, 2000, 1000, 1400, 1600, 2000], float)
    controls = list((sim_pwm[:4] - 1000) / 1000) + list((sim_pwm[4:] - 1500) / 500) + [-1.0] * 8
    assert a.apply(controls, mode=0x81) == pytest.approx(sim_pwm)   # ALIV3 ranges are 1000..2000


def test_bad_values_clamped_and_counted(aliv3):
    a = ActuatorCommands(aliv3, OutputMap.identity(4, 4))
    pwm = a.apply([math.nan, 1.5, -0.2, 0.5, math.inf, -2.0, 0.0, 0.0] + [0.0] * 8, mode=0x81)
    assert pwm == pytest.approx([1000, 2000, 1000, 1500, 1500, 1000, 1500, 1500])
    c = a.counters
    assert (c.nan_values, c.out_of_range_values, c.rejected_messages) == (2, 3, 0)
    assert "controls[0] (motor1) = nan" in c.first_problem


def test_bad_values_rejected(aliv3):
    a = ActuatorCommands(aliv3, OutputMap.identity(4, 4), bad_controls="reject")
    good = a.apply([0.5] * 4 + [0.0] * 12, mode=0x81).copy()
    held = a.apply([0.9, math.nan] + [0.0] * 14, mode=0x81)
    assert list(held) == list(good) and a.counters.rejected_messages == 1
