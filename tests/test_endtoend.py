"""End to end, as a user runs it: a certificate made by ``verify.bounds --out`` goes through ``sim --cert`` and
``reports --cert`` unchanged (real subprocesses; each --cert is re-checked by ``python -m verify.check``)."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from verify.spec import DEFAULT_TOML

ROOT = Path(__file__).resolve().parents[1]

# The paper's design (arm, uncertainty, controller as the default), with looser bound tolerances and a short
# run so that the whole chain takes a minute; every number is still computed, none is stood in.
SPEC = (DEFAULT_TOML.replace("mass_scale = [0.0, 0.27, -0.27]", "mass_scale = [0.0, 0.5]\ndt = 0.01")
        .replace("tf = 5.0", "tf = 1.0") + "\n[bounds]\nrel_tol = 1e-3\nabs_tol = 1e-3\n")


def _run(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_certificate_from_verify_bounds_goes_through_sim_and_reports_unchanged(tmp_path):
    spec = tmp_path / "arm.toml"
    spec.write_text(SPEC, encoding="utf-8")
    r = _run("verify.bounds", str(spec), "--out", str(tmp_path / "cert"), "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    cert = tmp_path / "cert" / "certificate.json"
    before = hashlib.sha256(cert.read_bytes()).hexdigest()
    doc = json.loads(cert.read_text())
    assert doc["verdict"] == "certified" and "max_uncertainty" in doc

    r = _run("verify.check", str(cert))
    assert r.returncode == 0 and "refuted at c+tol checked" in r.stdout, r.stdout + r.stderr

    r = _run("sim", str(spec), "--cert", str(cert), "--out", str(tmp_path / "sim"))
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert metrics["certificate_sha256"] == doc["sha256"] and metrics["certificate_verdict"] == "certified"
    assert len(metrics["runs"]) == 3 * 2 * 2
    assert {m["in_certified_box"] for m in metrics["runs"]} == {True, False}  # the +50 % case is outside

    out = tmp_path / "report"
    r = _run("reports", str(spec), "--cert", str(cert), "--sim", str(tmp_path / "sim"), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["report.html", "report.pdf"]  # nothing recomputed
    html = (out / "report.html").read_text(encoding="utf-8")
    assert doc["sha256"] in html and 'class="verdict certified"' in html
    assert hashlib.sha256(cert.read_bytes()).hexdigest() == before  # the certificate went through unchanged
