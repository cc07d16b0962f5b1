"""One vectorised pool of boxes: sound uppers, attained lowers and the proving partition of all four matrices.

:func:`bound_basis` bounds, over q ∈ Q (q2..qn) and every δπ of the parameter box of an inertia basis, the
entrywise sup of |M⁻¹|, |ΔG|, |ΔG·Mo| and |ΔG|·|Mo| (:data:`verify.enclose.QUANTITIES`):

* every box of the pool carries the enclosure of *every* entry of the four matrices (:func:`verify.enclose.enclose`);
  the upper bound of an entry is the largest of its box uppers, so it is sound as long as the boxes cover
  Q × Π — which they do by construction (the pool starts with the whole box and only ever replaces a box by its
  two halves);
* each round bisects the boxes that decide the current maximum of an entry that is still open (upper above
  lower·(1 + rel_tol)), then the boxes with the largest relative excess, up to ``batch`` per round;
* the split dimension is the one with the largest score: q_i by width/π; δπ_k (when ``split_parameters``) by
  its share of Ē_c on the box times its relative width. Splitting δπ is what makes the bounds converge: the
  linear forms are exact in δπ only to first order (the remainder S_c is O(r²)); with ``split_parameters=False``
  only q is split, as the first design of issue 9 had it, and the gap then stalls at the size of the remainder;
* lower bounds are values at witness points (q, δπ) in the real box: the centre of each new box with the
  first-order worst parameter vertex of each entry (δπ_k = ±Δπ_k with the sign of ∂F_ij/∂π_k = −(M⁻¹Y_kM⁻¹W)_ij),
  refined by a bounded quasi-Newton search (scipy L-BFGS-B); the stored ``lower`` is the lower end of the
  python-flint ``arb`` ball of |F_ij| at the witness (:func:`verify.enclose.arb_values`), so lower ≤ sup holds
  rigorously;
* an entry is ``closed`` when upper ≤ lower·(1 + rel_tol) or upper − lower ≤ abs_tol·(largest lower of its
  matrix) — the second for entries whose sup is zero or tiny (e.g. identically zero ones, which intervals
  cannot prove zero) — and ``budget`` when the pool reached ``max_boxes`` first.

The final partition (:class:`Partition`) is kept: a checker can re-prove every upper bound from it (each box's
enclosures, the union of the boxes = Q × Π) without re-running the search.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .bounds import MatrixBound, ScalarBound
from .enclose import QUANTITIES, arb_values, basis_values, enclose, point_values
from .spec import Spec

__all__ = ["Partition", "EngineResult", "bound_basis", "bound_certificate", "bound_spec", "decides", "decision_targets",
           "default_rel_tol", "is_m_matrix_bound"]


def default_rel_tol(n: int) -> float:
    """Issue 9's default relative tolerance: 1e-6 for two links, 1e-3 beyond."""
    return 1e-6 if n == 2 else 1e-3


@dataclass
class Partition:
    """The boxes that prove the uppers: q box [qlo, qhi], δπ box [plo, phi], and per box each matrix's upper."""

    qlo: np.ndarray  # (B, n-1)
    qhi: np.ndarray
    plo: np.ndarray  # (B, p)
    phi: np.ndarray
    upper: dict[str, np.ndarray]  # name -> (B, n, n)
    rho: np.ndarray  # (B,) proved bound of ρ(Ē_c) per box (inf: not proved; the box may be proved otherwise)
    mirror: bool = False  # the boxes cover Q ∩ {q2 ≥ 0} only; M(−q) = M(q) and Q = −Q give the rest
    # (B,) True where some upper is an ancestor's (smaller than the box's own enclosure; mean-value forms are not
    # inclusion-monotone): proved on a box that contains this one; elsewhere the box's own enclosure reproduces it
    inherited: np.ndarray | None = None

    def __len__(self) -> int:
        return self.qlo.shape[0]

    def to_json(self) -> dict:
        """JSON-able data: boxes as [lo, hi] floats per dimension, enclosures as upper floats (``mirror``: true
        when the boxes cover the half q2 ≥ 0 of a symmetric Q only)."""
        out = {
            "q": np.stack([self.qlo, self.qhi], axis=-1).tolist(),
            "delta_pi": np.stack([self.plo, self.phi], axis=-1).tolist(),
            "upper": {k: v.tolist() for k, v in self.upper.items()},
            # null where ρ(Ē) < 1 is not proved: such a box is proved by the Loewner forms (JSON has no inf)
            "rho": [float(v) if np.isfinite(v) else None for v in self.rho],
        }
        if self.mirror:
            out["mirror"] = True
        return out


@dataclass
class EngineResult:
    """Bounds of the four matrices (witness = (q2..qn, δπ)), the proving partition and what it cost."""

    bounds: dict[str, MatrixBound]
    partition: Partition
    evaluated: int
    seconds: float
    rel_tol: float
    timings: dict[str, float]  # where the time went: enclose, witnesses, polish, arb, pool

    @property
    def boxes(self) -> int:
        return len(self.partition)

    @property
    def rho_bound(self) -> float:
        """Largest proved bound of ρ(Ē) over the partition (inf: some box not proved)."""
        return float(np.max(self.partition.rho))

    def largest_gap(self) -> float:
        """Largest relative gap (upper − lower)/upper over the entries that are not (nearly) zero."""
        worst = 0.0
        for b in self.bounds.values():
            up, lo = b.upper, b.lower
            big = lo > 1e-6 * np.max(lo)
            if np.any(big & ~np.isfinite(up)):
                return np.inf
            if np.any(big):
                worst = max(worst, float(np.max((up[big] - lo[big]) / up[big])))
        return worst

    def to_json(self) -> dict:
        return {**{k: b.to_json() for k, b in self.bounds.items()}, "partition": self.partition.to_json()}


def decides(B: np.ndarray, x: np.ndarray) -> bool:
    """True if (I − B)x > 0 holds exactly for the float matrix B and vector x (decide, then tighten).

    The check is in exact rationals (every float is one), so a caller may stop refining B as soon as this
    holds for the LP's x: the M-matrix certificate of ξ is then already proved.
    """
    B = np.asarray(B, dtype=float)
    x = np.asarray(x, dtype=float)
    if not (np.all(np.isfinite(B)) and np.all(np.isfinite(x))):
        return False
    fx = [Fraction(v) for v in x]
    for i in range(B.shape[0]):
        s = fx[i] - sum(Fraction(B[i, j]) * fx[j] for j in range(B.shape[1]))
        if s <= 0:
            return False
    return True


def is_m_matrix_bound(B: np.ndarray, tau: float) -> bool:
    """τI − B a nonsingular M-matrix, decided exactly; an infinite bound (a box not proved yet) is not one."""
    from .exact import m_matrix_test, shifted_identity_minus

    B = np.asarray(B, dtype=float)
    return bool(np.all(np.isfinite(B))) and m_matrix_test(shifted_identity_minus(B.tolist(), tau))[0]


def decision_targets(L: np.ndarray, tau: float, share: float = 0.5) -> np.ndarray | None:
    """Entrywise targets T ≥ L for an upper bound B̄ ≥ L whose τI − B̄ is to be a nonsingular M-matrix.

    With the Perron vector x > 0 of the values attained L (Lx = ρ_L x) and ρ_L < τ, the targets
    T_ij = L_ij + share·(τ − ρ_L)·x_i/(n·x_j) give (Tx)_i = (ρ_L + share·(τ − ρ_L))·x_i < τx_i, so any B̄ ≤ T
    makes τI − B̄ an M-matrix (Collatz–Wielandt). The slack goes where the certificate can afford it: an entry
    that x weighs lightly (a small x_j against x_i) may be loose by much more than its own size, a heavy one by
    less — far fewer boxes than one relative tolerance for every entry. Only a guide for the splitting: the
    decision itself is the exact test of :func:`is_m_matrix_bound`.

    Returns None when ρ_L ≥ τ (the values attained already refute) or no positive x is found.
    """
    L = np.maximum(np.asarray(L, dtype=float), 0.0)
    n = L.shape[0]
    # Perron vector of L + εJ (positive, so x > 0 and it is the limit for ε → 0)
    K = L + 1e-9 * max(float(L.max()), 1e-300)
    w, V = np.linalg.eig(K)
    k = int(np.argmax(w.real))
    rho, x = float(w[k].real), np.abs(V[:, k].real)
    if not (rho < tau) or not np.all(x > 0):
        return None
    return L + share * (tau - rho) * x[:, None] / (n * x[None, :])


# --------------------------------------------------------------------------------------------------------------
# witnesses
# --------------------------------------------------------------------------------------------------------------
def _flat(values: dict[str, np.ndarray]) -> np.ndarray:
    """dict of (..., n, n) -> (..., 4n²), quantity-major, row-major entries."""
    return np.concatenate([values[k].reshape(values[k].shape[:-2] + (-1,)) for k in QUANTITIES], axis=-1)


def _witness_radius(basis) -> np.ndarray:
    """Where witnesses may go: the radius one ulp inwards. The stored radius is c·π rounded outwards (at most one
    ulp above the real c·π), so a witness at ±radius could lie just outside the real box, which a checker
    rejects (a lower bound must be attained in the real box)."""
    r = np.asarray(basis.pi_radius, dtype=float)
    return np.where(r > 0, np.nextafter(r, 0.0), 0.0)


class _Witnesses:
    """Best points found so far per entry, with their float values."""

    def __init__(self, basis, E: int):
        self.basis = basis
        self.value = np.full(E, -np.inf)
        d, p = int(basis.q.numel()), len(basis.Y)
        self.q = np.zeros((E, d))
        self.dpi = np.zeros((E, p))

    def offer(self, q: np.ndarray, dpi: np.ndarray, Yq: np.ndarray | None = None) -> None:
        """Evaluate all quantities at points (q, δπ) of shape (N, d), (N, p) and keep the best per entry."""
        if q.shape[0] == 0:
            return
        with np.errstate(all="ignore"):
            try:
                v = np.abs(_flat(point_values(self.basis, q, dpi, Yq)))
            except np.linalg.LinAlgError:
                return
        v = np.where(np.isfinite(v), v, -np.inf)
        j = np.argmax(v, axis=0)
        best = v[j, np.arange(v.shape[1])]
        better = best > self.value
        self.value[better] = best[better]
        self.q[better] = q[j[better]]
        self.dpi[better] = dpi[j[better]]

    def candidates(self, q: np.ndarray, plo: np.ndarray, phi: np.ndarray) -> None:
        """Offer, at each q (N, d), the sub-box centre and the first-order worst vertices of the whole box."""
        basis = self.basis
        dpi_max = _witness_radius(basis)
        Yq = basis_values(basis, q)  # (N, p, n, n)
        c = np.clip(0.5 * plo + 0.5 * phi, -dpi_max, dpi_max)
        self.offer(q, c, Yq)
        pi0 = np.asarray(basis.pi_nominal, dtype=float)
        with np.errstate(all="ignore"):
            try:
                G = np.linalg.inv(np.einsum("k,bkij->bij", pi0, Yq))
            except np.linalg.LinAlgError:
                return
        Mo = np.einsum("k,bkij->bij", pi0, Yq)
        A = G[:, None] @ Yq  # (N, p, n, n)
        AG = A @ G[:, None]
        AGMo = AG @ Mo[:, None]
        N, p, n = Yq.shape[0], Yq.shape[1], basis.n
        # ∂M⁻¹/∂π_k = −A_k G at δπ = 0: the first-order maximiser of |G_ij − Σ δπ_k (A_k G)_ij| takes
        # δπ_k = −sign(G_ij)·sign((A_k G)_ij)·Δπ_k; for ΔG (and |ΔG||Mo|) and ΔG·Mo, F(0) = 0, so both signs.
        sM = -np.sign(G)[:, None] * np.sign(AG)  # (N, p, n, n)
        verts = [sM, np.sign(AG), -np.sign(AG), np.sign(AGMo), -np.sign(AGMo)]
        for s in verts:
            s = np.where(s == 0, 1.0, s).reshape(N, p, n * n)
            pts = np.moveaxis(s, 2, 1) * dpi_max  # (N, n², p)
            self.offer(np.repeat(q, n * n, axis=0), pts.reshape(-1, p), np.repeat(Yq, n * n, axis=0))

    def polish(self, entries: np.ndarray, qlo: np.ndarray, qhi: np.ndarray, maxiter: int = 30) -> None:
        """L-BFGS-B in q from each entry's witness with its δπ fixed (numeric gradients), then the first-order
        worst parameter vertices again at the points reached.

        The worst δπ sits at a vertex of the parameter box for these matrices as a rule, which the vertex
        candidates find; searching q alone keeps the search at n − 1 dimensions instead of n − 1 + p.
        """
        from scipy.optimize import minimize

        basis = self.basis
        bounds = [(float(a), float(b)) for a, b in zip(qlo, qhi)]
        reached = []
        for e in entries:
            dpi = self.dpi[e].copy()

            def f(z, e=e, dpi=dpi):
                with np.errstate(all="ignore"):
                    try:
                        v = _flat(point_values(basis, z[None], dpi[None]))[0, e]
                    except np.linalg.LinAlgError:
                        return 0.0
                return -abs(v) if np.isfinite(v) else 0.0

            z0 = self.q[e].copy()
            scale = max(abs(f(z0)), 1e-300)
            try:
                res = minimize(lambda z, s=scale: f(z) / s, z0, method="L-BFGS-B", bounds=bounds,
                               options={"maxiter": maxiter})
            except (ValueError, FloatingPointError):
                continue
            z = np.clip(res.x, qlo, qhi)  # inside the real box, whatever the optimiser's status
            self.offer(z[None], dpi[None])
            reached.append(z)
        if reached:
            pts = np.array(reached)
            dpi_max = _witness_radius(basis)
            self.candidates(pts, np.broadcast_to(-dpi_max, (len(pts), dpi_max.size)),
                            np.broadcast_to(dpi_max, (len(pts), dpi_max.size)))


# --------------------------------------------------------------------------------------------------------------
# the pool
# --------------------------------------------------------------------------------------------------------------
def _rigorous_lower(basis, q: np.ndarray, dpi: np.ndarray, e_list) -> dict[int, float]:
    """Lower end of |F_e| at (q, δπ) in arb, rounded down to a float (0 where arb cannot decide)."""
    vals = arb_values(basis, q, dpi)
    n = basis.n
    out = {}
    for e in e_list:
        name = QUANTITIES[e // (n * n)]
        i, j = divmod(e % (n * n), n)
        ball = vals[name][i][j]
        lo = abs(ball).lower() if ball.is_finite() else None
        v = float(lo) if lo is not None else 0.0
        out[e] = max(float(np.nextafter(v, -np.inf)), 0.0)
    return out


def bound_basis(
    basis,
    qlo,
    qhi,
    *,
    rel_tol: float | None = None,
    abs_tol: float = 1e-6,
    max_boxes: int = 20000,
    batch: int = 256,
    split_parameters: bool = True,
    polish: bool = True,
    stop: Callable[[dict[str, np.ndarray]], bool] | None = None,
    decide: tuple[str, float] | None = None,
    mirror: bool = False,
    progress: Callable[[str], None] | None = None,
) -> EngineResult:
    """Bounds of the four matrices of an inertia basis over Q × Π, with the proving partition.

    Parameters
    ----------
    basis : InertiaBasis
        ``n``, ``q`` (q2..qn symbols), ``Y``, ``pi_nominal``, ``pi_radius``.
    qlo, qhi : array_like (n-1,)
        The box Q of q2..qn.
    rel_tol : float, optional
        Relative target gap; :func:`default_rel_tol` by default.
    abs_tol : float
        Absolute target for entries whose sup is (nearly) zero, relative to the largest entry of the matrix.
    max_boxes : int
        Budget: the pool stops growing at this many boxes (status ``budget`` for entries still open).
    batch : int
        Boxes bisected per round (each round is one vectorised enclosure of 2·batch boxes).
    split_parameters : bool
        Also bisect the parameter box (needed for gaps below the size of the second-order remainder).
    polish : bool
        Refine witnesses with L-BFGS-B.
    stop : callable, optional
        Called each round with the current uppers {name: (n, n)}; returning True stops refining (decide, then
        tighten: e.g. ``lambda U: decides(U["delta_G_M_o"], x)``).
    decide : (name, τ), optional
        Decide, then tighten: until I − Ū and τI − Ū of quantity ``name`` are proved nonsingular M-matrices
        (exactly, :func:`is_m_matrix_bound`), split only where ``name`` exceeds the targets of
        :func:`decision_targets` (or where some upper is not finite yet); once decided, or once the attained
        values refute (ρ of the witness values ≥ τ), tighten every entry to ``rel_tol`` within ``max_boxes``.
        With ``stop`` also given, a refutation ends the run at once (as ``stop`` ends it once decided).
    mirror : bool
        Bound over Q ∩ {q2 ≥ 0} only: for a planar chain M(−q) = M(q) (M depends on q through cosines of sums
        of relative angles), so when Q = −Q every q of Q has its mirror image in that half with the same four
        matrices, and the sup over it is the sup over Q: half the boxes. Needs qlo = −qhi exactly (ValueError
        otherwise); witnesses may lie anywhere in Q.
    progress : callable, optional
        Called with a short message each round.
    """
    t0 = time.perf_counter()
    n, p = basis.n, len(basis.Y)
    E = 4 * n * n
    rel = default_rel_tol(n) if rel_tol is None else rel_tol
    qlo = np.atleast_1d(np.asarray(qlo, dtype=float))
    qhi = np.atleast_1d(np.asarray(qhi, dtype=float))
    d = qlo.size
    dpi = np.asarray(basis.pi_radius, dtype=float)

    BQlo, BQhi = qlo[None].copy(), qhi[None].copy()
    if mirror:
        if not np.array_equal(qlo, -qhi):
            raise ValueError(f"mirror needs a symmetric q box, got {qlo.tolist()} .. {qhi.tolist()}")
        BQlo[0, 0] = 0.0
    BPlo, BPhi = -dpi[None].copy(), dpi[None].copy()
    clock = {"enclose": 0.0, "witnesses": 0.0, "polish": 0.0, "arb": 0.0}

    def timed(key, fn, *args, **kw):
        t = time.perf_counter()
        out = fn(*args, **kw)
        clock[key] += time.perf_counter() - t
        return out

    enc = timed("enclose", enclose, basis, BQlo, BQhi, BPlo, BPhi)
    U = _flat(enc.upper)  # (B, E)
    Upt = _flat(enc.point)  # the same at each box's centre q: U − Upt is what the width of Q costs
    rho, W = enc.rho, enc.weight
    inherited = np.zeros(U.shape[0], dtype=bool)
    # Each δπ_k's share of Ē, at the centre of Q (finite even where the root box is not yet proved).
    qc = 0.5 * qlo + 0.5 * qhi
    w0 = enclose(basis, qc[None], qc[None], BPlo, BPhi, direct=False, mean_value=False).weight[0]
    w0 = np.where(np.isfinite(w0), w0, 0.0)
    importance = w0 / max(float(np.max(w0)), 1e-300)
    evaluated = 1

    wit = _Witnesses(basis, E)
    # Start points: a grid of q with the first-order worst vertices, then the local search.
    k = max(2, int(round(64 ** (1.0 / d))))
    grid = np.stack(np.meshgrid(*[np.linspace(a, b, k) for a, b in zip(qlo, qhi)], indexing="ij"), -1).reshape(-1, d)
    timed("witnesses", wit.candidates, grid, np.broadcast_to(-dpi, (grid.shape[0], p)),
          np.broadcast_to(dpi, (grid.shape[0], p)))
    if polish:
        timed("polish", wit.polish, np.arange(E), qlo, qhi)

    def thresholds(lower):
        per = lower.reshape(4, n * n)
        scale = abs_tol * np.maximum(per.max(axis=1), 0.0)
        return np.maximum(lower * (1 + rel), lower + np.repeat(scale, n * n))

    rounds = 0
    deciding_phase = decide is not None
    while True:
        up = U.max(axis=0)
        if deciding_phase:
            qi = QUANTITIES.index(decide[0])
            block = up.reshape(4, n, n)[qi]
            if is_m_matrix_bound(block, 1.0) and is_m_matrix_bound(block, decide[1]):
                deciding_phase = False  # decided: tighten from here on
                if progress:
                    progress(f"round {rounds}: decided at {U.shape[0]} boxes")
        if deciding_phase:
            target = decision_targets(wit.value.reshape(4, n, n)[qi], decide[1])
            if target is None:  # the values attained already refute: tighten for the record, or stop here
                if progress:
                    progress(f"round {rounds}: refuted by the values attained at {U.shape[0]} boxes")
                if stop is not None:
                    break
                deciding_phase = False
        if deciding_phase:
            thr = np.full(E, np.inf)
            thr[qi * n * n:(qi + 1) * n * n] = target.ravel()
        else:
            thr = thresholds(wit.value)
        open_e = up > thr
        unproved = ~np.all(np.isfinite(U), axis=1)  # a box with an infinite upper must be split in any phase
        if progress:
            progress(f"round {rounds}: {U.shape[0]} boxes, {int(open_e.sum())} open entries")
        if not (np.any(open_e) or np.any(unproved)) or U.shape[0] >= max_boxes:
            break
        if not np.any(open_e):
            open_e = ~np.isfinite(up)
        if stop is not None and stop({name: up.reshape(4, n, n)[i] for i, name in enumerate(QUANTITIES)}):
            break
        rounds += 1
        Uo = U[:, open_e]
        # Priority: the excess over the threshold relative to the size of the entry's matrix, so that an entry
        # whose sup is zero (threshold ≈ 0) does not spread the splits uniformly over the whole box.
        scale = np.repeat(np.maximum(wit.value.reshape(4, n * n).max(axis=1), 1e-300), n * n)[open_e]
        with np.errstate(invalid="ignore"):
            excess = np.max(np.where(np.isfinite(Uo), (Uo - thr[open_e]) / scale, np.inf), axis=1)
        excess = np.where(unproved, np.inf, np.nan_to_num(excess, nan=np.inf))
        room = min(batch, max_boxes - U.shape[0])
        deciding = np.unique(np.argmax(Uo, axis=0))
        order = np.argsort(-excess)
        order = order[excess[order] > 0.0]
        chosen = np.concatenate([deciding, order[~np.isin(order, deciding)]])[:max(room, len(deciding))]
        chosen = chosen[:max(1, room)]
        # The split dimension: q_i by width/π; δπ_k by its share of Ē times its relative width.
        qs = (BQhi[chosen] - BQlo[chosen]) / np.pi
        if split_parameters:
            ps = (BPhi[chosen] - BPlo[chosen]) / (2 * np.where(dpi > 0, dpi, 1.0)) * importance
            # A box not yet proved (some upper infinite) is split in q: its trouble is the width of Q.
            proved = np.all(np.isfinite(U[chosen]), axis=1)
            ps = np.where((dpi > 0) & proved[:, None], ps, 0.0)
            scores = np.hstack([qs, ps])
        else:
            scores = qs
        dim = np.argmax(scores, axis=1)
        if split_parameters:
            # Split q where the width of Q costs more than the parameter box on the entry that makes the box
            # excessive (box upper − centre upper vs centre upper − lower), the parameters otherwise.
            with np.errstate(invalid="ignore"):
                ratio = np.where(np.isfinite(Uo[chosen]), (Uo[chosen] - thr[open_e]) / scale, np.inf)
            ratio = np.nan_to_num(ratio, nan=np.inf)
            e_star = np.flatnonzero(open_e)[np.argmax(ratio, axis=1)]
            with np.errstate(invalid="ignore"):  # inf − inf on unproved boxes: NaN, which splits q below
                qcost = U[chosen, e_star] - Upt[chosen, e_star]
                pcost = Upt[chosen, e_star] - wit.value[e_star]
            # A box not proved yet: if the point form at its centre q is finite, the width of Q is the trouble
            # (split q); if not, ρ(Ē_c) < 1 fails even at one q (near the stretched-out arm, ρ(Ē) ≈ 0.93 at
            # q = 0 for arm4) and only a smaller parameter box helps.
            centre_ok = np.all(np.isfinite(Upt[chosen]), axis=1)
            want_q = np.where(proved, ~(qcost < pcost), centre_ok)
            qdim = np.argmax(qs, axis=1)
            pdim = d + np.argmax(np.where(dpi > 0, (BPhi[chosen] - BPlo[chosen]) * importance, -1.0), axis=1)
            dim = np.where(want_q, qdim, pdim)
        lo_all = np.hstack([BQlo[chosen], BPlo[chosen]])
        hi_all = np.hstack([BQhi[chosen], BPhi[chosen]])
        rows = np.arange(chosen.size)
        cut = 0.5 * lo_all[rows, dim] + 0.5 * hi_all[rows, dim]
        a_hi, b_lo = hi_all.copy(), lo_all.copy()
        a_hi[rows, dim] = cut
        b_lo[rows, dim] = cut
        clo = np.vstack([lo_all, b_lo])
        chi = np.vstack([a_hi, hi_all])
        keep = np.ones(U.shape[0], dtype=bool)
        keep[chosen] = False
        enc = timed("enclose", enclose, basis, clo[:, :d], chi[:, :d], clo[:, d:], chi[:, d:], fast=deciding_phase)
        evaluated += clo.shape[0]
        BQlo = np.vstack([BQlo[keep], clo[:, :d]])
        BQhi = np.vstack([BQhi[keep], chi[:, :d]])
        BPlo = np.vstack([BPlo[keep], clo[:, d:]])
        BPhi = np.vstack([BPhi[keep], chi[:, d:]])
        # A child lies in its parent, so the parent's upper holds on it: keep the smaller (the uppers never grow).
        own, parent = _flat(enc.upper), np.vstack([U[chosen], U[chosen]])
        U = np.vstack([U[keep], np.minimum(own, parent)])
        inherited = np.concatenate([inherited[keep], np.any(parent < own, axis=1)
                                    | np.concatenate([inherited[chosen], inherited[chosen]])])
        Upt = np.vstack([Upt[keep], _flat(enc.point)])
        rho = np.concatenate([rho[keep], enc.rho])
        W = np.vstack([W[keep], enc.weight])
        # Witness candidates from the children of the deciding boxes (first in ``chosen``) and of the next
        # ones, not from every child: the search costs as much as the enclosures otherwise.
        m = min(chosen.size, max(len(deciding), 64))
        sel = np.concatenate([np.arange(m), chosen.size + np.arange(m)])
        timed("witnesses", wit.candidates, 0.5 * clo[sel, :d] + 0.5 * chi[sel, :d], clo[sel, d:], chi[sel, d:])

    up = U.max(axis=0)
    open_e = up > thresholds(wit.value)
    if polish and np.any(open_e):
        timed("polish", wit.polish, np.flatnonzero(open_e), qlo, qhi, maxiter=60)

    # Rigorous lowers at the witnesses (one arb evaluation per distinct point).
    lower = np.zeros(E)
    points: dict[bytes, list[int]] = {}
    for e in range(E):
        key = np.concatenate([wit.q[e], wit.dpi[e]]).tobytes()
        points.setdefault(key, []).append(e)
    t_arb = time.perf_counter()
    for es in points.values():
        for e, v in _rigorous_lower(basis, wit.q[es[0]], wit.dpi[es[0]], es).items():
            lower[e] = v
    clock["arb"] = time.perf_counter() - t_arb
    closed = up <= thresholds(lower)

    bounds = {}
    for qi, name in enumerate(QUANTITIES):
        rows_ = []
        for i in range(n):
            row = []
            for j in range(n):
                e = qi * n * n + i * n + j
                row.append(ScalarBound(float(up[e]), float(lower[e]), np.concatenate([wit.q[e], wit.dpi[e]]),
                                       "closed" if closed[e] else "budget", int(U.shape[0])))
            rows_.append(tuple(row))
        bounds[name] = MatrixBound(tuple(rows_))
    part = Partition(BQlo, BQhi, BPlo, BPhi,
                     {name: U[:, i * n * n:(i + 1) * n * n].reshape(-1, n, n) for i, name in enumerate(QUANTITIES)},
                     rho, mirror, inherited)
    total = time.perf_counter() - t0
    clock["pool"] = total - sum(clock.values())
    return EngineResult(bounds, part, evaluated, total, rel, clock)


def bound_spec(spec: Spec, rel_tol: float | None = None, scale: float = 1.0,
               progress: Callable[[str], None] | None = None, stop: Callable | None = None,
               decide: tuple[str, float] | None = None):
    """The n-link engine (:func:`verify.bnb.bound_basis`) on the spec's box, the parameter box scaled by ``scale``.

    The scaled radii are rounded up, so the box bounded contains the real scaled box. ``stop(uppers)`` ends the
    refinement early (decide, then tighten: the margin's probes stop once they are decided).
    """
    import dataclasses

    from .chain import inertia_basis  # the producer's model of the spec's arm

    basis = inertia_basis(spec.arm, spec.uncertainty)
    if scale != 1.0:
        basis = dataclasses.replace(basis, pi_radius=np.nextafter(basis.pi_radius * scale, np.inf))
    q = np.asarray(spec.uncertainty.q, dtype=float)
    settings = spec.bounds
    # verify.chain builds M from cosines of sums of relative angles: M(−q) = M(q), so a symmetric Q needs half
    return bound_basis(basis, q[:, 0], q[:, 1], rel_tol=rel_tol, max_boxes=settings.max_boxes, progress=progress,
                       stop=stop, decide=decide, mirror=bool(np.array_equal(q[:, 0], -q[:, 1])))


def bound_certificate(spec: Spec, rel_tol: float | None = None, progress: Callable[[str], None] | None = None):
    """The engine as the certificate runs it (:func:`verify.pipeline.certify_chain`, and ``verify.check
    --rederive`` to reproduce it): decide, then tighten, on sup|ΔG·Mo| — the product formulation's B, entrywise
    ≤ the separated one's, so it decides whenever separated could — at the controller's τ."""
    from .xi import SOUND_BOUND, safe_tau  # the formulations' B and τ (imported late: xi is heavy)

    return bound_spec(spec, rel_tol=rel_tol, progress=progress, decide=(SOUND_BOUND["product"], safe_tau(spec)))
