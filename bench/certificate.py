"""Benchmark: the full default certificate (bounds, three formulations, uniform maxima, 16-ray frontier).

Printed beside the same maxima found by a dense float grid instead of interval bounds (not sound: a grid can
miss the sup between its points; it is the baseline, measured in the same run). Target: < 10 s after imports.

    python bench/certificate.py
"""

from __future__ import annotations

import time

from verify import maxunc
from verify.pipeline import certify
from verify.spec import FORMULATIONS, default_spec
from verify.xi import safe_tau

DENSE = (11, 11, 361)


def grid_maxima(spec, rays: int = 16, tol: float = 1e-4) -> dict:
    """uniform, uniform_tau and the frontier of each formulation from the dense grid alone."""
    tau = safe_tau(spec)
    out = {}
    for f in FORMULATIONS:
        def root(d, t, f=f):
            return maxunc._grid_guess(spec, f, d, t, tol, DENSE)

        front = [(root(d, 1.0), d) for d in maxunc.ray_directions(rays)]
        out[f] = {"uniform": root((1.0, 1.0), 1.0), "uniform_tau": root((1.0, 1.0), tau),
                  "frontier": [[s * d[0], s * d[1]] for s, d in front]}
    return out


def main() -> None:
    spec = default_spec()
    t0 = time.perf_counter()
    doc = certify(spec)
    t_cert = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = grid_maxima(spec)
    t_grid = time.perf_counter() - t0
    print(f"verdict: {doc['verdict']}  ({doc['verdict_reason'][:70]}...)")
    print(f"{'formulation':<10} {'uniform':>9} {'grid':>9} {'unif_tau':>9} {'grid':>9} {'increm.':>8} "
          f"{'max |frontier - grid|':>22}")
    for f in FORMULATIONS:
        m, g = doc["max_uncertainty"][f], grid[f]
        dev = max(max(abs(a - b) for a, b in zip(p, q, strict=True))
                  for p, q in zip(m["frontier"], g["frontier"], strict=True))
        print(f"{f:<10} {m['uniform']:9.5f} {g['uniform']:9.5f} {m['uniform_tau']:9.5f} {g['uniform_tau']:9.5f} "
              f"{m['incremental']:8.2f} {dev:22.2e}")
    print(f"full certificate (sound): {t_cert:6.2f} s   target < 10 s: {'met' if t_cert < 10 else 'NOT met'}")
    print(f"dense grid {DENSE} maxima (not sound): {t_grid:6.2f} s   ratio sound/grid = {t_cert / t_grid:.2f}")


if __name__ == "__main__":
    main()
