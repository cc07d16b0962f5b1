"""Benchmark of the closed-loop simulation (run by hand: ``python bench/sim.py [--cert CERT.json]``).

1. One run (proposed, circle, +27 % masses, default tolerances) with CasADi CVODES and with scipy
   ``solve_ivp`` BDF on the independent numpy right-hand side of :mod:`sim.crosscheck`, in this process;
   prints the wall-time ratio (target: CasADi >= 30x faster) and the largest state difference.
2. The whole default sweep (18 runs; references, baseline gains and integrators built inside the timing;
   the certificate is not) (target: < 3 s).
3. Batch mode: ``simulate_batch`` on N mass samples drawn uniformly from the certified box, CasADi ``map``
   with threads, against the same samples one by one; prints runs per second.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim import ClosedLoop, control_law, prepare, run_sweep, simulate_batch  # noqa: E402
from sim.crosscheck import NumpyLoop  # noqa: E402
from verify.spec import default_spec  # noqa: E402


def _certificate(spec, path):
    if path:
        return json.loads(Path(path).read_text())
    import verify

    print("computing the certificate with verify.certify (not timed) ...", flush=True)
    return verify.certify(spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cert", default=None)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    spec = default_spec()
    cert = _certificate(spec, args.cert)
    setup = prepare(spec, cert)
    ref = setup.references["circle"]
    masses = np.asarray(spec.arm.masses) * 1.27
    loop = ClosedLoop(spec, setup.model, ref, control_law("proposed", spec, setup.model, ref, setup.gains))
    loop.simulate(masses)  # warm-up
    reps = 10
    t0 = time.perf_counter()
    for _ in range(reps):
        res = loop.simulate(masses)
    t_casadi = (time.perf_counter() - t0) / reps
    loop.integrator(x0=loop.x0, p=masses)
    t0 = time.perf_counter()
    for _ in range(reps):
        loop.integrator(x0=loop.x0, p=masses)
    t_integrate = (time.perf_counter() - t0) / reps
    sim = spec.simulation
    npl = NumpyLoop(spec, ref.trajectory, "proposed", masses, gains=setup.gains, q0=ref.q0)
    t0 = time.perf_counter()
    sol = npl.solve(loop.tgrid, sim.rtol, sim.atol)
    t_scipy = time.perf_counter() - t0
    diff = np.abs(np.hstack([res.arrays["q"], res.arrays["qdot"]]) - sol.y.T).max()
    print(f"one run (proposed-circle-p27, rtol={sim.rtol:g}, atol={sim.atol:g}, {loop.tgrid.size} outputs):")
    print(f"  CasADi CVODES, states on the grid + quadratures {t_integrate * 1e3:8.1f} ms "
          f"({res.stats.get('nsteps')} steps)")
    print(f"  CasADi whole run (+ e, s, sdot, u, K, ee on the grid) {t_casadi * 1e3:8.1f} ms")
    print(f"  scipy BDF, states on the grid {t_scipy * 1e3:8.1f} ms ({sol.nfev} RHS calls, {sol.njev} Jacobians)")
    print(f"  ratio scipy/CasADi: like for like (states) {t_scipy / t_integrate:.1f}x, against the whole run "
          f"{t_scipy / t_casadi:.1f}x (target >= 30x); max |state difference| = {diff:.2e}")

    t0 = time.perf_counter()
    sweep = run_sweep(prepare(spec, cert))
    t_sweep = time.perf_counter() - t0
    print(f"default sweep: {len(sweep.metrics)} runs in {t_sweep:.2f} s (target < 3 s)")

    rng = np.random.default_rng(0)
    c = np.asarray(spec.uncertainty.mass)
    samples = np.asarray(spec.arm.masses) * (1 + rng.uniform(-1, 1, (args.samples, 2)) * c)
    simulate_batch(setup, "proposed", "circle", samples[:2], threads=args.threads)  # warm-up
    t0 = time.perf_counter()
    batch = simulate_batch(setup, "proposed", "circle", samples, threads=args.threads)
    t_batch = time.perf_counter() - t0
    n_serial = min(args.samples, 40)
    t0 = time.perf_counter()
    serial = [loop.simulate(m).INE for m in samples[:n_serial]]
    t_serial = time.perf_counter() - t0
    agree = np.abs(np.array(serial) - batch["INE"][:n_serial]).max() / max(serial)
    print(f"batch: {args.samples} samples in {t_batch:.2f} s = {args.samples / t_batch:.0f} runs/s "
          f"({args.threads} threads, final values only); one by one with full outputs: "
          f"{n_serial / t_serial:.0f} runs/s; INE agree to {agree:.1e} (relative)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
