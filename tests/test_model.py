"""The Lagrangian model against the paper's eq (3)-(4) and (11), and its internal identities."""

import casadi as ca
import numpy as np
import pytest

from verify.model import ArmModel, forward_kinematics, inverse_kinematics
from verify.spec import Arm

rng = np.random.default_rng(1)
ARMS = [Arm(lengths=(1.0, 1.0), masses=(10.0, 1.0)), Arm(lengths=(0.7, 1.3), masses=(2.5, 0.4))]


def _points(n=20):
    return [(rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2), rng.uniform(0.1, 12, 2)) for _ in range(n)]


@pytest.mark.parametrize("arm", ARMS)
def test_mass_matrix_matches_eq3(arm):
    m = ArmModel(arm)
    for q, _, mass in _points():
        np.testing.assert_allclose(np.array(m.M(q, mass)), np.array(m.M_paper(q, mass)), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("arm", ARMS)
def test_coriolis_differs_from_printed_eq4_by_the_sign_of_q2dot_squared(arm):
    """Correct n1 = -L1 L2 M2 (2 q1' q2' + q2'^2) sin q2; the paper prints '- q2'^2'. n2 agrees."""
    m = ArmModel(arm)
    L1, L2 = arm.lengths
    for q, qd, mass in _points():
        N = np.array(m.N(q, qd, mass)).ravel()
        Np = np.array(m.N_paper(q, qd, mass)).ravel()
        expected_n1 = -L1 * L2 * mass[1] * (2 * qd[0] * qd[1] + qd[1] ** 2) * np.sin(q[1])
        assert N[0] == pytest.approx(expected_n1, rel=1e-12, abs=1e-12)
        assert N[0] - Np[0] == pytest.approx(-2 * L1 * L2 * mass[1] * qd[1] ** 2 * np.sin(q[1]), abs=1e-11)
        assert N[1] == pytest.approx(Np[1], rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("arm", ARMS)
def test_power_balance_holds_for_derived_N_and_fails_for_printed(arm):
    """Independent of the derivation: with u = 0 kinetic energy is conserved, i.e. q'ᵀN = ½ q'ᵀ Ṁ q'."""
    m = ArmModel(arm)
    q, qd, mass = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("m", 2)
    Mdot = ca.jtimes(m.M(q, mass), q, qd)
    balance = ca.Function("b", [q, qd, mass], [ca.dot(qd, m.N(q, qd, mass)) - 0.5 * ca.dot(qd, Mdot @ qd),
                                                 ca.dot(qd, m.N_paper(q, qd, mass)) - 0.5 * ca.dot(qd, Mdot @ qd)])
    worst_printed = 0.0
    for q0, qd0, m0 in _points():
        derived, printed = (float(v) for v in balance(q0, qd0, m0))
        assert abs(derived) < 1e-10
        worst_printed = max(worst_printed, abs(printed))
    assert worst_printed > 1e-3


@pytest.mark.parametrize("arm", ARMS)
def test_delta_M_is_corrected_eq11(arm):
    """δM12 = L2² δm2 + L1 L2 δm2 cos q2 and δM22 = L2² δm2; the printed eq (11) misses both terms."""
    m = ArmModel(arm)
    L1, L2 = arm.lengths
    for q, _, _ in _points():
        dm = rng.uniform(-0.5, 0.5, 2)
        dM = np.array(m.delta_M(q, dm))
        total = np.array(m.M(q, np.array(arm.masses) + dm)) - np.array(m.M_o(q))
        np.testing.assert_allclose(dM, total, atol=1e-12)
        printed = np.array(m.dM_paper(q, dm))
        assert dM[0, 0] == pytest.approx(printed[0, 0], abs=1e-12)
        assert dM[0, 1] - printed[0, 1] == pytest.approx(L1 * L2 * dm[1] * np.cos(q[1]), abs=1e-12)
        assert dM[1, 1] == pytest.approx(L2**2 * dm[1], abs=1e-12) and printed[1, 1] == 0


@pytest.mark.parametrize("arm", ARMS)
def test_delta_G_direct_equals_inversion_lemma(arm):
    m = ArmModel(arm)
    for q, _, _ in _points():
        dm = rng.uniform(-0.3, 0.3, 2) * np.array(arm.masses)
        assert abs(np.linalg.det(np.array(m.delta_M(q, dm)))) > 1e-9  # where δM is invertible
        np.testing.assert_allclose(np.array(m.delta_G(q, dm)), np.array(m.delta_G_lemma(q, dm)),
                                   rtol=1e-9, atol=1e-12)
        M_true = np.array(m.M(q, np.array(arm.masses) + dm))
        np.testing.assert_allclose(np.array(m.G(q)) + np.array(m.delta_G(q, dm)), np.linalg.inv(M_true),
                                   rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("elbow", ["positive", "negative"])
def test_inverse_kinematics_round_trip_both_branches(elbow):
    L = (1.0, 1.0)
    for _ in range(50):
        x, y = rng.uniform(0.2, 1.4, 2)
        q1, q2 = inverse_kinematics(L, x, y, elbow)
        assert (q2 > 0) if elbow == "positive" else (q2 < 0)
        np.testing.assert_allclose(forward_kinematics(L, np.array([q1, q2])), (x, y), atol=1e-12)


def test_kinematics_symbolic_matches_numeric():
    L = (0.8, 1.1)
    X = ca.SX.sym("X", 2)
    q1, q2 = inverse_kinematics(L, X[0], X[1], "positive")
    f = ca.Function("ik", [X], [ca.vertcat(q1, q2)])
    for _ in range(10):
        p = rng.uniform(0.4, 1.2, 2)
        np.testing.assert_allclose(np.array(f(p)).ravel(), inverse_kinematics(L, p[0], p[1]), atol=1e-14)
