"""Benchmark: the n-link bound engine (verify.bnb) on issue 9's standard family, n = 2..6, one table, one run.

The family: rod links of 0.5 m and 2 kg (com at the middle, I = mL²/12), a 0.5 kg payload at the tip, gravity,
±10 % on masses and inertias, ±20 % on the payload, q2..qn ∈ [−π, π]; written as a spec and modelled by part A's
``verify.chain.inertia_basis`` (``--fixture``: the same family from tests/basis_fixture.py, whose Y_k are the raw
Jacobian products J_cᵀJ_c rather than chain.py's short closed forms in cos of relative angles).

Per n: wall time to all bounds at the default tolerance (1e-3 for n ≥ 3) or the box budget, the boxes of the
final partition, peak traced memory (tracemalloc), the largest relative gap over the entries not (nearly) zero,
the largest proved bound of ρ(Ē) over the partition (inf: some box not proved, i.e. undecided there; ≥ 1 would
mean refuted or undecided), ρ of the entrywise upper of |ΔG·Mo| (float eigenvalue, for reference), the number
of open entries and where the time went.

Run by hand: ``PYTHONPATH=. python bench/scale.py [--budget B] [--n 2 3 4] [--fixture] [--q-only]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from basis_fixture import scale_family  # noqa: E402

from verify.bnb import bound_basis  # noqa: E402


def family_spec(n: int):
    """The benchmark family as a spec (parsed and validated like a user's)."""
    from verify.spec import parse_spec

    L, m = 0.5, 2.0
    link = f"[[arm.link]]\nlength = {L}\nmass = {m}\ncom = {L / 2}\ninertia = {m * L * L / 12!r}\n"
    rng = ", ".join(["[-3.141592653589793, 3.141592653589793]"] * (n - 1))
    ones = lambda v: "[" + ", ".join([str(v)] * n) + "]"  # noqa: E731
    text = (f"[arm]\ngravity = 9.81\n{link * n}[arm.payload]\nmass = 0.5\n"
            f"[uncertainty]\nmass = {ones(0.1)}\ninertia = {ones(0.1)}\npayload = 0.2\nq = [{rng}]\n"
            f"[controller]\nlambda = {ones(5.0)}\neta = {ones(0.01)}\ntanh_slope = 1000.0\n")
    return parse_spec(text, f"family n={n}")


def family(n: int, fixture: bool):
    if fixture:
        return scale_family(n)
    from verify.chain import inertia_basis

    spec = family_spec(n)
    q = np.array(spec.uncertainty.q, dtype=float)
    return inertia_basis(spec.arm, spec.uncertainty), q[:, 0], q[:, 1]


def run(n: int, budget: int, split: bool, fixture: bool = False) -> dict:
    basis, qlo, qhi = family(n, fixture)
    tracemalloc.start()
    t0 = time.perf_counter()
    res = bound_basis(basis, qlo, qhi, max_boxes=budget, split_parameters=split)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    B = res.bounds["delta_G_M_o"].upper
    rho_upper = float(np.max(np.abs(np.linalg.eigvals(B)))) if np.all(np.isfinite(B)) else np.inf
    open_entries = sum(int(np.sum(b.status != "closed")) for b in res.bounds.values())
    return {
        "n": n, "p": len(basis.Y), "seconds": seconds, "boxes": res.boxes, "evaluated": res.evaluated,
        "peak_MB": peak / 2**20, "gap": res.largest_gap(), "rho_partition": res.rho_bound,
        "rho_upper": rho_upper, "open": open_entries, "entries": 4 * n * n, "timings": res.timings,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4, 5, 6])
    ap.add_argument("--budget", type=int, default=20000, help="max boxes per n")
    ap.add_argument("--q-only", action="store_true", help="split q only (no parameter splitting)")
    ap.add_argument("--fixture", action="store_true", help="the family from tests/basis_fixture.py")
    args = ap.parse_args(argv)
    head = (f"{'n':>2} {'p':>3} {'time s':>8} {'boxes':>7} {'evals':>7} {'peak MB':>8} {'gap':>9} "
            f"{'ρ(Ē) part.':>10} {'ρ(B̄)':>7} {'open':>8}  where the time went (s)")
    print(head, flush=True)
    for n in args.n:
        r = run(n, args.budget, not args.q_only, args.fixture)
        t = r["timings"]
        where = ", ".join(f"{k} {v:.1f}" for k, v in t.items())
        print(f"{r['n']:>2} {r['p']:>3} {r['seconds']:>8.1f} {r['boxes']:>7} {r['evaluated']:>7} "
              f"{r['peak_MB']:>8.1f} {r['gap']:>9.2e} {r['rho_partition']:>10.3f} {r['rho_upper']:>7.3f} "
              f"{r['open']:>3}/{r['entries']:<4}  {where}", flush=True)


if __name__ == "__main__":
    main()
