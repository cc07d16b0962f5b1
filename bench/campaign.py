"""Benchmark of the robustness campaigns (run by hand: ``python bench/campaign.py [--cert CERT.json]``).

The paper's design (default spec, ``proposed`` on the circle, the spec's formulation), on an embedded
``LocalCluster`` with ``--workers`` workers (default 2, this machine's cores):

0. the CPU time of one run in this process (``--cpu-runs`` runs): with the wall times below it separates the
   machine's load from the work (an idle machine would do N runs in about N × that / workers);
1. ``--mc`` Monte Carlo runs (default 10 000) over the certified mass box (target: < 2 min on 2 cores);
2. Dask overhead on ``--overhead`` runs (default 2 000): a ``multiprocessing`` pool of as many processes running
   the same batches with nothing else, against the whole campaign on Dask (store, summary, worst run re-simulated)
   and against Dask's map of the same batches alone (target: ≤ 10 %); all warmed up (closed loop built and
   compiled in every process) before the clock starts, ``--repeat`` interleaved rounds, minima compared (the
   machine is shared: a single timing mostly measures the neighbours);
3. falsification of INE within ``--falsify`` runs (default 200) against the worst of the box's vertices and of the
   2 000 Monte Carlo runs of step 2.

Every campaign writes into a fresh folder under ``--out`` (default: a temporary folder); nothing is reused.
The load average is printed with each figure and kept in ``bench.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim.campaign import Campaign, run_campaign  # noqa: E402
from sim.campaign.engine import DaskEngine, batches_of  # noqa: E402
from sim.campaign.runs import context, montecarlo_point, run_batch, warm  # noqa: E402
from verify.spec import default_spec, spec_to_dict  # noqa: E402


def _campaign(spec, cert, out, method, runs, objective="INE"):
    c = Campaign(spec, cert, Path(out), method, runs, objective, 0, "proposed", None, None)
    c.check()
    return c


def _timed(c, engine):
    t0 = time.perf_counter()
    s = run_campaign(c, engine)
    return time.perf_counter() - t0, s


def _pool_batch(args):
    return run_batch(*args)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cert", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mc", type=int, default=10000)
    ap.add_argument("--overhead", type=int, default=2000)
    ap.add_argument("--falsify", type=int, default=200)
    ap.add_argument("--cpu-runs", type=int, default=100, help="runs timed in-process for the CPU cost of a run")
    ap.add_argument("--repeat", type=int, default=2, help="rounds of the overhead timing")
    ap.add_argument("--skip", nargs="*", default=(), choices=("overhead", "falsify", "montecarlo"))
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-campaign-"))
    out.mkdir(parents=True, exist_ok=True)
    spec = default_spec()
    if args.cert:
        cert = json.loads(Path(args.cert).read_text())
    else:
        import verify

        print("computing the certificate (not timed) ...", flush=True)
        cert = verify.certify(spec, with_max_uncertainty=False)
    ctx = context(spec_to_dict(spec), cert, "proposed", spec.trajectory[0].name)
    figures: dict = {"workers": args.workers, "formulation": spec.controller.formulation,
                     "load_average_start": os.getloadavg()}
    # CPU time of a run in this process: with the wall time of a campaign it tells load from work
    dims = _campaign(spec, cert, out / "cpu", "montecarlo", 1).dims
    sample = [montecarlo_point(spec, dims, 99, i) for i in range(args.cpu_runs)]
    run_batch(ctx, [0], sample[:1])  # builds and compiles the loop
    c0 = time.process_time()
    run_batch(ctx, list(range(args.cpu_runs)), sample)
    cpu = (time.process_time() - c0) / args.cpu_runs
    figures["cpu_s_per_run"] = cpu
    print(f"a run costs {cpu * 1e3:.1f} ms of CPU in one process; an idle machine would do 10 000 runs in "
          f"~{10000 * cpu / args.workers:.0f} s on {args.workers} workers (+ startup)", flush=True)
    t0 = time.perf_counter()
    with DaskEngine(args.workers) as engine:
        engine.client.run(warm, ctx)  # warm-up: the closed loop (and its compiled evaluation) in every worker
        figures["startup_s"] = time.perf_counter() - t0
        print(f"cluster of {args.workers} and warm-up: {figures['startup_s']:.1f} s (load "
              f"{os.getloadavg()[0]:.1f})", flush=True)

        mc2k = None
        if "overhead" not in args.skip:
            # under a shared machine's changing load one timing proves little: --repeat rounds, each timing the
            # pool, the whole campaign on Dask (store, summary, worst run) and Dask's map alone; minima compared
            batch = max(1, min(25, math.ceil(args.overhead / (4 * args.workers))))
            dims = _campaign(spec, cert, out / "cpu", "montecarlo", 1).dims
            points = [montecarlo_point(spec, dims, 0, i) for i in range(args.overhead)]
            batches = batches_of(list(range(args.overhead)), points, batch)
            work = [(ctx, r, p) for r, p in batches]
            times: dict[str, list[float]] = {"pool": [], "dask_campaign": [], "dask_map": []}
            with multiprocessing.get_context("spawn").Pool(args.workers, initializer=warm,
                                                           initargs=(ctx,)) as pool:
                pool.map(_pool_batch, work[:args.workers], chunksize=1)  # warm-up every process
                for k in range(args.repeat):
                    t0 = time.perf_counter()
                    rows = [r for part in pool.imap_unordered(_pool_batch, work, chunksize=1) for r in part]
                    times["pool"].append(time.perf_counter() - t0)
                    assert len(rows) == args.overhead
                    c = _campaign(spec, cert, out / f"overhead-dask-{k}", "montecarlo", args.overhead)
                    t_dask, mc2k = _timed(c, engine)
                    times["dask_campaign"].append(t_dask)
                    t0 = time.perf_counter()
                    rows = [r for part in engine.map(ctx, batches) for r in part]
                    times["dask_map"].append(time.perf_counter() - t0)
                    assert sorted(r["run"] for r in rows) == list(range(args.overhead))
                    print(f"  round {k + 1}: pool {times['pool'][-1]:.1f} s, Dask campaign "
                          f"{times['dask_campaign'][-1]:.1f} s, Dask map {times['dask_map'][-1]:.1f} s (load "
                          f"{os.getloadavg()[0]:.1f})", flush=True)
            best = {k: min(v) for k, v in times.items()}
            figures["overhead"] = {"runs": args.overhead, "runs_per_task": batch, "times_s": times,
                                   "dask_campaign_over_pool": best["dask_campaign"] / best["pool"] - 1.0,
                                   "dask_map_over_pool": best["dask_map"] / best["pool"] - 1.0}
            print(f"overhead: {args.overhead} runs, best of {args.repeat}: pool {best['pool']:.1f} s, Dask campaign "
                  f"{best['dask_campaign']:.1f} s ({100 * (best['dask_campaign'] / best['pool'] - 1):+.1f} %), Dask "
                  f"map alone {best['dask_map']:.1f} s ({100 * (best['dask_map'] / best['pool'] - 1):+.1f} %) "
                  f"(target <= 10 %)", flush=True)

        if "falsify" not in args.skip:
            t_f, fal = _timed(_campaign(spec, cert, out / "falsify", "falsify", args.falsify), engine)
            t_v, ver = _timed(_campaign(spec, cert, out / "vertices", "vertices", None), engine)
            figures["falsify"] = {"runs": args.falsify, "seconds": t_f, "worst_INE": fal["worst"]["value"],
                                  "worst_parameters": fal["worst"]["parameters"], "progress": fal["progress"],
                                  "vertices": ver["runs"], "vertices_worst_INE": ver["worst"]["value"],
                                  "vertices_worst_parameters": ver["worst"]["parameters"],
                                  "montecarlo_runs": mc2k and mc2k["runs"],
                                  "montecarlo_worst_INE": mc2k and mc2k["worst"]["value"],
                                  "montecarlo_worst_parameters": mc2k and mc2k["worst"]["parameters"]}
            print(f"falsify INE: {fal['worst']['value']:.6g} within {args.falsify} runs ({t_f:.1f} s); worst vertex "
                  f"{ver['worst']['value']:.6g} of {ver['runs']}" + ("" if mc2k is None else
                  f"; worst of {mc2k['runs']} Monte Carlo {mc2k['worst']['value']:.6g}"), flush=True)

        if "montecarlo" not in args.skip:
            t_mc, mc = _timed(_campaign(spec, cert, out / "montecarlo", "montecarlo", args.mc), engine)
            seconds = [r["seconds"] for r in pq.read_table(out / "montecarlo" / "runs.parquet").to_pylist()]
            figures["montecarlo"] = {"runs": args.mc, "seconds": t_mc, "runs_per_second": args.mc / t_mc,
                                     "seconds_per_run_in_worker": {"median": float(np.median(seconds)),
                                                                   "mean": float(np.mean(seconds))},
                                     "load_average_end": os.getloadavg(),
                                     "worst_INE": mc["worst"]["value"], "statistics": mc["statistics"],
                                     "violations": mc["violations"]["count"]}
            print(f"montecarlo: {args.mc} runs in {t_mc:.1f} s = {args.mc / t_mc:.1f} runs/s on {args.workers} "
                  f"workers (target < 120 s); a run takes {np.median(seconds) * 1e3:.1f} ms (median) in a worker, "
                  f"i.e. {args.mc * np.median(seconds) / args.workers:.1f} s of work per worker; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
    (out / "bench.json").write_text(json.dumps(figures, indent=1) + "\n")
    print(f"figures in {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
