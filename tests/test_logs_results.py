"""The analysis's typed results on hand-built logs whose answers are worked out by hand, and
the output helpers the PX4 readers share."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tiltquad_px4.logs.analysis import analyse
from tiltquad_px4.logs.flightlog import FlightLog, OutputChannel
from tiltquad_px4.logs.outputs import on_time_base, output_names, used_channels


def test_used_channels_skip_empty_and_parked_outputs():
    n = 6
    cols = [np.zeros(n),                          # never set
            np.full(n, np.nan),                   # not logged
            np.full(n, 900.0),                    # parked at a disarmed-style value
            np.full(n, 1500.0),                   # constant, but a real command
            np.linspace(1000, 2000, n),           # moving
            np.full(n, 1100.0)]                   # parked at its disarmed value
    values = np.column_stack(cols)
    assert used_channels(values) == [3, 4, 5]
    assert used_channels(values, disarmed=1100.0) == [3, 4]


def test_on_time_base_keeps_a_shared_base_and_interpolates_another():
    t_ref = np.array([0.0, 1.0, 2.0, 3.0])
    v = np.array([10.0, 20.0, 30.0, 40.0])
    assert on_time_base(t_ref, t_ref.copy(), v) is v
    out = on_time_base(t_ref, np.array([0.5, 2.5]), np.array([0.0, 100.0]))
    assert np.isnan(out[0]) and np.isnan(out[3])          # outside the other base
    assert out[1:3] == pytest.approx([25.0, 75.0])


def test_output_names_of_one_and_of_several_instances():
    assert output_names([(0, 0), (0, 2)], tiltquad=False) == ["out1", "out3"]
    assert output_names([(0, 0), (1, 0)], tiltquad=False) == ["out0.1", "out1.1"]
    chans = [(0, k) for k in range(9)]
    assert output_names(chans, tiltquad=True)[4:] == ["phi2", "phi4", "theta2", "theta4",
                                                      "out0.9"]


def _quad_log() -> FlightLog:
    """A PX4 quad-x log (no PWM parameters: 1000-2000 us) armed for 9 s, 10 output samples."""
    log = FlightLog(path=Path("hand.ulg"), format="ulog", vehicle_type="quadrotor",
                    duration_s=9.0)
    log.add("armed", np.array([0.0]), np.array([1.0]), ("armed",), "0/1", "hand")
    t = np.arange(10.0)
    pwm = np.column_stack([np.r_[np.full(3, 1000.0), np.full(7, 1500.0)], np.full(10, 1300.0),
                           np.full(10, 2000.0), np.full(10, 1800.0)])
    log.outputs = [OutputChannel(i, f"out{i + 1}", 0, i + 1) for i in range(4)]
    log.add("outputs", t, pwm, tuple(o.name for o in log.outputs), "us", "hand")
    return log


def test_actuator_statistics_and_motor_imbalance_worked_by_hand():
    an = analyse(_quad_log())
    assert an.window.kind == "armed" and an.window.intervals == [(0.0, 9.0)]
    a1, a2, a3, a4 = an.actuators
    assert (a1.min_us, a1.mean_us, a1.max_us) == (1000.0, 1350.0, 1500.0)
    # deviations -350 (3 samples) and +150 (7): variance (3 * 350^2 + 7 * 150^2) / 10
    assert a1.std_us == pytest.approx(math.sqrt(52500.0))
    assert (a1.lower_fraction, a1.upper_fraction, a1.saturation_fraction) == (0.3, 0.0, 0.3)
    assert a3.upper_fraction == 1.0 and a1.limits_us == (1000.0, 2000.0)
    # quad-x opposite motors (1, 2) and (3, 4): difference / (mean of the pair - idle)
    (i12, i34) = an.imbalance
    assert i12.pair == ("out1", "out2") and i12.mean_difference_us == pytest.approx(50.0)
    assert i12.relative_pct == pytest.approx(100 * 50 / (0.5 * (1350 + 1300) - 1000))
    assert i34.relative_pct == pytest.approx(100 * 200 / (0.5 * (2000 + 1800) - 1000))
    assert a4.samples == 10 and an.lockstep is None


def test_the_json_form_is_strict_json_with_the_section_values():
    an = analyse(_quad_log())
    d = an.to_dict()
    doc = json.loads(json.dumps(d, allow_nan=False))       # no NaN, no numpy scalars
    act = doc["actuators"][0]
    assert act["mean_us"] == an.actuators[0].mean_us and act["limits_us"] == [1000.0, 2000.0]
    assert doc["imbalance"][1]["pair"] == ["out3", "out4"]
    assert doc["attitude"] == {} and doc["lockstep"] == {}
    assert doc["missing"][0].startswith("attitude tracking: needs attitude and")
    assert doc["window"] == {"kind": "armed", "intervals": [[0.0, 9.0]], "duration_s": 9.0}
