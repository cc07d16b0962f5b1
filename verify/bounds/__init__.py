"""Worst-case bounds over the uncertainty box: sound upper bounds, attained lower bounds, witnesses.

For each matrix of :data:`BOUND_NAMES` and each of its entries, the quantity bounded is the sup over the box
x = (δm1 [kg], δm2 [kg], q2 [rad]) ∈ [-c1·M̃1, c1·M̃1] × [-c2·M̃2, c2·M̃2] × [q2_lo, q2_hi] of the entry's
absolute value (and of ‖ΔG‖₂ for ``delta_G_norm2``):

* the **upper** bound is sound: interval arithmetic (:mod:`verify.interval`, outward rounding) walked over the
  CasADi expression graph of the model (:mod:`verify.graph`) — the Lagrangian-derived graph after exact
  cancellation (:mod:`verify.simplify`), its non-binary64 constants given as enclosures — refined by branch and
  bound with bisection, a monotonicity test (a box on which ∂f/∂x_i has one sign is reduced to the face where f
  is larger) and the mean-value form f(X) ⊂ f(m) + J(X)(X - m), intersected with the natural enclosure;
* the **lower** bound is the value at a **witness** point of the box, evaluated in interval arithmetic at that
  point so that it is rigorously ≤ the true sup. Witnesses come from the box corners, a grid, CasADi ``nlpsol``
  with IPOPT (multi-start) and the midpoints branch and bound visits;
* refinement stops when upper ≤ lower·(1 + rel_tol) — for an entry whose sup is (nearly) zero, when
  upper - lower ≤ abs_tol·(largest entry of the same matrix) — or when the budget of boxes runs out (status
  ``budget``, the gap reached is reported; a box with no finite bound yet gets ten times the budget, then
  :class:`BoundsError`);
* an entry that is identically zero on the box is proved zero by exact simplification in sympy (status
  ``zero``), not bounded.

``python -m verify.bounds [SPEC] --out DIR`` runs the whole certificate: :mod:`verify.bounds.__main__` calls
:func:`verify.cli.main`, so the command and this module are one module, imported once.
"""

from __future__ import annotations

import functools
import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np
import sympy as sp

from ..graph import Program
from ..interval import NumpyIntervals
from ..model import box_expressions, spectral_norm_sym2
from ..simplify import SYMBOLS, Constants, simplify_entry, to_casadi
from ..spec import Spec

__all__ = [
    "BOUND_NAMES",
    "BoundsError",
    "Box",
    "ScalarBound",
    "MatrixBound",
    "box_of",
    "compute_bounds",
    "evaluate",
]

BOUND_NAMES = ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o", "delta_G_norm2")
_ENTRIES = ((0, 0), (0, 1), (1, 0), (1, 1))
_IA = NumpyIntervals()


class BoundsError(ArithmeticError):
    """No finite sound bound could be found within the budget: the verdict is *undecided*."""


# --------------------------------------------------------------------------------------------------------------
# the box
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """The uncertainty box over x = (δm1, δm2, q2).

    ``lo``/``hi`` enclose the real box (outward-rounded products c_i·M̃_i): upper bounds are computed over them.
    ``inner_lo``/``inner_hi`` lie inside the real box (inward-rounded): witnesses are taken there, so a lower
    bound is a value the real box attains.
    """

    lo: np.ndarray
    hi: np.ndarray
    inner_lo: np.ndarray
    inner_hi: np.ndarray

    def to_json(self) -> dict:
        return {k: [float(self.lo[i]), float(self.hi[i])] for i, k in enumerate(("delta_m1", "delta_m2", "q2"))}


def _product_rounded(c: float, m: float) -> tuple[float, float]:
    """(inward, outward) float roundings of the real product c·m ≥ 0."""
    p = c * m
    exact = Fraction(c) * Fraction(m)
    if Fraction(p) == exact:
        return p, p
    if Fraction(p) > exact:
        return float(np.nextafter(p, 0.0)), p
    return p, float(np.nextafter(p, np.inf))


def box_of(spec: Spec) -> Box:
    """The uncertainty box of a spec (paper eq 6 with the elbow range of the spec)."""
    inner, outer = zip(*(_product_rounded(c, m) for c, m in zip(spec.uncertainty.mass, spec.arm.masses)))
    q_lo, q_hi = spec.uncertainty.q2
    return Box(
        lo=np.array([-outer[0], -outer[1], q_lo]),
        hi=np.array([outer[0], outer[1], q_hi]),
        inner_lo=np.array([-inner[0], -inner[1], q_lo]),
        inner_hi=np.array([inner[0], inner[1], q_hi]),
    )


# --------------------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScalarBound:
    """Sound ``upper`` ≥ sup ≥ attained ``lower`` = value at ``witness`` (δm1, δm2, q2)."""

    upper: float
    lower: float
    witness: np.ndarray
    status: str  # "closed" | "budget" | "zero"
    boxes: int = 0

    @property
    def gap(self) -> float:
        return self.upper - self.lower

    def to_json(self) -> dict:
        return {
            "upper": float(self.upper),
            "lower": float(self.lower),
            "witness": [float(v) for v in self.witness],
            "gap": float(self.gap),
            "status": self.status,
        }


@dataclass(frozen=True)
class MatrixBound:
    """Entrywise bounds of a 2×2 matrix; ``entries[i][j]`` is the :class:`ScalarBound` of entry (i, j)."""

    entries: tuple[tuple[ScalarBound, ScalarBound], tuple[ScalarBound, ScalarBound]]

    def _grid(self, attr: str) -> np.ndarray:
        return np.array([[getattr(e, attr) for e in row] for row in self.entries])

    @property
    def upper(self) -> np.ndarray:
        return self._grid("upper")

    @property
    def lower(self) -> np.ndarray:
        return self._grid("lower")

    @property
    def gap(self) -> np.ndarray:
        return self._grid("gap")

    @property
    def witness(self) -> np.ndarray:
        return np.array([[e.witness for e in row] for row in self.entries])

    @property
    def status(self) -> np.ndarray:
        return self._grid("status")

    def to_json(self) -> dict:
        return {
            "upper": self.upper.tolist(),
            "lower": self.lower.tolist(),
            "witness": self.witness.tolist(),
            "gap": self.gap.tolist(),
            "status": self.status.tolist(),
        }


# --------------------------------------------------------------------------------------------------------------
# the functions bounded
# --------------------------------------------------------------------------------------------------------------
@dataclass
class _Group:
    """One bounded quantity: its objectives (scalars to maximise) and which entry each belongs to.

    ``exact`` holds each entry's exact sympy form (the sup is of its absolute value), used for zero proofs.
    The objectives may use the symbols of ``constants`` (exact rationals that are not binary64 numbers).
    """

    name: str
    x: ca.SX
    objectives: list[ca.SX]
    entry_of: list[int]  # objective -> entry index (0..3, or 0 for the norm)
    exact: list[sp.Expr]
    signed_exact: ca.SX  # the (signed) matrix or the norm, in x and the constants
    constants: Constants

    @property
    def n_entries(self) -> int:
        return len(self.exact)

    def _nearest(self, e: ca.SX) -> ca.SX:
        return ca.substitute(e, self.constants.vector, ca.DM(self.constants.nearest()))

    @functools.cached_property
    def signed(self) -> ca.SX:
        """The signed matrix (or norm) in x alone, constants rounded to nearest: for float evaluation only."""
        return self._nearest(self.signed_exact)

    @functools.cached_property
    def programs(self) -> tuple[Program, Program]:
        f = ca.vertcat(*self.objectives)
        k = self.constants.vector
        F = ca.Function(f"{self.name}_f", [self.x, k], [f])
        J = ca.Function(f"{self.name}_J", [self.x, k], [ca.densify(ca.jacobian(f, self.x))])
        return Program(F), Program(J)

    @functools.cached_property
    def constant_intervals(self) -> list[tuple[np.ndarray, np.ndarray]]:
        lo, hi = self.constants.enclosures()
        return [(np.array(a), np.array(b)) for a, b in zip(lo, hi)]

    @functools.cached_property
    def float_function(self) -> ca.Function:
        return ca.Function(f"{self.name}_v", [self.x], [self._nearest(ca.vertcat(*self.objectives))])


@functools.lru_cache(maxsize=32)
def _groups(lengths: tuple, masses: tuple, q2_for_M_o: float | None, exact: bool = True) -> dict[str, _Group]:
    """The bounded quantities of an arm, on the exactly simplified graph (or the raw derived one).

    The derivation runs with the lengths and nominal masses as symbols (:func:`verify.model.box_expressions`),
    which the exact simplification then replaces by the rationals the spec's floats are.
    """
    p = ca.SX.sym("p", 4)
    values = (*lengths, *masses)
    f = box_expressions((p[0], p[1]), (p[2], p[3]), q2_for_M_o)
    x = f["x"]
    constants = Constants()
    atoms = {}
    for name in ("M_o", "M_inv", "delta_G", "delta_G_M_o"):
        atoms[name] = [[simplify_entry(f[name][i, j], x, p, values) for j in range(2)] for i in range(2)]
    atoms["abs_delta_G_abs_M_o"] = [
        [sum(sp.Abs(atoms["delta_G"][i][k]) * sp.Abs(atoms["M_o"][k][j]) for k in range(2)) for j in range(2)]
        for i in range(2)
    ]

    def sx(e, raw):  # the raw derived graph, with the spec's numbers folded in (tests compare the two)
        return to_casadi(e, x, constants) if exact else ca.substitute(raw, p, ca.DM(values))

    groups = {}
    for name in ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o"):
        objectives, entry_of, exacts, signed = [], [], [], []
        for e, (i, j) in enumerate(_ENTRIES):
            v = sx(atoms[name][i][j], f[name][i, j])
            exacts.append(atoms[name][i][j])
            signed.append(v)
            objectives.append(v)
            entry_of.append(e)
            if name != "abs_delta_G_abs_M_o":  # that one is ≥ 0: its sup is the sup of |entry|
                objectives.append(-v)
                entry_of.append(e)
        groups[name] = _Group(name, x, objectives, entry_of, exacts, ca.reshape(ca.vertcat(*signed), 2, 2).T,
                              constants)
    dG = groups["delta_G"].signed_exact
    eig = ca.vertcat(*spectral_norm_sym2(dG))  # ‖ΔG‖₂ = max(λmax, -λmin), each smooth
    norm_exact = sum(sp.Abs(a) for row in atoms["delta_G"] for a in row)  # zero iff ΔG is (sympy's Max is slow)
    groups["delta_G_norm2"] = _Group("delta_G_norm2", x, [eig[0], eig[1]], [0, 0], [norm_exact],
                                     ca.fmax(eig[0], eig[1]), constants)
    return groups


def _groups_of(spec: Spec, q2_for_M_o: float | None) -> dict[str, _Group]:
    return _groups(tuple(spec.arm.lengths), tuple(spec.arm.masses), q2_for_M_o)


def evaluate(spec: Spec, name: str, x, q2_for_M_o: float | None = None):
    """Float value of the signed matrix ``name`` (or ‖ΔG‖₂) at one point x = (δm1, δm2, q2)."""
    g = _groups_of(spec, q2_for_M_o)[name]
    v = ca.Function("v", [g.x], [g.signed])(np.asarray(x, dtype=float))
    return float(v) if name == "delta_G_norm2" else np.array(v)


# --------------------------------------------------------------------------------------------------------------
# interval evaluation of a batch of boxes
# --------------------------------------------------------------------------------------------------------------
def _interval(group: _Group, program: Program, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures of all outputs over boxes: lo, hi of shape (3, n) -> arrays (n_outputs, n)."""
    out = _IA.walk(program, [list(zip(lo, hi)), group.constant_intervals])[0]
    return (np.array([np.broadcast_to(o[0], lo.shape[1:]) for o in out]),
            np.array([np.broadcast_to(o[1], lo.shape[1:]) for o in out]))


def _enclose(group: _Group, k: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Upper bound of objective k[b] on box b, the (possibly face-reduced) box, and rigorous midpoint values.

    Returns (ub, lo, hi, mid, mid_lower) with boxes as arrays of shape (3, n).
    """
    F, J = group.programs
    n = lo.shape[1]
    cols = np.arange(n)
    jlo, jhi = _interval(group, J, lo, hi)  # (3*n_obj, n): CasADi stores the Jacobian column-major
    jlo = jlo.reshape(3, -1, n)[:, k, cols]  # (3, n): ∂f_k/∂x_i on box b
    jhi = jhi.reshape(3, -1, n)[:, k, cols]
    # Monotone in x_i over the box: the sup lies on the face where f is larger.
    lo = np.where(jlo >= 0, hi, lo)
    hi = np.where(jhi <= 0, lo, hi)
    mid = 0.5 * (lo + hi)
    # One walk for the box and its midpoint (a degenerate box).
    flo, fhi = _interval(group, F, np.hstack([lo, mid]), np.hstack([hi, mid]))
    natural = fhi[k, cols]
    mlo, mhi = flo[:, n:], fhi[:, n:]
    # Mean-value form over the reduced box (J over the larger box encloses J over the smaller one):
    # f(x) ≤ f(m) + Σ_i max(J_i·(x_i - m_i)); every float operation is rounded upwards (nextafter after it).
    def up(v):
        return np.nextafter(v, np.inf)

    dx_lo, dx_hi = np.nextafter(lo - mid, -np.inf), up(hi - mid)
    with np.errstate(invalid="ignore"):  # inf·0 on a degenerate dimension: NaN, then taken as +inf
        terms = np.maximum.reduce([up(jlo * dx_lo), up(jlo * dx_hi), up(jhi * dx_lo), up(jhi * dx_hi)])
        smear = np.maximum(np.abs(jlo), np.abs(jhi)) * (hi - lo)
    terms = np.where(np.isnan(terms), np.inf, terms)
    mean_value = mhi[k, cols]
    for i in range(3):
        mean_value = up(mean_value + terms[i])
    ub = np.minimum(natural, mean_value)
    ub = np.where(np.isnan(ub), np.inf, ub)  # an undefined enclosure bounds nothing
    smear = np.where(np.isfinite(smear), smear, (hi - lo) * 1e300)
    return ub, lo, hi, mid, mlo[k, cols], smear


# --------------------------------------------------------------------------------------------------------------
# lower bounds: sampling and IPOPT
# --------------------------------------------------------------------------------------------------------------
def _corners(box: Box) -> np.ndarray:
    """The 8 corners of the inner box, as columns (3, 8)."""
    return np.array(np.meshgrid(*[(box.inner_lo[i], box.inner_hi[i]) for i in range(3)],
                                indexing="ij")).reshape(3, -1)


def _sample_points(box: Box) -> np.ndarray:
    """Corners, centre and a grid of the inner box, as columns (3, n)."""
    axes = [np.linspace(box.inner_lo[i], box.inner_hi[i], n) for i, n in enumerate((5, 5, 9))]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
    return np.unique(np.hstack([_corners(box), grid]), axis=1)


@functools.lru_cache(maxsize=64)
def _ipopt_solver(group_key: tuple, n_obj: int):
    lengths, masses, q2_for_M_o, name = group_key
    group = _groups(lengths, masses, q2_for_M_o)[name]
    X = ca.SX.sym("X", 3, n_obj)
    f_all = group.float_function
    objective = 0
    for k in range(n_obj):
        objective -= f_all(X[:, k])[k]
    nlp = {"x": ca.vec(X), "f": objective}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 60,
            "ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-10, "ipopt.hessian_approximation": "exact"}
    return ca.nlpsol(f"worst_{name}", "ipopt", nlp, opts)


def _local_maxima(group: _Group, key: tuple, box: Box, starts: np.ndarray) -> list[np.ndarray]:
    """IPOPT from each start (3, n_obj) per run; returns the points reached (inside the inner box)."""
    n_obj = len(group.objectives)
    solver = _ipopt_solver(key, n_obj)
    lbx = np.tile(box.inner_lo, n_obj)
    ubx = np.tile(box.inner_hi, n_obj)
    found = []
    for x0 in starts:
        sol = solver(x0=x0.T.reshape(-1), lbx=lbx, ubx=ubx)
        # Any status is acceptable: the point is re-evaluated rigorously and only ever raises a lower bound.
        x = np.clip(np.array(sol["x"]).reshape(n_obj, 3).T, box.inner_lo[:, None], box.inner_hi[:, None])
        found.append(x)
    return found


# --------------------------------------------------------------------------------------------------------------
# exact zero proofs
# --------------------------------------------------------------------------------------------------------------
def _proved_zero(exact: sp.Expr, box: Box) -> bool:
    """True if the exact entry is identically zero on the box (degenerate dimensions substituted exactly)."""
    dm1, dm2 = SYMBOLS[:2]
    subs = {v: sp.Rational(Fraction(float(box.lo[i]))) for i, v in enumerate((dm1, dm2)) if box.lo[i] == box.hi[i]}
    e = exact.subs(subs) if subs else exact
    return sp.simplify(e) == 0


# --------------------------------------------------------------------------------------------------------------
# branch and bound
# --------------------------------------------------------------------------------------------------------------
def _bound_group(group: _Group, key: tuple, box: Box, rel_tol: float, abs_tol: float, max_boxes: int,
                 starts: int, require_finite: bool = True) -> list[ScalarBound]:
    F, _ = group.programs
    n_obj, n_ent = len(group.objectives), group.n_entries
    ent = np.array(group.entry_of)

    # Lower bounds: sample, then IPOPT from the best distinct sample points and from the corners.
    pts = _sample_points(box)
    vals = np.array(group.float_function.map(pts.shape[1])(pts))  # (n_obj, n_pts)
    order = np.argsort(-vals, axis=1)
    n_starts = min(max(starts, 0), pts.shape[1])
    # Every objective from its best box corner, then from its own best sample points (corners included).
    corners = _corners(box)
    cvals = np.array(group.float_function.map(corners.shape[1])(corners))
    start_sets = [corners[:, np.argmax(cvals, axis=1)]] + [pts[:, order[:, r]] for r in range(n_starts)]
    cands = [pts] + _local_maxima(group, key, box, start_sets)
    best_lb = np.full(n_ent, -np.inf)
    best_x = np.zeros((n_ent, 3))

    def offer(points: np.ndarray, objective: np.ndarray | None = None) -> None:
        """Raise lower bounds with rigorous values at points (3, n); objective None: all objectives."""
        plo, _ = _interval(group, F, points, points)
        plo = np.where(np.isnan(plo), -np.inf, plo)  # an undefined value attains nothing
        if objective is None:
            for k in range(n_obj):
                j = int(np.argmax(plo[k]))
                if plo[k, j] > best_lb[ent[k]]:
                    best_lb[ent[k]], best_x[ent[k]] = plo[k, j], points[:, j]
        else:
            v = plo[objective, np.arange(points.shape[1])]
            for e in range(n_ent):
                sel = np.flatnonzero(ent[objective] == e)
                if sel.size:
                    j = sel[np.argmax(v[sel])]
                    if v[j] > best_lb[e]:
                        best_lb[e], best_x[e] = v[j], points[:, j]

    for c in cands:
        offer(c)

    # Exact zero proof where every sample is zero up to rounding: sup |entry| = 0 cannot be closed by a
    # relative gap, and a float tolerance must not decide it, so sympy does.
    status = ["closed"] * n_ent
    zero = np.zeros(n_ent, dtype=bool)
    tiny = 1e-12 * max(float(np.max(np.abs(vals))), np.finfo(float).tiny)
    for e in range(n_ent):
        ks = np.flatnonzero(ent == e)
        if np.all(np.abs(vals[ks]) <= tiny):
            zero[e] = _proved_zero(group.exact[e], box)

    def threshold() -> np.ndarray:
        # Relative target, except for an entry whose sup is (nearly) zero: there an absolute one, scaled by
        # the largest entry of the same matrix.
        scale = abs_tol * max(float(np.max(best_lb)), 0.0)
        return np.where(best_lb > scale, best_lb + rel_tol * np.abs(best_lb), best_lb + scale)

    # Root boxes: one per objective whose entry is not proved zero.
    ks = np.array([k for k in range(n_obj) if not zero[ent[k]]], dtype=int)
    lo = np.repeat(box.lo[:, None], ks.size, axis=1)
    hi = np.repeat(box.hi[:, None], ks.size, axis=1)
    pruned_ub = np.full(n_ent, -np.inf)
    processed = np.zeros(n_ent, dtype=int)
    heap: list = []  # (-ub, tie, objective, lo, hi, smear)
    tie = 0

    def push_all(k, ub, lo, hi, smear):
        nonlocal tie
        thr = threshold()
        for b in range(k.size):
            e = ent[k[b]]
            if ub[b] <= thr[e]:
                pruned_ub[e] = max(pruned_ub[e], ub[b])
            else:
                heapq.heappush(heap, (-ub[b], tie, int(k[b]), lo[:, b], hi[:, b], smear[:, b]))
                tie += 1

    if ks.size:
        ub, lo, hi, mid, mlo, smear = _enclose(group, ks, lo, hi)
        offer(np.clip(mid, box.inner_lo[:, None], box.inner_hi[:, None]), ks)
        push_all(ks, ub, lo, hi, smear)

    batch_cap = 2048
    while heap:
        thr = threshold()
        # Take every live box (up to the cap), highest upper bound first; prune the rest lazily.
        take, keep = [], []
        while heap and len(take) < batch_cap:
            item = heapq.heappop(heap)
            e = ent[item[2]]
            if -item[0] <= thr[e]:
                pruned_ub[e] = max(pruned_ub[e], -item[0])
            elif processed[e] >= max_boxes and (np.isfinite(item[0]) or processed[e] >= 10 * max_boxes):
                keep.append(item)  # over budget; a box with no finite bound yet gets ten times the budget
            else:
                take.append(item)
        if not take:
            for item in keep:
                heapq.heappush(heap, item)
            break
        for item in keep:
            heapq.heappush(heap, item)
        k = np.array([t[2] for t in take])
        blo = np.array([t[3] for t in take]).T
        bhi = np.array([t[4] for t in take]).T
        sm = np.array([t[5] for t in take]).T
        for e in ent[k]:
            processed[e] += 1
        # Bisect along the variable with the largest smear |∂f/∂x_i|·width_i.
        d = np.argmax(sm, axis=0)
        cols = np.arange(k.size)
        cut = 0.5 * (blo[d, cols] + bhi[d, cols])
        lo_a, hi_a = blo.copy(), bhi.copy()
        hi_a[d, cols] = cut
        lo_b, hi_b = blo.copy(), bhi.copy()
        lo_b[d, cols] = cut
        kk = np.concatenate([k, k])
        ub, clo, chi, mid, mlo, smear = _enclose(group, kk, np.hstack([lo_a, lo_b]), np.hstack([hi_a, hi_b]))
        offer(np.clip(mid, box.inner_lo[:, None], box.inner_hi[:, None]), kk)
        push_all(kk, ub, clo, chi, smear)

    # Upper bound per entry: the largest upper bound of any box of its objectives, live or pruned.
    live_ub = np.full(n_ent, -np.inf)
    for item in heap:
        e = ent[item[2]]
        live_ub[e] = max(live_ub[e], -item[0])
        status[e] = "budget"
    if require_finite and not np.all(np.isfinite(np.maximum(pruned_ub, live_ub)[~zero])):
        raise BoundsError(f"{group.name}: no finite upper bound within {10 * max_boxes} boxes "
                          "(raise bounds.max_boxes, or narrow the box)")
    results = []
    for e in range(n_ent):
        if zero[e]:
            results.append(ScalarBound(0.0, 0.0, 0.5 * (box.inner_lo + box.inner_hi), "zero", 0))
            continue
        upper = max(pruned_ub[e], live_ub[e])
        lower = best_lb[e]
        # sup |f| ≥ 0, and the pair (f, -f) gives lower ≥ 0 at any point; upper ≥ lower by soundness.
        results.append(ScalarBound(float(upper), float(lower), best_x[e].copy(), status[e], int(processed[e])))
    return results


def compute_bounds(
    spec: Spec,
    names: Sequence[str] = BOUND_NAMES,
    *,
    q2_for_M_o: float | None = None,
    rel_tol: float | None = None,
    abs_tol: float | None = None,
    max_boxes: int | None = None,
    require_finite: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, MatrixBound | ScalarBound]:
    """Bounds of each quantity in ``names`` over the box of ``spec``.

    Parameters
    ----------
    spec : Spec
        The design; its ``bounds`` section gives the default tolerances and budget.
    names : sequence of str
        Any of :data:`BOUND_NAMES`.
    q2_for_M_o : float, optional
        Freeze Mo (and G = Mo⁻¹) at this elbow angle while δM follows q2, as the paper's procedure does
        (π/2); by default Mo is taken at the same q2 as δM.
    rel_tol, abs_tol, max_boxes : optional
        Override the spec's tolerances and budget (e.g. looser while bisecting on the uncertainty).
    require_finite : bool
        Raise :class:`BoundsError` when some entry has no finite upper bound within ten times the budget
        (default). With False such an entry is returned with ``upper = inf`` and status ``budget``: for the
        paper's procedure, which needs the maximiser only.
    progress : callable, optional
        Called with a short message as each quantity starts.

    Returns
    -------
    dict
        ``MatrixBound`` per matrix name, ``ScalarBound`` for ``delta_G_norm2``.
    """
    unknown = [n for n in names if n not in BOUND_NAMES]
    if unknown:
        raise ValueError(f"unknown bound name(s): {', '.join(unknown)}")
    settings = spec.bounds
    rel = settings.rel_tol if rel_tol is None else rel_tol
    tol_abs = settings.abs_tol if abs_tol is None else abs_tol
    box = box_of(spec)
    groups = _groups_of(spec, q2_for_M_o)
    out: dict[str, MatrixBound | ScalarBound] = {}
    for name in names:
        if progress:
            progress(name)
        key = (tuple(spec.arm.lengths), tuple(spec.arm.masses), q2_for_M_o, name)
        budget = settings.max_boxes if max_boxes is None else max_boxes
        res = _bound_group(groups[name], key, box, rel, tol_abs, budget, settings.starts, require_finite)
        if name == "delta_G_norm2":
            out[name] = res[0]
        else:
            out[name] = MatrixBound(((res[0], res[1]), (res[2], res[3])))  # _ENTRIES is row-major
    return out

