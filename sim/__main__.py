"""``python -m sim [SPEC] --out DIR [--cert CERT.json]``: the simulation sweep of paper Section IV.

Bad input (spec, certificate, reference) -> one line on stderr, exit 2, nothing written. An integrator
failure -> one line saying where and why, exit 1, nothing written.
"""

from __future__ import annotations

import json
import sys
import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from verify.cli import OneLineParser
from verify.spec import SpecError, load_spec, require_paper_class

from .errors import SimError
from .sweep import Sweep, prepare, run_sweep, write_outputs


def _certificate(spec, path):
    if path is not None:
        try:
            with open(path, encoding="utf-8") as fh:
                return json.load(fh)
        except OSError as exc:
            raise SimError(f"--cert {path}: cannot read: {exc.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SimError(f"--cert {path}: not valid JSON: {exc}") from None
    if "proposed" not in spec.simulation.controllers:
        return None
    import verify

    certify = getattr(verify, "certify", None)
    if certify is None:
        raise SimError("no --cert given and verify.certify is not available: pass --cert CERT.json")
    return certify(spec)


def _fmt(v, nd=4):
    return "-" if v is None else f"{v:.{nd}g}"


def _table(sweep: Sweep) -> Table:
    table = Table(title="Closed-loop runs (cf. paper Table III)")
    for col in ("run", "in box", "INE", "INU", "peak |u1|", "peak |u2|", "reach t1", "reach t2", "violations"):
        table.add_column(col, justify="left" if col == "run" else "right")
    for m in sweep.metrics:
        table.add_row(m["name"], "yes" if m["in_certified_box"] else "[bold red]NO[/]", _fmt(m["INE"]),
                      _fmt(m["INU"]), _fmt(m["peak_torque"][0]), _fmt(m["peak_torque"][1]),
                      _fmt(m["reach_time"][0]), _fmt(m["reach_time"][1]),
                      str(m["reachability_violations"]))
    for ref in sweep.reference:
        table.add_row(f"torque floor {ref['trajectory']}", "", "", _fmt(ref["INU"]), "", "", "", "", "")
    return table


def main(argv=None) -> int:
    parser = OneLineParser(prog="python -m sim", description=__doc__.splitlines()[0])
    parser.add_argument("spec", nargs="?", default=None, help="spec TOML (default: the paper's design)")
    parser.add_argument("--out", required=True, help="output folder for metrics.json and <run>.npz")
    parser.add_argument("--cert", default=None, help="certificate JSON (default: verify.certify(spec))")
    args = parser.parse_args(argv)
    err = Console(stderr=True)
    try:
        spec = require_paper_class(load_spec(args.spec))
        setup = prepare(spec, _certificate(spec, args.cert))
    except (SpecError, SimError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = len(spec.trajectory) * len(spec.simulation.controllers) * len(spec.simulation.mass_scale)
    start = time.perf_counter()
    try:
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=err, transient=True) as progress:
            task = progress.add_task("simulating", total=runs)
            sweep = run_sweep(setup, on_run=lambda name: progress.update(task, advance=1, description=name))
    except SimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    written = write_outputs(sweep, args.out)
    console = Console() if sys.stdout.isatty() else Console(width=160)
    console.print(_table(sweep))
    if setup.gains is not None:
        console.print(f"proposed: gains of formulation {setup.gains.formulation!r}; certificate verdict "
                      f"{setup.certificate_verdict!r}", markup=False, highlight=False)
    console.print(f"{runs} runs in {elapsed:.2f} s; wrote {len(written)} files to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
