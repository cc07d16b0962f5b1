"""verify.exact for n×n: the exact deciders against python-flint's exact rational matrices (fmpq_mat)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from flint import fmpq, fmpq_mat

from verify.exact import (
    check_m_certificate,
    exact_inverse,
    leading_minors,
    m_matrix_test,
    shifted_identity_minus,
    symmetric_pd_test,
)


def _fmpq(A):
    return fmpq_mat([[fmpq(v.numerator, v.denominator) for v in row] for row in A])


def _frac(v) -> Fraction:
    return Fraction(int(v.p), int(v.q))


def _random_B(rng, n, scale):
    return np.abs(rng.standard_normal((n, n))) * scale / n


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_inverse_and_minors_agree_with_fmpq_mat(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        A = shifted_identity_minus(_random_B(rng, n, 0.8))
        F = _fmpq(A)
        inv = exact_inverse(A)
        want = F.inv()
        assert all(inv[i][j] == _frac(want[i, j]) for i in range(n) for j in range(n))
        minors = leading_minors(A)
        for k in range(1, n + 1):
            block = fmpq_mat([[F[i, j] for j in range(k)] for i in range(k)])
            assert minors[k - 1] == _frac(block.det())


@pytest.mark.parametrize("n", [2, 3, 5])
def test_m_matrix_test_is_inverse_nonnegativity(n):
    """For a Z-matrix, the test holds exactly when A⁻¹ ≥ 0 entrywise (computed by fmpq_mat) and A is nonsingular."""
    rng = np.random.default_rng(10 + n)
    seen = set()
    for _ in range(200):
        A = shifted_identity_minus(_random_B(rng, n, rng.uniform(0.2, 2.0)))
        F = _fmpq(A)
        holds, why = m_matrix_test(A)
        if F.det() == 0:
            assert not holds
            continue
        inv = F.inv()
        nonneg = all(inv[i, j] >= 0 for i in range(n) for j in range(n))
        assert holds == nonneg, why
        seen.add(holds)
        if holds:  # then an LP certificate exists: x = A⁻¹1 > 0 gives Ax = 1
            x = [float(_frac(sum((inv[i, j] for j in range(n)), fmpq(0)))) * (1 + 1e-9) for i in range(n)]
            assert check_m_certificate(A, x)[0]
    assert seen == {True, False}


@pytest.mark.parametrize("n", [2, 4])
def test_symmetric_pd_test_agrees_with_eigenvalues(n):
    rng = np.random.default_rng(20 + n)
    for _ in range(200):
        A = shifted_identity_minus(_random_B(rng, n, rng.uniform(0.2, 2.0)))
        S = np.array([[float(v) for v in row] for row in A])
        lam = np.linalg.eigvalsh((S + S.T) / 2).min()
        if abs(lam) < 1e-9:
            continue
        assert symmetric_pd_test(A)[0] == (lam > 0)


def test_refusals_name_the_entry():
    A = shifted_identity_minus([[0.5, -0.1, 0.0], [0.2, 0.3, 0.1], [0.0, 0.1, 0.2]])
    holds, why = m_matrix_test(A)
    assert not holds and "off-diagonal (1,2)" in why
    A = shifted_identity_minus([[0.5, 0.4, 0.0], [0.4, 0.5, 0.6], [0.0, 0.6, 0.5]])
    holds, why = m_matrix_test(A)
    assert not holds and "det" in why
    assert check_m_certificate(A, [1.0, 1.0]) == (False, "x has 2 entries, expected 3")


@pytest.mark.parametrize("n", [3, 6])
def test_xi_lp_certificate_for_n_by_n(n):
    """verify.xi's LP finds an x that passes the exact check exactly when the exact test says M-matrix."""
    from verify import xi

    rng = np.random.default_rng(30 + n)
    for scale in (0.3, 0.9, 1.6):
        B = _random_B(rng, n, scale)
        m = xi.m_matrix(B, 0.99)
        exact, _ = m_matrix_test(shifted_identity_minus(B, 0.99))
        assert m["holds"] is exact
        if exact:
            assert check_m_certificate(shifted_identity_minus(B, 0.99), m["x"])[0]
        pd = xi.symmetric_pd(B)
        assert pd["holds"] is symmetric_pd_test(shifted_identity_minus(B))[0]
