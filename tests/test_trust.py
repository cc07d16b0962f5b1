"""Nothing unverified is shown as certified (issue 8, section 3).

* ``sim --cert`` and ``reports --cert`` run ``python -m verify.check`` (verify/trust.py) and refuse what it
  refuses — a made-up certificate, and the forged 60 % design re-sealed with :func:`verify.certificate.seal` —
  with one line, exit 2 and nothing written;
* ``verify.check`` re-checks the ``max_uncertainty`` section and says in its ``valid`` line what it did;
* an undecided maximum is printed as "≥ c (undecided above)" by ``verify.bounds``, and in the report.
"""

from __future__ import annotations

import copy
import io
import json
from pathlib import Path

import certdoc
import pytest
from report_fixture import fixture_certificate, fixture_sim
from rich.console import Console

from reports.__main__ import main as reports_main
from reports.content import build_content
from sim.__main__ import main as sim_main
from verify.certificate import maximum_text, seal
from verify.check import bounds_at_rederived, examine, paper_procedure_at
from verify.check import main as check_main
from verify.cli import summary
from verify.spec import load_spec
from verify.trust import CertificateRefused, checked_certificate

ROOT = Path(__file__).resolve().parents[1]
PAPER_60 = ROOT / "examples" / "not_certified" / "paper_60.toml"


def _resealed(doc: dict) -> dict:
    return seal({k: v for k, v in doc.items() if k != "sha256"})


def _refused_by_both(capsys, tmp_path: Path, spec: Path | None, cert: Path) -> list[str]:
    """Run sim and reports on ``cert``; both must refuse it with one line, exit 2, nothing written."""
    lines = []
    for name, main in (("sim", sim_main), ("reports", reports_main)):
        out = tmp_path / f"out-{name}"
        code = main([*([str(spec)] if spec else []), "--out", str(out), "--cert", str(cert)])
        err = capsys.readouterr().err.strip()
        assert code == 2, (name, err)
        assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err, (name, err)
        assert "refused by verify.check" in err, (name, err)
        assert not out.exists(), name
        lines.append(err)
    return lines


def test_made_up_certificate_claiming_certified_is_refused(tmp_path, capsys):
    # the report tests' synthetic certificate says "certified" and is sealed: its numbers are not the arm's
    cert = fixture_certificate()
    assert cert["verdict"] == "certified"
    path = certdoc.write(cert, tmp_path / "made_up.json")
    for line in _refused_by_both(capsys, tmp_path, None, path):
        assert "bounds." in line  # the first failure names the field


def test_checker_json_answer_for_unreadable_and_invalid(tmp_path, capsys):
    junk = tmp_path / "junk.json"
    junk.write_text("{")
    assert check_main([str(junk), "--json"]) == 2
    answer = json.loads(capsys.readouterr().out)
    assert answer["status"] == "unreadable" and answer["failures"]
    made_up = certdoc.write(fixture_certificate(), tmp_path / "made_up.json")
    assert check_main([str(made_up), "--json"]) == 1
    answer = json.loads(capsys.readouterr().out)
    assert answer["status"] == "invalid" and answer["sha256"] == fixture_certificate()["sha256"]
    with pytest.raises(CertificateRefused, match="refused by verify.check: bounds"):
        checked_certificate(made_up)


# --- the attack of the issue: the 60 % design, certified honestly, then forged and re-sealed -------------------
@pytest.fixture(scope="module")
def paper_60():
    spec = load_spec(str(PAPER_60))
    doc = certdoc.document(spec)
    assert doc["verdict"] == "not_certified"
    return spec, doc


def _forge_verdict(doc):
    doc["verdict"] = "certified"


def _forge_xi(doc):
    _forge_verdict(doc)
    B = [[0.1, 0.0], [0.2, 0.1]]  # what a certified product formulation would look like
    e = doc["xi"]["product"]
    e["B"], e["matrix"] = B, [[0.9, 0.0], [-0.2, 0.9]]
    e["m_matrix"] = {**e["m_matrix"], "holds": True, "x": [2.0, 2.0]}
    e["tau"]["m_matrix"] = {**e["tau"]["m_matrix"], "holds": True, "x": [2.0, 2.0]}


def _forge_bounds(doc):
    _forge_xi(doc)
    b = doc["bounds"]["delta_G_M_o"]
    b["upper"] = copy.deepcopy(doc["xi"]["product"]["B"])
    b["lower"] = [[0.9 * v for v in row] for row in b["upper"]]
    b["gap"] = [[u - lo for u, lo in zip(ru, rl)] for ru, rl in zip(b["upper"], b["lower"])]


@pytest.mark.slow
@pytest.mark.parametrize("forge, field", [(_forge_verdict, "verdict"), (_forge_xi, "xi.product"),
                                          (_forge_bounds, "bounds.delta_G_M_o")], ids=["verdict", "xi", "bounds"])
def test_forged_60_percent_certificate_is_refused_by_sim_and_reports(paper_60, tmp_path, capsys, forge, field):
    spec, honest = paper_60
    path = certdoc.write(honest, tmp_path / "honest.json")
    assert checked_certificate(path, spec)["verdict"] == "not_certified"  # the honest one is accepted
    forged = copy.deepcopy(honest)
    forge(forged)
    forged = _resealed(forged)
    assert forged["verdict"] == "certified" and forged["sha256"] != honest["sha256"]
    path = certdoc.write(forged, tmp_path / "forged.json")
    for line in _refused_by_both(capsys, tmp_path, PAPER_60, path):
        assert field in line, line


@pytest.mark.slow
def test_certificate_of_another_design_is_refused(paper_60, tmp_path, capsys):
    _, honest = paper_60
    path = certdoc.write(honest, tmp_path / "c60.json")
    with pytest.raises(CertificateRefused, match=r"spec.uncertainty = .*another design"):
        checked_certificate(path, load_spec(None))
    code = sim_main(["--out", str(tmp_path / "o"), "--cert", str(path)])  # the default spec is 27 %
    err = capsys.readouterr().err.strip()
    assert code == 2 and "another design" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


# --- max_uncertainty ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def with_maxima():
    return certdoc.document_with_maxima()


def _claims(doc) -> int:
    return sum(2 + len(doc["max_uncertainty"][f]["frontier"]) + 1 for f in ("separated", "product"))


@pytest.mark.slow
def test_honest_maxima_pass_and_the_valid_line_says_what_was_checked(with_maxima, tmp_path, capsys):
    failures, counts = examine(with_maxima)
    n = _claims(with_maxima)
    assert failures == [] and counts["refuted"] == n and counts["undecided"] == 0
    assert counts["certified_stored"] + counts["not_rederived"] == n and counts["paper"] == n // 2
    path = certdoc.write(with_maxima, tmp_path / "cert.json")
    assert check_main([str(path)]) == 0
    line = capsys.readouterr().out
    assert f"max_uncertainty: {n} refuted at c+tol checked" in line
    assert "certified values not re-derived (use --rederive)" in line and "paper: " in line


@pytest.mark.slow
def test_rederive_certifies_every_sound_maximum_and_reruns_the_paper_procedure(with_maxima):
    bounds_at, paper_at = bounds_at_rederived(with_maxima), paper_procedure_at(with_maxima)
    failures, counts = examine(with_maxima, bounds_at, paper_at)
    n = _claims(with_maxima)
    assert failures == []
    assert counts["certified_stored"] + counts["certified_rederived"] == n and counts["not_rederived"] == 0
    assert counts["paper_rerun"] == n // 2 and counts["paper"] == 0
    # the paper's 27 % raised to 35 %: its own procedure, re-run there, does not pass
    failures, _ = examine(_edited(with_maxima, "paper", uniform=0.35), bounds_at, paper_at)
    assert failures == ["max_uncertainty.paper.uniform = 0.35, 0.35: the paper's procedure, re-run, does not pass "
                        "there"]


def _edited(doc, f, **changes):
    bad = copy.deepcopy(doc)
    bad["max_uncertainty"][f].update(changes)
    return _resealed(bad)


@pytest.mark.slow
def test_a_raised_maximum_is_refuted_at_it(with_maxima):
    failures, _ = examine(_edited(with_maxima, "product", uniform=0.6))
    assert failures == ["max_uncertainty.product.uniform = 0.6: claimed certified, but values attained in that "
                        "box refute it"]


@pytest.mark.slow
def test_a_lowered_maximum_is_not_refuted_above_unless_marked_undecided(with_maxima):
    lowered = _edited(with_maxima, "separated", uniform=0.1)
    failures, _ = examine(lowered)
    assert len(failures) == 1 and failures[0].startswith("max_uncertainty.separated.uniform = 0.1: not refuted at")
    marked = _edited(with_maxima, "separated", uniform=0.1, undecided_at=["uniform"], undecided=True)
    failures, counts = examine(marked)
    assert failures == [] and counts["undecided"] == 1
    # ... and then it is printed as a lower bound, never as a plain number
    assert maximum_text(marked["max_uncertainty"]["separated"], "uniform") == "≥ 0.1000 (undecided above)"


@pytest.mark.slow
def test_a_tolerance_outside_0_1_fails(with_maxima):
    failures, _ = examine(_edited(with_maxima, "product", tol=-0.5))
    assert failures == ["max_uncertainty.product.tol = -0.5: expected a number in (0, 1)"]


@pytest.mark.slow
def test_a_frontier_point_off_its_ray_fails(with_maxima):
    front = copy.deepcopy(with_maxima["max_uncertainty"]["product"]["frontier"])
    front[1][1] *= 0.5
    failures, _ = examine(_edited(with_maxima, "product", frontier=front))
    assert failures == [f"max_uncertainty.product.frontier[1] = {front[1]} is not on ray 1 of {len(front)}"]


# --- undecided maxima are marked wherever they are printed ---------------------------------------------------
def _undecided_fixture():
    cert = fixture_certificate()
    mu = cert["max_uncertainty"]
    assert mu["separated"]["undecided_at"] == ["uniform_tau"] and mu["product"]["undecided_at"] == []
    return cert, mu


def test_verify_bounds_summary_marks_undecided_maxima():
    cert, mu = _undecided_fixture()
    buf = io.StringIO()
    summary(cert, Console(file=buf, width=250, color_system=None))
    rows = {line.split("│")[1].strip(): line for line in buf.getvalue().splitlines()
            if line.count("│") > 4 and line.split("│")[1].strip() in mu}
    assert f"≥ {mu['separated']['uniform_tau']:.4f} (undecided above)" in rows["separated"]
    assert "undecided" not in rows["product"] and f"{mu['product']['uniform_tau']:.4f}" in rows["product"]


def _cells(content, tid):
    def tables(blocks):
        for block in blocks:
            yield block
            yield from tables([block["table"]] if isinstance(block.get("table"), dict) else [])

    for section in content["sections"]:
        for block in tables(section["blocks"]):
            if block.get("id") == tid:
                return {row[0]: row for row in block["rows"]}
    raise AssertionError(f"no table {tid}")


def test_report_content_marks_undecided_maxima():
    cert, mu = _undecided_fixture()
    content = build_content(cert, None, "cmd", {})
    for tid, col in (("tab-maxunc", 2), ("tab-verdict", 4)):
        rows = _cells(content, tid)
        assert rows["separated"][col] == f"≥ {100 * mu['separated']['uniform_tau']:.2f} % (undecided above)", tid
        assert rows["product"][col] == f"{100 * mu['product']['uniform_tau']:.2f} %", tid


@pytest.mark.slow
def test_report_html_and_pdf_mark_undecided_maxima():
    from pypdf import PdfReader

    from reports import render_report

    cert, mu = _undecided_fixture()
    html, pdf = render_report(cert, None, "cmd")
    text = f"≥ {100 * mu['separated']['uniform_tau']:.2f} % (undecided above)"
    assert text in html
    flat = " ".join(" ".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf)).pages).split())
    assert "(undecided above)" in flat and f"{100 * mu['separated']['uniform_tau']:.2f}" in flat


# --- the report's "in box" column says what left the box ------------------------------------------------------
def test_report_in_box_column_names_what_left_the_box(tmp_path):
    from reports import load_sim

    cert = fixture_certificate()
    fixture_sim(tmp_path / "sim", cert)
    sim = load_sim(tmp_path / "sim", cert)
    runs = sim.run_meta()
    inside = next(m for m in runs if m["in_certified_box"])
    inside.update(in_certified_box=False, masses_in_box=True, q2_in_box=False)  # as sim.metrics sets it
    rows = [row for section in build_content(cert, sim, "cmd", {})["sections"] for block in section["blocks"]
            if block.get("id") == "tab-sim" for row in block["rows"]]
    labels = [row[3] for row in rows]
    assert labels.count("no (q2)") == 1 and "yes" in labels
