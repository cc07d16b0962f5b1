"""The three controllers of paper Section IV for an n-joint arm, on the same sliding variables s = ė + λe, e = q - r.

``proposed`` (eq 23, 26, with the nominal gravity and friction)
    u = Mo(q)·V + No(q, q̇) + go(q) + Fo(q̇),  V = -K ∘ tanh(slope·s),  K = (τI - B)⁻¹ |φ̂(q, q̇, ṙ, r̈)|
    (:mod:`verify.gains`); Mo, No, go at the nominal π, Fo = b_o∘q̇ + f_o∘tanh(q̇/v_s) with the plant's smoothing
    v_s (:func:`smoothed_friction`).

``componentwise`` (relay law of ref [60], smoothed like eq 26)
    u_i = -U_i · tanh(slope·s_i).

``vector`` (unit-vector law of ref [60], smoothed)
    u = -U0 · s / (‖s‖₂ + ε),  ε = 1/slope, so that near s = 0 its slope U0/ε equals the tanh law's U·slope.

Gains of the two baselines. Ref [60] (most likely Utkin, Guldner & Shi, *Sliding Mode Control in
Electro-Mechanical Systems*, robotics chapter) is not available here, so the existence conditions are derived
in that tradition: with the Lyapunov function W = ½ sᵀ M(q) s (M the true, symmetric positive definite mass
matrix), along the plant M q̈ + N + g + F = u + d,

    Ẇ = sᵀ (u + f),   f = d - N - g - F - M(q)(r̈ - λė) + ½ Ṁ(q, q̇) s.

The relay law gives Ẇ ≤ -Σ_i |s_i| (U_i - |f_i|) and the unit-vector law Ẇ ≤ -‖s‖ (U0 - ‖f‖), so a sliding
mode exists on s = 0 where U_i > |f_i| (resp. U0 > ‖f‖). On the manifold near the reference (e, ė, s → 0)
f → d - τ_ref(t; θ), τ_ref = M(r) r̈ + N(r, ṙ) + g(r) + F(ṙ) the equivalent control, θ = (π, φ). Hence, for the
spec's parameter box, its disturbance bound d̄ and the reference at hand,

    U_i = max_t max_box |τ_ref,i(t; θ)| + d̄_i + η_i,      U0 = max_t max_box ‖τ_ref(t; θ)‖₂ + ‖d̄‖₂ + ‖η‖₂

(η read in N·m). τ_ref is affine in θ (:mod:`verify.chain`), τ_ref = τ_o + Σ_k δθ_k ∂τ_ref/∂θ_k, so over the box
|δθ_k| ≤ Δθ_k, in any dimension and without enumerating vertices,

    max_box |τ_ref,i| = |τ_o,i| + Σ_k Δθ_k |∂τ_ref,i/∂θ_k|     (exact: each δθ_k takes the sign that adds).

‖τ_ref‖₂ is convex in θ, so its maximum over the box is at a vertex: with at most :data:`MAX_VERTEX_PARAMETERS`
uncertain parameters every vertex is evaluated (exact, as for the paper's four mass vertices); with more, the
upper bound ‖(max_box |τ_ref,i|)_i‖₂ ≥ ‖τ_ref‖₂ is used: a safe (larger) design gain, not the maximum. The box
radii Δθ_k are those of :mod:`verify.chain` (rounded up). Over t the maximum is taken on a dense grid refined by a
bounded local search (Coulomb friction enters τ_ref through sign(ṙ), as in :meth:`verify.chain.ChainModel.F`).
These are design gains of the baselines, not a certificate: constant gains cannot guarantee reaching from every
initial error, and the simulation reports whatever reachability the runs show. ``simulation.componentwise_gain``
and ``simulation.vector_gain`` override them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from verify.chain import ChainModel, friction_basis, inertia_basis, parameter_names
from verify.gains import GainLaw
from verify.spec import Spec

from .errors import SimError
from .trajectories import Reference

__all__ = ["ControlLaw", "sliding_variable", "smoothed_friction", "chain_model",
           "proposed_law", "componentwise_law", "vector_law", "baseline_gains", "box_radii", "control_law", "LAWS",
           "MAX_VERTEX_PARAMETERS"]

LAWS = {
    "proposed": "u = Mo(q) V + No(q, qd) + go(q) + Fo(qd), V = -K o tanh(slope s), K = (tau I - B)^-1 |phi_hat|",
    "componentwise": "u_i = -U_i tanh(slope s_i)",
    "vector": "u = -U0 s / (||s||_2 + 1/slope)",
}

_GRID = 20001  # time samples for the maxima of the existence conditions
MAX_VERTEX_PARAMETERS = 8
"""Up to this many uncertain parameters (2^8 = 256 vertices) max ‖τ_ref‖₂ over the box is taken at every vertex."""
_REFINE = 8  # vertices (best on the grid) whose time maximum of ‖τ_ref‖ is refined by the local search


@dataclass(frozen=True)
class ControlLaw:
    """A controller as a CasADi Function (q, qd, r, rd, rdd) -> (u, K, s), all n-vectors.

    ``K`` is the gain in force at that state: K(t) for ``proposed``, U or (U0, ..., U0) for the baselines.
    ``gains`` records the constants used (JSON-able).
    """

    name: str
    law: str
    function: ca.Function
    gains: dict[str, Any] = field(default_factory=dict)


def chain_model(spec: Spec, model: Any = None) -> ChainModel:
    """``model`` if it is the spec's :class:`~verify.chain.ChainModel`, else a new one for ``spec.arm``.

    (Callers that still pass a :class:`verify.model.ArmModel` get the chain model of the same arm.)
    """
    return model if isinstance(model, ChainModel) and model.arm == spec.arm else ChainModel(spec.arm)


def smoothed_friction(qd, phi, v_s: float):
    """F_s(q̇; φ) = b∘q̇ + f∘tanh(q̇/v_s): the Coulomb term f∘sign(q̇) smoothed on the scale v_s (rad/s)."""
    n = qd.shape[0]
    return phi[:n] * qd + phi[n:] * ca.tanh(qd / v_s)


def sliding_variable(q, qd, r, rd, lambda_):
    """s = ė + λe with e = q - r (eq 15)."""
    return (qd - rd) + ca.DM(np.asarray(lambda_, dtype=float)) * (q - r)


def _symbols(n: int):
    return [ca.SX.sym(name, n) for name in ("q", "qd", "r", "rd", "rdd")]


def _function(name: str, args, u, K, s) -> ca.Function:
    return ca.Function(name, args, [u, K, s], ["q", "qd", "r", "rd", "rdd"], ["u", "K", "s"])


def proposed_law(spec: Spec, model: Any, gains: GainLaw) -> ControlLaw:
    """Eq (23) with the nominal gravity and friction, the smoothed switching of eq (26) and K(t) from the
    certificate's gain law.

    Fo uses the plant's smoothing, so the friction mismatch is δF = δb∘q̇ + δf∘tanh(q̇/v_s) and
    |δF_i| ≤ Δb_i |q̇_i| + Δf_i: inside the bound |w|⁺ of :func:`verify.gains.mismatch_bound`.
    """
    model = chain_model(spec, model)
    q, qd, r, rd, rdd = args = _symbols(model.n)
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    K = gains.K(q, qd, rd, rdd)
    V = -K * ca.tanh(spec.controller.tanh_slope * s)
    pi_o, phi_o = ca.DM(model.pi_o), ca.DM(model.phi_o)
    u = (ca.mtimes(model.M(q, pi_o), V) + model.N(q, qd, pi_o) + model.g(q, pi_o)
         + smoothed_friction(qd, phi_o, spec.simulation.coulomb_smoothing))
    return ControlLaw("proposed", LAWS["proposed"], _function("proposed", args, u, K, s),
                      {"formulation": gains.formulation, "inverse": gains.inverse.tolist(),
                       "M_inv_upper": gains.M_inv_upper.tolist(), "tau": gains.tau})


def componentwise_law(spec: Spec, U) -> ControlLaw:
    """The smoothed relay law u_i = -U_i tanh(slope s_i)."""
    q, qd, r, rd, rdd = args = _symbols(spec.arm.n)
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    K = ca.DM(np.asarray(U, dtype=float))
    u = -K * ca.tanh(spec.controller.tanh_slope * s)
    return ControlLaw("componentwise", LAWS["componentwise"],
                      _function("componentwise", args, u, ca.SX(K), s), {"U": [float(v) for v in U]})


def vector_law(spec: Spec, U0: float) -> ControlLaw:
    """The smoothed unit-vector law u = -U0 s / (‖s‖ + 1/slope)."""
    n = spec.arm.n
    q, qd, r, rd, rdd = args = _symbols(n)
    s = sliding_variable(q, qd, r, rd, spec.controller.lambda_)
    u = -U0 * s / (ca.norm_2(s) + 1.0 / spec.controller.tanh_slope)
    return ControlLaw("vector", LAWS["vector"], _function("vector", args, u, ca.SX(ca.DM([U0] * n)), s),
                      {"U0": float(U0), "epsilon": 1.0 / spec.controller.tanh_slope})


def box_radii(spec: Spec) -> np.ndarray:
    """Δθ = (Δπ, Δφ) of the spec's box in the layout (π, φ) of :class:`ChainModel` (0 for exact parameters).

    The radii of :func:`verify.chain.inertia_basis` / :func:`verify.chain.friction_basis` (rounded up).
    """
    n = spec.arm.n
    out = dict.fromkeys((*parameter_names(n), *(f"b{i + 1}" for i in range(n)), *(f"fc{i + 1}" for i in range(n))),
                        0.0)
    for basis in (inertia_basis(spec.arm, spec.uncertainty), friction_basis(spec.arm, spec.uncertainty)):
        out.update(zip(basis.names, map(float, basis.pi_radius), strict=True))
    return np.array(list(out.values()))


def _max_over_time(fun, tf: float, values: np.ndarray, tt: np.ndarray) -> float:
    """max_t fun(t) from grid ``values`` = fun(tt), refined by a bounded search around the best sample."""
    k = int(np.argmax(values))
    h = tt[1] - tt[0]
    res = minimize_scalar(lambda t: -fun(t), bounds=(max(0.0, tt[k] - h), min(tf, tt[k] + h)),
                          method="bounded", options={"xatol": 1e-12})
    return max(float(values[k]), -float(res.fun))


def _affine_parts(spec: Spec, model: ChainModel, ref: Reference) -> tuple[ca.Function, np.ndarray]:
    """(t -> (τ_o (n), D (n×p)) with D_ik = Δθ_k ∂τ_ref,i/∂θ_k over the p uncertain parameters, Δθ of those)."""
    n = model.n
    torque = ref.torque(model)  # τ_ref(t, π, φ), Coulomb by sign(ṙ)
    t, theta = ca.SX.sym("t"), ca.SX.sym("theta", model.pi_o.size + 2 * n)
    tau = torque(t, theta[:model.pi_o.size], theta[model.pi_o.size:])
    radii = box_radii(spec)
    active = np.flatnonzero(radii > 0)
    theta_o = ca.DM(np.concatenate([model.pi_o, model.phi_o]))
    # τ_ref is affine in θ: its Jacobian does not depend on θ, and τ at θ_o plus it is τ everywhere
    J = ca.substitute(ca.jacobian(tau, theta), theta, theta_o)
    D = ca.mtimes(J[:, active.tolist()], ca.diag(ca.DM(radii[active]))) if active.size else ca.SX.zeros(n, 0)
    parts = ca.Function("affine", [t], [ca.substitute(tau, theta, theta_o), D])
    return parts, radii[active]


def baseline_gains(spec: Spec, model: Any, ref: Reference) -> dict[str, Any]:
    """U = (U_1..U_n) of the relay law and U0 of the unit-vector law for ``ref`` (see the module docstring)."""
    model = chain_model(spec, model)
    n = model.n
    eta = np.asarray(spec.controller.eta, dtype=float)
    dbar = np.asarray(spec.uncertainty.disturbance, dtype=float)
    parts, radii = _affine_parts(spec, model, ref)
    p = radii.size
    tt = np.linspace(0.0, ref.tf, _GRID)
    tau_o, D = (np.asarray(v) for v in parts.map(tt.size)(tt[None, :]))
    tau_o = tau_o.T                                   # (T, n)
    D = D.reshape(n, tt.size, p).transpose(1, 0, 2) if p else np.zeros((tt.size, n, 0))

    def box_max(t: float) -> np.ndarray:
        """max over the box of |τ_ref,i(t)|, each i: |τ_o,i| + Σ_k Δθ_k |∂τ_ref,i/∂θ_k| (exact: τ_ref is affine)."""
        a, b = parts(t)
        return np.abs(np.asarray(a).ravel()) + np.abs(np.asarray(b).reshape(n, p)).sum(axis=1)

    def tau_at(t: float, v: np.ndarray) -> np.ndarray:
        """τ_ref(t) at the vertex θ_o + Δθ∘v, v ∈ {-1, 1}^p."""
        a, b = parts(t)
        return np.asarray(a).ravel() + np.asarray(b).reshape(n, p) @ v

    box_abs = np.abs(tau_o) + np.abs(D).sum(axis=2)  # (T, n): box_max on the grid
    sup = [_max_over_time(lambda t, i=i: float(box_max(t)[i]), ref.tf, box_abs[:, i], tt) for i in range(n)]
    if p <= MAX_VERTEX_PARAMETERS:
        vertices = np.array(list(itertools.product((-1.0, 1.0), repeat=p)))  # (V, p)
        # ‖τ‖ at every vertex on the grid, 64 vertices at a time (memory T·n·64); the best few are refined in t
        grid_max = np.concatenate([np.linalg.norm(tau_o[:, :, None] + D @ vertices[k:k + 64].T, axis=1).max(axis=0)
                                   for k in range(0, vertices.shape[0], 64)])
        best = np.argsort(-grid_max)[:_REFINE]
        norm_sup = max(_max_over_time(lambda t, v=vertices[k]: float(np.linalg.norm(tau_at(t, v))), ref.tf,
                                      np.linalg.norm(tau_o + D @ vertices[k], axis=1), tt) for k in best)
        norm_method = f"maximum over the {vertices.shape[0]} vertices of the box"
    else:
        norm_sup = _max_over_time(lambda t: float(np.linalg.norm(box_max(t))), ref.tf,
                                  np.linalg.norm(box_abs, axis=1), tt)
        norm_method = (f"upper bound ||(max_box |tau_i|)_i||_2 ({p} uncertain parameters > "
                       f"{MAX_VERTEX_PARAMETERS}: 2^{p} vertices not enumerated)")
    sim = spec.simulation
    U = sim.componentwise_gain if sim.componentwise_gain is not None else tuple(np.asarray(sup) + dbar + eta)
    U0 = sim.vector_gain if sim.vector_gain is not None else float(norm_sup + np.linalg.norm(dbar)
                                                                   + np.linalg.norm(eta))
    return {"componentwise": tuple(float(v) for v in U), "vector": float(U0),
            "source": {"componentwise": "spec" if sim.componentwise_gain is not None else "existence condition",
                       "vector": "spec" if sim.vector_gain is not None else "existence condition"},
            "equivalent_control_max": {**{f"abs_tau{i + 1}": float(v) for i, v in enumerate(sup)},
                                       "norm_tau": float(norm_sup), "norm_method": norm_method,
                                       "uncertain_parameters": int(p)},
            "disturbance_bound": [float(v) for v in dbar]}


def control_law(name: str, spec: Spec, model: Any, ref: Reference, gains: GainLaw | None,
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
