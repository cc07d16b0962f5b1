"""python -m reports [SPEC] --out DIR [--cert FILE] [--sim DIR]: the HTML and PDF report of a design.

What is not given is computed: the certificate (as python -m verify.bounds; kept as DIR/certificate.json) and
the simulation (as python -m sim; kept in DIR/sim/). Every input (spec, references, certificate, simulation
folder, --out) is checked before the first long step, and the certificate is written only once the simulation
has succeeded. Writes DIR/report.html and DIR/report.pdf atomically.

A spec whose bounds are not finite within the budget has no certificate: the report says UNDECIDED with the reason,
the design, the box and the baselines' runs, and no certificate.json is written.

Exit codes: 0 written (for an undecided design too: its report says so); 1 a computation failed (the integrator);
2 bad input (one line on stderr, nothing written).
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
from verify.args import OneLineParser, command_name, writable_dir
from verify.spec import SpecError, load_spec, spec_sha256


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=command_name("reports", "smc-report"), description=__doc__)
    p.add_argument("spec", nargs="?", help="design spec (TOML); default: the paper's design")
    p.add_argument("--out", metavar="DIR", required=True, type=writable_dir,
                   help="write DIR/report.html and DIR/report.pdf (checked writable first)")
    p.add_argument("--cert", metavar="FILE", help="reuse this certificate.json instead of computing it (used only "
                   "if python -m verify.check passes it)")
    p.add_argument("--sim", metavar="DIR", help="reuse this simulation folder (metrics.json, <run>.npz)")
    p.add_argument("--campaign", metavar="DIR", help="add the section of this `python -m sim.campaign` folder")
    return p


def _command(args: argparse.Namespace) -> str:
    parts = ["python", "-m", "reports"] + ([args.spec] if args.spec else []) + ["--out", str(args.out)]
    for flag, value in (("--cert", args.cert), ("--sim", args.sim), ("--campaign", args.campaign)):
        if value:
            parts += [flag, value]
    return shlex.join(parts)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True, highlight=False)
    out = args.out
    start = time.perf_counter()
    try:
        spec = load_spec(args.spec)  # any arm: the two-link or the n-link engine, as verify.certify chooses
        cert = load_certificate_file(args.cert) if args.cert else None
        if cert is not None and cert["spec_sha256"] != spec_sha256(spec):
            if args.spec:
                raise ReportInputError(f"--cert {args.cert}: made for spec {cert['spec_sha256'][:12]}, not for "
                                       f"{args.spec} ({spec_sha256(spec)[:12]})")
            if not args.sim:
                raise ReportInputError(f"--cert {args.cert}: made for another spec than the default; pass that "
                                       "SPEC (or --sim) to simulate it")
        sim = load_sim(args.sim, cert) if args.sim else None
        if sim is not None and sim.metrics.get("spec_sha256") != spec_sha256(spec) and cert is None:
            raise ReportInputError(f"--sim {args.sim}: metrics.json was made for another spec than "
                                   f"{args.spec or 'the default'}")
        if sim is None:  # a reference outside the workspace is refused now, not after the certificate
            from sim import SimError, references

            try:
                refs = references(spec)
            except SimError as exc:
                raise ReportInputError(str(exc)) from None
        campaign = None
        if args.campaign:
            from reports.campaign import load_campaign

            campaign = load_campaign(args.campaign)
    except (SpecError, ReportInputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    from reports import render_report, write_report  # heavy imports once the input is known to be good
    from verify.certificate import write_certificate

    computed = cert is None
    if computed:
        from verify import certify
        from verify.bounds import BoundsError

        try:
            with err.status("certificate: starting") as status:
                cert = certify(spec, progress=lambda msg: status.update(f"certificate: {msg}"))
            err.print(f"certificate: {cert['verdict']} ({time.perf_counter() - start:.1f} s)")
        except BoundsError as exc:  # no certificate (nothing sound to write); the report says what is known
            from reports.data import no_certificate

            cert, computed = no_certificate(spec, f"certificate undecided: {exc}"), False
            err.print(f"certificate undecided, none written: {exc}")
        if sim is not None:
            try:
                sim = load_sim(args.sim, cert)
            except ReportInputError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
    if sim is None and cert["gains"]["default_formulation"] is not None and not has_gains(cert):
        err.print(f"simulation skipped: the named formulation has no feasible gains ({cert['verdict']})")
    elif sim is None:
        code = _simulate(spec, cert, refs, out / "sim", err)
        if code:
            return code
        sim = load_sim(out / "sim", cert)
    if computed:  # written only now, so that a failed simulation leaves no certificate behind
        write_certificate(out / "certificate.json", cert)
        err.print(f"wrote {out / 'certificate.json'}")
    t0 = time.perf_counter()
    with err.status("report: drawing figures, laying out HTML and PDF"):
        html, pdf = render_report(cert, sim, _command(args), campaign)
        paths = write_report(out, html, pdf)
    for p in paths:
        err.print(f"wrote {p}")
    err.print(f"report in {time.perf_counter() - t0:.1f} s (total {time.perf_counter() - start:.1f} s); "
              f"verdict: {cert['verdict']}")
    return 0


def _simulate(spec, cert, refs, folder: Path, err: Console) -> int:
    """Run the sweep on the checked references ``refs`` into ``folder``: 0, or the exit code of a failure
    (already reported)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sim import SimError, prepare, run_sweep, write_outputs

    try:  # without a certificate, the reason it is missing (the baselines run, proposed is skipped with it)
        setup = prepare(spec, cert if cert["sha256"] is not None else cert["verdict_reason"], refs)
    except SimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = setup.n_runs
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
