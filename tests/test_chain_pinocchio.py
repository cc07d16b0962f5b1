"""The n-link model of verify.chain against Pinocchio (CRBA, RNEA): a peer that no one here wrote.

Random arms (lengths, masses, centres of mass, inertias, payload, gravity) for n = 2..6, at random
configurations, velocities and accelerations; agreement to ~1e-10 relative.
"""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from verify.chain import ChainModel, coriolis_basis, gravity_basis, inertia_basis
from verify.spec import Arm, Link, Payload

RTOL = 1e-10


def random_arm(rng: np.random.Generator, n: int) -> Arm:
    links = []
    for _ in range(n):
        L, m = rng.uniform(0.2, 1.5), rng.uniform(0.3, 5.0)
        links.append(Link(length=L, mass=m, com=rng.uniform(0.05, 1.0) * L, inertia=rng.uniform(0, 0.3) * m * L**2))
    return Arm(tuple(links), gravity=rng.uniform(0, 15), payload=Payload(rng.uniform(0, 2)))


def pinocchio_model(arm: Arm, pi: np.ndarray | None = None):
    """The same planar chain: joints about z, link i along its local x, gravity along −y of the base.

    ``pi`` = (m_1..m_n, I_1..I_n, m_payload) overrides the arm's inertial parameters (same geometry).
    """
    n = arm.n
    if pi is None:
        pi = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass])
    model, parent = pin.Model(), 0
    for i, link in enumerate(arm.links):
        placement = pin.SE3(np.eye(3), np.array([arm.links[i - 1].length, 0.0, 0.0])) if i else pin.SE3.Identity()
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        # only I_zz acts in the plane; the other two moments are arbitrary and must not matter
        I3 = np.diag([0.7 * pi[n + i] + 0.1, 0.3 * pi[n + i] + 0.2, pi[n + i]])
        model.appendBodyToJoint(joint, pin.Inertia(pi[i], np.array([link.r, 0.0, 0.0]), I3), pin.SE3.Identity())
        parent = joint
    tip = np.array([arm.links[-1].length, 0.0, 0.0])
    model.appendBodyToJoint(parent, pin.Inertia(pi[2 * n], tip, np.zeros((3, 3))), pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -arm.gravity, 0.0])
    return model, model.createData()


def crba(model, data, q):
    M = pin.crba(model, data, q).copy()
    return np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle only


def close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.max(np.abs(a - b)) <= RTOL * max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_mass_matrix_and_inverse_dynamics_agree_with_pinocchio(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(3):
        arm = random_arm(rng, n)
        model, data = pinocchio_model(arm)
        ours = ChainModel(arm)
        for _ in range(5):
            q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 5, n)
            assert close(ours.M(q, ours.pi_o), crba(model, data, q))
            tau = np.array(ours.tau(q, qd, qdd, ours.pi_o, np.zeros(2 * n))).ravel()
            assert close(tau, pin.rnea(model, data, q, qd, qdd))
            # the pieces: gravity alone (q̇ = q̈ = 0) and N + g (q̈ = 0)
            assert close(np.array(ours.g(q, ours.pi_o)).ravel(), pin.rnea(model, data, q, 0 * qd, 0 * qdd))
            Ng = np.array(ours.N(q, qd, ours.pi_o) + ours.g(q, ours.pi_o)).ravel()
            assert close(Ng, pin.rnea(model, data, q, qd, 0 * qdd))


@pytest.mark.parametrize("n", [2, 4, 6])
def test_linear_bases_agree_with_pinocchio_at_random_parameters(n):
    """Σ π_k Y_k, Σ π_k n_k and Σ π_k y_k at random π (same geometry) equal Pinocchio built with that π."""
    rng = np.random.default_rng(200 + n)
    arm = random_arm(rng, n)
    M_b, N_b, g_b = inertia_basis(arm), coriolis_basis(arm), gravity_basis(arm)
    Yf = ca.Function("Y", [M_b.q], list(M_b.Y))
    nf = ca.Function("n", [N_b.x], list(N_b.y))
    gf = ca.Function("y", [g_b.x], list(g_b.y))
    assert M_b.names == (*(f"m{i + 1}" for i in range(n)), *(f"I{i + 1}" for i in range(n)), "m_payload")
    assert g_b.names == (*(f"m{i + 1}" for i in range(n)), "m_payload")
    for _ in range(5):
        pi = rng.uniform(0.1, 3.0, 2 * n + 1)
        model, data = pinocchio_model(arm, pi)
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n)
        M = sum(p * np.array(Y) for p, Y in zip(pi, Yf(q[1:])))
        assert close(M, crba(model, data, q))
        Nv = sum(p * np.array(y).ravel() for p, y in zip(pi, nf(np.r_[q[1:], qd])))
        masses = [*range(n), 2 * n]  # gravity acts on the masses only
        gv = sum(pi[k] * np.array(y).ravel() for k, y in zip(masses, gf(q)))
        assert close(gv, pin.rnea(model, data, q, 0 * qd, 0 * qd))
        assert close(Nv + gv, pin.rnea(model, data, q, qd, 0 * qd))


def test_mass_matrix_does_not_depend_on_q1_and_is_positive_definite():
    rng = np.random.default_rng(7)
    arm = random_arm(rng, 5)
    model, data = pinocchio_model(arm)
    q = rng.uniform(-np.pi, np.pi, 5)
    M = crba(model, data, q)
    q[0] += 1.234  # rotating the whole arm
    assert close(crba(model, data, q), M)
    assert np.linalg.eigvalsh(np.array(ChainModel(arm).M(q, ChainModel(arm).pi_o))).min() > 0
