"""The robust margin of an n-link design: the largest factor by which the whole uncertainty box can be scaled
about the nominal and stay certified (what MATLAB's ``robstab`` calls the stability margin).

Only the inertial parameters enter ξ (the masses, inertias and payload of :func:`verify.chain.inertia_basis`);
friction and disturbance bounds change the gains, not their existence, so they are not scaled here. A probe at
scale s runs the n-link engine on the box with every radius multiplied by s (rounded up) and says

* ``certified`` when τI − B of the formulation is a nonsingular M-matrix, exactly (and ξ = I − B then too);
* ``refuted`` when even the attained values (the lower bounds, at witnesses inside the box) give no M-matrix;
* ``undecided`` otherwise (bounds too loose within the budget).

A certified margin carries its proof (``proof``): an upper B̄(s) of the formulation's matrix at the certified
scale s (the probe's, loosened by half its room to the M-matrix limit, :func:`_loosened`) and a vector x > 0
with (τI − B̄(s))x ≥ 1, checked exactly (then (I − B̄(s))x ≥ 1 too, as τ ≤ 1).
``verify.check`` re-proves B̄(s) over the scaled box from the main partition and re-checks x exactly; the
probe's own partition is not stored (a certificate stays one partition large).

The search brackets the margin between a certified scale and a scale that is refuted or undecided and bisects to
``tol``; the result says which, so an upper end that is only undecided is never printed as the margin. The probes
near the margin are the dear ones (an undecided probe spends the whole box budget: 36 s of arm3's 131 s with
plain bisection from 1), so the search starts from a *hint* (:func:`hint`: where the values attained at the main
run's witnesses, with δπ scaled, times the main bound's looseness at scale 1 reach τ) and gallops from there by
steps of ``tol`` doubling, then bisects. The hint only orders the probes: every scale claimed is a certified
probe, and the bracket closes to ``tol`` as without it (arm3: 7 and 6 probes → 2 and 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .spec import Spec
from .xi import SOUND_BOUND, safe_tau

__all__ = ["hint", "probe", "probe_with_proof", "scaling_margin"]


def probe(spec: Spec, formulation: str, scale: float) -> str:
    """``certified``, ``refuted`` or ``undecided`` for the box scaled by ``scale`` (see the module docstring)."""
    return probe_with_proof(spec, formulation, scale)[0]


def probe_with_proof(spec: Spec, formulation: str, scale: float) -> tuple[str, dict | None]:
    """(outcome, proof) at ``scale``: proof = {``upper``: B̄ n×n, ``x``: n floats} when certified, else None.

    x is the LP certificate of τI − B̄ (:func:`verify.xi.m_matrix`, re-checked exactly there); with no such x
    the probe is ``undecided``: a certified scale must carry what proves it.
    """
    from .bnb import bound_spec, is_m_matrix_bound  # the engine; imported here so that the module stays light
    from .xi import m_matrix

    _is_m = is_m_matrix_bound
    name, tau = SOUND_BOUND[formulation], safe_tau(spec)
    result = bound_spec(spec, scale=scale, stop=lambda U: _is_m(U[name], 1.0) and _is_m(U[name], tau),
                        decide=(name, tau))
    upper = result.bounds[name].upper
    if _is_m(upper, 1.0) and _is_m(upper, tau):
        stored = _loosened(np.asarray(upper, dtype=float), tau)
        cert = m_matrix(stored, tau)
        if cert["holds"] is True:
            return "certified", {"upper": stored.tolist(), "x": list(cert["x"])}
        return "undecided", None
    lower = result.bounds[name].lower
    if np.all(np.isfinite(lower)) and not (_is_m(lower, 1.0) and _is_m(lower, tau)):
        return "refuted", None  # the attained sup of B already fails: so does every sound bound above it
    return "undecided", None


def _loosened(B: np.ndarray, tau: float, share: float = 0.5) -> np.ndarray:
    """B·(1 + share·(τ/ρ(B) − 1)) rounded up: still an upper (≥ B), and τI − it still an M-matrix (exact test).

    The probe stops as soon as it decides, so B is proved by the probe's own partition; the checker re-proves the
    stored upper from the main partition scaled, with its own enclosures, and a little room is what lets it (arm3
    at s = 1.44: with B itself two entries were not re-proved within its bisection budget; with B·1.0027 the
    two boxes concerned took 50 enclosures). Falls back to B where the loosened matrix does not pass.
    """
    from .bnb import is_m_matrix_bound

    rho = _spectral_radius(B)
    if not rho > 0:
        return B
    out = np.nextafter(B * (1 + share * (tau / rho - 1)), np.inf)
    ok = bool(np.all(out >= B)) and is_m_matrix_bound(out, 1.0) and is_m_matrix_bound(out, tau)
    return out if ok else B


def _spectral_radius(B: np.ndarray) -> float:
    """ρ(B) in floats (0 for an empty matrix, inf where an entry is not finite): guesses and loosening only."""
    if B.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(B)))) if np.all(np.isfinite(B)) else math.inf


def _largest_scale(spec: Spec) -> float:
    """Masses and inertias must stay positive: relative radii c·s < 1; the payload may reach 0 (c·s ≤ 1)."""
    unc = spec.uncertainty
    limits = [1.0 / c for c in (*unc.mass, *unc.inertia) if c > 0]
    limits += [1.0 / unc.payload] if unc.payload > 0 else []
    return min(limits) if limits else math.inf


def hint(spec: Spec, formulation: str, bound, tau: float) -> float | None:
    """A guess of the margin from the main run's bound (a MatrixBound at scale 1) of the formulation's matrix.

    L(s) = the matrix's values at the main run's witnesses with their δπ scaled by s (each entry at its own
    witness: attained values, so ρ(L(s)) ≥ τ would refute s), and κ = ρ(B̄)/ρ(L(1)) ≥ 1, how far the engine's
    bound sat above them at scale 1. The guess is the s where κ·ρ(L(s)) = τ: the bounds' looseness is assumed
    to stay while the matrix itself grows as it does (faster than linearly: |ΔG·Mo| ≈ E + E²(I − E)⁻¹). On arm3
    τ/ρ(B̄), which ignores that growth, guessed 1.56 where the margin is 1.45–1.475: three probes undecided on
    the way down, each the whole box budget. None when B̄ or L(1) is not finite or zero (the search then starts
    at 1). Floats only: it orders the probes and proves nothing.
    """
    from .chain import inertia_basis  # the producer's model (imported late: CasADi)
    from .enclose import point_values

    upper = np.asarray(bound.upper, dtype=float)
    if upper.size == 0 or not np.all(np.isfinite(upper)):
        return None
    n = upper.shape[0]
    basis = inertia_basis(spec.arm, spec.uncertainty)
    W = np.array([np.ravel(e.witness) for row in bound.entries for e in row], dtype=float)  # (n², d + p)
    d = W.shape[1] - len(basis.pi_nominal)
    entry = np.arange(n * n)

    def rho_at(s: float) -> float:
        with np.errstate(all="ignore"):
            vals = point_values(basis, W[:, :d], s * W[:, d:])[SOUND_BOUND[formulation]]
        return _spectral_radius(np.abs(vals[entry, entry // n, entry % n]).reshape(n, n))

    rho_B, rho_L = _spectral_radius(upper), rho_at(1.0)
    if not (math.isfinite(rho_L) and rho_L > 0 and rho_B > 0):
        return None
    kappa = max(rho_B / rho_L, 1.0)
    lo, hi = 0.0, _largest_scale(spec) * (1 - 1e-9)
    if kappa * rho_at(hi) < tau:
        return hi
    for _ in range(60):  # bisection on κ·ρ(L(s)) = τ (ρ(L(s)) grows with s)
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if kappa * rho_at(mid) < tau else (lo, mid)
    return lo


def scaling_margin(spec: Spec, formulation: str = "product", tol: float = 0.025,
                   progress: Callable[[str], None] | None = None, start: float | None = None) -> dict:
    """The largest certified scale of the whole inertial-parameter box, to ``tol`` (absolute, on the scale).

    Parameters
    ----------
    start : float, optional
        A guess of the margin (:func:`hint`): the first probe is at ``start − tol/2``, and the search gallops
        from there (steps tol, 2·tol, 4·tol, ... up while certified, down while not) until it brackets the margin,
        then bisects. Default: the first probe at scale 1. It changes which scales are probed, never what a
        result claims.

    Returns
    -------
    dict
        ``margin`` (the largest scale proved certified; 0 when even a tiny box is not), ``above`` (the smallest
        scale probed that is not certified), ``above_status`` (``refuted`` or ``undecided``: only a refuted upper
        end makes the margin exact to ``tol``), ``probes`` (scale -> outcome), ``tol``, and when the margin is
        > 0 ``proof`` (:func:`probe_with_proof` at the margin: B̄ and x).
    """
    say = progress or (lambda _m: None)
    s_max = _largest_scale(spec)
    if not math.isfinite(s_max):
        return {"margin": None, "above": None, "above_status": "no uncertain inertial parameter", "probes": {},
                "tol": tol}
    probes: dict[str, str] = {}
    proofs: dict[float, dict] = {}

    def outcome(s: float) -> str:
        say(f"margin ({formulation}): scale {s:.4g}")
        probes[repr(s)], proof = probe_with_proof(spec, formulation, s)
        if proof is not None:
            proofs[s] = proof
        return probes[repr(s)]

    lo, hi, hi_status = 0.0, s_max * (1 - 1e-9), None
    s = min(1.0 if start is None else max(start - tol / 2, tol / 2), hi)
    step = tol
    while True:
        status = outcome(s)
        if status == "certified":
            lo = s
            if s >= hi:
                hi_status = "limit"  # the box cannot grow further: masses would reach zero
                break
            if hi_status is None:  # gallop up (by doubling from 1 without a start, as before)
                s = min(s + step if start is not None else 2 * s, hi)
                step *= 2
            else:
                s = (lo + hi) / 2
        else:
            hi, hi_status = s, status
            if lo == 0.0 and start is not None and s - step > tol / 2:  # gallop down
                s -= step
                step *= 2
            else:
                s = (lo + hi) / 2
        if hi_status is not None and hi - lo <= tol * (1 + 1e-9):  # a gallop step of tol closes it
            break
    out = {"margin": lo, "above": hi, "above_status": hi_status, "probes": probes, "tol": tol}
    if lo > 0:
        out["proof"] = proofs[lo]
    return out
