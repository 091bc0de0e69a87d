"""Allocation: pseudo-inverse of the hover effectiveness and PX4 normalisation.

Independent truth: the thesis' Bv (eq. 2.8.12) with eq. 2.8.15 corrected as the parameter
sheet says (servo terms Kt Ks w0^2 and Kq Ks w0^2), built here by hand from the ALIV3 numbers,
and the normalisation rules of PX4's px_generate_mixers.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tiltquad_px4.errors import UserError
from tiltquad_px4.model.allocation import allocate, allocate_px4_custom, px4_custom_effectiveness
from tiltquad_px4.model.vehicle import load_vehicle

KT, KQ, KD, KS, D = 1.105e-5, 1.65e-7, 1.05, 2.0944e-3, 0.30
M, G = 1.903, 9.81
DATA = Path(__file__).resolve().parent / "data"
W0 = math.sqrt(M * G / (4 * KT))  # eq. 2.8.6c with T = KT w^2


def thesis_effectiveness() -> np.ndarray:
    """Eq. 2.8.12 times the inertia/mass (torques and forces per us), eq. 2.8.15 corrected."""
    m = 2 * KT * KD * W0  # thrust per us of motor PWM
    q = 2 * KQ * KD * W0  # reaction torque per us of motor PWM
    sf = KT * KS * W0**2  # force per us of servo PWM
    sq = KQ * KS * W0**2  # torque per us of servo PWM
    e = np.zeros((6, 8))
    e[0] = [0, m * D, 0, -m * D, 0, 0, sq, -sq]  # Mx: M_x,i and Q3, Q4
    e[1] = [m * D, 0, -m * D, 0, -sq, sq, 0, 0]  # My: M_y,i and Q1, Q2
    e[2] = [-q, q, q, -q, 0, 0, -sf * D, sf * D]  # Mz: M_z,i and Q5, Q6
    e[3] = [0, 0, 0, 0, 0, 0, -sf, -sf]  # Fx: F_x,2 and F_x,4 on theta2, theta4
    e[4] = [0, 0, 0, 0, sf, sf, 0, 0]  # Fy on phi2, phi4
    e[5] = [-m, -m, -m, -m, 0, 0, 0, 0]  # Fz
    return e


@pytest.fixture(scope="module")
def alloc(aliv3):
    return allocate(aliv3)


def test_model_effectiveness_matches_the_thesis_bv(alloc):
    e_thesis = thesis_effectiveness() * alloc.us_per_unit[None, :]
    assert np.allclose(alloc.effectiveness, e_thesis, rtol=1e-4, atol=1e-9)


def test_allocation_from_thesis_bv_equals_allocation_from_model(aliv3, alloc):
    a_thesis = allocate(aliv3, thesis_effectiveness(), trim_pwm=alloc.trim_pwm)
    assert np.allclose(a_thesis.matrix, alloc.matrix, atol=1e-4)


def test_pseudo_inverse_and_px4_normalisation(alloc):
    # exact inverse on the four axes: B4 P = I, so the wrench per unit command is diagonal
    assert np.allclose(alloc.controlled @ alloc.pinv, np.eye(4), atol=1e-9)
    w = alloc.wrench_per_command()
    assert np.allclose(np.vstack([w[0:3], -w[5:6]]), np.diag(alloc.command_wrench), rtol=1e-9,
                       atol=1e-9 * alloc.command_wrench.max())
    n = alloc.matrix
    motors = slice(0, 4)
    # px_generate_mixers: max(|roll|, |pitch|) over motors / sqrt(n_motors/2) == 1
    norm = max(np.linalg.norm(n[motors, 0]), np.linalg.norm(n[motors, 1])) / math.sqrt(2.0)
    assert norm == pytest.approx(1.0, abs=1e-12)
    assert np.max(np.abs(n[:, 2])) == pytest.approx(1.0, abs=1e-12)  # yaw largest = 1
    assert np.allclose(n[motors, 3], 1.0) and np.all(n[4:, 3] == 0)  # thrust: motors 1, servos 0
    # one unit of thrust = full range of all four motors: 4 x 2 Kt Kd w0 x 1000 us
    assert alloc.command_wrench[3] == pytest.approx(4 * 2 * KT * KD * W0 * 1000, rel=1e-4)


def test_sign_pattern_of_appendix_a(alloc):
    n = {name: row for name, row in zip(alloc.actuator_names, alloc.matrix)}
    r, p, y = 0, 1, 2
    assert n["motor1"][p] > 0.9 and n["motor3"][p] < -0.9
    assert n["motor2"][r] > 0.9 and n["motor4"][r] < -0.9
    assert n["theta2"][y] < -0.9 and n["theta4"][y] > 0.9
    assert 0 < n["theta2"][r] < 0.3 and -0.3 < n["theta4"][r] < 0
    assert n["phi2"][p] < 0 < n["phi4"][p]


def test_weighted_pseudo_inverse(aliv3, alloc):
    heavy = allocate(aliv3, weights=np.array([1, 1, 1, 1, 100, 100, 100, 100.0]))
    # still an exact inverse, but the servos do less of the pitch work
    assert np.allclose(heavy.controlled @ heavy.pinv, np.eye(4), atol=1e-9)
    assert abs(heavy.pinv[4, 1]) < abs(alloc.pinv[4, 1]) / 10
    with pytest.raises(UserError, match="weights: need 8 positive values"):
        allocate(aliv3, weights=np.ones(3))


def test_lateral_force_rows(aliv3):
    lat = allocate(aliv3, lateral=True)
    w = lat.wrench_per_command()
    assert np.allclose(w[3:5], 0, atol=1e-9)


def test_rank_deficient_vehicle_names_the_axis(aliv3, alloc):
    e = thesis_effectiveness()
    e[:, 4:] = 0  # servos do nothing: four motors of a "+" quad cannot yaw independently
    with pytest.raises(UserError, match=r"rank 3 of 4.*yaw \(it moves only together with roll "
                       r"and pitch\) cannot be controlled"):
        allocate(aliv3, e, trim_pwm=alloc.trim_pwm)
    e = thesis_effectiveness()
    e[5] = 0
    with pytest.raises(UserError, match=r"thrust \(no actuator acts on it\)"):
        allocate(aliv3, e, trim_pwm=alloc.trim_pwm)


def test_px4_custom_representation(aliv3, alloc):
    pos = np.array([r.position for r in aliv3.rotors])
    e = px4_custom_effectiveness(alloc, pos)
    assert np.all(e[2, 0:4] == 0)  # no KM yaw on the rotors
    assert np.all(e[3:6, 4:] == 0)  # servos are torque-only
    c = allocate_px4_custom(aliv3, alloc)
    coupling = c.coupling(alloc.effectiveness)
    assert np.linalg.matrix_rank(coupling) == 4
    assert np.allclose(np.diag(coupling), 1.0, atol=0.01)
    # what is lost: roll makes yaw through the rotors' drag, about 2 d q / (m d) of a unit yaw
    assert coupling[2, 0] == pytest.approx(0.1536, abs=2e-3)


def test_vehicle_with_all_rotors_tilting_about_y():
    v = load_vehicle(DATA / "quad_all_tilt_y.toml")
    a = allocate(v)
    assert np.allclose(a.coupling(), np.eye(4), atol=1e-9)
    n = {name: row for name, row in zip(a.actuator_names, a.matrix)}
    # yaw from the side rotors' tilts (2 and 4), opposite signs; thrust from motors only
    assert n["tilt2"][2] * n["tilt4"][2] < 0 and abs(n["tilt2"][2]) == pytest.approx(1.0)
    assert np.all(a.matrix[4:, 3] == 0)
