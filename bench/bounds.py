"""Benchmark: all default bounds to 1e-6 (target < 1 s after imports), beside a dense grid reaching the same lows.

Run by hand: ``python bench/bounds.py``. Prints wall times and their ratio, measured in this run.
"""

import time

import casadi as ca
import numpy as np

from verify.bounds import BOUND_NAMES, _groups, box_of, compute_bounds
from verify.spec import default_spec


def grid_to_reach(spec, bounds, max_points=4_000_000):
    """Refine a uniform grid until its maxima reach every lower bound to 1e-6; return (seconds, points)."""
    box = box_of(spec)
    groups = _groups(tuple(spec.arm.lengths), tuple(spec.arm.masses), None)
    funcs = {n: ca.Function("v", [groups[n].x], [ca.vec(groups[n].signed)]) for n in BOUND_NAMES}
    targets = {n: np.atleast_1d(np.asarray(bounds[n].lower).T.ravel()) for n in BOUND_NAMES}
    t0 = time.perf_counter()
    n = 5
    while True:
        axes = [np.linspace(box.inner_lo[i], box.inner_hi[i], k) for i, k in enumerate((n, n, 4 * n))]
        pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
        reached = True
        for name, f in funcs.items():
            vmax = np.abs(np.array(f.map(pts.shape[1], "thread", 2)(pts))).max(axis=1)
            reached &= bool(np.all(vmax >= targets[name] * (1 - 1e-6)))
        if reached or pts.shape[1] >= max_points:
            return time.perf_counter() - t0, pts.shape[1], reached
        n *= 2


def main():
    spec = default_spec()
    t0 = time.perf_counter()
    bounds = compute_bounds(spec)
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    compute_bounds(spec)
    warm = time.perf_counter() - t0
    grid_s, grid_n, reached = grid_to_reach(spec, bounds)
    print(f"bounds, first call (symbolic simplification + branch and bound): {cold:.3f} s")
    print(f"bounds, graphs cached (branch and bound, IPOPT, zero proofs):   {warm:.3f} s   target < 1 s")
    print(f"dense grid reaching the same lower bounds to 1e-6: {grid_s:.3f} s, {grid_n} points"
          f"{'' if reached else ' (did NOT reach them all)'}; it proves nothing about the upper bound")
    print(f"ratio grid / bounds (cached): {grid_s / warm:.2f}")


if __name__ == "__main__":
    main()
