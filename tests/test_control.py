"""LQR design (thesis eqs. 4.1.1-4.1.7, 4.3.x, 4.5.1), feedforward, margins, dead band, cascade."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiltquad_px4.gnc.control import (
    ATTITUDE_STATES,
    THESIS_SEPARATE,
    THESIS_WITH_ESTIMATORS,
    TUNED,
    WEIGHT_SETS,
    CascadeController,
    DeadBandCompensator,
    LqrController,
    bryson,
    design_lqr,
    loop_margins,
    lqr,
)
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.rotations import quaternion_error, quaternion_from_euler
from tiltquad_px4.model.vehicle import load_vehicle


@pytest.fixture(scope="module")
def aliv3():
    v = load_vehicle("aliv3")
    return v, linearize(v)


def test_bryson_rule_reproduces_eq_4_3_1():
    # 1 deg (or deg/s) -> (180/pi)^2 = 3283 (thesis prints 3265), 5 deg -> 131, 1 us -> 1
    Q = bryson([math.radians(1.0), math.radians(5.0), 1.0])
    np.testing.assert_allclose(np.diag(Q), [3282.8, 131.3, 1.0], rtol=1e-3)
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) == 0
    with pytest.raises(ValueError):
        bryson([0.0])


def test_lqr_double_integrator_has_the_closed_form_gain():
    # x'' = u, J = int(q x^2 + r u^2): K = [sqrt(q/r), sqrt(2 sqrt(q/r))]
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    q, r = 40.0, 0.1
    K, P, poles = lqr(A, B, np.diag([q, 0.0]), np.array([[r]]))
    np.testing.assert_allclose(K, [[math.sqrt(q / r), math.sqrt(2 * math.sqrt(q / r))]],
                               rtol=1e-9)
    # Riccati equation 4.1.5 holds and the loop is stable
    res = A.T @ P + P @ A - P @ B @ B.T @ P / r + np.diag([q, 0.0])
    assert np.max(np.abs(res)) < 1e-8
    assert np.all(poles.real < 0)


@pytest.mark.parametrize("name", sorted(WEIGHT_SETS))
def test_every_weight_set_stabilises_the_linear_model(aliv3, name):
    _, lin = aliv3
    d = design_lqr(lin.A, lin.B, WEIGHT_SETS[name])
    assert np.all(d.closed_loop_poles().real < 0)
    for sub in d.subsystems:
        assert np.all(sub.poles.real < 0)
        assert sub.K.shape == (8, len(sub.states))


def test_thesis_weights_and_gain_structure(aliv3):
    _, lin = aliv3
    assert np.diag(design_lqr(lin.A, lin.B, THESIS_SEPARATE).attitude.Q).tolist() == \
        [4000, 10000, 3500, 12000, 15000, 7000]                    # eq. 4.3.2a
    d = design_lqr(lin.A, lin.B, THESIS_WITH_ESTIMATORS)
    assert np.diag(d.altitude.Q).tolist() == [50, 100]             # eq. 4.5.1b
    K = d.K
    roll, pitch, z = 6, 7, 11
    # roll is made by motors 2 and 4 (eq. 2.4.1d), pitch by motors 1 and 3 (section 4.3.1)
    assert K[1, roll] > 0 > K[3, roll] and abs(K[0, roll]) < 1e-3 * abs(K[1, roll])
    assert K[0, pitch] > 0 > K[2, pitch] and abs(K[1, pitch]) < 1e-3 * abs(K[0, pitch])
    # altitude: all four motors together; NED z up means more thrust (u = -K e, e_z < 0)
    assert np.all(K[:4, z] < 0) and np.ptp(K[:4, z]) < 1e-6 * abs(K[0, z])


def test_reference_feedforward_makes_a_tilted_reference_an_equilibrium(aliv3):
    v, lin = aliv3
    d = design_lqr(lin.A, lin.B, TUNED)
    c = LqrController(d, lin.trim.pwm, np.full(8, 1000.0), np.full(8, 2000.0))
    x = np.zeros(12)
    x[6], x[7] = math.radians(10), math.radians(-5)
    u = c.feedforward(x)
    np.testing.assert_allclose((lin.A @ x + lin.B @ u)[:6], 0.0, atol=1e-9)
    # only the tilt servos act: rotors 2 and 4 lean against the core's tilt
    assert np.all(np.abs(u[:4]) < 1e-9)
    assert u[4] < 0 and u[5] < 0      # phi servos against +roll


def test_margins_explain_the_retune(aliv3):
    v, lin = aliv3
    names = list(v.actuator_names)
    taus = [r.motor.time_constant for r in v.rotors] + [s.time_constant for s in v.servos]
    # ideal continuous LQR: at least 60 deg phase margin in every loop (the LQR guarantee)
    for m in loop_margins(design_lqr(lin.A, lin.B, THESIS_WITH_ESTIMATORS), names):
        assert m.phase_margin_deg >= 59.0
    # with the motor lag and the 40 Hz delay: eq. 4.3.2 leaves the pitch loop almost unstable
    sep = loop_margins(design_lqr(lin.A, lin.B, THESIS_SEPARATE), names, taus, delay_s=0.025)
    assert sep[0].phase_margin_deg < 20 and sep[0].gain_margin_db < 3
    tuned = loop_margins(design_lqr(lin.A, lin.B, TUNED), names, taus, delay_s=0.025)
    assert min(m.phase_margin_deg for m in tuned) > 45
    assert min(m.gain_margin_db for m in tuned) > 6


def test_dead_band_compensator_behaves_as_a_quantiser():
    db = DeadBandCompensator(np.array([5.0]), np.array([1500.0]))
    assert db(np.array([1502.0]))[0] == 1500.0          # below half the band: no change
    assert db(np.array([1503.0]))[0] == 1506.0          # within the band: smallest move
    assert db.held[0] == 1506.0
    assert db(np.array([1520.0]))[0] == 1520.0          # large: passed through
    assert db(np.array([1518.0]))[0] == 1520.0


def test_cascade_signs_and_quaternion_error():
    q = quaternion_from_euler(0.0, 0.0, 0.0)
    for axis in range(3):
        ang = np.zeros(3)
        ang[axis] = math.radians(8.0)
        # a rotation about one body axis: the error is that rotation (PX4: 2 vec(q^-1 q_sp))
        # exactly 2 sin(a/2) about that axis
        np.testing.assert_allclose(quaternion_error(q, quaternion_from_euler(*ang)),
                                   2 * np.sin(ang / 2), atol=1e-12)
    q_sp = quaternion_from_euler(math.radians(5), math.radians(-3), math.radians(10))
    c = CascadeController()
    rates_sp = c.attitude(q, q_sp)
    assert rates_sp[0] > 0 and rates_sp[1] < 0 and rates_sp[2] > 0
    u = c.rates(np.zeros(3), rates_sp, 0.01)
    assert u[0] > 0 and u[1] < 0 and u[2] > 0 and np.all(np.abs(u) <= 1)
    # below the altitude setpoint (NED z larger) -> more than hover thrust
    assert c.thrust(z=-0.5, vz=0.0, z_sp=-1.0, tilt_cos=1.0, dt=0.05) > c.g.hover_thrust


def test_attitude_substates_are_the_thesis_ones():
    assert ATTITUDE_STATES == (0, 1, 2, 6, 7, 8)    # p, q, r, roll, pitch, yaw
