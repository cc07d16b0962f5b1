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
nominal parameters (:meth:`sim.Reference.torque`, adaptive composite Gauss-Legendre): what a perfect
tracker would spend, the yardstick for every controller's INU.

A run lies in the certified box (``in_certified_box`` of :func:`run_metrics`) when its parameter point does
(:mod:`sim.cases`), every sample of its relative angles q2..qn lies in the certified ranges (up to whole turns), the
disturbance stays within ``uncertainty.disturbance`` and there is no measurement noise (:func:`signals_in_box`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from verify.spec import Spec

from .cases import Point, mass_tag, offsets_in_box, point_from_masses, points
from .closedloop import RunResult
from .controllers import chain_model
from .errors import SimError
from .trajectories import Reference, outside_q_ranges

__all__ = ["INU_READINGS", "reach_times", "reachability", "peak_torque", "torque_floor", "in_certified_box",
           "masses_in_box", "q2_in_box", "q_in_box", "parameters_in_box", "signals_in_box", "box_label", "case_point",
           "mass_tag", "run_name", "run_metrics", "KEEP_VIOLATIONS",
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
#: name -> (formula, integrand of u (n, N) -> (N,), map from the integral to the reading). ``INU`` is the paper's
#: definition read literally; ``INU_L2`` the signal 2-norm, one reading under which the paper's printed Table III
#: values are not below the floor of this plant (reports/claims.py tests which readings are consistent).
INU_READINGS = {
    "INU": ("∫‖u‖₂ dt", lambda u: np.linalg.norm(u, axis=0), lambda v: v),
    "INU_L2": ("(∫‖u‖₂² dt)^½", lambda u: np.sum(u * u, axis=0), math.sqrt),
}


def torque_floor(spec: Spec, model: Any, ref: Reference, *, reading: str = "INU",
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
    chain = chain_model(spec, model)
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


def case_point(spec: Spec, case: Point | float) -> Point:
    """``case`` as a :class:`~sim.cases.Point`; a number is the paper's mass scale s (every mass ×(1 + s))."""
    if isinstance(case, Point):
        return case
    s = float(case)
    for pt in points(spec):
        if pt.mass_scale == s:
            return pt
    return point_from_masses(spec, np.asarray(spec.arm.masses) * (1.0 + s), mass_tag(s), s)


def masses_in_box(spec: Spec, case: Point | float) -> bool:
    """True when the true masses lie in the certified box |δm_i| ≤ c_i M̃_i (``case``: a point or the paper's s)."""
    if not isinstance(case, Point):
        return all(abs(float(case)) <= c for c in spec.uncertainty.mass)
    n = spec.arm.n
    return bool(np.all(np.abs(case.offsets[:n]) <= np.asarray(spec.uncertainty.mass)))


def parameters_in_box(spec: Spec, case: Point | float) -> bool:
    """True when every parameter of the point (masses, inertias, payload, friction) lies in the certified box."""
    if not isinstance(case, Point):
        return masses_in_box(spec, case)
    return offsets_in_box(spec, case.offsets)


def q2_in_box(spec: Spec, q2: np.ndarray) -> bool:
    """True when every elbow angle of the run lies in the certified range (up to whole turns: the bounds
    depend on q2 through sin q2 and cos q2 only; :func:`sim.trajectories.outside_q_ranges`)."""
    q2 = np.asarray(q2, dtype=float)
    return not bool(np.any(outside_q_ranges(np.column_stack([np.zeros_like(q2), q2]), spec.uncertainty.q[:1])))


def q_in_box(spec: Spec, q: np.ndarray) -> list[bool]:
    """Per relative angle q2..qn (columns 1..n-1 of ``q`` (N, n)): every sample in its certified range."""
    dist = outside_q_ranges(q, spec.uncertainty.q)
    return [not bool(np.any(dist[:, k])) for k in range(dist.shape[1])]


def in_certified_box(spec: Spec, case: Point | float, q: np.ndarray | None = None) -> bool:
    """True when the run stays in what the certificate covers: its parameters (:func:`parameters_in_box`) and, given
    the run's joint angles ``q`` (N, n) (or, as before, the elbow angles q2 (N,)), every q2..qn sample in its
    certified range."""
    if not parameters_in_box(spec, case):
        return False
    if q is None:
        return True
    q = np.asarray(q, dtype=float)
    return q2_in_box(spec, q) if q.ndim == 1 else all(q_in_box(spec, q))


def signals_in_box(spec: Spec) -> tuple[bool, bool]:
    """(the spec's disturbance within the certified bound |d_i| ≤ ``uncertainty.disturbance``_i, no measurement
    noise): the certificate's claims are for the true state and a bounded disturbance only."""
    sim = spec.simulation
    amplitude = np.abs(np.asarray(sim.disturbance_amplitude, dtype=float)) if sim.disturbance != "none" else 0.0
    bounded = bool(np.all(amplitude <= np.asarray(spec.uncertainty.disturbance, dtype=float)))
    return bounded, not any(v > 0 for v in (*sim.noise_q, *sim.noise_qdot))


def box_label(entry: dict[str, Any]) -> str:
    """"yes", or "no" with what left the certified box ("masses", "parameters", "q2".."qn", "disturbance",
    "noise"), for a metrics entry."""
    if entry["in_certified_box"]:
        return "yes"
    out = []
    if entry.get("masses_in_box") is False:
        out.append("masses")
    elif entry.get("parameters_in_box") is False:
        out.append("parameters")
    qs = entry.get("q_in_box")
    if qs is not None:
        out += [f"q{k + 2}" for k, ok in enumerate(qs) if not ok]
    elif entry.get("q2_in_box") is False:
        out.append("q2")
    out += [name for name, key in (("disturbance", "disturbance_in_box"), ("noise", "noise_free"))
            if entry.get(key) is False]
    return f"no ({', '.join(out)})" if out else "no"


def run_name(controller: str, trajectory: str, case: Point | float | str) -> str:
    """``controller-trajectory-case`` (the case's name; a number is the paper's mass scale, tagged p27 etc.)."""
    tag = case.name if isinstance(case, Point) else case if isinstance(case, str) else mass_tag(case)
    return f"{controller}-{trajectory}-{tag}"


def _finite(value: float) -> float | None:
    """JSON has no infinities: None stands for 'no point outside the layer'."""
    return value if np.isfinite(value) else None


def run_metrics(spec: Spec, result: RunResult, case: Point | float | None = None) -> dict[str, Any]:
    """The metrics.json entry of one run: names, the parameter point (``case``, ``pi``, ``phi``; ``mass_scale`` for
    a point of the paper's ``simulation.mass_scale``), the box flags, the quadratures, per-joint lists and the
    reachability check with its grouped violation intervals.

    ``case`` is the run's parameter point (default: the result's), or the paper's mass scale s; per-joint lists
    have length n.
    """
    pt = case_point(spec, result.point if case is None else case)
    a = result.arrays
    ctl = spec.controller
    reach = reachability(a["t"], a["s"], a["sdot"], ctl.eta, ctl.delta)
    q_ok = q_in_box(spec, a["q"])
    bounded, noise_free = signals_in_box(spec)
    entry = {
        "name": run_name(result.controller, result.trajectory, pt),
        "controller": result.controller,
        "trajectory": result.trajectory,
        **pt.document(),
    }
    if pt.mass_scale is not None:
        entry["mass_scale"] = float(pt.mass_scale)
    entry.update({
        "masses": [float(v) for v in result.masses],
        # the certificate covers the run only while its parameters and every relative angle stay in its box, the
        # disturbance within its bound and the controller sees the true state
        "in_certified_box": parameters_in_box(spec, pt) and all(q_ok) and bounded and noise_free,
        "masses_in_box": masses_in_box(spec, pt),
        "parameters_in_box": parameters_in_box(spec, pt),
        "q2_in_box": q_ok[0],
        "q_in_box": q_ok,
        "disturbance_in_box": bounded,
        "noise_free": noise_free,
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
    })
    return entry
