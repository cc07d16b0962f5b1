"""Benchmark of the closed-loop simulation for n joints (run by hand: ``python bench/sim.py``).

1. One run per n = 2, 3, 4, 6 (``proposed``, every parameter at the high end of its box, default tolerances):
   CasADi CVODES (:class:`sim.ClosedLoop`) against scipy ``solve_ivp`` BDF on the same model, the same controller
   and the same tolerances written with Pinocchio (ABA plant, CRBA/RNEA nominal model: ``tests/pin_loop.py``), in
   this process. Timed: CasADi states only, CasADi whole run (+ e, s, sdot, u, K, tip on the grid, quadratures),
   scipy states only; the largest state difference says they solved the same problem. Beside it, scipy on the very
   same CasADi model (the loop's right-hand side and its exact Jacobian called from solve_ivp): the issue's "same
   model", which separates the integrator from the model evaluation. n = 2 is the paper's arm on
   its circle; n ≥ 3 a vertical rod chain with payload, friction and a sine disturbance on a minimum-jerk joint move.
   Each CasADi figure three ways (:mod:`sim.compiled`): the virtual machine (``compile=False``), compiled with a
   warm cache (the per-run cost once the loop is built), and cold: building the loop with an empty cache (the
   compilation) plus its first run, against one scipy run. The cache is a fresh temporary folder
   (``SMC_VERIFY_CACHE``), so cold is cold. Then the compiled whole run by part (:func:`parts`): the model
   functions CVODES calls, CVODES and CasADi around them, the grid outputs, the rest.
2. Batch mode: ``simulate_batch`` on random points of the box (CasADi ``map`` with threads) for n = 2..6, runs/s,
   against the same points one by one with full outputs (the virtual machine and compiled).

The proposed law's gains come from ``tests/sim_fixture.chain_gains_certificate`` (sampled stand-in bounds: a timing
benchmark needs the law's cost, not a certificate). Each time of part 1 is the least CPU time of this process over
``--reps`` calls (scipy: ``--reps // 3``), the calls compared taking turns (:func:`best`): on a shared machine other
jobs only add time. The cold build is one call: CPU time of this process and of the compiler it starts
(:func:`cpu`), and wall time. Part 2 is wall time (threads). The machine load is printed (``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from pin_loop import PinocchioLoop, quintic  # noqa: E402
from sim_fixture import chain_gains_certificate  # noqa: E402

from sim import ClosedLoop, control_law, reference  # noqa: E402
from sim.cases import point_at, points  # noqa: E402
from sim.closedloop import bind  # noqa: E402
from sim.crosscheck import joint_reference as circle_joint_reference  # noqa: E402
from verify.chain import ChainModel  # noqa: E402
from verify.gains import gain_law  # noqa: E402
from verify.spec import Trajectory, default_spec, parse_spec  # noqa: E402


def chain_spec(n: int):
    """A vertical rod chain of n links with payload, friction, ±10 % inertial and ±20 % friction uncertainty."""
    links = "".join(f"""
[[arm.link]]
length = {0.8 - 0.08 * i:.3f}
mass = {4.0 / (i + 1):.4f}
com = {(0.8 - 0.08 * i) / 2:.4f}
inertia = {4.0 / (i + 1) * (0.8 - 0.08 * i) ** 2 / 12:.6f}
viscous = 0.2
coulomb = 0.1
""" for i in range(n))
    q = ", ".join(["[-3.14159, 3.14159]"] * (n - 1))
    return parse_spec(f"""[arm]
gravity = 9.81
{links}
[arm.payload]
mass = 0.3
[uncertainty]
mass = {[0.1] * n}
inertia = {[0.1] * n}
payload = 0.2
friction = {[0.2] * n}
disturbance = {[0.2] * n}
q = [{q}]
[controller]
lambda = {[5.0] * n}
eta = {[0.01] * n}
tanh_slope = 1000.0
[simulation]
disturbance = "sine"
disturbance_amplitude = {[0.1] * n}
""")


def setup(n: int, compile: bool = False):
    """(spec, loop, point, numpy reference, gains, build seconds (wall, cpu)) of the benchmark run for n joints."""
    if n == 2:
        spec = default_spec()
        ref = reference(spec.trajectory[0], spec.arm)

        def ref_fn(t):
            r, rd, rdd = circle_joint_reference(spec.trajectory[0], spec.arm.lengths, [t])
            return r[0], rd[0], rdd[0]
    else:
        spec = chain_spec(n)
        start, end = np.linspace(0.2, -0.3, n), np.linspace(0.9, 0.4, n)
        traj = Trajectory(name="joint", kind="quintic", tf=2.0, q_start=tuple(start), q_end=tuple(end))
        ref, ref_fn = reference(traj, spec.arm), quintic(start, end, 2.0)
    model = ChainModel(spec.arm)
    gains = gain_law(spec, chain_gains_certificate(spec))
    law = control_law("proposed", spec, model, ref, gains)
    t0, c0 = time.perf_counter(), cpu()
    loop = ClosedLoop(spec, model, ref, law, compile=compile)
    build = time.perf_counter() - t0, cpu() - c0
    point = points(spec)[1 if n == 2 else 2]  # +27 % (paper) / every parameter high
    return spec, loop, point, ref_fn, gains, build


def scipy_same_model(loop: ClosedLoop, p: np.ndarray, rtol: float, atol: float):
    """solve_ivp BDF on the loop's own CasADi right-hand side and its exact Jacobian (one call each per use)."""
    from scipy.integrate import solve_ivp

    jac = loop.rhs.factory("rhs_jac", ["t", "x", "p"], ["jac:xdot:x"])
    f = lambda t, x: np.asarray(loop.rhs(t, x, p)).ravel()  # noqa: E731
    J = lambda t, x: np.asarray(jac(t, x, p))  # noqa: E731
    return solve_ivp(f, (0.0, float(loop.tgrid[-1])), loop.x0, method="BDF", t_eval=loop.tgrid, rtol=rtol,
                     atol=atol, jac=J)


def cpu() -> float:
    """CPU time (s) of this process and of its finished children (the C compiler the JIT starts)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def best(funs, reps: int) -> list[float]:
    """The least CPU time (s) of this process over ``reps`` rounds of calling each of ``funs`` once, in turn.

    On a shared machine CPU time, not wall time, is what a call costs (waiting for a core is not counted), the
    minimum is the stable figure (other jobs only ever add), and taking turns lets the calls compared see the
    same conditions. Everything timed here runs on one thread.
    """
    times = [[] for _ in funs]
    for _ in range(reps):
        for t, fun in zip(times, funs, strict=True):
            t0 = time.process_time()
            fun()
            t.append(time.process_time() - t0)
    return [min(t) for t in times]


def parts(loop: ClosedLoop, point, reps: int) -> str:
    """Where a compiled whole run goes (ms), each part timed on its own (:func:`best` of ``3 reps``: the parts are
    differences of small times): the integration, split
    into the model functions CVODES calls (calls per run × the cost of one call, measured from here less that of
    calling a function that does nothing) and the rest (CVODES' own stepping and linear algebra, CasADi's calls
    into it, the output grid's interpolation); the grid outputs (one compiled C loop); the rest of
    :meth:`ClosedLoop.simulate` (Python, copies). Beside it, what CasADi's timing of every call costs: it reads
    the process's CPU clock (a system call, ``clock()``) at the start and end of each, whatever ``record_time``
    says, estimated as two calls of ``time.process_time`` (the same clock) per call. The parts are differences
    of minima taken apart, so under a heavy load they need not add up (a negative rest is that noise)."""
    reps *= 3
    p = loop.parameters(point)
    th, nd, N = loop._ntheta, loop.disturbance.n_params, loop.tgrid.size
    noise = p[th + nd:].reshape(N, 2 * loop.n) if loop.noisy else None
    loop._x0_in[:], loop._p_in[:] = loop.x0, p
    names = ("daeF", "quadF", "jacF")
    loop._integrate()
    before = loop._ibuf.stats()
    loop._integrate()
    after = loop._ibuf.stats()
    calls = {f: after[f"n_call_{f}"] - before[f"n_call_{f}"] for f in names}
    x = loop._X[N // 2].copy()  # a state of the run
    nop = ca.Function("nop", [ca.SX.sym("x")], [ca.SX(0)])
    bound = [bind(nop, {}, {})]
    for f in names:
        fun = loop.integrator.get_function(f)
        bound.append(bind(fun, {"x": x, "p": p}, {k: np.zeros(fun.nnz_out(k)) for k in fun.name_out()}))
    per = [t / 200 for t in best([lambda ev=ev: [ev() for _ in range(200)] for _, ev in bound], reps)]
    model = {f: calls[f] * (t - per[0]) for f, t in zip(names, per[1:], strict=True)}
    t_int, t_grid, t_whole, t_clock = best([loop._integrate, lambda: loop._grid(noise, p[:th], p[th:th + nd]),
                                            lambda: loop.simulate(point),
                                            lambda: [time.process_time() for _ in range(1000)]], reps)
    timers = 2 * sum(calls.values()) * t_clock / 1000
    ms = 1e3
    return (f"whole run {t_whole * ms:.2f} ms = integration {t_int * ms:.2f} (model functions "
            + ", ".join(f"{f} {calls[f]} x {(t - per[0]) * 1e6:.2f} us = {model[f] * ms:.2f}"
                        for f, t in zip(names, per[1:], strict=True))
            + f"; CVODES and CasADi around them {(t_int - sum(model.values())) * ms:.2f}, of which CasADi's timing "
            f"of each call ~{timers * ms:.2f}) + grid outputs {t_grid * ms:.2f} + the rest "
            f"{(t_whole - t_int - t_grid) * ms:.2f}")


def one_run(n: int, reps: int) -> None:
    spec, vm, point, ref_fn, gains, build_vm = setup(n, compile=False)
    _, cold, _, _, _, build_cold = setup(n, compile=True)  # an empty cache: compiles
    if not cold.compiled:
        print(f"n = {n}: not compiled ({cold.builds['integrator'].detail}); virtual machine only")
    t0 = time.process_time()
    cold.simulate(point)
    first_cold = time.process_time() - t0
    _, loop, _, _, _, build_warm = setup(n, compile=True)  # the same loop again: from the cache
    assert all(b.how == "cache" for b in loop.builds.values()) or not cold.compiled, loop.builds
    t0 = time.process_time()
    res = loop.simulate(point)
    first_warm = time.process_time() - t0
    ref = vm.simulate(point)
    same_bits = all(np.array_equal(res.arrays[k], ref.arrays[k]) for k in ref.arrays) and res.INE == ref.INE
    p = loop.parameters(point)
    # states only: the integrator's public call (its DM results converted to NumPy)
    t_whole_vm, t_states_vm, t_whole, t_states = best([
        lambda: vm.simulate(point), lambda: vm.integrator(x0=vm.x0, p=p),
        lambda: loop.simulate(point), lambda: loop.integrator(x0=loop.x0, p=p)], reps)
    sim = spec.simulation
    peer = PinocchioLoop(spec, point, "proposed", ref_fn, gains)
    sol = peer.solve(loop.x0, loop.tgrid, sim.rtol, sim.atol)
    t_scipy, = best([lambda: peer.solve(loop.x0, loop.tgrid, sim.rtol, sim.atol)], max(1, reps // 3))
    diff = np.abs(np.hstack([res.arrays["q"], res.arrays["qdot"]]) - sol.y.T).max()
    same = scipy_same_model(vm, p, sim.rtol, sim.atol)
    t_same, = best([lambda: scipy_same_model(vm, p, sim.rtol, sim.atol)], max(1, reps // 3))
    diff_same = np.abs(np.hstack([res.arrays["q"], res.arrays["qdot"]]) - same.y.T).max()
    t_cold = build_cold[1] + first_cold
    where = parts(loop, point, reps) if loop.compiled else ""
    print(f"n = {n}: {loop.name} at {point.name}, {loop.tgrid.size} outputs, rtol = {sim.rtol:g}, atol = {sim.atol:g}; "
          f"build: virtual machine {build_vm[0]:.2f} s, compiling {build_cold[1]:.2f} s CPU ({build_cold[0]:.2f} s "
          f"wall), from the cache {build_warm[1]:.2f} s CPU; compiled run equals the virtual machine's to the last "
          f"bit: {same_bits}")
    print(f"  CasADi CVODES states: virtual machine {t_states_vm * 1e3:.1f} ms, compiled {t_states * 1e3:.1f} ms "
          f"({res.stats.get('nsteps')} steps); whole run: virtual machine {t_whole_vm * 1e3:.1f} ms, compiled "
          f"{t_whole * 1e3:.1f} ms; first run after compiling {first_cold * 1e3:.1f} ms")
    print(f"  scipy BDF + Pinocchio states {t_scipy * 1e3:.1f} ms ({sol.nfev} RHS calls, {sol.njev} Jacobians): "
          f"whole-run ratio virtual machine {t_scipy / t_whole_vm:.1f}x, compiled {t_scipy / t_whole:.1f}x; "
          f"max |state difference| = {diff:.2e}")
    print(f"  scipy BDF on the same CasADi model {t_same * 1e3:.1f} ms ({same.nfev} RHS calls, {same.njev} "
          f"Jacobians; max |state difference| = {diff_same:.2e}): whole-run ratio virtual machine "
          f"{t_same / t_whole_vm:.1f}x, compiled warm {t_same / t_whole:.1f}x (target >= 30x), cold (compile + "
          f"first run) {t_same / t_cold:.2f}x, first run of a process with a warm cache (load + run) "
          f"{t_same / (build_warm[1] + first_warm):.1f}x", flush=True)
    if where:
        print(f"  compiled, by part: {where}", flush=True)


def batch(n: int, samples: int, threads: int) -> None:
    for compile in (False, True):
        rng = np.random.default_rng(0)  # the same points both ways
        spec, loop, point, _, _, _ = setup(n, compile)
        c = np.array([*spec.uncertainty.mass, *spec.uncertainty.inertia, spec.uncertainty.payload,
                      *spec.uncertainty.friction])
        pts = [point_at(spec, f"s{k}", o) for k, o in enumerate(rng.uniform(-1, 1, (samples, c.size)) * c)]
        loop.simulate_batch(pts[:2], threads=threads)  # warm-up (and, compiled, the final-value integrator)
        t0 = time.perf_counter()
        out = loop.simulate_batch(pts, threads=threads)
        t_batch = time.perf_counter() - t0
        k = min(samples, 8)
        t0 = time.perf_counter()
        serial = [loop.simulate(pt).INE for pt in pts[:k]]
        t_serial = time.perf_counter() - t0
        agree = np.abs(np.array(serial) - out["INE"][:k]).max()
        print(f"batch n = {n} ({'compiled' if loop.compiled else 'virtual machine'}): {samples} runs in "
              f"{t_batch:.2f} s = {samples / t_batch:.1f} runs/s ({threads} threads, final values only); one by one "
              f"with full outputs {k / t_serial:.1f} runs/s; INE agree to {agree:.1e} (absolute; INE ≈ "
              f"{np.mean(serial):.2e})", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=9, help="best of REPS for CasADi, of REPS // 3 for scipy")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--n", type=int, nargs="*", default=[2, 3, 4, 6])
    ap.add_argument("--batch-n", type=int, nargs="*", default=[2, 3, 4, 5, 6])
    args = ap.parse_args()
    # a fresh cache: the cold figures compile, the warm ones load what this run compiled
    os.environ["SMC_VERIFY_CACHE"] = tempfile.mkdtemp(prefix="bench-sim-cache-")
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} CPUs)")
    for n in args.n:
        one_run(n, args.reps)
    for n in args.batch_n:
        batch(n, args.samples, args.threads)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    shutil.rmtree(os.environ["SMC_VERIFY_CACHE"], ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
