"""python -m verify.bounds [SPEC] [--out DIR] [--check]: the certificate of a design.

Computes sound worst-case bounds over the uncertainty box, xi of the three formulations with their convex
certificates, the maximal allowable uncertainty and the verdict; prints them as tables, or only the verdict line
with --check (a CI gate). With --out DIR it writes DIR/certificate.json (atomically).

Exit codes: 0 certified, 1 not certified or undecided, 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from rich.console import Console
from rich.table import Table

from .args import OneLineParser, command_name, writable_dir
from .certificate import frontier_text, maximum_text, write_certificate
from .spec import SpecError, load_spec

__all__ = ["main", "summary"]

EXIT = {"certified": 0, "not_certified": 1, "undecided": 1}


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=command_name("verify.bounds", "smc-bounds"), description=__doc__)
    p.add_argument("spec", nargs="?", help="design spec (TOML); default: the paper's design")
    p.add_argument("--out", metavar="DIR", type=writable_dir,
                   help="write DIR/certificate.json (checked writable before anything is computed)")
    p.add_argument("--check", action="store_true", help="print only the verdict line (a CI gate)")
    p.add_argument("--no-max-uncertainty", action="store_true",
                   help="skip the maximal-uncertainty search (faster)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    return p


# Printed under each table, so that every status word is explained where it is shown (the README repeats them).
BOUNDS_LEGEND = ("status: closed = refined until upper ≤ lower·(1 + rel_tol) (or, for a sup ≈ 0, within abs_tol of "
                 "the matrix's largest entry); budget = bounds.max_boxes ran out first: upper is still sound, the gap "
                 "is as shown; zero = the entry is identically zero on the box, proved by exact cancellation.")
XI_LEGEND = ("M-matrix / PD / τI − B: True = certified (exact re-check of the LP/SDP answer), False = refuted exactly, "
             "None = undecided (no clean solver answer; never counted as certified).")
MAXUNC_LEGEND = ("uniform c: largest certified c1 = c2 = c (bisection); paper's incremental algorithm: the last c of "
                 "its 0.01 steps whose symmetric part was PD; frontier points: certified (c1, c2) corners found, one "
                 "per ray of the search (max_uncertainty.<formulation>.frontier in the certificate).")


def _fmt_point(w) -> str:
    return f"({w[0]:+.4g} kg, {w[1]:+.4g} kg, {w[2]:.4f} rad)"


def _fmt_chain_point(w, doc: dict) -> str:
    """A witness (q2..qn, δπ) of the n-link engine: angles in rad, then the non-zero parameter offsets."""
    nq = len(doc["box"]["q"])
    names = doc["box"]["parameters"]["names"]
    q = ", ".join(f"{v:.4f}" for v in w[:nq])
    dp = ", ".join(f"δ{k} {v:+.3g}" for k, v in zip(names, w[nq:], strict=True) if v != 0)
    return f"q = ({q}); {dp or 'nominal'}"


def verdict_line(doc: dict) -> str:
    """The one line a CI gate prints."""
    c = ", ".join(f"{v:g}" for v in doc["spec"]["uncertainty"]["mass"])
    return f"{doc['verdict'].upper()}: c = ({c}); {doc['verdict_reason']}"


def summary(doc: dict, console: Console) -> None:
    """Print the bounds, ξ and maximal-uncertainty tables and the verdict."""
    chain = doc.get("model") == "chain"
    t = Table(title="Worst case over the box: sup of |entry| (upper sound, lower attained at the witness)")
    witness = "witness (q2..qn; δ parameters)" if chain else "witness (δm1, δm2, q2)"
    for col in ("quantity", "entry", "upper", "lower", "gap", witness, "status"):
        t.add_column(col)
    point = (lambda w: _fmt_chain_point(w, doc)) if chain else _fmt_point
    for name, b in doc["bounds"].items():
        if name == "delta_G_norm2":
            t.add_row(name, "", f"{b['upper']:.7g}", f"{b['lower']:.7g}", f"{b['gap']:.1e}",
                      _fmt_point(b["witness"]), b["status"])
            continue
        n = len(b["upper"])
        for i in range(n):
            for j in range(n):
                t.add_row(name if i == j == 0 else "", f"{i + 1}{j + 1}", f"{b['upper'][i][j]:.7g}",
                          f"{b['lower'][i][j]:.7g}", f"{b['gap'][i][j]:.1e}", point(b["witness"][i][j]),
                          b["status"][i][j])
    console.print(t)
    console.print(BOUNDS_LEGEND, markup=False, highlight=False)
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
    console.print(XI_LEGEND, markup=False, highlight=False)
    if "max_uncertainty" in doc and chain:
        m = Table(title="Robust margin: largest scale of the whole parameter box that stays certified")
        for col in ("formulation", "margin", "next scale probed", "there"):
            m.add_column(col)
        for f, e in doc["max_uncertainty"].items():
            m.add_row(f, "-" if e["margin"] is None else f"{e['margin']:.4g}",
                      "-" if e["above"] is None else f"{e['above']:.4g}", e["above_status"])
        console.print(m)
    elif "max_uncertainty" in doc:
        m = Table(title="Maximal allowable uncertainty (c1 = c2 = c)")
        for col in ("formulation", "uniform c (τ = 1)", f"uniform c (τ = {doc['gains']['tau']:.4f})",
                    "paper's incremental algorithm", "frontier points"):
            m.add_column(col)
        for f, e in doc["max_uncertainty"].items():
            m.add_row(f, *(maximum_text(e, k) for k in ("uniform", "uniform_tau", "incremental")),
                      frontier_text(e))
        console.print(m)
        console.print(MAXUNC_LEGEND, markup=False, highlight=False)
    style = {"certified": "bold green", "not_certified": "bold red", "undecided": "bold yellow"}[doc["verdict"]]
    console.print(verdict_line(doc), style=style, highlight=False, soft_wrap=True)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True)
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out

    from .bounds import BoundsError
    from .pipeline import RefutedWithoutCertificate, certify  # heavy imports after the input is known to be good

    show = not args.quiet and err.is_terminal
    try:
        if show:
            with err.status("certifying") as status:
                doc = certify(spec, with_max_uncertainty=not args.no_max_uncertainty,
                              progress=lambda msg: status.update(msg))
        else:
            doc = certify(spec, with_max_uncertainty=not args.no_max_uncertainty)
    except RefutedWithoutCertificate as exc:  # refuted at real points, but no certificate to write
        print(f"NOT CERTIFIED: {exc}")
        return EXIT["not_certified"]
    except BoundsError as exc:  # nothing sound to write: say so, write nothing
        print(f"UNDECIDED: {exc}")
        return EXIT["undecided"]
    if out is not None:
        write_certificate(out / "certificate.json", doc)
    if args.check:
        print(verdict_line(doc))
    else:
        summary(doc, Console(soft_wrap=False, width=max(Console().width, 140)))
        if out is not None:
            print(f"wrote {out / 'certificate.json'}")
    return EXIT[doc["verdict"]]
