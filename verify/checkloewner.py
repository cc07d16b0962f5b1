"""The checker's Loewner-order remainder forms: enclosures of M⁻¹, ΔG and ΔG·Mo over a whole parameter box.

Part of the independent checker (:mod:`verify.checkchain`); python-flint ``arb`` balls only, written apart from
the producer. At one q (or over a q ball: every quantity below is then the ball enclosure of its value at every
real q of the ball), with M(δπ) = Σ_k (π0_k + δπ_k) Y_k, Mo = M(0), G = Mo⁻¹, a parameter box c ± r,
M_c = M(c), G_c = M_c⁻¹ and δ'M = Σ_k (δπ_k − c_k) Y_k, |δπ_k − c_k| ≤ r_k:

1. **Y_k ⪰ 0.** Every Y_k is the Hessian in q̇ of a kinetic energy, positive semidefinite in real arithmetic;
   it is proved here as Y_k + ε_k I ≻ 0 (:func:`positive_definite`, an LDLᵀ in balls), ε_k tiny.
2. **−D ⪯ δ'M ⪯ D** with ε = Σ r_k ε_k and D = Σ_k r_k Y_k + 2εI, because with δ_k = δπ_k − c_k,
   D ∓ δ'M = Σ_k (r_k ∓ δ_k)(Y_k + ε_k I) + (ε ± Σ_k δ_k ε_k) I, a sum of PSD terms (|Σ_k δ_k ε_k| ≤ ε).
3. **D ⪯ δ·M_c** with a float 0 < δ < 1, proved as δM_c − D ≻ 0 (:func:`loewner_radius`; with D ⪰ 0 this
   also proves M_c ≻ 0, so G_c^{1/2} exists). Then
   M = M_c + δ'M ⪰ (1 − δ)M_c ≻ 0, so M⁻¹ ⪯ G_c/(1 − δ), and H = G_c^{1/2} δ'M G_c^{1/2} has ‖H‖ ≤ δ.
4. **The remainders** (:func:`loewner_uppers`), for F = M⁻¹W − V with P = G_c W, A_k = G_c Y_k,
   E = G_c δ'M = Σ_k (δπ_k − c_k) A_k, from the exact identities

       M⁻¹ = G_c − G_c δ'M G_c + G_c δ'M M⁻¹ δ'M G_c
           = G_c − G_c δ'M G_c + G_c δ'M G_c δ'M G_c − G_c δ'M G_c δ'M M⁻¹ δ'M G_c,

   F = (P − V) − EP + R₂ = (P − V) − EP + E²P − R₃, where entry (i, j) of each remainder is aᵀM⁻¹b with
   b = δ'M P e_j and a = δ'M G_c e_i (R₂) or a = δ'M G_c δ'M G_c e_i (R₃). Cauchy–Schwarz in the M⁻¹ inner
   product and step 3: |aᵀM⁻¹b| ≤ ‖G_c^{1/2}a‖‖G_c^{1/2}b‖/(1 − δ), with ‖G_c^{1/2}b‖² ≤ β_j and
   ‖G_c^{1/2}δ'M G_c e_i‖² ≤ α_i (and one more factor ‖H‖ ≤ δ for R₃), where

       α_i = min(δ²(G_c)_ii, (Σ_k r_k √((A_k A_k G_c)_ii))²),   β_j = min(δ²(WᵀP)_jj, (Σ_k r_k √t_kj)²),
       t_kj = ((Y_k P)ᵀ G_c (Y_k P))_jj = Σ_m (Y_k P)_mj (A_k P)_mj

   (the first of each pair from ‖H‖ ≤ δ, the second from the triangle inequality over k). Hence

       |F_ij| ≤ |P − V|_ij + Σ_k r_k |(A_k P)_ij| + √(α_i β_j)/(1 − δ)                      (second order)
       |F_ij| ≤ |P − V|_ij + Σ_k r_k |(A_k P)_ij| + sup|(E²P)_ij| + δ√(α_i β_j)/(1 − δ)      (third order)

   for M⁻¹ (W = I, V = 0), ΔG = M⁻¹ − G (W = I, V = G) and ΔG·Mo = M⁻¹Mo − I (W = Mo, V = I). Unlike the
   Neumann form of :meth:`verify.checkchain.BoxEvaluator._core` they need δ < 1, not ρ(|G δM|) < 1: on the
   stretched-out arm the latter fails over the whole parameter box where δ < 1 still holds.

Where a positive-definiteness proof fails or δ ≥ 1 there is no bound (None), never a guess.
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb, arb_mat

__all__ = ["loewner_radius", "loewner_uppers", "positive_definite"]

#: the relative shift ε_k/max|Y_k| that proves Y_k ⪰ 0 (a rank-deficient Y_k is only semidefinite)
EPS_REL = 1e-9
#: the float estimate of λ_max(M_c⁻¹D) is widened by these relative steps until δM_c − D ≻ 0 is proved
WIDEN = (1e-6, 1e-2)


def positive_definite(S: arb_mat) -> bool:
    """True when every real symmetric matrix whose lower triangle lies in the balls of ``S`` is positive definite.

    LDLᵀ without pivoting: for such a real matrix the recurrence d_k = s_kk − Σ_{j<k} l_kj² d_j,
    l_ik = (s_ik − Σ_{j<k} l_ij l_kj d_j)/d_k computes its pivots, and ball arithmetic encloses each; when every
    pivot ball is > 0 the matrix is L·diag(d)·Lᵀ with d > 0. False as soon as a pivot is not proved > 0.
    """
    n = S.nrows()
    L = [[arb(0)] * n for _ in range(n)]
    d = []
    for k in range(n):
        s = S[k, k] - sum((L[k][j] * L[k][j] * d[j] for j in range(k)), arb(0))
        if not s > 0:
            return False
        d.append(s)
        for i in range(k + 1, n):
            L[i][k] = (S[i, k] - sum((L[i][j] * L[k][j] * d[j] for j in range(k)), arb(0))) / s
    return True


def _eye(n: int, s) -> arb_mat:
    return arb_mat([[s if i == j else 0 for j in range(n)] for i in range(n)])


def loewner_radius(Y: list[arb_mat], r: list[float], Mc: arb_mat) -> float | None:
    """A float δ < 1 with −D ⪯ δ'M ⪯ D ⪯ δ·M_c for every |δπ_k − c_k| ≤ r_k (steps 1–3), or None if not proved.

    ``Y`` are the Y_k (balls, at q or over a q ball), ``r`` the radii r_k ≥ 0 (floats), ``Mc`` = M(c) (balls).
    """
    n = Mc.nrows()
    eps = []
    for Yk in Y:
        mid = max(abs(float(Yk[i, j].mid())) for i in range(n) for j in range(n))
        rad = max(float(Yk[i, j].rad()) for i in range(n) for j in range(n))
        # n·rad covers the members of the balls that are not semidefinite (a perturbation of entries by ≤ rad
        # moves the eigenvalues by ≤ n·rad); the relative part proves the rank-deficient ones
        e = EPS_REL * mid + 2.0 * n * rad + 1e-300
        if not (math.isfinite(e) and positive_definite(Yk + _eye(n, arb(e)))):
            return None
        eps.append(e)
    tot = sum((arb(rk) * arb(e) for rk, e in zip(r, eps, strict=True)), arb(0))
    D = _eye(n, 2 * tot)
    for rk, Yk in zip(r, Y, strict=True):
        D = D + Yk * arb(rk)
    Dm = np.array([[float(D[i, j].mid()) for j in range(n)] for i in range(n)])
    Mm = np.array([[float(Mc[i, j].mid()) for j in range(n)] for i in range(n)])
    if not (np.all(np.isfinite(Dm)) and np.all(np.isfinite(Mm))):
        return None
    try:
        est = float(np.max(np.linalg.eigvals(np.linalg.solve(Mm, Dm)).real))
    except np.linalg.LinAlgError:
        return None
    for w in WIDEN:
        cand = est * (1.0 + w) + 1e-12
        if not 0.0 < cand < 1.0:  # δ > 0: δM_c ≻ D ⪰ 0 must give M_c ≻ 0
            return None
        if positive_definite(Mc * arb(cand) - D):
            return cand
    return None


def loewner_uppers(Y: list[arb_mat], r: list[float], Mc: arb_mat, Gc: arb_mat, Mo: arb_mat, G: arb_mat,
                   centred: bool = False, third: bool = True) -> dict[str, list[list[arb]]] | None:
    """Upper bounds (exact arbs) of |M⁻¹|, |ΔG|, |ΔG·Mo| for every δπ in the box c ± r (step 4), or None.

    ``Y`` the Y_k, ``r`` the radii (floats), ``Mc`` = M(c), ``Gc`` ⊇ M_c⁻¹, ``Mo``, ``G`` ⊇ Mo⁻¹ (balls);
    ``centred``: c = 0, so M_c = Mo and ΔG's head G_c − G is exactly 0. Each entry is the smaller of the
    second-order form and (with ``third``) the third-order one. None when δ < 1 is not proved.
    """
    n = Mc.nrows()
    delta = loewner_radius(Y, r, Mc)
    if delta is None:
        return None
    dlt = arb(delta)
    inv1 = 1 / (1 - dlt)
    rb = [arb(rk) for rk in r]
    A = [Gc * Yk for Yk in Y]
    AA = [[A[k] * A[m] for m in range(len(A))] for k in range(len(A))] if third else None
    # α_i (step 4): the bound through ‖H‖ ≤ δ and the one through the triangle inequality over k
    s_ki = [A[k] * (A[k] * Gc) for k in range(len(A))]
    alpha = []
    for i in range(n):
        tri = sum((rk * _nonneg(s[i, i]).sqrt() for rk, s in zip(rb, s_ki, strict=True)), arb(0))
        alpha.append(_min(dlt * dlt * _nonneg(Gc[i, i]), tri * tri))
    I = _eye(n, 1)
    PMo = Gc * Mo
    # (P, W, head = P − V); centred, G_c is G itself and ΔG's head G_c − G is exactly 0
    cases = {"M_inv": (Gc, I, Gc), "delta_G": (Gc, I, arb_mat(n, n) if centred else Gc - G),
             "delta_G_M_o": (PMo, Mo, PMo - I)}
    out, quads = {}, {}
    for name, (P, W, head) in cases.items():
        AP = [Ak * P for Ak in A]
        WP = W.transpose() * P
        YP = [Yk * P for Yk in Y]
        beta = []
        for j in range(n):
            tri = arb(0)
            for rk, X, Z in zip(rb, YP, AP, strict=True):
                t = sum((X[m, j] * Z[m, j] for m in range(n)), arb(0))
                tri += rk * _nonneg(t).sqrt()
            beta.append(_min(dlt * dlt * _nonneg(WP[j, j]), tri * tri))
        if third and id(P) not in quads:  # M⁻¹ and ΔG share P = G_c
            # sup|(E²P)_ij| over the box: E²P = Σ_k δ_k² A_k²P + Σ_{k<l} δ_k δ_l (A_k A_l + A_l A_k)P, each pair
            # multiplied into P before taking |·|, so its cancellations are kept
            # The squares δ_k² ∈ [0, r_k²] have one sign: only their positive parts can raise the sup and only
            # their negative parts lower the inf, so |Σ_k δ_k² T_k| ≤ max(Σ r_k² T_k⁺, Σ r_k² T_k⁻).
            pos, neg, quad = arb_mat(n, n), arb_mat(n, n), arb_mat(n, n)
            for k in range(len(A)):
                T = AA[k][k] * P
                w = rb[k] * rb[k]
                pos = pos + arb_mat([[_nonneg(T[i, j]) for j in range(n)] for i in range(n)]) * w
                neg = neg + arb_mat([[_nonneg(-T[i, j]) for j in range(n)] for i in range(n)]) * w
                for m in range(k + 1, len(A)):
                    quad = quad + _abs((AA[k][m] + AA[m][k]) * P, n) * (rb[k] * rb[m])
            quad = quad + arb_mat([[_max(pos[i, j].abs_upper(), neg[i, j].abs_upper()) for j in range(n)]
                                   for i in range(n)])
            quads[id(P)] = quad
        quad = quads.get(id(P))
        ent = [[None] * n for _ in range(n)]
        for i in range(n):
            for j in range(n):
                lin = abs(head[i, j]) + sum((rk * abs(X[i, j]) for rk, X in zip(rb, AP, strict=True)), arb(0))
                cs = (alpha[i] * beta[j]).sqrt()
                u = (lin + cs * inv1).abs_upper()
                if third:
                    u = _min(u, (lin + abs(quad[i, j]) + cs * dlt * inv1).abs_upper())
                ent[i][j] = u if u.is_finite() else arb("inf")
        out[name] = ent
    return out


def _nonneg(x: arb) -> arb:
    """The upper end of x, clipped at 0: ≥ x where x is real and ≥ 0 (a quadratic form of a PD matrix)."""
    u = x.upper() if x.is_finite() else arb("inf")
    return u if u > 0 else arb(0)


def _abs(M: arb_mat, n: int) -> arb_mat:
    return arb_mat([[M[i, j].abs_upper() for j in range(n)] for i in range(n)])


def _min(a: arb, b: arb) -> arb:
    return a if a <= b else b


def _max(a: arb, b: arb) -> arb:
    """The larger of two exact (radius-0) arbs."""
    return a if a >= b else b
