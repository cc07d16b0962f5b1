"""The closed loop: the true Lagrangian plant driven by a control law, integrated by CVODES.

Plant: M(q; m) q̈ + N(q, q̇; m) = u with the true masses m = M̃ (1 + s) (the model of :mod:`verify.model`).
State x = (q, q̇); the true masses are the integrator parameter, so one integrator serves every mass case and
the batch mode maps it over many. The integrands of INE = ∫‖e‖₂ dt, INU = ∫‖u‖₂ dt and ∫‖u‖₂² dt (for the
signal-norm reading INU_L2 = (∫‖u‖₂² dt)^½, see :data:`sim.metrics.INU_READINGS`) are CVODES quadratures
(included in its error control). The loop is stiff (tanh slope 1000): CVODES BDF with Newton and the exact
Jacobian that CasADi generates.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from verify.model import ArmModel, forward_kinematics, inv2
from verify.spec import Spec

from .controllers import ControlLaw
from .errors import SimError
from .trajectories import Reference

__all__ = ["ClosedLoop", "RunResult", "output_grid"]
_STATS = ("nsteps", "nfevals", "nlinsetups", "netfails", "nncfails", "nniters", "n_call_jacF")


def output_grid(tf: float, dt: float) -> np.ndarray:
    """Output times linspace(0, tf, round(tf/dt) + 1): step dt, or the nearest step that ends at tf."""
    return np.linspace(0.0, tf, max(1, round(tf / dt)) + 1)


@dataclass
class RunResult:
    """One simulated run: arrays on the output grid (each (n, 2) except t), the quadratures, solver stats."""

    controller: str
    trajectory: str
    masses: np.ndarray
    arrays: dict[str, np.ndarray]
    INE: float
    INU: float
    INU_L2: float
    stats: dict[str, Any] = field(default_factory=dict)


class ClosedLoop:
    """Plant + controller + reference as a CasADi CVODES integrator over the output grid.

    Parameters
    ----------
    spec : the design (tolerances and output step from ``spec.simulation``, λ from ``spec.controller``).
    model : the arm.
    ref : the validated reference.
    law : the control law.
    max_num_steps : CVODES step budget for the whole horizon.
    horizon : end time of the run (default: the reference's tf); a shorter horizon is for quick checks.
    """

    def __init__(self, spec: Spec, model: ArmModel, ref: Reference, law: ControlLaw, *,
                 max_num_steps: int = 500000, horizon: float | None = None):
        self.spec, self.model, self.ref, self.law = spec, model, ref, law
        self.name = f"{law.name}-{ref.trajectory.name}"
        sim = spec.simulation
        self.horizon = ref.tf if horizon is None else float(horizon)
        if not 0 < self.horizon <= ref.tf:
            raise SimError(f"horizon = {horizon!r}: must be in (0, tf = {ref.tf}]")
        self.tgrid = output_grid(self.horizon, sim.dt)
        t, x, m = ca.SX.sym("t"), ca.SX.sym("x", 4), ca.SX.sym("m", 2)
        q, qd = x[:2], x[2:]
        lam = ca.DM(np.asarray(spec.controller.lambda_, dtype=float))

        def loop(r, rd, rdd):
            u, K, s = law.function(q, qd, r, rd, rdd)
            qdd = ca.mtimes(inv2(model.M(q, m)), u - model.N(q, qd, m))
            return {"e": q - r, "s": s, "sdot": qdd - rdd + lam * (qd - rd), "u": u, "K": K, "qdd": qdd}

        _, r, rd, rdd = ref.symbolic(t)
        cl = loop(r, rd, rdd)
        # common-subexpression elimination: the reference, controller and plant share many terms (≈ -30 % work)
        dae = {"t": t, "x": x, "p": m, "ode": ca.cse(ca.vertcat(qd, cl["qdd"])),
               "quad": ca.cse(ca.vertcat(ca.norm_2(cl["e"]), ca.norm_2(cl["u"]), ca.sumsqr(cl["u"])))}
        self._dae = dae
        self._opts = {"abstol": sim.atol, "reltol": sim.rtol, "max_num_steps": max_num_steps,
                      "quad_err_con": True, "disable_internal_warnings": True}
        self._fname = "cl_" + re.sub(r"[^A-Za-z0-9]+", "_", self.name).strip("_")
        self.integrator = ca.integrator(self._fname, "cvodes", dae, 0.0, self.tgrid, self._opts)
        # the outputs take the reference as data: it is evaluated once per loop, not once per run
        rs, rds, rdds = ca.SX.sym("r", 2), ca.SX.sym("rd", 2), ca.SX.sym("rdd", 2)
        out = loop(rs, rds, rdds)
        names = ["e", "s", "sdot", "u", "K"]
        ee = ca.vertcat(*forward_kinematics(model.lengths, q))
        # one stacked output: a single DM -> numpy conversion per run instead of one per array
        self._output_names = (*names, "ee")
        self.outputs = ca.Function("outputs", [x, m, rs, rds, rdds],
                                   [ca.cse(ca.vertcat(*[out[k] for k in names], ee))],
                                   ["x", "m", "r", "rd", "rdd"], ["y"])
        self._reference = ref.evaluate(self.tgrid)
        self._outputs_on_grid = self.outputs.map(self.tgrid.size)
        self.rhs = ca.Function("rhs", [t, x, m], [dae["ode"]], ["t", "x", "m"], ["xdot"])
        self.x0 = np.concatenate([ref.q0, np.zeros(2)])  # at rest at the IK of the start point

    def _call(self, fun: ca.Function, masses: np.ndarray, where: str) -> dict[str, ca.DM]:
        try:
            res = fun(x0=self.x0, p=masses)
        except RuntimeError as exc:
            try:
                tcur = float(fun.stats().get("tcur", float("nan")))
            except RuntimeError:
                tcur = float("nan")
            at = f" at t = {tcur:.6g} s" if np.isfinite(tcur) else ""
            flags = re.findall(r"CV_[A-Z_]+", str(exc))
            why = flags[-1] if flags else str(exc).strip().splitlines()[-1][:200]
            raise SimError(f"integrator failed for {where}{at}: {why}") from None
        for key in ("xf", "qf"):
            if not np.all(np.isfinite(np.asarray(res[key]))):
                raise SimError(f"integrator returned non-finite {key} for {where}")
        return res

    def simulate(self, masses) -> RunResult:
        """One run with true masses ``masses`` (2,); outputs on the grid and the INE/INU quadratures."""
        masses = np.asarray(masses, dtype=float).reshape(2)
        where = f"{self.name} with masses {masses.tolist()}"
        res = self._call(self.integrator, masses, where)
        X = res["xf"].full()
        Q = res["qf"].full()
        stats = self.integrator.stats()
        refs = self._reference
        outs = self._outputs_on_grid(X, masses, refs["r"].T, refs["rdot"].T, refs["rddot"].T)
        arrays = {"t": self.tgrid.copy(), "q": X[:2].T.copy(), "qdot": X[2:].T.copy(),
                  "r": refs["r"].copy(), "rdot": refs["rdot"].copy(), "rddot": refs["rddot"].copy(),
                  "ee_ref": refs["p"].copy()}
        Y = outs.full().T
        arrays.update({k: Y[:, 2 * j:2 * j + 2].copy() for j, k in enumerate(self._output_names)})
        return RunResult(self.law.name, self.ref.trajectory.name, masses, arrays,
                         INE=float(Q[0, -1]), INU=float(Q[1, -1]), INU_L2=math.sqrt(float(Q[2, -1])),
                         stats={k: int(stats[k]) for k in _STATS if k in stats})

    def simulate_batch(self, masses, threads: int = 2) -> dict[str, np.ndarray]:
        """Many runs in one call: ``masses`` (n, 2) -> INE (n,), INU (n,), final state xf (n, 4).

        The integrator (output at tf only) is mapped over the samples with CasADi ``map`` on ``threads``
        threads. If the batch fails, the samples are rerun one by one to name the one that fails.
        """
        masses = np.atleast_2d(np.asarray(masses, dtype=float))
        if masses.shape[1] != 2:
            raise SimError(f"simulate_batch: masses must have shape (n, 2), got {masses.shape}")
        n = masses.shape[0]
        final = ca.integrator(self._fname + "_final", "cvodes", self._dae, 0.0, [self.horizon], self._opts)
        batch = final.map(n, "thread", max(1, int(threads)))
        try:
            res = batch(x0=np.tile(self.x0[:, None], (1, n)), p=masses.T)
        except RuntimeError:
            for k in range(n):
                self._call(final, masses[k], f"{self.name} batch sample {k} with masses {masses[k].tolist()}")
            raise SimError(f"integrator failed in the batch of {self.name}") from None
        Q, X = np.asarray(res["qf"]), np.asarray(res["xf"])
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(X))):
            raise SimError(f"integrator returned non-finite values in the batch of {self.name}")
        return {"masses": masses, "INE": Q[0].copy(), "INU": Q[1].copy(), "xf": X.T.copy()}
