"""The page-building module: decimation, templates, figure specifications; ``--png``."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from tiltquad_px4.cli import main
from tiltquad_px4.pages import envelope, fmt, render_page
from tiltquad_px4.pages.figures import Panel, Trace, time_panels


def test_envelope_keeps_every_peak_and_the_ends_of_a_long_trace():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 600.0, 150_001)
    y = rng.normal(size=t.size)
    y[12_345], y[99_999] = 25.0, -30.0                     # two spikes of one sample each
    te, ye = envelope(t, y, n=2000)
    assert te.size <= 2002 and np.all(np.diff(te) >= 0)
    assert ye.max() == 25.0 and ye.min() == -30.0
    assert te[ye.argmax()] == t[12_345] and te[ye.argmin()] == t[99_999]
    # the extremes of every stretch of many buckets survive, not only the two spikes
    for a in np.arange(0.0, 600.0, 37.0):
        raw, kept = y[(t >= a) & (t < a + 37.0)], ye[(te >= a) & (te < a + 37.0)]
        assert kept.max() == raw.max() and kept.min() == raw.min()
    short_t, short_y = envelope(t[:100], y[:100], n=2000)
    assert np.array_equal(short_y, y[:100])


def test_table_cells_keep_their_decimal_point():
    """Cells go through the one formatter, as the quantity their column's title names."""
    cells = [fmt(57.57143, "t [s]"), fmt(0.00862, "rise [s]"), fmt(1349.6, "mean [us]"),
             fmt(1101.0, "min [us]"), fmt(16.27, "RMSE [deg]"), fmt(0.1234, "RMSE [m]"),
             fmt(None, "max [us]"), fmt(float("nan")), fmt(3, "count")]
    assert cells == ["57.6", "0.009", "1350", "1101", "16.3", "0.123", "-", "-", "3"]


def test_page_escapes_text_and_embeds_the_figure_arrays():
    t = np.linspace(0.0, 4.0, 401)
    fig = time_panels([Panel("roll [deg]", [Trace("roll", t, np.sin(t))])], (0.0, 4.0))
    page = render_page("base.html", {
        "title": "a <b> & c", "footer": "f", "figures": {"att": fig},
        "blocks": [{"table": {"head": ["k", "v"], "rows": [["<i>", 1.23456]], "left": 1}},
                   {"plot": "att"}]})
    assert "<title>a &lt;b&gt; &amp; c</title>" in page and "<td class=\"l\">&lt;i&gt;</td>" \
        in page and "<td>1.235</td>" in page
    spec = json.loads(re.search(r'id="tiltquad-figures">(.*?)</script>', page, re.S).group(1))
    tr = spec["att"]["panels"][0]["traces"][0]
    y = np.frombuffer(base64.b64decode(tr["y"]), dtype="<f4")
    np.testing.assert_allclose(y, np.sin(t), atol=1e-6)
    assert spec["att"]["x_range"] == [0.0, 4.0] and spec["att"]["link"] == "time"
    assert '<div data-figure="att"></div>' in page
    assert not re.search(r"<script[^>]* src=", page)           # BokehJS is inlined


def test_the_command_line_help_loads_neither_bokeh_nor_jinja():
    code = ("import sys\nfrom tiltquad_px4.cli import main\ntry:\n    main(['--help'])\n"
            "except SystemExit:\n    pass\nprint(sorted(m for m in ('bokeh', 'jinja2', "
            "'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_png_option_writes_print_figures(shared_dir, tmp_path):
    from PIL import Image

    path = shared_dir / "data" / "logs" / "pyulog__sample_px4_events.ulg"
    assert main(["log", "report", str(path), "--out", str(tmp_path), "--png"]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert {"attitude.png", "outputs.png"} <= set(pngs)
    page = (tmp_path / "report.html").read_text()
    for name in pngs:
        img = np.asarray(Image.open(tmp_path / name).convert("L"))
        assert img.shape[1] >= 1000 and img.std() > 5
        assert f'href="{name}"' in page


@pytest.mark.parametrize("ci", ["", "true"])
def test_browser_tests_skip_or_fail_without_chromium(monkeypatch, ci):
    from tests import test_pages_browser as browser

    monkeypatch.setattr(browser.os, "access", lambda *a: False)
    monkeypatch.setenv("CI", ci)
    outcome = pytest.fail.Exception if ci else pytest.skip.Exception
    with pytest.raises(outcome) as exc:
        browser._chromium()
    assert "browser tests did not run" in str(exc.value)
