"""python -m sim [SPEC] --out DIR [--cert CERT.json]: the closed-loop sweep (paper Section IV) for any arm.

Runs every controller x reference x parameter case of the spec in closed loop (CasADi CVODES), prints a Table III
analogue with its legend and writes DIR/metrics.json and one DIR/<run>.npz per run. With no --cert the
certificate is computed first (as python -m verify.bounds does). When the design is not certified, the certificate
is undecided or cannot be computed (bounds not proved within the budget), `proposed` is skipped with the reason
printed and the baselines still run.

Exit codes: 0 written; 1 the integrator failed (one line saying where and why, nothing written); 2 bad input (spec,
certificate, reference, --out: one line on stderr, nothing written).
"""

from __future__ import annotations

import sys
import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from verify.args import OneLineParser, command_name, writable_dir
from verify.spec import SpecError, load_spec
from verify.trust import CertificateRefused, checked_certificate

from .errors import SimError
from .metrics import box_label
from .sweep import Sweep, prepare, references, run_sweep, write_outputs
from .trajectories import describe_excursions


def _certificate(spec, path):
    if path is not None:  # a file is used only after verify.check passes it, and only for this design
        try:
            return checked_certificate(path, spec)
        except CertificateRefused as exc:
            raise SimError(f"--cert {exc}") from None
    if "proposed" not in spec.simulation.controllers:
        return None
    import verify
    from verify.bounds import BoundsError

    certify = getattr(verify, "certify", None)
    if certify is None:
        raise SimError("no --cert given and verify.certify is not available: pass --cert CERT.json")
    err = Console(stderr=True)
    try:
        with err.status("certificate (verify.certify) ...") as status:
            return certify(spec, progress=lambda msg: status.update(f"certificate: {msg}"))
    except BoundsError as exc:  # as python -m verify.bounds: no sound certificate, so no gains for `proposed`
        return f"certificate undecided: {exc}"


def _fmt(v, nd=4):
    return "-" if v is None else f"{v:.{nd}g}"


def _table(sweep: Sweep) -> Table:
    setup = getattr(sweep, "setup", None)
    n = max((len(m["peak_torque"]) for m in sweep.metrics), default=setup.spec.arm.n if setup else 2)
    table = Table(title="Closed-loop runs (cf. paper Table III)")
    cols = ("run", "in box", "INE", "INU", *(f"peak |u{i + 1}|" for i in range(n)),
            *(f"reach t{i + 1}" for i in range(n)), "violations")
    for col in cols:
        table.add_column(col, justify="left" if col == "run" else "right")
    for m in sweep.metrics:
        box = "yes" if m["in_certified_box"] else f"[bold red]{box_label(m).upper()}[/]"
        table.add_row(m["name"], box, _fmt(m["INE"]), _fmt(m["INU"]), *map(_fmt, m["peak_torque"]),
                      *map(_fmt, m["reach_time"]), str(m["reachability_violations"]))
    for ref in sweep.reference:
        table.add_row(f"torque floor {ref['trajectory']}", "", "", _fmt(ref["INU"]), *[""] * (2 * n + 1))
    return table


LEGEND = ("in box: yes if the run lies in the certified box (NO: outside it, nothing is claimed for it); "
          "INE = ∫‖e‖₂dt; INU = ∫‖u‖₂dt; peak |u_i| in N·m; reach t_i: first time |s_i| ≤ δ in s (-: never); "
          "violations: output samples with |s_i| ≥ δ where s_i·ṡ_i ≤ -η_i|s_i| fails (a simulation grid, not a "
          "proof); torque floor: INU of the nominal inverse dynamics (with gravity and friction) along the reference.")


def _parser() -> OneLineParser:
    parser = OneLineParser(prog=command_name("sim", "smc-sim"), description=__doc__)
    parser.add_argument("spec", nargs="?", default=None, help="spec TOML (default: the paper's design)")
    parser.add_argument("--out", metavar="DIR", required=True, type=writable_dir,
                        help="output folder for metrics.json and <run>.npz (checked writable first)")
    parser.add_argument("--cert", metavar="CERT.json", default=None,
                        help="certificate JSON, used only if python -m verify.check passes it and it is this "
                             "design's (default: computed from the spec, as python -m verify.bounds)")
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    err = Console(stderr=True)
    try:
        spec = load_spec(args.spec)
        refs = references(spec)  # refuse a bad reference before the certificate is computed
        setup = prepare(spec, _certificate(spec, args.cert), refs)
    except (SpecError, SimError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    runs = setup.n_runs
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
    for name, why in setup.skipped.items():
        console.print(f"{name}: {why}", markup=False, highlight=False)
    for entry in sweep.reference:  # a reference outside the certified q ranges: warned, not refused
        why = describe_excursions(setup.references[entry["trajectory"]], entry["q_range_excursions"])
        if why is not None:
            console.print(f"warning: {why}", markup=False, highlight=False)
    console.print(LEGEND, markup=False, highlight=False)
    if setup.gains is not None:
        console.print(f"proposed: gains of formulation {setup.gains.formulation!r}; certificate verdict "
                      f"{setup.certificate_verdict!r}", markup=False, highlight=False)
    console.print(f"{runs} runs in {elapsed:.2f} s; wrote {len(written)} files to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
