"""The Loewner remainder forms of verify.enclose: the PD proof, the exact-model widening, and the bounds they give.

Independent peers: numpy's symmetric eigensolver (positive definiteness), the checker's arb model
(verify.armball, written apart from verify.chain) for the exact Y_k, and Pinocchio's CRBA for M at the vertices
of the parameter box.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from basis_fixture import example_spec
from flint import arb
from test_chain_pinocchio import crba, pinocchio_model

from verify import enclose as en
from verify.chain import inertia_basis, parameter_names

EXAMPLES = Path(__file__).parent.parent / "examples" / "nlink"


def _spec(name):
    return example_spec(name)


# --------------------------------------------------------------------------------------------------------------
# the proof of positive definiteness (interval LDLᵀ)
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_positive_definite_proof_agrees_with_eigvalsh(n):
    rng = np.random.default_rng(n)
    B = 200
    X = rng.normal(size=(B, n, n))
    S = X @ X.swapaxes(1, 2) / n
    shift = rng.uniform(-0.5, 0.5, B)  # about half of them indefinite
    A = S + shift[:, None, None] * np.eye(n)
    lam = np.linalg.eigvalsh(A)[:, 0]
    proved = en.is_positive_definite((A, A))
    assert not np.any(proved & (lam <= 0))  # never an indefinite one
    assert np.all(proved[lam > 1e-8 * np.abs(A).max(axis=(1, 2))])  # every clearly definite point matrix
    # interval matrices: a proof covers every symmetric member
    rad = rng.uniform(0, 0.05, (B, n, n))
    rad = 0.5 * (rad + rad.swapaxes(1, 2))
    proved = en.is_positive_definite((A - rad, A + rad))
    assert proved.any() and not proved.all()
    for b in np.flatnonzero(proved):
        for _ in range(20):
            E = rng.uniform(-1, 1, (n, n)) * rad[b]
            E = np.triu(E) + np.triu(E, 1).T
            assert np.linalg.eigvalsh(A[b] + E)[0] > 0


# --------------------------------------------------------------------------------------------------------------
# the exact model: the graph's Y_k widened by basis.fold contain the exact (PSD) Y_k
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["arm2_vertical", "arm3", "arm4_full"])
def test_fold_bound_covers_the_graph_against_the_exact_arb_model(name):
    from flint import ctx

    from verify.armball import ChainArm
    from verify.graph import walk

    spec = _spec(name)
    basis = inertia_basis(spec.arm, spec.uncertainty)
    arm = spec.arm
    exact = ChainArm(arm.lengths, [k.r for k in arm.links], arm.masses, [k.inertia for k in arm.links],
                     arm.payload.mass)
    index = [parameter_names(arm.n).index(nm) for nm in basis.names]
    f = en.basis_functions(basis)
    rng = np.random.default_rng(3)
    n = arm.n
    old = ctx.prec
    ctx.prec = 200  # the graph walked in arb: its real value (constants as stored), to ~1e-60
    try:
        for _ in range(10):
            q = rng.uniform(-np.pi, np.pi, n - 1)
            g = walk(f.program, [[arb(float(v)) for v in q]], en._Arb())[0]
            Yex, _ = exact.basis([arb(float(v)) for v in q])
            for k, kk in enumerate(index):
                for i in range(n):
                    for j in range(n):
                        diff = abs(g[k * n * n + j * n + i] - Yex[kk][i, j])
                        assert diff.upper() <= basis.fold[k], (basis.names[k], i, j)
                # and the exact Y_k is positive semidefinite (the property the Loewner radius needs)
                Yf = np.array([[float(Yex[kk][i, j].mid()) for j in range(n)] for i in range(n)])
                assert np.linalg.eigvalsh(Yf)[0] >= -1e-12 * max(1.0, np.abs(Yf).max())
    finally:
        ctx.prec = old


# --------------------------------------------------------------------------------------------------------------
# the bounds: at the stretched-out 4-link arm, over the whole parameter box, against Pinocchio
# --------------------------------------------------------------------------------------------------------------
def _F_pinocchio(spec, basis, q_rel, dpi):
    """M⁻¹δM = −ΔG·Mo at (q2..qn, δπ) from Pinocchio's CRBA (q1 = 0)."""
    arm = spec.arm
    names = parameter_names(arm.n)
    pi0 = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass])
    pi = pi0.copy()
    for k, nm in enumerate(basis.names):
        pi[names.index(nm)] += dpi[k]
    q = np.concatenate([[0.0], q_rel])
    model, data = pinocchio_model(arm, pi)
    M = crba(model, data, q)
    model0, data0 = pinocchio_model(arm, pi0)
    Mo = crba(model0, data0, q)
    return np.linalg.solve(M, M - Mo)


def test_point_bound_at_stretched_arm4_is_below_one_and_holds_at_every_vertex():
    """The E-form needs ρ(Ē) < 1 there (false: 0.93 with Ē's entries at different vertices, ρ(B̄) was 1.65); the
    Loewner form bounds |ΔG·Mo| over the whole box of 9 parameters at q = 0 with ρ < 1."""
    spec = _spec("arm4_full")
    basis = inertia_basis(spec.arm, spec.uncertainty)
    q = np.zeros((1, 3))
    U = en.enclose(basis, q, q).upper["delta_G_M_o"][0]
    assert np.all(np.isfinite(U))
    assert max(abs(np.linalg.eigvals(U))) < 0.9
    r = basis.pi_radius
    worst = np.zeros_like(U)
    for s in itertools.product([-1.0, 1.0], repeat=r.size):
        worst = np.maximum(worst, np.abs(_F_pinocchio(spec, basis, q[0], np.array(s) * r)))
    assert np.all(worst <= U * (1 + 1e-9))
    assert max(abs(np.linalg.eigvals(worst))) > 0.7  # the attained values: the bound is within 25 % of them in ρ


@pytest.mark.parametrize("width", [0.01, 0.04])
def test_box_bounds_near_stretched_arm4_hold_at_random_points(width):
    spec = _spec("arm4_full")
    basis = inertia_basis(spec.arm, spec.uncertainty)
    rng = np.random.default_rng(5)
    B = 12
    qm = rng.uniform(-0.3, 0.3, (B, 3))
    lo, hi = qm - width / 2, qm + width / 2
    enc = en.enclose(basis, lo, hi, fast=True)
    U = enc.upper["delta_G_M_o"]
    assert np.all(np.isfinite(U))  # the Loewner form over Q proves these boxes (ρ(Ē) ≥ 1 on some of them)
    r = basis.pi_radius
    for b in range(B):
        for _ in range(8):
            q = lo[b] + (hi[b] - lo[b]) * rng.random(3)
            d = rng.choice([-1.0, 1.0], r.size) * r * rng.uniform(0.8, 1.0, r.size)
            assert np.all(np.abs(_F_pinocchio(spec, basis, q, d)) <= U[b] * (1 + 1e-9) + 1e-12)


def test_pinocchio_peer_is_the_chain_model():
    """The peer used above is the model: M from Pinocchio equals Σ π_k Y_k of verify.chain at a random point."""
    spec = _spec("arm3")
    basis = inertia_basis(spec.arm, spec.uncertainty)
    q = np.array([0.4, -1.1])
    Y = en.basis_values(basis, q[None])[0]
    model, data = pinocchio_model(spec.arm)
    M = crba(model, data, np.concatenate([[0.0], q]))
    assert np.allclose(np.einsum("k,kij->ij", basis.pi_nominal, Y), M, rtol=1e-12, atol=1e-12)


def test_partition_json_says_null_where_rho_is_not_proved():
    """A box proved by the Loewner forms alone has no proved ρ(Ē) < 1: its ``rho`` is null, and the certificate
    stays strict JSON (an inf there used to make ``verify.bounds`` fail while writing)."""
    import json

    from verify.bnb import Partition

    z = np.zeros((2, 1))
    part = Partition(z, z + 1, z, z + 1, {"M_inv": np.ones((2, 2, 2))}, np.array([np.inf, 0.5]))
    doc = part.to_json()
    assert doc["rho"] == [None, 0.5]
    json.dumps(doc, allow_nan=False)
