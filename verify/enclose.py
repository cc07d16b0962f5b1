"""Matrix-level enclosures on boxes of q for a mass matrix linear in its inertial parameters.

The arm is given as an *inertia basis* (``n``, symbols ``q`` = q2..qn, matrices ``Y_k(q)``, ``pi_nominal`` π0,
``pi_radius`` Δπ): M(q; π) = Σ_k π_k Y_k(q), the nominal Mo(q) = Σ_k π0_k Y_k(q), δM = Σ_k δπ_k Y_k with
|δπ_k| ≤ Δπ_k, G = Mo⁻¹. For a batch of boxes Q of q (arrays ``(B, n-1)``), :func:`enclose` returns sound upper
bounds, for every real q ∈ Q and every real δπ in the parameter box, of the entrywise absolute values of

* ``M_inv`` = M⁻¹,  ``delta_G`` = ΔG = M⁻¹ − Mo⁻¹,  ``delta_G_M_o`` = ΔG·Mo = −M⁻¹δM,
* ``abs_delta_G_abs_M_o`` = |ΔG|·|Mo|,

(the four matrices of the certificate), without splitting the parameter box. The derivation, with
E = Mo⁻¹δM = Σ_k δπ_k A_k, A_k = G·Y_k, and Ē ≥ |E| entrywise over Q × Π:

1. **E by linearity.** E is linear in δπ and the box is symmetric, so sup_δπ |E_ij(q)| = Σ_k Δπ_k |(A_k)_ij(q)|
   exactly; over Q, Ē = Σ_k Δπ_k·upper|A_k(Q)|.
2. **ρ(Ē) < 1, proved.** x = (I − Ē)⁻¹1 is computed in floats; if x > 0 and Ēx ≤ θx with θ < 1 (Ēx rounded
   upwards), then ρ(Ē) ≤ θ < 1 by the Collatz–Wielandt bound, so I − Ē is a nonsingular M-matrix,
   N = (I − Ē)⁻¹ = Σ_m Ē^m ≥ 0, and ρ(E) ≤ ρ(|E|) ≤ ρ(Ē) < 1 so I + E is invertible with
   |(I + E)⁻¹| ≤ Σ_m |E|^m ≤ N. A box where this fails gets infinite bounds (undecided, to be split).
3. **Upper bounds of N·b** for b ≥ 0 (:func:`neumann_upper`): a float solve y, shifted up by a multiple of x,
   is accepted when y − Ēy ≥ b holds with directed rounding, because then (I − Ē)y = b + s with s ≥ 0 and
   y = Nb + Ns ≥ Nb. Otherwise b ≤ c·x with c = max b_i/x_i gives Nb ≤ c·x/(1 − θ).
4. **The quantities.** With (I + E)⁻¹ = I − E + E²(I + E)⁻¹ and S ≥ N·Ē² ≥ |E²(I + E)⁻¹|:

   * ΔG·Mo = −(I + E)⁻¹E = −E + E²(I + E)⁻¹  ⇒  |ΔG·Mo| ≤ Ē + S  (= NĒ, the textbook (I − Ē)⁻¹Ē);
   * ΔG = −(I + E)⁻¹E·G = −EG + E²(I + E)⁻¹G  ⇒  |ΔG| ≤ L + S·|G|, where L_ij = Σ_k Δπ_k |(A_k G)_ij| is the
     exact sup over δπ of the linear term (tighter than NĒ|G|, which bounds the linear term by Ē|G|);
   * M⁻¹ = G + ΔG  ⇒  |M⁻¹| ≤ |G| + L + S·|G|  (tighter than N|G|);
   * |ΔG|·|Mo| ≤ upper|ΔG| · upper|Mo|.

   Over a box Q, every q-dependent factor (G, A_k, A_k G, Mo) is an interval enclosure over Q.
5. **Direct forms** (:func:`direct_forms`): the set M(Q × Π) = Mo(Q) + Σ_k [−Δπ_k, Δπ_k]·Y_k(Q) is
   inverted by :func:`inverse_enclosure` (as a mean-value set), giving |M⁻¹| ≤ upper|[M]⁻¹|,
   |ΔG| ≤ upper|[M]⁻¹·[δM]·G| and |ΔG·Mo| ≤ upper|[M]⁻¹·[δM]|. Both forms are sound; :func:`enclose` keeps
   the entrywise minimum.

6. **Loewner remainders** (they need δ < 1, not ρ(Ē) < 1; near the stretched-out arm ρ(Ē) ≥ 1 while δ ≈ 0.15):
   every Y_k(q) of the exact model is positive semidefinite (a kinetic energy's Hessian), so with
   D = Σ_k r_k Y_k, −D ⪯ δ'M ⪯ D for δ'M = Σ_k (δπ_k − c_k) Y_k, and D ⪯ δ·M_c for δ = max_k r_k/(π0_k + c_k) at
   every q (or the generalised eigenvalue, where δM_c − D ≻ 0 is proved: :func:`_loewner_radius`). Then
   M ⪰ (1 − δ)M_c, so M⁻¹ ⪯ G_c/(1 − δ), and H = M_c^{-1/2} δ'M M_c^{-1/2} has ‖H‖ ≤ δ. From the exact
   M⁻¹ = G_c − G_c δ'M G_c + G_c δ'M G_c δ'M G_c − G_c δ'M G_c δ'M M⁻¹ δ'M G_c, entry (i, j) of F = M⁻¹W − V is
   (P − V) − (E P) + (E² P) − aᵀM⁻¹b with a = δ'M G_c δ'M G_c e_i, b = δ'M P e_j, and by Cauchy–Schwarz in the
   M⁻¹ inner product |aᵀM⁻¹b| ≤ δ/(1 − δ)·√(α_i β_j), α_i ≥ sup‖G_c^{1/2}δ'M G_c e_i‖², β_j ≥ sup‖G_c^{1/2} b‖²
   (the smaller of δ²(G_c)_ii, δ²(WᵀG_c W)_jj and the triangle sums over k). Without the E² term: the same with
   one δ'M on each side, 1/(1 − δ)·√(α_i β_j). Over a box Q every factor is an enclosure over Q, and G_c·Mo is
   taken as I − Σ_k c_k A_k^c (exactly I when centred), not as the product of two enclosures.
7. **Over a box Q of q** the mean-value form in q that decides (:func:`_product_mean_value`) needs sup|∂A_k/∂q_i|
   over Q; :func:`_derivative_bound` bounds it through the basis' second derivatives about the box centre, with a
   float Mo(q_m)⁻¹ multiplied in before widening (the interval product Mo(Q)⁻¹·(…)(Q) loses up to cond(Mo)²).

**The model.** The exact chain (its lengths as the floats of the spec, real arithmetic): the graph of ``Y_k``
holds constants CasADi folded in floating point, and its enclosures are widened by ``basis.fold``, a bound on
that folding error for every q (:func:`verify.chain._fold_bounds`); a basis without ``fold`` is its own graph.

Interval matrices are pairs ``(lo, hi)`` of float arrays ``(..., n, m)``. Every sum and product of floats is
rounded outwards to at least the next float (IEEE 754 operations are correctly rounded, so one ulp outward
encloses the real result; :func:`verify.interval.round_up`); the q-dependent entries come from walking the
CasADi graph of ``Y_k`` with :class:`verify.interval.NumpyIntervals`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .graph import OperatorArithmetic, Program
from .interval import NumpyIntervals, round_down, round_up

__all__ = [
    "QUANTITIES",
    "Enclosure",
    "basis_functions",
    "basis_intervals",
    "basis_values",
    "imatmul",
    "umatmul",
    "inverse_enclosure",
    "neumann_upper",
    "enclose",
    "direct_forms",
    "basis_jacobian_intervals",
    "parameter_centre",
    "point_values",
    "arb_values",
    "is_positive_definite",
]

QUANTITIES = ("M_inv", "delta_G", "delta_G_M_o", "abs_delta_G_abs_M_o")
_INF = np.inf
_IA = NumpyIntervals()


_down, _up = round_down, round_up  # every outward rounding of the module (verify.interval)


# --------------------------------------------------------------------------------------------------------------
# the basis: float and interval evaluation of Y_k(q)
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Functions:
    n: int
    p: int
    d: int
    float_fn: ca.Function  # q -> (p·n², 1), each Y_k column-major
    program: Program
    jac_program: Program  # q -> (p·n², d): ∂Y_k/∂q_i
    maps: dict = field(default_factory=dict)  # N -> float_fn.map(N)
    jacobian: ca.Function | None = None  # the function of jac_program (its own derivative is built on demand)
    hessian: list = field(default_factory=list)  # [Program of q -> (p·n²·d, d): ∂²Y_k/∂q_j∂q_i], once built


_CACHE: dict[int, tuple[object, _Functions]] = {}


def basis_functions(basis) -> _Functions:
    """The CasADi Function and decoded program of the stacked Y_k, built once per basis object.

    Keyed by ``id`` (SX and arrays are not hashable); the cache holds the basis so that the id stays its own.
    """
    hit = _CACHE.get(id(basis))
    if hit is not None and hit[0] is basis:
        return hit[1]
    n, p = basis.n, len(basis.Y)
    out = ca.vertcat(*[ca.vec(ca.densify(ca.SX(Y))) for Y in basis.Y])
    f = ca.Function("Y_basis", [basis.q], [out])
    J = ca.Function("Y_basis_q", [basis.q], [ca.densify(ca.jacobian(out, basis.q))])
    fns = _Functions(n, p, int(basis.q.numel()), f, Program(f), Program(J), jacobian=J)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[id(basis)] = (basis, fns)
    return fns


def _unstack(v: np.ndarray, p: int, n: int) -> np.ndarray:
    """(p·n², B) column-major stack -> (B, p, n, n)."""
    return np.ascontiguousarray(np.moveaxis(v.reshape(p, n, n, -1), -1, 0).swapaxes(-1, -2))


def basis_values(basis, q: np.ndarray) -> np.ndarray:
    """Float Y_k at points ``q`` (B, n-1) -> (B, p, n, n)."""
    f = basis_functions(basis)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    N = q.shape[0]
    if N == 1:
        v = np.array(f.float_fn(q.T))
    else:
        mapped = f.maps.get(N)
        if mapped is None:  # building a map costs far more than evaluating it: keep it
            if len(f.maps) > 64:
                f.maps.clear()
            mapped = f.maps[N] = f.float_fn.map(N)
        v = np.array(mapped(q.T))
    return _unstack(v, f.p, f.n)


def basis_intervals(basis, qlo: np.ndarray, qhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sound enclosures of Y_k over boxes [qlo, qhi] (B, n-1) -> lo, hi of shape (B, p, n, n)."""
    f = basis_functions(basis)
    B = qlo.shape[0]
    out = _IA.walk(f.program, [[(qlo[:, i], qhi[:, i]) for i in range(f.d)]])[0]
    lo = np.array([np.broadcast_to(o[0], (B,)) for o in out])
    hi = np.array([np.broadcast_to(o[1], (B,)) for o in out])
    return _widen(basis, _unstack(lo, f.p, f.n), _unstack(hi, f.p, f.n))


def _widen(basis, lo, hi):
    """Enclosures of the graph widened by ``basis.fold`` (when given) into enclosures of the exact model."""
    fold = getattr(basis, "fold", None)
    if fold is None or not np.any(fold):
        return lo, hi
    w = np.asarray(fold, dtype=float).reshape(-1, 1, 1)
    return _down(lo - w), _up(hi + w)


def basis_jacobian_intervals(basis, qlo: np.ndarray, qhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sound enclosures of ∂Y_k/∂q_i over boxes (B, n-1) -> lo, hi of shape (B, n-1, p, n, n)."""
    f = basis_functions(basis)
    B = qlo.shape[0]
    out = _IA.walk(f.jac_program, [[(qlo[:, i], qhi[:, i]) for i in range(f.d)]])[0]
    lo = np.array([np.broadcast_to(o[0], (B,)) for o in out]).reshape(f.d, -1, B)  # column-major: [i][row]
    hi = np.array([np.broadcast_to(o[1], (B,)) for o in out]).reshape(f.d, -1, B)
    lo = np.stack([_unstack(lo[i], f.p, f.n) for i in range(f.d)], axis=1)
    hi = np.stack([_unstack(hi[i], f.p, f.n) for i in range(f.d)], axis=1)
    return _widen(basis, lo, hi)


def basis_hessian_intervals(basis, qlo: np.ndarray, qhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sound enclosures of ∂²Y_k/∂q_j∂q_i over boxes (B, n-1) -> lo, hi of shape (B, n-1, n-1, p, n, n).

    Widened by ``basis.fold`` like Y_k and ∂Y_k/∂q_i: every entry of the exact Y_k is a sum of constants times
    cos of a sum of q's with coefficients 0 or 1, so each derivative only multiplies a term by 0 or ±1 and swaps
    cos for ±sin, and the bound on the constants' folding error holds for the derivatives too.
    """
    f = basis_functions(basis)
    if not f.hessian:  # built on first use: only the mean-value form of ∂A_k/∂q needs it
        J = f.jacobian
        q = ca.SX.sym("q", f.d)
        f.hessian.append(Program(ca.Function("Y_basis_qq", [q], [ca.densify(ca.jacobian(ca.vec(J(q)), q))])))
    B, d = qlo.shape[0], f.d
    out = _IA.walk(f.hessian[0], [[(qlo[:, i], qhi[:, i]) for i in range(d)]])[0]
    lo = np.array([np.broadcast_to(o[0], (B,)) for o in out]).reshape(d, d, -1, B)  # column-major: [j][i][row]
    hi = np.array([np.broadcast_to(o[1], (B,)) for o in out]).reshape(d, d, -1, B)
    stack = lambda v: np.stack([np.stack([_unstack(v[j, i], f.p, f.n) for i in range(d)], 1)  # noqa: E731
                                for j in range(d)], 1)
    return _widen(basis, stack(lo), stack(hi))


# --------------------------------------------------------------------------------------------------------------
# interval matrix arithmetic, outward rounded
# --------------------------------------------------------------------------------------------------------------
_U = 2.0**-53  # unit roundoff of binary64
_ETA = 2.0**-1074  # smallest subnormal: the absolute error of a product that underflows is below it


def _gamma(k: int) -> float:
    """A float ≥ γ_k = k·u/(1 − k·u) with room for the rounding of the bound itself (k·u ≪ 1 here)."""
    return 2.0 * k * _U


def _sum_out(lo: np.ndarray, hi: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of the sum along ``axis``: |fl(Σx) − Σx| ≤ γ_{k−1}·Σ|x| for any summation order (Higham
    2002, §4.2), and fl(Σ|x|) underestimates Σ|x| by at most a factor 1 − γ_{k−1}; ``_gamma`` covers both.
    """
    k = lo.shape[axis]
    g = _gamma(k + 2)
    with np.errstate(invalid="ignore", over="ignore"):
        err_lo = np.sum(np.abs(lo), axis=axis) * g + k * _ETA
        err_hi = np.sum(np.abs(hi), axis=axis) * g + k * _ETA
        return _clean(_down(np.sum(lo, axis=axis) - err_lo), _up(np.sum(hi, axis=axis) + err_hi))


def _clean(lo, hi):
    """NaN ends (from 0·inf or inf − inf) become the whole line."""
    return np.where(np.isnan(lo), -_INF, lo), np.where(np.isnan(hi), _INF, hi)


def _midrad(iv):
    """(lo, hi) -> (m, r) with [lo, hi] ⊂ [m − r, m + r] (r rounded upwards; inf/NaN where unbounded)."""
    with np.errstate(invalid="ignore"):
        m = 0.5 * iv[0] + 0.5 * iv[1]
    r = np.maximum(_up(iv[1] - m), _up(m - iv[0]))
    return m, r


def imatmul(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of {A·B : A ∈ [a], B ∈ [b]} for interval matrices (..., n, k) and (..., k, r).

    Midpoint–radius form (one batched matmul per term, instead of 4k products and k outward additions):
    with A = mA + ΔA, |ΔA| ≤ rA and likewise B, A·B − mA·mB = mA ΔB + ΔA mB + ΔA ΔB, so
    |A·B − mA·mB| ≤ |mA| rB + rA (|mB| + rB); the float product C = fl(mA·mB) is off by at most
    γ_k |mA||mB| (+ underflow). The radius is computed as
    T = |mA|·(rB + ⌈γ_k|mB|⌉) + rA·(|mB| + rB) (two matmuls; ⌈·⌉ rounded upwards, which also covers underflow
    in that product), and for a *point* operand (both ends one array, ``(X, X)``: no radius, midpoint X itself)
    T = |mA|·(rB + ⌈γ_k|mB|⌉) or (⌈γ_k|mA|⌉ + rA)·|mB| (one matmul: the preconditioned products of the Krawczyk
    steps are all of this kind). Every non-negative float sum or product in T underestimates its real value by at
    most a factor (1 − γ_{k+4}) (at most k + 2 roundings deep), so rad = fl(T)·(1 + 3(k+5)u) + 4(k+1)η bounds
    the real radius (4(k+1)η: underflow in the matmuls), and [C − rad, C + rad] is rounded outwards. The radius
    form is at most 1.5 times the endpoint form's width (Rump 1999) and exact for point matrices up to rounding.
    """
    k = a[0].shape[-1]
    point_a, point_b = a[0] is a[1], b[0] is b[1]
    ma, ra = (a[0], None) if point_a else _midrad(a)
    mb, rb = (b[0], None) if point_b else _midrad(b)
    g = _gamma(k)
    with np.errstate(invalid="ignore", over="ignore"):
        C = ma @ mb
        aa, ab = np.abs(ma), np.abs(mb)
        if point_b:
            left = _up(g * aa)
            T = (left if point_a else left + ra) @ ab
        else:
            T = aa @ (rb + _up(g * ab))
            if not point_a:
                T = T + ra @ (ab + rb)
        rad = T * (1.0 + 3.0 * (k + 5) * _U) + 4 * (k + 1) * _ETA
        return _clean(_down(C - rad), _up(C + rad))


def umatmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Upper bound of A·B for entrywise non-negative float matrices (..., n, k) and (..., k, r).

    fl(A·B) ≥ (1 − γ_k)·A·B − k·η for non-negative data, so A·B ≤ fl(A·B)·(1 + 3(k+2)u) + 4(k+1)η.
    """
    k = a.shape[-1]
    with np.errstate(invalid="ignore", over="ignore"):
        s = _up((a @ b) * (1.0 + 3.0 * (k + 2) * _U) + 4 * (k + 1) * _ETA)
    return np.where(np.isnan(s), _INF, s)


def _abs_upper(iv) -> np.ndarray:
    return np.maximum(np.abs(iv[0]), np.abs(iv[1]))


def _weighted_sum(w: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of Σ_k w_k X_k along ``axis`` for exact float weights w ≥ 0 (point intervals)."""
    shape = [1] * lo.ndim
    shape[axis] = -1
    w = w.reshape(shape)
    return _sum_out(_down(w * lo), _up(w * hi), axis)


def _wsum_upper(w: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Upper bound of Σ_k w_k X_k over axis 1 for exact float weights w ≥ 0 and X ≥ 0 (B, p, ...)."""
    return _weighted_sum(w, X, X, 1)[1]


def _eye(n: int) -> np.ndarray:
    return np.eye(n)


def _float_inverse(A) -> np.ndarray:
    """Float inverse of the midpoints of interval matrices (B, n, n); NaN where singular or not finite."""
    lo, hi = A
    with np.errstate(all="ignore"):
        mid = 0.5 * lo + 0.5 * hi
        finite = np.all(np.isfinite(mid), axis=(1, 2))
        C = np.full_like(mid, np.nan)
        try:
            C[finite] = np.linalg.inv(mid[finite])
        except np.linalg.LinAlgError:  # some midpoint singular: invert one by one
            for b in np.flatnonzero(finite):
                try:
                    C[b] = np.linalg.inv(mid[b])
                except np.linalg.LinAlgError:
                    pass
    return C


def inverse_enclosure(A: tuple[np.ndarray, np.ndarray], iterations: int = 2, parts=()):
    """Enclosure of the inverses of every matrix in [A] + Σ_t [D_t]·[−ρ_t, ρ_t] (batches (B, n, n)), by Krawczyk.

    With C ≈ mid(A)⁻¹ (floats) and R = I − C·M for a matrix M of the set: M⁻¹ = C + R·M⁻¹, so
    |M⁻¹ − C| ≤ R̄|M⁻¹| ≤ R̄(|C| + |M⁻¹ − C|), i.e. |M⁻¹ − C| ≤ (I − R̄)⁻¹R̄|C| when ρ(R̄) < 1 (which also proves
    every M of the set nonsingular: C·M = I − R). The start C ± that bound is then narrowed by the Krawczyk
    step X ← (C + [R]·X) ∩ X, ``iterations`` times.

    ``parts`` is how a *mean-value* set is given: [A] the enclosure at the expansion point, and
    M − A ∈ Σ_t [D_t]·[−ρ_t, ρ_t] with [D_t] an enclosure of a derivative (or of a parameter direction) and
    ρ_t (B,) the radius. Then R ∈ I − C[A] − Σ_t (C·[D_t])·[−ρ_t, ρ_t]: multiplying C into each D_t *before*
    widening keeps the cancellation in C·D_t, which the plain interval matrix [A + ΣD_tρ_t] loses (by a factor
    up to the condition number of A).

    Returns
    -------
    lo, hi : (B, n, n)
        The enclosure (±inf where not proved).
    ok : (B,) bool
        Where the enclosure is proved.
    """
    lo, hi = A
    B, n, _ = lo.shape
    with np.errstate(all="ignore"):
        C = _float_inverse(A)
        finite = np.all(np.isfinite(C), axis=(1, 2))
        C = np.where(finite[:, None, None], C, 0.0)
        CA = imatmul((C, C), (lo, hi))
        I = _eye(n)
        R = (_down(I - CA[1]), _up(I - CA[0]))
        for D, rho in parts:
            CD = imatmul((C, C), D)
            t = _imul(CD, (-rho[:, None, None], rho[:, None, None]))
            R = (_down(R[0] - t[1]), _up(R[1] - t[0]))
        Rbar = _abs_upper(R)
        Dn, ok, _ = neumann_upper(Rbar, np.abs(C))
        # Dn ≥ (I − R̄)⁻¹ |C| = |C| + (I − R̄)⁻¹R̄|C|: the radius bound is Dn − |C|, rounded upwards.
        rad = _up(Dn - np.abs(C))
        ok &= finite & np.all(np.isfinite(rad), axis=(1, 2))
        xlo, xhi = _down(C - rad), _up(C + rad)
        for _ in range(iterations):
            RX = imatmul(R, (xlo, xhi))
            xlo = np.maximum(xlo, _down(C + RX[0]))
            xhi = np.minimum(xhi, _up(C + RX[1]))
    xlo = np.where(ok[:, None, None], xlo, -_INF)
    xhi = np.where(ok[:, None, None], xhi, _INF)
    return xlo, xhi, ok


def neumann_upper(Ebar: np.ndarray, rhs: np.ndarray):
    """Sound upper bound of (I − Ē)⁻¹·rhs for Ē ≥ 0 (B, n, n) and rhs ≥ 0 (B, n, r), with the proof of ρ(Ē) < 1.

    Returns
    -------
    Y : (B, n, r)
        Y ≥ (I − Ē)⁻¹ rhs entrywise (inf where not proved).
    ok : (B,) bool
        Where ρ(Ē) < 1 is proved (I − Ē a nonsingular M-matrix).
    theta : (B,)
        The proved bound ρ(Ē) ≤ θ (inf where no positive x was found).
    """
    B, n, _ = Ebar.shape
    I = _eye(n)
    with np.errstate(all="ignore"):
        K = I - Ebar
        finite = np.all(np.isfinite(Ebar), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=(1, 2))
        K = np.where(finite[:, None, None], K, I)
        try:
            x = np.linalg.solve(K, np.ones((B, n, 1)))[..., 0]
            Y = np.linalg.solve(K, np.where(finite[:, None, None], rhs, 0.0))
        except np.linalg.LinAlgError:
            x = np.full((B, n), np.nan)
            Y = np.full(rhs.shape, np.nan)
            for b in range(B):
                try:
                    x[b] = np.linalg.solve(K[b], np.ones(n))
                    Y[b] = np.linalg.solve(K[b], rhs[b])
                except np.linalg.LinAlgError:
                    pass
        positive = finite & np.all(x > 0, axis=1) & np.all(np.isfinite(x), axis=1)
        x = np.where(positive[:, None], x, 1.0)
        Ex = umatmul(Ebar, x[..., None])[..., 0]
        theta = np.max(_up(Ex / x), axis=1)
        theta = np.where(positive, theta, _INF)
        ok = theta < 1.0
        # Shift the float solution up along x ((I − Ē)x ≈ 1) to absorb the residual, then verify y − Ēy ≥ rhs.
        shift = 1e-12 * np.max(np.abs(np.where(np.isfinite(Y), Y, 0.0)), axis=1, keepdims=True) + 1e-300
        Y = Y + shift * x[..., None]
        EY = umatmul(Ebar, np.maximum(Y, 0.0))  # Ē ≥ 0: Ē·max(Y, 0) ≥ Ē·Y
        lhs = _down(Y - EY)
        good = np.all(lhs >= rhs, axis=1) & np.all(np.isfinite(Y), axis=1)  # (B, r)
        # Fallback per column: rhs ≤ c·x ⇒ N·rhs ≤ c·x/(1 − θ).
        c = np.max(_up(rhs / x[..., None]), axis=1)  # (B, r)
        denom = _down(1.0 - theta)
        fb = _up(_up(c[:, None, :] * x[..., None]) / denom[:, None, None])
        Y = np.where(good[:, None, :], Y, fb)
        Y = np.where(ok[:, None, None], Y, _INF)
    return Y, ok, theta


# --------------------------------------------------------------------------------------------------------------
# the enclosures of the four matrices on boxes of q
# --------------------------------------------------------------------------------------------------------------
@dataclass
class Enclosure:
    """Per-box sound upper bounds of |entry| of each quantity.

    ``upper[name]`` has shape (B, n, n); ``rho[b]`` is the proved bound of ρ(Ē) on box b (inf: not proved);
    ``ok[b]`` tells that the linear forms (steps 1–4) were proved on box b; ``weight[b, k]`` =
    r_k·max_ij |A_k^c|_ij is parameter k's share of Ē_c (where splitting the parameter box pays).
    """

    upper: dict[str, np.ndarray]
    rho: np.ndarray
    ok: np.ndarray
    Ebar: np.ndarray
    weight: np.ndarray
    point: dict[str, np.ndarray] | None = None  # the same bounds at the box's centre q (Π' kept): what q costs


def _imul(a, b):
    """Elementwise interval product, outward rounded."""
    with np.errstate(invalid="ignore", over="ignore"):
        p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
        lo = _down(np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3])))
        hi = _up(np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3])))
    return _clean(lo, hi)



def _idiv(a, d):
    """Elementwise interval quotient a / d for d > 0 (lower end of d positive; NaN/inf elsewhere)."""
    with np.errstate(all="ignore"):
        q = (a[0] / d[0], a[0] / d[1], a[1] / d[0], a[1] / d[1])
        lo = _down(np.minimum(np.minimum(q[0], q[1]), np.minimum(q[2], q[3])))
        hi = _up(np.maximum(np.maximum(q[0], q[1]), np.maximum(q[2], q[3])))
    bad = ~(d[0] > 0)
    return _clean(np.where(bad, -_INF, lo), np.where(bad, _INF, hi))


def is_positive_definite(A) -> np.ndarray:
    """Proof that every symmetric matrix of an interval matrix (B, n, n) is positive definite, (B,) bool.

    Interval LDLᵀ (lower triangle): each symmetric member's exact pivots lie in the computed intervals
    (inclusion isotonicity), so positive lower ends of every pivot prove every member positive definite.
    """
    lo, hi = A
    B, n, _ = lo.shape
    ok = np.ones(B, dtype=bool)
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    with np.errstate(all="ignore"):
        for k in range(n):
            s = (lo[:, k, k], hi[:, k, k])
            for j in range(k):
                s = _sub(s, _imul(_imul(L[k][j], L[k][j]), d[j]))
            d[k] = s
            ok &= s[0] > 0
            for i in range(k + 1, n):
                t = (lo[:, i, k], hi[:, i, k])
                for j in range(k):
                    t = _sub(t, _imul(_imul(L[i][j], L[k][j]), d[j]))
                L[i][k] = _idiv(t, s)
    return ok


def _loewner_radius(Y, Mc, r, pc=None, psd=False):
    """δ < 1 with −D ⪯ Σ_k δ_k Y_k ⪯ D ⪯ δ·M_c for every |δ_k| ≤ r_k and every q of the box (B,), inf if not proved.

    ``Mc`` encloses M_c = Σ_k pc_k Y_k (pc = π0 + c > 0, (B, p)) over the box. With ``psd`` (every exact Y_k(q)
    positive semidefinite, the basis says so: :attr:`verify.chain.InertiaBasis.psd`), D = Σ r_k Y_k and
    δM_c − D = Σ (δ pc_k − r_k) Y_k ⪰ 0 for δ = max_k r_k/pc_k: a bound for every q at once, with no test.
    Otherwise Y_k + ε_k I ≻ 0 is proved (:func:`is_positive_definite`) and, with ε = Σ r_k ε_k and
    D = Σ r_k Y_k + 2εI, D ∓ Σ δ_k Y_k = Σ (r_k ∓ δ_k)(Y_k + ε_k I) + (2ε ∓ Σ δ_k ε_k)I ⪰ 0. In both cases the
    float generalised eigenvalue λ_max(M_c⁻¹D), widened, is kept where δM_c − D ≻ 0 is proved (it is tighter;
    the proof needs a narrow box, as the interval hull of an ill-conditioned M_c soon holds singular members).
    """
    B, p, n, _ = Y[0].shape
    I = np.eye(n)
    delta = np.full(B, np.inf)
    with np.errstate(all="ignore"):
        if psd:
            ok = np.all(pc > 0, axis=1)
            ratio = np.max(_up(r / _down(np.where(pc > 0, pc, 1.0))), axis=1)
            delta = np.where(ok, ratio, np.inf)
            D = _combine(r, r, Y)
            test = np.ones(B, dtype=bool)
        else:
            m, rad = _midrad(Y)
            eps = _up(1e-9 * np.max(np.abs(m), axis=(2, 3)) + 2.0 * n * np.max(rad, axis=(2, 3)) + 1e-300)  # (B, p)
            test = np.ones(B, dtype=bool)
            for k in range(p):
                e = eps[:, k, None, None] * I
                test &= is_positive_definite((_down(Y[0][:, k] + e), _up(Y[1][:, k] + e)))
            etot = _wsum_upper_b(r, eps[:, :, None])[:, 0]
            Dlo, Dhi = _combine(r, r, Y)
            two = _up(2.0 * etot)[:, None, None] * I
            D = (_down(Dlo + two), _up(Dhi + two))
        Dm, Mm = 0.5 * D[0] + 0.5 * D[1], 0.5 * Mc[0] + 0.5 * Mc[1]
        finite = np.all(np.isfinite(Dm), axis=(1, 2)) & np.all(np.isfinite(Mm), axis=(1, 2))
        est = np.full(B, np.inf)
        if np.any(finite):
            try:
                est[finite] = np.max(np.linalg.eigvals(np.linalg.solve(Mm[finite], Dm[finite])).real, axis=1)
            except np.linalg.LinAlgError:
                pass
        for widen in (1e-6, 1e-2):
            cand = _up(est * (1.0 + widen) + 1e-12)
            todo = test & (cand < np.minimum(delta, 1.0))
            if not np.any(todo):
                continue
            Z = _sub(_imul((cand[:, None, None], cand[:, None, None]), Mc), D)
            good = todo & is_positive_definite(Z)
            delta = np.where(good, cand, delta)
            test &= ~good
    return delta


def _combine(wlo: np.ndarray, whi: np.ndarray, Y) -> tuple[np.ndarray, np.ndarray]:
    """Enclosure of Σ_k w_k Y_k for w_k ∈ [wlo, whi] (B, p) and Y_k ∈ [Y] (B, p, n, n)."""
    lo, hi = _imul((wlo[:, :, None, None], whi[:, :, None, None]), Y)
    return _sum_out(lo, hi, 1)


def _sq_up(x):
    return _up(x * x)


def _sub(a, b):
    return _down(a[0] - b[1]), _up(a[1] - b[0])


def parameter_centre(basis, plo: np.ndarray, phi: np.ndarray):
    """Centre c and radius r (B, p) of parameter sub-boxes [plo, phi] ⊂ c ± r (r rounded upwards)."""
    c = 0.5 * plo + 0.5 * phi
    r = np.maximum(_up(phi - c), _up(c - plo))
    return c, r


def enclose(basis, qlo: np.ndarray, qhi: np.ndarray, plo: np.ndarray | None = None,
            phi: np.ndarray | None = None, direct: bool = True, mean_value: bool = True,
            fast: bool = False) -> Enclosure:
    """Sound upper bounds of the four matrices over boxes [qlo, qhi] (B, n-1) × parameter boxes.

    Parameters
    ----------
    basis : InertiaBasis
    qlo, qhi : (B, n-1)
        Boxes of q2..qn.
    plo, phi : (B, p), optional
        Sub-boxes of δπ; the whole box [−Δπ, Δπ] by default.
    direct : bool
        Also run :func:`direct_forms` and keep the entrywise minimum.
    mean_value : bool
        Also use the mean-value forms in q (:func:`_mean_value`, :func:`_product_mean_value`) and keep the
        entrywise minimum.
    fast : bool
        With ``mean_value``: only the forms that bound ΔG·Mo tightly (the linear forms over Q and
        :func:`_product_mean_value`), without the direct forms over Q and :func:`_mean_value`: about half the
        cost, with the same ΔG·Mo on narrow boxes and looser (still sound) bounds of the other matrices — what
        the decision needs (:func:`verify.bnb.bound_basis` with ``decide``).

    Notes
    -----
    On a parameter sub-box c ± r the expansion of the module docstring is taken about the *local* nominal
    M_c = Σ_k (π0_k + c_k) Y_k, G_c = M_c⁻¹, E_c = G_c Σ_k (δπ_k − c_k) Y_k, Ē_c = Σ_k r_k |G_c Y_k|. Each
    quantity is F = M⁻¹W − V with (W, V) = (I, 0) for M⁻¹, (I, G) for ΔG and (Mo, I) for ΔG·Mo; with
    M⁻¹ = G_c − E_c G_c + E_c²(I + E_c)⁻¹G_c and P = G_c W:

        F = (P − V) − E_c P + E_c²(I + E_c)⁻¹P  ⇒  |F| ≤ |P − V| + Σ_k r_k |A_k^c P| + S_c |P|,

    S_c ≥ (I − Ē_c)⁻¹Ē_c². With c = 0 this is the form of the module docstring (P − V = 0 for ΔG and ΔG·Mo).
    The remainder is O(r²), so the bounds converge as the parameter box shrinks; the natural interval
    extension in q converges only linearly in the width of Q, the mean-value form quadratically.
    """
    qlo, qhi = np.atleast_2d(qlo), np.atleast_2d(qhi)
    B = qlo.shape[0]
    dpi = np.asarray(basis.pi_radius, dtype=float)
    if plo is None:
        plo, phi = np.broadcast_to(-dpi, (B, dpi.size)), np.broadcast_to(dpi, (B, dpi.size))
    Y = basis_intervals(basis, qlo, qhi)
    mv = None
    if mean_value:
        # Y(Q) ⊂ Y(q_m) + Σ_i ∂Y/∂q_i(Q)·[−ρ_i, ρ_i] (mean-value theorem), intersected with the natural
        # extension: it removes the dependency inside Y (e.g. sin² + (1 + cos)²) to second order.
        qm = np.clip(0.5 * qlo + 0.5 * qhi, qlo, qhi)
        rad = np.maximum(_up(qhi - qm), _up(qm - qlo))
        Yp = basis_intervals(basis, qm, qm)
        dY = basis_jacobian_intervals(basis, qlo, qhi)
        lo, hi = Yp
        for i in range(qlo.shape[1]):
            t = _imul((dY[0][:, i], dY[1][:, i]), (-rad[:, i, None, None, None], rad[:, i, None, None, None]))
            lo, hi = _down(lo + t[0]), _up(hi + t[1])
        Y = (np.maximum(Y[0], lo), np.minimum(Y[1], hi))
        mv = (Yp, dY, rad)
    # the second-order term (pairs of parameters, _forms' default) pays over Q too: the Loewner remainder uses it
    fast = fast and mean_value
    upper, theta, ok, Ebar, weight, Mo, G, X = _forms(basis, Y, plo, phi, direct and not fast, mv,
                                                      inverse=not fast,
                                                      only="delta_G_M_o" if fast else None)
    if fast:
        point = _forms(basis, mv[0], plo, phi, direct)[0]
    elif mean_value:
        mvf, point = _mean_value(basis, qlo, qhi, plo, phi, Mo, G, X, direct)
        for k, v in mvf.items():
            upper[k] = np.minimum(upper[k], v)
    if mean_value:
        box = (qlo, qhi, mv[0])
        for k, v in _product_mean_value(basis, Y, mv[1], mv[2], plo, phi, point, upper, G, box=box).items():
            upper[k] = np.minimum(upper[k], v)
        point = dict(point)
        point["abs_delta_G_abs_M_o"] = umatmul(point["delta_G"], _abs_upper(Mo))
    else:
        point = None
    upper["abs_delta_G_abs_M_o"] = umatmul(upper["delta_G"], _abs_upper(Mo))
    return Enclosure(upper, theta, ok, Ebar, weight, point)


def _mean_value(basis, qlo, qhi, plo, phi, Mo, G, X, direct):
    """Mean-value form in q: sup_{Q×Π'} |F_ij| ≤ sup_{Π'} |F_ij(q_m, ·)| + Σ_i upper|∂F_ij/∂q_i|(Q×Π')·ρ_i.

    q_m is a float point of Q and ρ_i ≥ max(q_hi,i − q_m,i, q_m,i − q_lo,i). F is smooth on Q × Π' where M is
    proved nonsingular (X is the enclosure of M⁻¹ over Q × Π', G of Mo⁻¹ over Q). With dM_i = ∂M/∂q_i =
    Σ_k π_k ∂Y_k/∂q_i and dMo_i = Σ_k π0_k ∂Y_k/∂q_i:

    * ∂M⁻¹/∂q_i = −M⁻¹ dM_i M⁻¹;
    * ∂ΔG/∂q_i = −M⁻¹ dM_i M⁻¹ + G dMo_i G;
    * ∂(ΔG·Mo)/∂q_i = ∂(M⁻¹Mo)/∂q_i = −M⁻¹ dM_i M⁻¹ Mo + M⁻¹ dMo_i.

    Returns the bounds and the point term (the bounds at q_m alone).
    """
    B, d = qlo.shape
    pi0 = np.asarray(basis.pi_nominal, dtype=float)
    qm = np.clip(0.5 * qlo + 0.5 * qhi, qlo, qhi)
    rad = np.maximum(_up(qhi - qm), _up(qm - qlo))  # (B, d)
    Yp = basis_intervals(basis, qm, qm)
    point = _forms(basis, Yp, plo, phi, direct)[0]
    dY = basis_jacobian_intervals(basis, qlo, qhi)  # (B, d, p, n, n)
    w = (_down(pi0 + plo), _up(pi0 + phi))  # π = π0 + δπ over Π'
    p0 = np.broadcast_to(pi0, plo.shape)
    out = {k: v.copy() for k, v in point.items()}
    for i in range(d):
        Yi = (dY[0][:, i], dY[1][:, i])
        dM = _combine(w[0], w[1], Yi)
        dMo = _combine(p0, p0, Yi)
        XdMX = imatmul(imatmul(X, dM), X)
        neg = (-XdMX[1], -XdMX[0])
        GdMoG = imatmul(imatmul(G, dMo), G)
        ders = {
            "M_inv": neg,
            "delta_G": (_down(neg[0] + GdMoG[0]), _up(neg[1] + GdMoG[1])),
            "delta_G_M_o": (lambda a, b: (_down(a[0] + b[0]), _up(a[1] + b[1])))(imatmul(neg, Mo), imatmul(X, dMo)),
        }
        for k, der in ders.items():
            out[k] = _up(out[k] + _up(_abs_upper(der) * rad[:, i, None, None]))
    return {k: np.where(np.isnan(v), _INF, v) for k, v in out.items()}, point


def _quadratic_step(P, D, rad, U):
    """φ(U) = P + Σ_i ρ_i (I + U) D_i (I + U), rounded upwards (see :func:`_product_mean_value`)."""
    n = P.shape[-1]
    IU = _up(np.eye(n) + U)
    out = P
    for i in range(D.shape[1]):
        out = _up(out + _up(umatmul(umatmul(IU, D[:, i]), IU) * rad[:, i, None, None]))
    return np.where(np.isnan(out), _INF, out)


def _preconditioned_solve(C, Mp, dM, rad, Yp, dYs, A):
    """Krawczyk for the matrix equation M(q)·A_k = Y_k(q) over Q: enclosures of A_k (B, p, n, n) and of R.

    With C ≈ M(q_m)⁻¹ (floats; rows of zeros where there is none), A_k = C·Y_k + R·A_k with R = I − C·M(q),
    where C·Y_k(q) ∈ C·Y_k(q_m) + Σ_i (C·∂Y_k/∂q_i)(Q)·[−ρ_i, ρ_i] and R ∈ I − C·M(q_m) − Σ_i (C·∂M/∂q_i)(Q)·[−ρ_i,
    ρ_i]: C is multiplied into each derivative before widening, which keeps its cancellations. A priori
    |A| ≤ (I − |R|)⁻¹|C·Y| (all p column blocks at once, when ρ(|R|) < 1 is proved), then A ⊂ C·Y + R·A twice;
    every step is intersected with the given enclosure ``A`` (Mp, Yp: enclosures at q_m; dM, dYs: lists over i of
    the derivatives' enclosures over Q).
    """
    B, n = C.shape[:2]
    C = np.where(np.all(np.isfinite(C), axis=(1, 2))[:, None, None], C, 0.0)
    Cm, Cm4 = (C, C), (C[:, None],) * 2  # point matrices: one array for both ends
    CY = imatmul(Cm4, Yp)
    CM = imatmul(Cm, Mp)
    R = (_down(np.eye(n) - CM[1]), _up(np.eye(n) - CM[0]))
    for i in range(len(dYs)):
        ri = rad[:, i]
        t = _imul(imatmul(Cm4, dYs[i]), (-ri[:, None, None, None], ri[:, None, None, None]))
        CY = (_down(CY[0] + t[0]), _up(CY[1] + t[1]))
        t = _imul(imatmul(Cm, dM[i]), (-ri[:, None, None], ri[:, None, None]))
        R = (_down(R[0] - t[1]), _up(R[1] - t[0]))
    R4 = (R[0][:, None], R[1][:, None])
    p = CY[0].shape[1]
    cy = np.moveaxis(_abs_upper(CY), 1, 2).reshape(B, n, p * n)
    bound = np.moveaxis(neumann_upper(_abs_upper(R), cy)[0].reshape(B, n, p, n), 2, 1)
    RA = imatmul(R4, (-bound, bound))
    A = (np.fmax(A[0], _down(CY[0] + RA[0])), np.fmin(A[1], _up(CY[1] + RA[1])))
    for _ in range(2):
        RA = imatmul(R4, A)
        A = (np.fmax(A[0], _down(CY[0] + RA[0])), np.fmin(A[1], _up(CY[1] + RA[1])))
    return A, R


def _derivative_bound(basis, qlo, qhi, Yp, dY, rad, A, crude):
    """Upper bounds of |∂A_k/∂q_i| over Q (A_k = Mo⁻¹Y_k), (B, d, p, n, n), by a preconditioned mean-value form.

    With C ≈ Mo(q_m)⁻¹ (floats) and R(q) = I − C·Mo(q), the derivative solves Mo·∂_iA = B_i := ∂_iY − ∂_iMo·A,
    so ∂_iA = C·B_i + R·∂_iA at every q, and by the mean-value theorem about q_m (∂_jB_i = ∂_jiY − ∂_jiMo·A −
    ∂_iMo·∂_jA)

        C·B_i(q) ∈ C·B_i(q_m) + Σ_j (C·∂_jiY − (C·∂_jiMo)·A − (C·∂_iMo)·∂_jA)(Q)·[−ρ_j, ρ_j],

    with C multiplied into every derivative before widening (the interval product G(Q)·B_i(Q) loses the
    cancellations, by up to cond(Mo)²: 40× on a 2 mrad box of the 3-link family at q = (1, 1)). In absolute
    values x_i ≥ |∂_iA| this reads x ≤ b + K x with b_i = |C·B_i(q_m)| + Σ_j ρ_j|C·∂_jiY − (C·∂_jiMo)·A| and
    (Kx)_i = |R|x_i + Σ_j ρ_j|C·∂_iMo|x_j, K ≥ 0. Two ways to use it, both kept:

    * **refinement** of the finite a priori bound ``crude``: x* ≤ b + K x for every x ≥ x*, iterated;
    * **bootstrap**: a y > 0 with b + K y < y (rounded upwards) gives K y < y, so ρ(K) < 1 (Collatz–Wielandt),
      which includes ρ(|R|) < 1, so Mo is nonsingular on Q and x* is finite; (I − K)x* ≤ b then gives
      x* ≤ (I − K)⁻¹b ≤ y, and x* ≤ b + K y.
    """
    B, d = rad.shape
    pi0 = np.asarray(basis.pi_nominal, dtype=float)
    p0 = np.broadcast_to(pi0, (B, pi0.size))
    qm = np.clip(0.5 * qlo + 0.5 * qhi, qlo, qhi)
    dYp = basis_jacobian_intervals(basis, qm, qm)
    d2Y = basis_hessian_intervals(basis, qlo, qhi)
    Mop = _combine(p0, p0, Yp)
    C = _float_inverse(Mop)
    C = np.where(np.all(np.isfinite(C), axis=(1, 2))[:, None, None], C, 0.0)  # C = 0: R = I, nothing proved
    Cm, Cm4 = (C, C), (C[:, None],) * 2  # point matrices: one array for both ends
    lift = lambda t: (t[0][:, None], t[1][:, None])  # noqa: E731  (B, n, n) -> (B, 1, n, n)
    dMo = [_combine(p0, p0, (dY[0][:, i], dY[1][:, i])) for i in range(d)]
    CdMo = [imatmul(Cm, t) for t in dMo]
    # A over Q by its own Krawczyk step (about q_m), and A at q_m (a point enclosure)
    A, R = _preconditioned_solve(C, Mop, dMo, rad, Yp, [(dY[0][:, i], dY[1][:, i]) for i in range(d)], A)
    Gp = inverse_enclosure(Mop)
    Ap = imatmul((Gp[0][:, None], Gp[1][:, None]), Yp)
    b = []
    for i in range(d):
        dYpi = (dYp[0][:, i], dYp[1][:, i])
        bi = _abs_upper(_sub(imatmul(Cm4, dYpi), imatmul(lift(imatmul(Cm, _combine(p0, p0, dYpi))), Ap)))
        for j in range(d):
            d2 = (d2Y[0][:, j, i], d2Y[1][:, j, i])
            T = _sub(imatmul(Cm4, d2), imatmul(lift(imatmul(Cm, _combine(p0, p0, d2))), A))
            bi = _up(bi + _up(_abs_upper(T) * rad[:, j, None, None, None]))
        b.append(bi)
    b = np.stack(b, axis=1)  # (B, d, p, n, n)
    Rbar = _abs_upper(R)[:, None]
    KdMo = np.stack([_abs_upper(t) for t in CdMo], axis=1)[:, :, None]  # (B, d, 1, n, n)

    def step(x):  # b + K x, rounded upwards (NaN from 0·inf: inf)
        out = _up(b + umatmul(Rbar[:, :, None], x))
        for j in range(d):
            out = _up(out + _up(umatmul(KdMo, x[:, j:j + 1]) * rad[:, j, None, None, None, None]))
        return np.where(np.isnan(out), _INF, out)

    x = np.where(np.isfinite(crude), crude, _INF)
    x = np.minimum(x, step(x))
    y = _up(_fixed_point(b, Rbar[:, 0], KdMo[:, :, 0], rad))
    sy = step(y)
    proved = np.all(np.isfinite(y) & (sy < y), axis=(1, 2, 3, 4))
    return np.minimum(x, np.where(proved[:, None, None, None, None], sy, _INF))


def _fixed_point(b, Rbar, KdMo, rad):
    """A float candidate y ≈ (I − K)⁻¹b̃ > 0 (b̃ = b slightly raised) for the bootstrap of
    :func:`_derivative_bound`, (B, d, p, n, n).

    K acts on the d derivatives of each column of each A_k alike: on z = (x_1, ..., x_d)[:, c] ∈ R^{dn} it is
    the dn × dn matrix with blocks δ_ij|R| + ρ_j|C·∂_iMo|, so one batched solve with all p·n columns as right-hand
    sides replaces the fixed-point iteration (which needed 30 sweeps, a sixth of a box's cost, and stopped short
    of the fixed point where ρ(K) is near 1). Only a candidate: the proof is the rounded test b + Ky < y with
    y > 0, whatever y is, so a failed solve (K singular or not finite) gives inf and proves nothing.
    """
    B, d, p, n, _ = b.shape
    K = np.einsum("ij,bmk->bimjk", np.eye(d), Rbar) + KdMo[:, :, :, None, :] * rad[:, None, None, :, None]
    IK = np.eye(d * n) - K.reshape(B, d * n, d * n)
    # b raised by 1e-6·(b + max b) (+ 1e-300): y − (b + Ky) is then > 0 in every entry, also where b is 0 and Ky
    # is not (a structurally zero ∂Y_k), where y·(1 + ε) at the fixed point of b itself has no margin
    with np.errstate(all="ignore"):
        rhs = np.moveaxis(b, 2, 3).reshape(B, d * n, p * n)
        rhs = rhs * (1 + 1e-6) + (1e-6 * np.max(rhs, axis=(1, 2), keepdims=True) + 1e-300)
    ok = np.all(np.isfinite(IK), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=(1, 2))
    y = np.full_like(rhs, _INF)
    idx = np.flatnonzero(ok)
    with np.errstate(all="ignore"):
        try:
            y[idx] = np.linalg.solve(IK[idx], rhs[idx])
        except np.linalg.LinAlgError:  # a singular I − K in the batch: box by box
            for k in idx:
                try:
                    y[k] = np.linalg.solve(IK[k], rhs[k])
                except np.linalg.LinAlgError:
                    pass
    y = np.where(np.isnan(y), _INF, np.maximum(y, 1e-300))  # y > 0 is what the test needs
    return np.moveaxis(y.reshape(B, d, n, p, n), 3, 2)


def _product_mean_value(basis, Y, dY, rad, plo, phi, point, upper, G, iterations: int = 40, box=None):
    """Mean-value form in q of F = M⁻¹δM (= −ΔG·Mo) through E = Mo⁻¹δM, which has no cancellation to lose.

    F = (I + E)⁻¹E = I − (I + E)⁻¹, so ∂F/∂q_i = (I − F)(∂E/∂q_i)(I − F), and ∂E/∂q_i = Σ_k δπ_k ∂A_k/∂q_i with
    ∂A_k/∂q_i = G(∂Y_k/∂q_i − ∂Mo/∂q_i·A_k): linear in δπ, so over Π' its sup is at most
    D_i = Σ_k max(|plo_k|, |phi_k|)·upper|∂A_k/∂q_i|(Q) — O(Δπ), whereas the derivative of M⁻¹Mo written as
    M⁻¹dM M⁻¹Mo − M⁻¹dMo (:func:`_mean_value`) is a difference of two O(1) intervals. With P ≥ |F(q_m, ·)| over Π'
    (the point forms at the box's centre) and F* = sup over Q × Π' of |F|, the mean-value theorem along the
    segment from q_m gives F* ≤ φ(F*) with φ(U) = P + Σ_i ρ_i (I + U) D_i (I + U).

    * **Bootstrap** (no a priori bound needed): if φ(U) < U entrywise for some finite U, then F* ≤ φ(U). On the
      box shrunk about q_m by t ∈ [0, 1], f(t) = sup |F| is continuous while M stays nonsingular, f(0) ≤ P < U,
      and f(t) ≤ P + t Σ ρ_i (I + f(t)) D_i (I + f(t)); at a first t with f(t) ≤ U touching U in some entry
      this would give f(t) ≤ φ(U) < U, and M cannot become singular first (|F| = |I − (I + E)⁻¹| → ∞ there).
      This also proves M nonsingular on Q × Π'. U is the fixed-point iterate of φ from P, widened slightly.
    * **Refinement** of an a priori bound U₀ ≥ F* (the linear forms): F* ≤ φ(U₀), iterated.

    D_i comes from :func:`_derivative_bound` when ``box`` = (q_lo, q_hi, Y(q_m)) is given (intersected with the
    interval product G(∂Y_k/∂q_i − ∂Mo/∂q_i·A_k) over Q, which loses up to cond(Mo)² on a box).

    ΔG = −F·G gives |ΔG| ≤ F*·|G| and, by the mean-value theorem with ∂ΔG = −∂F·G + F·G·dMo·G,
    |ΔG| ≤ |ΔG(q_m, ·)| + Σ_i ρ_i (|∂F_i||G| + F*|G dMo_i G|); then |M⁻¹| ≤ |G| + |ΔG|.

    Returns
    -------
    dict
        Upper bounds of ``delta_G_M_o``, ``delta_G`` and ``M_inv`` over Q × Π' (inf where not proved).
    """
    B, d = rad.shape
    n = basis.n
    pi0 = np.asarray(basis.pi_nominal, dtype=float)
    p0 = np.broadcast_to(pi0, plo.shape)
    G4 = (G[0][:, None], G[1][:, None])
    A = imatmul(G4, Y)  # A_k = G Y_k over Q, (B, p, n, n)
    w = np.maximum(np.abs(plo), np.abs(phi))
    D, GdMoG, dAs = [], [], []
    for i in range(d):
        dYi = (dY[0][:, i], dY[1][:, i])
        dMo = _combine(p0, p0, dYi)
        dMoA = imatmul((dMo[0][:, None], dMo[1][:, None]), A)
        dAs.append(_abs_upper(imatmul(G4, _sub(dYi, dMoA))))
        D.append(_wsum_upper_b(w, dAs[-1]))
        GdMoG.append(_abs_upper(imatmul(imatmul(G, dMo), G)))
    if box is not None:
        with np.errstate(all="ignore"):
            dA = _derivative_bound(basis, *box, dY, rad, A, np.stack(dAs, axis=1))
        D = [_wsum_upper_b(w, dA[:, i]) for i in range(d)]
    D = np.stack(D, axis=1)  # (B, d, n, n)
    P = point["delta_G_M_o"]
    with np.errstate(all="ignore"):
        # the candidate: the fixed point of φ with P raised by 1e-9·(P + max P) (+ 1e-300), which is > φ there
        # in every entry; U·(1 + 1e-9) at φ's own fixed point has no margin where P is 0 and the rest is not
        Pt = _up(_up(P * (1.0 + 1e-9)) + _up(1e-9 * np.max(P, axis=(1, 2), keepdims=True) + 1e-300))
        U = Pt
        for _ in range(iterations):
            U = _quadratic_step(Pt, D, rad, U)
        cand = U
        good = np.all(np.isfinite(cand), axis=(1, 2)) & np.all(_quadratic_step(P, D, rad, cand) < cand, axis=(1, 2))
        boot = np.where(good[:, None, None], _quadratic_step(P, D, rad, cand), _INF)
        U = np.minimum(boot, upper["delta_G_M_o"])
        for _ in range(3):
            finite = np.all(np.isfinite(U), axis=(1, 2))
            step = _quadratic_step(P, D, rad, np.where(finite[:, None, None], U, 0.0))
            U = np.where(finite[:, None, None], np.minimum(U, step), _INF)
        aG = _abs_upper(G)
        IU = _up(np.eye(n) + U)
        dG = umatmul(U, aG)
        mv = point["delta_G"]
        for i in range(d):
            dF = umatmul(umatmul(IU, D[:, i]), IU)
            t = _up(umatmul(dF, aG) + umatmul(U, GdMoG[i]))
            mv = _up(mv + _up(t * rad[:, i, None, None]))
        dG = np.minimum(dG, mv)
        out = {"delta_G_M_o": U, "delta_G": dG, "M_inv": _up(aG + dG)}
    return {k: np.where(np.isnan(v), _INF, v) for k, v in out.items()}


def _forms(basis, Y, plo, phi, direct, mv=None, second_order=None, inverse=True, only=None):
    """The linear forms (and the direct ones) on given enclosures Y of the basis over Q; see :func:`enclose`.

    Returns (upper of M_inv, delta_G, delta_G_M_o; θ; ok; Ē_c; weight; Mo; G; X) with X the enclosure of M⁻¹ over
    Q × Π' (the whole line where not proved). ``mv`` = (Y(q_m), ∂Y/∂q(Q), ρ) makes every inverse a mean-value
    Krawczyk enclosure about q_m (:func:`inverse_enclosure` with ``parts``), and A_k^c = G_c Y_k is also
    enclosed by A_k^c(q_m) + Σ_i ∂A_k^c/∂q_i(Q)·[−ρ_i, ρ_i], ∂A_k^c/∂q_i = −G_c (∂M_c/∂q_i) A_k^c + G_c ∂Y_k/∂q_i
    (the intersection is kept). Without ``mv``, Q is a point and Y its enclosure. ``inverse=False`` (only
    without ``direct``) skips the enclosure X of M⁻¹ (returned as the whole line). ``only`` (a quantity's name)
    keeps the second-order and Loewner forms to that quantity (the others get the linear forms: sound, looser).
    """
    B = Y[0].shape[0]
    pi0 = np.asarray(basis.pi_nominal, dtype=float)
    n = basis.n
    c, r = parameter_centre(basis, plo, phi)
    centred = np.all(c == 0.0, axis=1)
    p0 = np.broadcast_to(pi0, (B, pi0.size))
    wc = (_down(p0 + c), _up(p0 + c))  # π0 + c, enclosed: M_c is the real Σ (π0_k + c_k) Y_k
    Yp, dY, rad = (Y, None, None) if mv is None else mv
    d = 0 if dY is None else dY[0].shape[1]
    dYs = [(dY[0][:, i], dY[1][:, i]) for i in range(d)]
    Mo = _combine(p0, p0, Y)
    Glo, Ghi, okG = inverse_enclosure(_combine(p0, p0, Yp), parts=[(_combine(p0, p0, t), rad[:, i])
                                                                     for i, t in enumerate(dYs)])
    dMc = [_combine(wc[0], wc[1], t) for t in dYs]
    Mc_p = _combine(wc[0], wc[1], Yp)
    if np.all(centred):
        Gc, okc = (Glo, Ghi), okG
    else:
        Gc_lo, Gc_hi, okc = inverse_enclosure(Mc_p, parts=[(t, rad[:, i]) for i, t in enumerate(dMc)])
        Gc = (np.where(centred[:, None, None], Glo, Gc_lo), np.where(centred[:, None, None], Ghi, Gc_hi))
        okc = np.where(centred, okG, okc)
    Gc4 = (Gc[0][:, None], Gc[1][:, None])
    A = imatmul(Gc4, Y)  # A_k^c = G_c Y_k, (B, p, n, n)
    if d:
        A = _preconditioned_solve(_float_inverse(Mc_p), Mc_p, dMc, rad, Yp, dYs, A)[0]
    absA = _abs_upper(A)
    Ebar = _wsum_upper_b(r, absA)
    S, ok, theta = neumann_upper(Ebar, umatmul(Ebar, Ebar))
    ok &= okG & okc
    I = np.broadcast_to(np.eye(n), (B, n, n))
    zero = np.zeros((B, n, n))
    P_I = Gc
    # G_c·Mo = G_c(M_c − Σ c_k Y_k) = I − Σ_k c_k A_k^c at every q: exactly I when centred; both kept (the
    # product of the two enclosures over Q loses the identity, by up to the condition number of Mo)
    cA = _combine(c, c, A)
    P_Mo = imatmul(Gc, Mo)
    P_Mo = (np.maximum(P_Mo[0], _down(I - cA[1])), np.minimum(P_Mo[1], _up(I - cA[0])))
    P_Mo = (np.where(centred[:, None, None], I, P_Mo[0]), np.where(centred[:, None, None], I, P_Mo[1]))
    cases = {  # name: (P = G_c·W, head ≥ |P − V|, W; None for W = I)
        "M_inv": (P_I, _abs_upper(P_I), None),
        "delta_G": (P_I, np.where(centred[:, None, None], zero, _abs_upper(_sub(P_I, (Glo, Ghi)))), None),
        "delta_G_M_o": (P_Mo, np.where(centred[:, None, None], zero, _abs_upper(_sub(P_Mo, (I, I)))), Mo),
    }
    p = r.shape[1]
    second = (p <= 9) if second_order is None else second_order
    if second:
        # E² = Σ_k δ_k² A_k² + Σ_{k<l} δ_k δ_l (A_k A_l + A_l A_k), δ = δπ − c, |δ_k| ≤ r_k: the pairs are summed
        # before the absolute value, so cancellations between A_k A_l and A_l A_k are kept.
        AA = imatmul((A[0][:, :, None], A[1][:, :, None]), (A[0][:, None], A[1][:, None]))  # (B, p, p, n, n)
        sym = (_down(AA[0] + AA[0].swapaxes(1, 2)), _up(AA[1] + AA[1].swapaxes(1, 2)))
        iu = np.triu_indices(p, 1)
        pair = (np.concatenate([AA[0][:, np.arange(p), np.arange(p)], sym[0][:, iu[0], iu[1]]], axis=1),
                np.concatenate([AA[1][:, np.arange(p), np.arange(p)], sym[1][:, iu[0], iu[1]]], axis=1))
        rr = np.concatenate([_up(r * r), _up(r[:, iu[0]] * r[:, iu[1]])], axis=1)
        E3 = umatmul(Ebar, umatmul(Ebar, Ebar))
        S3 = neumann_upper(Ebar, E3)[0]  # ≥ (I − Ē)⁻¹Ē³ ≥ |E³(I + E)⁻¹|
    # The Loewner remainders (module docstring, step 6): they need δ < 1, not ρ(Ē) < 1.
    delta = _loewner_radius(Y, _combine(wc[0], wc[1], Y), r, _down(p0 + c), bool(getattr(basis, "psd", False)))
    loew = delta < 1.0
    with np.errstate(all="ignore"):
        inv1 = np.where(loew, _up(1.0 / _down(1.0 - delta)), _INF)  # ≥ 1/(1 − δ)
        d2 = _up(delta * delta)
        s_ki = np.maximum(np.diagonal(imatmul(imatmul(A, A), Gc4)[1], axis1=2, axis2=3), 0.0)  # (B, p, n)
        alpha = np.minimum(_up(d2[:, None] * np.diagonal(Gc[1], axis1=1, axis2=2)),
                           _sq_up(_wsum_upper_b(r, _up(np.sqrt(s_ki)))))
    upper = {}
    for name, (P, head, W) in cases.items():
        full = only is None or name == only
        P4 = (P[0][:, None], P[1][:, None])
        unit = name == "delta_G_M_o" and bool(np.all(centred))  # P = G·Mo = I exactly: no products needed
        mul = (lambda X: X) if unit else (lambda X, P4=P4: imatmul(X, P4))  # noqa: E731
        AP = mul(A)
        lin = _wsum_upper_b(r, _abs_upper(AP))
        rem = umatmul(S, _abs_upper(P))
        upper[name] = np.where(ok[:, None, None], _up(_up(head + lin) + rem), _INF)
        if not full:
            continue
        if second:
            # (I + E)⁻¹ = I − E + E² − E³(I + E)⁻¹: F = (P − V) − E P + E² P − E³(I + E)⁻¹P.
            quad = _quadratic_upper(rr, mul(pair), p)
            u2 = _up(_up(_up(head + lin) + quad) + umatmul(S3, _abs_upper(P)))
            upper[name] = np.minimum(upper[name], np.where(ok[:, None, None], u2, _INF))
        with np.errstate(all="ignore"):
            WP = P if W is None else imatmul(W, P)  # Wᵀ G_c W (W symmetric)
            t_kj = np.maximum(_sum_out(*_imul(mul(Y), AP), 2)[1], 0.0)  # (B, p, n)
            beta = np.minimum(_up(d2[:, None] * np.diagonal(WP[1], axis1=1, axis2=2)),
                              _sq_up(_wsum_upper_b(r, _up(np.sqrt(t_kj)))))
            cs = _up(np.sqrt(_up(alpha[:, :, None] * beta[:, None, :])))  # ≥ √(α_i β_j)
            u = _up(_up(head + lin) + _up(cs * inv1[:, None, None]))
            if second:
                third = _up(_up(cs * delta[:, None, None]) * inv1[:, None, None])
                u = np.minimum(u, _up(_up(_up(head + lin) + quad) + third))
            u = np.where(np.isnan(u), _INF, u)
            upper[name] = np.minimum(upper[name], np.where(loew[:, None, None], u, _INF))
    # M(q, δπ) = M_c(q) + Σ_k (δπ_k − c_k) Y_k(q), |δπ_k − c_k| ≤ r_k: a mean-value set about M_c(q_m).
    parts = [(t, rad[:, i]) for i, t in enumerate(dMc)] + [((Y[0][:, k], Y[1][:, k]), r[:, k])
                                                           for k in range(r.shape[1])]
    if inverse or direct:
        Xlo, Xhi, _ = inverse_enclosure(Mc_p, parts=parts)
    else:
        Xlo, Xhi = np.full((B, n, n), -_INF), np.full((B, n, n), _INF)
    X = (Xlo, Xhi)
    if direct:
        for k, v in direct_forms(basis, Y, plo, phi, X, (Glo, Ghi)).items():
            upper[k] = np.minimum(upper[k], v)
    return upper, theta, ok, Ebar, r * np.max(absA, axis=(2, 3)), Mo, (Glo, Ghi), X


def _quadratic_upper(rr: np.ndarray, terms, p: int) -> np.ndarray:
    """Upper bound of |Σ_k δ_k² T_kk + Σ_{k<l} δ_k δ_l T_kl| for |δ_k| ≤ r_k: the first p of ``terms`` (B, ·, n, n)
    are the squares, whose weights δ_k² ∈ [0, r_k²] have one sign, so only the positive parts count towards the
    sup and only the negative parts towards the inf; the pairs count in absolute value (``rr`` the weights)."""
    lo, hi = terms
    pos = _wsum_upper_b(rr[:, :p], np.maximum(hi[:, :p], 0.0))
    neg = _wsum_upper_b(rr[:, :p], np.maximum(-lo[:, :p], 0.0))
    off = _wsum_upper_b(rr[:, p:], _abs_upper((lo[:, p:], hi[:, p:]))) if rr.shape[1] > p else 0.0
    return _up(np.maximum(pos, neg) + off)


def _wsum_upper_b(w: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Upper bound of Σ_k w_bk X_bk for per-box weights w ≥ 0 (B, p) and X ≥ 0 (B, p, ...)."""
    w = w.reshape(w.shape + (1,) * (X.ndim - 2))
    return _sum_out(_up(w * X), _up(w * X), 1)[1]


def direct_forms(basis, Y, plo, phi, X, G) -> dict[str, np.ndarray]:
    """Upper bounds from the enclosure X of M⁻¹ over Q × Π' (step 5 of the module docstring).

    δM = Σ_k δπ_k Y_k over δπ ∈ [plo, phi]; then |M⁻¹| ≤ |X|, |ΔG·Mo| = |M⁻¹δM| ≤ |X·[δM]| and
    |ΔG| = |M⁻¹δM G| ≤ |X·[δM]·G|, each by interval products (X is ±inf where not proved).
    """
    dM = _combine(plo, phi, Y)
    XdM = imatmul(X, dM)
    return {
        "M_inv": _abs_upper(X),
        "delta_G_M_o": _abs_upper(XdM),
        "delta_G": _abs_upper(imatmul(XdM, G)),
    }


# --------------------------------------------------------------------------------------------------------------
# values at points: floats (search) and arb balls (attained lower bounds)
# --------------------------------------------------------------------------------------------------------------
def point_values(basis, q: np.ndarray, dpi: np.ndarray, Yq: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Float values of the four (signed) matrices at points: q (B, n-1), δπ (B, p) -> dict of (B, n, n).

    ``Yq`` (B, p, n, n) may be passed when the basis was already evaluated at q. ``abs_delta_G_abs_M_o`` is
    |ΔG|·|Mo| (non-negative).
    """
    Yq = basis_values(basis, q) if Yq is None else Yq
    pi0 = np.asarray(basis.pi_nominal, dtype=float)
    Mo = np.einsum("k,bkij->bij", pi0, Yq)
    M = Mo + np.einsum("bk,bkij->bij", dpi, Yq)
    Minv = np.linalg.inv(M)
    dG = Minv - np.linalg.inv(Mo)
    return {"M_inv": Minv, "delta_G": dG, "delta_G_M_o": dG @ Mo, "abs_delta_G_abs_M_o": np.abs(dG) @ np.abs(Mo)}


class _Arb(OperatorArithmetic):
    """python-flint ``arb`` rules for :func:`verify.graph.walk` (rigorous balls)."""

    def __init__(self):
        from flint import arb

        self.arb = arb

    def const(self, c, like):
        return self.arb(float(c))

    def sqrt(self, a):
        return a.sqrt()

    def sin(self, a):
        return a.sin()

    def cos(self, a):
        return a.cos()


def arb_values(basis, q, dpi) -> dict[str, list[list]]:
    """The four matrices at one point (q, δπ) as python-flint ``arb`` balls that contain the real values.

    Y_k(q) is walked in ``arb`` (the float q and δπ are exact), M = Σ (π0_k + δπ_k) Y_k and Mo are assembled
    in ``arb_mat`` and inverted with ``arb_mat.inv`` (which raises when it cannot prove M nonsingular).
    """
    from flint import arb, arb_mat

    from .graph import walk

    f = basis_functions(basis)
    ar = _Arb()
    vals = walk(f.program, [[arb(float(v)) for v in np.atleast_1d(q)]], ar)[0]
    n, p = f.n, f.p
    Y = [[[vals[k * n * n + j * n + i] for j in range(n)] for i in range(n)] for k in range(p)]
    pi0 = [arb(float(v)) for v in basis.pi_nominal]
    pi = [pi0[k] + arb(float(dpi[k])) for k in range(p)]
    Mo = arb_mat([[sum((pi0[k] * Y[k][i][j] for k in range(p)), arb(0)) for j in range(n)] for i in range(n)])
    M = arb_mat([[sum((pi[k] * Y[k][i][j] for k in range(p)), arb(0)) for j in range(n)] for i in range(n)])
    Minv, G = M.inv(), Mo.inv()
    dG = Minv - G
    dGMo = dG * Mo
    absdG = arb_mat([[abs(dG[i, j]) for j in range(n)] for i in range(n)])
    absMo = arb_mat([[abs(Mo[i, j]) for j in range(n)] for i in range(n)])
    prod = absdG * absMo
    mats = {"M_inv": Minv, "delta_G": dG, "delta_G_M_o": dGMo, "abs_delta_G_abs_M_o": prod}
    return {k: [[m[i, j] for j in range(n)] for i in range(n)] for k, m in mats.items()}
