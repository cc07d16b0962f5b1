"""The mean-value form of ∂A_k/∂q (A_k = Mo⁻¹Y_k) in verify.enclose: the Hessian of the basis and the bound.

Peers: difference quotients of the basis' Jacobian (mean-value theorem: the quotient over a segment inside a box
is a value of the derivative in the box) and the float derivative G(∂Y_k − ∂Mo·A_k) at sampled points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from basis_fixture import example_spec

from verify import enclose as en
from verify.chain import inertia_basis
from verify.spec import load_spec

EXAMPLES = Path(__file__).parent.parent / "examples" / "nlink"


def _basis(name):
    spec = example_spec(name)
    return inertia_basis(spec.arm, spec.uncertainty)


def _jacobian(basis, q):
    f = en.basis_functions(basis)
    return np.array(f.jacobian(q)).reshape(f.p * f.n * f.n, f.d, order="F")  # rows: Y_k column-major


@pytest.mark.parametrize("name", ["arm3", "arm4_full"])
def test_hessian_enclosure_holds_difference_quotients(name):
    basis = _basis(name)
    f = en.basis_functions(basis)
    rng = np.random.default_rng(5)
    d, h = f.d, 1e-4
    for _ in range(6):
        c = rng.uniform(-np.pi, np.pi, d)
        lo, hi = c - 0.05, c + 0.05
        H = en.basis_hessian_intervals(basis, lo[None], hi[None])  # (1, d, d, p, n, n)
        for _ in range(4):
            q = rng.uniform(lo, hi - h)
            J0 = _jacobian(basis, q)
            for j in range(d):
                e = np.zeros(d)
                e[j] = h
                quot = (_jacobian(basis, q + e) - J0) / h  # (p·n², d): ∂²Y/∂q_j∂q_i at a point of the box
                for i in range(d):
                    v = en._unstack(quot[:, i][:, None], f.p, f.n)[0]
                    tol = 1e-9 * (1.0 + np.abs(v))
                    assert np.all(v >= H[0][0, j, i] - tol) and np.all(v <= H[1][0, j, i] + tol), (j, i)


def _dA_at(basis, q):
    """Float ∂A_k/∂q_i at points q (N, d) -> (N, d, p, n, n), A_k = Mo⁻¹Y_k: G(∂Y_k − ∂Mo·A_k)."""
    pi0 = np.asarray(basis.pi_nominal)
    Y = en.basis_values(basis, q)
    dY = en.basis_jacobian_intervals(basis, q, q)[0]  # point enclosures: their lower ends are the floats
    G = np.linalg.inv(np.einsum("k,bkij->bij", pi0, Y))
    A = G[:, None] @ Y
    out = []
    for i in range(q.shape[1]):
        dMo = np.einsum("k,bkij->bij", pi0, dY[:, i])
        out.append(G[:, None] @ (dY[:, i] - dMo[:, None] @ A))
    return np.stack(out, axis=1)


def _bound(basis, lo, hi):
    qm = np.clip(0.5 * lo + 0.5 * hi, lo, hi)
    rad = np.maximum(en._up(hi - qm), en._up(qm - lo))
    Yp = en.basis_intervals(basis, qm, qm)
    dY = en.basis_jacobian_intervals(basis, lo, hi)
    shape = (lo.shape[0], len(basis.Y), basis.n, basis.n)
    whole = (np.full(shape, -np.inf), np.full(shape, np.inf))
    crude = np.full((lo.shape[0], lo.shape[1]) + shape[1:], np.inf)
    return en._derivative_bound(basis, lo, hi, Yp, dY, rad, whole, crude)


@pytest.mark.parametrize("name", ["arm3", "arm4_full"])
def test_derivative_bound_holds_at_sampled_points_and_is_tight_on_small_boxes(name):
    basis = _basis(name)
    rng = np.random.default_rng(11)
    d = basis.n - 1
    widths = np.array([0.002, 0.01, 0.02, 0.05])
    c = rng.uniform(-np.pi, np.pi, (len(widths) * 3, d))
    w = np.repeat(widths, 3)[:, None]
    lo, hi = c - w, c + w
    bound = _bound(basis, lo, hi)
    proved = np.all(np.isfinite(bound), axis=(1, 2, 3, 4))
    assert proved[:6].all()  # the narrow boxes are always proved
    for b in np.flatnonzero(proved):
        q = rng.uniform(lo[b], hi[b], (40, d))
        v = np.abs(_dA_at(basis, q)).max(axis=0)
        assert np.all(v <= bound[b] * (1 + 1e-9) + 1e-12), b
        if w[b, 0] <= 0.002:  # 2 mrad: the bound is the derivative's size, not cond(Mo)² times it
            excess = bound[b] - 1.5 * v
            assert np.all(excess <= 0.02 * v.max()), np.max(excess) / v.max()


def test_checker_derivative_bound_holds_at_sampled_points_and_matches_the_producer():
    """The checker's own arb version (verify.checkchain, with verify.armball's second derivatives) bounds the same
    derivative: it holds at sampled points and is within 10 % (+ 0.1 % of the largest entry) of the producer's on
    the same box (and never more than 1 % tighter: a checker far tighter than the producer would point at a bug
    in one of them)."""
    from flint import arb, ctx

    from verify import checkchain
    from verify.armball import ChainArm
    from verify.chain import parameter_names

    spec = load_spec(EXAMPLES / "arm3.toml")
    basis = inertia_basis(spec.arm, spec.uncertainty)
    arm = spec.arm
    exact = ChainArm(arm.lengths, [k.r for k in arm.links], arm.masses, [k.inertia for k in arm.links],
                     arm.payload.mass)
    kept = [parameter_names(arm.n).index(nm) for nm in basis.names]
    ev = checkchain.BoxEvaluator(exact, kept)
    rng = np.random.default_rng(2)
    old = ctx.prec
    ctx.prec = checkchain.PRECISION_BITS
    try:
        for c in rng.uniform(-np.pi, np.pi, (3, 2)):
            lo, hi = c - 0.005, c + 0.005
            Q = [checkchain._ball(a, b) for a, b in zip(lo, hi)]
            qc = [b.mid() for b in Q]
            Yc, dYc = ev._basis(qc, derivatives=True)
            Y, dY = ev._basis(Q, derivatives=True)
            dMo = [checkchain._sum(ev.pi0, dY[v], 3) for v in range(2)]
            G = checkchain._inv_mv(checkchain._sum(ev.pi0, Yc, 3), list(zip(dMo, [b - m for b, m in zip(Q, qc)])))
            x = checkchain._derivative_bound(Yc, dYc, ev._second(Q), G, Y, dMo, [b - m for b, m in zip(Q, qc)],
                                             ev.pi0, 3)
            assert x is not None
            mine = np.array([[[[float(x[v][k][i, j]) for j in range(3)] for i in range(3)] for k in range(len(Y))]
                             for v in range(2)])
            v = np.abs(_dA_at(basis, rng.uniform(lo, hi, (40, 2)))).max(axis=0)
            assert np.all(v <= mine * (1 + 1e-9) + 1e-12)
            producer = _bound(basis, lo[None], hi[None])[0]
            # the checker takes A over Q as G(Q)·Y(Q), the producer by a Krawczyk step: up to 4 % looser here
            tol = 1e-3 * producer.max()
            assert np.all(mine <= producer * 1.1 + tol) and np.all(producer <= mine * 1.01 + tol)
            assert isinstance(x[0][0][0, 0], arb)
    finally:
        ctx.prec = old
