"""The checker's Loewner forms (verify.checkloewner): the arb LDLᵀ proof against numpy's eigenvalues, and the
bounds over a whole parameter box of the arm4 example against Pinocchio's CRBA at vertices and random points."""

import itertools

import numpy as np
import pytest
from basis_fixture import example_spec
from flint import arb, arb_mat, ctx
from test_chain_pinocchio import crba, pinocchio_model

from verify import checkchain
from verify.armball import ChainArm
from verify.checkcore import MATRIX_BOUNDS
from verify.checkloewner import loewner_radius, positive_definite


def balls(A, rad=0.0):
    n = A.shape[0]
    return arb_mat([[arb(float(A[i, j]), rad) for j in range(n)] for i in range(n)])


def mids(A, n):
    return np.array([[float(A[i, j].mid()) for j in range(n)] for i in range(n)])


def test_ldl_proof_agrees_with_numpy_eigenvalues():
    """Clearly definite matrices are proved, clearly indefinite or semidefinite-minus ones refused; a proof holds
    for sampled symmetric members of the balls (numpy eigvalsh, an independent method)."""
    rng = np.random.default_rng(5)
    ctx.prec = 96
    proved = refused = 0
    for _ in range(200):
        n = int(rng.integers(2, 7))
        Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        lam = rng.uniform(0.1, 10.0, n) * rng.choice([1.0, 1.0, -1.0], n)  # about a third indefinite
        lam[rng.integers(n)] *= 10.0 ** rng.uniform(-4, 0)
        A = (Q * lam) @ Q.T
        A = 0.5 * (A + A.T)
        low = np.linalg.eigvalsh(A).min()
        if low > 1e-8 * np.abs(lam).max():
            assert positive_definite(balls(A))
            proved += 1
        elif low < -1e-8 * np.abs(lam).max():
            assert not positive_definite(balls(A))
            refused += 1
    assert proved > 30 and refused > 30
    # a ball wide enough to hold an indefinite member is refused, a narrower one proved; members of the proved
    # ball are positive definite
    A = np.array([[1.0, 0.5], [0.5, 0.26]])  # eigenvalues 1.25, 0.01
    assert not positive_definite(balls(A, 0.02)) and positive_definite(balls(A, 1e-3))
    for _ in range(200):
        E = rng.uniform(-1e-3, 1e-3, (2, 2))
        assert np.linalg.eigvalsh(A + np.tril(E) + np.tril(E, -1).T).min() > 0
    assert not positive_definite(balls(-np.eye(3))) and not positive_definite(balls(np.diag([1.0, 0.0, 1.0])))


@pytest.fixture(scope="module")
def arm4():
    spec = example_spec("arm4_full")  # the box where the E-forms fail at the stretched-out arm
    a, u = spec.arm, spec.uncertainty
    arm = ChainArm(a.lengths, [k.r for k in a.links], a.masses, [k.inertia for k in a.links], a.payload.mass)
    rel = np.array([*u.mass, *u.inertia, u.payload])
    return spec, arm, rel * np.array(arm.nominal)


def pin_quantities(model_of, q, pi0, dpi):
    """M⁻¹, ΔG, ΔG·Mo, |ΔG||Mo| from Pinocchio's CRBA at q with π0 and π0 + δπ."""
    model, data = model_of(pi0)
    Mo = crba(model, data, q)
    model, data = model_of(pi0 + dpi)
    Minv = np.linalg.inv(crba(model, data, q))
    DG = Minv - np.linalg.inv(Mo)
    return {"M_inv": Minv, "delta_G": DG, "delta_G_M_o": DG @ Mo, "abs_delta_G_abs_M_o": np.abs(DG) @ np.abs(Mo)}


@pytest.mark.parametrize("case", ["stretched", "random"])
def test_loewner_bounds_hold_at_vertices_and_random_points_of_the_arm4_box(arm4, case):
    spec, arm, half = arm4
    ctx.prec = 96
    n, p = arm.n, len(half)
    ev = checkchain.BoxEvaluator(arm, list(range(p)))
    pi0 = np.array(arm.nominal)
    rng = np.random.default_rng(17 if case == "stretched" else 23)
    qs = [np.zeros(n)] if case == "stretched" else [np.r_[0.0, rng.uniform(-np.pi, np.pi, n - 1)] for _ in range(2)]
    cache = {}

    def model_of(pi):
        key = tuple(pi)
        if key not in cache:
            cache[key] = pinocchio_model(spec.arm, pi)
        return cache[key]

    for q in qs:
        Y, _ = ev._basis([arb(float(v)) for v in q[1:]])
        # the whole box (c = 0) and an off-centre sub-box of it
        for lo, hi in [(-half, half), (-0.2 * half, 0.7 * half)]:
            up = ev.loewner(Y, [checkchain._ball(a, b) for a, b in zip(lo, hi, strict=True)])
            assert up is not None
            U = {name: np.array([[float(v) for v in row] for row in up[name]]) for name in MATRIX_BOUNDS}
            assert all(np.all(np.isfinite(U[name])) for name in MATRIX_BOUNDS)
            points = [np.where(s, hi, lo) for s in itertools.product([False, True], repeat=p)]
            points += [rng.uniform(lo, hi) for _ in range(64)]
            worst = {name: np.zeros((n, n)) for name in MATRIX_BOUNDS}
            for dpi in points:
                vals = pin_quantities(model_of, q, pi0, dpi)
                for name in MATRIX_BOUNDS:
                    worst[name] = np.maximum(worst[name], np.abs(vals[name]))
            for name in MATRIX_BOUNDS:
                assert np.all(worst[name] <= U[name]), name
                # not vacuous: within a small factor of the sampled sup on the large entries
                big = worst[name] > 0.1 * worst[name].max()
                assert np.all(U[name][big] <= 4.0 * worst[name][big]), name
    if case == "stretched":
        # at q = 0 over the whole box the Neumann (E-) form's bound of |ΔG·Mo| has spectral radius > 1 (useless
        # to ξ), the Loewner form's < 0.9 without splitting the box (the producer reports 0.87 there)
        q0 = [arb(0.0)] * (n - 1)
        P = [checkchain._ball(-h, h) for h in half]

        def rho(U):
            return max(abs(np.linalg.eigvals(np.array([[float(v) for v in row] for row in U]))))

        assert rho(checkchain._uppers_of(ev.point(q0, P), n)["delta_G_M_o"]) > 1.0
        assert rho(ev.loewner(ev._basis(q0)[0], P)["delta_G_M_o"]) < 0.9


def test_loewner_radius_bounds_the_generalised_eigenvalues(arm4):
    """−δ·M_c ⪯ δ'M ⪯ δ·M_c: the eigenvalues of M_c⁻¹δ'M at vertices of the box lie in [−δ, δ] (numpy)."""
    _, arm, half = arm4
    ctx.prec = 96
    rng = np.random.default_rng(3)
    ev = checkchain.BoxEvaluator(arm, list(range(len(half))))
    c = 0.3 * half
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, arm.n - 1)
        Y, _ = ev._basis([arb(float(v)) for v in q])
        Mc = checkchain._sum([arb(a) + arb(b) for a, b in zip(arm.nominal, c, strict=True)], Y, arm.n)
        delta = loewner_radius(Y, list(half), Mc)
        assert delta is not None and 0 < delta < 1
        Ym = [mids(Yk, arm.n) for Yk in Y]
        Mcm = mids(Mc, arm.n)
        top = 0.0
        for s in itertools.product([-1.0, 1.0], repeat=len(half)):
            dM = sum(si * h * Yk for si, h, Yk in zip(s, half, Ym, strict=True))
            top = max(top, np.abs(np.linalg.eigvals(np.linalg.solve(Mcm, dM)).real).max())
        assert top <= delta <= 1.01 * top + 1e-9  # sound, and the proof costs at most the 1 % widening
    # a box too wide for δ < 1 gives no bound (None), not a guess
    Y, _ = ev._basis([arb(0.0)] * (arm.n - 1))
    Mo = checkchain._sum([arb(a) for a in arm.nominal], Y, arm.n)
    assert loewner_radius(Y, list(1.5 * np.array(arm.nominal)), Mo) is None


def test_square_of_e_is_finite_over_a_centred_box_and_encloses_sampled_values(arm4):
    """E² = (Σ δπ_k A_k)² by pairs (checkchain._square) over a box about δπ = 0: finite (arb's ``x ** 2`` of a
    ball about 0 is nan, which made the form useless) and containing E² at random points (numpy)."""
    _, arm, half = arm4
    ctx.prec = 96
    n = arm.n
    rng = np.random.default_rng(8)
    ev = checkchain.BoxEvaluator(arm, list(range(len(half))))
    Y, _ = ev._basis([arb(0.4), arb(-1.0), arb(2.0)])
    G = checkchain._inv(checkchain._sum([arb(a) for a in arm.nominal], Y, n))
    A = [G * Yk for Yk in Y]
    E2 = checkchain._square([checkchain._ball(-h, h) for h in half], A, n)
    assert all(E2[i, j].is_finite() for i in range(n) for j in range(n))
    Am = [mids(Ak, n) for Ak in A]
    for _ in range(50):
        E = sum(d * Ak for d, Ak in zip(rng.uniform(-half, half), Am, strict=True))
        S = E @ E
        assert all(abs(float(E2[i, j].mid()) - S[i, j]) <= float(E2[i, j].rad()) + 1e-12
                   for i in range(n) for j in range(n))
