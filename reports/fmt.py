"""Number and cell formatting shared by every section, so the HTML and the PDF print the same strings.

A table cell is a string, or ``{"m": [[a, b], [c, d]]}`` for a matrix (any size), or ``{"s": text, "c": css
class}`` for a flagged string (the class marks findings: ``ok``, ``bad``, ``undecided``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["num", "sci", "pct", "mat", "vec", "flag", "table", "para", "angle"]


def num(x: float | None, sig: int = 4) -> str:
    """``x`` to ``sig`` significant digits, without exponent for ordinary magnitudes."""
    if x is None:
        return "-"
    x = float(x)
    if x == 0:
        return "0"
    if not math.isfinite(x):
        return str(x)
    mag = math.floor(math.log10(abs(x)))
    if mag < -4 or mag >= 7:
        return f"{x:.{sig - 1}e}"
    return f"{x:.{max(sig - 1 - mag, 0)}f}"


def sci(x: float | None, sig: int = 2) -> str:
    """``x`` in exponent form (for gaps and small differences)."""
    return "-" if x is None else f"{float(x):.{sig - 1}e}"


def pct(c: float | None, digits: int = 2) -> str:
    """A fraction as a percentage: 0.2731 -> "27.31 %"."""
    return "-" if c is None else f"{100 * float(c):.{digits}f} %"


def angle(x: float) -> str:
    """An angle in rad, with π fractions named where exact to 1e-12."""
    for k, name in ((0, "0"), (0.5, "π/2"), (1, "π"), (-0.5, "-π/2"), (-1, "-π"), (2, "2π")):
        if abs(x - k * math.pi) < 1e-12:
            return name
    return num(x, 5)


def mat(m: Any, sig: int = 4, n: int = 2) -> dict[str, Any]:
    """A matrix cell (any size); ``None`` is an n×n matrix of dashes (nothing to show)."""
    if m is None:
        return {"m": [["-"] * n for _ in range(n)]}
    return {"m": [[num(v, sig) for v in row] for row in m]}


def vec(v: Any, sig: int = 4) -> str:
    """A point such as a witness (δm1, δm2, q2)."""
    if v is None:
        return "-"
    return "(" + ", ".join(num(x, sig) for x in v) + ")"


def flag(text: str, ok: bool | None) -> dict[str, str]:
    """A finding: ``ok`` True (agrees/holds), False (differs/fails), None (not decided)."""
    ok = None if ok is None else bool(ok)  # numpy booleans are not `True`
    return {"s": text, "c": "ok" if ok is True else "bad" if ok is False else "undecided"}


def table(tid: str, caption: str, header: list[str], rows: list[list[Any]], note: str = "",
          widths: list[int] | None = None) -> dict[str, Any]:
    """A numbered table block; ``widths`` are relative column widths for text-heavy tables (default: auto)."""
    return {"kind": "table", "id": tid, "caption": caption, "header": header, "rows": rows, "note": note,
            "widths": widths}


def para(text: str) -> dict[str, str]:
    """A paragraph block (plain text)."""
    return {"kind": "p", "text": text}
