"""Reports: the certificate and the simulation as one self-contained HTML page and an A4 PDF.

Public API: :func:`render_report` (certificate + simulation -> HTML text and PDF bytes) and
:func:`write_report` (both files, atomically); :mod:`reports.__main__` is the command line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from reports.content import build_content, number_blocks
from reports.data import ReportInputError, SimData, load_certificate_file, load_sim
from reports.figures import draw_all
from reports.html import render_html
from reports.pdf import render_pdf
from verify.certificate import software_versions, write_atomic

__all__ = ["ReportInputError", "SimData", "load_certificate_file", "load_sim", "render_report", "write_report",
           "report_versions"]


def report_versions() -> dict[str, str]:
    """Versions of the packages that lay out the report."""
    return software_versions(("matplotlib", "jinja2", "typst"))


def render_report(cert: dict[str, Any], sim: SimData | None, command: str,
                  campaign: dict[str, Any] | None = None) -> tuple[str, bytes]:
    """The HTML text and the PDF bytes of one report; ``command`` is the command line that reproduces it.

    ``campaign`` (:func:`reports.campaign.load_campaign`) adds the campaign section after the simulation.
    """
    figures = draw_all(cert, sim)
    content = build_content(cert, sim, command, report_versions())
    if campaign is not None:
        from reports.campaign import campaign_figures, campaign_section

        figures.update(campaign_figures(campaign))
        ids = [s["id"] for s in content["sections"]]
        at = ids.index("simulation") + 1 if "simulation" in ids else len(ids)
        content["sections"].insert(at, campaign_section(campaign, sim))
    content = number_blocks(content, set(figures))
    return render_html(content, figures), render_pdf(content, figures)


def write_report(out: str | Path, html: str, pdf: bytes) -> tuple[Path, Path]:
    """Write ``out/report.html`` and ``out/report.pdf``, each atomically (temporary file, then rename)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "report.html", html)
    write_atomic(out / "report.pdf", pdf)
    return out / "report.html", out / "report.pdf"
