"""The closed loop: the true n-joint plant driven by a control law, integrated by CVODES.

Plant (:class:`verify.chain.ChainModel`): M(q; π) q̈ + N(q, q̇; π) + g(q; π) + F_s(q̇; φ) = u + d(t) with every
uncertain parameter at the run's value (π = masses, inertias, payload; φ = viscous and Coulomb friction,
:mod:`sim.cases`) and the spec's torque disturbance d (:mod:`sim.disturbance`; none by default). The Coulomb
term f∘sign(q̇) is smoothed to f∘tanh(q̇/v_s), v_s = ``simulation.coulomb_smoothing``: a discontinuous right-hand
side would make CVODES crawl through every velocity reversal. This stays inside what the certificate's gain bound
covers: the proposed controller's Fo uses the same smoothing (:func:`sim.controllers.proposed_law`), so the
friction mismatch is δF = δb∘q̇ + δf∘tanh(q̇/v_s) and |δF_i| ≤ Δb_i |q̇_i| + Δf_i, within the bound
Δb_i |q̇_i| + Δf_i (+ f_o,i at q̇_i = 0) of :func:`verify.gains.mismatch_bound`.

The controller sees the state plus the spec's measurement noise (none by default); s, ṡ and the metrics are those
of the true state. State x = (q, q̇) (2n); the integrator parameter p = (π, φ, disturbance parameters, noise
samples) (the last two only when the spec has them), so one integrator serves every parameter point, amplitude and
realisation, and the batch mode maps it over many. q̈ solves M q̈ = rhs by a symbolic LDLᵀ factorisation of the
symmetric positive definite M (:func:`solve_spd`; no explicit inverse). The integrands of INE = ∫‖e‖₂ dt,
INU = ∫‖u‖₂ dt and ∫‖u‖₂² dt (for the signal-norm reading INU_L2 = (∫‖u‖₂² dt)^½, see
:data:`sim.metrics.INU_READINGS`) are CVODES quadratures (included in its error control). The loop is stiff (tanh
slope 1000): CVODES BDF with Newton and the exact Jacobian that CasADi generates. The outputs on the grid (e, s,
ṡ, u, K, the end effector, d) are one SX function of the state and the reference, evaluated in one vectorised pass
over the grid (:mod:`sim.vectorized`: the virtual machine's values to the last bit).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from verify.spec import Spec

from . import compiled
from .cases import Point, point_from_masses
from .controllers import ControlLaw, chain_model, sliding_variable, smoothed_friction
from .disturbance import Disturbance, noise_interpolant, noise_samples
from .errors import SimError
from .trajectories import Reference
from .vectorized import Vectorized

__all__ = ["ClosedLoop", "RunResult", "bind", "output_grid", "solve_spd", "SOLVERS"]
_STATS = ("nsteps", "nfevals", "nlinsetups", "netfails", "nncfails", "nniters", "n_call_jacF")
SOLVERS = ("ldl", "solve")


def solve_spd(M, b, method: str = "ldl"):
    """x with M x = b for a symmetric positive definite SX matrix M, without forming M⁻¹.

    ``ldl``: CasADi's symbolic LDLᵀ factorisation (no pivoting needed for SPD M) and its triangular solves;
    ``solve``: :func:`casadi.solve` (cofactor inverse up to 3×3, a symbolic QR beyond).
    """
    if method == "ldl":
        D, LT, perm = ca.ldl(M)
        return ca.ldl_solve(b, D, LT, perm)
    if method == "solve":
        return ca.solve(M, b)
    raise ValueError(f"method = {method!r}: one of {', '.join(SOLVERS)}")


def bind(fun: ca.Function, inputs: dict[str, np.ndarray], outputs: dict[str, np.ndarray]):
    """(buffer, evaluate) of ``fun`` reading ``inputs`` and writing ``outputs`` (by name) in place.

    No NumPy -> CasADi -> NumPy conversion per call (a DM's ``full()`` goes through a Python list). The arrays
    must stay alive and keep their memory; CasADi is column-major, so a C-ordered (N, rows) array is the
    (rows, N) matrix.
    """
    buf, evaluate = fun.buffer()
    for name, a in inputs.items():
        buf.set_arg(fun.index_in(name), memoryview(a))
    for name, a in outputs.items():
        buf.set_res(fun.index_out(name), memoryview(a))
    return buf, evaluate


def output_grid(tf: float, dt: float) -> np.ndarray:
    """Output times linspace(0, tf, round(tf/dt) + 1): step dt, or the nearest step that ends at tf."""
    return np.linspace(0.0, tf, max(1, round(tf / dt)) + 1)


@dataclass
class RunResult:
    """One simulated run: arrays on the output grid (each (N, n) except t (N,), ee/ee_ref (N, 2)), the
    quadratures, solver stats and the parameter point."""

    controller: str
    trajectory: str
    masses: np.ndarray
    arrays: dict[str, np.ndarray]
    INE: float
    INU: float
    INU_L2: float
    stats: dict[str, Any] = field(default_factory=dict)
    point: Point | None = None


class ClosedLoop:
    """Plant + controller + reference as a CasADi CVODES integrator over the output grid.

    Parameters
    ----------
    spec : the design (tolerances, output step and Coulomb smoothing from ``spec.simulation``, λ from
        ``spec.controller``).
    model : the arm's :class:`verify.chain.ChainModel` (anything else: the chain model of ``spec.arm``).
    ref : the validated reference.
    law : the control law.
    max_num_steps : CVODES step budget for the whole horizon.
    horizon : end time of the run (default: the reference's tf); a shorter horizon is for quick checks.
    solver : how q̈ is solved from M q̈ = rhs (:func:`solve_spd`).
    compile : compile the integrator's functions and the grid outputs to C (:mod:`sim.compiled`: cached on disk,
        the virtual machine's values to the last bit; when a C compiler is found); default: when
        ``spec.simulation.compile`` is "always" (a loop's few runs cost less than compiling or loading it).
        ``builds`` says how each was obtained.

    A run writes into the loop's own buffers (the integrator's states, the grid pass's work rows) and returns
    copies: one run at a time per loop.
    """

    def __init__(self, spec: Spec, model: Any, ref: Reference, law: ControlLaw, *,
                 max_num_steps: int = 500000, horizon: float | None = None, solver: str = "ldl",
                 compile: bool | None = None):
        model = chain_model(spec, model)
        self.spec, self.model, self.ref, self.law = spec, model, ref, law
        self.name = f"{law.name}-{ref.trajectory.name}"
        sim = spec.simulation
        self.n = n = model.n
        self.horizon = ref.tf if horizon is None else float(horizon)
        if not 0 < self.horizon <= ref.tf:
            raise SimError(f"horizon = {horizon!r}: must be in (0, tf = {ref.tf}]")
        self.tgrid = output_grid(self.horizon, sim.dt)
        self.disturbance = Disturbance.from_spec(sim)
        self.noisy = any(v > 0 for v in (*sim.noise_q, *sim.noise_qdot))
        nd = self.disturbance.n_params
        self._ntheta = ntheta = model.pi_o.size + 2 * n  # (π, φ)
        t, x = ca.SX.sym("t"), ca.SX.sym("x", 2 * n)
        p = ca.SX.sym("p", ntheta + nd + (2 * n * self.tgrid.size if self.noisy else 0))
        q, qd = x[:n], x[n:]
        lam = ca.DM(np.asarray(spec.controller.lambda_, dtype=float))
        v_s = sim.coulomb_smoothing

        def loop(theta, r, rd, rdd, d, noise):
            pi, phi = theta[:model.pi_o.size], theta[model.pi_o.size:]
            # the controller acts on the measured state; s and ṡ are the true ones (what the claims are about)
            u, K, _ = law.function(q + noise[:n], qd + noise[n:], r, rd, rdd)
            rhs = u + d - model.N(q, qd, pi) - model.g(q, pi) - smoothed_friction(qd, phi, v_s)
            qdd = solve_spd(model.M(q, pi), rhs, solver)
            return {"e": q - r, "s": sliding_variable(q, qd, r, rd, spec.controller.lambda_),
                    "sdot": qdd - rdd + lam * (qd - rd), "u": u, "K": K, "qdd": qdd}

        _, r, rd, rdd = ref.symbolic(t)
        noise = noise_interpolant(self.tgrid, 2 * n)(t, p[ntheta + nd:]) if self.noisy else ca.DM.zeros(2 * n)
        cl = loop(p[:ntheta], r, rd, rdd, self.disturbance.expression(t, p[ntheta:ntheta + nd]), noise)
        # common-subexpression elimination: the reference, controller and plant share many terms (≈ -30 % work)
        dae = {"t": t, "x": x, "p": p, "ode": ca.cse(ca.vertcat(qd, cl["qdd"])),
               "quad": ca.cse(ca.vertcat(ca.norm_2(cl["e"]), ca.norm_2(cl["u"]), ca.sumsqr(cl["u"])))}
        self._dae = dae
        self._opts = {"abstol": sim.atol, "reltol": sim.rtol, "max_num_steps": max_num_steps,
                      "quad_err_con": True, "disable_internal_warnings": True}
        self._fname = "cl_" + re.sub(r"[^A-Za-z0-9]+", "_", self.name).strip("_")
        self._compile = spec.simulation.compile == "always" if compile is None else bool(compile)
        self.builds: dict[str, compiled.Compiled] = {}
        self.builds["integrator"] = compiled.integrator(self._fname, dae, self.tgrid, self._opts, self._compile)
        self.integrator = self.builds["integrator"].function
        # a run's integrator reads x0, p and writes the states and quadratures on the grid in place
        self._x0_in, self._p_in = np.zeros(2 * n), np.zeros(p.numel())
        self._X, self._Q = np.zeros((self.tgrid.size, 2 * n)), np.zeros((self.tgrid.size, 3))
        self._ibuf, self._integrate = bind(self.integrator, {"x0": self._x0_in, "p": self._p_in},
                                           {"xf": self._X, "qf": self._Q})
        # the outputs take the reference as data: it is evaluated once per loop, not once per run. Without
        # measurement noise the controller sees the true state (noise 0, as in the right-hand side), so its trig
        # and inertia terms are the plant's and common-subexpression elimination shares them (-28 % at n = 6)
        th = ca.SX.sym("theta", ntheta)
        rs, rds, rdds = ca.SX.sym("r", n), ca.SX.sym("rd", n), ca.SX.sym("rdd", n)
        ds, ns = ca.SX.sym("d", n), ca.SX.sym("n", 2 * n)
        out = loop(th, rs, rds, rdds, ds, ns if self.noisy else ca.DM.zeros(2 * n))
        names = ["e", "s", "sdot", "u", "K"]
        # one stacked output (x, θ, r, ṙ, r̈, d, n) -> (e, s, ṡ, u, K, tip): inlined in the grid pass below, and
        # the rows a campaign reads are cut from it (sim.campaign.fast)
        self._output_names = names
        self.outputs = ca.Function("outputs", [x, th, rs, rds, rdds, ds, ns],
                                   [ca.cse(ca.vertcat(*[out[k] for k in names], model.tip(q)))],
                                   ["x", "theta", "r", "rd", "rdd", "d", "n"], ["y"])
        # the run's grid outputs, the disturbance d(t) among them, in one vectorised pass over the grid
        # (sim.vectorized: the virtual machine's values to the last bit, ÷ 4-5 in time for n ≥ 3); one output per
        # array of a run (e, s, ṡ, u, K, the end effector, d), cut from the one stacked expression (the same
        # instructions), so that each is written straight into its own array
        pd = ca.SX.sym("pd", nd)
        dt = self.disturbance.expression(t, pd)
        stacked = ca.densify(ca.cse(ca.vertcat(self.outputs(x, th, rs, rds, rdds, dt, ns), dt)))
        rows = [n] * len(names) + [self.outputs.size_out(0)[0] - n * len(names), n]
        self._grid_names = (*names, "ee", "d")
        grid = ca.Function("grid", [x, t, rs, rds, rdds, ns, th, pd],
                           ca.vertsplit(stacked, np.cumsum([0, *rows]).tolist()))
        self._reference = ref.evaluate(self.tgrid)
        self._grid = self._grid_pass(grid)
        self.rhs = ca.Function("rhs", [t, x, p], [dae["ode"]], ["t", "x", "p"], ["xdot"])
        self.x0 = np.concatenate([np.asarray(ref.q0, dtype=float).reshape(n), np.zeros(n)])  # at rest at r(0)

    @property
    def compiled(self) -> bool:
        """Whether the integrator runs compiled code (:mod:`sim.compiled`)."""
        return self.builds["integrator"].how != "vm"

    def _grid_pass(self, grid: ca.Function):
        """``evaluate(noise, theta, pd) -> outputs``: ``grid`` at every point of the output grid in one call, on
        the states of the last run (the integrator's buffer), with the noise samples (N, 2n) (None: none), the
        parameters θ and the disturbance's; each output a new C-ordered (N, rows) array (a run's own).

        Compiled as one C loop over the grid when the loop compiles (θ and the disturbance's parameters are the
        same at every point), else vectorised in NumPy (:class:`~sim.vectorized.Vectorized`)."""
        N, nx = self._X.shape
        refs = [np.ascontiguousarray(self._reference[k], dtype=float) for k in ("r", "rdot", "rddot")]
        if self._compile:
            mapped = grid.map(N, [False] * 6 + [True] * 2, [False] * grid.n_out())
            args = mapped.mx_in()
            vm = ca.Function(f"{self._fname}_grid", args, mapped.call(args))
            self.builds["grid"] = built = compiled.compiled(
                vm, lambda jit: ca.Function(f"{self._fname}_grid", args, mapped.call(args), jit))
            if built.how != "vm":
                fun = built.function
                # CasADi is column-major: the (rows, N) matrix of an input is the C-ordered (N, rows) array, the
                # layout of the integrator's states and of the reference, so both are read where they are (no
                # copy, no transpose per run) and the constant inputs are bound once
                ins = [self._X, self.tgrid.copy(), *refs, np.zeros((N, nx)), np.zeros(fun.nnz_in(6)),
                       np.zeros(fun.nnz_in(7))]
                buffer, run = bind(fun, dict(zip(fun.name_in(), ins, strict=True)), {})

                def evaluate(noise, theta, pd):
                    if noise is not None:
                        ins[5][:] = noise
                    ins[6][:], ins[7][:] = theta, pd
                    # the outputs go straight into new arrays, the run's own: no copy out of a shared buffer
                    outs = [np.empty((N, fun.size_out(k)[0])) for k in range(fun.n_out())]
                    for k, a in enumerate(outs):
                        buffer.set_res(k, memoryview(a))
                    run()
                    return outs
                evaluate.fun, evaluate.buffer = grid, buffer  # the buffer must outlive the evaluations
                return evaluate
        self.builds["grid"] = compiled.Compiled(grid, "vm", "vectorised in NumPy (sim.vectorized)")
        vec = Vectorized(grid, N, fixed=[6, 7])
        rows = [self.tgrid[None, :], *(np.ascontiguousarray(r.T) for r in refs)]  # Vectorized takes (rows, N)
        zeros = np.zeros((nx, N))

        def evaluate(noise, theta, pd):
            outs = [np.zeros((grid.nnz_out(k), N)) for k in range(grid.n_out())]
            vec([np.ascontiguousarray(self._X.T), *rows, zeros if noise is None else np.ascontiguousarray(noise.T),
                 theta, pd], outs)
            return [np.ascontiguousarray(a.T) for a in outs]
        evaluate.fun = grid
        return evaluate

    def point(self, where) -> Point:
        """A :class:`~sim.cases.Point` as is, or masses (n,) with every other parameter nominal."""
        return where if isinstance(where, Point) else point_from_masses(self.spec, where)

    def parameters(self, point, *, amplitude=None, disturbance_seed: int | None = None,
                   noise: np.ndarray | None = None) -> np.ndarray:
        """The integrator parameter p for ``point`` (a :class:`~sim.cases.Point`, or true masses (n,)).

        ``amplitude`` (n,) and ``disturbance_seed`` default to the spec's; ``noise`` (N, 2n) defaults to the
        spec's noise realisation. Both are ignored when the spec has no disturbance / no noise.
        """
        pt = self.point(point)
        parts = [pt.pi, pt.phi, self.disturbance.params(amplitude, disturbance_seed)]
        if self.noisy:
            noise = noise_samples(self.spec.simulation, self.tgrid.size) if noise is None else noise
            parts.append(np.asarray(noise, dtype=float).reshape(self.tgrid.size, 2 * self.n).ravel())
        return np.concatenate(parts)

    def _call(self, fun: ca.Function, p: np.ndarray, where: str, x0: np.ndarray | None = None) -> dict[str, ca.DM]:
        if p.size == self.n:  # masses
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

    def _checked(self, evaluate, results, p: np.ndarray, where: str, x0: np.ndarray, note: str = "") -> None:
        """Run a bound integrator (:func:`bind`); when it fails or writes non-finite ``results``, rerun this loop's
        integrator to name the failure (time, CVODES flag) in the loop's own words."""
        try:
            evaluate()
            ok = all(np.all(np.isfinite(a)) for a in results)
        except RuntimeError:
            ok = False
        if not ok:
            self._call(self.integrator, p, where, np.array(x0, dtype=float))
            raise SimError(f"integrator failed for {where}{note}")

    def simulate(self, point, *, amplitude=None, disturbance_seed: int | None = None,
                 noise: np.ndarray | None = None, offset=None) -> RunResult:
        """One run at ``point`` (a :class:`~sim.cases.Point`, or true masses (n,) with the rest nominal); outputs on
        the grid and the INE/INU quadratures.

        ``amplitude``, ``disturbance_seed`` and ``noise`` as in :meth:`parameters`; ``offset`` (n,) shifts q(0)
        from the reference's start (the arm still starts at rest).
        """
        n = self.n
        pt = self.point(point)
        p = self.parameters(pt, amplitude=amplitude, disturbance_seed=disturbance_seed, noise=noise)
        x0 = self.x0.copy()
        if offset is not None:
            x0[:n] += np.asarray(offset, dtype=float).reshape(n)
        where = f"{self.name} with masses {pt.masses().tolist()}" if pt.mass_scale is not None or \
            pt.name == "masses" else f"{self.name} at case {pt.name!r}"
        self._x0_in[:], self._p_in[:] = x0, p
        self._checked(self._integrate, (self._X, self._Q), p, where, x0)
        Q = self._Q[-1]  # the quadratures at tf
        stats = self._ibuf.stats()
        refs = self._reference
        nd = self.disturbance.n_params
        th = self._ntheta
        ns = p[th + nd:].reshape(self.tgrid.size, 2 * n) if self.noisy else None
        arrays = {"t": self.tgrid.copy(), "q": self._X[:, :n].copy(), "qdot": self._X[:, n:].copy(),
                  "r": refs["r"].copy(), "rdot": refs["rdot"].copy(), "rddot": refs["rddot"].copy(),
                  "ee_ref": refs["p"].copy()}
        # e, s, ṡ, u, K, ee, d: each (N, rows), on the states just written
        arrays.update(zip(self._grid_names, self._grid(ns, p[:th], p[th:th + nd]), strict=True))
        return RunResult(self.law.name, self.ref.trajectory.name, pt.masses().copy(), arrays,
                         INE=float(Q[0]), INU=float(Q[1]), INU_L2=math.sqrt(float(Q[2])),
                         stats={k: int(stats[k]) for k in _STATS if k in stats}, point=pt)

    def simulate_batch(self, points, threads: int = 2) -> dict[str, np.ndarray]:
        """Many runs in one call: ``points`` (masses (m, n), or a list of :class:`~sim.cases.Point`) -> INE (m,),
        INU (m,), final state xf (m, 2n).

        The integrator (output at tf only) is mapped over the samples with CasADi ``map`` on ``threads``
        threads. If the batch fails, the samples are rerun one by one to name the one that fails.
        """
        if isinstance(points, list | tuple) and points and isinstance(points[0], Point):
            pts = list(points)
        else:
            masses = np.atleast_2d(np.asarray(points, dtype=float))
            if masses.shape[1] != self.n:
                raise SimError(f"simulate_batch: masses must have shape (m, {self.n}), got {masses.shape}")
            pts = [point_from_masses(self.spec, m) for m in masses]
        m = len(pts)
        final = compiled.integrator(self._fname + "_final", self._dae, [self.horizon], self._opts,
                                    self._compile).function
        batch = final.map(m, "thread", max(1, int(threads)))
        P = np.stack([self.parameters(pt) for pt in pts], 1)
        try:
            res = batch(x0=np.tile(self.x0[:, None], (1, m)), p=P)
        except RuntimeError:
            for k in range(m):
                self._call(final, P[:, k], f"{self.name} batch sample {k} with masses {pts[k].masses().tolist()}")
            raise SimError(f"integrator failed in the batch of {self.name}") from None
        Q, X = np.asarray(res["qf"]), np.asarray(res["xf"])
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(X))):
            raise SimError(f"integrator returned non-finite values in the batch of {self.name}")
        return {"masses": np.array([pt.masses() for pt in pts]), "INE": Q[0].copy(), "INU": Q[1].copy(),
                "xf": X.T.copy()}
