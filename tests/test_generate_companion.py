"""Companion-tilts airframes (``mixer generate --companion-tilts``) against PX4 v1.17's
parameter definitions, output functions and allocation code, and against the vehicle model.

Independent truth, written here from PX4's source (no PX4 file is read by the tests):

- parameter names: ``src/modules/control_allocator/module.yaml`` (CA_*),
  ``src/modules/commander/commander_params.c`` (COM_OBL_RC_ACT 0..7, COM_OF_LOSS_T 0..60 s),
  ``src/modules/mc_rate_control/mc_rate_control_params.c`` (MC_YAW_TQ_CUTOFF),
  ``Tools/module_config/generate_params.py`` with ``src/drivers/pwm_out/module.yaml``
  (PWM_MAIN_FUNC/DIS/MIN/MAX/FAIL n, DIS and FAIL 800..2200 us, MIN 800..1400, MAX 1600..2200),
  ``src/modules/simulation/pwm_out_sim/module_hil.yaml`` (HIL_ACT_FUNCn);
- output functions: ``src/lib/mixer_module/output_functions.yaml`` (Motor 101.., Servo 201..,
  Peripheral via Actuator Set 301..306);
- allocation: ``ActuatorEffectivenessRotors.cpp`` (moment ``ct (p x a) - ct km a``, thrust
  ``ct a``; Custom disables km), ``ActuatorEffectivenessControlSurfaces.cpp`` (torque column
  only), ``ControlAllocationPseudoInverse.cpp`` (pinv; Multirotor: roll/pitch share
  ``sqrt(|col|^2 / (nnz / 2))``, yaw by its column's max, thrust by the mean |coefficient|);
- the vehicle: the model's linearisation (thesis eq. 2.8.12) and the spin directions of
  thesis section 2.4.1.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.outputs import OutputMap
from tests.test_generate import px4_custom_mix
from tiltquad_px4.model.allocation import allocate
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.vehicle import load_vehicle
from tiltquad_px4.px4.companion_airframe import servo_set_value, yaw_servos
from tiltquad_px4.px4.generate import generate

REPO = Path(__file__).resolve().parents[1]
PARAM = re.compile(r"^param set(?:-default)? (\w+) (\S+)$", re.M)

#: name patterns PX4 v1.17 defines (files in the module docstring), with their ranges
PX4_PARAMS = {
    r"CA_AIRFRAME": (0, 15), r"MAV_TYPE": (0, 50), r"CA_ROTOR_COUNT": (0, 12),
    r"CA_ROTOR\d+_(PX|PY|PZ|AX|AY|AZ)": (-100, 100), r"CA_ROTOR\d+_CT": (0, 100),
    r"CA_ROTOR\d+_KM": (-1, 1), r"CA_SV_CS_COUNT": (0, 8), r"CA_SV_CS\d_TYPE": (0, 16),
    r"CA_SV_CS\d_TRQ_[RPY]": (-100, 100), r"CA_SV_CS\d_TRIM": (-1, 1),
    r"MC_YAW_TQ_CUTOFF": (0, 1000), r"THR_MDL_FAC": (0, 1), r"MPC_THR_HOVER": (0.1, 0.8),
    r"COM_OBL_RC_ACT": (0, 7), r"COM_OF_LOSS_T": (0, 60),
    r"PWM_MAIN_FUNC\d+": (0, 2000), r"PWM_MAIN_MIN\d+": (800, 1400),
    r"PWM_MAIN_MAX\d+": (1600, 2200), r"PWM_MAIN_DIS\d+": (800, 2200),
    r"PWM_MAIN_FAIL\d+": (800, 2200), r"HIL_ACT_FUNC\d+": (0, 2000),
    r"EKF2_GPS_CTRL": (0, 15), r"EKF2_GND_EFF_DZ": (0, 10), r"EKF2_GPS_DELAY": (0, 300),
}
MOTOR1, SERVO1, ACTUATOR_SET1 = 101, 201, 301   # output_functions.yaml
HOLD = 5                                         # COM_OBL_RC_ACT "Hold mode"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, dict[str, float]]:
    d = tmp_path_factory.mktemp("companion")
    paths = generate("aliv3", d, companion_tilts=True)
    out = {}
    for p in paths:
        text = p.read_text()
        if p.suffix == ".params":
            rows = [ln.split("\t") for ln in text.splitlines() if not ln.startswith("#")]
            out["params"] = {r[2]: float(r[3]) for r in rows}
        else:
            out[p.parent.parent.name] = {m[1]: float(m[2]) for m in PARAM.finditer(text)}
            out[p.parent.parent.name + "_path"] = p
    return out


def test_every_parameter_is_one_px4_defines_and_in_its_range(files):
    for kind in ("init.d", "init.d-posix", "params"):
        for name, value in files[kind].items():
            hits = [rng for pat, rng in PX4_PARAMS.items() if re.fullmatch(pat, name)]
            assert hits, f"{kind}: {name} is not a PX4 v1.17 parameter"
            lo, hi = hits[0]
            assert lo <= value <= hi, f"{kind}: {name} {value} outside {lo}..{hi}"
    assert files["params"] == {k: v for k, v in files["init.d"].items()}


def test_motors_and_yaw_servos_stay_with_px4_and_the_others_are_actuator_sets(files):
    hw = files["init.d"]
    v = load_vehicle("aliv3")
    funcs = [int(hw[f"PWM_MAIN_FUNC{n}"]) for n in range(1, 9)]
    assert funcs[:4] == [MOTOR1 + k for k in range(4)]
    names = v.actuator_names[4:]
    # phi2, phi4 give lateral force (thesis 2.4.3): the companion's, as Actuator Set 1, 2;
    # theta2, theta4 give yaw: PX4's, as Servo 3, 4 (servo k keeps its number k)
    assert dict(zip(names, funcs[4:])) == {"phi2": ACTUATOR_SET1, "phi4": ACTUATOR_SET1 + 1,
                                           "theta2": SERVO1 + 2, "theta4": SERVO1 + 3}
    assert [int(hw[f"HIL_ACT_FUNC{n}"]) for n in range(1, 9)] == funcs
    assert [int(files["init.d-posix"][f"PWM_MAIN_FUNC{n}"]) for n in range(1, 9)] == funcs
    for n in (5, 6):        # the companion's: trim when disarmed and on termination
        assert hw[f"PWM_MAIN_DIS{n}"] == hw[f"PWM_MAIN_FAIL{n}"] == 1500
    assert hw["COM_OBL_RC_ACT"] == HOLD and 0 < hw["COM_OF_LOSS_T"] <= 1.0
    assert files["init.d-posix"]["COM_OBL_RC_ACT"] == HOLD


def test_the_motors_alone_cannot_yaw_aliv3_because_opposite_rotors_counter_rotate():
    v = load_vehicle("aliv3")
    lin = linearize(v)
    c = np.vstack([lin.effectiveness[0:3, :4], -lin.effectiveness[5:6, :4]])
    c = c / np.linalg.norm(c, axis=1)[:, None]
    assert np.linalg.matrix_rank(c, tol=1e-6) == 3
    a = allocate(v)
    assert [a.actuator_names[i] for i in yaw_servos(a)] == ["theta2", "theta4"]


def test_px4s_allocation_from_the_parameters_flies_the_model(files):
    p = files["init.d"]
    assert p["CA_AIRFRAME"] == 9
    mix = px4_custom_mix(p)         # rows: motors, then surface k = servo k (vehicle order)
    assert np.all(mix[4:6] == 0), "PX4 must not use the companion's servos"
    v = load_vehicle("aliv3")
    a = allocate(v)
    model = a.effectiveness.copy()                   # per PX4 unit: motors 0..1, servos -1..1
    thr = p["THR_MDL_FAC"] * 2 * np.mean((a.trim_pwm[:4] - 1000) / 1000) + 1 - p["THR_MDL_FAC"]
    model[:, :4] /= thr                              # per unit thrust set-point at hover
    w = model @ mix
    roll, pitch, yaw = w[:, 0], w[:, 1], w[:, 2]
    assert roll[0] > 0 and abs(roll[1]) < 1e-9 and abs(roll[2]) < 0.1 * roll[0]
    assert pitch[1] > 0 and abs(pitch[0]) < 1e-9
    assert yaw[2] > 0 and abs(yaw[0]) < 0.01 * yaw[2] and abs(yaw[1]) < 0.01 * yaw[2]
    assert w[5, 5] > 0 and np.allclose(w[0:3, 5], 0, atol=1e-9)   # Fz command -> Fz only


def test_the_companions_servos_move_the_vehicle_sideways_with_a_level_core():
    """phi2 = phi4 > 0 gives +y force (thesis 2.4.3, sideways motion), no torque beyond the
    rotor drag the rate loop removes; DO_SET_ACTUATOR value 0 is their trim."""
    v = load_vehicle("aliv3")
    a = allocate(v)
    e = a.effectiveness
    both = e[:, 4] + e[:, 5]
    assert both[4] > 0 and abs(both[3]) < 1e-6 * both[4] and abs(both[5]) < 1e-6 * both[4]
    assert np.linalg.norm(both[0:3]) < 0.05 * both[4] * 0.3       # << force x arm
    for i in (4, 5):
        assert servo_set_value(a.trim_pwm[i], a.pwm_min[i], a.pwm_max[i]) == 0.0
    # PX4's linear map of an Actuator Set value onto [PWM_MIN, PWM_MAX]
    assert servo_set_value(1000, 1000, 2000) == -1.0 and servo_set_value(2000, 1000, 2000) == 1.0
    assert servo_set_value(1600, 1100, 1900) == pytest.approx(0.25)


def test_classic_spins_give_a_motors_only_multirotor_and_every_servo_to_the_companion(tmp_path):
    text = (REPO / "tiltquad_px4" / "vehicles" / "aliv3.toml").read_text()
    spins = iter(["cw", "ccw", "cw", "ccw"])   # opposite rotors alike: a classic quadrotor
    text = re.sub(r'spin = "\w+"', lambda m: f'spin = "{next(spins)}"', text)
    veh = tmp_path / "classic.toml"
    veh.write_text(text)
    paths = generate(str(veh), tmp_path / "out", companion_tilts=True)
    hw = next(p for p in paths if p.parent.parent.name == "init.d")
    p = {m[1]: float(m[2]) for m in PARAM.finditer(hw.read_text())}
    assert p["CA_AIRFRAME"] == 0 and "CA_SV_CS_COUNT" not in p
    assert [int(p[f"PWM_MAIN_FUNC{n}"]) for n in range(5, 9)] == [301, 302, 303, 304]
    # PX4's Multirotor matrix from the parameters, its normalised pinv, on the model
    cols = []
    for k in range(4):
        pos = np.array([p[f"CA_ROTOR{k}_P{x}"] for x in "XYZ"])
        ax = np.array([p[f"CA_ROTOR{k}_A{x}"] for x in "XYZ"])
        ct, km = p[f"CA_ROTOR{k}_CT"], p[f"CA_ROTOR{k}_KM"]
        cols.append(np.r_[ct * np.cross(pos, ax) - ct * km * ax, ct * ax])
    mix = np.linalg.pinv(np.array(cols).T)
    v = load_vehicle(str(veh))
    w = allocate(v).effectiveness[:, :4] @ mix
    yaw = w[:, 2]
    assert yaw[2] != 0 and np.all(np.abs(yaw[[0, 1, 3, 4, 5]]) < 1e-3 * abs(yaw[2]))
    assert w[0, 0] > 0 and abs(w[2, 0]) < 1e-3 * w[0, 0]       # roll without yaw


def test_the_bridge_reads_the_companion_airframe(files):
    m = OutputMap.from_airframe(files["init.d-posix_path"], 4, 4)
    assert m.era == "modern" and m.channels == (0, 1, 2, 3, 4, 5, 6, 7)


def test_cli_refuses_companion_tilts_for_legacy_px4(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tiltquad_px4", "mixer", "generate", "--vehicle",
                        "aliv3", "--out", str(tmp_path), "--px4", "legacy", "--companion-tilts"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--companion-tilts" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
