"""The HTML report: one self-contained file (inline SVG and CSS, no script, no network)."""

from __future__ import annotations

from typing import Any

import jinja2

from reports.figures import inline_svg

__all__ = ["render_html"]

_ENV = jinja2.Environment(loader=jinja2.PackageLoader("reports", "templates"), autoescape=True,
                          undefined=jinja2.StrictUndefined, trim_blocks=False, lstrip_blocks=False)


def render_html(content: dict[str, Any], figures: dict[str, str]) -> str:
    """Lay out ``content`` (see :func:`reports.content.build_content`) with ``figures`` (SVG text by name)."""
    captions = {b["name"]: b["caption"] for s in content["sections"] for b in s["blocks"] if b["kind"] == "figure"}
    svgs = {name: inline_svg(svg, f"f-{name}", captions.get(name, name)) for name, svg in figures.items()}
    return _ENV.get_template("report.html.j2").render(doc=content, svgs=svgs)
