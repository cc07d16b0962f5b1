"""The closed loop: the true Lagrangian plant driven by a control law, integrated by CVODES.

Plant: M(q; m) q̈ + N(q, q̇; m) = u + d(t) with the true masses m = M̃ (1 + s) (the model of :mod:`verify.model`)
and the spec's torque disturbance d (:mod:`sim.disturbance`; none by default). The controller sees the state plus
the spec's measurement noise (none by default); s, ṡ and the metrics are those of the true state.
State x = (q, q̇); the integrator parameter p = (m, disturbance parameters, noise samples) (the last two only when
the spec has them), so one integrator serves every mass case, amplitude and realisation, and the batch mode maps
it over many. The integrands of INE = ∫‖e‖₂ dt, INU = ∫‖u‖₂ dt and ∫‖u‖₂² dt (for the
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

from .controllers import ControlLaw, sliding_variable
from .disturbance import Disturbance, noise_interpolant, noise_samples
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
        self.disturbance = Disturbance.from_spec(sim)
        self.noisy = any(v > 0 for v in (*sim.noise_q, *sim.noise_qdot))
        nd = self.disturbance.n_params
        t, x = ca.SX.sym("t"), ca.SX.sym("x", 4)
        p = ca.SX.sym("p", 2 + nd + (4 * self.tgrid.size if self.noisy else 0))
        m = p[:2]
        q, qd = x[:2], x[2:]
        lam = ca.DM(np.asarray(spec.controller.lambda_, dtype=float))

        def loop(r, rd, rdd, d, noise):
            # the controller acts on the measured state; s and ṡ are the true ones (what the claims are about)
            u, K, _ = law.function(q + noise[:2], qd + noise[2:], r, rd, rdd)
            qdd = ca.mtimes(inv2(model.M(q, m)), u + d - model.N(q, qd, m))
            return {"e": q - r, "s": sliding_variable(q, qd, r, rd, spec.controller.lambda_),
                    "sdot": qdd - rdd + lam * (qd - rd), "u": u, "K": K, "qdd": qdd}

        _, r, rd, rdd = ref.symbolic(t)
        noise = noise_interpolant(self.tgrid)(t, p[2 + nd:]) if self.noisy else ca.DM.zeros(4)
        cl = loop(r, rd, rdd, self.disturbance.expression(t, p[2:2 + nd]), noise)
        # common-subexpression elimination: the reference, controller and plant share many terms (≈ -30 % work)
        dae = {"t": t, "x": x, "p": p, "ode": ca.cse(ca.vertcat(qd, cl["qdd"])),
               "quad": ca.cse(ca.vertcat(ca.norm_2(cl["e"]), ca.norm_2(cl["u"]), ca.sumsqr(cl["u"])))}
        self._dae = dae
        self._opts = {"abstol": sim.atol, "reltol": sim.rtol, "max_num_steps": max_num_steps,
                      "quad_err_con": True, "disable_internal_warnings": True}
        self._fname = "cl_" + re.sub(r"[^A-Za-z0-9]+", "_", self.name).strip("_")
        self.integrator = ca.integrator(self._fname, "cvodes", dae, 0.0, self.tgrid, self._opts)
        # the outputs take the reference as data: it is evaluated once per loop, not once per run
        rs, rds, rdds = ca.SX.sym("r", 2), ca.SX.sym("rd", 2), ca.SX.sym("rdd", 2)
        ds, ns = ca.SX.sym("d", 2), ca.SX.sym("n", 4)
        out = loop(rs, rds, rdds, ds, ns)
        names = ["e", "s", "sdot", "u", "K"]
        ee = ca.vertcat(*forward_kinematics(model.lengths, q))
        # one stacked output: a single DM -> numpy conversion per run instead of one per array
        self._output_names = (*names, "ee")
        self.outputs = ca.Function("outputs", [x, m, rs, rds, rdds, ds, ns],
                                   [ca.cse(ca.vertcat(*[out[k] for k in names], ee))],
                                   ["x", "m", "r", "rd", "rdd", "d", "n"], ["y"])
        self._reference = ref.evaluate(self.tgrid)
        self._outputs_on_grid = self.outputs.map(self.tgrid.size)
        self.rhs = ca.Function("rhs", [t, x, p], [dae["ode"]], ["t", "x", "p"], ["xdot"])
        self.x0 = np.concatenate([ref.q0, np.zeros(2)])  # at rest at the IK of the start point

    def parameters(self, masses, *, amplitude=None, disturbance_seed: int | None = None,
                   noise: np.ndarray | None = None) -> np.ndarray:
        """The integrator parameter p for true masses ``masses`` (2,).

        ``amplitude`` (2,) and ``disturbance_seed`` default to the spec's; ``noise`` (n_grid, 4) defaults to the
        spec's noise realisation. Both are ignored when the spec has no disturbance / no noise.
        """
        parts = [np.asarray(masses, dtype=float).reshape(2), self.disturbance.params(amplitude, disturbance_seed)]
        if self.noisy:
            noise = noise_samples(self.spec.simulation, self.tgrid.size) if noise is None else noise
            parts.append(np.asarray(noise, dtype=float).reshape(self.tgrid.size, 4).ravel())
        return np.concatenate(parts)

    def _call(self, fun: ca.Function, p: np.ndarray, where: str, x0: np.ndarray | None = None) -> dict[str, ca.DM]:
        if p.size == 2:
            p = self.parameters(p)
        try:
            res = fun(x0=self.x0 if x0 is None else x0, p=p)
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

    def simulate(self, masses, *, amplitude=None, disturbance_seed: int | None = None,
                 noise: np.ndarray | None = None, offset=None) -> RunResult:
        """One run with true masses ``masses`` (2,); outputs on the grid and the INE/INU quadratures.

        ``amplitude``, ``disturbance_seed`` and ``noise`` as in :meth:`parameters`; ``offset`` (2,) shifts q(0)
        from the reference's start (the arm still starts at rest).
        """
        masses = np.asarray(masses, dtype=float).reshape(2)
        p = self.parameters(masses, amplitude=amplitude, disturbance_seed=disturbance_seed, noise=noise)
        x0 = self.x0.copy()
        if offset is not None:
            x0[:2] += np.asarray(offset, dtype=float).reshape(2)
        where = f"{self.name} with masses {masses.tolist()}"
        res = self._call(self.integrator, p, where, x0)
        X = res["xf"].full()
        Q = res["qf"].full()
        stats = self.integrator.stats()
        refs = self._reference
        nd = self.disturbance.n_params
        d = self.disturbance.evaluate(self.tgrid, p[2:2 + nd])
        n = p[2 + nd:].reshape(-1, 4) if self.noisy else np.zeros((self.tgrid.size, 4))
        outs = self._outputs_on_grid(X, masses, refs["r"].T, refs["rdot"].T, refs["rddot"].T, d.T, n.T)
        arrays = {"t": self.tgrid.copy(), "q": X[:2].T.copy(), "qdot": X[2:].T.copy(),
                  "r": refs["r"].copy(), "rdot": refs["rdot"].copy(), "rddot": refs["rddot"].copy(),
                  "ee_ref": refs["p"].copy(), "d": d}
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
            res = batch(x0=np.tile(self.x0[:, None], (1, n)), p=np.stack([self.parameters(m) for m in masses], 1))
        except RuntimeError:
            for k in range(n):
                self._call(final, masses[k], f"{self.name} batch sample {k} with masses {masses[k].tolist()}")
            raise SimError(f"integrator failed in the batch of {self.name}") from None
        Q, X = np.asarray(res["qf"]), np.asarray(res["xf"])
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(X))):
            raise SimError(f"integrator returned non-finite values in the batch of {self.name}")
        return {"masses": masses, "INE": Q[0].copy(), "INU": Q[1].copy(), "xf": X.T.copy()}
