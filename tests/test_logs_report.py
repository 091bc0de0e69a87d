"""``tiltquad-px4 log report / info / compare`` on every shared log."""

from __future__ import annotations

import json
import re

import pytest

from tiltquad_px4.cli import main

DOCUMENTED_ACTUATOR_KEYS = {"index", "name", "min_us", "mean_us", "max_us", "std_us",
                       "saturation_fraction"}


@pytest.fixture(scope="module")
def batch(shared_dir, tmp_path_factory):
    """One batch report over the whole shared log folder (both cores)."""
    out = tmp_path_factory.mktemp("batch")
    rc = main(["log", "report", str(shared_dir / "data" / "logs"), "--out", str(out)])
    return rc, out, json.loads((out / "metrics.json").read_text())["logs"]


def test_every_shared_log_reports_without_error(batch, shared_dir):
    rc, out, entries = batch
    assert rc == 0
    files = sorted(p.name for p in (shared_dir / "data" / "logs").iterdir()
                   if p.suffix in (".ulg", ".tlog", ".mcap"))
    assert sorted(e["file"].split("/")[-1] for e in entries) == files
    for e in entries:
        assert e["error"] is None, e
        folder = out / e["name"]
        assert (folder / "report.html").is_file() and (folder / "metrics.json").is_file()
    index = (out / "index.html").read_text()
    for e in entries:
        assert f'href="{e["name"]}/report.html"' in index


def test_metrics_json_has_the_documented_keys(batch):
    _, out, entries = batch
    for e in entries:
        m = json.loads((out / e["name"] / "metrics.json").read_text())
        assert m == e["metrics"]
        assert isinstance(m["duration_s"], float) and m["duration_s"] > 0
        assert isinstance(m["steps"], list) and isinstance(m["actuators"], list)
        for ax, d in m["attitude"].items():
            assert ax in ("roll", "pitch", "yaw")
            assert {"rmse_deg", "max_abs_error_deg", "lag_s"} <= set(d)
        for a in m["actuators"]:
            assert DOCUMENTED_ACTUATOR_KEYS <= set(a)
        if m["format"] == "ulog":
            assert set(m["attitude"]) == {"roll", "pitch", "yaw"}


def test_reports_are_self_contained(batch):
    _, out, entries = batch
    html = (out / "px4ulogtests__14_19_29_ulg" / "report.html").read_text()
    # one interactive plot per figure (attitude, rates, outputs, vibration), BokehJS inlined
    assert html.count("<div data-figure=") >= 4
    markup = re.sub(r"(?s)<script[^>]*>.*?</script>", "<script></script>", html)
    assert not re.search(r"(src|href)=['\"]https?://", markup)
    assert not re.search(r"<script[^>]* src=", html)
    for section in ("Flight segments", "Attitude tracking", "Step responses", "Rate tracking",
                    "Actuator outputs", "Which actuators carry each axis", "Vibration"):
        assert section in html
    assert "Log complete" in html


def test_info_text_and_json(shared_dir, capsys):
    path = shared_dir / "data" / "logs" / "pyulog__sample_px4_events.ulg"
    assert main(["log", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "PX4 v1.15.0" in text and "vehicle_attitude" in text and "31.1" in text
    assert main(["log", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    topics = {t["name"]: t for t in info["topics"]}
    assert topics["vehicle_attitude"]["count"] == 622          # README: 622 samples
    assert topics["vehicle_attitude"]["rate_hz"] == pytest.approx(20, rel=0.05)
    assert info["vehicle_type"] == "quadrotor"


def test_compare_two_logs(shared_dir, tmp_path, capsys):
    logs = shared_dir / "data" / "logs"
    a, b = logs / "px4ulogtests__14_19_29.ulg", logs / "pyulog__sample_px4_events.ulg"
    out = tmp_path / "cmp.json"
    assert main(["log", "compare", str(a), str(b), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "attitude.roll.rmse_deg" in text and "actuators.out1.mean_us" in text
    rows = {r["metric"]: r for r in json.loads(out.read_text())["rows"]}
    r = rows["attitude.roll.rmse_deg"]
    assert r["difference"] == pytest.approx(r["b"] - r["a"])
    # the HTML page: table plus overlay plots of attitude and of the common outputs
    page = tmp_path / "page"
    assert main(["log", "compare", str(a), str(b), "--out", str(page)]) == 0
    html = (page / "compare.html").read_text()
    assert html.count("<div data-figure=") == 2 and "attitude.roll.rmse_deg" in html
    assert json.loads((page / "compare.json").read_text())["rows"] == list(rows.values())


def test_compare_without_common_metrics_is_a_user_error(shared_dir, capsys):
    logs = shared_dir / "data" / "logs"
    assert main(["log", "compare", str(logs / "rosbag2__talker.mcap"),
                 str(logs / "rosbag2__topics_and_services.mcap")]) == 2
    assert "no common metric" in capsys.readouterr().err


def test_tiltquad_airframe_names_the_outputs(shared_dir, tmp_path):
    """A ULog whose SYS_AUTOSTART is the tilt-quadrotor's 4100 (written here with pyulog)."""
    from pyulog import ULog

    from tiltquad_px4.logs import load_log

    u = ULog(str(shared_dir / "data" / "logs" / "pyulog__sample_log_small.ulg"))
    u.initial_parameters["SYS_AUTOSTART"] = 4100
    path = tmp_path / "tiltquad.ulg"
    u.write_ulog(str(path))
    log = load_log(path)
    assert log.tiltquad and log.vehicle_type == "tilt-quad"
    names = [o.name for o in log.outputs]
    assert names[:8] == ["motor1", "motor2", "motor3", "motor4", "phi2", "phi4", "theta2",
                         "theta4"]
    out = tmp_path / "rep"
    assert main(["log", "report", str(path), "--out", str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert [a["name"] for a in m["actuators"]][:8] == names[:8]
    pairs = [d["pair"] for d in m["imbalance"]]
    assert pairs == [["motor1", "motor3"], ["motor2", "motor4"]]
    # and the override: generic names on request
    assert main(["log", "report", str(path), "--out", str(out), "--no-plots", "--generic"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["actuators"][0]["name"] == "out0.1"


def test_strict_makes_missing_topics_an_error(shared_dir, tmp_path, capsys):
    path = shared_dir / "data" / "logs" / "rosbag2__talker.mcap"
    assert main(["log", "report", str(path), "--out", str(tmp_path), "--strict"]) == 2
    err = capsys.readouterr().err
    assert "rosbag2__talker.mcap: missing topics" in err and "attitude" in err
    assert "Traceback" not in err


def test_generated_airframe_parameters_are_recognised():
    from tiltquad_px4.logs.outputs import is_tiltquad_airframe

    assert is_tiltquad_airframe({"SYS_AUTOSTART": 14100})
    assert is_tiltquad_airframe({"CA_AIRFRAME": 9, "CA_ROTOR_COUNT": 4, "CA_SV_CS_COUNT": 4})
    assert not is_tiltquad_airframe({"SYS_AUTOSTART": 4001, "CA_AIRFRAME": 0,
                                     "CA_ROTOR_COUNT": 4})


def test_progress_while_reading_a_long_tlog(shared_dir, tmp_path, capsys):
    path = shared_dir / "data" / "logs" / "uavlogviewer__vtol.tlog"
    assert main(["log", "report", str(path), "--out", str(tmp_path), "--no-plots"]) == 0
    err = capsys.readouterr().err
    shown = [int(x) for x in re.findall(r"reading .*vtol\.tlog: (\d+) %", err)]
    assert len(shown) >= 5 and shown == sorted(shown)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["software"].startswith("ArduPlane V3.10.0")
    assert m["segments"]["modes"][0]["mode"] == "QLOITER"
