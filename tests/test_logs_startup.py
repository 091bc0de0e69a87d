"""What keeps ``log report`` light: its own Welch PSD, Euler angles and inlined BokehJS equal
the library versions they stand in for, and a report imports neither scipy, numba nor
Bokeh's Python package."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tiltquad_px4.logs.flightlog import euler_from_quaternion
from tiltquad_px4.logs.outputs import TILTQUAD_AUTOSTARTS
from tiltquad_px4.logs.spectrum import hann_periodic, welch_psd


@pytest.mark.parametrize("n, nperseg, fs", [(5000, 512, 250.0), (3001, 128, 99.7),
                                            (100, 64, 10.0), (40, 64, 20.0)])
def test_welch_psd_equals_scipy(n, nperseg, fs):
    signal = pytest.importorskip("scipy.signal")
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, 3)) * [1.0, 10.0, 0.01]
    x -= x.mean(axis=0)
    f_ref, p_ref = signal.welch(x, fs=fs, nperseg=min(nperseg, n), axis=0)
    f, p = welch_psd(x, fs, nperseg)
    np.testing.assert_array_equal(f, f_ref)
    np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=0)


def test_welch_psd_finds_a_sine_and_its_power():
    fs, f0, amp = 500.0, 37.5, 2.0
    t = np.arange(20000) / fs
    x = (amp * np.sin(2 * np.pi * f0 * t))[:, None]
    f, p = welch_psd(x, fs, 1000)
    assert f[np.argmax(p[:, 0])] == pytest.approx(f0)
    # Parseval: the density integrates to the variance, amp**2 / 2
    assert np.sum(p[:, 0]) * (f[1] - f[0]) == pytest.approx(amp ** 2 / 2, rel=1e-3)


def test_hann_periodic_is_the_dft_even_window():
    n = 16
    k = np.arange(n)
    np.testing.assert_allclose(hann_periodic(n), 0.5 - 0.5 * np.cos(2 * np.pi * k / n),
                               atol=1e-15)


def test_euler_columns_equal_the_model_rotations():
    from tiltquad_px4.model.rotations import euler_from_quaternion as model_euler

    rng = np.random.default_rng(3)
    q = rng.normal(size=(5000, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    q[7] = np.nan
    q[8] = [0.7071067811865476, 0.0, 0.7071067811865476, 0.0]  # pitch 90 deg
    np.testing.assert_array_equal(euler_from_quaternion(q), model_euler(q))


def test_autostarts_are_the_generators():
    from tiltquad_px4.px4.generate import LEGACY_AUTOSTART, MODERN_AUTOSTART

    assert frozenset({LEGACY_AUTOSTART, MODERN_AUTOSTART}) == TILTQUAD_AUTOSTARTS


_PROBE = """
import sys
from tiltquad_px4.cli import main
code = main(["log", "report", {log!r}, "--out", {out!r}])
print("status", code)
print("imported:" + ",".join(sorted(m for m in ("scipy", "numba", "matplotlib", "bokeh")
                                     if m in sys.modules)))
"""


def test_inlined_bokehjs_is_what_bokeh_writes():
    resources = pytest.importorskip("bokeh.resources")
    from tiltquad_px4.pages.render import _bokeh_js

    assert _bokeh_js() == resources.Resources(mode="inline",
                                              components=["bokeh", "bokeh-api"]).render_js()


def test_log_report_imports_no_scipy_numba_or_bokeh(shared_dir, tmp_path):
    logs = sorted((shared_dir / "data" / "logs").glob("*.ulg"), key=lambda p: p.stat().st_size)
    run = subprocess.run([sys.executable, "-c", _PROBE.format(log=str(logs[-1]),
                                                              out=str(tmp_path / "r"))],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.splitlines()
    assert "status 0" in lines
    assert lines[-1] == "imported:", lines[-1]
    assert (tmp_path / "r" / "report.html").stat().st_size < 5e6
