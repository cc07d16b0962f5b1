"""Reading and checking the inputs of a report: the certificate, the simulation's metrics and its runs.

A report is made from files only (``certificate.json``, ``metrics.json``, ``<run>.npz``), so it can be made
again from what a run left behind. Problems are raised as :class:`ReportInputError` with a one-line message that
names the file and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from verify.certificate import JSONReadError, certificate_hash, read_json

__all__ = ["ReportInputError", "SimData", "RUN_ARRAYS", "check_certificate", "load_certificate_file", "load_sim"]

RUN_ARRAYS = ("t", "q", "qdot", "r", "rdot", "rddot", "e", "s", "u", "K", "ee", "ee_ref")
FORMULATION_KEYS = ("paper", "separated", "product")
_MATRIX_BOUNDS = ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o")
_REQUIRED = (
    "schema_version", "spec", "spec_sha256", "box", "bounds", "verdict", "verdict_reason", "xi",
    "paper_procedure", "gains", "software", "sha256",
)
_RUN_KEYS = ("name", "controller", "trajectory", "mass_scale", "in_certified_box", "INE", "INU", "peak_torque",
             "reach_time", "reachability_violations")


class ReportInputError(ValueError):
    """An input file the report cannot use; the message is one line naming the file and the field."""


def _get(doc: Any, path: str, where: str) -> Any:
    cur = doc
    for key in path.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise ReportInputError(f"{where}: missing field {path}")
        cur = cur[key]
    return cur


def _matrix(doc: Any, path: str, where: str, nullable: bool = False) -> None:
    value = _get(doc, path, where)
    if value is None and nullable:
        return
    arr = np.asarray(value, dtype=object)
    if arr.shape != (2, 2) or not all(isinstance(v, int | float) and math.isfinite(v) for v in arr.ravel()):
        raise ReportInputError(f"{where}: {path} = {json.dumps(value)[:60]}: expected a 2x2 matrix of finite numbers")


def check_certificate(cert: Any, where: str = "certificate") -> None:
    """Check that ``cert`` has every field the report reads (the verdict itself is re-checked by verify.check)."""
    if not isinstance(cert, dict):
        raise ReportInputError(f"{where}: expected a JSON object")
    for key in _REQUIRED:
        _get(cert, key, where)
    if cert["verdict"] not in ("certified", "not_certified", "undecided"):
        raise ReportInputError(f"{where}: verdict = {json.dumps(cert['verdict'])}: unknown verdict")
    if cert["sha256"] != certificate_hash(cert):
        raise ReportInputError(f"{where}: sha256 = {str(cert['sha256'])[:16]}...: does not match the content")
    for name in _MATRIX_BOUNDS:
        for part in ("upper", "lower", "gap"):
            _matrix(cert, f"bounds.{name}.{part}", where)
        _get(cert, f"bounds.{name}.witness", where)
        _get(cert, f"bounds.{name}.status", where)
    for part in ("upper", "lower", "gap", "witness", "status"):
        _get(cert, f"bounds.delta_G_norm2.{part}", where)
    for f in FORMULATION_KEYS:
        _matrix(cert, f"xi.{f}.B", where)
        _matrix(cert, f"xi.{f}.matrix", where)
        for part in ("holds", "x", "status", "reason"):
            _get(cert, f"xi.{f}.m_matrix.{part}", where)
        _get(cert, f"xi.{f}.symmetric_pd.margin", where)
        _get(cert, f"xi.{f}.tau.value", where)
        _get(cert, f"xi.{f}.tau.m_matrix.holds", where)
        if "max_uncertainty" in cert:  # optional: `verify.bounds --no-max-uncertainty` leaves it out
            for part in ("uniform", "uniform_tau", "incremental", "frontier"):
                _get(cert, f"max_uncertainty.{f}.{part}", where)
        _matrix(cert, f"gains.formulations.{f}.inverse", where, nullable=True)
    for part in ("delta_G", "M_inv_abs"):
        _matrix(cert, f"paper_procedure.{part}", where)
    _get(cert, "paper_procedure.witness", where)
    _get(cert, "paper_procedure.table1.reproduced_at", where)
    _get(cert, "paper_procedure.table1.max_abs_diff", where)
    for part in ("tau", "boundary_layer", "default_formulation"):
        _get(cert, f"gains.{part}", where)


def load_certificate_file(path: str | Path) -> dict[str, Any]:
    """Read and check a certificate file."""
    try:
        cert = read_json(path)
    except JSONReadError as exc:
        raise ReportInputError(str(exc)) from None
    check_certificate(cert, str(path))
    return cert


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
    data = SimData(folder, metrics)
    for i, run in enumerate(runs):
        for key in _RUN_KEYS:
            _get(run, key, f"{path}: runs[{i}]")
        npz = folder / f"{run['name']}.npz"
        try:
            with np.load(npz) as z:
                arrays = {k: np.asarray(z[k], dtype=float) for k in RUN_ARRAYS if k in z.files}
        except (OSError, ValueError) as exc:
            raise ReportInputError(f"{npz}: cannot read: {exc}") from None
        missing = [k for k in RUN_ARRAYS if k not in arrays]
        if missing:
            raise ReportInputError(f"{npz}: missing array {missing[0]}")
        n = arrays["t"].shape[0]
        for k, a in arrays.items():
            if a.shape[0] != n or not np.all(np.isfinite(a)):
                raise ReportInputError(f"{npz}: array {k} has shape {a.shape} or non-finite values (t has {n})")
        data.runs[run["name"]] = arrays
    return data
