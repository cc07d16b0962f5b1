"""The PDF report: typst (from PyPI, with its own compiler and fonts) lays out the same content as the HTML."""

from __future__ import annotations

import json
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any

import typst

__all__ = ["render_pdf"]


def render_pdf(content: dict[str, Any], figures: dict[str, str]) -> bytes:
    """A4 PDF of ``content`` (see :func:`reports.content.build_content`) with ``figures`` (SVG text by name)."""
    template = resources.files("reports").joinpath("templates/report.typ").read_text(encoding="utf-8")
    with tempfile.TemporaryDirectory(prefix="report-typ-") as tmp:
        root = Path(tmp)
        (root / "fig").mkdir()
        for name, svg in figures.items():
            (root / "fig" / f"{name}.svg").write_text(svg, encoding="utf-8")
        (root / "data.json").write_text(json.dumps(content, ensure_ascii=False), encoding="utf-8")
        (root / "report.typ").write_text(template, encoding="utf-8")
        # System fonts are ignored so the PDF is the same on every machine.
        return typst.compile(str(root / "report.typ"), root=str(root), format="pdf", ignore_system_fonts=True)
