"""The report of a user's n-link arm: real chain certificates of the n-link engine (reduced bound budgets; a
certified 2-link vertical arm with friction and disturbance, an undecided 3-link arm with payload) and a synthetic
n-joint simulation in the layout of the shared contract, checked in content, in the PDF and in headless Chromium at
desktop and phone width."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from report_fixture import chain_certificate, fixture_sim_chain
from test_reports import _not_blank, _open, _problems, chromium_page

from reports import ReportInputError, load_sim, render_report, write_report
from reports.content import build_content, margin_text
from reports.fmt import num
from sim.metrics import box_label
from verify.certificate import write_certificate
from verify.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
ARM2 = "examples/nlink/arm2_vertical.toml"
ARM3 = "examples/nlink/arm3.toml"
ARM3_Q = ((0.3, 1.2), (0.3, 1.2))  # the test copy of arm3: narrower q ranges, so that 400 boxes give finite bounds
# and 1.6× its uncertainty: this report needs bounds that are finite but too loose to decide. The engine has
# certified the narrow copy at 400 boxes since the Loewner forms (session 3) and 1.4× of it since the derivative
# bound (session 4); at 1.6× ρ(B̄) = 1.29 against ρ of the attained values 0.84 < τ (2.2× is refuted)
ARM3_SCALE = 1.6
SIM_FIGURES = ("path", "error", "torque", "sliding", "gain")

# every test here builds on a real chain certificate (15 to 30 s to compute)
pytestmark = pytest.mark.slow


def _build(base: Path, cert: dict) -> dict:
    metrics = fixture_sim_chain(base / "sim", cert)
    sim = load_sim(base / "sim", cert)
    html, pdf = render_report(cert, sim, "cmd")
    write_report(base / "out", html, pdf)
    return {"cert": cert, "sim": sim, "metrics": metrics, "out": base / "out", "html": html,
            "content": build_content(cert, sim, "cmd", {})}


@pytest.fixture(scope="module")
def arm2(tmp_path_factory):
    return _build(tmp_path_factory.mktemp("arm2"), chain_certificate(ARM2, 1500))


@pytest.fixture(scope="module")
def arm3(tmp_path_factory):
    return _build(tmp_path_factory.mktemp("arm3"), chain_certificate(ARM3, 400, ARM3_Q, ARM3_SCALE))


def _table(content: dict, tid: str) -> dict:
    for sec in content["sections"]:
        for b in sec["blocks"]:
            t = b["table"] if b["kind"] == "verdict" else b
            if t.get("id") == tid:
                return t
    raise AssertionError(f"no table {tid}")


def _text(cell) -> str:
    return cell["s"] if isinstance(cell, dict) and "s" in cell else cell


def test_certified_arm_report_is_about_the_arm(arm2):
    cert, content = arm2["cert"], arm2["content"]
    assert cert["verdict"] == "certified"
    ids = [s["id"] for s in content["sections"]]
    assert "paper" not in ids and "27 %" not in arm2["html"]
    assert not re.search(r"Table I\b|analogue|paper('|&#39;)s", arm2["html"]), "the paper is not named in this report"
    assert content["title"].endswith("2-link vertical arm")
    # every uncertain quantity, with nominal and range from the spec itself (not from the certificate's box)
    spec = load_spec(ARM2)
    unc = {r[0]: r for r in _table(content, "tab-unc")["rows"]}
    for i, link in enumerate(spec.arm.links):
        c = spec.uncertainty.mass[i]
        assert unc[f"m{i + 1}"][1] == num(link.mass, 6)
        assert unc[f"m{i + 1}"][3] == f"[{num(link.mass * (1 - c), 6)}, {num(link.mass * (1 + c), 6)}]"
        cf = spec.uncertainty.friction[i]
        assert unc[f"b{i + 1}"][3] == f"[{num(link.viscous * (1 - cf), 6)}, {num(link.viscous * (1 + cf), 6)}]"
        assert unc[f"f{i + 1}"][1] == num(link.coulomb, 6)
        assert unc[f"d{i + 1}(t)"][2] == f"|d{i + 1}| ≤ {num(spec.uncertainty.disturbance[i], 6)}"
    assert unc["q2"][3] == "[-π, π]"
    # n×n bounds: one row per entry and quantity, printing the certificate's sound upper bound
    rows = _table(content, "tab-bounds")["rows"]
    assert len(rows) == 4 * 2 * 2
    for r in rows:
        name = {"M⁻¹ = (Mo + δM)⁻¹": "M_inv", "|ΔG|·|Mo|": "abs_delta_G_abs_M_o", "ΔG·Mo": "delta_G_M_o"}.get(
            r[0], "delta_G")
        i, j = int(r[1][0]) - 1, int(r[1][1]) - 1
        assert r[2] == num(cert["bounds"][name]["upper"][i][j], 7)
    # the margin, not a frontier: exactly two parameters are not varied here (four are)
    assert 'id="fig-margin"' in arm2["html"] and 'id="fig-frontier"' not in arm2["html"]
    verdict = _table(content, "tab-verdict")["rows"]
    assert [r[3] for r in verdict] == [margin_text(cert["max_uncertainty"][r[0]]) for r in verdict]


def test_run_table_has_one_column_per_joint(arm3):
    sim = _table(arm3["content"], "tab-sim")
    n = 3
    assert [h for h in sim["header"] if h.startswith("Peak")] == [f"Peak |u{j + 1}|" for j in range(n)]
    by_name = {(r[0], r[1], r[2]): r for r in sim["rows"]}
    for run in arm3["metrics"]["runs"]:
        row = by_name[(run["trajectory"], run["controller"], run["case"])]
        assert row[8:8 + n] == [num(v) for v in run["peak_torque"]]
    cases = _table(arm3["content"], "tab-cases")
    nominal = next(r for r in cases["rows"] if r[0] == "nominal")
    assert nominal[cases["header"].index("m_payload")] == num(load_spec(ARM3).arm.payload.mass)


def test_undecided_report_says_so_with_what_is_known(arm3):
    cert, content, html = arm3["cert"], arm3["content"], arm3["html"]
    assert cert["verdict"] == "undecided"
    verdict = content["sections"][0]["blocks"][0]
    assert verdict["label"] == "Undecided" and 'class="verdict undecided"' in html
    assert "safe lower ends" in verdict["known"]
    # the margin of an undecided search is never printed as a plain number
    for f, e in cert["max_uncertainty"].items():
        assert e["above_status"] == "undecided"
        assert f"{f} ≥ {num(e['margin'], 3)} (undecided above)" in verdict["known"]
        assert f"<td>{num(e['margin'], 3)}</td>" not in html
    # "no" with loose upper bounds is not a refutation: not flagged as one
    for row in _table(content, "tab-verdict")["rows"]:
        for cell in row[1:3]:
            assert cell["c"] != "bad", row
    # no proposed run (no feasible gains), the baselines' runs are there and drawn
    ctls = {m["controller"] for m in arm3["sim"].run_meta()}
    assert "proposed" not in ctls and ctls == {"componentwise", "vector"}
    assert "the proposed controller did not run" in html
    # 3×3 bounds: the sound upper bounds as matrices
    rows = _table(content, "tab-bounds")["rows"]
    for r in rows:
        assert len(r[1]["m"]) == 3 and all(len(row) == 3 for row in r[1]["m"])
    m_inv = next(r for r in rows if r[0].startswith("M⁻¹"))
    assert m_inv[1]["m"] == [[num(v) for v in row] for row in cert["bounds"]["M_inv"]["upper"]]


def test_one_panel_per_joint_and_reference(arm3):
    n, refs = 3, len({m["trajectory"] for m in arm3["metrics"]["runs"]})
    for kind in ("error", "torque", "sliding", "gain"):
        svg = re.search(rf'<figure id="fig-{kind}".*?</figure>', arm3["html"], re.S).group(0)
        axes = set(re.findall(r'id="f-[a-z]+-axes_(\d+)"', svg))
        assert len(axes) == n * refs, (kind, sorted(axes))


def test_pdf_of_the_3_link_report(arm3):
    from pypdf import PdfReader

    flat = re.sub(r"\s+", " ", "\n".join(p.extract_text() for p in PdfReader(arm3["out"] / "report.pdf").pages))
    assert "Undecided" in flat and "What is known" in flat
    for run in arm3["metrics"]["runs"]:
        for value in (run["INE"], run["INU"], *run["peak_torque"]):
            assert num(value) in flat, (run["name"], num(value))


def test_per_joint_layout_is_checked(arm3, tmp_path):
    """A simulation of the wrong number of joints is refused with one line naming the file and the field."""
    import shutil

    sim = tmp_path / "sim"
    shutil.copytree(arm3["sim"].folder, sim)
    metrics = json.loads((sim / "metrics.json").read_text())
    metrics["runs"][0]["peak_torque"] = metrics["runs"][0]["peak_torque"][:2]
    (sim / "metrics.json").write_text(json.dumps(metrics))
    with pytest.raises(ReportInputError, match=r"runs\[0\]: peak_torque = .*expected 3 values"):
        load_sim(sim, arm3["cert"])
    metrics = json.loads((arm3["sim"].folder / "metrics.json").read_text())
    (sim / "metrics.json").write_text(json.dumps(metrics))
    name = metrics["runs"][1]["name"]
    with np.load(sim / f"{name}.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["u"] = arrays["u"][:, :2]
    np.savez(sim / f"{name}.npz", **arrays)
    with pytest.raises(ReportInputError, match=r"array u has shape \(\d+, 2\) \(expected \(\d+, 3\)\)"):
        load_sim(sim, arm3["cert"])


def test_cli_reports_a_chain_certificate(arm2, tmp_path):
    """`python -m reports ARM.toml --cert --sim` for an n-link spec: no paper-class gate any more."""
    cert_path = tmp_path / "certificate.json"
    write_certificate(cert_path, arm2["cert"])
    # the certificate was made with a reduced budget: its spec is the test copy, so pass no SPEC (--sim names it)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "reports", "--out", str(out), "--cert", str(cert_path),
                           "--sim", str(arm2["sim"].folder)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "2-link vertical arm" in html and 'id="fig-margin"' in html


@pytest.fixture(scope="module")
def browser():
    with chromium_page() as page:
        yield page


@pytest.mark.parametrize("which", ["arm2", "arm3"])
@pytest.mark.parametrize("width,height,mobile", [(1280, 900, False), (390, 844, True)], ids=["desktop", "phone"])
def test_html_in_chromium(request, browser, which, width, height, mobile):
    built = request.getfixturevalue(which)
    _open(browser, built["out"] / "report.html", width, height, mobile)
    figures = browser.js("""[...document.querySelectorAll('figure.report-figure')].map(f => {
        const s = f.querySelector('svg'); const r = s ? s.getBoundingClientRect() : {width: 0, height: 0};
        return [f.id, r.width, r.height, f.querySelector('figcaption').textContent]; })""")
    assert [f[0] for f in figures] == [f"fig-{n}" for n in ("margin", *SIM_FIGURES)]
    for name, w, h, caption in figures:
        assert w > 0.5 * min(width, 600) * (0.5 if name == "fig-margin" else 1) and h > 100, (name, w, h)
        assert re.match(r"Figure \d+\. ", caption), caption
    # a 3×3 matrix is laid out in 3 columns: the first row of the first matrix cell holds three numbers
    cols = browser.js("getComputedStyle(document.querySelector('.mat')).gridTemplateColumns.split(' ').length")
    assert cols == (3 if which == "arm3" else 2)
    assert browser.js("document.documentElement.scrollWidth") <= width + 1
    label = {"arm2": "Certified", "arm3": "Undecided"}[which]
    assert browser.js("document.querySelector('.verdict .big').textContent") == label
    _not_blank(browser.call("Page.captureScreenshot", format="png")["data"])
    assert _problems(browser) == []


def test_no_certificate_report_says_undecided_with_the_baselines(tmp_path):
    """A 4-link arm whose bounds are not finite within the budget has no certificate: the report says UNDECIDED
    with the engine's reason, describes the arm and its box, claims nothing, and shows the baselines' runs."""
    import dataclasses

    from reports.data import no_certificate
    from verify.bounds import BoundsError
    from verify.pipeline import certify_chain

    spec = load_spec("examples/nlink/arm4.toml")
    spec = dataclasses.replace(spec, bounds=dataclasses.replace(spec.bounds, max_boxes=20))
    with pytest.raises(BoundsError) as info:
        certify_chain(spec, with_max_uncertainty=False)
    doc = no_certificate(spec, f"certificate undecided: {info.value}")
    built = _build(tmp_path, doc)
    content, html = built["content"], built["html"]
    verdict = content["sections"][0]["blocks"][0]
    assert verdict["label"] == "Undecided" and "not bounded on every box" in verdict["reason"]
    assert "nothing is certified and nothing refuted" in verdict["known"] and "no certificate" in content["subtitle"]
    assert all(c["c"] == "undecided" for r in _table(content, "tab-verdict")["rows"] for c in r[1:3])
    # the arm's box: its 4 masses, 4 inertias and the payload (as verify.chain names them), and q2..q4
    unc = [r[0] for r in _table(content, "tab-unc")["rows"]]
    assert unc == ["m1", "m2", "m3", "m4", "I1", "I2", "I3", "I4", "m_payload", "q2", "q3", "q4"]
    assert "No sound bound" in html and 'id="fig-margin"' not in html and "tab-bounds" not in html
    assert {m["controller"] for m in built["sim"].run_meta()} == {"componentwise", "vector"}
    assert len([h for h in _table(content, "tab-sim")["header"] if h.startswith("Peak")]) == 4
    prov = dict((r[0], _text(r[1])) for r in _table(content, "tab-prov")["rows"])
    assert prov["certificate"].startswith("none") and "certificate sha256" not in prov


def test_references_outside_the_q_ranges_are_flagged(arm3):
    """The fixture's second reference leaves the narrow q ranges: the report lists by how much (cross-checked on
    the reference's own samples) and its runs are marked outside the certified box."""
    rows = _table(arm3["content"], "tab-excursions")["rows"]
    (lo2, hi2), (lo3, hi3) = ARM3_Q
    for traj in {m["trajectory"] for m in arm3["metrics"]["runs"]}:
        run = next(m for m in arm3["metrics"]["runs"] if m["trajectory"] == traj)
        r = arm3["sim"].runs[run["name"]]["r"]
        worst = [max(float(np.max(r[:, k] - hi)), float(np.max(lo - r[:, k]))) for k, (lo, hi) in
                 ((1, (lo2, hi2)), (2, (lo3, hi3)))]
        listed = {row[1]: row for row in rows if row[0] == traj}
        for k, w in zip(("q2", "q3"), worst, strict=True):
            assert (k in listed) == (w > 0), (traj, k, w)
            if w > 0:
                assert listed[k][5] == num(w, 3)
        box = {row[3] for row in _table(arm3["content"], "tab-sim")["rows"] if row[0] == traj}
        assert box == {box_label(run)} and box_label(run).startswith("yes" if max(worst) <= 0 else "no ("), box


def test_cli_without_a_certificate_reports_undecided_with_the_baselines(tmp_path):
    """`python -m reports ARM.toml` for a 4-link arm whose bounds are not finite within the budget: exit 0, a report
    that says UNDECIDED with the engine's reason and the baselines' runs, and no certificate.json."""
    spec = tmp_path / "arm4.toml"
    text = (ROOT / "examples/nlink/arm4.toml").read_text()
    assert "max_boxes = 4000" in text
    spec.write_text(text.replace("max_boxes = 4000", "max_boxes = 20"))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "reports", str(spec), "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "certificate undecided, none written" in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "certificate.json").exists()
    metrics = json.loads((out / "sim" / "metrics.json").read_text())
    assert metrics["n_joints"] == 4 and {m["controller"] for m in metrics["runs"]} == {"componentwise", "vector"}
    html = (out / "report.html").read_text(encoding="utf-8")
    assert 'class="verdict undecided"' in html and "not bounded on every box within max_boxes = 20" in html
    assert "no certificate" in html
    for run in metrics["runs"]:
        assert all(num(v) in html for v in (run["INE"], run["INU"], *run["peak_torque"])), run["name"]
