"""The report: built by the CLI from a real certificate (tests/certdoc.py) and a synthetic simulation
(tests/report_fixture.py), opened in headless Chromium over the DevTools protocol, and its PDF read back with
pypdf."""

from __future__ import annotations

import base64
import contextlib
import copy
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import certdoc
import pytest
from report_fixture import fixture_certificate, fixture_sim

from reports import load_sim, render_report
from reports.content import VERDICT_LABEL
from reports.fmt import num
from reports.paper import paper_claims
from verify.certificate import seal

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-extensions", "--remote-debugging-port=0", "--remote-allow-origins=*"]
SIM_FIGURES = ("path", "error", "torque", "sliding", "gain")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reports", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


# every test here builds on a real certificate (about 20 s to compute): `reports --cert` runs verify.check
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The report of a real certificate (coarse maxima) and the synthetic simulation, made by the command line
    as a user would."""
    base = tmp_path_factory.mktemp("report")
    cert = certdoc.document_with_maxima()
    certdoc.write(cert, base / "certificate.json")
    metrics = fixture_sim(base / "sim", cert)
    out = base / "out"
    proc = _cli("--out", str(out), "--cert", str(base / "certificate.json"), "--sim", str(base / "sim"))
    assert proc.returncode == 0, proc.stderr
    return {"base": base, "out": out, "cert": cert, "metrics": metrics}


# --- headless Chromium over the DevTools protocol -------------------------------------------------------------
class _Page:
    """One Chromium page over CDP: send commands, keep every event."""

    def __init__(self, ws):
        self.ws, self.next_id, self.events = ws, 0, []

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self.next_id:
                assert "error" not in msg, (method, msg["error"])
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = 20.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for e in self.events:
                if e.get("method") == method:
                    return e
            self.ws.settimeout(max(0.1, end - time.monotonic()))
            self.events.append(json.loads(self.ws.recv()))
        raise AssertionError(f"no {method} within {timeout} s")

    def js(self, expr: str):
        res = self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        assert "exceptionDetails" not in res, res
        return res["result"]["value"]


@pytest.fixture(scope="module")
def browser():
    with chromium_page() as page:
        yield page


@contextlib.contextmanager
def chromium_page():
    """A fresh headless Chromium (own profile, no network services) and one page of it."""
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail("chromium is not installed: the report is checked in a real browser "
                    "(Debian: apt-get install -y chromium)")
    import websocket  # the `websocket-client` package

    profile = tempfile.mkdtemp(prefix="chromium-profile-")
    proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        end = time.monotonic() + 30
        while not port_file.exists() or not port_file.read_text().strip():
            assert proc.poll() is None, "chromium exited at start"
            assert time.monotonic() < end, "chromium did not open its DevTools port within 30 s"
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as fh:
            targets = json.load(fh)
        url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        ws = websocket.create_connection(url, timeout=20, suppress_origin=True)
        yield _Page(ws)
        ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(profile, ignore_errors=True)


def _open(page: _Page, path: Path, width: int, height: int, mobile: bool) -> None:
    page.events.clear()
    for domain in ("Page", "Runtime", "Log", "Network"):
        page.call(f"{domain}.enable")
    page.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
              mobile=mobile)
    page.call("Page.navigate", url=path.as_uri())
    page.wait_event("Page.loadEventFired")


def _problems(page: _Page) -> list[str]:
    """Console errors, uncaught exceptions, log errors and any request that is not the file itself."""
    bad = []
    for e in page.events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
            bad.append(f"console {p['type']}: {p.get('args')}")
        elif m == "Runtime.exceptionThrown":
            bad.append(f"exception: {p.get('exceptionDetails', {}).get('text')}")
        elif m == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
            bad.append(f"log {p['entry']['level']}: {p['entry'].get('text')}")
        elif m == "Network.requestWillBeSent" and p["request"]["url"] != p.get("documentURL"):
            bad.append(f"network request: {p['request']['url']}")
    return bad


def _not_blank(png_b64: str) -> None:
    from PIL import Image, ImageStat

    img = Image.open(io.BytesIO(base64.b64decode(png_b64))).convert("L")
    stat = ImageStat.Stat(img)
    assert stat.stddev[0] > 10, f"screenshot looks blank (grey-level stddev {stat.stddev[0]:.1f})"
    dark = sum(img.histogram()[:128]) / (img.width * img.height)
    assert dark > 0.005, f"screenshot has almost no ink ({dark:.4f} of pixels dark)"


@pytest.mark.parametrize("width,height,mobile", [(1280, 900, False), (390, 844, True)], ids=["desktop", "phone"])
def test_html_in_chromium(built, browser, width, height, mobile):
    _open(browser, built["out"] / "report.html", width, height, mobile)
    figures = browser.js("""[...document.querySelectorAll('figure.report-figure')].map(f => {
        const s = f.querySelector('svg'); const r = s ? s.getBoundingClientRect() : {width: 0, height: 0};
        return [f.id, r.width, r.height, f.querySelector('figcaption').textContent]; })""")
    names = [f[0] for f in figures]
    assert names == [f"fig-{n}" for n in ("frontier", *SIM_FIGURES)]
    for name, w, h, caption in figures:
        assert w > 0.5 * min(width, 600) * (0.5 if name == "fig-frontier" else 1) and h > 100, (name, w, h)
        assert re.match(r"Figure \d+\. ", caption), caption
    # Readable on a phone: nothing wider than the screen except inside the scrollable table wrappers.
    assert browser.js("document.documentElement.scrollWidth") <= width + 1
    assert browser.js("document.querySelector('.verdict .big').textContent") == "Certified"
    shot = browser.call("Page.captureScreenshot", format="png")["data"]
    _not_blank(shot)
    assert _problems(browser) == []  # last, so that late console messages are caught too


def test_html_self_contained(built):
    html = (built["out"] / "report.html").read_text(encoding="utf-8")
    assert "<script" not in html.lower()
    # Namespace URIs (xmlns) are names, not requests; nothing else may point outside the file.
    refs = re.findall(r'(?:src|href)\s*=\s*"([^"#][^"]*)"', html) + re.findall(r"url\(\s*['\"]?([^#'\")]+)", html)
    assert refs == []
    assert "Content-Security-Policy" in html and "default-src 'none'" in html
    for run in built["metrics"]["runs"]:
        assert num(run["INE"]) in html and num(run["INU"]) in html, run["name"]
    assert oct(os.stat(built["out"] / "report.html").st_mode & 0o044) != "0o0"


def test_pdf_holds_verdict_and_metrics(built):
    from pypdf import PdfReader

    reader = PdfReader(built["out"] / "report.pdf")
    page = reader.pages[0]
    assert abs(float(page.mediabox.width) - 595.28) < 1 and abs(float(page.mediabox.height) - 841.89) < 1  # A4
    text = "\n".join(p.extract_text() for p in reader.pages)
    flat = re.sub(r"\s+", " ", text)
    assert VERDICT_LABEL[built["cert"]["verdict"]] in flat
    assert built["cert"]["verdict_reason"] in flat
    for run in built["metrics"]["runs"]:
        for value in (run["INE"], run["INU"], *run["peak_torque"]):
            assert num(value) in flat, (run["name"], num(value))
    for label in ("Table 1", "Table 8", "Figure 1", "Figure 6"):
        assert label in flat
    assert built["cert"]["sha256"] in flat


def test_deterministic_and_verdict_follows_certificate(built, tmp_path):
    sim = load_sim(built["base"] / "sim", built["cert"])
    html1, pdf1 = render_report(built["cert"], sim, "cmd")
    html2, pdf2 = render_report(built["cert"], sim, "cmd")
    assert html1 == html2 and pdf1 == pdf2
    cert = fixture_certificate("not_certified")
    html3, _ = render_report(cert, None, "cmd")
    assert 'class="verdict not_certified"' in html3 and "Not certified" in html3
    assert 'id="fig-path"' not in html3 and "none: not certified, so the proposed controller is not run" in html3


def _finding(rows, item_prefix):
    return [r[3] for r in rows if r[0].startswith(item_prefix)]


def test_claims_are_computed_from_the_data(built):
    """Change the data and the finding changes: the Table III and Table I verdicts are not typed in."""
    sim = load_sim(built["base"] / "sim", built["cert"])
    rows = paper_claims(built["cert"], sim)
    inu = _finding(rows, "Table III (circle): INU")[0]
    proposed = [m for m in sim.run_meta() if m["controller"] == "proposed" and m["mass_scale"] == 0
                and m["trajectory"] == "circle"][0]
    lowest = all(proposed["INU"] < m["INU"] for m in sim.run_meta()
                 if m["mass_scale"] == 0 and m["trajectory"] == "circle" and m is not proposed)
    assert (inu["c"] == "ok") == lowest
    proposed["INU"] = 1e9
    flipped = _finding(paper_claims(built["cert"], sim), "Table III (circle): INU")[0]
    assert flipped["c"] == "bad" and flipped["s"] == "does not hold"
    # The erratum rows come from the Lagrangian model, and say the paper's n1 and δM12 are wrong.
    assert _finding(rows, "Eq (4): n1")[0]["c"] == "bad"
    assert _finding(rows, "Eq (11)")[0]["c"] == "bad"
    assert _finding(rows, "Eq (3)-(4): M(q)")[0]["c"] == "ok"
    # Table I: the procedure's maximiser of ‖ΔG‖₂ is not where the printed ΔG is met (README); put the printed
    # values in its place and the finding turns, move them by 1e-3 and it turns back.
    cert = copy.deepcopy(built["cert"])
    assert _finding(paper_claims(cert, None), "Table I: ΔG")[0]["c"] == "bad"
    cert["paper_procedure"]["delta_G"] = copy.deepcopy(cert["paper_procedure"]["table1"]["delta_G"])
    assert _finding(paper_claims(seal(cert), None), "Table I: ΔG")[0]["c"] == "ok"
    cert["paper_procedure"]["delta_G"][1][1] += 1e-3
    assert _finding(paper_claims(seal(cert), None), "Table I: ΔG")[0]["c"] == "bad"


@pytest.mark.parametrize("case", ["tampered-cert", "sim-of-other-cert", "bad-spec", "out-is-file"])
def test_bad_input_one_line_exit_2_nothing_written(built, tmp_path, case):
    cert_path, sim_dir, out = built["base"] / "certificate.json", built["base"] / "sim", tmp_path / "out"
    args = ["--out", str(out), "--cert", str(cert_path), "--sim", str(sim_dir)]
    if case == "tampered-cert":
        cert = json.loads(cert_path.read_text())
        cert["verdict"] = "not_certified"
        bad = tmp_path / "cert.json"
        bad.write_text(json.dumps(cert))
        args[3] = str(bad)
    elif case == "sim-of-other-cert":
        other = tmp_path / "sim"
        shutil.copytree(sim_dir, other)
        metrics = json.loads((other / "metrics.json").read_text())
        metrics["certificate_sha256"] = "0" * 64
        (other / "metrics.json").write_text(json.dumps(metrics))
        args[5] = str(other)
    elif case == "bad-spec":
        spec = tmp_path / "arm.toml"
        spec.write_text("[arm]\nlengths = [1.0, -1.0]\nmasses = [10.0, 1.0]\n")
        args = [str(spec), *args]
    else:
        out.write_text("x")
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in proc.stderr, proc.stderr
    assert not out.is_dir()
