"""Does the campaign's executor pay for the certificate's own independent work? (by hand:
``python bench/verify_parallel.py [--workers 2] [--rays 16] [--nlink SPEC]``)

Two candidates, each timed in-process (as :mod:`verify` runs it) and on an embedded Dask ``LocalCluster`` of
``--workers`` single-threaded workers (the campaign's engine), the cluster started before the clock:

1. **frontier rays** (:func:`verify.maxunc.max_uncertainty`, the paper's arm, formulation ``product``): in-process
   the rays share one oracle, so a box bounded for one ray decides probes of the others (reuse); on Dask each ray
   is a task with its own oracle (no reuse across tasks). Same answers are asserted.
2. **the margin's probes** (:func:`verify.margin.scaling_margin`, an n-link spec): the bisection is sequential, so
   the parallel form evaluates ``--workers`` scales per round (k-section of the bracket): fewer rounds, each as
   long as its slowest probe. Same bracket is asserted (both stop at ``tol``).

Prints the wall times, the load average, and what an idle machine would give; writes nothing but ``--json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from verify.spec import default_spec, load_spec  # noqa: E402


def one_ray(spec, formulation, direction, tau, tol, grid):
    """The frontier point of one ray with an oracle of its own (a Dask task)."""
    from verify import maxunc

    st = maxunc.SearchSettings(tol=tol)
    oracle = maxunc._Oracle(spec, st)
    guess = maxunc._grid_guess(spec, formulation, direction, tau, tol, grid)
    s, und = maxunc._bracket(lambda s: oracle.decide(formulation, (s * direction[0], s * direction[1]), tau),
                             guess, tol)
    return s, und, oracle.bb_calls


def rays_in_process(spec, formulation, directions, tol):
    """The rays as max_uncertainty runs them: one shared oracle."""
    from verify import maxunc

    st = maxunc.SearchSettings(tol=tol)
    oracle = maxunc._Oracle(spec, st)
    out = []
    for d in directions:
        guess = maxunc._grid_guess(spec, formulation, d, 1.0, tol, st.grid)
        out.append(maxunc._bracket(lambda s, d=d: oracle.decide(formulation, (s * d[0], s * d[1]), 1.0),
                                   guess, tol))
    return out, oracle.bb_calls


def probe_task(spec, formulation, scale):
    from verify.margin import probe

    t0 = time.perf_counter()
    return probe(spec, formulation, scale), time.perf_counter() - t0


def margin_ksection(spec, formulation, tol, submit_many, k):
    """scaling_margin's search with k probes per round: galloping by factor 2^k, then k-section of the bracket.
    ``submit_many(scales)`` -> outcomes in order."""
    from verify.margin import _largest_scale

    hi = _largest_scale(spec) * (1 - 1e-9)
    lo, hi_status, rounds, probes = 0.0, None, 0, {}
    s = min(1.0, hi)
    scales = [min(s * 2 ** j, hi) for j in range(k)]
    while True:
        scales = sorted(set(scales))
        outcomes = submit_many(scales)
        rounds += 1
        probes.update({repr(x): o for x, o in zip(scales, outcomes, strict=True)})
        for x, o in zip(scales, outcomes, strict=True):
            if o == "certified":
                lo = max(lo, x)
            else:
                hi, hi_status = min(hi, x), o
                break
        if hi_status is None:
            if lo >= hi:
                hi_status = "limit"
                break
            scales = [min(lo * 2 ** (j + 1), hi) for j in range(k)]
            continue
        if hi - lo <= tol:
            break
        scales = [lo + (hi - lo) * (j + 1) / (k + 1) for j in range(k)]
    return {"margin": lo, "above": hi, "above_status": hi_status, "rounds": rounds, "probes": len(probes)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rays", type=int, default=16)
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--formulation", default="product")
    ap.add_argument("--nlink", default=str(Path(__file__).resolve().parent.parent / "examples/nlink/arm3.toml"))
    ap.add_argument("--margin-tol", type=float, default=0.05)
    ap.add_argument("--pair", nargs="*", type=float, default=None, metavar="SCALE",
                    help="instead of the whole margin search: these probes in sequence in-process, then all at "
                         "once on Dask (one round of the k-section)")
    ap.add_argument("--skip", nargs="*", default=(), choices=("rays", "margin"))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    from verify.certificate import ray_directions
    from verify.margin import scaling_margin
    from verify.maxunc import SearchSettings

    figures: dict = {"workers": args.workers, "load_average_start": os.getloadavg()}
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0")
    client = Client(cluster)
    try:
        if "rays" not in args.skip:
            spec, f = default_spec(), args.formulation
            directions = ray_directions(args.rays)
            client.run(lambda: __import__("verify.maxunc"))  # imports before the clock
            t0 = time.perf_counter()
            seq, calls = rays_in_process(spec, f, directions, args.tol)
            t_seq = time.perf_counter() - t0
            t0 = time.perf_counter()
            futs = [client.submit(one_ray, spec, f, d, 1.0, args.tol, SearchSettings().grid, pure=False)
                    for d in directions]
            par = client.gather(futs)
            t_par = time.perf_counter() - t0
            assert all(abs(a[0] - b[0]) <= args.tol for a, b in zip(seq, par, strict=True)), (seq, par)
            figures["rays"] = {"rays": len(directions), "formulation": f, "in_process_s": t_seq,
                               "dask_s": t_par, "speedup": t_seq / t_par, "bb_calls_shared_oracle": calls,
                               "bb_calls_one_oracle_per_ray": sum(p[2] for p in par),
                               "load_average": os.getloadavg()}
            print(f"frontier rays ({len(directions)}, {f}): in-process {t_seq:.1f} s ({calls} branch-and-bound "
                  f"calls, shared oracle) vs Dask {t_par:.1f} s ({sum(p[2] for p in par)} calls, one oracle per "
                  f"ray) -> x{t_seq / t_par:.2f}; load {os.getloadavg()[0]:.1f}", flush=True)
        if args.pair:
            spec, f = load_spec(args.nlink), args.formulation
            # warm-up: a small probe in every process (imports, the chain model's functions) before the clock
            client.run(probe_task, spec, f, 0.1)
            probe_task(spec, f, 0.1)
            t0 = time.perf_counter()
            seq = [probe_task(spec, f, s) for s in args.pair]
            t_seq = time.perf_counter() - t0
            t0 = time.perf_counter()
            par = client.gather([client.submit(probe_task, spec, f, s, pure=False) for s in args.pair])
            t_par = time.perf_counter() - t0
            assert [o for o, _ in seq] == [o for o, _ in par], (seq, par)
            figures["probes"] = {"spec": args.nlink, "formulation": f, "scales": args.pair,
                                 "outcomes": [o for o, _ in seq], "in_process_each_s": [t for _, t in seq],
                                 "dask_each_s": [t for _, t in par], "in_process_s": t_seq, "dask_s": t_par,
                                 "speedup": t_seq / t_par, "load_average": os.getloadavg()}
            print(f"margin probes {args.pair} ({Path(args.nlink).name}, {f}): {[o for o, _ in seq]}; in sequence "
                  f"{t_seq:.1f} s ({', '.join(f'{t:.1f}' for _, t in seq)}) vs at once on Dask {t_par:.1f} s "
                  f"({', '.join(f'{t:.1f}' for _, t in par)} inside the workers) -> x{t_seq / t_par:.2f}; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
        elif "margin" not in args.skip:
            spec = load_spec(args.nlink)
            f = args.formulation
            t0 = time.perf_counter()
            ref = scaling_margin(spec, f, tol=args.margin_tol)
            t_seq = time.perf_counter() - t0

            def on_dask(scales):
                return [o for o, _ in client.gather([client.submit(probe_task, spec, f, s, pure=False)
                                                     for s in scales])]

            t0 = time.perf_counter()
            par = margin_ksection(spec, f, args.margin_tol, on_dask, args.workers)
            t_par = time.perf_counter() - t0
            # both brackets hold the margin: a certified lower end and a not-certified upper end
            assert par["margin"] <= ref["above"] and ref["margin"] <= par["above"], (ref, par)
            figures["margin"] = {"spec": args.nlink, "formulation": f, "tol": args.margin_tol,
                                 "in_process_s": t_seq, "in_process_probes": len(ref["probes"]),
                                 "in_process_margin": [ref["margin"], ref["above"], ref["above_status"]],
                                 "dask_s": t_par, "dask_rounds": par["rounds"], "dask_probes": par["probes"],
                                 "dask_margin": [par["margin"], par["above"], par["above_status"]],
                                 "speedup": t_seq / t_par, "load_average": os.getloadavg()}
            print(f"margin ({Path(args.nlink).name}, {f}, tol {args.margin_tol}): in-process {t_seq:.1f} s, "
                  f"{len(ref['probes'])} probes, [{ref['margin']:.4g}, {ref['above']:.4g}] vs Dask "
                  f"{args.workers}-section {t_par:.1f} s, {par['rounds']} rounds of {par['probes']} probes, "
                  f"[{par['margin']:.4g}, {par['above']:.4g}] -> x{t_seq / t_par:.2f}; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
    finally:
        client.close()
        cluster.close()
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    print(json.dumps({k: v for k, v in figures.items() if k != "load_average_start"}, default=str)[:2000])
    return 0 if all(math.isfinite(v.get("speedup", 1.0)) for v in figures.values() if isinstance(v, dict)) else 1


if __name__ == "__main__":
    sys.exit(main())
