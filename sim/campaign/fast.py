"""A lean evaluation of one campaign run: the closed loop's own DAE, compiled, and only what a row needs.

:meth:`sim.closedloop.ClosedLoop.simulate` returns every array of a run (q, q̇, e, s, ṡ, u, K, the end effector,
the reference, the disturbance) as NumPy copies of CasADi matrices. A campaign row needs the quadratures (INE,
INU) and, on the output grid, q (for the q2 range), s, ṡ and u (peak torque, total variation, chattering, the
reachability margin, the reach times). Profiling a 200-run campaign (bench/campaign.py) put ~17 % of a run in
NumPy -> CasADi -> NumPy conversions and ~25 % in evaluating the 12 output rows with CasADi's virtual machine.

:class:`FastLoop` runs the same integrator problem — the loop's DAE (``loop._dae``), the same options and the
same output grid, so every metric is the one :func:`sim.metrics.run_metrics` reads off the grid — with

* the DAE's functions compiled to C (:mod:`sim.compiled`: the system C compiler, no fast-math, cached on disk;
  the loop's own integrator when the loop is compiled) when a compiler is available;
* only the output rows s, ṡ, u evaluated on the grid, by one compiled function that loops over the grid (cached
  the same way);
* inputs and outputs exchanged through CasADi function buffers that read and write NumPy arrays in place.

It returns a :class:`sim.closedloop.RunResult` whose ``arrays`` hold only t, q, q̇, s, ṡ and u (what
:func:`~sim.metrics.run_metrics` reads); the worst run of a campaign is re-simulated with the full
:meth:`~sim.closedloop.ClosedLoop.simulate` for its trajectory file.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .. import compiled
from ..closedloop import _STATS, ClosedLoop, RunResult, bind
from ..compiled import jit_options
from ..errors import SimError

__all__ = ["FastLoop", "jit_options"]

ROWS = ("s", "sdot", "u")
"""Output rows a campaign row needs besides the state (see the module docstring)."""


class FastLoop:
    """The run of :class:`~sim.closedloop.ClosedLoop` ``loop`` at a point, computed leanly (module docstring).

    Parameters
    ----------
    loop : the closed loop (its DAE, integrator options, output grid, reference and disturbance are reused).
    compile : compile the functions to C (default: when a C compiler is found; else CasADi's virtual machine).
    """

    def __init__(self, loop: ClosedLoop, compile: bool | None = None):
        self.loop = loop
        if compile and jit_options() is None:
            raise SimError("FastLoop(compile=True): no C compiler (gcc) for CasADi's JIT")
        self.nq = loop.x0.size // 2
        self._build(loop, compile is not False)

    def _build(self, loop: ClosedLoop, compile: bool) -> None:
        n, nx = loop.tgrid.size, loop.x0.size
        # the same integrator problem as the loop's (name, DAE, grid, options): one cache entry for both
        self.builds = {"integrator": loop.builds["integrator"] if loop.compiled == compile else
                       compiled.integrator(loop._fname, loop._dae, loop.tgrid, loop._opts, compile)}
        self.integrator = self.builds["integrator"].function
        # the output rows of ROWS, cut from the loop's stacked output (its names and their row counts)
        # every named output has one row per joint but the end effector, which takes the remaining rows
        total = loop.outputs.size_out(0)[0]
        sizes = {k: self.nq for k in loop._output_names if k != "ee"}
        sizes["ee"] = total - sum(sizes.values())
        offsets, at = {}, 0
        for k in loop._output_names:
            offsets[k], at = at, at + sizes.get(k, 0)
        pick = np.concatenate([np.arange(offsets[k], offsets[k] + sizes[k]) for k in ROWS]).tolist()
        args = loop.outputs.sx_in()
        rows = ca.Function("campaign_rows", args, [loop.outputs.call(args)[0][pick, :]])
        # the map over the grid is compiled as a whole: a C loop, not one generic call per grid point (÷ 2.5)
        mapped = rows.map(n)
        grid_args = mapped.mx_in()
        vm = ca.Function("campaign_rows_on_grid", grid_args, mapped.call(grid_args))
        self.builds["rows"] = compiled.compiled(vm, lambda jit: ca.Function(
            "campaign_rows_on_grid", grid_args, mapped.call(grid_args), jit)) if compile else \
            compiled.Compiled(vm, "vm", "not asked to compile")
        self._rows = self.builds["rows"].function
        self.compiled = all(b.how != "vm" for b in self.builds.values())
        self._sizes = [sizes[k] for k in ROWS]
        refs = loop._reference
        # CasADi is column-major: a (rows, n) matrix is the C-ordered (n, rows) array
        self._ref = [np.ascontiguousarray(refs[k], dtype=float) for k in ("r", "rdot", "rddot")]
        self._X = np.zeros((n, nx))
        self._Q = np.zeros((n, self.integrator.size_out("qf")[0]))
        self._Y = np.zeros((n, len(pick)))
        self._x0 = np.zeros(nx)
        self._p = np.zeros(self.integrator.size_in("p")[0])
        self._m = np.zeros((n, loop.outputs.size_in(1)[0]))
        self._d = np.zeros((n, loop.outputs.size_in(5)[0]))
        self._noise = np.zeros((n, loop.outputs.size_in(6)[0]))
        # buffers: the integrator reads x0, p and writes xf, qf; the rows read the grid arrays and write Y
        self._ibuf, self._integrate = bind(self.integrator, {"x0": self._x0, "p": self._p},
                                           {"xf": self._X, "qf": self._Q})
        self._obuf, self._evaluate = bind(self._rows, dict(zip(self._rows.name_in(), (
            self._X, self._m, *self._ref, self._d, self._noise), strict=True)), {self._rows.name_out(0): self._Y})

    def simulate(self, point, *, amplitude=None, disturbance_seed: int | None = None,
                 noise: np.ndarray | None = None, offset=None) -> RunResult:
        """The run of :meth:`ClosedLoop.simulate` with the same arguments; ``arrays`` = t, q, qdot, s, sdot, u."""
        loop = self.loop
        p = loop.parameters(point, amplitude=amplitude, disturbance_seed=disturbance_seed, noise=noise)
        # the integrator parameter is (model parameters, disturbance parameters, noise samples): the outputs take
        # the first part as their second input
        th, nd = self._m.shape[1], loop.disturbance.n_params
        self._p[:] = p
        self._x0[:] = loop.x0
        if offset is not None:
            self._x0[:self.nq] += np.asarray(offset, dtype=float).reshape(self.nq)
        loop._checked(self._integrate, (self._X, self._Q), p, f"{loop.name} at parameters "
                      f"{np.round(p[:th], 12).tolist()}", self._x0, " (compiled campaign integrator)")
        self._m[:] = p[None, :th]
        self._d[:] = loop.disturbance.evaluate(loop.tgrid, p[th:th + nd])
        self._noise[:] = p[th + nd:].reshape(self._noise.shape) if loop.noisy else 0.0
        self._evaluate()
        X, Q, Y = self._X, self._Q, self._Y
        arrays = {"t": loop.tgrid, "q": X[:, :self.nq].copy(), "qdot": X[:, self.nq:].copy()}
        at = 0
        for k, size in zip(ROWS, self._sizes, strict=True):
            arrays[k] = Y[:, at:at + size].copy()
            at += size
        stats = self._ibuf.stats()
        pt = loop.point(point)
        return RunResult(loop.law.name, loop.ref.trajectory.name, pt.masses().copy(), arrays,
                         INE=float(Q[-1, 0]), INU=float(Q[-1, 1]), INU_L2=math.sqrt(float(Q[-1, 2])),
                         stats={k: int(stats[k]) for k in _STATS if k in stats}, point=pt)
