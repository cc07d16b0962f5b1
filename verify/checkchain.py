"""Independent re-proof of an n-link (``"model": "chain"``) certificate from the proof it carries.

Called by ``python -m verify.check CERT`` for chain certificates. Nothing here uses the code that wrote the
certificate: the arm is evaluated by :mod:`verify.armball` (forward kinematics and Jacobians by hand, python-flint
``arb`` balls), the decisions by :mod:`verify.exact`. Checked:

* schema, ``sha256``, ``spec_sha256`` (as for two links);
* the box: ``box.q`` is the spec's q ranges; ``box.parameters`` names exactly the inertial parameters that are
  uncertain or nonzero, at their nominal values, with radii that enclose c_k·π_k (rounded outwards, a few ulp);
* **coverage** of the real box Q × Π by ``proof.partition``, decided exactly (:func:`covers`);
* **every upper bound re-proved**: on every box of the partition the checker's own enclosure of each entry of
  each of the four matrices is ≤ the certificate's upper (and the box's stored upper ≤ the certificate's
  upper). An enclosure is the smallest of a mean-value form in q about a point term at the centre q_c of the
  box over its whole parameter box (:func:`_sandwich`; the point term is the smaller of the ball evaluation
  through E = Mo⁻¹δM and the Loewner forms of :mod:`verify.checkloewner`, which need δ < 1 with
  −D ⪯ δM ⪯ D ⪯ δ·M_c, not ρ(|E|) < 1), the direct ball evaluation and a mean-value form
  F(z_c) + Σ_v ∂F/∂z_v(Z)·(Z_v − z_c,v) over z = (q_2..q_n, δπ); where it is too loose, the checker bisects
  that box itself (bounded: :data:`MAX_DEPTH`, :data:`BOX_BUDGET`) — only in q where the point term proves the
  entries over the whole parameter box — and an entry it cannot prove on some piece is *not re-proved* (a
  failure);
* witnesses: inside the real box, lower ≤ |value at the witness| ≤ upper in arb, gap = upper − lower;
* ξ of both sound formulations, τ, gains and verdict: exact, as for two links (:mod:`verify.check`).

Why the target is the certificate's upper and not each box's stored upper: soundness of the certificate needs
sup_box |F| ≤ upper on every box, nothing more; the producer's per-box enclosures are tighter than a second,
independent method needs to be away from the maximiser, and requiring the checker to match each of them
would make it repeat the producer's method. The stored box uppers are still checked to be ≤ the certificate's.

* ``max_uncertainty.<f>.margin`` (:func:`_check_margins`): a margin s > 0 carries ``proof`` = the upper B̄(s) of
  the formulation's matrix (``delta_G_M_o`` for product, ``abs_delta_G_abs_M_o`` for separated) over the box
  with every δπ radius scaled by s, and x; x > 0 with (I − B̄)x ≥ 1 and (τI − B̄)x ≥ 1 is checked exactly, the
  main partition's δπ boxes scaled by s are shown to cover the scaled box (:func:`covers`) and every entry of
  B̄(s) is re-proved on them as above (the checker bisecting where the scaled boxes are too coarse).

Not checked: ``max_uncertainty.<f>.above`` and ``probes`` (the engine's answers above the margin: refuted or
undecided; only the margin is a certified claim) and ``proof.partition.rho`` (not needed: the enclosures here
prove invertibility themselves).
"""

from __future__ import annotations

import math
import time
from fractions import Fraction

import numpy as np
from flint import arb, arb_mat, ctx

from .armball import ChainArm
from .certificate import certificate_hash
from .checkcore import (
    MATRIX_BOUNDS,
    SOUND_BOUND,
    _check_gain_entries,
    _check_tau,
    _check_xi_entry,
    _decided_by,
    _expected_verdict,
    _Report,
    _spec_hash,
    _value_check,
)
from .checkloewner import loewner_uppers
from .exact import check_m_certificate, exact_inverse, m_matrix_test, shifted_identity_minus
from .schema import schema_errors

__all__ = ["BoxEvaluator", "covers", "examine", "reprove", "margin_summary", "scale_endpoints", "summary"]

PRECISION_BITS = 96
CHAIN_FORMULATIONS = ("separated", "product")
#: the checker's own bisection of one partition box: at most this depth and this many sub-boxes evaluated
MAX_DEPTH = 24
BOX_BUDGET = 1024
SMOOTH = ("M_inv", "delta_G", "delta_G_M_o")  # the fourth, |ΔG|·|Mo|, is a product of enclosures


def _ball(lo: float, hi: float) -> arb:
    """A ball containing the real interval [lo, hi]."""
    return arb(lo).union(arb(hi))


def _abs_mat(A: arb_mat, n: int) -> list[list[arb]]:
    return [[abs(A[i, j]) for j in range(n)] for i in range(n)]


class BoxEvaluator:
    """The four matrices of the certificate over boxes of (q_2..q_n, δπ), from :class:`ChainArm`.

    ``kept`` are the indices (into :attr:`ChainArm.names`) of the certificate's parameters; the others are zero
    and exact and do not enter.
    """

    def __init__(self, arm: ChainArm, kept: list[int]):
        self.arm, self.n, self.kept = arm, arm.n, kept
        self.pi0 = [arm.nominal[k] for k in kept]
        # (boxes tried, proved) in :meth:`uppers` by the plain evaluation, and by the direct and mean-value forms
        self.plain_record = self.full_record = (0, 0)
        self.thorough = False  # True: no cost-saving skips of forms (reprove's second pass on a failing box)

    def _basis(self, q, derivatives=False):
        Y, dY = self.arm.basis(q, derivatives)
        return [Y[k] for k in self.kept], [[row[k] for k in self.kept] for row in dY]

    def _second(self, q):
        """∂²Y_k/∂q_u∂q_v over q (balls), d2Y[u][v][k], for the kept parameters."""
        return [[[row[k] for k in self.kept] for row in rows] for rows in self.arm.basis(q, second=True)[2]]

    def _core(self, Y, dpi, G=None):
        """Mo, G = Mo⁻¹, M⁻¹, ΔG·Mo, ΔG from Y_k (balls) and δπ (balls), through E = Mo⁻¹δM = Σ_k δπ_k A_k.

        A_k = G Y_k: E keeps δM's dependence on each δπ_k as one matrix times one ball, so the set of E is far
        smaller than Mo⁻¹ times the box of matrices δM (whose entries would vary independently, and M = Mo +
        δM would then contain singular matrices). M = Mo(I + E) and, with R = (I + E)⁻¹ and the identity
        R·E = E − R·E·E,

            ΔG·Mo = −R·E = −E + E·R·E,   ΔG = −R·E·G = −EG + E·R·EG,   M⁻¹ = G + ΔG,

        where EG = Σ_k δπ_k (A_k G) is exact in δπ (its enclosure is the linear sup Σ_k Δπ_k|A_k G| about the
        centre), tighter than E times G; only the second-order terms pay for the products of balls.

        Also returned, one order further: with R·E = E·R and (I + E)⁻¹ = I − E + E²R,

            ΔG·Mo = −E + E² − E·E²·R,   ΔG = −EG + E²·G − E·E²·R·G,

        where E² = Σ_k Σ_l δπ_k δπ_l A_k A_l is summed per pair k ≤ l before widening (:func:`_square`), so its
        cancellations in δπ are kept; the remainder is third order. Both forms enclose the same values.
        """
        n = self.n
        Mo = _sum(self.pi0, Y, n)
        G = _inv(Mo) if G is None else G  # a given G encloses Mo⁻¹ over the same q (a mean-value enclosure)
        A = [G * Yk for Yk in Y]
        E = _sum(dpi, A, n)
        EG = _sum(dpi, [Ak * G for Ak in A], n)
        R = _inv_near_identity(E, n)
        DGMo = E * R * E - E
        DG = E * R * EG - EG
        E2 = _square(dpi, A, n)
        E3R = E * E2 * R
        second = {"delta_G_M_o": E2 - E - E3R, "delta_G": E2 * G - EG - E3R * G}
        return Mo, G, G + DG, DGMo, DG, second

    def loewner(self, Y, dpi, G=None) -> dict[str, list[list[arb]]] | None:
        """Uppers of the four matrices over the parameter box ``dpi`` (balls) at Y_k = ``Y`` (at q or over a q
        ball) by the Loewner forms (:func:`verify.checkloewner.loewner_uppers`), or None where δ < 1 is not
        proved. ``G`` encloses Mo⁻¹ (computed when not given)."""
        n = self.n
        c = [float(b.mid()) for b in dpi]
        r = [_float_up(b - ck) for b, ck in zip(dpi, c, strict=True)]
        Mo = _sum(self.pi0, Y, n)
        centred = all(ck == 0 for ck in c)
        try:
            G = _inv(Mo) if G is None else G
            Mc = Mo if centred else _sum([arb(p) + arb(ck) for p, ck in zip(self.pi0, c, strict=True)], Y, n)
            Gc = G if centred else _inv(Mc)
        except ZeroDivisionError:
            return None
        up = loewner_uppers(Y, r, Mc, Gc, Mo, G, centred)
        if up is None:
            return None
        absMo = _abs_mat(Mo, n)
        up["abs_delta_G_abs_M_o"] = [[sum((up["delta_G"][i][k] * absMo[k][j] for k in range(n)), arb(0)).abs_upper()
                                      for j in range(n)] for i in range(n)]
        return up

    def point_uppers(self, q, dpi, Y=None, targets=None, entries=None) -> dict[str, list[list[arb]]] | None:
        """Uppers of the four matrices at q over the parameter box ``dpi``: the Loewner forms (:meth:`loewner`)
        and the ball evaluation through E (:meth:`point`), entrywise the smaller; None when neither is proved.

        Where both are proved the Loewner forms are almost always the tighter (arm3: on every sampled box), so
        with ``targets`` the E-form is evaluated only when the Loewner forms leave some entry (of ``entries``)
        above its target (taking both everywhere cost 20 % more time on arm3). Near a zero or an exactly
        attained entry the E-form can be the tighter (a 2-link arm: 1/9 exactly where the Loewner form's
        Cauchy–Schwarz remainder leaves 0.1122)."""
        n = self.n
        Y = self._basis(q)[0] if Y is None else Y
        loew = self.loewner(Y, dpi)
        if loew is not None and targets is not None and not _failing(loew, targets, n, entries):
            return loew
        try:
            vals = self.point(q, dpi, Y)
        except ZeroDivisionError:
            return loew
        plain = _uppers_of(vals, n)
        return plain if loew is None else _merge(loew, plain, _abs_mat(vals["M_o"], n), n)

    def point(self, q, dpi, Y=None) -> dict[str, arb_mat]:
        """All four matrices and Mo at one point (or directly over balls) q_2..q_n, δπ (``Y``: the basis at q, when
        already evaluated)."""
        n = self.n
        Y = self._basis(q)[0] if Y is None else Y
        Mo, _, Minv, DGMo, DG, second = self._core(Y, dpi)
        absDG = arb_mat(_abs_mat(DG, n))
        absMo = arb_mat(_abs_mat(Mo, n))
        return {"M_o": Mo, "M_inv": Minv, "delta_G": DG, "delta_G_M_o": DGMo, "abs_delta_G_abs_M_o": absDG * absMo,
                "second": second}

    def uppers(self, qlo, qhi, plo, phi, targets=None, entries=None):
        """Upper bounds (exact arbs) of every |entry| over the box, and a split score per variable.

        Returns None when the box's M cannot be proved invertible. With ``targets`` {name: n×n floats}, the
        mean-value form is skipped when the direct evaluation already proves every entry (of ``entries``,
        default all) ≤ its target, and the parameters' split scores are 0 when the point term at the centre of
        q (:meth:`point_uppers`, over the whole parameter box) proves them.
        """
        n = self.n
        Q = [_ball(a, b) for a, b in zip(qlo, qhi, strict=True)]
        P = [_ball(a, b) for a, b in zip(plo, phi, strict=True)]
        plain = None
        tried, proved = self.plain_record
        # the plain ball evaluation first: cheap, and enough on most boxes of a short arm; where it keeps failing
        # (arm3: on every box of its partition) it is skipped, which only changes the cost (the plain form with
        # the mean-value G below is still tried)
        if targets is None or tried < 16 or 4 * proved >= tried or self.thorough:
            try:
                plain = _uppers_of(self.point(Q, P), n)
            except ZeroDivisionError:
                plain = None
            ok = plain is not None and targets is not None and not _failing(plain, targets, n, entries)
            self.plain_record = (tried + 1, proved + ok)
            if ok:
                return plain, None
        qc, pc = [b.mid() for b in Q], [b.mid() for b in P]
        dq = [b - c for b, c in zip(Q, qc, strict=True)]  # balls around 0 containing Q − q_c
        dp = [b - c for b, c in zip(P, pc, strict=True)]
        try:
            Yc, _ = self._basis(qc)
            Y, dY = self._basis(Q, derivatives=True)
            Mo_c = _sum(self.pi0, Yc, n)
            dMo = [_sum(self.pi0, dY[v], n) for v in range(len(Q))]
            # Mo(Q) ⊂ Mo(q_c) + Σ_v ∂Mo/∂q_v(Q)·(Q_v − q_c,v), inverted as a mean-value set (:func:`_inv_mv`)
            G = _inv_mv(Mo_c, list(zip(dMo, dq, strict=True)))
        except ZeroDivisionError:
            return None if plain is None else (plain, None)
        Mo = _sum(self.pi0, Y, n)
        absMo = _abs_mat(Mo, n)
        up = plain
        # the sandwich in q about the point term at q_c first: on the arm3 example it is what proves most boxes,
        # and then the direct and mean-value forms below are not needed
        pt = self.point_uppers(qc, P, Yc, targets, entries)
        sand = None
        if pt is not None:
            # ∂A_k/∂q bounded about q_c (the plain product G(Q)·(…) loses up to cond(Mo)² on a box)
            dYc = self._basis(qc, derivatives=True)[1]
            try:
                x = _derivative_bound(Yc, dYc, self._second(Q), G, Y, dMo, dq, self.pi0, n, dY=dY)
            except ZeroDivisionError:
                x = None
            sand = _sandwich(pt, G, Y, dY, dMo, dq, P, n, derivative=x)
        if sand is not None:
            sand = {name: [[M[i, j] for j in range(n)] for i in range(n)] for name, M in sand.items()}
            sand["abs_delta_G_abs_M_o"] = _times_abs(sand["delta_G"], absMo, n)
            up = _merge(up, sand, absMo, n)
            if targets is not None and not _failing(up, targets, n, entries):
                return up, None
        # the entries still failing here decide where to split: only q when the point term proves them with room
        # to spare (a quarter of what q costs: two halvings of q then suffice); a point term within a hair of the
        # target is its parameter-box slack, which splitting q never removes (arm3: depth 24 reached in q alone)
        failing = None if targets is None or up is None else _failing(up, targets, n, entries)
        q_only = pt is not None and targets is not None and not _failing(pt, targets, n, failing)
        if q_only and failing:
            q_only = all(pt[m][i][j] + (up[m][i][j] - pt[m][i][j]) * arb(0.25) <= arb(targets[m][i][j])
                         for m, i, j in failing)
            # below 1e-4 rad what is left is the point term's own slack at some q of the piece, not the spread in q
            q_only = q_only and max(float(b.rad()) for b in Q) > 1e-4
        tried, proved = self.full_record
        if not self.thorough and up is not None and q_only and tried >= 16 and 4 * proved < tried:
            # the direct and mean-value forms below keep failing where the sandwich does (arm3: on every box):
            # skipped, which only changes the cost; the box is split in q, its widest variable relative to π
            return up, [float(b.rad()) / np.pi for b in Q] + [0.0] * len(P)
        try:
            centre = self.point(qc, pc)
            pi_box = [arb(a) + b for a, b in zip(self.pi0, P, strict=True)]
            dMq = [_sum(pi_box, dY[v], n) for v in range(len(Q))]
            # M(Z) ⊂ M(z_c) + Σ_v ∂M/∂q_v(Z)·(Q_v − q_c,v) + Σ_k Y_k(q_c)·(Π_k − π_c,k) (M is linear in π)
            Minv = _inv_mv(centre["M_o"] + _sum(pc, Yc, n),
                           list(zip(dMq, dq, strict=True)) + list(zip(Yc, dp, strict=True)))
        except ZeroDivisionError:
            return None if up is None else (up, None)
        DGMo = -(Minv * _sum(P, Y, n))
        DG = DGMo * G
        direct = {"M_o": Mo, "M_inv": Minv, "delta_G": DG, "delta_G_M_o": DGMo,
                  "abs_delta_G_abs_M_o": arb_mat(_abs_mat(DG, n)) * arb_mat(absMo)}
        up = _merge(up, _uppers_of(direct, n), absMo, n)
        if plain is None:  # the plain evaluation again, with the mean-value enclosure of G over Q
            try:
                Mo_, _, Minv_, DGMo_, DG_, second_ = self._core(Y, P, G)
                up = _merge(up, _uppers_of({"M_o": Mo_, "M_inv": Minv_, "delta_G": DG_, "delta_G_M_o": DGMo_,
                                            "abs_delta_G_abs_M_o": arb_mat(_abs_mat(DG_, n)) * arb_mat(absMo),
                                            "second": second_}, n), absMo, n)
            except ZeroDivisionError:
                pass
        if targets is not None and not _failing(up, targets, n, entries):
            self.full_record = (tried + 1, proved + 1)
            return up, None
        dz = dq + dp
        # ∂/∂q_v: ∂M = Σ π_k ∂Y_k, ∂M⁻¹ = −M⁻¹ ∂M M⁻¹, ∂G = −G ∂Mo G, ΔG = M⁻¹ − G, ΔG·Mo
        # ∂/∂δπ_k: ∂M⁻¹ = ∂ΔG = −M⁻¹ Y_k M⁻¹, ∂(ΔG·Mo) = −M⁻¹ Y_k M⁻¹ Mo (Mo does not depend on δπ)
        derivs = {name: [] for name in (*SMOOTH, "M_o")}
        for v in range(len(Q)):
            Moq, Mq = dMo[v], dMq[v]
            dMinv = -(Minv * Mq * Minv)
            dDG = dMinv + G * Moq * G
            derivs["M_inv"].append(dMinv)
            derivs["delta_G"].append(dDG)
            derivs["delta_G_M_o"].append(dDG * Mo + DG * Moq)
            derivs["M_o"].append(Moq)
        for k in range(len(P)):
            T = -(Minv * Y[k] * Minv)
            derivs["M_inv"].append(T)
            derivs["delta_G"].append(T)
            derivs["delta_G_M_o"].append(T * Mo)
        mv = {}
        for name in (*SMOOTH, "M_o"):
            A = centre[name]
            for D, h in zip(derivs[name], dz, strict=False):
                A = A + D * h
            mv[name] = A
        absDG = [[_min(_upper(mv["delta_G"][i, j]), _upper(direct["delta_G"][i, j]))
                  for j in range(n)] for i in range(n)]
        absMo = [[_min(_upper(mv["M_o"][i, j]), _upper(direct["M_o"][i, j]))
                  for j in range(n)] for i in range(n)]
        out = {}
        for name in SMOOTH:
            out[name] = [[_min(_upper(mv[name][i, j]), up[name][i][j])
                          for j in range(n)] for i in range(n)]
        prod = [[sum((absDG[i][k] * absMo[k][j] for k in range(n)), arb(0)).abs_upper() for j in range(n)]
                for i in range(n)]
        out["abs_delta_G_abs_M_o"] = [[_min(prod[i][j], up["abs_delta_G_abs_M_o"][i][j])
                                       for j in range(n)] for i in range(n)]
        # split score of each variable: its share of the mean-value widths of the smooth entries
        score = []
        for v, h in enumerate(dz):
            s = 0.0
            for name in SMOOTH:
                D = derivs[name][v] * h
                s += sum(float(_upper(D[i, j])) for i in range(n) for j in range(n))
            score.append(s)
        if targets is not None:
            self.full_record = (tried + 1, proved + (not _failing(out, targets, n, entries)))
        if q_only:
            # the point term at q_c already proves every entry over the whole parameter box (the Loewner forms
            # need no parameter splitting): what is left is the spread in q, which splitting q shrinks. On the
            # arm3 example this takes the bisected boxes from ~19 enclosures each to ~3.
            score[len(Q):] = [0.0] * len(P)
        return out, score


def _inv(M: arb_mat) -> arb_mat:
    """An enclosure of M⁻¹ for every matrix M in the balls (ZeroDivisionError when not all are proved invertible).

    Preconditioned: with a point matrix A ≈ mid(M)⁻¹, M⁻¹ = (A·M)⁻¹·A for every M, and A·M is a ball around
    I that elimination inverts far more tightly (and for far wider balls) than M itself.
    """
    A = M.mid().inv().mid()
    return (A * M).inv() * A


def _inv_mv(A: arb_mat, parts) -> arb_mat:
    """An enclosure of M⁻¹ for every M in the mean-value set A + Σ_t D_t·h_t (balls D_t, h_t; h_t around 0).

    With a point C ≈ mid(A)⁻¹, C·M = C·A + Σ_t (C·D_t)·h_t: multiplying C into each D_t *before* widening by
    h_t keeps the cancellation in C·D_t that the ball hull of A + Σ D_t h_t loses (a factor up to the condition
    number of M; near a stretched-out arm that makes the hull contain singular matrices). Then
    M⁻¹ = (C·M)⁻¹·C with C·M a ball around I (:func:`_inv_near_identity`).
    """
    n = A.nrows()
    C = A.mid().inv().mid()
    K = C * A
    for D, h in parts:
        K = K + (C * D) * h
    return _inv_near_identity(K - _identity(n), n) * C


def _float_up(x: arb) -> float:
    """A float ≥ the upper end of |x|."""
    u = x.abs_upper()
    f = float(u)
    return f if arb(f) >= u else math.nextafter(f, math.inf)


def _floats_up(M: arb_mat, n: int) -> np.ndarray:
    """Floats ≥ |M| entrywise (n × n): the data of a float candidate, which only the test in arb decides."""
    return np.array([[_float_up(M[i, j]) for j in range(n)] for i in range(n)])


def _inv_near_identity(E: arb_mat, n: int) -> arb_mat:
    """An enclosure of (I + E)⁻¹ for every E in the balls.

    Elimination on I + E first; where it fails (wide balls, ρ(|E|) near 1), the Neumann bound: with
    Ē ≥ |E| entrywise and I − Ē a nonsingular M-matrix (exact test), ρ(E) ≤ ρ(Ē) < 1 and
    |(I + E)⁻¹ − I| = |Σ_{m≥1} (−E)^m| ≤ Σ_{m≥1} Ē^m = (I − Ē)⁻¹ − I, so (I + E)⁻¹ ∈ I ± ((I − Ē)⁻¹ − I).
    """
    try:
        return _inv(_identity(n) + E)
    except ZeroDivisionError:
        pass
    Ebar = [[_float_up(E[i, j]) for j in range(n)] for i in range(n)]
    A = shifted_identity_minus(Ebar)
    if not m_matrix_test(A)[0]:
        raise ZeroDivisionError("rho(|E|) < 1 not proved")
    N = exact_inverse(A)
    return arb_mat([[arb(int(i == j), _float_up(arb(N[i][j].numerator) / N[i][j].denominator - int(i == j)))
                     for j in range(n)] for i in range(n)])


def _identity(n: int) -> arb_mat:
    return arb_mat([[int(i == j) for j in range(n)] for i in range(n)])


def _sum(coef, mats, n: int) -> arb_mat:
    out = arb_mat(n, n)
    for c, A in zip(coef, mats, strict=True):
        out = out + A * arb(c)
    return out


def _times_abs(U, absMo, n: int) -> list[list[arb]]:
    """Uppers of U·|Mo| for U ≥ 0 (uppers of |ΔG|): a bound of |ΔG|·|Mo|."""
    return [[sum((U[i][k] * absMo[k][j] for k in range(n)), arb(0)).abs_upper() for j in range(n)]
            for i in range(n)]


def _merge(a, b, absMo, n: int):
    """The entrywise smaller of two sets of uppers of the four matrices (either may be None), with |ΔG|·|Mo|
    also bounded through the smaller |ΔG|."""
    if a is None or b is None:
        return b if a is None else a
    up = {name: [[_min(x, y) for x, y in zip(ra, rb, strict=True)] for ra, rb in zip(a[name], b[name], strict=True)]
          for name in MATRIX_BOUNDS}
    up["abs_delta_G_abs_M_o"] = [[_min(x, y) for x, y in zip(ra, rb, strict=True)] for ra, rb in
                                 zip(up["abs_delta_G_abs_M_o"], _times_abs(up["delta_G"], absMo, n), strict=True)]
    return up


def _upper(x: arb) -> arb:
    return x.abs_upper() if x.is_finite() else arb("inf")


def _min(a: arb, b: arb) -> arb:
    return a if a <= b else b


def _uppers_of(vals: dict[str, arb_mat], n: int) -> dict[str, list[list[arb]]]:
    """|entry| uppers of the four matrices; with ``vals["second"]`` (:meth:`BoxEvaluator._core`), the smaller of
    the two forms (and |ΔG|·|Mo| from the smaller |ΔG|)."""
    up = {name: [[_upper(vals[name][i, j]) for j in range(n)] for i in range(n)] for name in MATRIX_BOUNDS}
    second = vals.get("second")
    if second is not None:
        for name, M in second.items():
            up[name] = [[_min(up[name][i][j], _upper(M[i, j])) for j in range(n)] for i in range(n)]
        absMo = _abs_mat(vals["M_o"], n)
        prod = [[sum((up["delta_G"][i][k] * absMo[k][j] for k in range(n)), arb(0)).abs_upper()
                 for j in range(n)] for i in range(n)]
        up["abs_delta_G_abs_M_o"] = [[_min(a, b) for a, b in zip(ra, rb, strict=True)]
                                     for ra, rb in zip(up["abs_delta_G_abs_M_o"], prod, strict=True)]
    return up


def _square(dpi, A, n: int) -> arb_mat:
    """E² for E = Σ_k δπ_k A_k: Σ_k δπ_k² A_k² + Σ_{k<l} δπ_k δπ_l (A_k A_l + A_l A_k), each pair summed first."""
    out = arb_mat(n, n)
    for k in range(len(A)):
        out = out + (A[k] * A[k]) * (dpi[k] * dpi[k])  # not dpi ** 2: arb's power of a ball about 0 is nan
        for m in range(k + 1, len(A)):
            out = out + (A[k] * A[m] + A[m] * A[k]) * (dpi[k] * dpi[m])
    return out


def _upper_mat(M: arb_mat, n: int) -> arb_mat:
    """The exact matrix of upper ends of |M_ij| (inf where unbounded)."""
    return arb_mat([[_upper(M[i, j]) for j in range(n)] for i in range(n)])


def _intersect(a: arb_mat, b: arb_mat, n: int) -> arb_mat:
    """Entrywise intersection of two enclosures of the same matrix (both hold it, so it is never empty)."""
    return arb_mat([[a[i, j].intersection(b[i, j]) for j in range(n)] for i in range(n)])


def _derivative_bound(Yc, dYc, d2Y, G, Y, dMo, dq, pi0, n: int, dY=None):
    """Uppers x[v][k] ≥ |∂A_k/∂q_v| over Q (A_k = Mo⁻¹Y_k), or None, by a preconditioned mean-value form.

    With a point C ≈ Mo(q_c)⁻¹ and R(q) = I − C·Mo(q), Mo·∂_vA_k = ∂_vY_k − ∂_vMo·A_k gives
    ∂_vA_k = C(∂_vY_k − ∂_vMo·A_k) + R·∂_vA_k at every q of Q, and the first term lies in its value at q_c
    plus Σ_u (C·∂²_uvY_k − (C·∂²_uvMo)·A_k − (C·∂_vMo)·∂_uA_k)(Q)·(Q_u − q_c,u) (mean-value theorem). In absolute
    values: x ≤ b + K x with b_vk = |C(∂_vY_k − ∂_vMo·A_k)(q_c)| + Σ_u h_u|C·∂²_uvY_k − (C·∂²_uvMo)·A_k|(Q) and
    (K x)_vk = |R|x_vk + Σ_u h_u|C·∂_vMo|x_uk, K ≥ 0. A candidate y > 0 (floats, :func:`_candidate`) with b + K y < y,
    checked in arb, gives ρ(K) < 1 (Collatz–Wielandt), so ρ(|R|) < 1, Mo is nonsingular on Q and x is finite, and
    then (I − K)x ≤ b gives x ≤ (I − K)⁻¹b ≤ y: x ≤ b + K y. ``G`` encloses Mo⁻¹ over Q, ``Y``, ``dMo``, ``d2Y``
    over Q; ``Yc``, ``dYc`` at q_c; ``dq`` balls around 0 containing Q − q_c. With ``dY`` (∂Y_k/∂q_v over Q),
    A_k over Q is narrowed by two Krawczyk steps A_k ∈ C·Y_k(Q) + R·A_k about q_c, with C·Y_k(Q) ⊂ C·Y_k(q_c) +
    Σ_v (C·∂_vY_k)(Q)·(Q_v − q_c,v) (C multiplied in before widening), intersected with G·Y_k: the product G·Y_k
    alone made the bound 1.9× (entrywise up to 15×) the producer's on boxes of a 4-link arm.
    """
    d, p = len(dq), len(Y)
    Mo_c = _sum(pi0, Yc, n)
    C = Mo_c.mid().inv().mid()
    Gc = _inv(Mo_c)
    h = [b.abs_upper() for b in dq]
    R = _identity(n) - C * Mo_c
    for v in range(d):
        R = R - (C * dMo[v]) * dq[v]
    A = [G * Yk for Yk in Y]
    if dY is not None:
        for k in range(p):
            CY = C * Yc[k]
            for v in range(d):
                CY = CY + (C * dY[v][k]) * dq[v]
            for _ in range(2):
                A[k] = _intersect(CY + R * A[k], A[k], n)
    Ac = [Gc * Yk for Yk in Yc]
    b = [[None] * p for _ in range(d)]
    for v in range(d):
        CdMoc = C * _sum(pi0, dYc[v], n)
        Cd2Mo = [C * _sum(pi0, d2Y[u][v], n) for u in range(d)]
        for k in range(p):
            t = _upper_mat(C * dYc[v][k] - CdMoc * Ac[k], n)
            for u in range(d):
                t = t + _upper_mat(C * d2Y[u][v][k] - Cd2Mo[u] * A[k], n) * h[u]
            b[v][k] = _upper_mat(t, n)
    Rbar = _upper_mat(R, n)
    K = [_upper_mat(C * dMo[v], n) for v in range(d)]
    bf = np.array([[_floats_up(b[v][k], n) for k in range(p)] for v in range(d)])  # (d, p, n, n)
    if not np.all(np.isfinite(bf)):
        return None
    Rf, Kf, hf = _floats_up(Rbar, n), np.array([_floats_up(Kv, n) for Kv in K]), np.array([float(x) for x in h])
    cand = _candidate(bf, Rf, Kf, hf)
    if cand is None:
        return None
    Y_ = [[arb_mat(cand[v, k].tolist()) for k in range(p)] for v in range(d)]
    out = [[None] * p for _ in range(d)]
    for v in range(d):
        for k in range(p):
            s = b[v][k] + Rbar * Y_[v][k]
            for u in range(d):
                s = s + K[v] * Y_[u][k] * h[u]
            s = _upper_mat(s, n)
            if not all(s[i, j] < Y_[v][k][i, j] for i in range(n) for j in range(n)):
                return None
            out[v][k] = s
    return out


def _candidate(bf, Rf, Kf, hf):
    """A float y > 0 with b + K y < y by a margin, for :func:`_derivative_bound` (the test in arb decides).

    K maps the d derivatives of each column alike: on (x_1, ..., x_d)[:, column] it is the dn × dn matrix with
    blocks δ_vu|R| + h_u|C·∂_vMo|. y = (I − K)⁻¹(b(1 + ε) + δ·1) with ε = 2⁻³⁰ and δ = 2⁻²⁰·max b + 2⁻¹⁰⁰⁰ has
    y − (b + Ky) = εb + δ·1 > 0 in every entry, also where b is exactly 0 and (Ky) is not (a structurally zero
    ∂Y_k), where y·(1 + ε) alone leaves no margin: on a 4-link arm that failed the test on most boxes (each then
    bisected 7 to 131 times). The solve is only a candidate; singular or not finite gives None.
    """
    d, p, n, _ = bf.shape
    K = (np.einsum("vu,ij->viuj", np.eye(d), Rf) + Kf[:, :, None, :] * hf[None, None, :, None]).reshape(d * n, d * n)
    rhs = np.moveaxis(bf, 1, 2).reshape(d * n, p * n) * (1 + 2.0**-30) + (2.0**-20 * float(np.max(bf)) + 2.0**-1000)
    with np.errstate(all="ignore"):
        try:
            y = np.linalg.solve(np.eye(d * n) - K, rhs)
        except np.linalg.LinAlgError:
            return None
    if not (np.all(np.isfinite(y)) and np.all(y > 0)):
        return None
    return np.moveaxis(y.reshape(d, n, p, n), 2, 1)


def _quadratic_fixed_point(P, D, h, steps: int = 4000):
    """Floats U ≥ 0 with U ≈ P̃ + Σ_v h_v (I + U) D_v (I + U), P̃ = P(1 + 2⁻³⁰) + 2⁻²⁰·max P + 2⁻¹⁰⁰⁰: the
    iteration from P̃ (increasing, as the map is monotone), stopped once it moves by less than 2⁻⁴⁸ relative;
    None when it diverges or does not settle within ``steps``. A candidate only (see :func:`_sandwich`)."""
    n = P.shape[0]
    I = np.eye(n)
    Pt = P * (1 + 2.0**-30) + (2.0**-20 * float(np.max(P)) + 2.0**-1000)
    U = Pt
    with np.errstate(all="ignore"):
        for _ in range(steps):
            IU = I + U
            V = Pt + np.einsum("v,ij,vjk,kl->il", h, IU, D, IU)
            if not np.all(np.isfinite(V)):
                return None
            if np.max(V - U) <= 2.0**-48 * np.max(V):
                return V
            U = V
    return None


def _sandwich(P, G, Y, dY, dMo, dq, dpi, n: int, derivative=None):
    """Uppers of |ΔG·Mo|, |ΔG|, |M⁻¹| over a box Q × Π' by the mean-value theorem in q through E = Mo⁻¹δM.

    F = M⁻¹δM = (I + E)⁻¹E has ∂F/∂q_v = (I − F)(∂E/∂q_v)(I − F) with ∂E/∂q_v = Σ_k δπ_k G(∂Y_k/∂q_v −
    ∂Mo/∂q_v·A_k), A_k = G·Y_k, G = Mo⁻¹ over Q: so |∂F/∂q_v| ≤ (I + F*)D_v(I + F*) with
    D_v = Σ_k |δπ_k|·|∂A_k/∂q_v| — no difference of two large terms, as ∂(ΔG·Mo) has. With P ≥ |F| at q_c over
    Π' and h_v ≥ |q_v − q_c,v|, φ(U) = P + Σ_v h_v (I + U)D_v(I + U) satisfies F* ≤ φ(F*), and if φ(U) < U
    for a finite U ≥ 0 then F* ≤ φ(U): on the box shrunk about q_c by t ∈ [0, 1] the sup f(t) of |F| starts at
    f(0) ≤ P < U, is continuous while M is nonsingular (and |F| = |I − (I + E)⁻¹| grows without bound where M
    becomes singular), and cannot reach U first since then f(t) ≤ φ(U) < U. Then ΔG = −F·G gives
    |ΔG| ≤ F*·|G| and ≤ |ΔG(q_c)| + Σ_v h_v ((I + F*)D_v(I + F*)|G| + F*|G ∂Mo/∂q_v G|), and |M⁻¹| ≤ |G| + |ΔG|.

    ``P`` are the uppers at (q_c, Π') (:func:`_uppers_of`); ``G`` encloses Mo⁻¹ over Q; ``Y``, ``dY``, ``dMo``
    over Q; ``dq`` balls around 0 containing Q − q_c; ``dpi`` the parameter box; ``derivative`` (optional)
    uppers of |∂A_k/∂q_v| over Q (:func:`_derivative_bound`), the smaller is used. None when φ(U) < U fails.
    """
    d = len(dq)
    I = _identity(n)
    A = [G * Yk for Yk in Y]
    w = [b.abs_upper() for b in dpi]
    h = [b.abs_upper() for b in dq]
    D = []
    for v in range(d):
        Dv = arb_mat(n, n)
        for k in range(len(Y)):
            Xk = _upper_mat(G * (dY[v][k] - dMo[v] * A[k]), n)
            if derivative is not None:
                Xk = arb_mat([[_min(Xk[i, j], derivative[v][k][i, j]) for j in range(n)] for i in range(n)])
            Dv = Dv + Xk * w[k]
        D.append(_upper_mat(Dv, n))
    Pm = arb_mat(P["delta_G_M_o"])

    def phi(U):
        IU = I + U
        out = Pm
        for v in range(d):
            out = out + IU * D[v] * IU * h[v]
        return _upper_mat(out, n)

    def finite(U):
        return all(U[i, j].is_finite() for i in range(n) for j in range(n))

    # The candidate: the fixed point of φ with P raised by 2⁻³⁰·P + 2⁻²⁰·max P + 2⁻¹⁰⁰⁰, which exceeds φ there in
    # every entry (U·(1 + ε) at φ's own fixed point has no margin where P is 0 and the rest is not). Found in
    # floats (:func:`_quadratic_fixed_point`: the iteration contracts by 0.85 per step on some 4-link boxes, so 40
    # steps fell short); only the test φ(cand) < cand, in arb, proves.
    U = _quadratic_fixed_point(_floats_up(Pm, n), np.array([_floats_up(Dv, n) for Dv in D]),
                               np.array([float(x) for x in h]))
    if U is None:
        return None
    cand = arb_mat(U.tolist())
    F = phi(cand)
    if not (finite(F) and all(F[i, j] < cand[i, j] for i in range(n) for j in range(n))):
        return None
    aG = _upper_mat(G, n)
    IF = I + F
    mv = arb_mat(P["delta_G"])
    for v in range(d):
        mv = mv + (IF * D[v] * IF * aG + F * _upper_mat(G * dMo[v] * G, n)) * h[v]
    dG = _upper_mat(F * aG, n)
    mv = _upper_mat(mv, n)
    dG = arb_mat([[_min(dG[i, j], mv[i, j]) for j in range(n)] for i in range(n)])
    return {"delta_G_M_o": F, "delta_G": dG, "M_inv": _upper_mat(aG + dG, n)}


def _failing(up, targets, n: int, entries=None) -> list[tuple[str, int, int]]:
    """The entries (of ``entries``, default all of the matrices in ``targets``) whose upper is not proved ≤ the
    target."""
    if entries is None:
        entries = [(name, i, j) for name in MATRIX_BOUNDS if name in targets for i in range(n) for j in range(n)]
    return [(name, i, j) for name, i, j in entries if not up[name][i][j] <= arb(targets[name][i][j])]


# --------------------------------------------------------------------------------------------------------------
# coverage
# --------------------------------------------------------------------------------------------------------------
def covers(lo: np.ndarray, hi: np.ndarray, root_lo: np.ndarray, root_hi: np.ndarray) -> tuple[bool, str]:
    """Exactly decide that the boxes [lo_b, hi_b] (B, D) cover the region [root_lo, root_hi], as a binary
    partition: (True, "") when proved, else (False, where it fails).

    The engine only ever replaces a box by its two halves, so its boxes form a binary space partition: some
    plane x_d = s has every box on one side (hi_d ≤ s or lo_d ≥ s). Recursively, a region is covered when such
    a plane splits it with the left boxes covering the left part and the right ones the right part, or when it
    is one box that contains it. Success proves coverage (float comparisons are exact; boxes may overlap or
    stick out of the region, which soundness allows; a cover that is not a binary partition, e.g. boxes that
    straddle every plane, is not recognised: False, conservatively). A plane is found by sorting the boxes by
    lo_d and taking the first s = lo_d where every box before it ends at or below s: O(B log B) per level.
    Cheaper and as exact as a volume sum with pairwise disjointness, which costs O(B²) pairs (2·10⁸ at 20000
    boxes) and would reject the overlaps that soundness allows.
    """
    stack = [(np.arange(lo.shape[0]), root_lo.copy(), root_hi.copy())]
    lo_rows, hi_rows = lo.tolist(), hi.tolist()
    while stack:
        idx, rlo, rhi = stack.pop()
        if idx.size == 0:
            return False, f"no box covers the region {list(zip(rlo.tolist(), rhi.tolist()))}"
        if idx.size == 1:  # a leaf (most nodes): plain comparisons, no array calls
            b = int(idx[0])
            if all(a <= r for a, r in zip(lo_rows[b], rlo.tolist())) and all(
                    h >= r for h, r in zip(hi_rows[b], rhi.tolist())):
                continue
            return False, f"box {b} does not reach the edges of the region {list(zip(rlo.tolist(), rhi.tolist()))}"
        if np.any(lo[idx].min(axis=0) > rlo) or np.any(hi[idx].max(axis=0) < rhi):
            return False, f"the boxes do not reach the edges of the region {list(zip(rlo.tolist(), rhi.tolist()))}"
        if np.any(np.all(lo[idx] <= rlo, axis=1) & np.all(hi[idx] >= rhi, axis=1)):
            continue  # one box contains the region (the others are redundant there)
        found = False
        for d in range(lo.shape[1]):
            order = idx[np.argsort(lo[idx, d], kind="stable")]
            l_s, h_s = lo[order, d], hi[order, d]
            prefix = np.maximum.accumulate(h_s)
            # t: first index of a run of equal lo; everything before ends at or below s = lo[t]
            t = np.flatnonzero((l_s[1:] > l_s[:-1]) & (prefix[:-1] <= l_s[1:]) & (l_s[1:] > rlo[d])
                               & (l_s[1:] < rhi[d]))
            if t.size:
                t0 = int(t[0]) + 1
                s = l_s[t0]
                left_hi, right_lo = rhi.copy(), rlo.copy()
                left_hi[d], right_lo[d] = s, s
                stack.append((order[:t0], rlo, left_hi))
                stack.append((order[t0:], right_lo, rhi))
                found = True
                break
        if not found:
            return False, (f"{idx.size} boxes in the region {list(zip(rlo.tolist(), rhi.tolist()))} admit no "
                           "splitting plane: not a binary partition of it")
    return True, ""


# --------------------------------------------------------------------------------------------------------------
# the re-proof
# --------------------------------------------------------------------------------------------------------------
def _centre(lo: list[float], hi: list[float]) -> list[float]:
    return [a + 0.5 * (b - a) for a, b in zip(lo, hi, strict=True)]


def reprove(ev: BoxEvaluator, boxes: list[tuple], targets: dict, inside=None, max_depth: int = MAX_DEPTH,
            box_budget: int = BOX_BUDGET) -> dict:
    """Prove every entry's upper ``targets[name][i][j]`` on every box: ``boxes`` = [(index, (qlo, qhi, plo,
    phi))], in the order to try them; ``targets`` holds some or all of the four matrices (only those are proved).

    An entry that fails on a piece is first tried for a refutation: at the piece's centre z (when
    ``inside(z)``, the real box) the value is evaluated in arb and, if it provably exceeds the target, the
    bound is refuted with z as the witness. Otherwise the checker bisects the piece (the variable with the
    largest mean-value width) up to ``max_depth`` and ``box_budget`` pieces per partition box; an entry still
    failing then is not re-proved. Either way the entry is dropped from the later boxes (it has failed).

    Returns ``unproved`` {(name, i, j): box index}, ``refuted`` {(name, i, j): (box index, z)},
    ``evaluations`` (enclosures computed, own pieces included), ``bisected`` (partition boxes the checker
    split), ``seconds``.
    """
    t0 = time.perf_counter()
    n = ev.n
    # only the matrices given are targets (the margin's re-proof: the formulation's matrix alone)
    open_ = {(m, i, j) for m in MATRIX_BOUNDS if m in targets for i in range(n) for j in range(n)}
    unproved: dict[tuple[str, int, int], int] = {}
    refuted: dict[tuple[str, int, int], tuple[int, list[float]]] = {}
    evaluations = bisected = 0
    for b, box in boxes:
        if not open_:
            break
        split, retry = False, set()
        # first with the evaluator's cost-saving skips; entries that still fail get one thorough pass on this box
        # (every form, no skip: a skip learnt on other boxes left arm3 margin entries unproved near their limit)
        for thorough in (False, True):
            if thorough and not retry:
                break
            ev.thorough = thorough
            stack = [(box, sorted(retry) if thorough else None, 0)]
            used, retry = 0, set()
            while stack:
                # entries: those still failing on the parent piece (the others are proved on all of it)
                (qlo, qhi, plo, phi), entries, depth = stack.pop()
                live = sorted(open_) if entries is None else [e for e in entries if e in open_]
                if not live:
                    continue
                res = ev.uppers(qlo, qhi, plo, phi, targets, live)
                used += 1
                if res is None:
                    failed, score = live, None
                else:
                    up, score = res
                    failed = _failing(up, targets, n, live)
                if not failed:
                    continue
                z = _centre([*qlo, *plo], [*qhi, *phi])
                if inside is not None and inside(z):
                    d = len(qlo)
                    try:
                        vals = ev.point([arb(v) for v in z[:d]], [arb(v) for v in z[d:]])
                    except ZeroDivisionError:
                        vals = None
                    for e in failed if vals is not None else ():
                        name, i, j = e
                        if abs(vals[name][i, j]) > arb(targets[name][i][j]):
                            refuted[e] = (b, z)
                            open_.discard(e)
                    failed = [e for e in failed if e in open_]
                    if not failed:
                        continue
                lo_all, hi_all = [*qlo, *plo], [*qhi, *phi]
                if score is None or not any(s > 0 for s in score):
                    score = [(h - a) / np.pi for a, h in zip(qlo, qhi, strict=True)] + [0.0] * len(plo)
                v = int(np.argmax(score))
                cut = lo_all[v] + 0.5 * (hi_all[v] - lo_all[v])
                # no float strictly inside (cannot split further), or the bisection's bounds are reached
                if depth >= max_depth or used + 2 > box_budget or not lo_all[v] < cut < hi_all[v]:
                    for e in failed:
                        if thorough:
                            unproved[e] = b
                            open_.discard(e)
                        else:
                            retry.add(e)
                    continue
                split = True
                a_hi, b_lo = list(hi_all), list(lo_all)
                a_hi[v], b_lo[v] = cut, cut
                d = len(qlo)
                stack.append(((lo_all[:d], a_hi[:d], lo_all[d:], a_hi[d:]), failed, depth + 1))
                stack.append(((b_lo[:d], hi_all[:d], b_lo[d:], hi_all[d:]), failed, depth + 1))
            evaluations += used
        ev.thorough = False
        bisected += split
    return {"unproved": unproved, "refuted": refuted, "evaluations": evaluations, "bisected": bisected,
            "seconds": time.perf_counter() - t0}


# --------------------------------------------------------------------------------------------------------------
# the certificate
# --------------------------------------------------------------------------------------------------------------
def _order(doc, q, pi, box_upper, targets) -> np.ndarray:
    """The order in which to re-prove the boxes: first those holding a witness, then by the largest ratio of
    a stored box upper to the certificate's; where a bound is wrong this is where it fails, and the entry is
    then dropped early. Only the order: every box is still proved."""
    lo = np.concatenate([q[..., 0], pi[..., 0]], axis=1)
    hi = np.concatenate([q[..., 1], pi[..., 1]], axis=1)
    prio = np.zeros(q.shape[0])
    for name in (m for m in MATRIX_BOUNDS if m in targets):
        t = np.asarray(targets[name], dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(t > 0, box_upper[name] / np.where(t > 0, t, 1.0), 0.0)
        prio = np.maximum(prio, np.nan_to_num(ratio.reshape(ratio.shape[0], -1).max(axis=1), nan=0.0))
        for row in doc["bounds"][name]["witness"]:
            for w in row:
                w = np.asarray(w, dtype=float)
                if w.shape == (lo.shape[1],):
                    prio[np.all((lo <= w) & (w <= hi), axis=1)] = np.inf
    return np.argsort(-prio, kind="stable")


def _real_box(doc, arm: ChainArm, r: _Report):
    """(q ranges, kept parameter indices, real half-widths c_k·π_k) after checking the stored box encloses them."""
    spec, box = doc["spec"], doc["box"]
    unc = spec["uncertainty"]
    n = arm.n
    q_spec = [unc["q2"]] if "q2" in unc else unc["q"]
    r.require(len(q_spec) == n - 1 and box["q"] == [list(map(float, v)) for v in q_spec],
              f"box.q = {box['q']} is not the spec's q ranges {q_spec}")
    rel = [*unc["mass"], *unc.get("inertia", [0.0] * n), unc.get("payload", 0.0)]
    par = box["parameters"]
    # the parameters that can contribute: a zero nominal has a zero radius (c·0) and adds nothing
    kept = [k for k in range(2 * n + 1) if arm.nominal[k] != 0 or Fraction(rel[k]) * Fraction(arm.nominal[k]) != 0]
    names = [arm.names[k] for k in kept]
    r.require(par["names"] == names, f"box.parameters.names = {par['names']} is not the uncertain or nonzero "
                                     f"parameters {names}")
    r.require(len(par["nominal"]) == len(names) and len(par["radius"]) == len(names),
              "box.parameters: nominal and radius need one value per name")
    half = []
    for pos, k in enumerate(kept):
        h = Fraction(rel[k]) * Fraction(arm.nominal[k])
        half.append(h)
        if pos >= len(par["radius"]):
            continue
        nom, rad = par["nominal"][pos], Fraction(par["radius"][pos])
        r.require(nom == arm.nominal[k], f"box.parameters.nominal[{pos}] = {nom!r} is not the spec's "
                                         f"{arm.names[k]} = {arm.nominal[k]!r}")
        r.require(rad >= h and rad - h <= h * Fraction(1, 2**48),
                  f"box.parameters.radius[{pos}] = {par['radius'][pos]!r} is not c*{arm.names[k]} = {float(h)!r} "
                  "rounded outwards")
    return [tuple(map(Fraction, v)) for v in q_spec], kept, half


def _in_real_box(w, q_real, half) -> bool:
    if len(w) != len(q_real) + len(half):
        return False
    x = [Fraction(float(v)) for v in w]
    return (all(lo <= v <= hi for v, (lo, hi) in zip(x, q_real, strict=False))
            and all(-h <= v <= h for v, h in zip(x[len(q_real):], half, strict=True)))


def _check_bounds(doc, ev: BoxEvaluator, q_real, half, r: _Report) -> None:
    n, d = ev.n, len(q_real)
    for name in MATRIX_BOUNDS:
        b = doc["bounds"][name]
        shape_ok = all(len(b[key]) == n and all(len(row) == n for row in b[key])
                       for key in ("upper", "lower", "gap", "witness", "status"))
        if not r.require(shape_ok, f"bounds.{name}: expected {n}x{n} matrices"):
            continue
        for i in range(n):
            for j in range(n):
                where = f"bounds.{name}[{i}][{j}]"
                up, lo, w = b["upper"][i][j], b["lower"][i][j], b["witness"][i][j]
                r.require(0 <= lo <= up, f"{where}: need 0 <= lower <= upper, got {lo!r}, {up!r}")
                r.require(b["gap"][i][j] == up - lo, f"{where}: gap {b['gap'][i][j]!r} != upper - lower")
                if r.require(_in_real_box(w, q_real, half), f"{where}: witness {w} outside the box"):
                    ctx.prec = PRECISION_BITS
                    vals = ev.point([arb(float(v)) for v in w[:d]], [arb(float(v)) for v in w[d:]])
                    _value_check(r, where, up, lo, vals[name][i, j], b["status"][i][j])


def _partition(doc, n: int, p: int, r: _Report):
    """The stored boxes as float arrays (B, n−1) ×2, (B, p) ×2 and the box uppers, or None when malformed."""
    part = doc["proof"]["partition"]
    try:
        q = np.asarray(part["q"], dtype=float)
        pi = np.asarray(part["delta_pi"], dtype=float)
        upper = {name: np.asarray(part["upper"][name], dtype=float) for name in MATRIX_BOUNDS}
    except (ValueError, KeyError) as exc:
        r.require(False, f"proof.partition: malformed ({exc})")
        return None
    B = q.shape[0] if q.ndim == 3 else -1
    ok = (q.shape == (B, n - 1, 2) and pi.shape == (B, p, 2) and B > 0
          and all(u.shape == (B, n, n) for u in upper.values()))
    if not r.require(ok, f"proof.partition: expected q (B, {n - 1}, 2), delta_pi (B, {p}, 2), upper (B, {n}, {n})"):
        return None
    finite = np.all(np.isfinite(q)) and np.all(np.isfinite(pi)) and np.all(q[..., 0] <= q[..., 1]) \
        and np.all(pi[..., 0] <= pi[..., 1])
    if not r.require(bool(finite), "proof.partition: every box needs finite lo <= hi"):
        return None
    r.require(doc["proof"].get("boxes") == B, f"proof.boxes = {doc['proof'].get('boxes')!r} is not the "
                                              f"{B} boxes stored")
    return q, pi, upper


def _check_xi_gains(doc, r: _Report) -> dict:
    """ξ, τ, the gains and their consistency for the sound formulations; the holds of each M-matrix test."""
    xi, bounds, g = doc["xi"], doc["bounds"], doc["gains"]
    tau = g["tau"]
    _check_tau(doc, r)
    holds = {}
    for f in CHAIN_FORMULATIONS:
        e, where = xi[f], f"xi.{f}"
        B = e["B"]
        r.require(B == bounds[SOUND_BOUND[f]]["upper"], f"{where}.B is not bounds.{SOUND_BOUND[f]}.upper")
        holds[f], holds[f + ".tau"] = _check_xi_entry(r, where, e, B, tau)
    r.require(g["M_inv_upper"] == bounds["M_inv"]["upper"], "gains.M_inv_upper is not bounds.M_inv.upper")
    r.require(g["slope"] == doc["spec"]["controller"]["tanh_slope"], "gains.slope is not the spec's tanh_slope")
    decided_by = _decided_by(holds)
    r.require(g["decided_by"] == decided_by, f"gains.decided_by = {g['decided_by']!r}: the numbers decide "
                                             f"{decided_by!r}")
    chosen = doc["spec"]["controller"]["formulation"]
    expected = chosen if chosen is not None else decided_by
    r.require(g["default_formulation"] == expected, f"gains.default_formulation = {g['default_formulation']!r}: "
                                                    f"should be {expected!r} (the spec's choice, else decided_by)")
    _check_gain_entries(doc, holds, r, CHAIN_FORMULATIONS)
    return holds


def examine(doc, margin: bool = False) -> tuple[list[str], dict]:
    """(failures, what was re-proved) of a loaded chain certificate; with ``margin``, also each
    ``max_uncertainty.<f>.margin`` from its proof (:func:`_check_margins`, ``info["margin"]``)."""
    info: dict = {"boxes": 0, "evaluations": 0, "bisected": 0, "seconds": 0.0, "reproved": 0, "entries": 0}
    errors = schema_errors(doc)
    if errors:
        return errors, info
    ctx.prec = PRECISION_BITS
    r = _Report()
    r.require(doc["sha256"] == certificate_hash(doc), "sha256 does not match the content (edited by hand?)")
    r.require(doc["spec_sha256"] == _spec_hash(doc["spec"]), "spec_sha256 does not match the spec")
    arm = ChainArm.from_spec(doc["spec"])
    n = arm.n
    q_real, kept, half = _real_box(doc, arm, r)
    if r.failures:
        return r.failures, info
    ev = BoxEvaluator(arm, kept)
    _check_bounds(doc, ev, q_real, half, r)
    holds = _check_xi_gains(doc, r)
    expected = _expected_verdict(doc, holds)
    r.require(doc["verdict"] == expected, f"verdict {doc['verdict']!r} does not follow from the numbers "
                                          f"(expected {expected!r})")
    stored = _partition(doc, n, len(kept), r)
    if stored is None:
        return r.failures, info
    q, pi, box_upper = stored
    targets = {name: doc["bounds"][name]["upper"] for name in MATRIX_BOUNDS}
    for name in MATRIX_BOUNDS:
        over = np.argwhere(box_upper[name] > np.asarray(targets[name], dtype=float)[None])
        r.require(over.size == 0, f"proof.partition.upper.{name}: box {over[0][0] if over.size else ''} stores an "
                                  f"upper above the certificate's bounds.{name}.upper")
    # coverage of the real box: the stored root (box.q × ±radius) encloses it (checked above), so it suffices
    # that the partition covers the stored root
    radius = np.asarray(doc["box"]["parameters"]["radius"], dtype=float)
    root_lo, root_hi = _root(doc, radius, r)
    ok, why = covers(np.concatenate([q[..., 0], pi[..., 0]], axis=1), np.concatenate([q[..., 1], pi[..., 1]], axis=1),
                     root_lo, root_hi)
    r.require(ok, f"proof.partition does not cover the box: {why}")
    info["boxes"] = int(q.shape[0])
    if not ok:
        return r.failures, info
    order = _order(doc, q, pi, box_upper, targets)
    res = reprove(ev, _boxes(q, pi, order), targets, inside=lambda z: _in_real_box(z, q_real, half))
    failed = _report(r, res, lambda name, i, j: f"bounds.{name}[{i}][{j}]: upper {targets[name][i][j]!r}",
                     "(in proof.partition box {b}, evaluated in arb)", "on proof.partition box {b} (own enclosure "
                     f"above it after bisecting to depth {MAX_DEPTH} or {BOX_BUDGET} pieces)")
    info.update(evaluations=res["evaluations"], bisected=res["bisected"], seconds=round(res["seconds"], 3),
                entries=4 * n * n, reproved=4 * n * n - failed)
    if margin and not r.failures:
        info["margin"] = _check_margins(doc, ev, q, pi, box_upper, q_real, half, r)
    return r.failures, info


def _report(r: _Report, res: dict, what, refuted: str, unproved: str) -> int:
    """One failure line per entry that :func:`reprove` refuted or left unproved; the number of them.

    ``what(name, i, j)`` names the entry and its claimed upper; ``refuted`` and ``unproved`` end the line, with
    ``{b}`` for the partition box.
    """
    for (name, i, j), (b, z) in sorted(res["refuted"].items()):
        r.require(False, f"{what(name, i, j)} is exceeded at {z} {refuted.format(b=b)}: refuted")
    for (name, i, j), b in sorted(res["unproved"].items()):
        r.require(False, f"{what(name, i, j)} not re-proved {unproved.format(b=b)}")
    return len(res["unproved"]) + len(res["refuted"])


def _root(doc, radius: np.ndarray, r: _Report) -> tuple[np.ndarray, np.ndarray]:
    """The region the partition must cover: box.q × [−radius, radius] (q2 ≥ 0 only for a mirrored partition)."""
    qs = np.asarray(doc["box"]["q"], dtype=float)
    root_lo = np.concatenate([qs[:, 0], -radius])
    if doc["proof"]["partition"].get("mirror") is True:
        # Own model: ChainArm.basis builds every Y_k from cos(θ_k − θ_l), θ_k − θ_l a sum of q's, so Y_k(−q) =
        # Y_k(q) and all four matrices are even in q (for every δπ, so at every scale of the box); with
        # box.q = −box.q every q has its mirror image in q2 ≥ 0, and covering that half covers the box.
        r.require(bool(np.array_equal(qs[:, 0], -qs[:, 1])), f"proof.partition.mirror needs a symmetric box.q, "
                                                           f"got {doc['box']['q']}")
        root_lo[0] = 0.0
    return root_lo, np.concatenate([qs[:, 1], radius])


def _boxes(q: np.ndarray, pi: np.ndarray, order) -> list[tuple]:
    """The boxes in ``order`` as :func:`reprove` takes them."""
    return [(int(b), (q[b, :, 0].tolist(), q[b, :, 1].tolist(), pi[b, :, 0].tolist(), pi[b, :, 1].tolist()))
            for b in order]


def _outward(v: np.ndarray, s: float, up: bool) -> np.ndarray:
    """s·v rounded up (``up``) or down, entrywise, decided in exact rationals."""
    out = v * s
    fs = Fraction(s)
    for idx in np.ndindex(out.shape):
        exact, f = Fraction(float(v[idx])) * fs, Fraction(float(out[idx]))
        if (f < exact) if up else (f > exact):
            out[idx] = math.nextafter(float(out[idx]), math.inf if up else -math.inf)
    return out


def scale_endpoints(pi: np.ndarray, s: float, radius: np.ndarray) -> np.ndarray:
    """The δπ endpoints ``pi`` (…, p, 2) scaled by s > 0 about the nominal (δπ = 0), for the scaled box.

    Inside (−radius, radius) s·t is rounded to nearest, at ±radius and beyond outwards: a nondecreasing map of
    every endpoint, applied alike to the boxes on both sides of a plane, so a binary partition of the root stays
    one of the scaled root [down(−s·radius), up(s·radius)] ⊇ s·[−radius, radius] (still decided by
    :func:`covers`, not assumed).
    """
    out = pi * s
    for k, rk in enumerate(radius):
        col = pi[..., k, :]
        hi, lo = col >= rk, col <= -rk
        if np.any(hi):
            out[..., k, :][hi] = _outward(col[hi], s, True)
        if np.any(lo):
            out[..., k, :][lo] = _outward(col[lo], s, False)
    return out


def _check_margins(doc, ev: BoxEvaluator, q, pi, box_upper, q_real, half, r: _Report) -> dict | None:
    """``max_uncertainty.<f>.margin`` from its ``proof``: x exact for I − B̄(s) and τI − B̄(s), and every entry of
    B̄(s) re-proved over the box scaled by s (the main partition's δπ boxes scaled, bisected further as needed).
    Returns per formulation what was re-checked (``margin``, ``reproved`` of ``entries``, ``seconds``); None when
    the certificate has no ``max_uncertainty``."""
    mu = doc.get("max_uncertainty")
    if mu is None:
        return None
    out: dict = {}
    n, tau = ev.n, doc["gains"]["tau"]
    radius = np.asarray(doc["box"]["parameters"]["radius"], dtype=float)
    for f in CHAIN_FORMULATIONS:
        e, where = mu[f], f"max_uncertainty.{f}"
        s, proof = e["margin"], e.get("proof")
        if s is None or s == 0:
            r.require(proof is None, f"{where}.proof: stored for a margin of {s!r} (nothing to prove)")
            continue
        if not r.require(s > 0 and proof is not None, f"{where}.margin = {s!r}: no proof stored (a margin > 0 "
                                                        "needs proof.upper and proof.x)"):
            continue
        B, x, name = proof["upper"], proof["x"], SOUND_BOUND[f]
        shape_ok = len(B) == n and all(len(row) == n for row in B) and len(x) == n
        if not r.require(shape_ok, f"{where}.proof: expected a {n}x{n} upper and {n} entries of x"):
            continue
        if not r.require(all(v >= 0 for row in B for v in row), f"{where}.proof.upper: entries must be >= 0"):
            continue
        x_ok = True
        for t, label in ((1.0, "I - upper"), (tau, "tau I - upper")):
            ok, why = check_m_certificate(shifted_identity_minus(B, t), x)
            x_ok = r.require(ok, f"{where}.proof.x: not a certificate of {label} (exact): {why}") and x_ok
        if not x_ok:
            continue  # the claim already fails: re-proving its upper would decide nothing
        # the scaled box: q as before, δπ scaled by s; its real half-widths s·c_k·π_k, exactly
        scaled = scale_endpoints(pi, s, radius)
        root_lo, root_hi = _root(doc, radius, r)
        p = len(radius)
        root_lo[-p:] = scale_endpoints(-radius[:, None], s, radius)[:, 0]
        root_hi[-p:] = scale_endpoints(radius[:, None], s, radius)[:, 0]
        half_s = [h * Fraction(s) for h in half]
        # a physical box: no mass or inertia below zero (the payload may reach it), as the producer's search keeps
        nominal = doc["box"]["parameters"]["nominal"]
        r.require(all(h <= Fraction(v) for h, v in zip(half_s, nominal, strict=True)),
                  f"{where}.margin = {s!r}: the scaled box takes a mass or inertia below zero")
        r.require(all(Fraction(float(a)) <= -h and Fraction(float(b)) >= h
                      for a, b, h in zip(root_lo[-p:], root_hi[-p:], half_s, strict=True)),
                  f"{where}: the scaled root does not contain the box scaled by {s!r}")
        ok, why = covers(np.concatenate([q[..., 0], scaled[..., 0]], axis=1),
                         np.concatenate([q[..., 1], scaled[..., 1]], axis=1), root_lo, root_hi)
        if not r.require(ok, f"{where}: the scaled proof.partition does not cover the box scaled by {s!r}: {why}"):
            continue
        # the main partition's box uppers at scale 1 place the maximiser in q: those boxes first (only the order)
        order = _order(doc, q, pi, {name: box_upper[name]}, {name: B})
        # a fresh evaluator: the main re-proof's record of which forms keep failing (it skips them) is about other
        # boxes and other targets; carried over, it left two entries of arm3's product margin unproved
        res = reprove(BoxEvaluator(ev.arm, ev.kept), _boxes(q, scaled, order), {name: B},
                      inside=lambda z, h=half_s: _in_real_box(z, q_real, h))
        failed = _report(r, res, lambda _, i, j, B=B, where=where: f"{where}.proof.upper[{i}][{j}]: {B[i][j]!r}",
                         f"in the box scaled by {s!r} (scaled proof.partition box {{b}}, evaluated in arb)",
                         f"over the box scaled by {s!r} on scaled proof.partition box {{b}} (bisected to depth "
                         f"{MAX_DEPTH} or {BOX_BUDGET} pieces)")
        out[f] = {"margin": s, "entries": n * n, "reproved": n * n - failed, "evaluations": res["evaluations"],
                  "bisected": res["bisected"], "seconds": round(res["seconds"], 3)}
    return out


def summary(info: dict) -> str:
    """What the re-proof did, for the ``valid`` line."""
    return (f"{info['reproved']} of {info['entries']} upper bounds re-proved in arb on {info['boxes']} partition "
            f"boxes covering the box (exact binary-partition check); {info['bisected']} boxes bisected further by "
            f"the checker ({info['evaluations']} enclosures, {info['seconds']:.1f} s)")


def margin_summary(info: dict) -> str:
    """What the margin re-check did, for the ``valid`` line (``info`` from :func:`examine`)."""
    if "margin" not in info:
        return "max_uncertainty.margin not re-checked (use --margin)"
    m = info["margin"]
    if m is None:
        return "max_uncertainty: none stored"
    if not m:
        return "max_uncertainty.margin: no margin > 0 stored"
    parts = [f"{f} {e['margin']!r} ({e['reproved']} of {e['entries']} entries of its upper re-proved in arb over "
             f"the scaled box, {e['bisected']} boxes bisected, {e['seconds']:.1f} s)" for f, e in m.items()]
    return "max_uncertainty.margin re-checked (x exact): " + ", ".join(parts)


def rederive(doc) -> list[str]:
    """``--rederive``: the producer's engine again, as the certificate ran it (:func:`verify.bnb.bound_certificate`,
    CasADi); every stored upper must be at least the recomputed one."""
    from .bnb import bound_certificate  # the producer: only for this optional check
    from .spec import SpecError, spec_from_dict

    try:
        spec = spec_from_dict(doc["spec"])
    except SpecError as exc:
        return [f"spec: {exc}"]
    fresh = bound_certificate(spec)
    out = []
    for name, b in fresh.bounds.items():
        stored, ours = doc["bounds"][name]["upper"], np.asarray(b.upper, dtype=float)
        for i in range(len(stored)):
            for j in range(len(stored)):
                if not stored[i][j] >= ours[i][j]:
                    out.append(f"rederive: bounds.{name}[{i}][{j}]: stored upper {stored[i][j]!r} is below the "
                               f"recomputed {float(ours[i][j])!r}")
    return out
