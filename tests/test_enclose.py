"""The bound engine for n-link arms: enclosures contain the real values, the pool covers the box, witnesses attain.

Peers: numpy (float inverses and values at random points), Pinocchio (the mass matrix of the test basis), the
existing per-entry engine :mod:`verify.bounds` (the paper's arm), python-flint ``arb`` (rigorous point values).
"""

import json
from fractions import Fraction

import numpy as np
import pytest
from basis_fixture import example_spec, paper_basis, rod_chain_basis, scale_family

from verify import enclose as en
from verify.bnb import bound_basis, decides
from verify.spec import default_spec

SLACK = 1e-12  # relative: float evaluation of a random point may exceed the real value by rounding


def _random_boxes(rng, qlo, qhi, count, width):
    c = rng.uniform(qlo, qhi, (count, qlo.size))
    return c - width / 2, c + width / 2


def _random_points(rng, qlo, qhi, plo, phi, per_box):
    """Points of each box (B, ·) -> q (B·per_box, d), δπ (B·per_box, p), box index."""
    B = qlo.shape[0]
    u = rng.uniform(size=(B, per_box, qlo.shape[1]))
    v = rng.uniform(size=(B, per_box, plo.shape[1]))
    v[:, 0] = np.round(v[:, 0])  # a parameter vertex too: the worst cases sit there
    q = qlo[:, None] + u * (qhi - qlo)[:, None]
    dpi = plo[:, None] + v * (phi - plo)[:, None]
    return q.reshape(-1, qlo.shape[1]), dpi.reshape(-1, plo.shape[1]), np.repeat(np.arange(B), per_box)


# --------------------------------------------------------------------------------------------------------------
# the test basis itself, against independent models
# --------------------------------------------------------------------------------------------------------------
def test_paper_basis_is_the_lagrangian_mass_matrix():
    from verify.model import ArmModel

    spec = default_spec()
    basis, _, _ = paper_basis(spec)
    model = ArmModel(spec.arm)
    rng = np.random.default_rng(0)
    for q2, m in zip(rng.uniform(-np.pi, np.pi, 20), rng.uniform(0.5, 12, (20, 2))):
        Y = en.basis_values(basis, np.array([[q2]]))[0]
        M = np.einsum("k,kij->ij", m, Y)
        assert np.allclose(M, np.array(model.M([0.0, q2], m)), rtol=1e-13, atol=1e-13)


def test_rod_chain_basis_matches_pinocchio_crba():
    pinocchio = pytest.importorskip("pinocchio")  # a test dependency of issue 9; installed in the venv
    rng = np.random.default_rng(1)
    n = 4
    L = rng.uniform(0.3, 1.0, n)
    m = rng.uniform(0.5, 3.0, n)
    com = L * rng.uniform(0.2, 0.8, n)
    inertia = rng.uniform(0.01, 0.2, n)
    payload = 0.7
    basis = rod_chain_basis(L, m, com, inertia, payload)
    model = pinocchio.Model()
    parent = 0
    for i in range(n):
        place = pinocchio.SE3(np.eye(3), np.array([L[i - 1] if i else 0.0, 0.0, 0.0]))
        parent = model.addJoint(parent, pinocchio.JointModelRZ(), place, f"j{i}")
        model.appendBodyToJoint(parent, pinocchio.Inertia(m[i], np.array([com[i], 0, 0]),
                                                          np.diag([0.0, 0.0, inertia[i]])), pinocchio.SE3.Identity())
    model.appendBodyToJoint(parent, pinocchio.Inertia(payload, np.array([L[-1], 0, 0]), np.zeros((3, 3))),
                            pinocchio.SE3.Identity())
    data = model.createData()
    for _ in range(10):
        q = np.concatenate([[0.0], rng.uniform(-np.pi, np.pi, n - 1)])
        Mp = pinocchio.crba(model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T  # crba fills the upper triangle only
        Y = en.basis_values(basis, q[None, 1:])[0]
        assert np.allclose(np.einsum("k,kij->ij", basis.pi_nominal, Y), Mp, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------------------------------------------
def test_basis_intervals_contain_values_at_random_points():
    basis, qlo, qhi = scale_family(3)
    rng = np.random.default_rng(2)
    lo, hi = _random_boxes(rng, qlo, qhi, 50, 0.3)
    Ylo, Yhi = en.basis_intervals(basis, lo, hi)
    q, _, idx = _random_points(rng, lo, hi, np.zeros((50, 1)), np.zeros((50, 1)), 20)
    Y = en.basis_values(basis, q)
    tol = SLACK * np.max(np.abs(Y))
    assert np.all(Ylo[idx] <= Y + tol) and np.all(Y - tol <= Yhi[idx])
    # and the jacobian enclosures contain a finite difference at the centre of small boxes
    dlo, dhi = en.basis_jacobian_intervals(basis, lo, hi)
    c = 0.5 * (lo + hi)
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (en.basis_values(basis, c + e) - en.basis_values(basis, c - e)) / (2 * h)
        assert np.all(dlo[:, i] <= fd + 1e-6) and np.all(fd - 1e-6 <= dhi[:, i])


@pytest.mark.parametrize("n", [2, 3, 5])
def test_inverse_enclosure_contains_numpy_inverse(n):
    basis, qlo, qhi = scale_family(n)
    rng = np.random.default_rng(n)
    lo, hi = _random_boxes(rng, qlo, qhi, 40, 0.01)
    Y = en.basis_intervals(basis, lo, hi)
    p0 = np.broadcast_to(basis.pi_nominal, (40, basis.pi_nominal.size))
    Mo = en._combine(p0, p0, Y)
    # as a mean-value set about the centre (what enclose uses), and as a plain interval matrix
    c = 0.5 * (lo + hi)
    dY = en.basis_jacobian_intervals(basis, lo, hi)
    parts = [(en._combine(p0, p0, (dY[0][:, i], dY[1][:, i])), np.full(40, 0.005)) for i in range(n - 1)]
    Glo, Ghi, ok = en.inverse_enclosure(en._combine(p0, p0, en.basis_intervals(basis, c, c)), parts=parts)
    Nlo, Nhi, nok = en.inverse_enclosure(Mo)
    assert ok.mean() > 0.5  # most small boxes are proved
    assert np.all(ok[nok])  # the mean-value set is proved wherever the plain one is
    q, dpi, idx = _random_points(rng, lo, hi, np.zeros((40, 1)), np.zeros((40, 1)), 10)
    Yq = en.basis_values(basis, q)
    G = np.linalg.inv(np.einsum("k,bkij->bij", basis.pi_nominal, Yq))
    cond = np.linalg.cond(np.einsum("k,bkij->bij", basis.pi_nominal, Yq))
    tol = 1e-14 * (cond * np.max(np.abs(G), axis=(1, 2)))[:, None, None]  # numpy's own error
    for lo_, hi_, ok_ in ((Glo, Ghi, ok), (Nlo, Nhi, nok)):
        sel = ok_[idx]
        assert np.all(lo_[idx][sel] <= G[sel] + tol[sel]) and np.all(G[sel] - tol[sel] <= hi_[idx][sel])
    # the enclosure of a point matrix is tight
    Gp = en.inverse_enclosure((Mo[0], Mo[0]))
    assert np.all(Gp[1] - Gp[0] <= 1e-10 * np.max(np.abs(Gp[0]), axis=(1, 2), keepdims=True))


@pytest.mark.parametrize("point_a,point_b", [(False, False), (True, False), (False, True), (True, True)])
@pytest.mark.parametrize("scale", [1.0, 1e-160, 1e150])
def test_imatmul_encloses_exact_products_of_members(point_a, point_b, scale):
    """imatmul against exact rational arithmetic: for interval and point operands (one array for both ends, the
    one-matmul path), every product of matrices inside the operands lies in the enclosure, ends included, also
    where the products underflow (1e-160²) or are huge; point × point is within a few ulps."""
    rng = np.random.default_rng(int(point_a) + 2 * int(point_b) + (3 if scale < 1 else 7 if scale > 1 else 0))

    def operand(shape, point):
        m = rng.standard_normal(shape) * scale * 10.0 ** rng.integers(-3, 4, shape)
        if point:
            return (m, m)
        r = np.abs(rng.standard_normal(shape)) * np.abs(m) * 10.0 ** rng.integers(-16, 0, shape)
        return (m - r, m + r)

    a, b = operand((40, 2, 3), point_a), operand((40, 3, 4), point_b)
    lo, hi = en.imatmul(a, b)
    for t in range(6):  # the ends and random members
        def pick(iv, t=t):
            return iv[t % 2] if t < 2 else iv[0] + rng.uniform(0, 1, iv[0].shape) * (iv[1] - iv[0])

        A, B = np.clip(pick(a), *a), np.clip(pick(b), *b)
        for i in range(A.shape[0]):
            for r in range(2):
                for c in range(4):
                    exact = sum(Fraction(A[i, r, j]) * Fraction(B[i, j, c]) for j in range(3))
                    assert Fraction(lo[i, r, c]) <= exact <= Fraction(hi[i, r, c])
    if point_a and point_b:
        C = a[0] @ b[0]
        width = np.abs(hi - lo) / np.maximum(np.abs(a[0]) @ np.abs(b[0]), 1e-300)
        assert np.all(width < 1e-13) and np.all((lo <= C) & (C <= hi))


def test_neumann_upper_bounds_the_inverse_and_refuses_rho_above_one():
    rng = np.random.default_rng(3)
    E = rng.uniform(0, 1, (200, 4, 4))
    E *= rng.uniform(0.2, 1.6, (200, 1, 1)) / np.max(np.abs(np.linalg.eigvals(E)), axis=1)[:, None, None]
    b = rng.uniform(0, 1, (200, 4, 2))
    Y, ok, theta = en.neumann_upper(E, b)
    rho = np.max(np.abs(np.linalg.eigvals(E)), axis=1)
    assert np.all(rho[ok] < 1) and np.all(theta[ok] >= rho[ok] * (1 - 1e-12))
    assert ok[rho < 0.95].all()  # not over-cautious away from the boundary
    exact = np.linalg.solve(np.eye(4) - E[ok], b[ok])
    assert np.all(Y[ok] >= exact * (1 - 1e-12))
    assert np.all(Y[ok] <= exact * (1 + 1e-6) + 1e-12)


def test_decides_is_the_exact_sign_of_the_residual():
    rng = np.random.default_rng(4)
    for _ in range(200):
        B = rng.uniform(0, 0.5, (3, 3))
        x = rng.uniform(0.1, 1, 3)
        r = x - B @ x
        if np.all(r > 1e-9):
            assert decides(B, x)
        elif np.any(r < -1e-9):
            assert not decides(B, x)
    # a residual that is zero in exact arithmetic (B x = x) is not > 0
    assert not decides(np.array([[0.5, 0.5], [0.5, 0.5]]), np.array([1.0, 1.0]))
    # 0.1 + 0.2 > 0.3 in floats and in exact binary64 values: (1 − B)x with B = (0.1, 0.2)/0.3-ish
    B = np.array([[0.1, 0.2], [0.0, 0.0]])
    x = np.array([1.0, 1.0])
    assert decides(B, x) == (Fraction(1) - Fraction(0.1) - Fraction(0.2) > 0)
    assert not decides(np.array([[np.inf, 0.0], [0.0, 0.0]]), np.array([1.0, 1.0]))


# --------------------------------------------------------------------------------------------------------------
# the enclosures of the four matrices
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n, width, split", [(2, 0.2, False), (3, 0.02, False), (3, 0.02, True), (4, 0.01, True)])
def test_random_points_never_exceed_box_upper(n, width, split):
    basis, qlo, qhi = scale_family(n)
    rng = np.random.default_rng(10 + n)
    B = 30
    lo, hi = _random_boxes(rng, qlo, qhi, B, width)
    dpi = basis.pi_radius
    plo, phi = np.broadcast_to(-dpi, (B, dpi.size)).copy(), np.broadcast_to(dpi, (B, dpi.size)).copy()
    if split:  # random parameter sub-boxes
        a, b = rng.uniform(-1, 1, (2, B, dpi.size)) * dpi
        plo, phi = np.minimum(a, b), np.maximum(a, b)
    enc = en.enclose(basis, lo, hi, plo, phi)
    assert enc.ok.mean() > 0.5
    q, d, idx = _random_points(rng, lo, hi, plo, phi, 30)
    vals = en.point_values(basis, q, d)
    for name in en.QUANTITIES:
        v = np.abs(vals[name])
        u = enc.upper[name][idx]
        assert np.all(v <= u * (1 + SLACK) + SLACK * np.max(v)), name


def test_paper_arm_box_uppers_hold_against_dense_sampling():
    basis, qlo, qhi = paper_basis(default_spec())
    rng = np.random.default_rng(5)
    lo = np.linspace(qlo[0], qhi[0], 65)[:-1, None]
    hi = np.linspace(qlo[0], qhi[0], 65)[1:, None]
    enc = en.enclose(basis, lo, hi)
    q, d, idx = _random_points(rng, lo, hi, np.broadcast_to(-basis.pi_radius, (64, 2)),
                               np.broadcast_to(basis.pi_radius, (64, 2)), 50)
    vals = en.point_values(basis, q, d)
    for name in en.QUANTITIES:
        v = np.abs(vals[name])
        assert np.all(v <= enc.upper[name][idx] * (1 + SLACK) + 1e-15), name


def test_arb_values_contain_float_values():
    basis, qlo, qhi = scale_family(3)
    rng = np.random.default_rng(6)
    for _ in range(5):
        q = rng.uniform(qlo, qhi)
        d = rng.uniform(-1, 1, basis.pi_radius.size) * basis.pi_radius
        fl = en.point_values(basis, q[None], d[None])
        ar = en.arb_values(basis, q, d)
        for name in en.QUANTITIES:
            for i in range(3):
                for j in range(3):
                    ball = ar[name][i][j]
                    assert float(ball.rad()) < 1e-10 * (1 + abs(float(ball.mid())))
                    assert abs(float(ball.mid()) - fl[name][0, i, j]) <= 1e-9 * (1 + abs(fl[name][0, i, j]))


# --------------------------------------------------------------------------------------------------------------
# the pool on the paper's arm, against the existing engine
# --------------------------------------------------------------------------------------------------------------
PAPER_BOXES = 1000
PAPER_FACTOR = 1.3  # measured: ≤ 1.22 at 1000 boxes (ΔG·Mo), ≤ 1.0007 at 20000 boxes


@pytest.fixture(scope="module")
def paper_result():
    basis, qlo, qhi = paper_basis(default_spec())
    return basis, qlo, qhi, bound_basis(basis, qlo, qhi, max_boxes=PAPER_BOXES)


def test_paper_upper_is_between_old_lower_and_a_factor_of_old_upper(paper_result, default_bounds):
    _, _, _, res = paper_result
    for name in en.QUANTITIES:
        up = np.asarray(res.bounds[name].upper)
        old_lo = np.asarray(default_bounds[name].lower)
        old_up = np.asarray(default_bounds[name].upper)
        assert np.all(up >= old_lo), name  # soundness against the old engine's attained values
        big = old_up > 1e-6 * old_up.max()
        assert np.all(up[big] <= PAPER_FACTOR * old_up[big]), (name, up / old_up)
        # an entry that is identically zero (the old engine proved it) stays small relative to its matrix
        assert np.all(up[~big] <= 0.05 * old_up.max()), name


def test_paper_witnesses_lie_in_the_box_and_attain_the_lower(paper_result, default_bounds):
    basis, qlo, qhi, res = paper_result
    for name in en.QUANTITIES:
        b = res.bounds[name]
        for i in range(2):
            for j in range(2):
                e = b.entries[i][j]
                q, d = e.witness[:1], e.witness[1:]
                assert np.all(qlo <= q) and np.all(q <= qhi)
                assert np.all(np.abs(d) <= basis.pi_radius)
                v = abs(en.point_values(basis, q[None], d[None])[name][0, i, j])
                assert e.lower <= e.upper
                # equal up to float rounding of v (a zero entry: arb's ball holds 0, so lower = 0)
                assert abs(v - e.lower) <= 1e-12 * v + 1e-14 * np.max(b.lower)
        # the lowers agree with the old engine's attained values (both are values of the same function)
        assert np.allclose(b.lower, default_bounds[name].lower, rtol=1e-6, atol=1e-9), name


def test_partition_covers_the_box_and_proves_the_uppers(paper_result):
    basis, qlo, qhi, res = paper_result
    part = res.partition
    lo = np.hstack([part.qlo, part.plo])
    hi = np.hstack([part.qhi, part.phi])
    full_lo = np.concatenate([qlo, -basis.pi_radius])
    full_hi = np.concatenate([qhi, basis.pi_radius])
    assert np.all(lo >= full_lo) and np.all(hi <= full_hi) and np.all(lo < hi)
    # exact volumes: the boxes fill the box ...
    vol = sum(np.prod([Fraction(h) - Fraction(l) for l, h in zip(a, b)]) for a, b in zip(lo, hi))
    assert vol == np.prod([Fraction(h) - Fraction(l) for l, h in zip(full_lo, full_hi)])
    # ... without overlapping interiors, so their union (closed, of full measure) is the box
    overlap = np.all((lo[:, None] < hi[None]) & (lo[None] < hi[:, None]), axis=2)
    assert overlap.sum() == len(part)
    # the uppers are the largest box uppers, and each box's enclosure is reproduced from its box alone, except
    # where the box keeps an ancestor's smaller upper (flagged ``inherited``: the box's own enclosure is larger)
    for name in en.QUANTITIES:
        assert np.array_equal(part.upper[name].max(axis=0), np.asarray(res.bounds[name].upper))
    pick = np.random.default_rng(7).choice(len(part), 50, replace=False)
    again = en.enclose(basis, part.qlo[pick], part.qhi[pick], part.plo[pick], part.phi[pick])
    own = ~part.inherited[pick]
    assert own.sum() >= 25
    for name in en.QUANTITIES:
        assert np.array_equal(again.upper[name][own], part.upper[name][pick][own]), name
        assert np.all(again.upper[name] >= part.upper[name][pick]), name
    assert any(np.any(again.upper[k][~own] > part.upper[k][pick][~own]) for k in en.QUANTITIES) or own.all()
    doc = json.loads(json.dumps(res.to_json()))
    assert len(doc["partition"]["q"]) == len(part) and len(doc["partition"]["q"][0][0]) == 2


def test_stop_hook_ends_refinement_early():
    basis, qlo, qhi = paper_basis(default_spec())
    calls = []

    def stop(U):
        calls.append(U)
        return len(calls) >= 3

    res = bound_basis(basis, qlo, qhi, max_boxes=5000, stop=stop, polish=False)
    assert len(calls) == 3 and res.boxes < 5000
    assert set(calls[-1]) == set(en.QUANTITIES) and calls[-1]["M_inv"].shape == (2, 2)


@pytest.mark.slow
def test_three_link_family_bounds_hold_against_sampling():
    basis, qlo, qhi = scale_family(3)
    qlo, qhi = np.array([0.5, 0.5]), np.array([0.9, 0.9])  # a sub-range: the full one is the benchmark's
    res = bound_basis(basis, qlo, qhi, max_boxes=3000)
    rng = np.random.default_rng(8)
    q = rng.uniform(qlo, qhi, (2000, 2))
    d = rng.choice([-1.0, 1.0], (2000, basis.pi_radius.size)) * basis.pi_radius
    vals = en.point_values(basis, q, d)
    for name in en.QUANTITIES:
        up = np.asarray(res.bounds[name].upper)
        assert np.all(np.abs(vals[name]) <= up * (1 + SLACK)), name
        assert np.all(np.asarray(res.bounds[name].lower) <= up)


# --------------------------------------------------------------------------------------------------------------
# part A's model (verify.chain.inertia_basis) on the shipped n-link examples
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("example", ["arm2_vertical", "arm3", "arm4_full"])
def test_chain_examples_box_uppers_hold_against_sampling(example):

    from verify.chain import inertia_basis

    spec = example_spec(example)
    basis = inertia_basis(spec.arm, spec.uncertainty)
    q = np.array(spec.uncertainty.q)
    rng = np.random.default_rng(20)
    B = 40
    lo, hi = _random_boxes(rng, q[:, 0], q[:, 1], B, 0.05)
    dpi = basis.pi_radius
    plo, phi = np.broadcast_to(-dpi, (B, dpi.size)).copy(), np.broadcast_to(dpi, (B, dpi.size)).copy()
    enc = en.enclose(basis, lo, hi, plo, phi)
    assert enc.ok.mean() > 0.9  # part A's short closed forms: 0.05 rad boxes are proved nearly everywhere
    qs, d, idx = _random_points(rng, lo, hi, plo, phi, 30)
    vals = en.point_values(basis, qs, d)
    for name in en.QUANTITIES:
        v = np.abs(vals[name])
        assert np.all(v <= enc.upper[name][idx] * (1 + SLACK) + SLACK * np.max(v)), name


def test_fixture_family_is_part_a_model():
    """The bench family from the test basis (raw Jacobian products) and from verify.chain agree."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent.parent / "bench"))
    import scale

    for n in (2, 4):
        a, alo, ahi = scale.family(n, fixture=False)
        b, blo, bhi = scale.family(n, fixture=True)
        assert np.array_equal(alo, blo) and np.array_equal(ahi, bhi)
        q = np.random.default_rng(n).uniform(alo, ahi, (20, n - 1))
        for pi_a, pi_b in ((a.pi_nominal, b.pi_nominal), (a.pi_nominal + a.pi_radius, None)):
            Ma = np.einsum("k,bkij->bij", pi_a, en.basis_values(a, q))
            if pi_b is None:  # the same parameter point, matched by name
                pi_b = np.array([dict(zip(a.names, pi_a))[{"payload": "m_payload"}.get(k, k)] for k in b.names])
            Mb = np.einsum("k,bkij->bij", pi_b, en.basis_values(b, q))
            assert np.allclose(Ma, Mb, rtol=1e-13, atol=1e-13)
