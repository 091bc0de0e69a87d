"""The report pages in a real headless Chromium, loaded from file:// with no network.

For each kind of page (report of a ULog, of a tlog and of our own MCAP recording; the batch
index; the comparison of two logs): no script error, nothing fetched but the page itself,
every figure drawn (one plot view with a sized canvas per panel), a screenshot that is not
blank, and the numbers the page shows (table cells, tick labels, the end of the shared time
axis) against the log read independently (pyulog, pymavlink, the MCAP summary).

Where no Chromium is installed these tests are skipped with a message saying so; with
``CI=true`` in the environment they fail instead. Screenshots are kept in
``$TILTQUAD_ARTEFACTS`` (else a temporary folder).
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tests.test_sim import ROLL_STEP
from tiltquad_px4.cli import main

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--window-size=1280,2200"]


#: runs first in the page: records errors, then (once BokehJS has drawn) what it shows
PROBE = r"""<script>
(function () {
  var errors = [];
  window.addEventListener("error", function (e) { errors.push("error: " + e.message); });
  window.addEventListener("unhandledrejection", function (e) {
    errors.push("unhandled rejection: " + e.reason); });
  var original = console.error;
  console.error = function () {
    errors.push("console.error: " + Array.prototype.join.call(arguments, " "));
    original.apply(console, arguments); };
  function walk(view, out) {
    if (!view) return;
    if (view.model && view.model.type === "Figure") out.push(view);
    var kids = view.child_views ? Array.from(view.child_views) : [];
    kids.forEach(function (k) { walk(k, out); });
  }
  function axisLabels(plot, dim) {
    var found = null;
    Array.from(plot.renderer_views.values()).forEach(function (v) {
      if (found === null && v.dimension === dim && v.tick_coords) {
        var ticks = v.tick_coords.major[dim];
        var labels = v.compute_labels(ticks);
        found = (labels.items || labels).map(function (l) { return l.text || String(l); });
      }
    });
    return found;
  }
  function describe() {
    var roots = window.Bokeh && Bokeh.index ? Object.values(Bokeh.index) : [];
    var figures = {};
    document.querySelectorAll("[data-figure]").forEach(function (div) {
      var plots = [];
      roots.forEach(function (r) { if (r.el && div.contains(r.el)) walk(r, plots); });
      figures[div.getAttribute("data-figure")] = plots.map(function (p) {
        return {x_start: p.model.x_range.start, x_end: p.model.x_range.end,
                width: p.canvas_view.bbox.width, height: p.canvas_view.bbox.height,
                x_ticks: axisLabels(p, 0), y_ticks: axisLabels(p, 1)};
      });
    });
    var tables = Array.from(document.querySelectorAll("table")).map(function (t) {
      return Array.from(t.rows).map(function (r) {
        return Array.from(r.cells).map(function (c) { return c.textContent; }); }); });
    var fetched = performance.getEntriesByType("resource").map(function (e) { return e.name; });
    return {errors: errors, figures: figures, tables: tables, fetched: fetched};
  }
  window.addEventListener("load", function () {
    setTimeout(function () {
      var pre = document.createElement("pre");
      pre.id = "probe-result";
      try { pre.textContent = JSON.stringify(describe()); }
      catch (e) { pre.textContent = JSON.stringify({errors: errors.concat(["probe: " + e])}); }
      document.body.appendChild(pre);
    }, 3000);
  });
})();
</script>"""


def _chromium() -> str:
    for cand in ("/usr/bin/chromium", shutil.which("chromium")):
        if cand and os.access(cand, os.X_OK):
            return cand
    message = ("browser tests did not run: no Chromium found (/usr/bin/chromium or chromium "
               "on PATH; on Debian: apt-get install chromium)")
    if os.environ.get("CI") == "true":
        pytest.fail(message)
    pytest.skip(message)


@pytest.fixture(scope="module")
def chromium() -> str:
    return _chromium()


@pytest.fixture(scope="module")
def artefacts(tmp_path_factory) -> Path:
    folder = os.environ.get("TILTQUAD_ARTEFACTS")
    path = Path(folder) if folder else Path(tempfile.mkdtemp(prefix="tiltquad-pages-"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def _run(chromium: str, args: list[str], page: Path) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([chromium, *FLAGS, f"--user-data-dir={profile}", *args,
                               page.resolve().as_uri()], capture_output=True, text=True,
                              timeout=120, check=False)


def probe(chromium: str, page: Path) -> dict:
    """Load a copy of ``page`` with :data:`PROBE` first in its head; what it reported."""
    copy = page.with_name(page.stem + ".probe.html")
    copy.write_text(page.read_text(encoding="utf-8").replace("<head>", "<head>" + PROBE, 1),
                    encoding="utf-8")
    done = _run(chromium, ["--virtual-time-budget=20000", "--dump-dom"], copy)
    found = re.search(r'<pre id="probe-result">(.*?)</pre>', done.stdout, re.S)
    assert found, f"the page did not finish loading: {done.stderr[-2000:]}"
    return json.loads(html.unescape(found.group(1)))


def screenshot(chromium: str, page: Path, artefacts: Path, name: str) -> np.ndarray:
    """A screenshot of ``page`` (kept as ``artefacts/name``), as an RGB array."""
    from PIL import Image

    shot = artefacts / name
    _run(chromium, ["--virtual-time-budget=20000", f"--screenshot={shot}"], page)
    assert shot.is_file(), "Chromium wrote no screenshot"
    return np.asarray(Image.open(shot).convert("RGB"))


def figure_specs(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    found = re.search(r'<script type="application/json" id="tiltquad-figures">(.*?)</script>',
                      text, re.S)
    return json.loads(found.group(1).replace("<\\/", "</")) if found else {}


def number(text: str) -> float:
    return float(text.replace("\u2212", "-"))


def check_page(chromium: str, page: Path, artefacts: Path, shot: str) -> dict:
    """The checks every page passes; the probe's findings for the page-specific ones."""
    seen = probe(chromium, page)
    assert seen["errors"] == []
    assert all(u.startswith(("file:", "data:")) for u in seen["fetched"]), seen["fetched"]
    specs = figure_specs(page)
    assert sorted(seen["figures"]) == sorted(specs)
    for name, spec in specs.items():
        plots = seen["figures"][name]
        assert len(plots) == len(spec["panels"]) + (spec["strip"] is not None), name
        for p in plots:
            assert p["width"] > 200 and p["height"] > 50, (name, p)
            ticks = [number(t) for t in p["x_ticks"]]
            assert len(ticks) >= 3 and ticks == sorted(ticks), (name, p["x_ticks"])
            assert p["x_start"] - 1e-9 <= ticks[0] and ticks[-1] <= p["x_end"] + 1e-9
            assert ticks[-1] >= p["x_start"] + 0.5 * (p["x_end"] - p["x_start"])
    img = screenshot(chromium, page, artefacts, shot)
    assert img.shape[0] > 500 and img.std() > 3                 # not one flat colour
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100      # text, lines, colours
    return seen


def table_value(tables: list, key: str, column: int = 1) -> str:
    """The cell in ``column`` of the first table row whose first cell is ``key``."""
    for t in tables:
        for row in t:
            if row and row[0] == key:
                return row[column]
    raise AssertionError(f"no table row {key!r}")


@pytest.fixture(scope="module")
def shared_logs(shared_dir) -> Path:
    return shared_dir / "data" / "logs"


def test_ulog_report_page(chromium, shared_logs, tmp_path, artefacts):
    from pyulog import ULog

    path = shared_logs / "px4ulogtests__14_19_29.ulg"        # the largest shared log
    assert main(["log", "report", str(path), "--out", str(tmp_path)]) == 0
    page = tmp_path / "report.html"
    assert page.stat().st_size <= 5_000_000
    u = ULog(str(path))
    duration = (u.last_timestamp - u.start_timestamp) / 1e6
    seen = check_page(chromium, page, artefacts, "report-ulog.png")
    assert {"attitude", "rates", "outputs", "spectrum"} <= set(seen["figures"])
    for name in ("attitude", "rates", "outputs"):       # the linked time axis: the whole log
        for p in seen["figures"][name]:
            assert p["x_start"] == 0.0 and p["x_end"] == pytest.approx(duration, rel=1e-9)
    assert number(table_value(seen["tables"], "duration [s]")) == pytest.approx(duration,
                                                                               rel=5e-3)
    samples = len(u.get_dataset("vehicle_attitude").data["timestamp"])
    assert number(table_value(seen["tables"], "vehicle_attitude")) == samples


def test_tlog_report_page(chromium, shared_logs, tmp_path, artefacts):
    from pymavlink import mavutil

    path = shared_logs / "mavlink_log__tlog_data_0.tlog"
    assert main(["log", "report", str(path), "--out", str(tmp_path)]) == 0
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    times, servo = [], 0
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            times.append(msg._timestamp)
            servo += msg.get_type() == "SERVO_OUTPUT_RAW"
    duration = max(times) - min(times)
    seen = check_page(chromium, tmp_path / "report.html", artefacts, "report-tlog.png")
    assert "outputs" in seen["figures"]
    for p in seen["figures"]["outputs"]:
        assert p["x_end"] == pytest.approx(duration, rel=1e-9)
    assert number(table_value(seen["tables"], "duration [s]")) == pytest.approx(duration,
                                                                               rel=5e-3)
    assert number(table_value(seen["tables"], "SERVO_OUTPUT_RAW")) == servo


def test_mcap_report_page_of_a_simulated_roll_step(chromium, tmp_path, artefacts):
    """A 4 s run of our simulator (a 10 deg roll step at 0.5 s): decimal tick labels on the
    time axis, the step table."""
    scenario = tmp_path / "roll.toml"
    scenario.write_text(ROLL_STEP)
    assert main(["sim", "run", str(scenario), "--out", str(tmp_path / "run"),
                 "--no-plots"]) == 0
    assert main(["log", "report", str(tmp_path / "run" / "run.mcap"),
                 "--out", str(tmp_path / "rep")]) == 0
    seen = check_page(chromium, tmp_path / "rep" / "report.html", artefacts,
                      "report-mcap.png")
    assert {"attitude", "steps", "outputs"} <= set(seen["figures"])
    roll = seen["figures"]["attitude"][-3]                       # roll, pitch, yaw last
    assert roll["x_end"] == pytest.approx(4.0, abs=0.011)
    ticks = [number(t) for t in roll["x_ticks"]]
    assert ticks[-1] <= 4.0 and ticks[-1] >= 3.0
    assert any(not t.is_integer() for t in ticks) or np.diff(ticks).max() <= 1.0
    (step,) = seen["figures"]["steps"]
    assert step["x_start"] == pytest.approx(-0.5, abs=0.02)
    steps = [t for t in seen["tables"] if "overshoot [%]" in t[0]]
    assert steps[0][1][:4] == ["roll", "0.500", "0.00", "10.0"]  # at 0.5 s from 0 to 10 deg


def test_batch_index_page(chromium, shared_logs, tmp_path, artefacts):
    from pyulog import ULog

    names = ["pyulog__sample_px4_events.ulg", "mavlink_log__tlog_data_0.tlog"]
    assert main(["log", "report", *[str(shared_logs / n) for n in names], "--out",
                 str(tmp_path), "--jobs", "1"]) == 0
    seen = check_page(chromium, tmp_path / "index.html", artefacts, "index.png")
    (table,) = seen["tables"]
    assert [r[0] for r in table[1:]] == ["pyulog__sample_px4_events_ulg",
                                         "mavlink_log__tlog_data_0_tlog"]
    u = ULog(str(shared_logs / names[0]))
    assert number(table[1][2]) == pytest.approx((u.last_timestamp - u.start_timestamp) / 1e6,
                                                rel=5e-3)
    m = json.loads((tmp_path / "pyulog__sample_px4_events_ulg" / "metrics.json").read_text())
    assert number(table[1][3]) == pytest.approx(m["attitude"]["roll"]["rmse_deg"], abs=5e-3)


def test_compare_page(chromium, shared_logs, tmp_path, artefacts):
    from pyulog import ULog

    a, b = shared_logs / "px4ulogtests__14_19_29.ulg", shared_logs / "pyulog__sample_px4_events.ulg"
    assert main(["log", "compare", str(a), str(b), "--out", str(tmp_path)]) == 0
    seen = check_page(chromium, tmp_path / "compare.html", artefacts, "compare.png")
    assert set(seen["figures"]) == {"attitude", "outputs"}
    da, db = ((u.last_timestamp - u.start_timestamp) / 1e6 for u in (ULog(str(a)), ULog(str(b))))
    assert number(table_value(seen["tables"], "duration_s", 1)) == pytest.approx(da, rel=5e-3)
    assert number(table_value(seen["tables"], "duration_s", 2)) == pytest.approx(db, rel=5e-3)
    assert number(table_value(seen["tables"], "duration_s", 3)) == pytest.approx(db - da,
                                                                               rel=5e-3)


def test_sim_run_summary_page(chromium, tmp_path, artefacts):
    """``sim run``'s summary.html of a 4 s roll step: the four figures on the run's time axis,
    the step table as metrics.json has it, the settings table."""
    scenario = tmp_path / "roll.toml"
    scenario.write_text(ROLL_STEP)
    assert main(["sim", "run", str(scenario), "--out", str(tmp_path / "run"), "--seed", "3"]) == 0
    page = tmp_path / "run" / "summary.html"
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    seen = check_page(chromium, page, artefacts, "sim-run.png")
    assert set(seen["figures"]) == {"attitude", "position", "actuators", "estimation"}
    for name, plots in seen["figures"].items():
        for p in plots:
            assert p["x_end"] == pytest.approx(4.0, abs=0.011), name
    (head, roll) = next(t for t in seen["tables"] if "overshoot [%]" in t[0])[:2]
    step = m["steps"][0]
    assert roll[:4] == ["roll", "deg", "0.00", "10.0"]
    assert number(roll[head.index("rise [s]")]) == pytest.approx(step["rise_time_s"], rel=5e-3)
    assert number(roll[head.index("overshoot [%]")]) == pytest.approx(step["overshoot_pct"],
                                                                      abs=0.051)
    assert table_value(seen["tables"], "seed") == "3"
    assert table_value(seen["tables"], "plant [Hz]") == "1000"


def test_demo_index_page(chromium, tmp_path, artefacts):
    """The demo's index: the comparison table's verdicts and values as build_summary gives
    them, and a link to a run's interactive page that exists."""
    from tests.test_sim_demo import _est, _step
    from tiltquad_px4.sim.demo import build_summary
    from tiltquad_px4.sim.demo_page import demo_page

    assert main(["sim", "run", "attitude-steps", "--out",
                 str(tmp_path / "scenarios" / "attitude-steps"), "--no-plots"]) == 0
    real = json.loads((tmp_path / "scenarios" / "attitude-steps" / "metrics.json").read_text())
    (tmp_path / "scenarios" / "attitude-steps" / "summary.html").write_text("<p>run</p>")
    results = {"attitude-steps": real,
               "altitude-step": {"scenario": "altitude-step", "steps": [_step("z", 1.5, 5.0)]},
               "position-steps": {"scenario": "position-steps",
                                  "steps": [_step("x", 3.0, 9.5), _step("y", 3.0, 6.0)]},
               "position-hold": {"scenario": "position-hold", "steps": [], "drift_m": 0.1},
               "unfavourable-start": {"scenario": "unfavourable-start",
                                      "steps": [_step("roll", 0.3, 1.0)],
                                      "altitude_drop_m": 0.1, "drift_m": 0.1},
               "estimation seed 1": {"estimation_by_estimator": {
                   "improved": _est(0.05, 0.01, 0.01), "thesis": _est(1.0, 0.3, 1.4)}}}
    summary = build_summary(results, seeds=1)
    assert 0 < summary["passed"] < summary["rows"]           # a failing row: x settles late
    summary["generated_px4_files"] = []
    page = tmp_path / "index.html"
    page.write_text(demo_page(summary, results, tmp_path,
                              [("attitude-steps", Path("scenarios") / "attitude-steps")]))
    seen = check_page(chromium, page, artefacts, "demo-index.png")
    rows = next(t for t in seen["tables"] if t[0][:2] == ["quantity", "thesis target"])
    assert len(rows) - 1 == summary["rows"]
    for r, shown in zip(summary["table"], rows[1:]):
        assert shown[0] == r["quantity"]
        assert shown[5] == ("yes" if r["pass"] else "NO")
        if r["ours"] is not None and math.isfinite(r["ours"]):
            assert number(shown[4].split()[0]) == pytest.approx(r["ours"], rel=0.01, abs=0.01)
    assert "scenarios/attitude-steps/summary.html" in page.read_text()


def test_campaign_summary_page(chromium, tmp_path, artefacts):
    """``sim campaign``'s summary.html: the histograms drawn, the sensitivity table and the
    worst samples' table as results.parquet has them."""
    import pyarrow.parquet as pq

    from tiltquad_px4.campaign.analysis import by_sample, sensitivity

    quick = Path(__file__).parent / "data" / "campaign" / "quick.toml"
    out = tmp_path / "camp"
    assert main(["sim", "campaign", str(quick), "--out", str(out), "--samples", "12",
                 "--no-progress"]) == 0
    seen = check_page(chromium, out / "summary.html", artefacts, "campaign.png")
    assert set(seen["figures"]) == {"histograms"}
    samples = by_sample(pq.read_table(out / "results.parquet").to_pylist())
    ranking = sensitivity(samples)
    sens = next(t for t in seen["tables"] if t[0][:1] == ["parameter"])
    assert [r[0] for r in sens[1:]] == [s.parameter for s in ranking]
    assert number(sens[1][1]) == pytest.approx(ranking[0].rho_margin, abs=6e-3)
    worst = next(t for t in seen["tables"] if t[0][:2] == ["sample", "scenario"])
    assert all(r[-1].startswith("tiltquad-px4 sim run ") for r in worst[1:])
