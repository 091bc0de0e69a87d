"""Generated PX4 files: structure and signs of the thesis' Appendix A, decoupling on the model
through PX4's mixer formula, determinism and the committed outputs, and the modern CA
parameters rebuilt the way PX4's Custom effectiveness builds its matrix.

Independent truth: the Appendix A sign pattern (the thesis' hand-written mixers), PX4's
SimpleMixer and PWM formula (evaluated by the mixer reader, itself tested by hand in
test_mixer_file.py), PX4's
``ActuatorEffectivenessRotors`` (moment ``ct (p x axis) - ct km axis``, thrust ``ct axis``;
Custom disables km), ``ActuatorEffectivenessControlSurfaces`` (torque column, zero force) and
``ControlAllocationPseudoInverse`` (pinv, thrust columns divided by the mean thrust-row norm,
|x| < 1e-3 set to 0), re-implemented below from that code.
"""

from __future__ import annotations

import filecmp
import re
from pathlib import Path

import numpy as np
import pytest

from tiltquad_px4.model.allocation import allocate, allocate_px4_custom
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.px4.generate import generate
from tiltquad_px4.px4.mixer_compare import compare
from tiltquad_px4.px4.mixer_file import SimpleMixer, pwm_exact, read_mixer_file

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
R, P, Y, T = (0, 0), (0, 1), (0, 2), (0, 3)
#: the generated SITL airframes (modern, legacy, companion tilts)
SITL_AIRFRAMES = ("airframes/init.d-posix/airframes/14100_aliv3",
                  "airframes/legacy/init.d-posix/airframes/14100_aliv3",
                  "airframes/companion/init.d-posix/airframes/14101_aliv3_companion")


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("gen")
    generate("aliv3", d, px4="both", layout="main4+aux4")
    generate("aliv3", d, px4="legacy", layout="main8")
    generate("aliv3", d, companion_tilts=True)
    return d


def gains(m: SimpleMixer) -> dict[tuple[int, int], float]:
    return {(c.group, c.index): c.scaler.values[1] for c in m.inputs}


def test_committed_outputs_are_current_and_generation_is_deterministic(out, tmp_path):
    generate("aliv3", tmp_path, px4="both")
    generate("aliv3", tmp_path, px4="legacy", layout="main8")
    generate("aliv3", tmp_path, companion_tilts=True)
    for d in ("mixers", "airframes"):
        cmp = filecmp.dircmp(out / d, tmp_path / d)
        assert not cmp.diff_files and not cmp.left_only and not cmp.right_only
        committed = sorted(p.relative_to(REPO / d) for p in (REPO / d).rglob("*") if p.is_file())
        fresh = sorted(p.relative_to(out / d) for p in (out / d).rglob("*") if p.is_file())
        assert committed == fresh, "regenerate the committed files (see README)"
        for rel in fresh:
            assert (REPO / d / rel).read_bytes() == (out / d / rel).read_bytes(), rel


def test_generated_files_pass_the_checker_and_fit_px4_line_buffers(out):
    for f in sorted((out / "mixers").glob("*.mix")):
        mf = read_mixer_file(f)
        assert not mf.warnings
        assert max(len(ln) for ln in f.read_text().splitlines()) < 119
    assert read_mixer_file(out / "mixers" / "tilt_quad_main8.main.mix").n_outputs == 8


def test_structure_and_signs_of_appendix_a(out):
    main = read_mixer_file(out / "mixers" / "tilt_quad.main.mix")
    aux = read_mixer_file(out / "mixers" / "tilt_quad.aux.mix")
    m = [gains(x) for x in main.mixers]
    s = [gains(x) for x in aux.mixers]
    assert m[0][P] > 0 and m[2][P] < 0  # motors 1/3 pitch +/-
    assert m[1][R] > 0 and m[3][R] < 0  # motors 2/4 roll +/-
    assert all(g[T] > 0 for g in m)  # all four thrust +
    assert s[2][Y] < 0 < s[3][Y]  # servos 3/4 yaw -/+
    assert 0 < s[2][R] < 0.3 * abs(s[2][Y]) and 0 > s[3][R] > -0.3 * abs(s[3][Y])  # small roll
    assert s[0][P] < 0 < s[1][P]  # servos 1/2 pitch -/+
    assert all(T not in g for g in s)  # servos do not respond to thrust
    assert [main.output_label(i) for i in range(4)] == [f"MAIN{k} motor {k}" for k in range(1, 5)]


def test_motors_use_the_full_pwm_range(out):
    main = read_mixer_file(out / "mixers" / "tilt_quad.main.mix")
    assert [pwm_exact(v) for v in main.evaluate({T: 0.0})] == [1000.0] * 4
    assert [pwm_exact(v) for v in main.evaluate({T: 1.0})] == [2000.0] * 4


def _wrench(files: list[Path], e_us: np.ndarray, ctl: dict) -> np.ndarray:
    pwm = []
    for f in files:
        pwm += [pwm_exact(v) for v in read_mixer_file(f).evaluate(ctl)]
    return e_us @ np.array(pwm)


@pytest.mark.parametrize("layout", ["main4+aux4", "main8"])
def test_decoupling_through_the_generated_mixer(out, aliv3, layout):
    lin = linearize(aliv3)
    e = lin.effectiveness
    files = ([out / "mixers" / "tilt_quad.main.mix", out / "mixers" / "tilt_quad.aux.mix"]
             if layout == "main4+aux4" else [out / "mixers" / "tilt_quad_main8.main.mix"])
    t0 = (lin.trim.pwm[0] - 1000.0) / 1000.0  # thrust command of the hover trim
    base = _wrench(files, e, {T: t0})
    eps = 0.05  # small enough that no scaler clamps
    per_unit = {}
    for axis in (R, P, Y, T):
        ctl = {T: t0}
        ctl[axis] = ctl.get(axis, 0.0) + eps
        per_unit[axis] = (_wrench(files, e, ctl) - base) / eps
    thrust_unit = -per_unit[T][5]
    for k, axis in enumerate((R, P, Y)):
        w = per_unit[axis]
        main = abs(w[k])
        others = [abs(w[j]) for j in range(3) if j != k]
        assert w[k] > 0 and max(others) < 0.05 * main, (axis, w)
        assert abs(w[5]) < 1e-3 * thrust_unit  # no thrust change
    wt = per_unit[T]
    assert np.all(np.abs(wt[0:3]) < 1e-3 * np.array([abs(per_unit[a][k]) for k, a in
                                                     enumerate((R, P, Y))]))  # no torque
    assert thrust_unit == pytest.approx(4 * 2 * 1.105e-5 * 1.05 * 649.9 * 1000, rel=1e-3)


def test_compare_with_appendix_explains_each_difference(out, shared_dir):
    appx = shared_dir / "reference" / "appendix-a"
    for a, b in (("tilt_quad.main.mix", "tilt_quad.main.mix"),
                 ("tilt_quad.aux.mix", "tilt_quad.aux.mix")):
        c = compare(read_mixer_file(appx / a), read_mixer_file(out / "mixers" / b))
        diffs = [k for k in c.coefficients if k.differs]
        assert diffs and all(k.explanation for k in diffs)
        for k in diffs:
            if k.name in ("roll", "pitch") and k.a and abs(k.a) == 1.0:
                assert "thrust-range convention" in k.explanation
            if k.name == "thrust":
                assert "from 1500 to 2000 us" in k.explanation and "1000 to 2000 us" in \
                    k.explanation
        if "aux" in a:
            roll3 = next(k for k in diffs if k.output == 3 and k.name == "roll")
            assert "round figure" in roll3.explanation and "B: roll: N = +0.15" in \
                roll3.explanation


# ------------------------------------------------------------------- modern (v1.14+) files


def read_params(path: Path) -> dict[str, float]:
    out = {}
    for ln in path.read_text().splitlines():
        if ln.startswith("#") or not ln.strip():
            continue
        sysid, comp, name, value, ptype = ln.split("\t")
        assert (sysid, comp) == ("1", "1") and ptype in ("6", "9")
        out[name] = int(value) if ptype == "6" else float(value)
    return out


def script_params(path: Path) -> dict[str, float]:
    out = {}
    for m in re.finditer(r"^param set-default (\S+) (\S+)$", path.read_text(), re.M):
        out[m.group(1)] = float(m.group(2))
    return out


def px4_custom_mix(p: dict[str, float]) -> np.ndarray:
    """PX4 v1.14+ CA_AIRFRAME 9: effectiveness, pseudo-inverse and normalisation."""
    cols = []
    for i in range(int(p["CA_ROTOR_COUNT"])):
        pos = np.array([p[f"CA_ROTOR{i}_P{a}"] for a in "XYZ"])
        axis = np.array([p[f"CA_ROTOR{i}_A{a}"] for a in "XYZ"])
        axis = axis / np.linalg.norm(axis)
        ct, km = p[f"CA_ROTOR{i}_CT"], 0.0  # enablePropellerTorque(false)
        cols.append(np.r_[ct * np.cross(pos, axis) - ct * km * axis, ct * axis])
    for j in range(int(p["CA_SV_CS_COUNT"])):
        assert p[f"CA_SV_CS{j}_TYPE"] == 12
        cols.append(np.r_[[p[f"CA_SV_CS{j}_TRQ_{a}"] for a in "RPY"], 0.0, 0.0, 0.0])
    e = np.array(cols).T
    mix = np.linalg.pinv(e)  # matrix::geninv
    norms = np.linalg.norm(mix[:, 3:6], axis=1)  # Custom: normalize_rpy false, thrust only
    mix[:, 3:6] /= norms[norms > 1.1920929e-07].mean()
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix


def test_px4_custom_effectiveness_reproduces_our_allocation(out, aliv3):
    params = read_params(out / "airframes" / "aliv3.params")
    assert params["CA_AIRFRAME"] == 9 and params["CA_SV_CS_COUNT"] == 4
    mix = px4_custom_mix(params)
    # the model's motors: T = kt (Kd (pwm - 1000))^2 is PX4's thrust model with factor 1
    assert params["THR_MDL_FAC"] == 1.0
    ours = allocate_px4_custom(aliv3, allocate(aliv3), 1.0).matrix
    px4 = np.c_[mix[:, 0:3], -mix[:, 5]]  # thrust set-point is (0, 0, -T)
    assert np.allclose(px4, ours, atol=1.5e-3)  # PX4 zeroes entries below 1e-3
    assert np.allclose(mix[:, 3:5], 0)  # no lateral-force authority in PX4's matrix
    # under it the ALIV3 stays controllable on all four axes (true model with KM and tilts,
    # motors per unit thrust set-point: d signal / d thrust = 1 / (2 x0) at hover)
    a = allocate(aliv3)
    x0 = (a.trim_pwm[0] - 1000.0) / 1000.0
    e = a.effectiveness.copy()
    e[:, 0:4] /= 2 * x0
    w = e @ px4
    m = np.vstack([w[0:3], -w[5:6]])
    assert np.linalg.matrix_rank(m) == 4
    assert np.all(np.diag(m) > 0) and np.linalg.cond(m / np.diag(m)) < 2


def test_modern_airframes_and_params_agree(out):
    params = read_params(out / "airframes" / "aliv3.params")
    hw = script_params(out / "airframes" / "init.d" / "airframes" / "14100_aliv3_tiltquad")
    sitl = script_params(out / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3")
    assert hw == pytest.approx(params)
    assert sitl.pop("EKF2_GPS_CTRL") == 5  # SITL only: baro height, no GNSS altitude
    assert sitl.pop("EKF2_GND_EFF_DZ") == 0  # SITL only: the simulated baro has no ground effect
    for name in ("EKF2_GPS_CTRL", "EKF2_GND_EFF_DZ"):
        assert name not in params and name not in hw
    assert {k: v for k, v in params.items() if not k.startswith(("HIL_", "PWM_MAIN_M",
                                                                  "PWM_MAIN_D"))} == sitl
    for n, func in enumerate([101, 102, 103, 104, 201, 202, 203, 204], start=1):
        assert params[f"PWM_MAIN_FUNC{n}"] == func and params[f"HIL_ACT_FUNC{n}"] == func
    head = (out / "airframes" / "init.d" / "airframes" / "14100_aliv3_tiltquad").read_text()
    assert "torque-only" in head and "ignores the rotors' KM" in head
    assert "controllable on all four axes" in head
    assert head.startswith("#!/bin/sh\n") and ". ${R}etc/init.d/rc.mc_defaults" in head


def test_legacy_airframe_in_the_style_of_appendix_a1(out):
    text = (out / "airframes" / "legacy" / "init.d" / "airframes" /
            "4100_tiltquadrotor").read_text()
    for tag in ("# @name ", "# @type Tilt-Quad", "# @class Copter", "# @output MAIN1 motor 1",
                "# @output AUX4 servo theta4", "# @maintainer "):
        assert tag in text
    for line in ("set MIXER tilt_quad", "set MIXER_AUX tilt_quad", "set PWM_OUT 1234"):
        assert re.search(rf"^{line}$", text, re.M)
    sitl = (out / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3").read_text()
    assert re.search(r"^set MIXER tilt_quad_main8$", sitl, re.M) and "MIXER_AUX" not in sitl


def test_vehicle_with_all_rotors_tilting_about_y_gives_sensible_files(tmp_path):
    from tiltquad_px4.model.vehicle import load_vehicle

    spec = str(DATA / "quad_all_tilt_y.toml")
    v = load_vehicle(spec)
    paths = generate(spec, tmp_path, px4="both")
    paths += generate(spec, tmp_path, px4="legacy", layout="main8")
    names = sorted(str(p.relative_to(tmp_path)) for p in paths)
    assert "airframes/init.d-posix/airframes/14100_quad_all_tilt_y" in names
    assert "airframes/quad_all_tilt_y.params" in names
    main = read_mixer_file(tmp_path / "mixers" / "tilt_quad.main.mix")
    aux = read_mixer_file(tmp_path / "mixers" / "tilt_quad.aux.mix")
    assert main.n_outputs == 4 and aux.n_outputs == 4
    assert aux.output_label(1) == "AUX2 tilt2 (tilts rotor 2 about y)"
    lin = linearize(v)
    files = [tmp_path / "mixers" / "tilt_quad.main.mix", tmp_path / "mixers" / "tilt_quad.aux.mix"]
    t0 = (lin.trim.pwm[0] - 1000.0) / 1000.0
    base = _wrench(files, lin.effectiveness, {T: t0})
    for k, axis in enumerate((R, P, Y)):
        w = (_wrench(files, lin.effectiveness, {T: t0, axis: 0.05}) - base) / 0.05
        others = [abs(w[j]) for j in range(3) if j != k]
        assert w[k] > 0 and max(others) < 0.05 * w[k]
    # yaw by the side rotors' opposite tilts about y
    s = [gains(x) for x in aux.mixers]
    assert s[1][Y] * s[3][Y] < 0
    mix = px4_custom_mix(read_params(tmp_path / "airframes" / "quad_all_tilt_y.params"))
    pars = read_params(tmp_path / "airframes" / "quad_all_tilt_y.params")
    ours = allocate_px4_custom(v, allocate(v), pars["THR_MDL_FAC"]).matrix
    assert np.allclose(np.c_[mix[:, 0:3], -mix[:, 5]], ours, atol=1.5e-3)


def test_flight_parameters_from_the_model_trim(out, aliv3):
    from tiltquad_px4.model.allocation import thrust_model_factor
    from tiltquad_px4.px4.generate import modern_config

    x0 = (linearize(aliv3).trim.pwm[0] - 1000.0) / 1000.0  # motor signal at hover
    # T = kt (Kd (pwm - pwm_zero))^2 with pwm_zero = pwm_min: PX4's model with factor 1
    assert thrust_model_factor(aliv3) == 1.0
    sitl = script_params(out / "airframes" / "init.d-posix" / "airframes" / "14100_aliv3")
    assert sitl["THR_MDL_FAC"] == 1.0
    assert sitl["MPC_THR_HOVER"] == pytest.approx(x0 ** 2, abs=1e-3)  # ~0.383
    assert sitl["MC_YAW_TQ_CUTOFF"] == 0.0
    for path in (out / "airframes" / "legacy" / "init.d" / "airframes" / "4100_tiltquadrotor",
                 out / "airframes" / "legacy" / "init.d-posix" / "airframes" / "14100_aliv3"):
        assert script_params(path)["MPC_THR_HOVER"] == pytest.approx(x0, abs=1e-3)  # ~0.619
    hw = script_params(out / "airframes" / "legacy" / "init.d" / "airframes" /
                       "4100_tiltquadrotor")
    legacy_sitl = script_params(out / "airframes" / "legacy" / "init.d-posix" / "airframes" /
                                "14100_aliv3")
    assert legacy_sitl["SIM_BAT_MIN_PCT"] == 100 and legacy_sitl["COM_LOW_BAT_ACT"] == 0
    assert "SIM_BAT_MIN_PCT" not in hw and "COM_LOW_BAT_ACT" not in hw
    # PX4's 2 Hz yaw torque filter on top of the servo lag leaves little phase margin
    y = modern_config(aliv3, allocate(aliv3)).yaw
    assert y.servo_tau == pytest.approx(0.10)
    assert y.phase_margin_filtered < 25.0 < 40.0 < y.phase_margin


def test_thrust_model_factor_fits_a_linear_motor(tmp_path):
    from tiltquad_px4.model.allocation import thrust_model_factor
    from tiltquad_px4.model.vehicle import load_vehicle

    # pwm_zero far below pwm_min: T ~ (pwm - pwm_zero)^2 is nearly linear over 1000..2000 us
    # (not a real ESC; only the fit is checked)
    text = (Path(__file__).resolve().parents[1] / "tiltquad_px4" / "vehicles" /
            "aliv3.toml").read_text()
    text = text.replace("pwm_zero = 1000 ", "pwm_zero = -20000 ").replace(
        "dead_zone_us = 1050", "dead_zone_us = 1000")
    path = tmp_path / "lin.toml"
    path.write_text(text)
    # relative thrust ((21 + x)^2 - 21^2) / (22^2 - 21^2) = (42 x + x^2) / 43: factor 1/43
    assert thrust_model_factor(load_vehicle(path)) == round(1 / 43, 3)


def test_only_sitl_airframes_turn_off_the_baro_ground_effect_dead_zone(out):
    """The simulated barometer has no ground effect: the SITL airframes set PX4's dead zone
    to 0; hardware airframes keep PX4's default (real rotors do raise the pressure)."""
    sitl = [out / rel for rel in SITL_AIRFRAMES]
    assert all(path.is_file() for path in sitl)
    for path in (out / "airframes").rglob("*"):
        if not path.is_file():
            continue
        found = re.findall(r"^param set-default EKF2_GND_EFF_DZ (\S+)$", path.read_text(), re.M)
        assert found == (["0"] if path in sitl else []), path


def test_sitl_airframes_tell_px4_the_simulated_gps_delay(out, tmp_path):
    """EKF2_GPS_DELAY must be the delay of the GPS model the bridge simulates, with
    ``param set`` (PX4 v1.16's px4-rc.mavlinksim sets a 10 ms default after the airframe);
    hardware airframes leave the real receiver's delay to PX4's default."""
    def gps_delay(path: Path) -> list[str]:
        return re.findall(r"^param (set|set-default) EKF2_GPS_DELAY (\S+)$", path.read_text(),
                          re.M)

    sitl = [out / rel for rel in SITL_AIRFRAMES]
    for path in sitl:
        assert gps_delay(path) == [("set", "200")]            # aliv3.toml: delay = 0.2 s
    for path in (out / "airframes").rglob("*"):
        if path.is_file() and path not in sitl:
            assert gps_delay(path) == []
    toml = (REPO / "tiltquad_px4" / "vehicles" / "aliv3.toml").read_text()
    slow = tmp_path / "slow_gps.toml"
    slow.write_text(re.sub(r"(?m)^delay = 0\.2\b", "delay = 0.35", toml, count=1))
    generate(str(slow), tmp_path / "gen", px4="modern")
    (path,) = (tmp_path / "gen" / "airframes" / "init.d-posix" / "airframes").iterdir()
    assert gps_delay(path) == [("set", "350")]
