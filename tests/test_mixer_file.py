"""PX4 legacy mixer files: parsing, PX4's scaler/sum/PWM formula and the checker's errors.

Independent truth: the mixer syntax of PX4's mixing docs and ``SimpleMixer.cpp`` (scaler
``y = x*neg + off`` for x < 0 else ``x*pos + off``, clamped; inputs clamped to -1..1; sum
through the output scaler), the PWM formula of ``output_limit_calc``, the thesis' Appendix A
files and PX4's public tilt_quad files. Expected outputs are computed by hand in the comments.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tiltquad_px4.errors import UserError
from tiltquad_px4.px4.mixer_file import (
    MixerFileError,
    NullMixer,
    SimpleMixer,
    parse_mixer_text,
    pwm_exact,
    pwm_from_output,
    read_mixer_file,
)

DATA = Path(__file__).resolve().parent / "data" / "px4"
R, P, Y, T = (0, 0), (0, 1), (0, 2), (0, 3)


def appendix(shared_dir: Path, name: str) -> Path:
    return shared_dir / "reference" / "appendix-a" / name


def errors_of(text: str) -> list[tuple[int, str]]:
    with pytest.raises(MixerFileError) as exc:
        parse_mixer_text(text, "bad.mix")
    return [(d.line, d.message) for d in exc.value.diagnostics]


def test_appendix_files_parse_with_thesis_structure(shared_dir):
    main = read_mixer_file(appendix(shared_dir, "tilt_quad.main.mix"))
    aux = read_mixer_file(appendix(shared_dir, "tilt_quad.aux.mix"))
    assert main.n_outputs == 4 and aux.n_outputs == 4
    assert [main.output_label(i) for i in range(4)] == [f"MAIN{i} motor {i}" for i in (1, 2, 3, 4)]
    # Appendix A.3, servo 3: roll 0.1 (1000), yaw -1.0 (-10000), explicit O: line (thesis 5.2)
    s3 = aux.mixers[2]
    assert isinstance(s3, SimpleMixer) and s3.output.line is not None
    assert [(c.group, c.index, c.scaler.positive) for c in s3.inputs] == [(0, 0, 1000),
                                                                         (0, 2, -10000)]


def test_appendix_eval_matches_px4_formula(shared_dir):
    main = read_mixer_file(appendix(shared_dir, "tilt_quad.main.mix"))
    aux = read_mixer_file(appendix(shared_dir, "tilt_quad.aux.mix"))
    ctl = {R: 0.1, P: 0.2, Y: 0.3, T: 0.5}
    # motor 1 = pitch + thrust = 0.7, motor 2 = roll + thrust = 0.6, motor 3 = -0.2 + 0.5,
    # motor 4 = -0.1 + 0.5
    assert main.evaluate(ctl) == pytest.approx([0.7, 0.6, 0.3, 0.4], abs=1e-6)
    # servo 1 = -0.1 pitch, servo 2 = +0.1 pitch, servo 3 = 0.1 roll - yaw, servo 4 = opposite
    assert aux.evaluate(ctl) == pytest.approx([-0.02, 0.02, -0.29, 0.29], abs=1e-6)
    # PWM = v * 500 + 1500, truncated: 0.7 -> 1850, 0.3 -> 1650, -0.29 -> 1355
    assert [pwm_from_output(v) for v in main.evaluate(ctl)] == [1850, 1800, 1650, 1700]
    assert pwm_from_output(aux.evaluate(ctl)[2]) == 1355


def test_px4_eight_output_file_eval_by_hand():
    mf = read_mixer_file(DATA / "tilt_quad_8out.main.mix")
    assert mf.n_outputs == 8
    out = mf.evaluate({R: 0.2, P: -0.1, Y: 0.3, T: 0.6})
    expected = [
        0.006 * -0.1 + 0.6,  # motor 1: pitch 60, thrust 10000
        0.713 * 0.2 + 0.06 * 0.3 + 0.6,  # motor 2: roll 7130, yaw 600
        -0.006 * -0.1 + 0.6,
        -0.713 * 0.2 - 0.06 * 0.3 + 0.6,
        -1.0 * -0.1,  # servo 1: pitch -10000
        1.0 * -0.1,
        0.1 * 0.2 - 0.45 * 0.3,  # servo 3: roll 1000, yaw -4500
        -0.1 * 0.2 + 0.45 * 0.3,
    ]
    assert out == pytest.approx(expected, abs=1e-6)
    # 0.5994 -> 1799.7 -> 1799; 0.7606 -> 1880.3 -> 1880; -0.115 -> 1442.5 -> 1442
    assert [pwm_from_output(v) for v in out] == [1799, 1880, 1800, 1719, 1550, 1450, 1442, 1557]


def test_px4_v2_aux_rc_passthrough():
    mf = read_mixer_file(DATA / "tilt_quad_v2.aux.mix")
    # servo 3 = -yaw + RC AUX1 (group 3 index 5); servo 4 = yaw + AUX1
    out = mf.evaluate({Y: 0.25, (3, 5): 0.5})
    assert out == pytest.approx([0.0, 0.0, 0.25, 0.75], abs=1e-6)
    assert mf.controls_used() == [P, Y, (3, 5)]
    assert all(m.output.line is None for m in mf.mixers)  # no O: line -> PX4's default


def test_v2_main_without_o_lines_uses_default_output_scaler():
    mf = read_mixer_file(DATA / "tilt_quad_v2.main.mix")
    # thrust 0.9 + pitch 0.5 = 1.4 -> clamped by the default O: to 1.0; motor 3: 0.9 - 0.5
    out = mf.evaluate({P: 0.5, T: 0.9})
    assert out == pytest.approx([1.0, 0.9, 0.4, 0.9], abs=1e-6)


MIX = """header text: a line that does not start with a capital and ':' is a comment
Motor speed mixer
M: 1
S: 0 3      0  20000 -10000 -10000  10000
asymmetric
M: 1
O: 5000 10000 2000 -10000 10000
S: 0 0   8000  20000      0  -5000   8000
null
Z:
two inputs with slew
M: 2
O: 10000 10000 0 -10000 10000 5000
S: 0 1  10000  10000   3000 -10000  10000
S: 0 2  10000  10000      0 -10000  10000
"""


def test_scaler_semantics_negative_positive_offset_clamp():
    mf = parse_mixer_text(MIX, "t.mix")
    assert [m.kind for m in mf.mixers] == ["simple", "simple", "null", "simple"]
    assert mf.mixers[0].label == "Motor speed mixer"
    m0, m1, m3 = mf.mixers[0], mf.mixers[1], mf.mixers[3]
    assert isinstance(mf.mixers[2], NullMixer) and isinstance(m3, SimpleMixer)
    # PX4 motor-speed idiom: thrust 0..1 -> -1..1 (full PWM range), negative thrust -> -1
    assert [m0.mix({T: t}) for t in (0.0, 0.25, 1.0, -0.5)] == pytest.approx([-1, -0.5, 1, -1])
    # S: neg 0.8 for x<0, pos 2.0, clamped to [-0.5, 0.8]; O: neg 0.5, pos 1, offset 0.2
    # roll -0.4 -> S: -0.32 -> O: -0.32 * 0.5 + 0.2 = 0.04
    assert m1.mix({R: -0.4}) == pytest.approx(0.04)
    # roll 0.3 -> S: 0.6 -> O: 0.8; roll 0.6 -> S: 1.2 clamped 0.8 -> O: 1.0
    assert m1.mix({R: 0.3}) == pytest.approx(0.8)
    assert m1.mix({R: 0.6}) == pytest.approx(1.0)
    # roll -1 -> S: -0.8 clamped at lower -0.5 -> O: -0.5*0.5 + 0.2 = -0.05
    assert m1.mix({R: -1.0}) == pytest.approx(-0.05)
    # inputs are clamped to -1..1 before scaling: roll 3 acts as 1 -> S: 2 -> 0.8 -> O: 1.0
    assert m1.mix({R: 3.0}) == m1.mix({R: 1.0})
    # sum: pitch 0.2 + offset 0.3 = 0.5, yaw 0.4 -> 0.9; yaw 0.7 -> 1.2 -> O clamps to 1
    assert m3.mix({P: 0.2, Y: 0.4}) == pytest.approx(0.9)
    assert m3.mix({P: 0.2, Y: 0.7}) == pytest.approx(1.0)
    assert m3.traversal == 5000
    # the null mixer has no value; the driver sends the disarmed PWM
    out = mf.evaluate({})
    assert math.isnan(out[2]) and pwm_from_output(out[2], pwm_disarmed=900) == 900


def test_pwm_formula_integer_arithmetic():
    assert pwm_from_output(0.0) == 1500 and pwm_from_output(-1.0) == 1000
    assert pwm_from_output(1.0) == 2000 and pwm_from_output(2.0) == 2000
    # 0.5 * (1900 - 1100) / 2 + (1900 + 1100) / 2 = 200 + 1500
    assert pwm_from_output(0.5, 1100, 1900) == 1700
    # (1000 + 1951) / 2 is 1475 in integer arithmetic; 1 * 951 / 2 = 475.5 -> 1950.5 -> 1950
    assert pwm_from_output(0.0, 1000, 1951) == 1475
    assert pwm_from_output(1.0, 1000, 1951) == 1950
    assert pwm_exact(0.2379) == pytest.approx(1618.95)
    assert pwm_from_output(0.2379) == 1618  # truncation, not rounding


@pytest.mark.parametrize("text, line, fragment", [
    ("M: 1\nS: 0 0 10000 10000 0 -10000\n", 2, "needs 7 integer fields"),
    ("M: 1\nS: 0 0 10000 10000 0 -10000 10000 5\n", 2, "needs 7 integer fields"),
    ("M: 1\nO: 10000 10000 0 -10000\nS: 0 0 1 1 0 -1 1\n", 2, "needs 5 or 6"),
    ("M: 2\nS: 0 0 10000 10000 0 -10000 10000\nM: 1\nS: 0 1 1 1 0 -1 1\n", 1,
     "M: 2 declares 2 S: line(s) but only 1 follow"),
    ("M: 1\nS: 0 0 10000 10000 12000 -10000 10000\n", 2, "offset 12000 is out of"),
    ("M: 1\nO: 10000 10000 0 -10001 10000\nS: 0 0 1 1 0 -1 1\n", 2, "lower limit -10001"),
    ("M: 1\nS: 0 0 10000 10000 0 5000 -5000\n", 2, "above upper limit"),
    ("M: 1\nS: 9 0 10000 10000 0 -10000 10000\n", 2, "unknown control group 9"),
    ("M: 1\nS: 0 8 10000 10000 0 -10000 10000\n", 2, "control index 8"),
    ("M: 1\nS: 0 1 abc 10000 0 -10000 10000\n", 2, "not an integer: 'abc'"),
    ("M: 1\nS: 0 1 1.5 10000 0 -10000 10000\n", 2, "not an integer: '1.5'"),
    ("M: x\nS: 0 1 1 1 0 -1 1\n", 1, "not an integer"),
    ("M: 0\n", 1, "M: 0 is rejected"),
    ("S: 0 1 1 1 0 -1 1\n", 1, "S: line outside a mixer"),
    ("M: 1\nS: 0 1 1 1 0 -1 1\nO: 1 1 0 -1 1\n", 3, "O: line outside a mixer"),
    ("X: 1 2 3\n", 1, "unknown tag 'X:'"),
    ("", 1, "empty file"),
    ("just a comment\nanother one\n", 2, "no mixer definitions"),
    ("M: 1\nS: 0 1 1 1 0 -1 1", 2, "does not end with a newline"),
    ("Z: junk\n", 1, "Z: takes no fields"),
    ("R: 4x\n", 1, "R: multirotor mixer ('R: 4x') is recognised but not supported"),
    ("H: 3\nT: 0 2500 5000 7500 10000\nS: 0 10000 0 0 -10000 10000\n", 1,
     "H: helicopter mixer"),
])
def test_malformed_files_name_the_line(text, line, fragment):
    errs = errors_of(text)
    assert any(ln == line and fragment in msg for ln, msg in errs), errs


def test_thesis_text_extraction_with_lost_motor3_line_is_caught():
    # Appendix A.2 as extracted: Motor 3 declares M: 2 but shows one scaler (parameter sheet)
    text = ("M: 2\nO: 10000 10000 0 -10000 10000\nS: 0 1 -10000 -10000 0 -10000 10000\n"
            "Motor 4\nM: 2\nO: 10000 10000 0 -10000 10000\nS: 0 0 -10000 -10000 0 -10000 10000\n"
            "S: 0 3 10000 10000 0 -10000 10000\n")
    errs = errors_of(text)
    assert errs[0][0] == 1 and "only 1 follow (line 5 is 'M: 2')" in errs[0][1]


def test_size_limits_of_px4_loader():
    long_line = "M: 1\nS: 0 1 1 1 0 -1 1" + " " + "x" * 120 + "\n"
    assert any("PX4 reads lines" in m for _, m in errors_of(long_line))
    many = "M: 1\nO: 10000 10000 0 -10000 10000\nS: 0 1 10000 10000 0 -10000 10000\n" * 30
    assert any("'mixer load' accepts at most 2047" in m for _, m in errors_of(many))


def test_indented_tag_is_a_warning_and_crlf_is_accepted():
    mf = parse_mixer_text("M: 1\r\nS: 0 1 10000 10000 0 -10000 10000\r\n  M: 1\r\n", "w.mix")
    assert mf.n_outputs == 1
    assert mf.warnings and mf.warnings[0].line == 3 and "indented" in mf.warnings[0].message


def test_evaluate_refuses_unsupported_and_read_errors(tmp_path):
    p = tmp_path / "bin.mix"
    p.write_bytes(b"M: 1\n\xff\xfe\n")
    with pytest.raises(UserError, match=r"bin.mix:2: not a text file"):
        read_mixer_file(p)
    with pytest.raises(UserError, match="cannot read"):
        read_mixer_file(tmp_path / "missing.mix")
