"""The space a campaign explores, the points each method picks, and one batch of runs on a worker.

The space is a box with one dimension per uncertain setting of width > 0 (i = 1..n, the arm's joints):

``mass_scale_i``      relative offset of m_i ∈ [-c, c] (``uncertainty.mass``);
``inertia_scale_i``   relative offset of I_i (``uncertainty.inertia``; only when I_i ≠ 0);
``payload_scale``     relative offset of the payload mass (``uncertainty.payload``; only when it is ≠ 0);
``friction_scale_i``  relative offset of joint i's viscous and Coulomb friction together
                      (``uncertainty.friction``; only when the joint has friction);
``disturbance_i``     disturbance amplitude a_i ∈ [-A_i, A_i] (``simulation.disturbance_amplitude``; only when
                      ``simulation.disturbance`` is not none);
``noise_level``       ∈ [0, 1], scaling the standard deviations ``simulation.noise_q`` / ``noise_qdot``;
``offset_i``          initial joint offset o_i ∈ [-O_i, O_i] (``simulation.initial_offset``).

The parameter offsets are those of :class:`sim.cases.Point` (true value = nominal·(1 + offset)). A setting of width
0 stays at 0. Besides the point, a run has the seeds of its disturbance phases and noise samples: ``montecarlo``
draws them per run; ``vertices`` and ``falsify`` use the spec's seeds (common random numbers: the objective is then
a function of the point alone, which is what an optimiser needs).

Run i's point depends only on (seed, i): Monte Carlo draws it from ``numpy.random.default_rng([seed, i])``;
vertex i is the corner whose j-th coordinate is hi when bit j of i is set.

The certified claims (reachability outside the boundary layer, :mod:`verify.xi`) cover a run when its parameters
are in the box (:func:`sim.metrics.parameters_in_box`), |a_i| ≤ ``uncertainty.disturbance`` (0 where the spec
gives none), there is no measurement noise (the certificate assumes the controller sees the state) and every
relative angle stays in its range ``uncertainty.q``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from verify.spec import Spec, spec_from_dict

from ..cases import point_at
from ..closedloop import ClosedLoop
from ..controllers import control_law
from ..disturbance import noise_samples
from ..errors import SimError
from ..metrics import parameters_in_box, run_metrics
from ..sweep import prepare
from .fast import FastLoop

__all__ = ["Dimension", "dimensions", "point_keys", "value_keys", "OBJECTIVES", "montecarlo_point", "vertex_point",
           "unit_point", "disturbance_bound", "COMPILE_FROM", "context", "build_loop", "fast_loop", "warm",
           "run_batch",
           "simulate_point", "objective_value"]

SEED_KEYS = ("disturbance_seed", "noise_seed")
OBJECTIVES = {"INE": "INE", "INU": "INU", "peak": "peak", "chattering": "chattering",
              "reachability": "reachability"}
"""Objective name -> column of runs.parquet (peak = max_i peak |u_i|; chattering = share of ∫‖u‖² above the
cutoff; reachability = max s_i ṡ_i + η_i |s_i| outside the boundary layer)."""


@dataclass(frozen=True)
class Dimension:
    """One dimension of the box: a key of :func:`point_keys` and its range."""

    name: str
    lo: float
    hi: float


def point_keys(spec: Spec) -> tuple[str, ...]:
    """Every coordinate of a point of ``spec``'s campaigns (the uncertain ones are :func:`dimensions`), in order."""
    n = spec.arm.n
    per = lambda name: tuple(f"{name}_{i + 1}" for i in range(n))  # noqa: E731
    return (*per("mass_scale"), *per("inertia_scale"), "payload_scale", *per("friction_scale"), *per("disturbance"),
            "noise_level", *per("offset"))


def value_keys(spec: Spec) -> tuple[str, ...]:
    """The true parameter values a row reports beside the offsets (mass_i, inertia_i, payload, viscous_i,
    coulomb_i)."""
    n = spec.arm.n
    per = lambda name: tuple(f"{name}_{i + 1}" for i in range(n))  # noqa: E731
    return (*per("mass"), *per("inertia"), "payload", *per("viscous"), *per("coulomb"))


def _per_joint(value, n: int) -> np.ndarray:
    """A per-joint setting as (n,): () is 0 for every joint."""
    v = np.asarray(value if value is not None else (), dtype=float).reshape(-1)
    return np.zeros(n) if v.size == 0 else np.broadcast_to(v, (n,)).astype(float)


def dimensions(spec: Spec) -> list[Dimension]:
    """The box of ``spec`` (see the module docstring); dimensions of width 0 are left out."""
    sim, unc, arm, n = spec.simulation, spec.uncertainty, spec.arm, spec.arm.n
    inertia = [k.inertia for k in arm.links]
    friction = [(k.viscous, k.coulomb) for k in arm.links]
    dims = [Dimension(f"mass_scale_{i + 1}", -c, c) for i, c in enumerate(_per_joint(unc.mass, n))]
    dims += [Dimension(f"inertia_scale_{i + 1}", -c, c) for i, c in enumerate(_per_joint(unc.inertia, n))
             if inertia[i] != 0]
    if arm.payload.mass != 0:
        dims.append(Dimension("payload_scale", -unc.payload, unc.payload))
    dims += [Dimension(f"friction_scale_{i + 1}", -c, c) for i, c in enumerate(_per_joint(unc.friction, n))
             if friction[i] != (0, 0)]
    if sim.disturbance != "none":
        dims += [Dimension(f"disturbance_{i + 1}", -a, a)
                 for i, a in enumerate(_per_joint(sim.disturbance_amplitude, n))]
    if any(v > 0 for v in (*sim.noise_q, *sim.noise_qdot)):
        dims.append(Dimension("noise_level", 0.0, 1.0))
    dims += [Dimension(f"offset_{i + 1}", -o, o) for i, o in enumerate(_per_joint(sim.initial_offset, n))]
    return [d for d in dims if d.hi > d.lo]


def _point(spec: Spec, dims: list[Dimension], unit: np.ndarray, seeds: tuple[int, int]) -> dict[str, float]:
    point: dict[str, Any] = dict.fromkeys(point_keys(spec), 0.0)
    for d, u in zip(dims, unit, strict=True):
        point[d.name] = float(d.lo + float(u) * (d.hi - d.lo))
    point["disturbance_seed"], point["noise_seed"] = int(seeds[0]), int(seeds[1])
    return point


def montecarlo_point(spec: Spec, dims: list[Dimension], seed: int, i: int) -> dict[str, float]:
    """Run i of a Monte Carlo campaign: uniform over the box, its own disturbance and noise seeds."""
    rng = np.random.default_rng([int(seed), int(i)])
    unit = rng.random(len(dims))
    return _point(spec, dims, unit, tuple(int(v) for v in rng.integers(0, 2**31, size=2)))


def vertex_point(spec: Spec, dims: list[Dimension], i: int) -> dict[str, float]:
    """Vertex i of the box (bit j of i set: dimension j at hi)."""
    unit = np.array([(i >> j) & 1 for j in range(len(dims))], dtype=float)
    return unit_point(spec, dims, unit)


def unit_point(spec: Spec, dims: list[Dimension], unit) -> dict[str, float]:
    """The point at ``unit`` ∈ [0, 1]^d of the box, with the spec's seeds (vertices, falsification)."""
    sim = spec.simulation
    return _point(spec, dims, np.clip(np.asarray(unit, dtype=float), 0.0, 1.0),
                  (sim.disturbance_seed, sim.noise_seed))


def disturbance_bound(spec: Spec) -> np.ndarray:
    """|d_i| the certificate covers (n,): ``uncertainty.disturbance``, 0 where the spec gives none."""
    return _per_joint(getattr(spec.uncertainty, "disturbance", ()), spec.arm.n)


def _offsets(spec: Spec, point: dict[str, Any]) -> np.ndarray:
    """The point's parameter offsets in the layout of :class:`sim.cases.Point` (mass, inertia, payload,
    friction)."""
    n = spec.arm.n
    return np.array([*(point[f"mass_scale_{i + 1}"] for i in range(n)),
                     *(point[f"inertia_scale_{i + 1}"] for i in range(n)), point["payload_scale"],
                     *(point[f"friction_scale_{i + 1}"] for i in range(n))], dtype=float)


def _joint(point: dict[str, Any], name: str, n: int) -> np.ndarray:
    return np.array([point[f"{name}_{i + 1}"] for i in range(n)], dtype=float)


def objective_value(row: dict[str, Any], objective: str) -> float:
    value = row.get(OBJECTIVES[objective])
    return float("nan") if value is None else float(value)


COMPILE_FROM = 200
"""Campaigns of at least this many runs compile the rows' evaluation (:mod:`sim.campaign.fast`) when
``simulation.compile`` is "auto"; smaller ones evaluate in CasADi's virtual machine, since compiling (about 1.5 s
for the paper's arm, 2-11 s for 3 to 6 links, once per machine: :mod:`sim.compiled` caches it) or loading (0.1-0.6 s
per worker) would cost more than it saves (≈ 40 ms per run)."""


def context(spec_dict: dict[str, Any], certificate: dict[str, Any] | None, controller: str,
            trajectory: str, *, compile: bool = True) -> dict[str, Any]:
    """What a worker needs to build the closed loop, with the key its cache uses; ``compile``: whether the rows'
    evaluation is compiled (when a C compiler is there; the rows are the same either way)."""
    body = {"spec": spec_dict, "certificate": certificate, "controller": controller, "trajectory": trajectory}
    key = hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()
    return {**body, "key": key, "compile": bool(compile)}


_LOOPS: dict[str, tuple[Spec, ClosedLoop]] = {}
"""Per-process cache: the closed loop is built once per worker and reused by every batch."""
_FAST: dict[tuple[str, bool], FastLoop] = {}
"""Per-process cache of the rows' lean, compiled evaluation (:mod:`sim.campaign.fast`) of each loop."""


def build_loop(ctx: dict[str, Any]) -> tuple[Spec, ClosedLoop]:
    key = ctx["key"]
    if key not in _LOOPS:
        spec = spec_from_dict(ctx["spec"])
        # only the campaign's controller: no baseline gains to size for `proposed`, no certificate for a baseline
        spec = dataclasses.replace(spec, simulation=dataclasses.replace(spec.simulation,
                                                                        controllers=(ctx["controller"],)))
        setup = prepare(spec, ctx["certificate"])
        ref = setup.references[ctx["trajectory"]]
        law = control_law(ctx["controller"], spec, setup.model, ref, setup.gains,
                          setup.baselines.get(ctx["trajectory"]))
        _LOOPS[key] = (spec, ClosedLoop(spec, setup.model, ref, law))
    return _LOOPS[key]


def fast_loop(ctx: dict[str, Any]) -> FastLoop:
    """The lean evaluation of the loop of ``ctx`` in this process (built, and compiled, on first use)."""
    key = (ctx["key"], bool(ctx.get("compile", True)))
    if key not in _FAST:
        _FAST[key] = FastLoop(build_loop(ctx)[1], compile=None if key[1] else False)
    return _FAST[key]


def warm(ctx: dict[str, Any]) -> str:
    """Build (and cache) the closed loop and its lean evaluation in this process; its name (for ``client.run``
    on every worker)."""
    return fast_loop(ctx).loop.name


def simulate_point(ctx: dict[str, Any], point: dict[str, Any], *, lean: bool = False):
    """The run (:class:`sim.closedloop.RunResult`) at ``point``: the full one (every array; the worst run's
    trajectory), or with ``lean`` the rows' evaluation (:class:`~sim.campaign.fast.FastLoop`: same integration
    and grid, only the arrays the metrics read)."""
    spec, loop = build_loop(ctx)
    run = fast_loop(ctx).simulate if lean else loop.simulate
    sim, n = spec.simulation, spec.arm.n
    noise = None
    if loop.noisy:
        noise = noise_samples(sim, loop.tgrid.size, seed=int(point["noise_seed"]), level=point["noise_level"])
    return spec, loop, run(point_at(spec, "campaign", _offsets(spec, point)),
                           amplitude=_joint(point, "disturbance", n),
                           disturbance_seed=int(point["disturbance_seed"]), noise=noise,
                           offset=_joint(point, "offset", n))


def _metric_nan(n: int) -> dict[str, Any]:
    """The metric columns of a failed run."""
    per = lambda name: {f"{name}_{i + 1}": np.nan for i in range(n)}  # noqa: E731
    return {"INE": np.nan, "INU": np.nan, **per("peak_u"), "peak": np.nan, **per("tv_u"), "chattering": np.nan,
            "reachability": np.nan, **per("reach_time"), "reachability_violations": -1, "q_in_box": False,
            "nsteps": -1}


def _row(ctx: dict[str, Any], point: dict[str, Any]) -> dict[str, Any]:
    """One run as a row of runs.parquet: the point, the settings, the metrics (NaN and ``error`` on failure)."""
    spec, loop = build_loop(ctx)
    sim, n = spec.simulation, spec.arm.n
    pt = point_at(spec, "campaign", _offsets(spec, point))
    level = point["noise_level"]
    row: dict[str, Any] = {**point, "controller": ctx["controller"], "trajectory": ctx["trajectory"],
                           "disturbance": sim.disturbance, "disturbance_frequency": sim.disturbance_frequency,
                           "disturbance_start": sim.disturbance_start,
                           **{f"noise_q_{i + 1}": level * v for i, v in enumerate(_per_joint(sim.noise_q, n))},
                           **{f"noise_qdot_{i + 1}": level * v
                              for i, v in enumerate(_per_joint(sim.noise_qdot, n))},
                           **dict(zip(value_keys(spec), map(float, (*pt.pi, *pt.phi)), strict=True)), "error": ""}
    start = time.perf_counter()
    try:
        _, _, result = simulate_point(ctx, point, lean=True)
    except SimError as exc:
        row.update(_metric_nan(n), error=str(exc), in_certified_box=False, seconds=time.perf_counter() - start)
        return row
    m = run_metrics(spec, result, pt)
    reach = m["reachability_margin"]
    row.update({"INE": m["INE"], "INU": m["INU"], "peak": max(m["peak_torque"]), "chattering": m["chattering"],
                "reachability": float("-inf") if reach is None else reach,
                "reachability_violations": m["reachability_violations"], "q_in_box": bool(all(m["q_in_box"])),
                "nsteps": result.stats.get("nsteps", -1)})
    for i in range(n):
        row[f"peak_u_{i + 1}"] = m["peak_torque"][i]
        row[f"tv_u_{i + 1}"] = m["total_variation"][i]
        row[f"reach_time_{i + 1}"] = np.nan if m["reach_time"][i] is None else m["reach_time"][i]
    amplitude = np.abs(_joint(point, "disturbance", n)) if sim.disturbance != "none" else np.zeros(n)
    noiseless = level * max(0.0, *sim.noise_q, *sim.noise_qdot) == 0.0
    row["in_certified_box"] = bool(parameters_in_box(spec, pt) and np.all(amplitude <= disturbance_bound(spec))
                                   and noiseless and row["q_in_box"])
    row["seconds"] = time.perf_counter() - start
    return row


def run_batch(ctx: dict[str, Any], runs: list[int], points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Simulate a batch of runs (the unit of work shipped to a Dask worker); one row per run."""
    return [{"run": int(i), **_row(ctx, p)} for i, p in zip(runs, points, strict=True)]
