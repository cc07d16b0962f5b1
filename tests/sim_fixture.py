"""A stand-in certificate for the simulation tests, its gains section built from numbers computed here.

The real certificate comes from :mod:`verify`; these tests exercise the gain law and the closed loop, so they
only need plausible bounds: B = sup |ΔG Mo| (Mo at the same q2) and |M⁻¹| over a grid of the box, inflated by
5 % + 1e-3. Sampled, hence not a proof, and not used for any claim.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from report_fixture import fixture_certificate

from verify.certificate import seal
from verify.model import ArmModel
from verify.spec import FORMULATIONS, spec_sha256, spec_to_dict


def sampled_bounds(spec, n=(21, 21, 181)):
    """(B, M_inv_upper): inflated grid maxima of |ΔG Mo| and |M⁻¹| over the spec's box."""
    model = ArmModel(spec.arm)
    bf = model.box_functions()
    f = ca.Function("f", [bf["x"]], [ca.fabs(bf["delta_G_M_o"]), ca.fabs(bf["M_inv"])])
    (c1, c2), (M1, M2) = spec.uncertainty.mass, spec.arm.masses
    lo, hi = spec.uncertainty.q2
    g = np.stack(np.meshgrid(np.linspace(-c1 * M1, c1 * M1, n[0]), np.linspace(-c2 * M2, c2 * M2, n[1]),
                             np.linspace(lo, hi, n[2])), -1).reshape(-1, 3).T
    B, Mi = (np.asarray(v).reshape(2, 2, -1, order="F").max(-1) for v in f.map(g.shape[1])(g))
    return 1.05 * B + 1e-3, 1.05 * Mi + 1e-3


def gains_certificate(spec, *, B=None, M_inv_upper=None, inverse_scale=1.0, formulation="product"):
    """A certificate of ``spec`` whose ``gains`` section holds the stand-in numbers, for ``formulation`` only
    (the other formulations infeasible); the rest is the synthetic report fixture. It follows the schema, but
    verify.check refuses it: for the gain law and the closed loop in-process only.

    ``inverse_scale`` < 1 plants gains that are too small.
    """
    if B is None or M_inv_upper is None:
        B0, Mi0 = sampled_bounds(spec)
        B = B0 if B is None else B
        M_inv_upper = Mi0 if M_inv_upper is None else M_inv_upper
    ctl = spec.controller
    matrix = ctl.tau * np.eye(2) - np.asarray(B)
    inverse = np.linalg.inv(matrix)
    assert np.all(inverse >= 0), "stand-in B must leave tau I - B a nonsingular M-matrix"
    entry = {"matrix": matrix.tolist(), "inverse": (inverse_scale * inverse).tolist(), "feasible": True}
    if inverse_scale != 1.0:
        entry["matrix"] = np.linalg.inv(inverse_scale * inverse).tolist()
    off = {"matrix": matrix.tolist(), "inverse": None, "feasible": False}
    doc = {k: v for k, v in fixture_certificate().items() if k != "sha256"}
    doc["spec"], doc["spec_sha256"] = spec_to_dict(spec), spec_sha256(spec)
    doc["gains"] = {"tau": ctl.tau, "slope": ctl.tanh_slope, "boundary_layer": ctl.delta,
                    "c2": spec.uncertainty.mass[1], "default_formulation": formulation,
                    "decided_by": formulation if formulation in ("product", "separated") else None,
                    "M_inv_upper": np.asarray(M_inv_upper).tolist(),
                    "formulations": {f: entry if f == formulation else off for f in FORMULATIONS},
                    "law": "K = (tau I - B)^-1 |phi_hat|", "guarantee": "FIXTURE: sampled, not a proof"}
    return seal(doc)


def chain_sampled_bounds(spec, samples: int = 400, seed: int = 0):
    """(B, M_inv_upper) of any chain: inflated maxima of |ΔG Mo| and |M⁻¹| at random points of its box (q2..qn in
    their ranges, π in its box); Mo at the same q. Sampled, not a proof."""
    from verify.chain import ChainModel, inertia_basis

    model = ChainModel(spec.arm)
    basis = inertia_basis(spec.arm, spec.uncertainty)
    radius = dict(zip(basis.names, basis.pi_radius, strict=True))
    delta = np.array([radius.get(name, 0.0) for name in model.names])
    rng = np.random.default_rng(seed)
    n = spec.arm.n
    B, Mi = np.zeros((n, n)), np.zeros((n, n))
    for _ in range(samples):
        q = np.r_[0.0, [rng.uniform(lo, hi) for lo, hi in spec.uncertainty.q]]
        pi = model.pi_o + delta * rng.uniform(-1, 1, delta.size)
        M, Mo = np.array(model.M(q, pi)), np.array(model.M(q, model.pi_o))
        Minv = np.linalg.inv(M)
        B = np.maximum(B, np.abs((Minv - np.linalg.inv(Mo)) @ Mo))
        Mi = np.maximum(Mi, np.abs(Minv))
    return 1.05 * B + 1e-3, 1.05 * Mi + 1e-3


def chain_gains_certificate(spec, *, formulation="product"):
    """A bare gains section (no ``spec``, so no design comparison) with :func:`chain_sampled_bounds`, for the
    gain law and the closed loop of any chain in-process; not a certificate anything may claim from."""
    B, M_inv_upper = chain_sampled_bounds(spec)
    ctl = spec.controller
    matrix = ctl.tau * np.eye(spec.arm.n) - B
    inverse = np.linalg.inv(matrix)
    assert np.all(inverse >= 0), "stand-in B must leave tau I - B a nonsingular M-matrix"
    entry = {"matrix": matrix.tolist(), "inverse": inverse.tolist(), "feasible": True}
    return {"verdict": "certified", "sha256": "0" * 64,
            "gains": {"tau": ctl.tau, "slope": ctl.tanh_slope, "boundary_layer": ctl.delta,
                      "decided_by": formulation, "M_inv_upper": M_inv_upper.tolist(),
                      "formulations": {formulation: entry}, "guarantee": "FIXTURE: sampled, not a proof"}}
