"""Robustness campaigns: many closed-loop runs over the uncertainty box, on Dask (``python -m sim.campaign``).

A run is one simulation of one controller on one reference at one point of the box (:mod:`sim.campaign.runs`).
Methods:

``montecarlo``  N points uniform over the box (run i from the seed and i alone);
``vertices``    every vertex of the box (2^d for d dimensions); more than :data:`MAX_VERTICES` is refused (sample
                them with ``montecarlo`` instead) — no silent subsampling;
``falsify``     CMA-ES (the ``cma`` package) on the box scaled to [0, 1]^d, started at its centre (the nominal
                design) with σ0 = 0.3, maximising the objective within N runs; each generation is one round of
                batches. Deterministic: the optimiser is seeded and its results are; a re-run replays it and reuses
                every stored run whose point is the one asked for.

The run with the worst (largest) objective is re-simulated at the end and kept with its full trajectory
(``DIR/worst.npz``). ``reachability`` runs that are covered by the certified claims (see
:mod:`sim.campaign.runs`) and have a positive margin are counterexamples to the certificate, listed in
``summary.json`` under ``violations``.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from verify.certificate import write_atomic
from verify.gains import gain_formulation
from verify.spec import Spec, spec_sha256, spec_to_dict

from ..errors import SimError
from .engine import Store, batches_of
from .runs import (
    COMPILE_FROM,
    OBJECTIVES,
    SEED_KEYS,
    Dimension,
    context,
    dimensions,
    montecarlo_point,
    objective_value,
    point_keys,
    simulate_point,
    unit_point,
    value_keys,
    vertex_point,
)

__all__ = ["Campaign", "METHODS", "MAX_VERTICES", "run_campaign", "identity", "claims_apply"]

METHODS = ("montecarlo", "vertices", "falsify")
MAX_VERTICES = 4096
KEEP_VIOLATIONS = 20
SIGMA0 = 0.3


@dataclass
class Campaign:
    """The settings of a campaign (validated by :meth:`check`)."""

    spec: Spec
    certificate: dict[str, Any] | None
    out: Path
    method: str = "montecarlo"
    runs: int | None = None
    objective: str = "INE"
    seed: int = 0
    controller: str = "proposed"
    trajectory: str | None = None
    batch: int | None = None
    dims: list[Dimension] = field(default_factory=list)

    def check(self) -> None:
        """Validate everything before anything is written; one-line :class:`SimError` otherwise."""
        names = [t.name for t in self.spec.trajectory]
        self.trajectory = names[0] if self.trajectory is None else self.trajectory
        if self.trajectory not in names:
            raise SimError(f"--trajectory {self.trajectory!r}: not in the spec ({', '.join(names)})")
        from verify.spec import CONTROLLERS

        if self.controller not in CONTROLLERS:
            raise SimError(f"--controller {self.controller!r}: must be one of {', '.join(CONTROLLERS)}")
        if self.method not in METHODS:
            raise SimError(f"--method {self.method!r}: must be one of {', '.join(METHODS)}")
        if self.objective not in OBJECTIVES:
            raise SimError(f"--objective {self.objective!r}: must be one of {', '.join(OBJECTIVES)}")
        if self.seed < 0:
            raise SimError(f"--seed {self.seed}: must be >= 0")
        if self.batch is not None and self.batch < 1:
            raise SimError(f"--batch {self.batch}: must be >= 1")
        self.dims = dimensions(self.spec)
        if self.method == "vertices":
            count = 2 ** len(self.dims)
            if count > MAX_VERTICES:
                raise SimError(f"--method vertices: the box has {len(self.dims)} dimensions, 2^{len(self.dims)} = "
                               f"{count} vertices > {MAX_VERTICES}; use --method montecarlo")
            if self.runs is not None and self.runs != count:
                raise SimError(f"--runs {self.runs}: --method vertices runs every vertex, {count} here")
            self.runs = count
        if self.runs is None:
            self.runs = 100
        if self.runs < 1:
            raise SimError(f"--runs {self.runs}: must be >= 1")
        if self.method == "falsify" and len(self.dims) < 2:
            raise SimError(f"--method falsify: the box has {len(self.dims)} uncertain dimension(s); CMA-ES needs "
                           f"at least 2")


def identity(c: Campaign) -> dict[str, Any]:
    """What the runs of a folder depend on (all but N: a re-run may ask for more or fewer runs)."""
    cert = c.certificate or {}
    # version 2: the n-joint row layout (a folder written by version 1 holds another campaign)
    ident = {"version": 2, "spec_sha256": spec_sha256(c.spec), "certificate_sha256": cert.get("sha256"),
             "method": c.method, "seed": c.seed, "controller": c.controller, "trajectory": c.trajectory}
    if c.method == "falsify":  # the optimiser's path depends on what it maximises
        ident["objective"] = c.objective
    return ident


def claims_apply(c: Campaign) -> bool:
    """Whether the certificate claims reachability for this controller: ``proposed`` with a sound, feasible
    formulation of a certified design."""
    if c.controller != "proposed" or not c.certificate or c.certificate.get("verdict") != "certified":
        return False
    f = gain_formulation(c.spec, c.certificate)  # the spec's choice, else the one that decided the verdict
    forms = c.certificate.get("gains", {}).get("formulations", {})
    return f in ("product", "separated") and bool(forms.get(f, {}).get("feasible"))


def _parameters(spec: Spec, row: dict[str, Any]) -> dict[str, Any]:
    """The point of a row (offsets, settings, seeds) and its true parameter values."""
    return {k: row[k] for k in (*point_keys(spec), *SEED_KEYS, *value_keys(spec))}


def _same_point(row: dict[str, Any], point: dict[str, Any]) -> bool:
    return all(row.get(k) == v for k, v in point.items())


def _json_float(v: Any) -> Any:
    return v if not isinstance(v, float) or math.isfinite(v) else None


def run_campaign(c: Campaign, engine, on_rows: Callable[[list[dict], int], None] | None = None) -> dict[str, Any]:
    """Run (or continue) campaign ``c`` on ``engine``; write runs.parquet, worst.npz, summary.json.

    ``on_rows(rows, done)`` is called for every batch that arrives (``done`` = runs in hand).
    """
    store = Store(c.out)
    ident = identity(c)
    store.check_identity(ident)
    store.start(ident)
    # simulation.compile: "auto" compiles a campaign large enough to pay for it, "always" / "never" as said
    mode = c.spec.simulation.compile
    ctx = context(spec_to_dict(c.spec), c.certificate, c.controller, c.trajectory,
                  compile=mode == "always" or (mode == "auto" and c.runs >= COMPILE_FROM))
    stored = store.load()
    state = {"reused": 0, "new": 0}
    start = time.perf_counter()
    per_task = c.batch

    def evaluate(indices: list[int], points: list[dict]) -> list[dict]:
        """Rows of the runs ``indices`` at ``points``: stored ones reused, the others simulated and stored."""
        rows: dict[int, dict] = {}
        todo_i, todo_p = [], []
        for i, p in zip(indices, points, strict=True):
            if i in stored and _same_point(stored[i], p):
                rows[i] = stored[i]
            else:
                todo_i.append(i)
                todo_p.append(p)
        state["reused"] += len(rows)
        if on_rows is not None and rows:
            on_rows(list(rows.values()), state["new"] + state["reused"])
        size = per_task or max(1, min(25, math.ceil(len(todo_i) / (4 * engine.workers))))
        for batch_rows in engine.map(ctx, batches_of(todo_i, todo_p, size)):
            for r in batch_rows:
                r["method"], r["seed"] = c.method, c.seed
            store.add(batch_rows)
            for r in batch_rows:
                rows[r["run"]] = stored[r["run"]] = r
            state["new"] += len(batch_rows)
            if on_rows is not None:
                on_rows(batch_rows, state["new"] + state["reused"])
        return [rows[i] for i in indices]

    progress: list[list[float]] = []
    if c.method in ("montecarlo", "vertices"):
        indices = list(range(c.runs))
        if c.method == "montecarlo":
            points = [montecarlo_point(c.spec, c.dims, c.seed, i) for i in indices]
        else:
            points = [vertex_point(c.spec, c.dims, i) for i in indices]
        rows = evaluate(indices, points)
    else:
        rows = _falsify(c, evaluate, progress)
    elapsed = time.perf_counter() - start
    extra = [r for i, r in stored.items() if i >= c.runs]
    store.merge(rows)
    if extra:  # runs beyond N of an earlier, longer campaign stay for a later one
        store.add(extra)
    return _finish(c, ctx, rows, progress, state, elapsed, engine)


def _falsify(c: Campaign, evaluate, progress: list) -> list[dict]:
    import cma

    d = len(c.dims)
    # cma treats seed 0 as "from the clock": shift so that every --seed is reproducible
    es = cma.CMAEvolutionStrategy(d * [0.5], SIGMA0, {"bounds": [0.0, 1.0], "seed": c.seed + 1, "verbose": -9,
                                                      "maxfevals": c.runs})
    rows: list[dict] = []
    best = -math.inf
    while len(rows) < c.runs:
        X = es.ask()
        take = X[:c.runs - len(rows)]
        indices = list(range(len(rows), len(rows) + len(take)))
        got = evaluate(indices, [unit_point(c.spec, c.dims, x) for x in take])
        values = [objective_value(r, c.objective) for r in got]
        rows += got
        for v in values:
            best = max(best, v) if math.isfinite(v) else best
        progress.append([len(rows), best])
        if len(take) == len(X):
            finite = [v for v in values if math.isfinite(v)]
            floor = min(finite) if finite else 0.0
            # cma minimises; a failed run (NaN) counts as the generation's least interesting point
            es.tell(X, [-(v if math.isfinite(v) else floor) for v in values])
    return rows


def _finish(c: Campaign, ctx, rows, progress, state, elapsed, engine) -> dict[str, Any]:
    values = np.array([objective_value(r, c.objective) for r in rows])
    finite = np.isfinite(values)
    summary: dict[str, Any] = {
        "runs": len(rows), "method": c.method, "objective": c.objective, "seed": c.seed,
        "controller": c.controller, "trajectory": c.trajectory,
        "spec_sha256": spec_sha256(c.spec),
        "certificate_sha256": (c.certificate or {}).get("sha256"),
        "certificate_verdict": (c.certificate or {}).get("verdict"),
        "formulation": c.spec.controller.formulation if c.controller == "proposed" else None,
        "dimensions": [{"name": d.name, "lo": d.lo, "hi": d.hi} for d in c.dims],
        "reused": state["reused"], "simulated": state["new"],
        "failed": int(sum(1 for r in rows if r["error"])),
        "engine": engine.info(), "seconds": elapsed,
        "runs_per_second": state["new"] / elapsed if elapsed > 0 and state["new"] else None,
    }
    if not progress:  # the best-so-far curve, at every run that improved it
        best = -math.inf
        for r, v in zip(rows, values, strict=True):
            if math.isfinite(v) and v > best:
                best = v
                progress.append([r["run"] + 1, v])
    summary["progress"] = [[int(n), _json_float(float(v))] for n, v in progress]
    summary["statistics"] = {}
    for key in ("INE", "INU", "peak", "chattering", "reachability"):
        col = np.array([r[key] for r in rows], dtype=float)
        col = col[np.isfinite(col)]
        if col.size:
            summary["statistics"][key] = {"min": float(col.min()), "mean": float(col.mean()),
                                          "max": float(col.max()), "p95": float(np.percentile(col, 95))}
    summary["worst"] = None
    if finite.any():
        k = int(np.flatnonzero(finite)[np.argmax(values[finite])])
        worst = rows[k]
        _, _, result = simulate_point(ctx, _parameters(c.spec, worst))
        buf = io.BytesIO()
        np.savez(buf, **result.arrays)
        write_atomic(c.out / "worst.npz", buf.getvalue())
        summary["worst"] = {"run": int(worst["run"]), "value": float(values[k]),
                            "in_certified_box": bool(worst["in_certified_box"]),
                            "parameters": {k2: _json_float(v) for k2, v in _parameters(c.spec, worst).items()},
                            "npz": "worst.npz",
                            "resimulated_INE": result.INE, "resimulated_INU": result.INU}
    claimed = claims_apply(c)
    bad = [r for r in rows if claimed and r["in_certified_box"] and np.isfinite(r["reachability"])
           and r["reachability"] > 0]
    summary["violations"] = {
        "claimed": claimed,
        "why": ("the certificate claims s_i ds_i/dt <= -eta_i |s_i| outside the boundary layer for these runs"
                if claimed else "no claim: the certificate covers only `proposed` with a sound feasible "
                "formulation of a certified design"),
        "count": len(bad),
        "runs": [{"run": int(r["run"]), "reachability": float(r["reachability"]),
                  "parameters": {k2: _json_float(v) for k2, v in _parameters(c.spec, r).items()}}
                 for r in sorted(bad, key=lambda r: -r["reachability"])[:KEEP_VIOLATIONS]],
    }
    text = json.dumps(summary, indent=1, sort_keys=True, allow_nan=False) + "\n"
    write_atomic(c.out / "summary.json", text)
    return summary
