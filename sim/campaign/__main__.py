"""``python -m sim.campaign [SPEC] --out DIR [--method M] [--runs N] [--objective O] ...``: a robustness campaign.

Bad input (spec, options, certificate, an unreachable scheduler, a folder holding another campaign) -> one line
on stderr, exit 2, nothing written. A counterexample to the certificate (a certified run with a positive
reachability margin) is printed loudly and the exit code is 1. Exit 0 otherwise.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from verify.args import OneLineParser
from verify.certificate import write_atomic
from verify.spec import SpecError, load_spec, spec_to_dict
from verify.trust import CertificateRefused, checked_certificate

from ..errors import SimError
from . import METHODS, Campaign, identity, run_campaign
from .engine import DaskEngine, LocalEngine, Store
from .runs import OBJECTIVES, build_loop, context, objective_value


def _parser() -> OneLineParser:
    p = OneLineParser(prog="python -m sim.campaign", description=__doc__.splitlines()[0])
    p.add_argument("spec", nargs="?", default=None, help="spec TOML (default: the paper's design)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for runs.parquet, summary.json, worst.npz")
    p.add_argument("--method", default="montecarlo", choices=METHODS)
    p.add_argument("--runs", type=int, default=None, help="runs (default 100; vertices: all of them)")
    p.add_argument("--objective", default="INE", choices=tuple(OBJECTIVES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--controller", default="proposed")
    p.add_argument("--trajectory", default=None, help="default: the spec's first")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=None,
                        help="workers of the embedded LocalCluster (default: the cores); 0 = in this process")
    engine.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing cluster, tcp://host:port")
    p.add_argument("--cert", default=None, help="certificate JSON (default: DIR/certificate.json, else computed)")
    p.add_argument("--batch", type=int, default=None, help="runs per task (default: up to 25)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    return p


def _certificate(spec, args) -> dict | None:
    """The certificate for `proposed`: --cert, else the one kept in DIR, else computed (then kept in DIR)."""
    if args.controller != "proposed":
        return None
    path = Path(args.cert) if args.cert else Path(args.out) / "certificate.json"
    if args.cert or path.exists():
        try:  # the same checks as verify.check, and made for this design: else refused (one line)
            return checked_certificate(path, spec)
        except CertificateRefused as exc:
            raise SimError(f"--cert {exc}") from None
    from verify import certify

    return certify(spec, with_max_uncertainty=False)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True)
    if args.workers is not None and args.workers < 0:
        print(f"error: --workers {args.workers}: must be >= 0", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
        campaign = Campaign(spec, None, Path(args.out), args.method, args.runs, args.objective, args.seed,
                            args.controller, args.trajectory, args.batch)
        campaign.check()
        campaign.certificate = _certificate(spec, args)
        Store(args.out).check_identity(identity(campaign))
        # the closed loop is built here once too: a design that cannot be simulated is refused before any write
        build_loop(context(spec_to_dict(spec), campaign.certificate, campaign.controller, campaign.trajectory))
        engine = LocalEngine() if args.workers == 0 else DaskEngine(args.workers, args.scheduler)
        engine.__enter__()
    except (SpecError, SimError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if campaign.certificate is not None and not (out / "certificate.json").exists():
        write_atomic(out / "certificate.json", json.dumps(campaign.certificate, indent=1, sort_keys=True) + "\n")
    start = time.perf_counter()
    worst = {"value": -math.inf}
    try:
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("{task.fields[rate]} runs/s"), TextColumn("worst {task.fields[worst]}"),
                      TimeElapsedColumn(), console=err, transient=True, disable=args.quiet) as progress:
            task = progress.add_task(f"{campaign.method} {campaign.objective}", total=campaign.runs,
                                     rate="-", worst="-")

            def on_rows(rows, done):
                for r in rows:
                    v = objective_value(r, campaign.objective)
                    if math.isfinite(v) and v > worst["value"]:
                        worst["value"] = v
                rate = done / max(time.perf_counter() - start, 1e-9)
                progress.update(task, completed=done, rate=f"{rate:.1f}", worst=f"{worst['value']:.6g}")

            summary = run_campaign(campaign, engine, on_rows)
    except SimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"interrupted: the runs done are kept in {out}/parts; the same command continues the campaign",
              file=sys.stderr)
        return 130
    finally:
        engine.__exit__(None, None, None)
    console = Console() if sys.stdout.isatty() else Console(width=160)
    w = summary["worst"]
    console.print(f"{summary['runs']} runs ({summary['reused']} reused, {summary['simulated']} simulated, "
                  f"{summary['failed']} failed) in {summary['seconds']:.1f} s on {summary['engine']['workers']} "
                  f"worker(s) [{summary['engine']['kind']}]; wrote {out}/runs.parquet, summary.json",
                  markup=False, highlight=False)
    if w is not None:
        console.print(f"worst {campaign.objective} = {w['value']:.6g} at run {w['run']} "
                      f"({'inside' if w['in_certified_box'] else 'outside'} the certified box"
                      f"{'' if summary['violations']['claimed'] else '; the certificate claims nothing here'}): "
                      f"{json.dumps(w['parameters'])}; trajectory in {out}/{w['npz']}", markup=False, highlight=False)
    v = summary["violations"]
    if v["count"]:
        err.print(f"[bold red]COUNTEREXAMPLE TO THE CERTIFICATE: {v['count']} run(s) inside the certified box with "
                  f"s_i ds_i/dt + eta_i |s_i| > 0 outside the boundary layer[/]")
        for r in v["runs"]:
            err.print(f"[bold red]  run {r['run']}: margin {r['reachability']:.6g} at {json.dumps(r['parameters'])}[/]")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
