"""Every controller × trajectory × parameter case of a spec, and the batch mode for many parameter samples.

Library side of ``python -m sim``: :func:`prepare` checks that the certificate is the spec's design (a file
is accepted only after :func:`verify.trust.checked_certificate`; one computed in-process needs no re-check) and
builds the
references, gain law and baseline gains once; :func:`run_sweep` runs the runs; :func:`write_outputs` writes
``DIR/<run>.npz`` and ``DIR/metrics.json`` atomically (each file to a temporary name, then ``os.replace``;
metrics.json last, so its presence means the set is complete).
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from verify.certificate import write_atomic
from verify.chain import ChainModel
from verify.gains import GainError, GainLaw, gain_formulation, gain_law
from verify.spec import Spec, spec_sha256
from verify.trust import CertificateRefused, same_design

from .cases import Point, points
from .closedloop import ClosedLoop, RunResult
from .controllers import baseline_gains, control_law
from .errors import SimError
from .metrics import INU_READINGS, run_metrics, torque_floor
from .trajectories import Reference, q_range_excursions, reference

__all__ = ["Setup", "Sweep", "prepare", "references", "run_sweep", "simulate_batch", "write_outputs", "NPZ_ARRAYS"]

NPZ_ARRAYS = ("t", "q", "qdot", "r", "rdot", "rddot", "e", "s", "sdot", "u", "K", "ee", "ee_ref")


@dataclass
class Setup:
    """What every run of a spec shares."""

    spec: Spec
    model: ChainModel
    references: dict[str, Reference]
    gains: GainLaw | None
    baselines: dict[str, dict[str, Any]]
    certificate_sha256: str | None = None
    certificate_verdict: str | None = None
    controllers: tuple[str, ...] = ()
    skipped: dict[str, str] = field(default_factory=dict)
    points: list[Point] = field(default_factory=list)

    def __post_init__(self):
        if not self.points:
            self.points = points(self.spec)

    @property
    def n_runs(self) -> int:
        """Runs of :func:`run_sweep`: trajectories × controllers that run × parameter cases."""
        return len(self.references) * len(self.controllers) * len(self.points)


def references(spec: Spec) -> dict[str, Reference]:
    """Every reference of the spec by name, validated (workspace, elbow singularity): :class:`SimError` if not."""
    return {t.name: reference(t, spec.arm) for t in spec.trajectory}


def prepare(spec: Spec, certificate: dict[str, Any] | str | None,
            refs: dict[str, Reference] | None = None) -> Setup:
    """Validate references (unless ``refs`` from :func:`references` is given) and certificate; build the gain law
    (if ``proposed`` runs) and baseline gains.

    ``proposed`` uses the gains of the formulation that decided the verdict unless the spec names one; when the
    design is not certified and none is named it is not run (``Setup.skipped`` says why) and the baselines run.
    ``certificate`` may be a string: the reason there is none (e.g. the bounds could not be proved); then too
    ``proposed`` is skipped with that reason.
    """
    model = ChainModel(spec.arm)
    refs = references(spec) if refs is None else refs
    gains = None
    controllers = list(spec.simulation.controllers)
    skipped = {}
    if "proposed" in controllers:
        if certificate is None:
            raise SimError("controller 'proposed' needs a certificate")
        if isinstance(certificate, str):  # why no certificate could be computed (python -m sim says it)
            controllers.remove("proposed")
            skipped["proposed"] = f"not run: {certificate}"
        else:
            try:
                same_design(spec, certificate)
            except CertificateRefused as exc:
                raise SimError(str(exc)) from None
            if gain_formulation(spec, certificate) is None:
                controllers.remove("proposed")
                skipped["proposed"] = (f"not run: the design is {certificate.get('verdict')!r}, so no formulation "
                                       "has certified gains (set controller.formulation to run one anyway)")
            else:
                try:
                    gains = gain_law(spec, certificate)
                except GainError as exc:
                    raise SimError(f"certificate {exc}") from None
    baselines = {}
    if {"componentwise", "vector"} & set(controllers):
        baselines = {name: baseline_gains(spec, model, ref) for name, ref in refs.items()}
    cert = certificate if isinstance(certificate, dict) else {}
    return Setup(spec, model, refs, gains, baselines, cert.get("sha256"), cert.get("verdict"), tuple(controllers),
                 skipped)


@dataclass
class Sweep:
    """Results of :func:`run_sweep`: the metrics entries and the runs, in the same order."""

    setup: Setup
    metrics: list[dict[str, Any]] = field(default_factory=list)
    results: list[RunResult] = field(default_factory=list)
    reference: list[dict[str, Any]] = field(default_factory=list)

    def document(self) -> dict[str, Any]:
        """The metrics.json document."""
        st = self.setup
        return {"spec_sha256": spec_sha256(st.spec), "n_joints": st.spec.arm.n,
                "certificate_sha256": st.certificate_sha256,
                "certificate_verdict": st.certificate_verdict,
                "formulation": st.gains.formulation if st.gains is not None else None,
                "skipped": st.skipped,
                "runs": self.metrics, "reference": self.reference,
                "baseline_gains": st.baselines}


def run_sweep(setup: Setup, on_run: Callable[[str], None] | None = None) -> Sweep:
    """Run every controller × trajectory × parameter case; ``on_run(name)`` is called after each run."""
    spec = setup.spec
    sweep = Sweep(setup)
    for tname, ref in setup.references.items():
        sweep.reference.append({"trajectory": tname, **{k: torque_floor(spec, setup.model, ref, reading=k)
                                                        for k in INU_READINGS},
                                "q_range_excursions": q_range_excursions(ref, spec.uncertainty)})
        for cname in setup.controllers:
            law = control_law(cname, spec, setup.model, ref, setup.gains, setup.baselines.get(tname))
            loop = ClosedLoop(spec, setup.model, ref, law)
            for point in setup.points:
                result = loop.simulate(point)
                entry = run_metrics(spec, result, point)
                entry["gains"] = law.gains
                sweep.metrics.append(entry)
                sweep.results.append(result)
                if on_run is not None:
                    on_run(entry["name"])
    return sweep


def simulate_batch(setup: Setup, controller: str, trajectory: str, masses, threads: int = 2) -> dict[str, Any]:
    """INE, INU and final state of many samples in one mapped CasADi call: true masses (m, n) with the rest nominal,
    or a list of :class:`~sim.cases.Point`."""
    if trajectory not in setup.references:
        raise SimError(f"trajectory = {trajectory!r}: not in the spec ({', '.join(setup.references)})")
    ref = setup.references[trajectory]
    law = control_law(controller, setup.spec, setup.model, ref, setup.gains, setup.baselines.get(trajectory))
    return ClosedLoop(setup.spec, setup.model, ref, law).simulate_batch(masses, threads)


def write_outputs(sweep: Sweep, out: str | Path) -> list[Path]:
    """Write every run's npz, then metrics.json, each atomically; return the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for entry, result in zip(sweep.metrics, sweep.results, strict=True):
        buf = io.BytesIO()
        np.savez(buf, **{k: result.arrays[k] for k in NPZ_ARRAYS})
        path = out / f"{entry['name']}.npz"
        write_atomic(path, buf.getvalue())
        written.append(path)
    text = json.dumps(sweep.document(), indent=1, sort_keys=True, ensure_ascii=False, allow_nan=False) + "\n"
    path = out / "metrics.json"
    write_atomic(path, text)
    written.append(path)
    return written

