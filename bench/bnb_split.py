"""Does the branch and bound pay on Dask by top-level boxes? (run by hand: ``python bench/bnb_split.py``).

The certificate's engine (:func:`verify.bnb.bound_spec` in decide-then-tighten mode, as
:func:`verify.bnb.bound_certificate` runs it) on ``examples/nlink/arm3.toml``: the whole box in this process with
``--boxes`` boxes, against its two q3 halves as two tasks on a 2-worker ``LocalCluster`` with ``--boxes`` and with
half of it each. Printed: wall times, the largest ratio of the halves' (entrywise max) uppers to the whole box's,
and ρ of the product formulation's B from both (the verdict needs ρ < τ).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from verify.bnb import bound_spec  # noqa: E402
from verify.spec import load_spec  # noqa: E402
from verify.xi import SOUND_BOUND, safe_tau  # noqa: E402


def run(spec, boxes: int) -> tuple[float, dict[str, np.ndarray]]:
    """Wall time and uppers of the engine on ``spec`` with ``boxes`` boxes."""
    s = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=boxes))
    t0 = time.perf_counter()
    r = bound_spec(s, decide=(SOUND_BOUND["product"], safe_tau(s)))
    return time.perf_counter() - t0, {k: np.asarray(b.upper) for k, b in r.bounds.items()}


def q3_half(spec, lo: float, hi: float):
    q = list(spec.uncertainty.q)
    q[1] = (lo, hi)
    return dataclasses.replace(spec, uncertainty=dataclasses.replace(spec.uncertainty, q=tuple(q)))


def rho(B: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(B))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "examples/nlink/arm3.toml"))
    ap.add_argument("--boxes", type=int, default=9000)
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    spec = load_spec(args.spec)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    t_whole, whole = run(spec, args.boxes)
    print(f"in-process, whole box, {args.boxes} boxes: {t_whole:.1f} s; rho(B) = {rho(whole['delta_G_M_o']):.3f}",
          flush=True)
    halves = [q3_half(spec, -math.pi, 0.0), q3_half(spec, 0.0, math.pi)]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster, Client(cluster) as client:
        client.run(lambda: __import__("verify.bnb"))  # imports off the clock
        for boxes in (args.boxes // 2, args.boxes):
            t0 = time.perf_counter()
            res = client.gather([client.submit(run, h, boxes, pure=False) for h in halves])
            wall = time.perf_counter() - t0
            up = {k: np.maximum(res[0][1][k], res[1][1][k]) for k in whole}
            ratio = max(float(np.max(up[k] / whole[k])) for k in whole)
            print(f"Dask, two q3 halves x {boxes} boxes on 2 workers: {wall:.1f} s; uppers up to {ratio:.3f}x the "
                  f"whole box's; rho(B) = {rho(up['delta_G_M_o']):.3f}", flush=True)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
