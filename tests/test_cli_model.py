"""The ``model`` commands from the shell, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tiltquad_px4", *args], capture_output=True,
                          text=True)


def test_linearize_json_keys_and_values():
    proc = run("model", "linearize", "--vehicle", "aliv3", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["trim"]["omega0"] == pytest.approx(649.9, abs=0.05)
    assert len(doc["trim"]["pwm"]) == 8
    assert doc["trim"]["pwm"][:4] == pytest.approx([1618.9] * 4, abs=0.05)
    assert doc["trim"]["pwm"][4:] == [1500.0] * 4
    assert np.array(doc["A"]).shape == (12, 12)
    assert np.array(doc["B"]).shape == (12, 8)
    bv = np.array(doc["Bv"])
    assert bv.shape == (6, 8)
    np.testing.assert_allclose(bv, np.array(doc["B"])[:6])
    assert doc["controllability_rank"] == 12
    assert doc["observability_rank"] == 8
    assert doc["bv_analytic_vs_numeric_max_rel_error"] < 1e-6


def test_human_output_and_help():
    proc = run("model", "linearize", "--vehicle", "aliv3")
    assert proc.returncode == 0
    assert "controllability rank  12" in proc.stdout and "Bv" in proc.stdout
    proc = run("model", "trim")
    assert proc.returncode == 0 and "1618.95" in proc.stdout
    for args in (["--help"], ["model", "--help"], ["model", "trim", "--help"]):
        proc = run(*args)
        assert proc.returncode == 0 and "usage" in proc.stdout


def test_unknown_vehicle_is_a_clear_error():
    proc = run("model", "trim", "--vehicle", "no-such-vehicle")
    assert proc.returncode == 2
    assert "no-such-vehicle: no such vehicle file" in proc.stderr
    assert "Traceback" not in proc.stderr
