"""Independent re-verification of a certificate from the numbers stored in it: ``python -m verify.check CERT``.

Nothing here trusts the code that wrote the certificate, and nothing imports CasADi or cvxpy. Checked:

* the document follows the schema, its ``sha256`` and ``spec_sha256`` are the hashes of its content;
* the box is the spec's (c_i·M̃_i rounded outwards) and every witness lies in the real box;
* every stored bound: lower ≤ upper, upper ≥ the value at its witness and lower ≤ that value, the value
  evaluated rigorously in ball arithmetic (python-flint ``arb``, 200 bits) from the closed-form point-mass
  model written out below, independently of :mod:`verify.model`;
* for each formulation: B is the stored bound it claims to be, ξ = I − B and τI − B are the correctly rounded
  exact values, ``holds: true`` comes with x > 0 and ξx ≥ 1 in exact rationals, ``holds: false`` with an exact
  2×2 refutation, and the symmetric-PD answer is the exact one;
* tanh(slope·δ) − 2⁻⁴⁸ ≤ τ ≤ tanh(slope·δ) rigorously (the gains are sized for at most what the smoothed law
  delivers, and a smaller τ would refute designs falsely);
* the verdict follows from the above, and the gains section repeats the same matrices;
* refutation only: on a grid of the real box (corners included) no stored upper bound is provably exceeded;
* ``max_uncertainty`` (sound formulations): each reported maximum c is certified by the stored bounds when c
  lies inside the spec's box and they pass at c (the sups grow with the box), else it needs ``--rederive``
  (bounds recomputed at c); each is refuted at c + tol (the next step for the incremental loop) by values
  attained in that box, evaluated in ball arithmetic — unless the certificate marks it undecided above. The
  ``paper`` formulation's maxima are a procedure's answers (a maximiser found by branch and bound), not bounds:
  they are not re-checked.

What this cannot prove from the stored numbers alone is that each upper bound holds at *every* point of the
box: that is the interval computation. ``--rederive`` recomputes the sound bounds with :mod:`verify.bounds`
(imports CasADi) and requires every stored upper bound to be at least the recomputed one.

Exit status 0 valid, 1 invalid (one line per failure), 2 unreadable. ``--json`` prints one JSON object instead
(``status``, ``failures``, ``checked``, ``not_checked``, ``sha256``, ``verdict``, ``line``), for programs such as
:mod:`verify.trust`.
"""

from __future__ import annotations

import json
import math
import sys
from fractions import Fraction
from typing import Any

from flint import arb, ctx

from .certificate import JSONReadError, certificate_hash, ray_directions, read_json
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
from .exact import (
    exact_float,
    exact_inverse,
    m_matrix_test,
    shifted_identity_minus,
    symmetric_pd_test,
)
from .schema import schema_errors

__all__ = ["PointMassArm", "check_certificate", "check_max_uncertainty", "main"]

FORMULATIONS = ("paper", "separated", "product")
PRECISION_BITS = 200
# paper_procedure holds float evaluations (not bounds) of a matrix that can be nearly singular in a large box:
# they must match a rigorous evaluation to this relative accuracy; B_paper, recomputed from the stored ΔG, to
# rounding (relative 1e-12).
PAPER_REL_TOL = 1e-6
SPOT_GRID = (5, 5, 17)  # points per axis of the refutation grid (δm1, δm2, q2)
B_REL_TOL = 1e-12
# where the attained values that refute a maximum at c + tol are looked for: (δm1, δm2) on this grid (corners
# and centre), q2 on a uniform grid, then the best q2 of each entry refined by golden-section search
REFUTE_MASS_GRID = 3
REFUTE_Q2_GRID = 61
REFUTE_REFINE_STEPS = 40


# --------------------------------------------------------------------------------------------------------------
# the closed-form point-mass model in ball arithmetic
# --------------------------------------------------------------------------------------------------------------
class PointMassArm:
    """M(q2; m) of paper eq (4) for point masses, and the box quantities, in arb balls."""

    def __init__(self, lengths, masses):
        self.L1, self.L2 = (arb(float(v)) for v in lengths)
        self.nominal = tuple(arb(float(v)) for v in masses)
        self.floats = tuple(float(v) for v in lengths), tuple(float(v) for v in masses)

    @staticmethod
    def _M(L1, L2, m1, m2, c):
        m11 = L1 * L1 * (m1 + m2) + L2 * L2 * m2 + 2 * L1 * L2 * m2 * c
        m12 = L2 * L2 * m2 + L1 * L2 * m2 * c
        m22 = L2 * L2 * m2
        return [[m11, m12], [m12, m22]]

    def M(self, m1: arb, m2: arb, q2: arb):
        return self._M(self.L1, self.L2, m1, m2, q2.cos())

    @staticmethod
    def inv(A):
        det = A[0][0] * A[1][1] - A[0][1] * A[1][0]
        return [[A[1][1] / det, -A[0][1] / det], [-A[1][0] / det, A[0][0] / det]]

    @staticmethod
    def mul(A, B):
        return [[A[i][0] * B[0][j] + A[i][1] * B[1][j] for j in range(2)] for i in range(2)]

    def _box_matrices(self, M_o, dM, sqrt) -> dict[str, list]:
        # M⁻¹ = (Mo + δM(q2))⁻¹ and ΔG = M⁻¹ − Mo⁻¹
        M_inv = self.inv([[M_o[i][j] + dM[i][j] for j in range(2)] for i in range(2)])
        G = self.inv(M_o)
        dG = [[M_inv[i][j] - G[i][j] for j in range(2)] for i in range(2)]
        absm = lambda A: [[abs(v) for v in row] for row in A]  # noqa: E731
        mean, half = (dG[0][0] + dG[1][1]) / 2, (dG[0][0] - dG[1][1]) / 2
        return {
            "M_o": M_o,
            "M_inv": M_inv,
            "delta_G": dG,
            "delta_G_M_o": self.mul(dG, M_o),
            "abs_delta_G_abs_M_o": self.mul(absm(dG), absm(M_o)),
            # ‖ΔG‖₂ of the symmetric ΔG: |mean of the eigenvalues| + their half-spread
            "delta_G_norm2": abs(mean) + sqrt(half * half + dG[0][1] * dG[0][1]),
        }

    def matrices(self, x, q2_for_M_o=None) -> dict[str, list]:
        """All box matrices at x = (δm1, δm2, q2) in balls; Mo at ``q2_for_M_o`` when given, else at q2.

        With Mo frozen these are the paper's G + ΔG and ΔG.
        """
        ctx.prec = PRECISION_BITS
        dm1, dm2, q2 = (arb(float(v)) for v in x)
        M_o = self.M(*self.nominal, q2 if q2_for_M_o is None else arb(q2_for_M_o))
        dM = self.M(dm1, dm2, q2)  # M is linear in the masses: δM = M(q2; δm)
        return self._box_matrices(M_o, dM, _sqrt_nonneg)

    def float_matrices(self, x) -> dict[str, list]:
        """The same in binary64 (Mo at q2): fast, not rigorous; only to look for good points."""
        (L1, L2), nominal = self.floats
        c = math.cos(float(x[2]))
        M_o = self._M(L1, L2, *nominal, c)
        dM = self._M(L1, L2, float(x[0]), float(x[1]), c)
        return self._box_matrices(M_o, dM, lambda v: math.sqrt(max(v, 0.0)))


def _sqrt_nonneg(v: arb) -> arb:
    """√v for a ball around a real known to be ≥ 0 (arb gives NaN when the ball reaches below 0)."""
    if v > 0:
        return v.sqrt()
    top = math.nextafter(float(v.upper().sqrt().upper()) if v.upper() > 0 else 0.0, math.inf)
    return arb(0, top)  # [-top, top] ⊇ [0, √v]


# --------------------------------------------------------------------------------------------------------------
# the checks
# --------------------------------------------------------------------------------------------------------------
def _in_box(x, real_box) -> bool:
    return all(lo <= Fraction(float(v)) <= hi for v, (lo, hi) in zip(x, real_box, strict=True))


def _check_box(doc, r: _Report) -> list[tuple[Fraction, Fraction]]:
    """The real box (exact rationals) after checking that the stored one encloses it."""
    spec, box = doc["spec"], doc["box"]
    real = []
    for i, key in enumerate(("delta_m1", "delta_m2")):
        half = Fraction(spec["uncertainty"]["mass"][i]) * Fraction(spec["arm"]["masses"][i])
        lo, hi = (Fraction(v) for v in box[key])
        # enclosing is what soundness needs; tightness (a few ulp) that the box is the spec's and not a larger one
        r.require(lo <= -half and hi >= half and hi - half <= half * Fraction(1, 2**48),
                  f"box.{key} = {box[key]} is not +/- c{i + 1} M{i + 1} = {float(half)!r} rounded outwards")
        real.append((-half, half))
    q2 = [Fraction(v) for v in spec["uncertainty"]["q2"]]
    r.require([Fraction(v) for v in box["q2"]] == q2, f"box.q2 = {box['q2']} is not the spec's q2 range")
    real.append((q2[0], q2[1]))
    return real


def _check_bounds(doc, arm: PointMassArm, real_box, r: _Report) -> None:
    bounds = doc["bounds"]
    for name in MATRIX_BOUNDS:
        b = bounds[name]
        for i in range(2):
            for j in range(2):
                where = f"bounds.{name}[{i}][{j}]"
                up, lo, w = b["upper"][i][j], b["lower"][i][j], b["witness"][i][j]
                r.require(0 <= lo <= up, f"{where}: need 0 <= lower <= upper, got {lo!r}, {up!r}")
                r.require(b["gap"][i][j] == up - lo, f"{where}: gap {b['gap'][i][j]!r} != upper - lower")
                if r.require(_in_box(w, real_box), f"{where}: witness {w} outside the box"):
                    _value_check(r, where, up, lo, arm.matrices(w)[name][i][j], b["status"][i][j])
    b = bounds["delta_G_norm2"]
    where = "bounds.delta_G_norm2"
    r.require(0 <= b["lower"] <= b["upper"], f"{where}: need 0 <= lower <= upper")
    r.require(b["gap"] == b["upper"] - b["lower"], f"{where}: gap != upper - lower")
    if r.require(_in_box(b["witness"], real_box), f"{where}: witness {b['witness']} outside the box"):
        _value_check(r, where, b["upper"], b["lower"], arm.matrices(b["witness"])["delta_G_norm2"], b["status"])


def _inner_floats(lo: Fraction, hi: Fraction, n: int) -> list[float]:
    """n floats in [lo, hi] (exact rationals), ends rounded inwards."""
    a, b = float(lo), float(hi)
    a = a if Fraction(a) >= lo else math.nextafter(a, math.inf)
    b = b if Fraction(b) <= hi else math.nextafter(b, -math.inf)
    if n == 1 or a == b:
        return [a]
    return sorted({min(max(a + (b - a) * k / (n - 1), a), b) for k in range(n)})


def _spot_check(doc, arm: PointMassArm, real_box, r: _Report) -> None:
    """Refutation only: no stored upper bound may be provably exceeded at points of the real box.

    A grid (corners included) catches a bound edited below the worst case, or a box edited larger than the one
    bounded; passing it proves nothing about the sup (that is the interval computation, see ``--rederive``).
    """
    axes = [_inner_floats(lo, hi, n) for (lo, hi), n in zip(real_box, SPOT_GRID, strict=True)]
    bounds = doc["bounds"]
    worst: dict[str, tuple] = {}
    for x in ((a, b, c) for a in axes[0] for b in axes[1] for c in axes[2]):
        mats = arm.matrices(x)
        for name in MATRIX_BOUNDS:
            for i in range(2):
                for j in range(2):
                    if abs(mats[name][i][j]) > arb(bounds[name]["upper"][i][j]):
                        worst.setdefault(f"{name}[{i}][{j}]", x)
        if abs(mats["delta_G_norm2"]) > arb(bounds["delta_G_norm2"]["upper"]):
            worst.setdefault("delta_G_norm2", x)
    for where, x in worst.items():
        r.require(False, f"bounds.{where}: the stored upper bound is exceeded at x = {list(x)} in the box")


def _paper_B(doc, arm: PointMassArm, real_box, r: _Report):
    """Check the paper_procedure numbers against a rigorous evaluation; return the B they imply (floats)."""
    pp = doc["paper_procedure"]
    w = pp["witness"]
    r.require(_in_box(w, real_box), f"paper_procedure.witness {w} outside the box")
    mats = arm.matrices(w, q2_for_M_o=arb.pi() / 2)
    M_o = [[abs(v) for v in row] for row in mats["M_o"]]
    B = []
    for i in range(2):
        row = []
        for j in range(2):
            for key, value in (("delta_G", mats["delta_G"][i][j]), ("M_inv_abs", abs(mats["M_inv"][i][j]))):
                stored = pp[key][i][j]
                r.require(abs(value - stored) < PAPER_REL_TOL * max(1.0, abs(stored)),
                          f"paper_procedure.{key}[{i}][{j}] = {stored!r}, evaluation gives {value.str(15)}")
            row.append(sum(abs(arb(pp["delta_G"][i][k])) * M_o[k][j] for k in range(2)))
        B.append(row)
    return B


def _check_xi(doc, arm: PointMassArm, real_box, r: _Report) -> dict[str, bool | None]:
    xi, bounds = doc["xi"], doc["bounds"]
    tau = doc["gains"]["tau"]
    _check_tau(doc, r)
    paper_B = _paper_B(doc, arm, real_box, r)
    holds = {}
    for f in FORMULATIONS:
        e, where = xi[f], f"xi.{f}"
        B = e["B"]
        if f in SOUND_BOUND:
            r.require(B == bounds[SOUND_BOUND[f]]["upper"], f"{where}.B is not bounds.{SOUND_BOUND[f]}.upper")
        else:
            for i in range(2):
                for j in range(2):
                    r.require(abs(paper_B[i][j] - B[i][j]) < B_REL_TOL * max(1.0, abs(B[i][j])),
                              f"{where}.B[{i}][{j}] = {B[i][j]!r} is not |dG(w)| |Mo(pi/2)| = "
                              f"{paper_B[i][j].str(15)}")
        holds[f], holds[f + ".tau"] = _check_xi_entry(r, where, e, B, tau)
    return holds


def _check_gains(doc, holds, r: _Report) -> None:
    g = doc["gains"]
    spec = doc["spec"]
    r.require(g["M_inv_upper"] == doc["bounds"]["M_inv"]["upper"], "gains.M_inv_upper is not bounds.M_inv.upper")
    r.require(g["c2"] == spec["uncertainty"]["mass"][1], "gains.c2 is not the spec's c2")
    r.require(g["slope"] == spec["controller"]["tanh_slope"], "gains.slope is not the spec's tanh_slope")
    decided_by = _decided_by(holds)
    r.require(g["decided_by"] == decided_by, f"gains.decided_by = {g['decided_by']!r}: the numbers decide "
                                             f"{decided_by!r}")
    chosen = spec["controller"]["formulation"]
    expected = chosen if chosen is not None else decided_by
    r.require(g["default_formulation"] == expected, f"gains.default_formulation = {g['default_formulation']!r}: "
                                                    f"should be {expected!r} (the spec's choice, else decided_by)")
    if "table1" in g["formulations"]:
        _check_table1(doc, g, r)
    else:
        r.require(chosen != "table1", "gains.formulations.table1: missing, but the spec's controller uses it")
    _check_gain_entries(doc, holds, r, FORMULATIONS)


def _check_table1(doc, g, r: _Report) -> None:
    """The Table I entry: B = |printed ΔG|·|Mo(π/2)| to rounding, τI − B, its exact inverse, the exact M-test."""
    t1, where = g["formulations"]["table1"], "gains.formulations.table1"
    printed = doc["paper_procedure"]["table1"]
    arm = PointMassArm(doc["spec"]["arm"]["lengths"], doc["spec"]["arm"]["masses"])
    M_o = arm.M(arm.nominal[0], arm.nominal[1], arb.pi() / 2)
    B = t1["B"]
    for i in range(2):
        for j in range(2):
            want = sum(abs(arb(printed["delta_G"][i][k])) * abs(M_o[k][j]) for k in range(2))
            r.require(abs(want - B[i][j]) < B_REL_TOL * max(1.0, abs(B[i][j])),
                      f"{where}.B[{i}][{j}] = {B[i][j]!r} is not |dG of Table I| |Mo(pi/2)| = {want.str(15)}")
    r.require(t1["M_inv_upper"] == printed["M_inv_abs"], f"{where}.M_inv_upper is not Table I's |M^-1|")
    r.require(t1["matrix"] == exact_float(shifted_identity_minus(B, g["tau"])), f"{where}.matrix is not tau I - B")
    feasible, _ = m_matrix_test(shifted_identity_minus(B, g["tau"]))
    r.require(t1["feasible"] == feasible, f"{where}.feasible should be {feasible}")
    if feasible:
        inv = exact_float(exact_inverse(shifted_identity_minus(B, g["tau"])))
        r.require(t1["inverse"] == inv, f"{where}.inverse is not the exact inverse of tau I - B")
    else:
        r.require(t1["inverse"] is None, f"{where}.inverse must be null when not feasible")


# --------------------------------------------------------------------------------------------------------------
# the maximal-uncertainty claims
# --------------------------------------------------------------------------------------------------------------
def _real_box_at(doc, c) -> list[tuple[Fraction, Fraction]]:
    """The real box |δm_i| ≤ c_i·M̃_i, q2 over the spec's range, in exact rationals."""
    spec = doc["spec"]
    out = []
    for i in range(2):
        half = Fraction(float(c[i])) * Fraction(spec["arm"]["masses"][i])
        out.append((-half, half))
    lo, hi = spec["uncertainty"]["q2"]
    return [*out, (Fraction(lo), Fraction(hi))]


def _lower(ball: arb) -> float:
    """A float ≤ |ball| (0 at least): a value that is attained, rounded down."""
    return max(0.0, math.nextafter(float(abs(ball).lower()), -math.inf))


def _attained(arm: PointMassArm, real_box, name: str) -> list[list[float]]:
    """Values of |``name``| attained in the real box, entry by entry, rounded down.

    Each entry's best point of a grid ((δm1, δm2) corners and centre × uniform q2) is refined along q2 by
    golden-section search, both in binary64; the value returned is the lower end of a ball-arithmetic evaluation
    at the point found, a point of the box, so it is attained (only the search for good points is heuristic:
    it can miss, never overstate).
    """
    masses = [_inner_floats(lo, hi, REFUTE_MASS_GRID) for lo, hi in real_box[:2]]
    qs = _inner_floats(*real_box[2], REFUTE_Q2_GRID)
    best: dict[tuple[int, int], tuple[float, tuple[float, float, float]]] = {}
    for x in ((a, b, q) for a in masses[0] for b in masses[1] for q in qs):
        try:
            mat = arm.float_matrices(x)[name]
        except ZeroDivisionError:  # a singular point: no value there, look elsewhere
            continue
        for i in range(2):
            for j in range(2):
                if abs(mat[i][j]) > best.get((i, j), (-1.0,))[0]:
                    best[(i, j)] = (abs(mat[i][j]), x)
    h = (qs[-1] - qs[0]) / max(len(qs) - 1, 1)
    out = [[0.0, 0.0], [0.0, 0.0]]
    for (i, j), (v, (a, b, q)) in best.items():
        lo, hi = max(qs[0], q - h), min(qs[-1], q + h)

        def value(t, a=a, b=b, i=i, j=j):
            try:
                return abs(arm.float_matrices((a, b, t))[name][i][j])
            except ZeroDivisionError:
                return -1.0

        g = (math.sqrt(5) - 1) / 2
        for _ in range(REFUTE_REFINE_STEPS if hi > lo else 0):
            t1, t2 = hi - g * (hi - lo), lo + g * (hi - lo)
            if value(t1) >= value(t2):
                hi = t2
            else:
                lo = t1
        t = min(max((lo + hi) / 2, qs[0]), qs[-1])
        x = (a, b, t) if value(t) >= v else (a, b, q)
        out[i][j] = _lower(arm.matrices(x)[name][i][j])  # the rigorous value at the point found
    return out


def _claims(e: dict, tau: float, r: _Report, where: str):
    """(name, c, test, τ, next c) of every maximum stored for one formulation; next c is where it is refuted."""
    tol, step = e.get("tol"), e.get("incremental_step")
    for key, v in (("tol", tol), ("incremental_step", step)):
        # a step that is not in (0, 1) would move the refuting probe below c or out of [0, 1)
        if v is not None and not r.require(isinstance(v, int | float) and not isinstance(v, bool) and 0 < v < 1,
                                           f"{where}.{key} = {v!r}: expected a number in (0, 1)"):
            tol, step = (None, step) if key == "tol" else (tol, None)
    out = []
    for key, t in (("uniform", 1.0), ("uniform_tau", tau)):
        s = e[key]
        out.append((key, (s, s), "m_matrix", t, None if tol is None else (s + tol, s + tol)))
    for k, (pt, d) in enumerate(zip(e["frontier"], ray_directions(len(e["frontier"])), strict=True)):
        s = pt[0] if d[0] == 1.0 else pt[1]
        if r.require(list(pt) == [s * d[0], s * d[1]],
                     f"{where}.frontier[{k}] = {pt} is not on ray {k} of {len(e['frontier'])}"):
            nxt = None if tol is None else ((s + tol) * d[0], (s + tol) * d[1])
            out.append((f"frontier[{k}]", (s * d[0], s * d[1]), "m_matrix", 1.0, nxt))
    v = e["incremental"]
    out.append(("incremental", (v, v), "symmetric_pd", 1.0, None if step is None else (v + step, v + step)))
    return out


def check_max_uncertainty(doc, r: _Report, bounds_at=None, paper_at=None) -> dict[str, int] | None:
    """Check the ``max_uncertainty`` section (if any); return how many claims were decided how.

    ``bounds_at(c, name)`` -> (upper, lower) or None, when given, recomputes sound bounds at c (``--rederive``);
    ``paper_at(c, tau, test)`` -> bool re-runs the paper's procedure at c (``--rederive``).
    Counts: ``certified_stored`` (by the stored bounds), ``certified_rederived``, ``not_rederived``, ``refuted``
    (at c + tol, or c + tol ≥ 1), ``undecided`` (marked undecided above and not refuted here), ``paper`` (the
    procedure's answers, not re-checked), ``paper_rerun`` (the procedure re-run passes at each; not above it:
    the procedure is not monotone in c, so one probe above decides nothing).
    """
    mu = doc.get("max_uncertainty")
    if mu is None:
        return None
    counts = dict.fromkeys(("certified_stored", "certified_rederived", "not_rederived", "refuted", "undecided",
                            "paper", "paper_rerun", "no_tol"), 0)
    spec, tau = doc["spec"], doc["gains"]["tau"]
    c_spec = spec["uncertainty"]["mass"]
    arm = PointMassArm(spec["arm"]["lengths"], spec["arm"]["masses"])
    tests = {"m_matrix": m_matrix_test, "symmetric_pd": symmetric_pd_test}
    attained: dict[tuple, list] = {}
    for f in FORMULATIONS:
        e, where = mu[f], f"max_uncertainty.{f}"
        r.require(e.get("tau", tau) == tau, f"{where}.tau = {e.get('tau')!r} is not gains.tau = {tau!r}")
        if f not in SOUND_BOUND:
            claims = _claims(e, tau, r, where)
            if paper_at is None:
                counts["paper"] += len(claims)
                continue
            for key, c, test, t, _ in claims:
                r.require(max(c) == 0 or paper_at(c, t, test) is True,
                          f"{where}.{key} = {c[0]!r}, {c[1]!r}: the paper's procedure, re-run, does not pass there")
                counts["paper_rerun"] += 1
            continue
        name = SOUND_BOUND[f]
        marked = set(e["undecided_at"]) if "undecided_at" in e else None
        for key, c, test, t, nxt in _claims(e, tau, r, where):
            what = f"{where}.{key} = {c[0]!r}" + (f", {c[1]!r}" if c[0] != c[1] else "")
            holds = lambda B, test=test, t=t: tests[test](shifted_identity_minus(B, t))[0]  # noqa: E731
            if not r.require(0 <= min(c) and max(c) < 1, f"{what}: outside [0, 1)"):
                continue
            def attained_at(c, name=name):
                if c not in attained:
                    attained[c] = {}
                if name not in attained[c]:
                    attained[c][name] = _attained(arm, _real_box_at(doc, c), name)
                return attained[c][name]

            # a value claimed certified must not be refuted by values attained at it (cheap, catches a raised c)
            if max(c) > 0 and not r.require(holds(attained_at(c)), f"{what}: claimed certified, but values "
                                                                   "attained in that box refute it"):
                continue
            # certified at c: B = 0 at c = 0; the stored bounds hold for any box inside the spec's
            if max(c) == 0:
                counts["certified_stored"] += 1
            elif c[0] <= c_spec[0] and c[1] <= c_spec[1] and holds(doc["bounds"][name]["upper"]):
                counts["certified_stored"] += 1
            elif bounds_at is not None:
                fresh = bounds_at(c, name)
                if r.require(fresh is not None and holds(fresh[0]),
                             f"{what}: not certified by the sound bounds re-derived at it"):
                    counts["certified_rederived"] += 1
            else:
                counts["not_rederived"] += 1
            # refuted just beyond: values attained in the box at c + tol (monotone: the box only grows)
            if nxt is None:
                counts["no_tol"] += 1
                continue
            if max(nxt) >= 1:
                counts["refuted"] += 1
                continue
            refuted = not holds(attained_at(nxt))
            if not refuted and bounds_at is not None:
                fresh = bounds_at(nxt, name)
                refuted = fresh is not None and not holds(fresh[1])
            if refuted:
                counts["refuted"] += 1
            elif (key in marked) if marked is not None else bool(e.get("undecided")):
                counts["undecided"] += 1
            else:
                r.require(False, f"{what}: not refuted at {list(nxt)} (c + tol), yet not marked undecided"
                                 + ("" if bounds_at is not None else " (--rederive may refute it)"))
    return counts


def _max_uncertainty_note(counts: dict[str, int] | None, rederived: bool) -> str:
    """What the maximal-uncertainty check did and did not do, for the ``valid`` line."""
    if counts is None:
        return "max_uncertainty: none stored"
    parts = [f"{counts['refuted']} refuted at c+tol checked"]
    if counts["undecided"]:
        parts.append(f"{counts['undecided']} undecided above (marked)")
    certified = counts["certified_stored"] + counts["certified_rederived"]
    parts.append(f"{certified} certified" + (" by bounds re-derived at them or the stored ones" if rederived
                                              else " by the stored bounds"))
    if counts["not_rederived"]:
        parts.append(f"{counts['not_rederived']} certified values not re-derived (use --rederive)")
    if counts["no_tol"]:
        parts.append(f"{counts['no_tol']} not refuted (no tol stored)")
    if counts["paper_rerun"]:
        parts.append(f"paper: {counts['paper_rerun']} values re-run by its procedure (pass at c; above c not "
                     "checked: the procedure is not monotone)")
    else:
        parts.append(f"paper: {counts['paper']} values of a procedure, not re-checked (--rederive re-runs it)")
    return "max_uncertainty: " + ", ".join(parts)


def examine(doc: Any, bounds_at=None, paper_at=None) -> tuple[list[str], dict[str, int] | None]:
    """(failures, maximal-uncertainty counts) of a loaded certificate; see :func:`check_certificate`."""
    if isinstance(doc, dict) and doc.get("model") == "chain":
        from . import checkchain

        return checkchain.examine(doc)[0], None
    errors = schema_errors(doc)
    if errors:
        return errors, None
    r = _Report()
    r.require(doc["sha256"] == certificate_hash(doc), "sha256 does not match the content (edited by hand?)")
    r.require(doc["spec_sha256"] == _spec_hash(doc["spec"]), "spec_sha256 does not match the spec")
    arm = PointMassArm(doc["spec"]["arm"]["lengths"], doc["spec"]["arm"]["masses"])
    real_box = _check_box(doc, r)
    _check_bounds(doc, arm, real_box, r)
    _spot_check(doc, arm, real_box, r)
    holds = _check_xi(doc, arm, real_box, r)
    _check_gains(doc, holds, r)
    expected = _expected_verdict(doc, holds)
    r.require(doc["verdict"] == expected, f"verdict {doc['verdict']!r} does not follow from the numbers "
                                          f"(expected {expected!r})")
    counts = check_max_uncertainty(doc, r, bounds_at, paper_at) if not r.failures else None
    return r.failures, counts


def check_certificate(doc: Any) -> list[str]:
    """All failures found in a loaded certificate, one line each; empty when it is valid."""
    return examine(doc)[0]


def rederive(doc: Any) -> list[str]:
    """Recompute the sound bounds of the certificate's spec with :mod:`verify.bounds` (CasADi) and require every
    stored upper bound to be at least the recomputed one: then the stored bounds hold over the whole box, and
    with the exact checks above so does the verdict. One line per failure; empty when confirmed."""
    from .bounds import BoundsError, compute_bounds  # CasADi: only for this optional check
    from .spec import SpecError, spec_from_dict

    try:
        spec = spec_from_dict(doc["spec"])
    except SpecError as exc:
        return [f"spec: {exc}"]
    try:
        fresh = compute_bounds(spec, list(doc["bounds"]))
    except BoundsError as exc:
        return [f"rederive: undecided: {exc}"]
    failures = []
    for name, b in fresh.items():
        stored = doc["bounds"][name]["upper"]
        ours = b.upper.tolist() if hasattr(b.upper, "tolist") else b.upper
        pairs = ([(stored, ours, "")] if name == "delta_G_norm2" else
                 [(stored[i][j], ours[i][j], f"[{i}][{j}]") for i in range(2) for j in range(2)])
        for s_up, f_up, at in pairs:
            if not s_up >= f_up:
                failures.append(f"rederive: bounds.{name}{at}: stored upper {s_up!r} is below the recomputed "
                                f"sound bound {f_up!r}: not confirmed")
    return failures


def bounds_at_rederived(doc: Any):
    """A function (c, name) -> (upper, lower) of sound bounds recomputed with :mod:`verify.bounds` (CasADi) at
    mass uncertainty c for the certificate's spec, or None when undecided within the budget (``--rederive``)."""
    import functools

    from .bounds import BoundsError, compute_bounds  # CasADi: only for this optional check
    from .spec import spec_from_dict

    spec = spec_from_dict(doc["spec"])

    @functools.cache
    def at(c: tuple[float, float], name: str):
        try:
            b = compute_bounds(spec.replace_uncertainty(*c), [name])[name]
        except BoundsError:
            return None
        as_list = lambda m: m.tolist() if hasattr(m, "tolist") else m  # noqa: E731
        return as_list(b.upper), as_list(b.lower)

    return at


def paper_procedure_at(doc: Any):
    """A function (c, tau, test) -> bool: the paper's procedure (:mod:`verify.maxunc`, CasADi) re-run at mass
    uncertainty c for the certificate's spec (``--rederive``)."""
    from .maxunc import SearchSettings, paper_decision
    from .spec import spec_from_dict

    return paper_decision(spec_from_dict(doc["spec"]), SearchSettings())


def _answer(status: str, path: str, failures=(), doc=None, line: str = "", checked=(), not_checked=()) -> dict:
    return {"status": status, "path": path, "failures": list(failures), "checked": list(checked),
            "not_checked": list(not_checked), "line": line,
            "sha256": doc.get("sha256") if isinstance(doc, dict) else None,
            "verdict": doc.get("verdict") if isinstance(doc, dict) else None}


_HELP = """python -m verify.check CERT.json [--rederive] [--margin]: re-verify a certificate from its own numbers.

Checks, without CasADi or cvxpy: the schema; the sha256 and spec_sha256 hashes; the box; every stored bound
against its witness, evaluated rigorously in ball arithmetic (python-flint arb) from an independent closed-form
model; xi = I - B and tau*I - B of each formulation, their M-matrix certificates and the symmetric-PD test in
exact rationals; tau; the gains; the verdict; and a refutation grid over the box (no stored upper bound may be
exceeded). What the stored numbers cannot prove is that each upper bound holds at every point of the box:
--rederive recomputes the sound bounds (imports CasADi) and requires the stored ones to be at least as large.

--margin (n-link certificates) also re-proves each max_uncertainty.<f>.margin from the proof it carries:
the formulation's upper over the box scaled by the margin, from the stored partition scaled, and its x exactly.

--json prints one JSON object (status, failures, checked, not_checked, sha256, verdict, line) instead.

Exit codes: 0 valid, 1 invalid (one line per failure), 2 unreadable or bad arguments (one line on stderr).
"""


def _parser():
    from .args import OneLineParser, command_name  # stdlib only: the checker imports none of the producer

    parser = OneLineParser(prog=command_name("verify.check", "smc-check"), description=_HELP)
    parser.add_argument("cert", metavar="CERT.json", help="the certificate to re-verify")
    parser.add_argument("--rederive", action="store_true",
                        help="also recompute the sound bounds (CasADi) and require the stored ones to cover them")
    parser.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    # opt-in: on arm3 it re-proves two more matrices over 9000 boxes each (measured in the README)
    parser.add_argument("--margin", action="store_true",
                        help="n-link certificates: also re-prove each max_uncertainty.<f>.margin from its proof")
    return parser


def _chain_answer(path: str, doc: dict, again: bool, margin: bool = False) -> tuple[dict, int]:
    """The answer for an n-link certificate: re-proved from its partition by :mod:`verify.checkchain` (with
    ``margin``, also each ``max_uncertainty.<f>.margin`` from its proof)."""
    from . import checkchain  # the chain re-proof (imports this module's helpers)

    info: dict = {}
    try:
        failures, info = checkchain.examine(doc, margin=margin)
        if not failures and again:
            failures = checkchain.rederive(doc)
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError, RecursionError) as exc:
        failures = [f"malformed certificate: {type(exc).__name__}: {exc}"]
    if failures:
        answer = _answer("invalid", path, failures, doc)
        answer["reproof"] = info
        return answer, 1
    checked = ["schema", "hash", "box", "partition covers the box (exact)",
               f"upper bounds re-proved in arb on {info['boxes']} boxes ({info['bisected']} bisected further)",
               "witnesses (arb)", "exact xi algebra", "gains", "verdict"]
    not_checked = []
    if info.get("margin"):
        checked.append("max_uncertainty.margin: its upper re-proved over the scaled box, x exact")
        not_checked.append("max_uncertainty above and probes (the engine's answers above the margin)")
    elif "max_uncertainty" in doc:
        not_checked.append("max_uncertainty.margin (use --margin)" if "margin" not in info
                           else "max_uncertainty (no margin > 0 stored)")
    if again:
        checked.append("bounds re-derived (the producer's engine)")
    line = (f"valid: {path}: verdict {doc['verdict']}, sha256 {doc['sha256'][:16]}...; checked: hash, box, exact "
            f"xi algebra, witnesses (arb); {checkchain.summary(info)}"
            + ("; bounds re-derived" if again else "") + f"; {checkchain.margin_summary(info)}")
    answer = _answer("valid", path, [], doc, line, checked, not_checked)
    answer["reproof"] = info
    return answer, 0


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m verify.check CERT.json [--rederive] [--margin] [--json]``; exit 0 valid, 1 invalid,
    2 unreadable."""
    args = _parser().parse_args(argv)
    path, as_json, again = args.cert, args.json, args.rederive

    def say(answer: dict, code: int) -> int:
        if as_json:
            print(json.dumps(answer, ensure_ascii=True))
        elif answer["status"] == "unreadable":
            print(answer["line"], file=sys.stderr)
        elif answer["failures"]:
            for line in answer["failures"]:
                print(f"invalid: {line}")
        else:
            print(answer["line"])
        return code

    try:
        doc = read_json(path)
    except JSONReadError as exc:
        reason = str(exc)
        return say(_answer("unreadable", path, [reason], line=f"unreadable: {reason}"), 2)
    if isinstance(doc, dict) and doc.get("model") == "chain":
        return say(*_chain_answer(path, doc, again, args.margin))
    counts = None
    try:
        failures, counts = examine(doc)
        if not failures and again:
            failures = rederive(doc)
            if not failures:
                failures, counts = examine(doc, bounds_at_rederived(doc), paper_procedure_at(doc))
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError, RecursionError) as exc:
        failures = [f"malformed certificate: {type(exc).__name__}: {exc}"]
    if failures:
        return say(_answer("invalid", path, failures, doc), 1)
    checked = ["schema", "hash", "box", "witnesses (arb)", "exact xi algebra", "refutation grid", "verdict"]
    not_checked = []
    if again:
        checked.append("bounds re-derived")
    else:
        not_checked.append("bounds hold over the whole box (use --rederive)")
    note = _max_uncertainty_note(counts, again)
    if counts is not None:
        checked.append("max_uncertainty")
        if counts["not_rederived"]:
            not_checked.append("max_uncertainty certified values (use --rederive)")
        if not counts["paper_rerun"]:
            not_checked.append("max_uncertainty of paper (a procedure; --rederive re-runs it)")
    line = (f"valid: {path}: verdict {doc['verdict']}, sha256 {doc['sha256'][:16]}...; checked: hash, exact xi "
            f"algebra, witnesses (arb), refutation grid" + ("; bounds re-derived" if again else
                                                              "; bounds not re-derived (use --rederive)")
            + f"; {note}")
    return say(_answer("valid", path, [], doc, line, checked, not_checked), 0)


if __name__ == "__main__":
    sys.exit(main())
