"""The mean-value form of F = M⁻¹δM through E = Mo⁻¹δM, and decide-then-tighten (issue 9).

Peers: numpy (float values at random points of each box, finite differences), exact rational M-matrix tests
(:func:`verify.exact.m_matrix_test`) for the decision targets.
"""

from pathlib import Path

import numpy as np
import pytest
from basis_fixture import example_spec

from verify import enclose as en
from verify.bnb import bound_basis, decision_targets, is_m_matrix_bound
from verify.chain import inertia_basis

SLACK = 1e-12
EXAMPLES = Path(__file__).parent.parent / "examples" / "nlink"


def _example_basis(name):
    spec = example_spec(name)
    q = np.array(spec.uncertainty.q)
    return inertia_basis(spec.arm, spec.uncertainty), q[:, 0], q[:, 1]


def _boxes(rng, basis, qlo, qhi, B, width, split):
    c = rng.uniform(qlo, qhi, (B, qlo.size))
    dpi = basis.pi_radius
    plo, phi = np.broadcast_to(-dpi, (B, dpi.size)).copy(), np.broadcast_to(dpi, (B, dpi.size)).copy()
    if split:  # random parameter sub-boxes, not centred on the nominal
        a, b = rng.uniform(-1, 1, (2, B, dpi.size)) * dpi
        plo, phi = np.minimum(a, b), np.maximum(a, b)
    return c - width / 2, c + width / 2, plo, phi


def _points(rng, qlo, qhi, plo, phi, per_box):
    B, d, p = qlo.shape[0], qlo.shape[1], plo.shape[1]
    u = rng.uniform(size=(B, per_box, d))
    v = rng.uniform(size=(B, per_box, p))
    v[:, : per_box // 2] = np.round(v[:, : per_box // 2])  # half at parameter vertices: the worst cases sit there
    q = qlo[:, None] + u * (qhi - qlo)[:, None]
    dpi = plo[:, None] + v * (phi - plo)[:, None]
    return q.reshape(-1, d), dpi.reshape(-1, p), np.repeat(np.arange(B), per_box)


def _mean_value_alone(basis, qlo, qhi, plo, phi):
    """:func:`verify.enclose._product_mean_value` with no a priori bound (the bootstrap alone)."""
    qm = 0.5 * qlo + 0.5 * qhi
    rad = np.maximum(np.nextafter(qhi - qm, np.inf), np.nextafter(qm - qlo, np.inf))
    Y = en.basis_intervals(basis, qlo, qhi)
    dY = en.basis_jacobian_intervals(basis, qlo, qhi)
    point = en._forms(basis, en.basis_intervals(basis, qm, qm), plo, phi, True)[0]
    G = en._forms(basis, Y, plo, phi, False, (en.basis_intervals(basis, qm, qm), dY, rad), second_order=False)[6]
    none = {k: np.full_like(v, np.inf) for k, v in point.items()}
    return en._product_mean_value(basis, Y, dY, rad, plo, phi, point, none, G), point


@pytest.mark.parametrize("example, width, split", [("arm3", 0.02, False), ("arm3", 0.06, True),
                                                   ("arm4_full", 0.02, False), ("arm2_vertical", 0.2, True)])
def test_mean_value_form_alone_never_below_values_at_random_points(example, width, split):
    basis, qlo, qhi = _example_basis(example)
    rng = np.random.default_rng(31)
    lo, hi, plo, phi = _boxes(rng, basis, qlo, qhi, 40, width, split)
    up, _ = _mean_value_alone(basis, lo, hi, plo, phi)
    proved = np.all(np.isfinite(up["delta_G_M_o"]), axis=(1, 2))
    assert proved.mean() > 0.5  # the bootstrap closes on most narrow boxes
    q, d, idx = _points(rng, lo, hi, plo, phi, 40)
    vals = en.point_values(basis, q, d)
    for name in ("delta_G_M_o", "delta_G", "M_inv"):
        v = np.abs(vals[name])
        assert np.all(v <= up[name][idx] * (1 + SLACK) + SLACK * np.max(v)), name


@pytest.mark.parametrize("fast", [False, True])
def test_fast_and_full_enclosures_hold_at_random_points(fast):
    basis, qlo, qhi = _example_basis("arm3")
    rng = np.random.default_rng(32)
    lo, hi, plo, phi = _boxes(rng, basis, qlo, qhi, 40, 0.04, True)
    enc = en.enclose(basis, lo, hi, plo, phi, fast=fast)
    q, d, idx = _points(rng, lo, hi, plo, phi, 40)
    vals = en.point_values(basis, q, d)
    for name in en.QUANTITIES:
        v = np.abs(vals[name])
        assert np.all(v <= enc.upper[name][idx] * (1 + SLACK) + SLACK * np.max(v)), name


def _vertex_sup(basis, lo, hi, k=3):
    """Largest |M⁻¹δM| over a k×k… grid of each box and every vertex of the whole parameter box (floats)."""
    import itertools

    out = []
    signs = np.array(list(itertools.product([-1.0, 1.0], repeat=basis.pi_radius.size)))
    for a, b in zip(lo, hi):
        g = np.stack(np.meshgrid(*[np.linspace(x, y, k) for x, y in zip(a, b)], indexing="ij"), -1).reshape(-1, a.size)
        q = np.repeat(g, len(signs), axis=0)
        d = np.tile(signs * basis.pi_radius, (len(g), 1))
        out.append(np.abs(en.point_values(basis, q, d)["delta_G_M_o"]).max(axis=0))
    return np.array(out)


def test_the_new_form_bounds_the_product_tightly_on_narrow_boxes():
    """On 0.02 rad boxes of arm3 the product bound is within 1.5× (plus 10 % of the box's largest entry) of the
    values at the parameter vertices on a grid of the box — the cancelling form M⁻¹dM M⁻¹Mo − M⁻¹dMo of
    :func:`verify.enclose._mean_value` was 3–6× there — and never below the point form at the box's centre."""
    basis, qlo, qhi = _example_basis("arm3")
    rng = np.random.default_rng(33)
    lo, hi, plo, phi = _boxes(rng, basis, qlo, qhi, 12, 0.02, False)
    up, point = _mean_value_alone(basis, lo, hi, plo, phi)
    U = up["delta_G_M_o"]
    assert np.all(U >= point["delta_G_M_o"])
    seen = _vertex_sup(basis, lo, hi)
    scale = seen.max(axis=(1, 2), keepdims=True)
    assert np.all(U >= seen * (1 - SLACK))
    assert np.all(U <= seen * 1.5 + 0.1 * scale)


def test_derivative_of_F_is_the_sandwich_of_the_derivative_of_E():
    """∂F/∂q_i = (I − F)(∂E/∂q_i)(I − F) for F = M⁻¹δM, E = Mo⁻¹δM (the identity the form rests on), by central
    differences; and D_i = Σ_k |δπ_k| |∂A_k/∂q_i| bounds |∂E/∂q_i| at every point."""
    basis, qlo, qhi = _example_basis("arm3")
    rng = np.random.default_rng(34)
    pi0, r = basis.pi_nominal, basis.pi_radius
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(qlo, qhi)
        dpi = rng.uniform(-1, 1, r.size) * r

        def FE(z, dpi=dpi):
            Y = en.basis_values(basis, z[None])[0]
            Mo = np.einsum("k,kij->ij", pi0, Y)
            dM = np.einsum("k,kij->ij", dpi, Y)
            return np.linalg.solve(Mo + dM, dM), np.linalg.solve(Mo, dM)

        F, _ = FE(q)
        I = np.eye(basis.n)
        for i in range(q.size):
            e = np.zeros(q.size)
            e[i] = h
            dF = (FE(q + e)[0] - FE(q - e)[0]) / (2 * h)
            dE = (FE(q + e)[1] - FE(q - e)[1]) / (2 * h)
            assert np.allclose(dF, (I - F) @ dE @ (I - F), rtol=1e-5, atol=1e-7)


def test_decision_targets_make_every_bound_below_them_an_m_matrix():
    rng = np.random.default_rng(35)
    tau = 0.995
    for n in (2, 3, 4, 6):
        for _ in range(30):
            L = rng.uniform(0, 1, (n, n)) * rng.uniform(0.01, 3, (n, 1))  # rows of very different sizes
            L *= rng.uniform(0.1, 0.98) * tau / max(abs(np.linalg.eigvals(L)))
            T = decision_targets(L, tau)
            assert T is not None and np.all(T >= L)
            for B in (T, L + rng.uniform(0, 1, (n, n)) * (T - L)):
                assert is_m_matrix_bound(B, tau) and is_m_matrix_bound(B, 1.0)
            assert not is_m_matrix_bound(2 * T, tau) or max(abs(np.linalg.eigvals(2 * T))) < tau
        # the values attained refute: no targets
        L = rng.uniform(0, 1, (n, n))
        L *= 1.01 * tau / max(abs(np.linalg.eigvals(L)))
        assert decision_targets(L, tau) is None
    assert not is_m_matrix_bound(np.array([[np.inf, 0.0], [0.0, 0.0]]), tau)


def test_decide_mode_ends_decided_and_sound():
    """decide + stop ends once the product is decided, with far fewer boxes than tightening every entry, and the
    uppers still hold at 4 000 random points of the real box (half of them at parameter vertices)."""
    basis, qlo, qhi = _example_basis("arm2_vertical")
    tau = 0.995
    name = "delta_G_M_o"
    res = bound_basis(basis, qlo, qhi, max_boxes=400, decide=(name, tau), polish=False,
                      stop=lambda U: is_m_matrix_bound(U[name], tau) and is_m_matrix_bound(U[name], 1.0))
    full = bound_basis(basis, qlo, qhi, max_boxes=400, polish=False)
    assert res.boxes < full.boxes / 4
    up = np.asarray(res.bounds[name].upper)
    assert is_m_matrix_bound(up, tau) and is_m_matrix_bound(up, 1.0)
    rng = np.random.default_rng(36)
    q = rng.uniform(qlo, qhi, (4000, qlo.size))
    d = rng.uniform(-1, 1, (4000, basis.pi_radius.size))
    d[:2000] = np.sign(d[:2000])
    vals = en.point_values(basis, q, d * basis.pi_radius)
    for k in en.QUANTITIES:
        assert np.all(np.abs(vals[k]) <= np.asarray(res.bounds[k].upper) * (1 + SLACK)), k


def test_mirror_halves_the_box_and_its_uppers_hold_on_the_whole_box():
    """M(−q) = M(q) (checked here at random points), so bounding q2 ≥ 0 of a symmetric Q bounds all of Q: the
    mirrored run's uppers hold at random points with q2 < 0 too, and an asymmetric Q is refused."""
    basis, qlo, qhi = _example_basis("arm3")
    rng = np.random.default_rng(37)
    q = rng.uniform(qlo, qhi, (200, qlo.size))
    assert np.array_equal(en.basis_values(basis, q), en.basis_values(basis, -q))
    sub = np.array([0.8, 0.8])
    res = bound_basis(basis, -sub, sub, max_boxes=300, mirror=True, polish=False)
    assert np.all(res.partition.qlo[:, 0] >= 0.0) and res.partition.to_json()["mirror"] is True
    q = rng.uniform(-sub, sub, (3000, 2))
    q[:1500, 0] = -np.abs(q[:1500, 0])  # half in the mirrored half, which no box covers
    d = rng.choice([-1.0, 1.0], (3000, basis.pi_radius.size)) * basis.pi_radius
    vals = en.point_values(basis, q, d)
    for k in en.QUANTITIES:
        assert np.all(np.abs(vals[k]) <= np.asarray(res.bounds[k].upper) * (1 + SLACK)), k
    with pytest.raises(ValueError, match="symmetric"):
        bound_basis(basis, np.array([-0.8, 0.0]), sub, max_boxes=10, mirror=True)
