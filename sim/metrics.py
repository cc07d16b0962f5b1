"""Performance indices and checks of a run (paper Section IV, Table III).

INE = ∫‖e‖₂ dt and INU = ∫‖u‖₂ dt are the integrator's quadratures (:mod:`sim.closedloop`). The rest is read
off the output grid: peak |u_i|, the first time each |s_i| reaches the boundary layer δ (linear interpolation
between grid points), and the reachability condition s_i ṡ_i ≤ -η_i |s_i| at every grid point where
|s_i| ≥ δ, with ṡ evaluated exactly from the plant at that point. These grid checks are a simulation's
evidence, not a proof between grid points.

Chattering, also read off the grid: the total variation Σ_k |u_i(t_{k+1}) - u_i(t_k)| per joint, and the share
of ∫‖u‖² dt above ``simulation.chattering_cutoff`` (discrete Fourier transform of the grid samples; by Parseval
the shares of all frequencies sum to 1). The reachability margin of a run is the largest s_i ṡ_i + η_i |s_i| over
the grid points outside the boundary layer (-inf if there are none): > 0 is a violation.

The torque floor of a reference is INU of the exact inverse dynamics M(r) r̈ + N(r, ṙ) + g(r) + F(ṙ) with the
nominal parameters (adaptive composite Gauss-Legendre): what a perfect tracker would spend, the yardstick for
every controller's INU.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from verify.chain import ChainModel
from verify.model import ArmModel
from verify.spec import Spec

from .closedloop import RunResult
from .errors import SimError
from .trajectories import Reference

__all__ = ["INU_READINGS", "reach_times", "reachability", "peak_torque", "torque_floor", "in_certified_box",
           "masses_in_box", "q2_in_box", "box_label", "mass_tag", "run_name", "run_metrics", "KEEP_VIOLATIONS",
           "total_variation", "high_frequency_share", "reachability_margin"]

KEEP_VIOLATIONS = 10
"""Violating samples listed individually; all of them are counted and grouped into intervals."""


def reach_times(t: np.ndarray, s: np.ndarray, delta: float) -> list[float | None]:
    """For each i, the first time |s_i| ≤ δ (None if never), interpolated linearly between grid points."""
    out: list[float | None] = []
    for i in range(s.shape[1]):
        a = np.abs(s[:, i])
        inside = np.flatnonzero(a <= delta)
        if inside.size == 0:
            out.append(None)
            continue
        k = int(inside[0])
        if k == 0:
            out.append(float(t[0]))
            continue
        w = (a[k - 1] - delta) / (a[k - 1] - a[k])
        out.append(float(t[k - 1] + w * (t[k] - t[k - 1])))
    return out


def reachability(t: np.ndarray, s: np.ndarray, sdot: np.ndarray, eta, delta: float) -> dict[str, Any]:
    """Check s_i ṡ_i ≤ -η_i |s_i| wherever |s_i| ≥ δ on the grid.

    Returns ``count`` (violating samples over both components), ``checked`` (samples outside the layer),
    ``violations`` (the first :data:`KEEP_VIOLATIONS` as {t, i, s, sdot, margin}) and ``intervals`` (every
    run of consecutive violating samples of one component: {i, t_start, t_end, samples, worst_margin}), with
    margin = s_i ṡ_i + η_i |s_i| (> 0 is a violation).
    """
    eta = np.asarray(eta, dtype=float)
    outside = np.abs(s) >= delta
    margin = s * sdot + eta[None, :] * np.abs(s)
    bad = outside & (margin > 0)
    rows, cols = np.nonzero(bad)
    order = np.lexsort((cols, rows))
    violations = [{"t": float(t[k]), "i": int(i), "s": float(s[k, i]), "sdot": float(sdot[k, i]),
                   "margin": float(margin[k, i])} for k, i in zip(rows[order][:KEEP_VIOLATIONS],
                                                                  cols[order][:KEEP_VIOLATIONS], strict=True)]
    intervals = []
    for i in range(s.shape[1]):
        idx = np.flatnonzero(bad[:, i])
        if idx.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(idx) > 1)
        for a, b in zip(np.r_[0, breaks + 1], np.r_[breaks, idx.size - 1], strict=True):
            seg = idx[a:b + 1]
            intervals.append({"i": i, "t_start": float(t[seg[0]]), "t_end": float(t[seg[-1]]),
                              "samples": int(seg.size), "worst_margin": float(margin[seg, i].max())})
    intervals.sort(key=lambda v: (v["t_start"], v["i"]))
    return {"count": int(bad.sum()), "checked": int(outside.sum()), "violations": violations,
            "intervals": intervals}


def reachability_margin(s: np.ndarray, sdot: np.ndarray, eta, delta: float) -> float:
    """max of s_i ṡ_i + η_i |s_i| over the grid points with |s_i| ≥ δ (the margin of :func:`reachability`)."""
    margin = s * sdot + np.asarray(eta, dtype=float)[None, :] * np.abs(s)
    outside = np.abs(s) >= delta
    return float(margin[outside].max()) if outside.any() else float("-inf")


def total_variation(u: np.ndarray) -> list[float]:
    """Σ_k |u_i(t_{k+1}) - u_i(t_k)| per joint on the output grid."""
    return [float(v) for v in np.abs(np.diff(u, axis=0)).sum(axis=0)]


def high_frequency_share(t: np.ndarray, u: np.ndarray, cutoff: float) -> float:
    """Share of Σ_i ∫ u_i² dt carried by frequencies above ``cutoff`` Hz (uniform grid ``t``; 0 if u ≡ 0)."""
    n = t.size
    U = np.fft.rfft(u, axis=0)
    f = np.fft.rfftfreq(n, d=(t[-1] - t[0]) / (n - 1))
    # one-sided spectrum: interior bins stand for ±f (twice the power), DC and Nyquist for themselves
    w = np.full(f.size, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    power = w * (np.abs(U) ** 2).sum(axis=1)
    total = float(power.sum())
    return float(power[f > cutoff].sum() / total) if total > 0 else 0.0


def peak_torque(u: np.ndarray) -> list[float]:
    """max_t |u_i(t)| on the output grid."""
    return [float(v) for v in np.abs(u).max(axis=0)]


#: Readings of "the integral norm of the control action" (INU), each a metric of every run and of the torque floor:
#: name -> (formula, integrand of u (2, n) -> (n,), map from the integral to the reading). ``INU`` is the paper's
#: definition read literally; ``INU_L2`` the signal 2-norm, one reading under which the paper's printed Table III
#: values are not below the floor of this plant (reports/claims.py tests which readings are consistent).
INU_READINGS = {
    "INU": ("∫‖u‖₂ dt", lambda u: np.linalg.norm(u, axis=0), lambda v: v),
    "INU_L2": ("(∫‖u‖₂² dt)^½", lambda u: np.sum(u * u, axis=0), math.sqrt),
}


def torque_floor(spec: Spec, model: ChainModel | ArmModel, ref: Reference, *, reading: str = "INU",
                 rel_tol: float = 1e-12) -> float:
    """The ``reading`` of INU (:data:`INU_READINGS`, default ∫‖·‖₂ dt) of the inverse dynamics along the reference,
    M(r) r̈ + N(r, ṙ) + g(r) + F(ṙ), at the nominal parameters (π, φ) of ``spec.arm`` (:class:`ChainModel`; the
    paper engine's ArmModel is replaced by the chain of the same arm).

    Composite 10-point Gauss-Legendre on 2^k equal panels per piece, k raised until two successive estimates agree
    to ``rel_tol`` (the integrand is a smooth function of t given in closed form, so this converges fast; an
    ODE quadrature at the loop's tolerances would carry its ~1e-7 relative error into the yardstick). With Coulomb
    friction the pieces are split where a ṙ_i of a joint with f_i ≠ 0 changes sign (:meth:`Reference.smooth_pieces`),
    so that each piece is smooth.
    """
    _, integrand, finish = INU_READINGS[reading]
    chain = model if isinstance(model, ChainModel) else ChainModel(spec.arm)
    tau = ref.torque(chain)
    pi, phi = chain.pi_o, chain.phi_o
    edges = ref.smooth_pieces(np.flatnonzero(phi[chain.n:]))
    nodes, weights = np.polynomial.legendre.leggauss(10)

    def estimate(panels: int) -> float:
        grid = np.concatenate([np.linspace(a, b, panels + 1)[:-1] for a, b in zip(edges[:-1], edges[1:])]
                              + [edges[-1:]])
        half = 0.5 * np.diff(grid)
        t = ((grid[:-1] + half)[:, None] + half[:, None] * nodes[None, :]).ravel()
        values = integrand(np.asarray(tau.map(t.size)(t[None, :], pi, phi)))
        return float(np.sum(values.reshape(half.size, -1) * weights[None, :] * half[:, None]))

    previous = estimate(64)
    for k in range(7, 17):
        value = estimate(2**k)
        if not np.isfinite(value):
            raise SimError(f"torque floor of {ref.trajectory.name!r}: non-finite value")
        if abs(value - previous) <= rel_tol * abs(value):
            return float(finish(value))
        previous = value
    raise SimError(f"torque floor of {ref.trajectory.name!r}: Gauss-Legendre did not converge to {rel_tol:g} "
                   f"(last two estimates {previous!r}, {value!r})")


def masses_in_box(spec: Spec, mass_scale: float) -> bool:
    """True when the true masses M̃_i (1 + s) lie in the certified box |δm_i| ≤ c_i M̃_i."""
    return all(abs(mass_scale) <= c for c in spec.uncertainty.mass)


def q2_in_box(spec: Spec, q2: np.ndarray) -> bool:
    """True when every elbow angle of the run lies in the certified range (up to whole turns: the bounds
    depend on q2 through sin q2 and cos q2 only)."""
    lo, hi = spec.uncertainty.q2
    q2 = np.asarray(q2, dtype=float)
    wrapped = lo + np.mod(q2 - lo, 2 * np.pi)  # in [lo, lo + 2π)
    return bool(np.all(((q2 >= lo) & (q2 <= hi)) | (wrapped <= hi)))


def in_certified_box(spec: Spec, mass_scale: float, q2: np.ndarray | None = None) -> bool:
    """True when the run stays in what the certificate covers: the masses (:func:`masses_in_box`) and, given
    the run's elbow angles ``q2``, the q2 range (:func:`q2_in_box`) at every sample."""
    return masses_in_box(spec, mass_scale) and (q2 is None or q2_in_box(spec, q2))


def box_label(entry: dict[str, Any]) -> str:
    """"yes", or "no" with what left the certified box ("masses", "q2" or both), for a metrics entry."""
    if entry["in_certified_box"]:
        return "yes"
    out = [name for name, key in (("masses", "masses_in_box"), ("q2", "q2_in_box")) if entry.get(key) is False]
    return f"no ({', '.join(out)})" if out else "no"


def mass_tag(mass_scale: float) -> str:
    """'p0', 'p27', 'm27', 'p12d5' for s = 0, 0.27, -0.27, 0.125."""
    pct = f"{abs(mass_scale) * 100:.6f}".rstrip("0").rstrip(".")
    return ("m" if mass_scale < 0 else "p") + pct.replace(".", "d")


def run_name(controller: str, trajectory: str, mass_scale: float) -> str:
    return f"{controller}-{trajectory}-{mass_tag(mass_scale)}"


def _finite(value: float) -> float | None:
    """JSON has no infinities: None stands for 'no point outside the layer'."""
    return value if np.isfinite(value) else None


def run_metrics(spec: Spec, result: RunResult, mass_scale: float) -> dict[str, Any]:
    """The metrics.json entry of one run (layout in CONTRACTS.md, plus the grouped violation intervals)."""
    a = result.arrays
    ctl = spec.controller
    reach = reachability(a["t"], a["s"], a["sdot"], ctl.eta, ctl.delta)
    return {
        "name": run_name(result.controller, result.trajectory, mass_scale),
        "controller": result.controller,
        "trajectory": result.trajectory,
        "mass_scale": float(mass_scale),
        "masses": [float(v) for v in result.masses],
        # the certificate covers the run only while both the masses and the elbow angle stay in its box
        "in_certified_box": in_certified_box(spec, mass_scale, a["q"][:, 1]),
        "masses_in_box": masses_in_box(spec, mass_scale),
        "q2_in_box": q2_in_box(spec, a["q"][:, 1]),
        "INE": result.INE,
        "INU": result.INU,
        "INU_L2": result.INU_L2,
        "peak_torque": peak_torque(a["u"]),
        "total_variation": total_variation(a["u"]),
        "chattering": high_frequency_share(a["t"], a["u"], spec.simulation.chattering_cutoff),
        "reachability_margin": _finite(reachability_margin(a["s"], a["sdot"], ctl.eta, ctl.delta)),
        "reach_time": reach_times(a["t"], a["s"], ctl.delta),
        "reachability_violations": reach["count"],
        "reachability_checked": reach["checked"],
        "violations": reach["violations"],
        "violation_intervals": reach["intervals"],
        "integrator": result.stats,
    }
