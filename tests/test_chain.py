"""verify.chain on the paper's arm (it must be verify.model's M and N) and the structure of its linear bases."""

import casadi as ca
import numpy as np
import pytest

from verify.chain import ChainModel, coriolis_basis, friction_basis, gravity_basis, inertia_basis
from verify.model import ArmModel
from verify.spec import Arm, Link, Payload, Uncertainty, default_spec

PAPER = default_spec()


@pytest.mark.parametrize("arm", [PAPER.arm, Arm(lengths=(0.7, 1.3), masses=(2.5, 0.4))])
def test_paper_arm_reproduces_the_two_link_model(arm):
    new, old = ChainModel(arm), ArmModel(arm)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, qd, m = rng.uniform(-np.pi, np.pi, 2), rng.normal(0, 3, 2), rng.uniform(0.1, 10, 2)
        pi = np.r_[m, 0.0, 0.0, 0.0]
        scale = max(1.0, float(np.max(np.abs(np.array(old.M(q, m))))))
        assert np.max(np.abs(np.array(new.M(q, pi) - old.M(q, m)))) <= 4e-16 * scale * 8
        assert np.max(np.abs(np.array(new.N(q, qd, pi) - old.N(q, qd, m)))) <= 1e-14 * max(1.0, scale * qd @ qd)
        assert np.all(np.array(new.g(q, pi)) == 0)  # horizontal plane


def test_paper_basis_is_the_two_masses_with_the_spec_box():
    b = inertia_basis(PAPER.arm, PAPER.uncertainty)
    assert b.names == ("m1", "m2") and b.n == 2 and b.q.shape == (1, 1)
    np.testing.assert_array_equal(b.pi_nominal, [10.0, 1.0])
    np.testing.assert_allclose(b.pi_radius, [2.7, 0.27], rtol=1e-15)
    from fractions import Fraction  # rounded up: the box covers the real c·m
    assert all(Fraction(float(r)) >= Fraction(0.27) * Fraction(m) for r, m in zip(b.pi_radius, (10.0, 1.0)))
    # Y_k = M with unit mass k and the other zero, the closed forms of eq (3)
    L1, L2 = PAPER.arm.lengths
    Y = ca.Function("Y", [b.q], list(b.Y))
    for q2 in np.linspace(-3, 3, 7):
        Y1, Y2 = (np.array(y) for y in Y(q2))
        np.testing.assert_allclose(Y1, [[L1**2, 0], [0, 0]], atol=1e-15)
        c = np.cos(q2)
        np.testing.assert_allclose(Y2, [[L1**2 + L2**2 + 2 * L1 * L2 * c, L2**2 + L1 * L2 * c],
                                        [L2**2 + L1 * L2 * c, L2**2]], rtol=1e-15, atol=1e-15)
    assert gravity_basis(PAPER.arm, PAPER.uncertainty).y == () and friction_basis(PAPER.arm).y == ()


def rod_arm(n, gravity=9.81):
    return Arm(tuple(Link(length=0.5, mass=2.0, com=0.25, inertia=2.0 * 0.25 / 12, viscous=0.3, coulomb=0.1)
                     for _ in range(n)), gravity=gravity, payload=Payload(0.4))


def test_bases_sum_to_the_model_and_carry_the_uncertainty_box():
    n, arm = 3, rod_arm(3)
    unc = Uncertainty(mass=(0.1, 0.2, 0.3), q=((-1.0, 1.0), (0.0, 2.0)), inertia=(0.1, 0.0, 0.5), payload=0.5,
                      friction=(0.2, 0.2, 0.2), disturbance=(0.0,) * 3)
    model, rng = ChainModel(arm), np.random.default_rng(3)
    M_b, N_b, g_b, F_b = (f(arm, unc) for f in (inertia_basis, coriolis_basis, gravity_basis, friction_basis))
    np.testing.assert_allclose(M_b.pi_radius, [0.2, 0.4, 0.6, 0.1 * arm.links[0].inertia, 0.0,
                                               0.5 * arm.links[2].inertia, 0.2])
    assert g_b.names == ("m1", "m2", "m3", "m_payload") and F_b.names == ("b1", "b2", "b3", "fc1", "fc2", "fc3")
    np.testing.assert_allclose(F_b.pi_radius, 0.2 * np.array([0.3] * 3 + [0.1] * 3))
    q, qd = rng.uniform(-3, 3, n), rng.normal(0, 2, n)
    Y = ca.Function("Y", [M_b.q], list(M_b.Y))(q[1:])
    assert np.allclose(sum(p * np.array(y) for p, y in zip(M_b.pi_nominal, Y)), np.array(model.M(q, model.pi_o)),
                       rtol=1e-13, atol=1e-13)
    ny = ca.Function("n", [N_b.x], list(N_b.y))(np.r_[q[1:], qd])
    assert np.allclose(sum(p * np.array(y) for p, y in zip(N_b.pi_nominal, ny)),
                       np.array(model.N(q, qd, model.pi_o)), rtol=1e-13, atol=1e-13)
    gy = ca.Function("g", [g_b.x], list(g_b.y))(q)
    assert np.allclose(sum(p * np.array(y) for p, y in zip(g_b.pi_nominal, gy)), np.array(model.g(q, model.pi_o)),
                       rtol=1e-13, atol=1e-13)
    Fy = ca.Function("F", [F_b.x], list(F_b.y))(qd)
    F = sum(p * np.array(y).ravel() for p, y in zip(F_b.pi_nominal, Fy))
    np.testing.assert_allclose(F, 0.3 * qd + 0.1 * np.sign(qd), rtol=1e-15)
    np.testing.assert_allclose(F, np.array(model.F(qd, model.phi_o)).ravel(), rtol=1e-15)


def test_energy_balance_along_a_simulated_motion():
    """Without friction, d/dt (T + V) = q̇ᵀτ: an identity the Lagrangian form must satisfy, checked by finite
    differences along a random smooth motion (independent of how M, N and g were derived)."""
    arm = rod_arm(4)
    model = ChainModel(arm)
    pi = model.pi_o
    phi = np.zeros(8)
    a, w = np.random.default_rng(5).normal(0, 1, (2, 4))

    def state(t):
        return a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t)

    def energy(t):
        q, qd, _ = state(t)
        T = 0.5 * qd @ np.array(model.M(q, pi)) @ qd
        # V from the potential directly: heights of the centres of mass and of the payload
        theta, y, V = np.cumsum(q), 0.0, 0.0
        for k, link in enumerate(arm.links):
            V += link.mass * arm.gravity * (y + link.r * np.sin(theta[k]))
            y += link.length * np.sin(theta[k])
        return T + V + arm.payload.mass * arm.gravity * y

    for t in (0.3, 1.1, 2.0):
        h = 1e-5
        dE = (energy(t + h) - energy(t - h)) / (2 * h)
        q, qd, qdd = state(t)
        power = qd @ np.array(model.tau(q, qd, qdd, pi, phi)).ravel()
        assert dE == pytest.approx(power, rel=1e-6, abs=1e-6)
