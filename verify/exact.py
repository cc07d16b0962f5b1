"""Exact rational tests on n×n matrices of binary64 numbers: the deciders behind every verdict.

Each float is read as the rational it is (:class:`fractions.Fraction`), so no rounding can flip a result.
Stdlib only: :mod:`verify.check` re-verifies certificates with these functions and must not pull in CasADi or
cvxpy. The matrices are small (n ≤ 6 joints), so plain fraction-exact Gaussian elimination is instant.

For a Z-matrix A (off-diagonal entries ≤ 0), A is a nonsingular M-matrix (A⁻¹ ≥ 0 entrywise) iff every leading
principal minor is positive (Berman & Plemmons, Thm 6.2.3, condition A1); equivalently some x > 0 has A x > 0.
For n = 2 that is a11 > 0 and det A > 0. The symmetric part (A + Aᵀ)/2 is positive definite iff its leading
principal minors are positive (Sylvester). Both tests run elimination without pivoting: the k-th pivot is the
ratio of the k-th to the (k−1)-th leading minor, so all pivots are positive iff all leading minors are.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

__all__ = [
    "to_fractions",
    "shifted_identity_minus",
    "exact_float",
    "exact_inverse",
    "leading_minors",
    "m_matrix_test",
    "symmetric_pd_test",
    "check_m_certificate",
]

Matrix = list[list[Fraction]]


def to_fractions(A: Sequence[Sequence[float]]) -> Matrix:
    """The exact rationals of a square matrix of floats (a non-finite entry raises ValueError)."""
    F = [[Fraction(float(v)) for v in row] for row in A]
    if any(len(row) != len(F) for row in F):
        raise ValueError(f"expected a square matrix, got rows of lengths {[len(row) for row in F]}")
    return F


def shifted_identity_minus(B: Sequence[Sequence[float]], tau: float = 1.0) -> Matrix:
    """τI − B in exact arithmetic, from the floats τ and B as stored."""
    t = Fraction(float(tau))
    F = to_fractions(B)
    n = len(F)
    return [[(t if i == j else Fraction(0)) - F[i][j] for j in range(n)] for i in range(n)]


def exact_float(A: Matrix) -> list[list[float]]:
    """Correctly rounded floats of an exact matrix (what a certificate stores for display)."""
    return [[float(v) for v in row] for row in A]


def leading_minors(A: Matrix) -> list[Fraction]:
    """det of the leading k×k blocks, k = 1..n, exactly (elimination without pivoting; stops at a zero pivot,
    where that minor is 0 and the later ones are not needed by any caller: they are returned as 0)."""
    n = len(A)
    U = [row[:] for row in A]
    minors, det = [], Fraction(1)
    for k in range(n):
        pivot = U[k][k]
        det *= pivot
        minors.append(det)
        if pivot == 0:
            return minors + [Fraction(0)] * (n - k - 1)
        for i in range(k + 1, n):
            f = U[i][k] / pivot
            if f:
                for j in range(k, n):
                    U[i][j] -= f * U[k][j]
    return minors


def exact_inverse(A: Matrix) -> Matrix:
    """A⁻¹ by Gauss-Jordan elimination with exact rationals (ZeroDivisionError when A is singular)."""
    n = len(A)
    W = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(A)]
    for k in range(n):
        p = next((i for i in range(k, n) if W[i][k] != 0), None)
        if p is None:
            raise ZeroDivisionError("singular matrix")
        W[k], W[p] = W[p], W[k]
        pivot = W[k][k]
        W[k] = [v / pivot for v in W[k]]
        for i in range(n):
            if i != k and W[i][k] != 0:
                f = W[i][k]
                W[i] = [a - f * b for a, b in zip(W[i], W[k], strict=True)]
    return [row[n:] for row in W]


def _minor_name(k: int, n: int) -> str:
    return "det" if k == n else f"leading principal minor {k}"


def m_matrix_test(A: Matrix) -> tuple[bool, str]:
    """Exact test: is the Z-matrix A a nonsingular M-matrix? Returns (holds, one-line reason)."""
    n = len(A)
    for i in range(n):
        for j in range(n):
            if i != j and A[i][j] > 0:
                return False, f"not a Z-matrix: off-diagonal ({i + 1},{j + 1}) = {float(A[i][j])!r} must be <= 0"
    for i in range(n):
        if A[i][i] <= 0:
            return False, f"diagonal entry ({i + 1},{i + 1}) = {float(A[i][i])!r} <= 0"
    minors = leading_minors(A)
    for k, m in enumerate(minors, start=1):
        if m <= 0:
            return False, f"{_minor_name(k, n)} = {float(m)!r} <= 0"
    return True, f"diagonal > 0 and leading principal minors > 0, det = {float(minors[-1])!r} (exact)"


def symmetric_pd_test(A: Matrix) -> tuple[bool, str]:
    """Exact test: is (A + Aᵀ)/2 positive definite? Returns (holds, one-line reason)."""
    n = len(A)
    S = [[(A[i][j] + A[j][i]) / 2 for j in range(n)] for i in range(n)]
    minors = leading_minors(S)
    for k, m in enumerate(minors, start=1):
        if m <= 0:
            what = "(1,1) entry" if k == 1 else _minor_name(k, n)
            return False, f"{what} of the symmetric part = {float(m)!r} <= 0"
    return True, f"leading principal minors of the symmetric part > 0, det = {float(minors[-1])!r} (exact)"


def check_m_certificate(A: Matrix, x: Sequence[float]) -> tuple[bool, str]:
    """Exact check of an LP certificate: x > 0 and A x ≥ 1 entrywise, x read as the floats stored."""
    n = len(A)
    if len(x) != n:
        return False, f"x has {len(x)} entries, expected {n}"
    X = [Fraction(float(v)) for v in x]
    if any(v <= 0 for v in X):
        return False, f"x = {[float(v) for v in X]} is not > 0"
    for i in range(n):
        row = sum(A[i][j] * X[j] for j in range(n))
        if row < 1:
            return False, f"row {i + 1} of xi x = {float(row)!r} < 1"
    return True, "x > 0 and xi x >= 1 (exact)"
