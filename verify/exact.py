"""Exact rational tests on 2×2 matrices of binary64 numbers: the deciders behind every verdict.

Each float is read as the rational it is (:class:`fractions.Fraction`), so no rounding can flip a result.
Stdlib only: :mod:`verify.check` re-verifies certificates with these functions and must not pull in CasADi or
cvxpy.

For a Z-matrix A (off-diagonal entries ≤ 0) of size 2, A is a nonsingular M-matrix (A⁻¹ ≥ 0 entrywise) iff
a11 > 0, a22 > 0 and det A > 0; equivalently some x > 0 has A x > 0. The symmetric part (A + Aᵀ)/2 is positive
definite iff its (1, 1) entry and its determinant are positive (Sylvester).
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

__all__ = [
    "to_fractions",
    "shifted_identity_minus",
    "exact_float",
    "exact_inverse",
    "m_matrix_test",
    "symmetric_pd_test",
    "check_m_certificate",
]

Matrix = list[list[Fraction]]


def to_fractions(A: Sequence[Sequence[float]]) -> Matrix:
    """The exact rationals of a 2×2 matrix of floats (a non-finite entry raises ValueError)."""
    return [[Fraction(float(v)) for v in row] for row in A]


def shifted_identity_minus(B: Sequence[Sequence[float]], tau: float = 1.0) -> Matrix:
    """τI − B in exact arithmetic, from the floats τ and B as stored."""
    t = Fraction(float(tau))
    F = to_fractions(B)
    return [[(t if i == j else Fraction(0)) - F[i][j] for j in range(2)] for i in range(2)]


def exact_float(A: Matrix) -> list[list[float]]:
    """Correctly rounded floats of an exact matrix (what a certificate stores for display)."""
    return [[float(v) for v in row] for row in A]


def _det(A: Matrix) -> Fraction:
    return A[0][0] * A[1][1] - A[0][1] * A[1][0]


def exact_inverse(A: Matrix) -> Matrix:
    """A⁻¹ by the adjugate, exactly (ZeroDivisionError when A is singular)."""
    d = _det(A)
    return [[A[1][1] / d, -A[0][1] / d], [-A[1][0] / d, A[0][0] / d]]


def m_matrix_test(A: Matrix) -> tuple[bool, str]:
    """Exact test: is the 2×2 Z-matrix A a nonsingular M-matrix? Returns (holds, one-line reason)."""
    if A[0][1] > 0 or A[1][0] > 0:
        return False, f"not a Z-matrix: off-diagonal {float(A[0][1])!r}, {float(A[1][0])!r} must be <= 0"
    for i in range(2):
        if A[i][i] <= 0:
            return False, f"diagonal entry ({i + 1},{i + 1}) = {float(A[i][i])!r} <= 0"
    det = _det(A)
    if det <= 0:
        return False, f"det = {float(det)!r} <= 0"
    return True, f"diagonal > 0 and det = {float(det)!r} > 0 (exact)"


def symmetric_pd_test(A: Matrix) -> tuple[bool, str]:
    """Exact test: is (A + Aᵀ)/2 positive definite? Returns (holds, one-line reason)."""
    off = (A[0][1] + A[1][0]) / 2
    if A[0][0] <= 0:
        return False, f"(1,1) entry of the symmetric part = {float(A[0][0])!r} <= 0"
    det = A[0][0] * A[1][1] - off * off
    if det <= 0:
        return False, f"det of the symmetric part = {float(det)!r} <= 0"
    return True, f"(1,1) entry > 0 and det of the symmetric part = {float(det)!r} > 0 (exact)"


def check_m_certificate(A: Matrix, x: Sequence[float]) -> tuple[bool, str]:
    """Exact check of an LP certificate: x > 0 and A x ≥ 1 entrywise, x read as the floats stored."""
    if len(x) != 2:
        return False, f"x has {len(x)} entries, expected 2"
    X = [Fraction(float(v)) for v in x]
    if any(v <= 0 for v in X):
        return False, f"x = {[float(v) for v in X]} is not > 0"
    for i in range(2):
        row = A[i][0] * X[0] + A[i][1] * X[1]
        if row < 1:
            return False, f"row {i + 1} of xi x = {float(row)!r} < 1"
    return True, "x > 0 and xi x >= 1 (exact)"
