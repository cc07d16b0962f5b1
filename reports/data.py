"""Reading and checking the inputs of a report: the certificate, the simulation's metrics and its runs.

A report is made from files only (``certificate.json``, ``metrics.json``, ``<run>.npz``), so it can be made
again from what a run left behind. Problems are raised as :class:`ReportInputError` with a one-line message that
names the file and the field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from verify.certificate import JSONReadError, read_json
from verify.spec import Spec
from verify.trust import CertificateRefused, checked_certificate

__all__ = ["ReportInputError", "SimData", "RUN_ARRAYS", "load_certificate_file", "load_sim", "n_joints",
           "case_label", "torque_floor_of", "no_certificate"]

RUN_ARRAYS = ("t", "q", "qdot", "r", "rdot", "rddot", "e", "s", "u", "K", "ee", "ee_ref")
_JOINT_ARRAYS = ("q", "qdot", "r", "rdot", "rddot", "e", "s", "u", "K")  # (N, n); t is (N,), ee, ee_ref (N, 2)
_RUN_KEYS = ("name", "controller", "trajectory", "in_certified_box", "INE", "INU", "peak_torque", "reach_time",
             "reachability_violations")
_JOINT_KEYS = ("peak_torque", "reach_time")  # per-joint lists: length n


def no_certificate(spec: Spec, reason: str) -> dict[str, Any]:
    """What a report reads of a certificate when none could be computed (no finite bound within the budget): the
    spec and its box, the controller's boundary layer, the verdict ``undecided`` with ``reason``, and nothing else:
    no bound, no ξ, no gains, no hash (``sha256`` None: no certificate was written, nothing is claimed)."""
    from verify.spec import paper_class_violation, spec_sha256, spec_to_dict
    from verify.xi import safe_tau

    chain = paper_class_violation(spec) is not None
    if chain:
        from verify.chain import inertia_basis

        basis = inertia_basis(spec.arm, spec.uncertainty)
        box = {"q": [list(map(float, r)) for r in spec.uncertainty.q],
               "parameters": {"names": list(basis.names), "nominal": basis.pi_nominal.tolist(),
                              "radius": basis.pi_radius.tolist()}}
    else:
        from verify.bounds import box_of

        box = box_of(spec).to_json()
    return {"model": "chain" if chain else None, "spec": spec_to_dict(spec), "spec_sha256": spec_sha256(spec),
            "sha256": None, "box": box, "bounds": {}, "xi": {}, "verdict": "undecided", "verdict_reason": reason,
            "gains": {"tau": safe_tau(spec), "boundary_layer": spec.controller.delta, "decided_by": None,
                      "default_formulation": None, "formulations": {}},
            "software": {}}


def n_joints(cert: dict[str, Any]) -> int:
    """The number of joints of the certificate's arm (either spec layout)."""
    arm = cert["spec"]["arm"]
    return len(arm["link"]) if "link" in arm else len(arm["lengths"])


def mass_label(scale: float) -> str:
    """A mass case as the paper names it: 0 -> "nominal", 0.27 -> "+27 %"."""
    return "nominal" if scale == 0 else f"{100 * scale:+g} %"


def case_label(run: dict[str, Any]) -> str:
    """The parameter point of a run in words: the paper's mass case where the run has one, else its case name."""
    return mass_label(run["mass_scale"]) if "mass_scale" in run else str(run["case"])


def torque_floor_of(metrics: dict[str, Any], run: dict[str, Any], reading: str = "INU") -> float | None:
    """The torque floor of a run in one INU reading: the reference entry of its trajectory (and of its mass case
    or parameter case, where the entry names one)."""
    best = None
    for ref in metrics["reference"]:
        if ref.get("trajectory") != run["trajectory"]:
            continue
        if any(key in ref and ref[key] != run.get(key) for key in ("mass_scale", "case")):
            continue
        best = ref.get(reading)
    return best


class ReportInputError(ValueError):
    """An input file the report cannot use; the message is one line naming the file and the field."""


def _get(doc: Any, path: str, where: str) -> Any:
    cur = doc
    for key in path.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise ReportInputError(f"{where}: missing field {path}")
        cur = cur[key]
    return cur


def load_certificate_file(path: str | Path) -> dict[str, Any]:
    """Read a certificate file that ``python -m verify.check`` passes (:func:`verify.trust.checked_certificate`:
    schema, hash, exact algebra, witnesses, refutation grid, maximal uncertainty); refuse it otherwise."""
    try:
        return checked_certificate(path)
    except CertificateRefused as exc:
        raise ReportInputError(str(exc)) from None


@dataclass
class SimData:
    """The simulation's metrics and, by run name, its arrays (each a dict of numpy arrays)."""

    folder: Path
    metrics: dict[str, Any]
    runs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def run_meta(self) -> list[dict[str, Any]]:
        return self.metrics["runs"]


def load_sim(folder: str | Path, cert: dict[str, Any] | None = None) -> SimData:
    """Read ``metrics.json`` and every run's ``.npz`` from ``folder``; check them against ``cert``."""
    folder = Path(folder)
    path = folder / "metrics.json"
    try:
        metrics = read_json(path)
    except JSONReadError as exc:
        raise ReportInputError(str(exc)) from None
    if not isinstance(metrics, dict):
        raise ReportInputError(f"{path}: expected a JSON object")
    runs = _get(metrics, "runs", str(path))
    if not isinstance(runs, list) or not runs:
        raise ReportInputError(f"{path}: runs = {json.dumps(runs)[:40]}: expected a non-empty list")
    _get(metrics, "reference", str(path))
    if cert is not None:
        for key, want in (("spec_sha256", cert["spec_sha256"]), ("certificate_sha256", cert["sha256"])):
            got = _get(metrics, key, str(path))
            if got != want:
                raise ReportInputError(f"{path}: {key} = {str(got)[:16]}...: not the certificate's ({want[:16]}...)")
    n = metrics.get("n_joints", n_joints(cert) if cert is not None else None)
    if cert is not None and n != n_joints(cert):
        raise ReportInputError(f"{path}: n_joints = {n}: the certificate's arm has {n_joints(cert)} joints")
    data = SimData(folder, metrics)
    for i, run in enumerate(runs):
        where = f"{path}: runs[{i}]"
        for key in _RUN_KEYS:
            _get(run, key, where)
        if "mass_scale" not in run and "case" not in run:
            raise ReportInputError(f"{where}: missing field case (or mass_scale)")
        n = len(run["peak_torque"]) if n is None else n
        for key in _JOINT_KEYS:
            if not isinstance(run[key], list) or len(run[key]) != n:
                raise ReportInputError(f"{where}: {key} = {json.dumps(run[key])[:40]}: expected {n} values")
        npz = folder / f"{run['name']}.npz"
        try:
            with np.load(npz) as z:
                arrays = {k: np.asarray(z[k], dtype=float) for k in RUN_ARRAYS if k in z.files}
        except (OSError, ValueError) as exc:
            raise ReportInputError(f"{npz}: cannot read: {exc}") from None
        missing = [k for k in RUN_ARRAYS if k not in arrays]
        if missing:
            raise ReportInputError(f"{npz}: missing array {missing[0]}")
        samples = arrays["t"].shape[0]
        for k, a in arrays.items():
            want = (samples,) if k == "t" else (samples, n) if k in _JOINT_ARRAYS else (samples, 2)
            if a.shape != want or not np.all(np.isfinite(a)):
                raise ReportInputError(f"{npz}: array {k} has shape {a.shape} (expected {want}) or non-finite "
                                       "values")
        data.runs[run["name"]] = arrays
    return data
