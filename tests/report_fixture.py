"""TEST FIXTURE ONLY: a synthetic certificate and a synthetic simulation shaped as in notes/CONTRACTS.md, and
for n joints a real chain certificate (reduced budget) with a synthetic n-joint simulation (s2_contract layout).

The numbers are made up (plausible magnitudes, internally consistent metrics) so that the report can be built
and checked without running the verifier or the simulator. Nothing here is a result, and ``verify.check``
refuses the certificate (so ``reports --cert`` does too): it is for in-process rendering only. It follows the
certificate schema (tests/test_fixtures.py).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim.metrics import mass_tag
from sim.trajectories import outside_q_ranges
from verify.certificate import SCHEMA_VERSION, seal, software_versions
from verify.model import forward_kinematics, inverse_kinematics
from verify.spec import default_spec, spec_from_dict, spec_sha256, spec_to_dict

__all__ = ["fixture_certificate", "fixture_sim", "chain_certificate", "fixture_sim_chain"]


def _m(a: float, b: float, c: float, d: float) -> list[list[float]]:
    return [[a, b], [c, d]]


def fixture_certificate(verdict: str = "certified") -> dict[str, Any]:
    """A synthetic, sealed certificate of the default spec."""
    spec = default_spec()
    c1, c2 = spec.uncertainty.mass
    m1, m2 = spec.arm.masses
    box = {"delta_m1": [-c1 * m1, c1 * m1], "delta_m2": [-c2 * m2, c2 * m2], "q2": [0.0, math.pi]}
    w = [[[2.7, -0.27, 3.14159], [2.7, -0.27, 3.0]], [[2.7, -0.27, 3.0], [-2.7, -0.27, 1.5]]]

    def mb(upper: list[list[float]]) -> dict[str, Any]:
        lower = [[u * (1 - 1e-7) for u in row] for row in upper]
        return {"upper": upper, "lower": lower, "witness": w,
                "gap": [[u - lo for u, lo in zip(ru, rl, strict=True)] for ru, rl in zip(upper, lower, strict=True)],
                "status": [["closed", "closed"], ["closed", "budget"]]}

    bounds = {
        "delta_G": mb(_m(0.021, 0.052, 0.052, 0.42)),
        "M_inv": mb(_m(0.11, 0.16, 0.16, 1.51)),
        "delta_G_M_o": mb(_m(0.26, 0.05, 0.27, 0.27)),
        "abs_delta_G_abs_M_o": mb(_m(0.30, 0.07, 0.55, 0.47)),
        "delta_G_norm2": {"upper": 0.4213, "lower": 0.4212, "witness": [2.7, -0.27, 3.14159], "gap": 1e-4,
                          "status": "closed"},
    }
    xi, mu, forms = {}, {}, {}
    tau = spec.controller.tau
    for k, f in enumerate(("paper", "separated", "product")):
        B = np.asarray(bounds["abs_delta_G_abs_M_o"]["upper"]) * (1 + 0.1 * k)
        X = np.eye(2) - B
        T = tau * np.eye(2) - B
        ok = verdict == "certified" or k > 0
        xi[f] = {"B": B.tolist(), "matrix": X.tolist(),
                 "m_matrix": {"holds": ok, "x": [1.0, 1.2] if ok else None, "status": "optimal",
                              "reason": "LP certificate re-checked exactly" if ok else "no x > 0 with ξx > 0"},
                 "symmetric_pd": {"holds": ok, "margin": 0.21 - 0.3 * (not ok), "status": "exact"},
                 "conditions": {"agree": True, "note": "FIXTURE: both tests give the same answer"},
                 "tau": {"value": tau, "matrix": T.tolist(),
                         "m_matrix": {"holds": ok, "x": [1.0, 1.3] if ok else None, "status": "optimal",
                                      "reason": "-"}}}
        front = [[c, 0.4 - 0.1 * k - 0.3 * c] for c in np.linspace(0.0, 0.5, 11)]
        mu[f] = {"uniform": 0.3 - 0.02 * k, "uniform_tau": 0.29 - 0.02 * k, "incremental": 0.275 - 0.01 * k,
                 "frontier": [[float(a), float(b)] for a, b in front if b > 0], "tau": tau,
                 "incremental_step": 0.01, "tol": 1e-4, "undecided": f == "separated",
                 "undecided_at": ["uniform_tau"] if f == "separated" else []}
        forms[f] = {"matrix": T.tolist(), "inverse": np.linalg.inv(T).tolist() if ok else None, "feasible": ok}
    decided_by = "product" if verdict == "certified" else None
    doc = {
        "schema_version": SCHEMA_VERSION, "spec": spec_to_dict(spec), "spec_sha256": spec_sha256(spec),
        "box": box, "bounds": bounds, "verdict": verdict,
        "verdict_reason": "FIXTURE: synthetic certificate for the report tests",
        "xi": xi,
        "paper_procedure": {"witness": [2.7, -0.27, math.pi], "delta_G": _m(-0.0159, -0.0119, -0.0119, 0.4197),
                            "M_inv_abs": _m(0.0750, 0.1028, 0.1028, 1.5106),
                            "table1": {"delta_G": _m(-0.0159, -0.0119, -0.0119, 0.4197),
                                       "M_inv_abs": _m(0.0750, 0.1028, 0.1028, 1.5106),
                                       "reproduced_at": [2.7, -0.27, math.pi], "max_abs_diff": 4e-5}},
        "max_uncertainty": mu,
        "gains": {"tau": tau, "boundary_layer": spec.controller.delta, "slope": spec.controller.tanh_slope,
                  "c2": c2, "decided_by": decided_by, "default_formulation": decided_by,
                  "M_inv_upper": bounds["M_inv"]["upper"],
                  "formulations": forms, "law": "K = (tau I - B)^-1 |phi_hat|",
                  "guarantee": "FIXTURE: reaching guaranteed where |s_i| >= boundary_layer"},
        "software": software_versions(),
    }
    return seal(doc)


def _reference(traj: Any, t: np.ndarray) -> np.ndarray:
    psi = 2 * np.pi * t / traj.tf - np.sin(2 * np.pi * t / traj.tf)
    if traj.kind == "circle":
        x, y = traj.center[0] + traj.radius * np.cos(psi), traj.center[1] + traj.radius * np.sin(psi)
    else:
        x = traj.center[0] + traj.length * np.cos(psi)
        y = traj.center[1] + traj.width * np.sin(psi) * np.cos(psi)
    return np.stack([x, y], axis=1)


def fixture_sim(folder: Path, cert: dict[str, Any], dt: float = 0.01) -> dict[str, Any]:
    """Write a synthetic metrics.json and <run>.npz files into ``folder``; return the metrics."""
    spec = default_spec()
    lengths = spec.arm.lengths
    lam = np.asarray(spec.controller.lambda_)
    delta = spec.controller.delta
    folder.mkdir(parents=True, exist_ok=True)
    runs, reference = [], []
    for ti, traj in enumerate(spec.trajectory):
        t = np.arange(0.0, traj.tf + dt / 2, dt)
        ee_ref = _reference(traj, t)
        r = np.stack(inverse_kinematics(lengths, ee_ref[:, 0], ee_ref[:, 1]), axis=1)
        rdot = np.gradient(r, t, axis=0)
        rddot = np.gradient(rdot, t, axis=0)
        u_ref = 5 * rddot + 0.5 * rdot
        reference.append({"trajectory": traj.name, "INU": float(np.trapezoid(np.linalg.norm(u_ref, axis=1), t))})
        q0 = np.asarray(inverse_kinematics(lengths, *traj.start))
        for ci, ctl in enumerate(spec.simulation.controllers):
            for scale in spec.simulation.mass_scale:
                rate = 6.0 + 2 * ci + 3 * scale + ti
                e = (q0 - r[0]) * np.exp(-rate * t)[:, None] + 1e-5 * (1 + ci) * np.sin(7 * t)[:, None]
                q = r + e
                qdot = rdot + np.gradient(e, t, axis=0)
                s = np.gradient(e, t, axis=0) + lam * e
                u = (1 + scale) * u_ref + (3 + ci) * np.tanh(50 * s) + 2 * (1 + ci) * np.exp(-rate * t)[:, None]
                K = 4 + 0.8 * ci + np.abs(rdot) + 0.2 * np.abs(rddot)
                ee = np.stack(forward_kinematics(lengths, q.T), axis=1)
                name = f"{ctl}-{traj.name}-{mass_tag(scale)}"
                np.savez(folder / f"{name}.npz", t=t, q=q, qdot=qdot, r=r, rdot=rdot, rddot=rddot, e=e, s=s,
                         u=u, K=K, ee=ee, ee_ref=ee_ref)
                inside = np.abs(s) <= delta
                reach = [float(t[np.argmax(inside[:, j])]) if inside[:, j].any() else None for j in range(2)]
                runs.append({
                    "name": name, "controller": ctl, "trajectory": traj.name, "mass_scale": scale,
                    "in_certified_box": abs(scale) <= 0.27 + 1e-12,
                    "INE": float(np.trapezoid(np.linalg.norm(e, axis=1), t)),
                    "INU": float(np.trapezoid(np.linalg.norm(u, axis=1), t)),
                    "peak_torque": [float(v) for v in np.max(np.abs(u), axis=0)],
                    "reach_time": reach, "reachability_violations": 0 if ctl == "proposed" else 3 * ci,
                    "violations": [], "integrator": {"fixture": True},
                })
    metrics = {"spec_sha256": cert["spec_sha256"], "certificate_sha256": cert["sha256"], "runs": runs,
               "reference": reference}
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=1), encoding="utf-8")
    return metrics


# --- n joints: a real chain certificate (cached) and a synthetic simulation in the layout of s2_contract.md ------
@functools.cache
def chain_certificate(path: str, max_boxes: int, q: tuple[tuple[float, float], ...] | None = None,
                      scale: float = 1.0) -> dict[str, Any]:
    """The real certificate of the n-link engine for the spec at ``path`` with a reduced bound budget (and, given
    ``q``, narrower q ranges; given ``scale``, every relative uncertainty of masses, inertias and payload times
    it): a test copy of the spec, certified as ``python -m verify.bounds`` does."""
    from verify import certify
    from verify.spec import load_spec

    spec = load_spec(path)
    spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=max_boxes))
    u = spec.uncertainty
    if q is not None:
        u = dataclasses.replace(u, q=q)
    if scale != 1.0:
        u = dataclasses.replace(u, mass=tuple(c * scale for c in u.mass),
                                inertia=tuple(c * scale for c in u.inertia) if u.inertia else u.inertia,
                                payload=u.payload * scale)
    return certify(dataclasses.replace(spec, uncertainty=u))  # the n-link engine for a chain


def _tip(lengths: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Forward kinematics of a planar chain: the tip (N, 2) for joint angles q (N, n), absolute θ_i = Σ_{k≤i} q_k."""
    theta = np.cumsum(q, axis=1)
    return np.stack([np.cos(theta) @ lengths, np.sin(theta) @ lengths], axis=1)


def _cases(cert: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Nominal and the two extreme vertices of the certificate's parameter box (π at physical values)."""
    p = cert["box"]["parameters"]
    nom, rad = np.asarray(p["nominal"]), np.asarray(p["radius"])
    return {name: dict(zip(p["names"], (nom + sign * rad).tolist(), strict=True))
            for name, sign in (("nominal", 0.0), ("vertex-high", 1.0), ("vertex-low", -1.0))}


def fixture_sim_chain(folder: Path, cert: dict[str, Any], dt: float = 0.01) -> dict[str, Any]:
    """Write a synthetic n-joint simulation of a chain certificate into ``folder`` (per-joint arrays (N, n),
    per-joint metrics of length n, each run naming its case, π and φ, top-level n_joints); return the metrics.
    The proposed controller runs only where the certificate has feasible gains, as in ``sim``."""
    spec = spec_from_dict(cert["spec"])
    n = spec.arm.n
    lengths = np.asarray(spec.arm.lengths)
    lam = np.asarray(spec.controller.lambda_)
    delta = spec.controller.delta
    g = cert["gains"]
    proposed = g["default_formulation"] is not None and g["formulations"][g["default_formulation"]]["feasible"]
    controllers = [c for c in spec.simulation.controllers if c != "proposed" or proposed]
    skipped = {} if proposed else {"proposed": f"not run: the certificate is {cert['verdict']}, no feasible gains"}
    phi = {**{f"b{i + 1}": k.viscous for i, k in enumerate(spec.arm.links)},
           **{f"fc{i + 1}": k.coulomb for i, k in enumerate(spec.arm.links)}}  # as sim.cases
    mid = np.array([0.0, *(0.5 * (lo + hi) for lo, hi in spec.uncertainty.q)])
    folder.mkdir(parents=True, exist_ok=True)
    runs, reference = [], []
    for ti, traj in enumerate(spec.trajectory):
        t = np.arange(0.0, traj.tf + dt / 2, dt)
        w = 2 * np.pi * t / traj.tf
        # the first reference stays inside narrow q ranges (±0.45 rad about their middle), the others leave them
        r = mid + (0.2 if ti == 0 else 0.6) * np.sin(w[:, None] + np.arange(n)[None, :])
        rdot = np.gradient(r, t, axis=0)
        rddot = np.gradient(rdot, t, axis=0)
        u_ref = 5 * rddot + 0.5 * rdot + 3.0
        outside = outside_q_ranges(r, spec.uncertainty.q)
        excursions = [{"joint": k + 2, "range": list(spec.uncertainty.q[k]), "t_first": float(t[bad[0]]),
                       "t_last": float(t[bad[-1]]), "share": float(bad.size / t.size),
                       "worst": float(outside[:, k].max())}
                      for k in range(n - 1) if (bad := np.flatnonzero(outside[:, k] > 0)).size]
        reference.append({"trajectory": traj.name, "INU": float(np.trapezoid(np.linalg.norm(u_ref, axis=1), t)),
                          "q_range_excursions": excursions})
        for ci, ctl in enumerate(controllers):
            for ki, (case, pi) in enumerate(_cases(cert).items()):
                rate = 6.0 + 2 * ci + ki + ti
                e = 0.05 * np.exp(-rate * t)[:, None] * np.ones(n) + 1e-5 * (1 + ci) * np.sin(7 * t)[:, None]
                q = r + e
                s = np.gradient(e, t, axis=0) + lam * e
                u = (1 + 0.1 * ki) * u_ref + (3 + ci) * np.tanh(50 * s)
                K = 4 + 0.8 * ci + np.abs(rdot) + 0.2 * np.abs(rddot)
                name = f"{ctl}-{traj.name}-{case}"
                np.savez(folder / f"{name}.npz", t=t, q=q, qdot=rdot + np.gradient(e, t, axis=0), r=r, rdot=rdot,
                         rddot=rddot, e=e, s=s, u=u, K=K, ee=_tip(lengths, q), ee_ref=_tip(lengths, r))
                inside = np.abs(s) <= delta
                q_ok = [bool(v) for v in np.all(outside_q_ranges(q, spec.uncertainty.q) == 0, axis=0)]
                runs.append({
                    "name": name, "controller": ctl, "trajectory": traj.name, "case": case, "pi": pi, "phi": phi,
                    "in_certified_box": all(q_ok), "parameters_in_box": True, "q_in_box": q_ok,
                    "q2_in_box": q_ok[0],
                    "INE": float(np.trapezoid(np.linalg.norm(e, axis=1), t)),
                    "INU": float(np.trapezoid(np.linalg.norm(u, axis=1), t)),
                    "peak_torque": [float(v) for v in np.max(np.abs(u), axis=0)],
                    "reach_time": [float(t[np.argmax(inside[:, j])]) if inside[:, j].any() else None
                                   for j in range(n)],
                    "reachability_violations": 0 if ctl == "proposed" else 2 * ci + ki,
                    "violations": [], "integrator": {"fixture": True},
                })
    metrics = {"spec_sha256": cert["spec_sha256"], "certificate_sha256": cert["sha256"], "n_joints": n,
               "runs": runs, "reference": reference, "skipped": skipped}
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=1), encoding="utf-8")
    return metrics
