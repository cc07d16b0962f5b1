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
* refutation only: on a grid of the real box (corners included) no stored upper bound is provably exceeded.

What this cannot prove from the stored numbers alone is that each upper bound holds at *every* point of the
box: that is the interval computation. ``--rederive`` recomputes the sound bounds with :mod:`verify.bounds`
(imports CasADi) and requires every stored upper bound to be at least the recomputed one.

Exit status 0 valid, 1 invalid (one line per failure), 2 unreadable.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from fractions import Fraction
from typing import Any

from flint import arb, ctx

from .certificate import JSONReadError, certificate_hash, read_json
from .exact import (
    check_m_certificate,
    exact_float,
    exact_inverse,
    m_matrix_test,
    shifted_identity_minus,
    symmetric_pd_test,
)
from .schema import schema_errors

__all__ = ["PointMassArm", "check_certificate", "main"]

FORMULATIONS = ("paper", "separated", "product")
SOUND_BOUND = {"separated": "abs_delta_G_abs_M_o", "product": "delta_G_M_o"}
MATRIX_BOUNDS = ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o")
PRECISION_BITS = 200
# paper_procedure holds float evaluations (not bounds) of a matrix that can be nearly singular in a large box:
# they must match a rigorous evaluation to this relative accuracy; B_paper, recomputed from the stored ΔG, to
# rounding (relative 1e-12).
PAPER_REL_TOL = 1e-6
SPOT_GRID = (5, 5, 17)  # points per axis of the refutation grid (δm1, δm2, q2)
B_REL_TOL = 1e-12


# --------------------------------------------------------------------------------------------------------------
# the closed-form point-mass model in ball arithmetic
# --------------------------------------------------------------------------------------------------------------
class PointMassArm:
    """M(q2; m) of paper eq (4) for point masses, and the box quantities, in arb balls."""

    def __init__(self, lengths, masses):
        self.L1, self.L2 = (arb(float(v)) for v in lengths)
        self.nominal = tuple(arb(float(v)) for v in masses)

    def M(self, m1: arb, m2: arb, q2: arb):
        L1, L2, c = self.L1, self.L2, q2.cos()
        m11 = L1 * L1 * (m1 + m2) + L2 * L2 * m2 + 2 * L1 * L2 * m2 * c
        m12 = L2 * L2 * m2 + L1 * L2 * m2 * c
        m22 = L2 * L2 * m2
        return [[m11, m12], [m12, m22]]

    @staticmethod
    def inv(A):
        det = A[0][0] * A[1][1] - A[0][1] * A[1][0]
        return [[A[1][1] / det, -A[0][1] / det], [-A[1][0] / det, A[0][0] / det]]

    @staticmethod
    def mul(A, B):
        return [[A[i][0] * B[0][j] + A[i][1] * B[1][j] for j in range(2)] for i in range(2)]

    def matrices(self, x, q2_for_M_o=None) -> dict[str, list]:
        """All box matrices at x = (δm1, δm2, q2); Mo at ``q2_for_M_o`` when given, else at q2.

        M⁻¹ = (Mo + δM(q2))⁻¹ and ΔG = M⁻¹ − Mo⁻¹, so with Mo frozen these are the paper's G + ΔG and ΔG.
        """
        ctx.prec = PRECISION_BITS
        dm1, dm2, q2 = (arb(float(v)) for v in x)
        M_o = self.M(*self.nominal, q2 if q2_for_M_o is None else arb(q2_for_M_o))
        dM = self.M(dm1, dm2, q2)  # M is linear in the masses: δM = M(q2; δm)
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
            "delta_G_norm2": abs(mean) + _sqrt_nonneg(half * half + dG[0][1] * dG[0][1]),
        }


def _sqrt_nonneg(v: arb) -> arb:
    """√v for a ball around a real known to be ≥ 0 (arb gives NaN when the ball reaches below 0)."""
    if v > 0:
        return v.sqrt()
    top = math.nextafter(float(v.upper().sqrt().upper()) if v.upper() > 0 else 0.0, math.inf)
    return arb(0, top)  # [-top, top] ⊇ [0, √v]


# --------------------------------------------------------------------------------------------------------------
# the checks
# --------------------------------------------------------------------------------------------------------------
class _Report:
    def __init__(self):
        self.failures: list[str] = []

    def require(self, cond: bool, message: str) -> bool:
        if not cond:
            self.failures.append(message)
        return cond


def _spec_hash(spec: dict) -> str:
    # the definition of verify.spec.spec_sha256, applied to the stored dict
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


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


def _value_check(r: _Report, where: str, upper: float, lower: float, value: arb, status: str) -> None:
    """upper ≥ |value| ≥ lower, proved in ball arithmetic (or both 0 for an entry proved identically zero)."""
    v = abs(value)
    if status == "zero":
        r.require(upper == 0.0 and lower == 0.0 and v.contains(0),
                  f"{where}: status zero needs upper = lower = 0 and value 0 at the witness, got {upper!r}, "
                  f"{lower!r}, {v.str(5)}")
        return
    r.require(arb(upper) >= v, f"{where}: upper {upper!r} is not >= the value at the witness {v.str(20)}")
    r.require(arb(lower) <= v, f"{where}: lower {lower!r} is not <= the value at the witness {v.str(20)}")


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


def _check_m(r: _Report, where: str, m: dict, B, tau: float) -> bool | None:
    """Re-check one m_matrix answer exactly; returns the holds value when it stands."""
    A = shifted_identity_minus(B, tau)
    is_m, why = m_matrix_test(A)
    if m["holds"] is True:
        ok, msg = check_m_certificate(A, m["x"]) if m["x"] is not None else (False, "no x stored")
        r.require(ok, f"{where}: holds true but the certificate fails: {msg}")
        return True if ok else None
    if m["holds"] is False:
        r.require(not is_m, f"{where}: holds false but the exact test finds an M-matrix ({why})")
        return False
    return None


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
    ctl = doc["spec"]["controller"]
    delta = ctl["boundary_layer"] if ctl["boundary_layer"] is not None else 3.0 / ctl["tanh_slope"]
    t = (arb(ctl["tanh_slope"]) * arb(delta)).tanh()
    r.require(arb(tau) <= t, f"gains.tau = {tau!r} is not <= tanh(slope * boundary_layer)")
    # ... and no smaller than rounding needs (a few ulp): a smaller tau would refute designs falsely
    r.require(arb(tau) >= t - arb(2.0**-48), f"gains.tau = {tau!r} is below tanh(slope * boundary_layer) "
                                             "by more than rounding")
    r.require(doc["gains"]["boundary_layer"] == delta, "gains.boundary_layer is not the spec's boundary layer")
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
        r.require(e["matrix"] == exact_float(shifted_identity_minus(B)), f"{where}.matrix is not I - B")
        r.require(e["tau"]["value"] == tau, f"{where}.tau.value != gains.tau")
        r.require(e["tau"]["matrix"] == exact_float(shifted_identity_minus(B, tau)),
                  f"{where}.tau.matrix is not tau I - B")
        holds[f] = _check_m(r, f"{where}.m_matrix", e["m_matrix"], B, 1.0)
        holds[f + ".tau"] = _check_m(r, f"{where}.tau.m_matrix", e["tau"]["m_matrix"], B, tau)
        pd, _ = symmetric_pd_test(shifted_identity_minus(B))
        r.require(e["symmetric_pd"]["holds"] == pd, f"{where}.symmetric_pd.holds should be {pd}")
    return holds


def _check_gains(doc, holds, r: _Report) -> None:
    g, xi = doc["gains"], doc["xi"]
    spec = doc["spec"]
    r.require(g["M_inv_upper"] == doc["bounds"]["M_inv"]["upper"], "gains.M_inv_upper is not bounds.M_inv.upper")
    r.require(g["c2"] == spec["uncertainty"]["mass"][1], "gains.c2 is not the spec's c2")
    r.require(g["slope"] == spec["controller"]["tanh_slope"], "gains.slope is not the spec's tanh_slope")
    r.require(g["default_formulation"] == spec["controller"]["formulation"],
              "gains.default_formulation is not the spec's controller.formulation")
    for f in FORMULATIONS:
        gf, where = g["formulations"][f], f"gains.formulations.{f}"
        r.require(gf["matrix"] == xi[f]["tau"]["matrix"], f"{where}.matrix is not xi.{f}.tau.matrix")
        feasible = holds[f + ".tau"] is True
        r.require(gf["feasible"] == feasible, f"{where}.feasible should be {feasible}")
        if feasible:
            inv = exact_float(exact_inverse(shifted_identity_minus(xi[f]["B"], g["tau"])))
            r.require(gf["inverse"] == inv, f"{where}.inverse is not the exact inverse of tau I - B")
        else:
            r.require(gf["inverse"] is None, f"{where}.inverse must be null when not feasible")


def _expected_verdict(doc, holds) -> str:
    # certified: feasible gains for the deployed law, i.e. both I - B and tau I - B are M-matrices
    if any(holds[f] is True and holds[f + ".tau"] is True for f in ("product", "separated")):
        return "certified"
    # the attained values of the product bound refute exactly (at tau = 1 or at tau), or nothing is decided
    lower = doc["bounds"]["delta_G_M_o"]["lower"]
    for t in (1.0, doc["xi"]["product"]["tau"]["value"]):
        attained_is_m, _ = m_matrix_test(shifted_identity_minus(lower, t))
        if not attained_is_m:
            return "not_certified"
    return "undecided"


def check_certificate(doc: Any) -> list[str]:
    """All failures found in a loaded certificate, one line each; empty when it is valid."""
    errors = schema_errors(doc)
    if errors:
        return errors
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
    return r.failures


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


_HELP = """python -m verify.check CERT.json [--rederive]: re-verify a certificate from its own numbers.

Checks, without CasADi or cvxpy: the schema; the sha256 and spec_sha256 hashes; the box; every stored bound
against its witness, evaluated rigorously in ball arithmetic (python-flint arb) from an independent closed-form
model; xi = I - B and tau*I - B of each formulation, their M-matrix certificates and the symmetric-PD test in
exact rationals; tau; the gains; the verdict; and a refutation grid over the box (no stored upper bound may be
exceeded). What the stored numbers cannot prove is that each upper bound holds at every point of the box:
--rederive recomputes the sound bounds (imports CasADi) and requires the stored ones to be at least as large.

Exit codes: 0 valid, 1 invalid (one line per failure), 2 unreadable or bad arguments (one line on stderr).
"""


def _parser():
    from .cli import OneLineParser, command_name  # argparse with one-line errors; no CasADi

    parser = OneLineParser(prog=command_name("verify.check", "smc-check"), description=_HELP)
    parser.add_argument("cert", metavar="CERT.json", help="the certificate to re-verify")
    parser.add_argument("--rederive", action="store_true",
                        help="also recompute the sound bounds (CasADi) and require the stored ones to cover them")
    return parser


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m verify.check CERT.json [--rederive]``; exit 0 valid, 1 invalid, 2 unreadable."""
    args = _parser().parse_args(argv)
    path = args.cert
    try:
        doc = read_json(path)
    except JSONReadError as exc:
        print(f"unreadable: {exc}", file=sys.stderr)
        return 2
    try:
        failures = check_certificate(doc)
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, OverflowError, RecursionError) as exc:
        failures = [f"malformed certificate: {type(exc).__name__}: {str(exc)[:200]}"]
    if not failures and args.rederive:
        failures = rederive(doc)
    if failures:
        for line in failures:
            print(f"invalid: {line}")
        return 1
    how = "; bounds re-derived" if args.rederive else ""
    print(f"valid: {path}: verdict {doc['verdict']}, sha256 {doc['sha256'][:16]}...{how}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
