"""Real PX4 SITL (a px4_sitl_default build named by ``TILTQUAD_PX4_BUILD``; skipped without
one): the ``attitude-steps`` manoeuvre with PX4's default gains and with the gains
``control px4-gains`` designs, for ALIV3 and for a changed vehicle (Ixx +25 %, motor time
constant 0.07 s). Each 10 deg roll and pitch step (as PX4's ULog records it, analysed by
``log report``) rises faster or overshoots less with the designed gains, and the model gives
every designed axis at least 45 deg of phase margin."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO

BUILD = os.environ.get("TILTQUAD_PX4_BUILD", "")
INSTANCE = os.environ.get("TILTQUAD_SITL_INSTANCE", "0")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(1800),
    pytest.mark.skipif(not (BUILD and (Path(BUILD) / "bin" / "px4").is_file()),
                       reason="no real PX4 SITL build (set TILTQUAD_PX4_BUILD)"),
]


def cli(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", *args], capture_output=True,
                       text=True, cwd=REPO, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def _changed(tmp_path: Path) -> str:
    text = (REPO / "tiltquad_px4" / "vehicles" / "aliv3.toml").read_text()
    text = text.replace("inertia = [0.0367,", "inertia = [0.045875,", 1)
    text = text.replace('name = "aliv3"', 'name = "aliv3_changed"', 1)
    text = text.replace("time_constant = 0.05 ", "time_constant = 0.07 ", 1)
    path = tmp_path / "changed.toml"
    path.write_text(text)
    return str(path)


def _steps(out: Path) -> dict[tuple[str, int], dict]:
    """The first step of each (axis, size in tens of degrees) in the run's ULog (``log
    report`` finds the steps in the logged set-point; now and then it misses one)."""
    logs = json.loads((out / "report" / "metrics.json").read_text())["logs"]
    steps = next(e for e in logs if e["file"].endswith(".ulg"))["metrics"]["steps"]
    found: dict[tuple[str, int], dict] = {}
    for s in steps:
        key = (s["signal"], round((s["reference"] - s["initial"]) / 10.0))
        if s["signal"] in ("roll", "pitch") and key[1] != 0:
            found.setdefault(key, s)
    return found


def _fly(tmp_path: Path, vehicle: str, name: str, default_gains: bool) -> dict:
    out = tmp_path / name
    extra: list[str] = []
    if default_gains:
        gen = tmp_path / f"{name}-airframe"
        cli("mixer", "generate", "--vehicle", vehicle, "--out", str(gen), "--px4", "modern",
            "--px4-default-gains")
        extra = ["--airframe", str(next((gen / "airframes" / "init.d-posix" /
                                         "airframes").iterdir()))]
    cli("sitl", "run", "--px4", BUILD, "--instance", INSTANCE, "--vehicle", vehicle,
        "--maneuver", "attitude-steps", "--out", str(out), *extra)
    return _steps(out)


@pytest.mark.parametrize("which", ["nominal", "changed"])
def test_designed_gains_track_attitude_steps_better_than_px4s_defaults(tmp_path, which):
    vehicle = "aliv3" if which == "nominal" else _changed(tmp_path)
    rep = json.loads(cli("control", "px4-gains", "--vehicle", vehicle, "--json").stdout)
    for ax in ("roll", "pitch", "yaw"):
        assert rep["designed"][ax]["rate_loop"]["phase_margin_deg"] >= 45
        assert rep["designed"][ax]["attitude_loop"]["phase_margin_deg"] >= 45
    default = _fly(tmp_path, vehicle, "default", default_gains=True)
    designed = _fly(tmp_path, vehicle, "designed", default_gains=False)
    common = sorted(set(default) & set(designed))
    assert {ax for ax, _ in common} == {"roll", "pitch"} and len(common) >= 3, common
    for key in common:
        d, g = default[key], designed[key]
        faster = g["rise_time_s"] < d["rise_time_s"]
        calmer = g["overshoot_pct"] < d["overshoot_pct"]
        assert faster or calmer, (key, d, g)
