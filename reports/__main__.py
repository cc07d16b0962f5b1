"""``python -m reports [SPEC] --out DIR [--cert FILE] [--sim DIR]``: the HTML and PDF report of a design.

What is not given is computed: the certificate with ``verify.certify`` (written to DIR/certificate.json), the
simulation with the sim package (written to DIR/sim/). Writes DIR/report.html and DIR/report.pdf atomically.
Exit codes: 0 written, 1 a computation failed, 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from rich.console import Console

from reports.content import has_gains
from reports.data import ReportInputError, load_certificate_file, load_sim
from verify.cli import OneLineParser
from verify.spec import SpecError, load_spec, require_paper_class, spec_sha256


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m reports", description=__doc__.splitlines()[0])
    p.add_argument("spec", nargs="?", help="design spec (TOML); default: the paper's design")
    p.add_argument("--out", metavar="DIR", required=True, help="write DIR/report.html and DIR/report.pdf")
    p.add_argument("--cert", metavar="FILE", help="reuse this certificate.json instead of computing it")
    p.add_argument("--sim", metavar="DIR", help="reuse this simulation folder (metrics.json, <run>.npz)")
    return p


def _command(args: argparse.Namespace) -> str:
    parts = ["python", "-m", "reports"] + ([args.spec] if args.spec else []) + ["--out", args.out]
    for flag, value in (("--cert", args.cert), ("--sim", args.sim)):
        if value:
            parts += [flag, value]
    return shlex.join(parts)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True, highlight=False)
    out = Path(args.out)
    start = time.perf_counter()
    try:
        if out.exists() and not out.is_dir():
            raise ReportInputError(f"--out {out}: exists and is not a directory")
        spec = require_paper_class(load_spec(args.spec))
        cert = load_certificate_file(args.cert) if args.cert else None
        if cert is not None and cert["spec_sha256"] != spec_sha256(spec):
            if args.spec:
                raise ReportInputError(f"--cert {args.cert}: made for spec {cert['spec_sha256'][:12]}, not for "
                                       f"{args.spec} ({spec_sha256(spec)[:12]})")
            if not args.sim:
                raise ReportInputError(f"--cert {args.cert}: made for another spec than the default; pass that "
                                       "SPEC (or --sim) to simulate it")
        sim = load_sim(args.sim, cert) if args.sim else None
    except (SpecError, ReportInputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    from reports import render_report, write_report  # heavy imports once the input is known to be good
    from verify.certificate import write_certificate

    if cert is None:
        from verify import certify

        with err.status("certificate: starting") as status:
            cert = certify(spec, progress=lambda msg: status.update(f"certificate: {msg}"))
        write_certificate(out / "certificate.json", cert)
        err.print(f"wrote {out / 'certificate.json'} ({time.perf_counter() - start:.1f} s)")
        if sim is not None:
            try:
                sim = load_sim(args.sim, cert)
            except ReportInputError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
    if sim is None and not has_gains(cert):
        err.print(f"simulation skipped: no feasible gains ({cert['verdict']})")
    elif sim is None:
        code = _simulate(spec, cert, out / "sim", err)
        if code:
            return code
        sim = load_sim(out / "sim", cert)
    t0 = time.perf_counter()
    with err.status("report: drawing figures, laying out HTML and PDF"):
        html, pdf = render_report(cert, sim, _command(args))
        paths = write_report(out, html, pdf)
    for p in paths:
        err.print(f"wrote {p}")
    err.print(f"report in {time.perf_counter() - t0:.1f} s (total {time.perf_counter() - start:.1f} s); "
              f"verdict: {cert['verdict']}")
    return 0


def _simulate(spec, cert, folder: Path, err: Console) -> int:
    """Run the sweep into ``folder``: 0, or the exit code of a failure (already reported)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sim import SimError, prepare, run_sweep, write_outputs

    try:
        setup = prepare(spec, cert)
    except SimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = len(spec.trajectory) * len(spec.simulation.controllers) * len(spec.simulation.mass_scale)
    try:
        with Progress(TextColumn("simulation: {task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=err, transient=True) as progress:
            task = progress.add_task("starting", total=runs)
            sweep = run_sweep(setup, on_run=lambda name: progress.update(task, advance=1, description=name))
        write_outputs(sweep, folder)
    except SimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    err.print(f"wrote {folder}/metrics.json and {runs} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
