"""``python -m verify.bounds [SPEC] [--out DIR] [--check]``: the certificate of a design.

Exit codes: 0 certified, 1 not certified or undecided, 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from .certificate import write_certificate
from .spec import SpecError, load_spec, require_paper_class

__all__ = ["OneLineParser", "main", "summary"]

EXIT = {"certified": 0, "not_certified": 1, "undecided": 1}


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit code 2 (no usage block)."""

    def error(self, message: str) -> None:
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m verify.bounds", description=__doc__.splitlines()[0])
    p.add_argument("spec", nargs="?", help="design spec (TOML); default: the paper's design")
    p.add_argument("--out", metavar="DIR", help="write DIR/certificate.json")
    p.add_argument("--check", action="store_true", help="print only the verdict line (a CI gate)")
    p.add_argument("--no-max-uncertainty", action="store_true",
                   help="skip the maximal-uncertainty search (faster)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    return p


def _fmt_point(w) -> str:
    return f"({w[0]:+.4g} kg, {w[1]:+.4g} kg, {w[2]:.4f} rad)"


def verdict_line(doc: dict) -> str:
    """The one line a CI gate prints."""
    c1, c2 = doc["spec"]["uncertainty"]["mass"]
    return f"{doc['verdict'].upper()}: c = ({c1:g}, {c2:g}); {doc['verdict_reason']}"


def summary(doc: dict, console: Console) -> None:
    """Print the bounds, ξ and maximal-uncertainty tables and the verdict."""
    t = Table(title="Worst case over the box: sup of |entry| (upper sound, lower attained at the witness)")
    for col in ("quantity", "entry", "upper", "lower", "gap", "witness (δm1, δm2, q2)", "status"):
        t.add_column(col)
    for name, b in doc["bounds"].items():
        if name == "delta_G_norm2":
            t.add_row(name, "", f"{b['upper']:.7g}", f"{b['lower']:.7g}", f"{b['gap']:.1e}",
                      _fmt_point(b["witness"]), b["status"])
            continue
        for i in range(2):
            for j in range(2):
                t.add_row(name if i == j == 0 else "", f"{i + 1}{j + 1}", f"{b['upper'][i][j]:.7g}",
                          f"{b['lower'][i][j]:.7g}", f"{b['gap'][i][j]:.1e}", _fmt_point(b["witness"][i][j]),
                          b["status"][i][j])
    console.print(t)
    x = Table(title="ξ = I − B: K ≥ ξ⁻¹|φ̂| feasible iff ξ is a nonsingular M-matrix (paper: Remark 2 asks PD)")
    tau = f"τI − B M-matrix, τ = {doc['gains']['tau']:.4f}"
    for col in ("formulation", "ξ", "M-matrix", "x (certificate)", "sym. part PD (margin)", tau):
        x.add_column(col)
    for f, e in doc["xi"].items():
        m = e["m_matrix"]
        x.add_row(f, np.array2string(np.array(e["matrix"]), precision=4), str(m["holds"]),
                  "" if m["x"] is None else np.array2string(np.array(m["x"]), precision=4),
                  f"{e['symmetric_pd']['holds']} ({e['symmetric_pd']['margin']:.4g})"
                  if e["symmetric_pd"]["margin"] is not None else str(e["symmetric_pd"]["holds"]),
                  str(e["tau"]["m_matrix"]["holds"]))
    console.print(x)
    if "max_uncertainty" in doc:
        m = Table(title="Maximal allowable uncertainty (c1 = c2 = c)")
        for col in ("formulation", "uniform c (τ = 1)", f"uniform c (τ = {doc['gains']['tau']:.4f})",
                    "paper's incremental algorithm", "frontier points"):
            m.add_column(col)
        for f, e in doc["max_uncertainty"].items():
            m.add_row(f, f"{e['uniform']:.4f}", f"{e['uniform_tau']:.4f}", f"{e['incremental']:.4f}",
                      str(len(e["frontier"])))
        console.print(m)
    style = {"certified": "bold green", "not_certified": "bold red", "undecided": "bold yellow"}[doc["verdict"]]
    console.print(verdict_line(doc), style=style, highlight=False, soft_wrap=True)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True)
    try:
        spec = require_paper_class(load_spec(args.spec))
    except SpecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        print(f"error: --out {out}: exists and is not a directory", file=sys.stderr)
        return 2

    from .bounds import BoundsError
    from .pipeline import certify  # heavy imports after the input is known to be good

    show = not args.quiet and err.is_terminal
    try:
        if show:
            with err.status("certifying") as status:
                doc = certify(spec, with_max_uncertainty=not args.no_max_uncertainty,
                              progress=lambda msg: status.update(msg))
        else:
            doc = certify(spec, with_max_uncertainty=not args.no_max_uncertainty)
    except BoundsError as exc:  # nothing sound to write: say so, write nothing
        print(f"UNDECIDED: {exc}")
        return 1
    if out is not None:
        write_certificate(out / "certificate.json", doc)
    if args.check:
        print(verdict_line(doc))
    else:
        summary(doc, Console(soft_wrap=False, width=max(Console().width, 140)))
        if out is not None:
            print(f"wrote {out / 'certificate.json'}")
    return EXIT[doc["verdict"]]
