"""Accepting a certificate file: only after ``python -m verify.check`` passes it, and only for the design run.

``sim --cert`` and ``reports --cert`` read certificates that anyone can write and re-seal (the hash is not a
signature). So a file is accepted only when the independent checker finds nothing wrong with it — hash, exact
ξ algebra, witnesses in ball arithmetic, the refutation grid, the maximal-uncertainty claims — and when it was
made for the arm, uncertainty and controller being run. The checker is a leaf that nothing imports (it must not
share code paths with what it checks), so it runs as a separate process, ``python -m verify.check FILE --json``.
A certificate computed in this process by :func:`verify.certify` needs no re-check.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from .spec import Spec, spec_to_dict

__all__ = ["CHECK_TIMEOUT", "CertificateRefused", "checked_certificate", "same_design"]

CHECK_TIMEOUT = 600.0
"""Seconds the checker may take (it takes about a second; the bound keeps a hostile file from hanging a run)."""

CERTIFIED_SECTIONS = ("arm", "uncertainty", "controller")


class CertificateRefused(ValueError):
    """A certificate that may not be used; the message is one line naming the file and the first failure."""


def same_design(spec: Spec, doc: dict[str, Any], where: str = "certificate") -> None:
    """Refuse a certificate made for another design than ``spec``.

    The sections its numbers depend on (arm, uncertainty, controller but for the formulation, which only picks
    one of the certified gain laws) must equal the spec's; trajectories and simulation settings may differ.
    A document without a ``spec`` (a bare gains section, as in unit tests of the gain law) is not compared.
    """
    if not isinstance(doc, dict):
        raise CertificateRefused(f"{where}: expected a JSON object")
    if "spec" not in doc:
        return
    mine, theirs = spec_to_dict(spec), doc["spec"]
    if not isinstance(theirs, dict):
        raise CertificateRefused(f"{where}.spec: expected a JSON object")
    theirs = dict(theirs)
    # the formulation only selects which of the certified gain laws is simulated
    mine["controller"].pop("formulation", None)
    if isinstance(theirs.get("controller"), dict):
        theirs["controller"] = {k: v for k, v in theirs["controller"].items() if k != "formulation"}
    for key in CERTIFIED_SECTIONS:
        if theirs.get(key) != mine[key]:
            raise CertificateRefused(f"{where}.spec.{key} = {json.dumps(doc['spec'].get(key))}: the certificate "
                                     f"was made for another design (spec has {json.dumps(mine[key])})")


def _run_checker(path: Path, timeout: float) -> dict[str, Any]:
    # the child imports this very package (not another installed copy) whatever the caller's cwd
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])]))
    try:
        proc = subprocess.run([sys.executable, "-m", "verify.check", str(path), "--json"], capture_output=True,
                              text=True, timeout=timeout, env=env, check=False)
    except subprocess.TimeoutExpired:
        raise CertificateRefused(f"{path}: verify.check did not finish within {timeout:g} s") from None
    try:
        answer = json.loads(proc.stdout)
    except json.JSONDecodeError:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise CertificateRefused(f"{path}: verify.check failed (exit {proc.returncode}): {last}") from None
    if not isinstance(answer, dict) or answer.get("status") not in ("valid", "invalid", "unreadable"):
        raise CertificateRefused(f"{path}: verify.check gave an answer this version cannot read")
    return answer


def checked_certificate(path: str | Path, spec: Spec | None = None, *, timeout: float = CHECK_TIMEOUT) -> dict:
    """The certificate in ``path`` after ``python -m verify.check`` has found it valid (and, given ``spec``,
    after :func:`same_design`).

    Raises
    ------
    CertificateRefused
        One line: the file, and the checker's first failure (which names the field) or why it could not run.
    """
    path = Path(path)
    answer = _run_checker(path, timeout)
    if answer["status"] != "valid":
        first = (answer.get("failures") or ["no reason given"])[0]
        raise CertificateRefused(f"{path}: refused by verify.check: {first}")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        raise CertificateRefused(f"{path}: cannot read: {exc}") from None
    # the file read here must be the one that was checked (not replaced in between)
    if not isinstance(doc, dict) or doc.get("sha256") != answer.get("sha256"):
        raise CertificateRefused(f"{path}: changed while it was being checked")
    if spec is not None:
        same_design(spec, doc, str(path))
    return doc
