"""``tiltquad-px4 mixer generate``: options, files written, refused vehicles."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import tomli_w

from tiltquad_px4.cli import main

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib
from tiltquad_px4.px4.mixer_file import read_mixer_file

AIRFRAMES = ["airframes/aliv3.params", "airframes/init.d-posix/airframes/14100_aliv3",
             "airframes/init.d/airframes/14100_aliv3_tiltquad",
             "airframes/legacy/init.d/airframes/4100_tiltquadrotor"]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    o, e = capsys.readouterr()
    return code, o, e


def test_generate_both_default_layout(capsys, tmp_path):
    code, out, _ = run(capsys, "mixer", "generate", "--vehicle", "aliv3", "--out", str(tmp_path))
    assert code == 0
    written = sorted(str(Path(p).relative_to(tmp_path)) for p in out.split())
    assert written == sorted(AIRFRAMES + ["mixers/tilt_quad.aux.mix",
                                          "mixers/tilt_quad.main.mix"])


def test_generate_legacy_main8_and_mixer_name(capsys, tmp_path):
    code, out, _ = run(capsys, "mixer", "generate", "--out", str(tmp_path), "--px4", "legacy",
                       "--layout", "main8", "--mixer-name", "aliv3_tq")
    assert code == 0
    mf = read_mixer_file(tmp_path / "mixers" / "aliv3_tq_main8.main.mix")
    assert mf.n_outputs == 8 and mf.output_label(4) == "MAIN5 phi2 (tilts rotor 2 about x)"
    af = (tmp_path / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3")
    assert "set MIXER aliv3_tq_main8" in af.read_text()
    assert not (tmp_path / "airframes" / "init.d").exists()  # modern files not asked for


def test_generate_modern_only(capsys, tmp_path):
    code, _, _ = run(capsys, "mixer", "generate", "--out", str(tmp_path), "--px4", "modern")
    assert code == 0 and not (tmp_path / "mixers").exists()
    assert (tmp_path / "airframes" / "aliv3.params").is_file()


def test_rank_deficient_vehicle_is_refused(capsys, tmp_path):
    src = Path(__file__).resolve().parents[1] / "tiltquad_px4" / "vehicles" / "aliv3.toml"
    data = tomllib.loads(src.read_text())
    # no propeller drag torque, and the only tilts (about x, at rotors 2 and 4 on the y axis)
    # push sideways through the CG's y axis: nothing makes a yaw moment
    for prop in data["propellers"].values():
        prop["kq"] = 0.0
    for name in ("theta2", "theta4"):
        del data["servos"][name]
    for r in data["rotors"]:
        r["tilts"] = [t for t in r["tilts"] if t["servo"].startswith("phi")]
        if r["tilts"]:
            r["tilt_model"] = "gimbal"
    fixed = tmp_path / "fixed_rotors.toml"
    fixed.write_text(tomli_w.dumps(data))
    code, _, err = run(capsys, "mixer", "generate", "--vehicle", str(fixed), "--out",
                       str(tmp_path / "o"))
    assert code == 2
    assert "rank 3 of 4" in err and "yaw (no actuator acts on it) cannot be controlled" in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--vehicle", "nosuch"], "nosuch: no such vehicle file"),
    (["--mixer-name", "Bad Name"], "--mixer-name: use lower-case"),
])
def test_generate_bad_input(capsys, tmp_path, argv, fragment):
    code, _, err = run(capsys, "mixer", "generate", "--out", str(tmp_path), *argv)
    assert code == 2 and fragment in err


def test_generate_bad_choice_is_an_argparse_error(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["mixer", "generate", "--out", str(tmp_path), "--layout", "main6"])
    assert exc.value.code == 2
    assert "invalid choice: 'main6'" in capsys.readouterr().err
