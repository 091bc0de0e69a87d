"""The one number formatter and the CLI text table, on metrics of the real shared logs."""

from __future__ import annotations

import math

import pytest

from tiltquad_px4.formatting import format_value, kind_of, text_table
from tiltquad_px4.logs import load_log
from tiltquad_px4.logs.analysis import analyse


@pytest.fixture(scope="module")
def metrics(shared_dir):
    """metrics of the PX4 v1.14 flight (Pixhawk 6C) and of the v1.11 VTOL."""
    logs = shared_dir / "data" / "logs"
    return {name: analyse(load_log(logs / name)).to_dict()
            for name in ("foxglove-mcap__test_ulog.ulg", "pyulog__sample_log_small.ulg")}


def test_pwm_in_whole_microseconds(metrics):
    m = metrics["foxglove-mcap__test_ulog.ulg"]
    out1 = next(a for a in m["actuators"] if a["name"] == "out1")
    assert format_value(out1["min_us"], "us") == f"{out1['min_us']:.0f}" == "1294"
    assert format_value(out1["max_us"], kind_of("max_us")) == "1855"
    mean = out1["mean_us"]
    assert format_value(mean, "us") == str(round(mean))
    assert "e" not in format_value(1101.0, "us") and format_value(1101.0, "us") == "1101"
    assert format_value(1100.6, "us") == "1101"


def test_times_with_the_decimals_their_scale_needs(metrics):
    small = metrics["pyulog__sample_log_small.ulg"]
    assert small["duration_s"] == pytest.approx(1174.058246)
    assert format_value(small["duration_s"], kind_of("duration_s")) == "1174"
    fox = metrics["foxglove-mcap__test_ulog.ulg"]
    assert format_value(fox["duration_s"], "s") == "6.53"          # 6.531789 s
    assert format_value(fox["window"]["duration_s"], "s") == "5.53"  # 5.53427 s
    lags = [t["lag_s"] for m in metrics.values() for t in m["attitude"].values()
            if t["lag_s"] is not None and 0.1 <= t["lag_s"] < 1.0]
    assert lags and all(format_value(x, kind_of("lag_s")) == f"{x:.3f}" for x in lags)
    assert format_value(57.57143, "s") == "57.6" and format_value(0.0123, "s") == "0.012"


def test_angles_metres_ratios_percent(metrics):
    fox = metrics["foxglove-mcap__test_ulog.ulg"]
    rmse = fox["attitude"]["roll"]["rmse_deg"]                      # 12.86 deg
    assert format_value(rmse, kind_of("rmse_deg")) == f"{rmse:.1f}" == "12.9"
    assert format_value(0.1052, "deg") == "0.11" and format_value(94.4749, "deg") == "94.5"
    assert kind_of("rmse_deg_s") == "deg_s" and format_value(2.345, "deg_s") == "2.35"
    assert format_value(0.149, "m") == "0.149" and format_value(2.51, kind_of("offset_m")) \
        == "2.51"
    corr = fox["axis_actuators"]["roll"][0]["correlation"]
    assert format_value(corr, kind_of("correlation")) == f"{corr:.3f}"
    assert format_value(0.0205607, kind_of("saturation_fraction")) == "0.021"
    assert format_value(12.345, "pct") == "12.3"


def test_missing_integers_and_text():
    assert format_value(None) == format_value(math.nan, "us") == "-"
    assert format_value(12858) == "12858" and format_value(True) == "yes"
    assert format_value("AUTO_LOITER") == "AUTO_LOITER"
    assert format_value(-0.0004, "s") == "0.000"                     # no "-0.000"
    assert format_value(1.5e-7) == "1.500e-07" and format_value(250.0, "hz") == "250"
    assert format_value(12.34, "hz") == "12.3"
    with pytest.raises(ValueError, match="unknown quantity 'furlong'"):
        format_value(1.0, "furlong")


def test_text_table_of_actuator_rows(metrics):
    """The actuator table as ``log report`` prints it: names left, numbers right, one rule."""
    m = metrics["foxglove-mcap__test_ulog.ulg"]
    head = ["output", "min_us", "mean_us", "max_us", "saturation_fraction"]
    rows = [[a["name"], a["min_us"], a["mean_us"], a["max_us"], a["saturation_fraction"]]
            for a in m["actuators"]]
    lines = text_table(head, rows).splitlines()
    assert len(lines) == 2 + len(rows)
    assert set(lines[1]) <= {"-", " "}
    widths = [len(x) for x in lines[1].split("  ")]
    assert widths == [max(len(h), *(len(format_value(r[i], kind_of(h))) for r in rows))
                      for i, h in enumerate(head)]
    first = lines[2].split()
    assert first[:4] == ["out1", "1294", format_value(rows[0][2], "us"), "1855"]
    assert lines[2].startswith("out1 ") and lines[2].endswith(first[-1])
    assert all(len(line) == len(lines[1]) for line in lines[2:])     # right-aligned numbers


def test_text_table_alignment_and_shape_errors():
    t = text_table(["a", "b"], [["x", 1], ["yy", 22]], align="rl").splitlines()
    assert t == [" a  b", "--  --", " x  1", "yy  22"]
    with pytest.raises(ValueError, match="2 columns"):
        text_table(["a", "b"], [["x"]])
