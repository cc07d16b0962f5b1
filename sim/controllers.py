"""The three controllers of paper Section IV, on the same sliding variables s = ė + λe, e = q - r.

``proposed`` (eq 23, 26)
    u = Mo(q)·V + No(q, q̇),  V = -K ∘ tanh(slope·s),  K = (τI - B)⁻¹ |φ̂(q, q̇, ṙ, r̈)| (:mod:`verify.gains`).

``componentwise`` (relay law of ref [60], smoothed like eq 26)
    u_i = -U_i · tanh(slope·s_i).

``vector`` (unit-vector law of ref [60], smoothed)
    u = -U0 · s / (‖s‖₂ + ε),  ε = 1/slope, so that near s = 0 its slope U0/ε equals the tanh law's U·slope.

Gains of the two baselines. Ref [60] (most likely Utkin, Guldner & Shi, *Sliding Mode Control in
Electro-Mechanical Systems*, robotics chapter) is not available here, so the existence conditions are derived
in that tradition: with the Lyapunov function W = ½ sᵀ M(q) s (M the true, symmetric positive definite mass
matrix), along the plant M q̈ + N = u,

    Ẇ = sᵀ (u + f),   f = -N(q, q̇) - M(q)(r̈ - λė) + ½ Ṁ(q, q̇) s.

The relay law gives Ẇ ≤ -Σ_i |s_i| (U_i - |f_i|) and the unit-vector law Ẇ ≤ -‖s‖ (U0 - ‖f‖), so a sliding
mode exists on s = 0 where U_i > |f_i| (resp. U0 > ‖f‖). On the manifold near the reference (e, ė, s → 0)
f → -τ_ref(t; m) with τ_ref = M(r; m) r̈ + N(r, ṙ; m), the equivalent control. Hence, for the same uncertainty
box (true masses m_i ∈ M̃_i·[1 - c_i, 1 + c_i]) and the reference at hand,

    U_i = max_{t, m} |τ_ref,i(t; m)| + η_i,      U0 = max_{t, m} ‖τ_ref(t; m)‖₂ + ‖η‖₂     (η read in N·m).

τ_ref is affine in m, so |τ_ref,i| and ‖τ_ref‖₂ are convex in m and their maxima over the box are at its four
vertices; over t the maximum is taken on a dense grid refined by a bounded local search. These are design
gains of the baselines, not a certificate: constant gains cannot guarantee reaching from every initial error,
and the simulation reports whatever reachability the runs show. ``simulation.componentwise_gain`` and
``simulation.vector_gain`` override them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from verify.gains import GainLaw
from verify.model import ArmModel
from verify.spec import Spec

from .errors import SimError
from .trajectories import Reference

__all__ = ["ControlLaw", "sliding_variable", "proposed_law", "componentwise_law", "vector_law",
           "baseline_gains", "control_law", "LAWS"]

LAWS = {
    "proposed": "u = Mo(q) V + No(q, qd), V = -K o tanh(slope s), K = (tau I - B)^-1 |phi_hat|",
    "componentwise": "u_i = -U_i tanh(slope s_i)",
    "vector": "u = -U0 s / (||s||_2 + 1/slope)",
}

_GRID = 20001  # time samples for the maxima of the existence conditions


@dataclass(frozen=True)
class ControlLaw:
    """A controller as a CasADi Function (q, qd, r, rd, rdd) -> (u, K, s), all 2-vectors.

    ``K`` is the gain in force at that state: K(t) for ``proposed``, (U1, U2) or (U0, U0) for the baselines.
    ``gains`` records the constants used (JSON-able).
    """

    name: str
    law: str
    function: ca.Function
    gains: dict[str, Any] = field(default_factory=dict)


def sliding_variable(q, qd, r, rd, lambda_):
    """s = ė + λe with e = q - r (eq 15)."""
    return (qd - rd) + ca.DM(np.asarray(lambda_, dtype=float)) * (q - r)


def _symbols():
    return [ca.SX.sym(n, 2) for n in ("q", "qd", "r", "rd", "rdd")]


def _function(name: str, args, u, K, s) -> ca.Function:
    return ca.Function(name, args, [u, K, s], ["q", "qd", "r", "rd", "rdd"], ["u", "K", "s"])


def proposed_law(spec: Spec, model: ArmModel, gains: GainLaw) -> ControlLaw:
    """Eq (23) with the smoothed switching of eq (26) and K(t) from the certificate's gain law."""
    q, qd, r, rd, rdd = args = _symbols()
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    K = gains.K(q, qd, rd, rdd)
    V = -K * ca.tanh(spec.controller.tanh_slope * s)
    u = ca.mtimes(model.M_o(q), V) + model.N_o(q, qd)
    return ControlLaw("proposed", LAWS["proposed"], _function("proposed", args, u, K, s),
                      {"formulation": gains.formulation, "inverse": gains.inverse.tolist(),
                       "M_inv_upper": gains.M_inv_upper.tolist(), "tau": gains.tau})


def componentwise_law(spec: Spec, U) -> ControlLaw:
    """The smoothed relay law u_i = -U_i tanh(slope s_i)."""
    q, qd, r, rd, rdd = args = _symbols()
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    K = ca.DM(np.asarray(U, dtype=float))
    u = -K * ca.tanh(spec.controller.tanh_slope * s)
    return ControlLaw("componentwise", LAWS["componentwise"],
                      _function("componentwise", args, u, ca.SX(K), s), {"U": [float(v) for v in U]})


def vector_law(spec: Spec, U0: float) -> ControlLaw:
    """The smoothed unit-vector law u = -U0 s / (‖s‖ + 1/slope)."""
    q, qd, r, rd, rdd = args = _symbols()
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    u = -U0 * s / (ca.norm_2(s) + 1.0 / spec.controller.tanh_slope)
    return ControlLaw("vector", LAWS["vector"], _function("vector", args, u, ca.SX(ca.DM([U0, U0])), s),
                      {"U0": float(U0), "epsilon": 1.0 / spec.controller.tanh_slope})


def _box_vertices(spec: Spec) -> list[np.ndarray]:
    M, c = spec.arm.masses, spec.uncertainty.mass
    return [np.array([M[0] * (1 + a * c[0]), M[1] * (1 + b * c[1])]) for a, b in itertools.product((-1, 1), (-1, 1))]


def _max_over_time(fun, tf: float, values: np.ndarray, tt: np.ndarray) -> float:
    """max_t fun(t) from grid ``values`` = fun(tt), refined by a bounded search around the best sample."""
    k = int(np.argmax(values))
    h = tt[1] - tt[0]
    res = minimize_scalar(lambda t: -fun(t), bounds=(max(0.0, tt[k] - h), min(tf, tt[k] + h)),
                          method="bounded", options={"xatol": 1e-12})
    return max(float(values[k]), -float(res.fun))


def baseline_gains(spec: Spec, model: ArmModel, ref: Reference) -> dict[str, Any]:
    """U = (U1, U2) of the relay law and U0 of the unit-vector law for ``ref`` (see the module docstring)."""
    eta = np.asarray(spec.controller.eta, dtype=float)
    torque = ref.torque(model)
    tt = np.linspace(0.0, ref.tf, _GRID)
    mapped = torque.map(tt.size)
    sup = np.zeros(3)  # max |τ1|, max |τ2|, max ‖τ‖ over time and the box vertices
    for m in _box_vertices(spec):
        tau = np.asarray(mapped(tt[None, :], m)).T
        objectives = (np.abs(tau[:, 0]), np.abs(tau[:, 1]), np.linalg.norm(tau, axis=1))
        pointwise = (lambda t, m=m: abs(float(torque(t, m)[0])),
                     lambda t, m=m: abs(float(torque(t, m)[1])),
                     lambda t, m=m: float(np.linalg.norm(np.asarray(torque(t, m)))))
        for j in range(3):
            sup[j] = max(sup[j], _max_over_time(pointwise[j], ref.tf, objectives[j], tt))
    sim = spec.simulation
    U = sim.componentwise_gain if sim.componentwise_gain is not None else tuple(sup[:2] + eta)
    U0 = sim.vector_gain if sim.vector_gain is not None else float(sup[2] + np.linalg.norm(eta))
    return {"componentwise": tuple(float(v) for v in U), "vector": float(U0),
            "source": {"componentwise": "spec" if sim.componentwise_gain is not None else "existence condition",
                       "vector": "spec" if sim.vector_gain is not None else "existence condition"},
            "equivalent_control_max": {"abs_tau1": float(sup[0]), "abs_tau2": float(sup[1]),
                                       "norm_tau": float(sup[2])}}


def control_law(name: str, spec: Spec, model: ArmModel, ref: Reference, gains: GainLaw | None,
                baseline: dict[str, Any] | None = None) -> ControlLaw:
    """The controller ``name`` for reference ``ref``; ``gains`` is needed for ``proposed`` only."""
    if name == "proposed":
        if gains is None:
            raise SimError("controller 'proposed' needs the certificate's gains")
        return proposed_law(spec, model, gains)
    if name in ("componentwise", "vector"):
        baseline = baseline_gains(spec, model, ref) if baseline is None else baseline
        law = componentwise_law(spec, baseline["componentwise"]) if name == "componentwise" \
            else vector_law(spec, baseline["vector"])
        return ControlLaw(law.name, law.law, law.function, {**law.gains, "source": baseline["source"][name]})
    raise SimError(f"simulation.controllers: unknown controller {name!r}")
