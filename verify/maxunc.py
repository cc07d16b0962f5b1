"""Maximal allowable uncertainty of each formulation of ξ: uniform c, the (c1, c2) frontier, the paper's loop.

For a formulation f and a box c = (c1, c2) (|δm_i| ≤ c_i·M̃_i, q2 over the spec's range) the question is whether
τI − B_f(c) is a nonsingular M-matrix (τ = 1: the paper's analysis; τ < 1: the smoothed law, reported beside).

Decisions for the sound formulations (``separated``, ``product``) are proofs either way:

* **certified** when τI − B_upper(c) passes the exact 2×2 M-matrix test (:mod:`verify.exact`; for 2×2
  Z-matrices it is equivalent to the LP certificate of :mod:`verify.xi`, and decided in rationals);
* **refuted** when τI − B_attained fails it, where B_attained holds values the box attains: each entry's value
  at a point of the real box, evaluated in ball arithmetic (:func:`verify.enclose.arb_values` on the chain
  model of :mod:`verify.chain`), or the lower bounds of branch and bound;
* otherwise **undecided**, counted as not certified (the maxima reported are certified values).

Reuse: the sups grow with the box, so the certified set is downward closed. An upper bound computed for a box
c' ≥ c (componentwise) is valid for c, and values attained in a box c' ≤ c are attained in c: every decision
first consults the boxes already bounded. Points well inside or outside are bounded at a loose ``rel_tol``; only
near the boundary (as a dense float grid places it) the spec's tolerance is used. The grid is a guide only: it
places the first probes of each search, it never decides.

Searches, all on [0, 1) (c = 1 would allow a zero mass): along each ray c = s·d (max_i d_i = 1) the boundary is
bracketed between a certified s and a refuted or undecided s to ``tol`` by probing the grid's estimate ± tol/2,
then galloping and bisection. ``uniform`` is the ray d = (1, 1). ``incremental`` runs the paper's three-step
algorithm as written: c1 = c2 = step, 2·step, ... (step = 0.01, the resolution of the paper's 27 %) while the
symmetric part of ξ is positive definite (the paper's test in step 3); the answer is the last c that passed.

The ``paper`` formulation (Mo frozen at q2 = π/2, B from the maximiser of ‖ΔG‖₂) is a procedure, not a bound:
its decisions are evaluations of that procedure at each c (the maximiser from branch and bound at a loose
tolerance; where the grid's answer is clear by ``clear_margin``, the grid maximiser), and no monotonicity is
assumed for it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .bounds import BoundsError, box_of, compute_bounds
from .certificate import ray_directions
from .chain import inertia_basis
from .enclose import arb_values
from .exact import m_matrix_test, shifted_identity_minus, symmetric_pd_test
from .spec import FORMULATIONS, Spec
from .xi import SOUND_BOUND, paper_procedure, safe_tau

__all__ = ["SearchSettings", "grid_B", "max_uncertainty", "paper_decision"]

PAPER_Q2 = math.pi / 2
_TESTS = {"m_matrix": m_matrix_test, "symmetric_pd": symmetric_pd_test}


@dataclass(frozen=True)
class SearchSettings:
    """How the maxima are searched."""

    tol: float = 1e-4  # width of the final bracket on s (on c for the uniform search)
    rays: int = 16  # frontier rays, angles evenly spaced in [0, π/2] (the axes included)
    step: float = 0.01  # the paper's increment in the incremental algorithm
    coarse_rel_tol: float = 1e-3  # branch-and-bound tolerance where the grid says the decision is clear
    clear_margin: float = 0.02  # "clear": the grid's spectral radius of B is this far (relative) from τ
    paper_rel_tol: float = 1e-2  # branch-and-bound tolerance on ‖ΔG‖₂ for the paper's maximiser
    grid: tuple[int, int, int] = (3, 3, 181)  # guide grid over (δm1, δm2, q2)


# --------------------------------------------------------------------------------------------------------------
# the float grid (a guide; also the baseline of bench/certificate.py)
# --------------------------------------------------------------------------------------------------------------
def _M(L, m1, m2, q2):
    """Entries (m11, m12, m22) of the point-mass M(q2; m), arrays broadcast."""
    L1, L2 = L
    c = np.cos(q2)
    return (L1**2 * (m1 + m2) + L2**2 * m2 + 2 * L1 * L2 * m2 * c, L2**2 * m2 + L1 * L2 * m2 * c,
            L2**2 * m2 + 0 * c)


def _inv(a, b, d):
    """Inverse of the symmetric [[a, b], [b, d]] as entries (a', b', d')."""
    det = a * d - b * b
    return d / det, -b / det, a / det


def grid_B(spec: Spec, c: tuple[float, float], formulation: str, grid=(3, 3, 181)):
    """B of ``formulation`` over a float grid of the box c: (B, points), points[i, j] the argmax of entry ij.

    For ``paper``: B = |ΔG(w)|·|Mo(π/2)| at the grid maximiser w of ‖ΔG‖₂ (Mo frozen), points all w.
    Not sound (a grid misses the sup between its points): a guide and a baseline, never a proof.
    """
    L, (M1, M2) = spec.arm.lengths, spec.arm.masses
    box = box_of(spec.replace_uncertainty(*c))
    axes = [np.linspace(box.inner_lo[k], box.inner_hi[k], n) for k, n in enumerate(grid)]
    d1, d2, q = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
    pts = np.stack([d1, d2, q], -1)
    frozen = formulation == "paper"
    o = _M(L, M1, M2, np.full_like(q, PAPER_Q2) if frozen else q)
    dm = _M(L, d1, d2, q)
    g, go = _inv(*(x + y for x, y in zip(o, dm, strict=True))), _inv(*o)
    a, b, d = (x - y for x, y in zip(g, go, strict=True))  # ΔG, symmetric
    dG = np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)
    Mo = np.stack([np.stack([o[0], o[1]], -1), np.stack([o[1], o[2]], -1)], -2)
    if frozen:
        norm = np.abs((a + d) / 2) + np.sqrt(((a - d) / 2) ** 2 + b * b)  # ‖ΔG‖₂ of a symmetric 2×2
        w = int(np.argmax(norm))
        return np.abs(dG[w]) @ np.abs(Mo[w]), np.broadcast_to(pts[w], (2, 2, 3)).copy()
    vals = (np.abs(dG @ Mo) if formulation == "product" else np.abs(dG) @ np.abs(Mo)).reshape(len(q), 4)
    arg = vals.argmax(0)
    return vals.max(0).reshape(2, 2), pts[arg].reshape(2, 2, 3)


def _grid_value(B: np.ndarray, test: str) -> float:
    """The float v with "τI − B passes ``test``" iff v < τ: ρ(B) for the M-matrix test (B ≥ 0), λmax of the
    symmetric part of B for positive definiteness."""
    if test == "m_matrix":
        tr, det = B[0, 0] + B[1, 1], B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
    else:
        off = (B[0, 1] + B[1, 0]) / 2
        tr, det = B[0, 0] + B[1, 1], B[0, 0] * B[1, 1] - off * off
    return tr / 2 + math.sqrt(max(tr * tr / 4 - det, 0.0))


# --------------------------------------------------------------------------------------------------------------
# decisions with reuse
# --------------------------------------------------------------------------------------------------------------
class _Oracle:
    def __init__(self, spec: Spec, settings: SearchSettings):
        self.spec, self.settings = spec, settings
        # the producer's own rigorous point values (python-flint arb on its chain model), not the checker's
        self.basis = inertia_basis(spec.arm)
        self.sound: dict[str, list[tuple[tuple[float, float], np.ndarray, np.ndarray]]] = {f: [] for f in SOUND_BOUND}
        self.paper: dict[tuple[float, float], np.ndarray] = {}
        self.bb_calls = 0

    def _bounds(self, c, names, rel_tol=None, q2_for_M_o=None):
        self.bb_calls += 1
        tol = {} if rel_tol is None else {"rel_tol": rel_tol, "abs_tol": rel_tol}
        # The paper's procedure needs only the maximiser; a sound bound must be finite (else BoundsError).
        return compute_bounds(self.spec.replace_uncertainty(*c), names, q2_for_M_o=q2_for_M_o,
                              require_finite=q2_for_M_o is None, **tol)

    def _attained(self, f: str, c, points: np.ndarray) -> np.ndarray:
        """Rigorous lower values of B_f(c): entry ij at points[i, j] (in the real box), rounded down."""
        B = np.zeros((2, 2))
        for i in range(2):
            for j in range(2):
                dm1, dm2, q2 = points[i, j]  # the paper's box point; the basis keeps (m1, m2) and q = (q2,)
                ball = arb_values(self.basis, [q2], [dm1, dm2])[SOUND_BOUND[f]][i][j]
                B[i, j] = max(0.0, math.nextafter(float(abs(ball).lower()), -math.inf))
        return B

    def paper_B(self, c) -> np.ndarray:
        c = (float(c[0]), float(c[1]))
        if c not in self.paper:
            spec = self.spec.replace_uncertainty(*c)
            # only the maximiser w matters here, so a loose tolerance on ‖ΔG‖₂ suffices
            pb = self._bounds(c, ["delta_G_norm2"], self.settings.paper_rel_tol, q2_for_M_o=PAPER_Q2)
            self.paper[c] = paper_procedure(spec, pb, table1=False)[0]
        return self.paper[c]

    def decide(self, f: str, c, tau: float, test: str = "m_matrix") -> bool | None:
        """True certified, False refuted, None undecided (for ``paper``: the procedure's answer)."""
        ok = _TESTS[test]
        holds = lambda B: ok(shifted_identity_minus(B, tau))[0]  # noqa: E731
        B_grid, points = grid_B(self.spec, c, f, self.settings.grid)
        clear = abs(_grid_value(B_grid, test) - tau) > self.settings.clear_margin * tau
        if f == "paper":  # a procedure, not a bound: the grid maximiser answers where the answer is clear
            return holds(B_grid) if clear else holds(self.paper_B(c))
        for c_seen, upper, lower in self.sound[f]:
            if c_seen[0] >= c[0] and c_seen[1] >= c[1] and holds(upper):
                return True
            if c_seen[0] <= c[0] and c_seen[1] <= c[1] and not holds(lower):
                return False
        if not holds(self._attained(f, c, points)):
            return False
        for rel_tol in ((self.settings.coarse_rel_tol, None) if clear else (None,)):
            try:
                b = self._bounds(c, [SOUND_BOUND[f]], rel_tol)[SOUND_BOUND[f]]
            except BoundsError:
                return None  # no finite sound bound within the budget: undecided
            self.sound[f].append(((float(c[0]), float(c[1])), np.asarray(b.upper), np.asarray(b.lower)))
            if holds(b.upper):
                return True
            if not holds(b.lower):
                return False
        return None


def paper_decision(spec: Spec, settings: SearchSettings) -> Callable[[tuple[float, float], float, str], bool]:
    """The paper's procedure as the searches decide it: (c, τ, test) -> whether τI − B_paper(c) passes
    ``test`` (``verify.check --rederive`` re-runs it at each maximum stored)."""
    oracle = _Oracle(spec, settings)
    return lambda c, tau, test="m_matrix": oracle.decide("paper", c, tau, test) is True


# --------------------------------------------------------------------------------------------------------------
# searches
# --------------------------------------------------------------------------------------------------------------
def _bracket(decide: Callable[[float], bool | None], guess: float, tol: float) -> tuple[float, bool]:
    """Largest certified s in [0, 1) to ``tol``: (s, whether an undecided probe bounded the search).

    s = 0 is certified (B = 0) and s = 1 is excluded. Probes: guess ∓ tol/2, then galloping from the side that
    moved last, then bisection.
    """
    lo, hi, undecided = 0.0, 1.0, False
    probes = [guess - tol / 2, guess + tol / 2]
    last, step = None, tol
    while hi - lo > tol:
        if probes:
            p = probes.pop(0)
            if not lo < p < hi:
                continue
        elif last is True:
            p = min(lo + step, (lo + hi) / 2)
        elif last is False:
            p = max(hi - step, (lo + hi) / 2)
        else:
            p = (lo + hi) / 2
        step *= 2
        d = decide(p)
        if d is True:
            lo = p
        else:
            hi, undecided = p, undecided or d is None
        last = d is True
    return lo, undecided


def _grid_guess(spec: Spec, f: str, direction, tau: float, tol: float, grid, test: str = "m_matrix") -> float:
    """Where the float grid puts the boundary on the ray (bisection to tol, float tests)."""
    def passes(s):
        return _grid_value(grid_B(spec, (s * direction[0], s * direction[1]), f, grid)[0], test) < tau

    lo, hi = 0.0, 1.0
    while hi - lo > tol:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if passes(mid) else (lo, mid)
    return (lo + hi) / 2


def _incremental(oracle: _Oracle, f: str, guess: float) -> tuple[float, bool]:
    """The paper's loop: c = step, 2·step, ... while the symmetric part of ξ is PD: (the last c that passed,
    whether the loop stopped at an undecided step rather than a refuted one)."""
    step = oracle.settings.step
    if f in SOUND_BOUND:  # one bound near the end certifies every earlier step (downward closed)
        k = int(guess / step)
        if k >= 1:
            oracle.decide(f, (k * step, k * step), 1.0, "symmetric_pd")
    last, k = 0.0, 1
    while k * step < 1:
        c = round(k * step, 12)
        d = oracle.decide(f, (c, c), 1.0, "symmetric_pd")
        if d is not True:
            return last, d is None
        last, k = c, k + 1
    return last, False


def max_uncertainty(spec: Spec, rays: int = 16, tol: float = 1e-4, progress: bool = False,
                    settings: SearchSettings | None = None) -> dict:
    """Maximal allowable uncertainty of each formulation (the certificate's ``max_uncertainty`` section).

    Parameters
    ----------
    spec : Spec
        The design; its uncertainty is ignored (the search sets it).
    rays, tol : int, float
        Frontier rays and bracket width (override ``settings``).
    progress : bool
        Show a rich progress bar when stderr is a terminal.

    Returns
    -------
    dict
        Per formulation: ``uniform`` (c1 = c2 = c, τ = 1), ``uniform_tau`` (same for τ of the spec),
        ``incremental`` (the paper's loop), ``frontier`` ([[c1, c2], ...] certified, one per ray), and
        ``tau``, ``incremental_step``, ``tol`` (each maximum c is certified and c + tol is not: refuted, or
        undecided), ``undecided_at`` (the maxima whose search an undecided probe ended, e.g. ``"uniform"``,
        ``"frontier[3]"``: certified lower bounds only) and ``undecided`` (that list is not empty).
    """
    base = settings or SearchSettings()
    st = dataclasses.replace(base, tol=tol, rays=rays)
    tau = safe_tau(spec)
    directions = ray_directions(st.rays)
    total = len(FORMULATIONS) * (len(directions) + 3)
    bar = _progress_bar(progress, total)
    oracle = _Oracle(spec, st)
    out = {}
    with bar:
        for f in FORMULATIONS:
            def along(d, t, f=f):
                guess = _grid_guess(spec, f, d, t, st.tol, st.grid)
                s, und = _bracket(lambda s: oracle.decide(f, (s * d[0], s * d[1]), t), guess, st.tol)
                bar.advance(f)
                return s, und

            uniform, u1 = along((1.0, 1.0), 1.0)
            uniform_tau, u2 = along((1.0, 1.0), tau)
            frontier, undecided_at = [], [k for k, u in (("uniform", u1), ("uniform_tau", u2)) if u]
            for k, d in enumerate(directions):
                s, und = along(d, 1.0)
                frontier.append([s * d[0], s * d[1]])
                undecided_at += [f"frontier[{k}]"] if und else []
            pd_guess = _grid_guess(spec, f, (1.0, 1.0), 1.0, st.step / 10, st.grid, "symmetric_pd")
            incremental, und = _incremental(oracle, f, pd_guess)
            undecided_at += ["incremental"] if und else []
            bar.advance(f)
            out[f] = {"uniform": uniform, "uniform_tau": uniform_tau, "incremental": incremental,
                      "frontier": frontier, "tau": tau, "incremental_step": st.step, "tol": st.tol,
                      "undecided": bool(undecided_at), "undecided_at": undecided_at}
    return out


class _progress_bar:  # noqa: N801 (a context manager used like a function)
    """A rich progress bar on a terminal, or nothing."""

    def __init__(self, enabled: bool, total: int):
        self.bar = None
        if enabled and sys.stderr.isatty():
            from rich.progress import Progress

            self.bar = Progress(transient=True)
            self.task = self.bar.add_task("maximal uncertainty", total=total)

    def __enter__(self):
        if self.bar is not None:
            self.bar.start()
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()

    def advance(self, label: str = "") -> None:
        if self.bar is not None:
            self.bar.update(self.task, advance=1, description=f"maximal uncertainty: {label}")
