"""ξ in three formulations, its convex certificates, the minimal gains and the certificate's verdict.

Formulations (paper Section III, eq 22 and Remark 2), each ξ = I − B with B ≥ 0 entrywise:

``paper``
    The procedure as printed: G = Mo⁻¹ at q2 = π/2, ΔG from eq (12) at the point w of the box that maximises
    ‖ΔG‖₂, B = |ΔG(w)|·|Mo(π/2)|. A point value, not a bound: reported, never decides the verdict.
``separated``
    B = sup over the box of |ΔG(q2, δ)|·|Mo(q2)| (sound upper bound, Mo at the actual elbow angle).
``product``
    B = sup over the box of |ΔG(q2, δ)·Mo(q2)| (sound upper bound; the tightest form of the same inequality).

Conditions checked for each ξ, and for τI − B (the smoothed law tanh(slope·s) delivers at least τ·K outside
the boundary layer):

* **M-matrix** (the correct condition for K ≥ ξ⁻¹|φ̂| to be feasible with ξ⁻¹ ≥ 0): an LP finds x with
  ξx ≥ 1 (cvxpy; Clarabel, then HiGHS, then SCS). Only a clean ``optimal`` status counts, and then x is
  re-checked in exact rational arithmetic from the stored floats (:mod:`verify.exact`): the result rests on
  that check, not on solver tolerances. A refutation is exact too (the 2×2 test a11 > 0, a22 > 0, det > 0).
  If the solvers fail and the exact test does not refute, the answer is ``None`` (undecided).
* **symmetric part positive definite** (the paper's Remark 2): an SDP gives the margin t = max t s.t.
  (ξ + ξᵀ)/2 ⪰ tI; the exact 2×2 Sylvester test decides ``holds``. For a Z-matrix, PD of the symmetric part
  implies the M-matrix property but not conversely; :func:`compare_conditions` states where they differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from .exact import (
    check_m_certificate,
    exact_float,
    exact_inverse,
    m_matrix_test,
    shifted_identity_minus,
    symmetric_pd_test,
)
from .gains import LAW
from .paper import PAPER_Q2_FOR_M_O, TABLE1, is_paper_design, table1_B
from .spec import FORMULATIONS, Spec

__all__ = [
    "FORMULATIONS",
    "SOUND_BOUND",
    "m_matrix",
    "symmetric_pd",
    "compare_conditions",
    "formulation_entry",
    "paper_procedure",
    "MinimalGains",
    "minimal_gains",
    "bound_matrices",
    "safe_tau",
    "certify",
]

#: Which bound of :func:`verify.bounds.compute_bounds` is B for each sound formulation.
SOUND_BOUND = {"separated": "abs_delta_G_abs_M_o", "product": "delta_G_M_o"}

#: Table I of the paper as printed (4 digits).
LP_SOLVERS = ("CLARABEL", "HIGHS", "SCS")
SDP_SOLVERS = ("CLARABEL", "SCS")
# Headroom when rescaling the LP's x so that ξx ≥ 1 holds exactly despite the solver's tolerance; a relative
# change of 1e-9 is far above binary64 rounding and far below anything a user reads.
_RESCALE = 1.0 + 1e-9


def _solve(problem: cp.Problem, solver: str) -> str:
    """Solve and return cvxpy's status; a solver error becomes the status ``solver_error``.

    One place for every solve, so a test can force a failure by replacing it.
    """
    try:
        problem.solve(solver=solver, verbose=False)
    except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
        return f"solver_error: {type(exc).__name__}"
    return str(problem.status)


def _as_array(B) -> np.ndarray:
    B = np.asarray(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != B.shape[1] or not np.all(np.isfinite(B)):
        raise ValueError(f"B must be a finite square matrix, got {B.tolist()}")
    return B


# ----------------------------------------------------------------------------------------------------------
# the two conditions
# ----------------------------------------------------------------------------------------------------------
def _lp_candidate(A: np.ndarray, exact_A, refuted: bool) -> tuple[list[float] | None, list[str]]:
    """x from the LP min 1ᵀx s.t. Ax ≥ 1, x ≥ 0 that passes the exact check, and the statuses met on the way.

    The next solver is tried unless this one gave such an x, or answered a clean ``infeasible`` that the exact
    test confirms (``refuted``).
    """
    statuses = []
    for solver in LP_SOLVERS:
        x = cp.Variable(A.shape[0])
        problem = cp.Problem(cp.Minimize(cp.sum(x)), [A @ x >= 1, x >= 0])
        status = _solve(problem, solver)
        statuses.append(f"{solver}: {status}")
        if status == "infeasible" and refuted:
            break
        if status != "optimal" or x.value is None or not np.all(np.isfinite(x.value)):
            continue
        cand = np.asarray(x.value, dtype=float)
        if np.any(cand <= 0):
            continue
        # Solvers meet ξx ≥ 1 only to a tolerance; the certificate is scale-free, so rescale by the worst row.
        worst = float(np.min(A @ cand))
        if worst <= 0:
            continue
        cand = [float(v) * _RESCALE / worst for v in cand]
        ok, _ = check_m_certificate(exact_A, cand)
        if ok:
            return cand, statuses
        statuses[-1] += " (x failed the exact check)"
    return None, statuses


def m_matrix(B, tau: float = 1.0) -> dict:
    """Is τI − B a nonsingular M-matrix? LP certificate, re-checked exactly; exact refutation otherwise.

    Parameters
    ----------
    B : (n, n) array_like of float, entrywise ≥ 0
        The bound matrix as stored (its floats are the numbers certified).
    tau : float
        1 for ξ itself; τ < 1 for the smoothed law outside the boundary layer.

    Returns
    -------
    dict
        ``holds`` (True: x certifies; False: exact refutation; None: undecided), ``x`` (the certificate or
        None), ``status`` (solver statuses met), ``reason`` (one line).
    """
    A = _as_array(B)
    exact_A = shifted_identity_minus(A, tau)
    A_float = np.array(exact_float(exact_A))
    is_m, why = m_matrix_test(exact_A)
    x, statuses = _lp_candidate(A_float, exact_A, refuted=not is_m)
    status = "; ".join(statuses)
    if x is not None:
        if not is_m:  # mathematically impossible: an x > 0 with Ax ≥ 1 makes a Z-matrix an M-matrix
            raise AssertionError(f"exact checks disagree on {A.tolist()}: LP certificate passes, {why}")
        return {"holds": True, "x": x, "status": status,
                "reason": f"x = [{', '.join(repr(v) for v in x)}] > 0 with xi x >= 1, checked exactly"}
    if not is_m:
        return {"holds": False, "x": None, "status": status, "reason": f"not an M-matrix: {why}"}
    return {"holds": None, "x": None, "status": status,
            "reason": f"undecided: no LP certificate survives the exact check ({status}); exact test: {why}"}


def symmetric_pd(B, tau: float = 1.0) -> dict:
    """Is the symmetric part of τI − B positive definite? SDP margin reported, exact Sylvester test decides.

    Returns
    -------
    dict
        ``holds`` (bool, from the exact test), ``margin`` (the SDP's t = λmin of the symmetric part, or None
        when no solver succeeded cleanly), ``status``.
    """
    A = _as_array(B)
    exact_A = shifted_identity_minus(A, tau)
    holds, why = symmetric_pd_test(exact_A)
    A_float = np.array(exact_float(exact_A))
    S = (A_float + A_float.T) / 2
    margin, statuses = None, []
    for solver in SDP_SOLVERS:
        t = cp.Variable()
        problem = cp.Problem(cp.Maximize(t), [S - t * np.eye(S.shape[0]) >> 0])
        status = _solve(problem, solver)
        statuses.append(f"{solver}: {status}")
        if status == "optimal" and t.value is not None and math.isfinite(float(t.value)):
            margin = float(t.value)
            break
    status = "; ".join(statuses) + f"; exact: {why}"
    if margin is not None and abs(margin) > 1e-9 and (margin > 0) != holds:
        status += "; note: SDP margin sign differs from the exact test (the exact test decides)"
    return {"holds": holds, "margin": margin, "status": status}


def compare_conditions(m: dict, pd: dict) -> dict:
    """Where the M-matrix condition (correct) and the symmetric-PD condition (Remark 2) agree or not.

    Returns
    -------
    dict
        ``agree`` (bool, or None when the M-matrix test is undecided) and ``note`` (a plain sentence).
    """
    if m["holds"] is None:
        return {"agree": None, "note": "M-matrix condition undecided; symmetric part "
                                       + ("is" if pd["holds"] else "is not") + " positive definite"}
    if m["holds"] and pd["holds"]:
        return {"agree": True, "note": "both hold: xi is a nonsingular M-matrix and its symmetric part is PD"}
    if not m["holds"] and not pd["holds"]:
        return {"agree": True, "note": "neither holds: no feasible K, and the symmetric part is not PD"}
    if m["holds"]:
        return {"agree": False, "note": "M-matrix holds (K feasible) but the symmetric part is not PD: "
                                        "Remark 2's test rejects a feasible design"}
    return {"agree": False, "note": "symmetric part is PD but xi is not an M-matrix: impossible for a "
                                    "Z-matrix (check B >= 0)"}


def formulation_entry(B, tau: float) -> dict:
    """The certificate's ``xi.<formulation>`` section for bound matrix B (ξ = I − B) and the τ variant."""
    A = _as_array(B)
    m = m_matrix(A)
    pd = symmetric_pd(A)
    return {
        "B": A.tolist(),
        "matrix": exact_float(shifted_identity_minus(A)),
        "m_matrix": m,
        "symmetric_pd": pd,
        "conditions": compare_conditions(m, pd),
        "tau": {"value": float(tau), "matrix": exact_float(shifted_identity_minus(A, tau)),
                "m_matrix": m_matrix(A, tau)},
    }


# ----------------------------------------------------------------------------------------------------------
# the paper's procedure
# ----------------------------------------------------------------------------------------------------------
def _M_o(spec: Spec, q2: float) -> np.ndarray:
    from .model import ArmModel  # CasADi: imported where needed only

    return np.array(ArmModel(spec.arm).M_o([0.0, q2]))


def _paper_at(spec: Spec, x) -> tuple[np.ndarray, np.ndarray]:
    """(ΔG, |M⁻¹|) at x with Mo frozen at q2 = π/2, as the paper's Table I reports them."""
    from .bounds import evaluate

    dG = np.asarray(evaluate(spec, "delta_G", x, q2_for_M_o=PAPER_Q2_FOR_M_O), dtype=float)
    M_inv = np.asarray(evaluate(spec, "M_inv", x, q2_for_M_o=PAPER_Q2_FOR_M_O), dtype=float)
    return dG, np.abs(M_inv)


def paper_procedure(spec: Spec, paper_bounds: dict, table1: bool = True) -> tuple[np.ndarray, dict]:
    """B of the ``paper`` formulation and the certificate's ``paper_procedure`` section.

    Parameters
    ----------
    spec : Spec
    paper_bounds : dict
        ``compute_bounds(spec, ["delta_G_norm2"], q2_for_M_o=π/2)``: its witness is the maximiser w of ‖ΔG‖₂.

    Returns
    -------
    B : ndarray (2, 2)
        |ΔG(w)|·|Mo(π/2)|.
    table1 : bool
        Also locate Table I's numbers (False: B only, as the uncertainty search needs).
    section : dict
        witness, ΔG(w), |M⁻¹(w)|, and where in the box Table I's printed ΔG and |M⁻¹| are reproduced: the
        corner (δm1 = ±c1M̃1, δm2 = ±c2M̃2, q2 ∈ {lo, π/2, hi}) closest to them, with the largest absolute
        difference from the printed digits.
    """
    w = np.asarray(paper_bounds["delta_G_norm2"].witness, dtype=float)
    dG, M_inv_abs = _paper_at(spec, w)
    B = np.abs(dG) @ np.abs(_M_o(spec, PAPER_Q2_FOR_M_O))
    if not table1:
        return B, {}
    d1, d2 = (c * m for c, m in zip(spec.uncertainty.mass, spec.arm.masses, strict=True))
    q_lo, q_hi = spec.uncertainty.q2
    q_mid = [PAPER_Q2_FOR_M_O] if q_lo < PAPER_Q2_FOR_M_O < q_hi else []
    best = None
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):
            for q in [q_lo, *q_mid, q_hi]:
                x = [s1 * d1, s2 * d2, q]
                g, mi = _paper_at(spec, x)
                diff = max(float(np.max(np.abs(g - TABLE1["delta_G"]))),
                           float(np.max(np.abs(mi - TABLE1["M_inv_abs"]))))
                if best is None or diff < best[0]:
                    best = (diff, x)
    section = {
        "witness": [float(v) for v in w],
        "delta_G": dG.tolist(),
        "M_inv_abs": M_inv_abs.tolist(),
        "table1": {**TABLE1, "reproduced_at": [float(v) for v in best[1]], "max_abs_diff": best[0]},
    }
    return B, section


# ----------------------------------------------------------------------------------------------------------
# minimal gains (eq 22)
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MinimalGains:
    """The LP's minimal K, the closed form ξτ⁻¹|φ̂|, and whether they agree."""

    K: np.ndarray | None
    closed_form: np.ndarray | None
    status: str
    agree: bool


def minimal_gains(xi_tau, phi_hat) -> MinimalGains:
    """Minimal gains: min 1ᵀK s.t. ξτ K ≥ |φ̂|, K ≥ 0 (eq 22 with τ), checked against ξτ⁻¹|φ̂|.

    For a nonsingular M-matrix ξτ the closed form is feasible and entrywise smallest, so the two must agree
    (relative 1e-6); ``agree`` is False when they do not or when either is missing.
    """
    A = np.asarray(xi_tau, dtype=float)
    phi = np.abs(np.asarray(phi_hat, dtype=float).reshape(A.shape[0]))
    try:
        closed = np.linalg.solve(A, phi)
    except np.linalg.LinAlgError:
        closed = None
    K = cp.Variable(A.shape[0])
    problem = cp.Problem(cp.Minimize(cp.sum(K)), [A @ K >= phi, K >= 0])
    status = "unsolved"
    for solver in LP_SOLVERS:
        status = _solve(problem, solver)
        if status == "optimal" and K.value is not None:
            break
    K_lp = np.asarray(K.value, dtype=float) if status == "optimal" and K.value is not None else None
    agree = (K_lp is not None and closed is not None and bool(np.all(closed >= 0))
             and bool(np.allclose(K_lp, closed, rtol=1e-6, atol=1e-9 * max(1.0, float(np.max(phi))))))
    return MinimalGains(K_lp, closed, status, agree)


# ----------------------------------------------------------------------------------------------------------
# the certificate sections
# ----------------------------------------------------------------------------------------------------------
def bound_matrices(spec: Spec, bounds: dict, paper_bounds: dict) -> tuple[dict, dict]:
    """B of each formulation (upper bounds for the sound ones) and the ``paper_procedure`` section."""
    B_paper, section = paper_procedure(spec, paper_bounds)
    Bs = {"paper": B_paper}
    for f, name in SOUND_BOUND.items():
        Bs[f] = np.asarray(bounds[name].upper, dtype=float)
    return Bs, section


#: The sound formulations, in the order in which they may decide the verdict.
DECIDING = ("product", "separated")


def _verdict(xi: dict, bounds: dict) -> tuple[str, str, str | None]:
    """Certified needs feasible gains for the law as deployed: ξ = I − B *and* τI − B nonsingular M-matrices.

    Returns the verdict, its reason and the formulation that decided it (None unless certified).
    """
    for f in DECIDING:
        m, m_tau = xi[f]["m_matrix"], xi[f]["tau"]["m_matrix"]
        if m["holds"] is True and m_tau["holds"] is True:
            return "certified", (f"{f}: xi = I - B and tau I - B (tau = {xi[f]['tau']['value']!r}) are nonsingular "
                                 f"M-matrices ({m['reason']})"), f
    # Refute with what the box attains: τI − lower(product) not an M-matrix means the true sup fails too (the
    # M-matrix property is monotone), and so does every bound above it, separated included.
    lower = np.asarray(bounds[SOUND_BOUND["product"]].lower, dtype=float)
    for t, label in ((1.0, "xi = I - B"), (xi["product"]["tau"]["value"], "tau I - B")):
        holds, why = m_matrix_test(shifted_identity_minus(lower, t))
        if not holds:
            return "not_certified", (f"product: even the attained lower bounds of sup|dG Mo| (values at the "
                                     f"stored witnesses) give no M-matrix {label}: {why}"), None
    return "undecided", ("no sound formulation certifies both xi and tau I - B and the attained values do not "
                         f"refute: product {xi['product']['m_matrix']['reason']}; "
                         f"tau: {xi['product']['tau']['m_matrix']['reason']}"), None


def safe_tau(spec: Spec) -> float:
    """τ = tanh(slope·δ) rounded down by 4 ulp: float tanh and the product may round up by < 1.5 ulp, and
    the gains must be sized for at most what the smoothed law delivers (:mod:`verify.check` proves it)."""
    tau = spec.controller.tau
    for _ in range(4):
        tau = math.nextafter(tau, 0.0)
    return tau


def _gain_entry(B, tau: float, feasible: bool) -> dict:
    """τI − B, its exact inverse (rounded to nearest) when τI − B is a nonsingular M-matrix, and the flag."""
    return {"matrix": exact_float(shifted_identity_minus(B, tau)),
            "inverse": exact_float(exact_inverse(shifted_identity_minus(B, tau))) if feasible else None,
            "feasible": feasible}


def table1_gains(spec: Spec, tau: float) -> dict:
    """The ``table1`` gain entry: the paper's design exactly as printed, B = |ΔG of Table I|·|Mo(π/2)| and
    |M⁻¹| of Table I in |φ̂| — what the paper's own runs used. One point of the box, 4 digits: no guarantee."""
    B = table1_B(_M_o(spec, PAPER_Q2_FOR_M_O))
    holds, _ = m_matrix_test(shifted_identity_minus(B, tau))
    return {**_gain_entry(B, tau, holds), "B": B.tolist(), "M_inv_upper": TABLE1["M_inv_abs"]}


def _gains_section(spec: Spec, xi: dict, Bs: dict, bounds: dict, decided_by: str | None) -> dict:
    """The ``gains`` section: τI − B and its exact inverse for every formulation in ``xi`` (plus Table I as printed
    for the paper's design), the sound |M⁻¹| bound, and which formulation the controller uses by default."""
    ctl = spec.controller
    tau = safe_tau(spec)
    formulations = {f: _gain_entry(Bs[f], tau, xi[f]["tau"]["m_matrix"]["holds"] is True) for f in xi}
    paper_layout = "paper" in xi  # the two-link certificate (paper class) repeats c2 and carries Table I
    if paper_layout and is_paper_design(spec):
        formulations["table1"] = table1_gains(spec, tau)
    return {
        "tau": float(tau),
        "boundary_layer": float(ctl.delta),
        "slope": float(ctl.tanh_slope),
        **({"c2": float(spec.uncertainty.mass[1])} if paper_layout else {}),
        "decided_by": decided_by,
        "default_formulation": ctl.formulation if ctl.formulation is not None else decided_by,
        "M_inv_upper": np.asarray(bounds["M_inv"].upper, dtype=float).tolist(),
        "formulations": formulations,
        "law": LAW,
        "guarantee": (
            f"Outside the boundary layer |s_i| >= {ctl.delta!r}, where tanh({ctl.tanh_slope!r} |s_i|) >= "
            f"tau = {tau!r}, the law V = -K tanh(slope s) with K = (tau I - B)^-1 |phi_hat| gives "
            "s_i ds_i/dt <= -eta_i |s_i| for every parameter perturbation in the box (and every disturbance "
            "within its bound) and every q in the ranges, "
            "provided B is a sound bound (separated or product) and tau I - B is a nonsingular M-matrix "
            "(formulations[f].feasible). Nothing is claimed inside the layer |s_i| < boundary_layer."
            + (" The paper formulation freezes Mo at q2 = pi/2 and carries no guarantee." if paper_layout else "")
        ),
    }


def sound_sections(spec: Spec, bounds: dict) -> dict:
    """``verdict``, ``verdict_reason``, ``xi`` and ``gains`` from the sound formulations only (any n-link arm).

    ``bounds`` holds at least delta_G_M_o, abs_delta_G_abs_M_o and M_inv (each n×n).
    """
    Bs = {f: np.asarray(bounds[name].upper, dtype=float) for f, name in SOUND_BOUND.items()}
    tau = safe_tau(spec)
    xi = {f: formulation_entry(Bs[f], tau) for f in SOUND_BOUND}
    verdict, reason, decided_by = _verdict(xi, bounds)
    return {"verdict": verdict, "verdict_reason": reason, "xi": xi,
            "gains": _gains_section(spec, xi, Bs, bounds, decided_by)}


def certify(spec: Spec, bounds: dict, paper_bounds: dict) -> dict:
    """The certificate sections ``verdict``, ``verdict_reason``, ``xi``, ``paper_procedure`` and ``gains``.

    Parameters
    ----------
    spec : Spec
    bounds : dict
        ``compute_bounds(spec)`` (at least delta_G_M_o, abs_delta_G_abs_M_o, M_inv).
    paper_bounds : dict
        ``compute_bounds(spec, ["delta_G_norm2"], q2_for_M_o=π/2)``.

    Returns
    -------
    dict
        The verdict is decided by ``product``, else ``separated``; ``paper`` is reported, never decides.
        ``not_certified`` needs an exact refutation from attained values; otherwise ``undecided``.
    """
    Bs, section = bound_matrices(spec, bounds, paper_bounds)
    tau = safe_tau(spec)
    xi = {f: formulation_entry(Bs[f], tau) for f in FORMULATIONS}
    verdict, reason, decided_by = _verdict(xi, bounds)
    return {
        "verdict": verdict,
        "verdict_reason": reason,
        "xi": xi,
        "paper_procedure": section,
        "gains": _gains_section(spec, xi, Bs, bounds, decided_by),
    }

