"""The report's campaign section (``python -m reports ... --campaign DIR``): a robustness campaign of
:mod:`sim.campaign` — distributions of INE and INU over the box, the worst run found against the named mass cases
of the simulation, the best-so-far curve (the falsifier's progress) and the counterexamples, if any.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from reports.data import ReportInputError, SimData
from reports.fmt import flag, num, para, table

__all__ = ["load_campaign", "campaign_section", "campaign_figures"]

_SUMMARY_KEYS = ("runs", "method", "objective", "controller", "trajectory", "worst", "violations", "engine",
                 "reused", "progress")


def load_campaign(folder: str | Path) -> dict[str, Any]:
    """summary.json and the INE / INU / in-box columns of runs.parquet of a campaign folder."""
    folder = Path(folder)
    where = f"--campaign {folder}"
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except OSError as exc:
        raise ReportInputError(f"{where}: cannot read summary.json: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportInputError(f"{where}: summary.json is not valid JSON: {exc}") from None
    missing = [k for k in _SUMMARY_KEYS if not isinstance(summary, dict) or k not in summary]
    if missing:
        raise ReportInputError(f"{where}: summary.json lacks {', '.join(missing)}")
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        t = pq.read_table(folder / "runs.parquet", columns=["run", "INE", "INU", "in_certified_box"])
    except (OSError, pa.ArrowInvalid, KeyError) as exc:
        raise ReportInputError(f"{where}: runs.parquet unreadable: {str(exc).splitlines()[0]}") from None
    if t.num_rows != summary["runs"]:
        raise ReportInputError(f"{where}: runs.parquet has {t.num_rows} rows, summary.json says {summary['runs']}")
    cols = {k: np.asarray(t[k].to_pylist(), dtype=float) for k in ("INE", "INU")}
    return {"summary": summary, **cols, "in_box": np.asarray(t["in_certified_box"].to_pylist(), dtype=bool)}


def _named_cases(sim: SimData | None, summary: dict[str, Any]) -> list[list[Any]]:
    if sim is None:
        return []
    def label(m: dict[str, Any]) -> str:  # the paper's mass scale where a run has one, else its case's name
        if m.get("mass_scale") is not None:
            return f"named case: masses {100 * m['mass_scale']:+g} %"
        return f"named case: {m.get('case', m.get('name'))}"

    return [[label(m), num(m["INE"]), num(m["INU"])]
            for m in sim.run_meta()
            if m["controller"] == summary["controller"] and m["trajectory"] == summary["trajectory"]]


def campaign_section(data: dict[str, Any], sim: SimData | None) -> dict[str, Any]:
    """The section as report content (paragraphs, tables, figure references)."""
    s = data["summary"]
    eng = s["engine"]
    w = s["worst"]
    dims = ", ".join(f"{d['name']} ∈ [{num(d['lo'])}, {num(d['hi'])}]" for d in s.get("dimensions", []))
    blocks = [para(f"{s['runs']} runs of the {s['controller']} controller on the {s['trajectory']} reference, "
                   f"method {s['method']}, objective {s['objective']} ({s['reused']} reused from an earlier, "
                   f"interrupted or shorter run of the same campaign), on {eng['workers']} Dask worker(s) "
                   f"[{eng['kind']}]. The box: {dims or 'no uncertain dimension'}.")]
    rows = []
    for key, label in (("INE", "INE [rad·s]"), ("INU", "INU [N·m·s]")):
        v = data[key][np.isfinite(data[key])]
        if v.size:
            rows.append([label, num(v.min()), num(v.mean()), num(np.percentile(v, 95)), num(v.max())])
    blocks.append(table("tab-campaign-stats", "Campaign: INE and INU over the box",
                        ["Index", "Min", "Mean", "95th percentile", "Max"], rows))
    if w is not None:
        worst_rows = [[f"worst found (run {w['run']}, {'inside' if w['in_certified_box'] else 'outside'} the "
                       f"certified box)", num(w.get("resimulated_INE")), num(w.get("resimulated_INU"))]]
        worst_rows += _named_cases(sim, s)
        blocks.append(table("tab-campaign-worst", f"Campaign: the worst {s['objective']} found against the named "
                            "mass cases", ["Run", "INE", "INU"], worst_rows,
                            note="parameters of the worst run: " + ", ".join(
                                f"{k} = {num(v) if isinstance(v, float) else v}"
                                for k, v in w["parameters"].items())))
    v = s["violations"]
    if not v["claimed"]:
        blocks.append(para(f"Reachability: {v['why']}; no run can contradict the certificate."))
    elif v["count"] == 0:
        blocks.append(para("Reachability: no run inside the certified box has s_i·ṡ_i + η_i|s_i| > 0 outside the "
                           "boundary layer on the output grid (simulation evidence, not a proof)."))
    else:
        rows = [[str(r["run"]), flag(num(r["reachability"]), False),
                 ", ".join(f"{k} = {num(x) if isinstance(x, float) else x}" for k, x in r["parameters"].items())]
                for r in v["runs"]]
        blocks.append(table("tab-campaign-violations", f"COUNTEREXAMPLES to the certificate: {v['count']} run(s) "
                            "inside the certified box violate the reaching condition", ["Run", "Margin",
                                                                                     "Parameters"], rows))
    blocks.append({"kind": "figure", "name": "campaign-dist",
                   "caption": "Campaign: distributions of INE and INU over the box"})
    blocks.append({"kind": "figure", "name": "campaign-progress",
                   "caption": f"Campaign: best {s['objective']} so far against runs ({s['method']})"})
    return {"id": "campaign", "title": "Robustness campaign", "blocks": blocks}


def campaign_figures(data: dict[str, Any]) -> dict[str, str]:
    """The section's two figures as SVG text."""
    import matplotlib.pyplot as plt

    from reports.figures import _RC, _WIDTH, _svg

    out = {}
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(1, 2, figsize=(_WIDTH, 2.6))
        for ax, key, unit in zip(axes, ("INE", "INU"), ("rad·s", "N·m·s"), strict=True):
            v = data[key][np.isfinite(data[key])]
            ax.hist(v, bins=min(50, max(5, v.size // 20)), color="#0072B2", edgecolor="white", linewidth=0.4)
            ax.set_xlabel(f"{key} [{unit}]")
            ax.set_ylabel("runs")
        out["campaign-dist"] = _svg(fig)
        prog = [p for p in data["summary"]["progress"] if p[1] is not None]
        fig, ax = plt.subplots(figsize=(_WIDTH, 2.4))
        if prog:
            n, best = np.array(prog, dtype=float).T
            ax.step(n, best, where="post", color="#000000")
            ax.plot(n, best, "o", color="#D55E00", markersize=3)
        ax.set_xlabel("runs")
        ax.set_ylabel(f"best {data['summary']['objective']} so far")
        out["campaign-progress"] = _svg(fig)
    return out
