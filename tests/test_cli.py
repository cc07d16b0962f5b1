"""End to end: `python -m verify.bounds` writes a certificate that the schema and `verify.check` accept."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from verify.schema import schema_errors

ROOT = Path(__file__).parent.parent


def _run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cert")
    r = _run("verify.bounds", "--out", str(out), "--no-max-uncertainty")
    return r, out / "certificate.json"


def test_default_is_certified_and_prints_the_tables(default_run):
    r, cert = default_run
    assert r.returncode == 0, r.stderr
    assert "Worst case over the box" in r.stdout and "CERTIFIED" in r.stdout
    doc = json.loads(cert.read_text())
    assert doc["verdict"] == "certified" and schema_errors(doc) == []
    assert set(doc["bounds"]) >= {"delta_G", "M_inv", "delta_G_M_o", "delta_G_norm2"}


def test_certificate_rechecks_independently(default_run, tmp_path):
    _, cert = default_run
    assert _run("verify.check", str(cert)).returncode == 0
    doc = json.loads(cert.read_text())
    doc["bounds"]["M_inv"]["upper"][1][1] *= 0.5  # a bound edited by hand: below the value at its witness
    bad = tmp_path / "edited.json"
    bad.write_text(json.dumps(doc))
    r = _run("verify.check", str(bad))
    assert r.returncode == 1 and "sha256" in r.stdout + r.stderr


def test_deterministic_for_the_same_spec(default_run, tmp_path):
    _, cert = default_run
    r = _run("verify.bounds", "--out", str(tmp_path), "--no-max-uncertainty")
    assert r.returncode == 0
    a, b = json.loads(cert.read_text()), json.loads((tmp_path / "certificate.json").read_text())
    a.pop("software"), b.pop("software")
    a.pop("sha256"), b.pop("sha256")
    assert a == b


def test_gate_fails_with_one_line_on_a_design_that_loses_certification(tmp_path):
    r = _run("verify.bounds", str(ROOT / "examples" / "not_certified" / "paper_60.toml"), "--check",
             "--no-max-uncertainty")
    assert r.returncode == 1
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("NOT_CERTIFIED")


def test_every_example_spec_is_certified():
    for spec in sorted((ROOT / "examples").glob("*.toml")):
        r = _run("verify.bounds", str(spec), "--check", "--no-max-uncertainty")
        assert r.returncode == 0 and r.stdout.startswith("CERTIFIED"), (spec.name, r.stdout, r.stderr)
