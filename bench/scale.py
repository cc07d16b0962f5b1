"""Benchmark: the n-link bound engine (verify.bnb) on issue 9's standard family, n = 2..6, one table, one run.

The family: rod links of 0.5 m and 2 kg (com at the middle, I = mL²/12), a 0.5 kg payload at the tip, gravity,
±10 % on masses and inertias, ±20 % on the payload, q2..qn ∈ [−π, π]; written as a spec and modelled by part A's
``verify.chain.inertia_basis`` (``--fixture``: the same family from tests/basis_fixture.py, whose Y_k are the raw
Jacobian products J_cᵀJ_c rather than chain.py's short closed forms in cos of relative angles).

Per n, one run of the engine in decide-then-tighten mode (``decide`` on |ΔG·Mo|, the product formulation, as
``verify.bounds`` runs it): the time and boxes to the verdict (certified: I − B̄ and τI − B̄ proved nonsingular
M-matrices, exactly; refuted: the values attained at the witnesses (float search) already have ρ ≥ τ — the
certificate re-checks that in arb; undecided: neither within the budget), then the time to all bounds at the
default tolerance (1e-3 for n ≥ 3) or the box budget, the boxes of the final partition, peak traced memory
(tracemalloc), the largest relative gap over the entries not (nearly) zero, ρ of the entrywise upper B̄ and of
the attained lower of |ΔG·Mo| (float eigenvalues: the margin of the verdict is how far ρ(B̄) is below τ, or
ρ(lower) above it), the number of open entries and where the time went.

Times are wall clock (perf_counter) and, beside them, the CPU time of the process (``cpu s``: what another job on
the machine does not inflate much). ``--budget`` takes one budget for every n or one per n (the larger arms are
refuted at their first box, so their budget only says how long tightening the uppers takes).

Run by hand: ``PYTHONPATH=. python bench/scale.py [--budget B [B ...]] [--n 2 3 4] [--fixture] [--q-only]``.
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

from verify.bnb import bound_basis, is_m_matrix_bound  # noqa: E402
from verify.xi import safe_tau  # noqa: E402


def family_text(n: int, max_boxes: int | None = None) -> str:
    """The benchmark family as spec TOML: rod links, payload, gravity, ±10 % masses and inertias, ±20 % payload,
    full joint ranges (and ``[bounds] max_boxes`` when given)."""
    L, m = 0.5, 2.0
    link = f"[[arm.link]]\nlength = {L}\nmass = {m}\ncom = {L / 2}\ninertia = {m * L * L / 12!r}\n"
    rng = ", ".join(["[-3.141592653589793, 3.141592653589793]"] * (n - 1))
    ones = lambda v: "[" + ", ".join([str(v)] * n) + "]"  # noqa: E731
    text = (f"[arm]\ngravity = 9.81\n{link * n}[arm.payload]\nmass = 0.5\n"
            f"[uncertainty]\nmass = {ones(0.1)}\ninertia = {ones(0.1)}\npayload = 0.2\nq = [{rng}]\n"
            f"[controller]\nlambda = {ones(5.0)}\neta = {ones(0.01)}\ntanh_slope = 1000.0\n")
    return text if max_boxes is None else text + f"[bounds]\nmax_boxes = {max_boxes}\n"


def family_spec(n: int):
    """The benchmark family as a spec (parsed and validated like a user's)."""
    from verify.spec import parse_spec

    return parse_spec(family_text(n), f"family n={n}")


def family(n: int, fixture: bool):
    if fixture:
        return scale_family(n)
    from verify.chain import inertia_basis

    spec = family_spec(n)
    q = np.array(spec.uncertainty.q, dtype=float)
    return inertia_basis(spec.arm, spec.uncertainty), q[:, 0], q[:, 1]


def _rho(B) -> float:
    B = np.asarray(B, dtype=float)
    return float(np.max(np.abs(np.linalg.eigvals(B)))) if np.all(np.isfinite(B)) else np.inf


def run(n: int, budget: int, split: bool, fixture: bool = False) -> dict:
    basis, qlo, qhi = family(n, fixture)
    tau = safe_tau(family_spec(n))  # the family's controller: τ = tanh(3) rounded down, as verify.bounds uses it
    events = {}

    def progress(msg: str) -> None:
        for key in ("decided", "refuted"):
            if key in msg and key not in events:
                events[key] = (time.perf_counter() - t0, int(msg.split(" at ")[1].split()[0]))

    tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    res = bound_basis(basis, qlo, qhi, max_boxes=budget, split_parameters=split, progress=progress,
                      decide=("delta_G_M_o", tau))
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    B = res.bounds["delta_G_M_o"]
    if is_m_matrix_bound(B.upper, 1.0) and is_m_matrix_bound(B.upper, tau):
        verdict = "certified"
    elif np.all(np.isfinite(B.lower)) and not (is_m_matrix_bound(B.lower, 1.0) and is_m_matrix_bound(B.lower, tau)):
        verdict = "refuted"
    else:
        verdict = "undecided"
    when = events.get("decided" if verdict == "certified" else "refuted", (seconds, res.boxes))
    if verdict == "undecided":
        when = (np.nan, res.boxes)
    open_entries = sum(int(np.sum(b.status != "closed")) for b in res.bounds.values())
    return {
        "n": n, "p": len(basis.Y), "verdict": verdict, "t_verdict": when[0], "boxes_verdict": when[1],
        "seconds": seconds, "cpu": cpu, "boxes": res.boxes, "evaluated": res.evaluated, "peak_MB": peak / 2**20,
        "gap": res.largest_gap(), "rho_upper": _rho(B.upper), "rho_lower": _rho(B.lower), "open": open_entries,
        "entries": 4 * n * n, "timings": res.timings,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4, 5, 6])
    ap.add_argument("--budget", type=int, nargs="+", default=[20000], help="max boxes: one for all n, or one per n")
    ap.add_argument("--q-only", action="store_true", help="split q only (no parameter splitting)")
    ap.add_argument("--fixture", action="store_true", help="the family from tests/basis_fixture.py")
    args = ap.parse_args(argv)
    if len(args.budget) not in (1, len(args.n)):
        ap.error(f"--budget: give one budget or one per n ({len(args.n)}), got {len(args.budget)}")
    budgets = args.budget * len(args.n) if len(args.budget) == 1 else args.budget
    print(f"τ = {safe_tau(family_spec(2))!r}; budgets {dict(zip(args.n, budgets, strict=True))} boxes; "
          f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    head = (f"{'n':>2} {'p':>3} {'verdict':>10} {'t verdict':>9} {'boxes':>6} {'ρ(B̄)':>7} {'ρ(low)':>7} "
            f"{'t all s':>8} {'cpu s':>7} {'boxes':>7} {'peak MB':>8} {'gap':>9} {'open':>8}  where the time went (s)")
    print(head, flush=True)
    for n, budget in zip(args.n, budgets, strict=True):
        r = run(n, budget, not args.q_only, args.fixture)
        where = ", ".join(f"{k} {v:.1f}" for k, v in r["timings"].items())
        print(f"{r['n']:>2} {r['p']:>3} {r['verdict']:>10} {r['t_verdict']:>9.1f} {r['boxes_verdict']:>6} "
              f"{r['rho_upper']:>7.3f} {r['rho_lower']:>7.3f} {r['seconds']:>8.1f} {r['cpu']:>7.1f} {r['boxes']:>7} "
              f"{r['peak_MB']:>8.1f} {r['gap']:>9.2e} {r['open']:>3}/{r['entries']:<4}  {where}", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end", flush=True)


if __name__ == "__main__":
    main()
