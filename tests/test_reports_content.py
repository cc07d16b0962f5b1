"""The report's content for every shipped example, without a certificate or a simulation (fast: no bound, no run,
no layout): the uncertain parameters are the model's, the paper's parts appear for the paper's design only, and a
margin is never printed as a plain number when the search above it was undecided."""

from __future__ import annotations

from pathlib import Path

import pytest

from reports.content import build_content, margin_text
from reports.data import no_certificate
from verify.chain import inertia_basis
from verify.spec import load_spec, paper_class_violation

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "examples").rglob("*.toml"))


def _rows(content: dict, tid: str) -> list[list]:
    return next(b["rows"] for s in content["sections"] for b in s["blocks"] if b.get("id") == tid)


def test_every_example_is_found():
    assert {"examples/paper.toml", "examples/nlink/arm3.toml", "examples/nlink/arm4.toml"} <= set(EXAMPLES)


@pytest.mark.parametrize("path", EXAMPLES)
def test_no_certificate_content_of_every_example(path):
    spec = load_spec(ROOT / path)
    content = build_content(no_certificate(spec, "no finite bound (test)"), None, "cmd", {})
    verdict = content["sections"][0]["blocks"][0]
    assert verdict["label"] == "Undecided" and verdict["reason"] == "no finite bound (test)"
    assert "paper" not in [s["id"] for s in content["sections"]]  # nothing to compare without a certificate
    n = spec.arm.n
    names = [r[0] for r in _rows(content, "tab-unc")]
    q = [f"q{k + 2}" for k in range(n - 1)]
    if paper_class_violation(spec) is None:
        assert names == ["m1", "m2", "q2"]
    else:  # the box of the n-link engine, as verify.chain names it, then friction, disturbance, q ranges
        basis = inertia_basis(spec.arm, spec.uncertainty)
        assert names[:len(basis.names)] == list(basis.names) and names[-len(q):] == q
        d = [f"d{i + 1}(t)" for i, v in enumerate(spec.uncertainty.disturbance) if v]
        assert [x for x in names if x.startswith("d")] == d
    plane = "vertical" if spec.arm.gravity else "horizontal"
    assert f"{n}-link {plane} arm" in content["title"]
    ctl = dict(_rows(content, "tab-ctl"))
    lam = ", ".join(f"{v:g}" for v in spec.controller.lambda_)
    assert ctl[", ".join(f"λ{i + 1}" for i in range(n))] == f"{lam} 1/s"


@pytest.mark.parametrize("status,expect", [("undecided", "≥ 0.875 (undecided above)"),
                                           ("refuted", "0.875 (refuted at 0.906)"),
                                           ("limit", "0.875 (the largest box: a mass would reach 0 beyond)")])
def test_margin_text(status, expect):
    assert margin_text({"margin": 0.875, "above": 0.90625, "above_status": status}) == expect


def test_margin_text_without_inertial_uncertainty():
    assert margin_text({"margin": None, "above": None, "above_status": "no uncertain inertial parameter"}) == \
        "- (no uncertain inertial parameter)"


@pytest.mark.parametrize("path", EXAMPLES)
def test_every_reference_is_listed(path):
    spec = load_spec(ROOT / path)
    rows = _rows(build_content(no_certificate(spec, "-"), None, "cmd", {}), "tab-traj")
    assert [r[0] for r in rows] == [t.name for t in spec.trajectory]
    for r, t in zip(rows, spec.trajectory, strict=True):
        assert r[1] == t.kind and f"{t.tf:g} s" in r
        if t.kind == "sines":  # joint space: every joint's offset printed, no inverse-kinematics branch
            assert f"offset = ({', '.join(f'{v:.4g}' for v in t.offset)})" in r[3] and "elbow" not in r[3]
