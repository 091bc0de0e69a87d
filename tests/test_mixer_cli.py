"""``tiltquad-px4 mixer check|eval|show|compare`` on the thesis' and PX4's tilt-quad files."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tiltquad_px4.cli import main

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data" / "px4"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_check_accepts_thesis_and_px4_files(capsys, shared_dir):
    files = sorted(str(p) for p in DATA.glob("*.mix"))
    files += [str(shared_dir / "reference" / "appendix-a" / f) for f in
              ("tilt_quad.main.mix", "tilt_quad.aux.mix")]
    code, out, err = run(capsys, "mixer", "check", *files)
    assert code == 0, err
    assert out.count(": ok:") == 5
    assert "8 outputs" in out


def test_check_reports_file_line_and_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.mix"
    bad.write_text("Motor 1\nM: 2\nS: 0 1 10000 10000 0 -10000 10000\n\nMotor 2\nM: 1\n"
                   "S: 0 0 10000 10000 0 -10000 10000 7\n")
    good = DATA / "tilt_quad_v2.main.mix"
    code, out, err = run(capsys, "mixer", "check", str(good), str(bad))
    assert code == 2
    lines = err.strip().splitlines()
    assert all(re.match(rf"{re.escape(str(bad))}:\d+: ", ln) for ln in lines), lines
    assert f"{bad}:2: M: 2 declares 2 S: line(s) but only 1 follow" in err
    assert "Traceback" not in err
    assert ": ok:" in out  # the good file is still reported


def test_check_exit_code_in_a_real_process(tmp_path):
    bad = tmp_path / "empty.mix"
    bad.write_text("")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "mixer", "check", str(bad)],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == f"{bad}:1: empty file: no mixer definitions"


def test_eval_json_outputs_and_pwm(capsys):
    code, out, _ = run(capsys, "mixer", "eval", str(DATA / "tilt_quad_8out.main.mix"),
                       "--roll", "0.2", "--pitch", "-0.1", "--yaw", "0.3", "--thrust", "0.6",
                       "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["controls"] == {"roll": 0.2, "pitch": -0.1, "yaw": 0.3, "thrust": 0.6}
    outs = doc["outputs"]
    assert [o["output"] for o in outs] == list(range(1, 9))
    assert outs[1]["label"] == "MAIN2 motor 2"
    # motor 2 = 0.713*0.2 + 0.06*0.3 + 0.6 = 0.7606 -> 1880.3 us -> 1880
    assert outs[1]["value"] == pytest.approx(0.7606, abs=1e-6)
    assert outs[1]["pwm"] == 1880 and outs[1]["pwm_exact"] == pytest.approx(1880.3, abs=1e-3)
    assert set(outs[0]) == {"output", "label", "line", "kind", "value", "pwm", "pwm_exact", "hil"}
    # legacy simulator link: motors (pwm - 1000) / 1000, servos (pwm - 1500) / 500
    assert [o["kind"] for o in outs] == ["motor"] * 4 + ["servo"] * 4
    assert outs[1]["hil"] == pytest.approx(0.880) and outs[6]["hil"] == pytest.approx(-0.116)


def test_eval_text_rc_passthrough_and_per_output_limits(capsys):
    code, out, _ = run(capsys, "mixer", "eval", str(DATA / "tilt_quad_v2.aux.mix"), "--yaw",
                       "0.25", "--control", "3:5=0.5", "--pwm-min", "1100,1100,1000,1000",
                       "--pwm-max", "1900,1900,2000,2000")
    assert code == 0
    # servo 4 = 0.25 + 0.5 = 0.75 -> 1875 us; servo 1 = 0 -> (1100 + 1900) / 2 = 1500
    assert re.search(r"AUX4 .*\+0\.7500\s+1875", out)
    assert re.search(r"AUX1 .*\+0\.0000\s+1500", out)


@pytest.mark.parametrize("argv, fragment", [
    (["--control", "3-5=1"], "--control: expected G:I=V"),
    (["--pwm-min", "1000,1000"], "--pwm-min: give one value or 4"),
    (["--roll", "nan"], "not a finite number"),
])
def test_eval_bad_options(capsys, argv, fragment):
    code, _, err = run(capsys, "mixer", "eval", str(DATA / "tilt_quad_v2.aux.mix"), *argv)
    assert code == 2 and fragment in err


def test_show_table_and_json(capsys):
    code, out, _ = run(capsys, "mixer", "show", str(DATA / "tilt_quad_8out.main.mix"))
    assert code == 0
    row = next(ln for ln in out.splitlines() if ln.startswith("7 "))
    assert "MAIN7 servo motor 3" in row and "+0.1000" in row and "-0.4500" in row
    code, out, _ = run(capsys, "mixer", "show", str(DATA / "tilt_quad_v2.aux.mix"), "--json")
    doc = json.loads(out)
    s3 = doc["outputs"][2]
    assert [(i["control"], i["positive"]) for i in s3["inputs"]] == [("yaw", -1.0),
                                                                     ("rc aux1", 1.0)]


def test_compare_thesis_with_px4_eight_output_file(capsys, shared_dir):
    a = shared_dir / "reference" / "appendix-a" / "tilt_quad.main.mix"
    code, out, _ = run(capsys, "mixer", "compare", str(a), str(DATA / "tilt_quad_8out.main.mix"),
                       "--json")
    assert code == 0
    doc = json.loads(out)
    coef = {(c["output"], c["control"]): c for c in doc["coefficients"]}
    # motor 1 pitch: thesis 1.0, PX4 retuned 0.006 (same sign, much smaller share)
    m1p = coef[(1, "pitch")]
    assert m1p["a"] == 1.0 and m1p["b"] == pytest.approx(0.006) and m1p["differs"]
    assert "x0.006" in m1p["explanation"]
    # motor 2 yaw exists only in the PX4 file
    assert coef[(2, "yaw")]["a"] is None and "only in B" in coef[(2, "yaw")]["explanation"]
    assert not coef[(2, "thrust")]["differs"]
    assert any("A has 4 outputs, B has 8" in n for n in doc["notes"])
