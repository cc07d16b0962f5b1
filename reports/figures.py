"""The report's figures, drawn once with matplotlib (Agg) as SVG; the HTML inlines them, the PDF embeds them.

Every figure follows the arm: one panel per joint and reference for the time series, the (c1, c2) frontier only
where exactly two parameters are varied (the two-link mass plane), and a bar chart of the robust margin otherwise.
Parameter cases are told apart by line style and marker as well as by colour (Okabe-Ito, safe for colour-blind
readers), so they stay distinct in grey print. Text is stored as paths: no font is needed to view a figure.
"""

from __future__ import annotations

import io
import re
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from reports.data import SimData, case_label, n_joints  # noqa: E402
from reports.fmt import pct  # noqa: E402
from verify.certificate import maximum_text  # noqa: E402
from verify.paper import is_paper_design  # noqa: E402
from verify.spec import spec_from_dict  # noqa: E402

__all__ = ["FIGURE_NAMES", "draw_all", "inline_svg"]

FIGURE_NAMES = ("frontier", "margin", "path", "error", "torque", "sliding", "gain")
_RC = {
    "svg.fonttype": "path",
    "svg.hashsalt": "reports",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": True,
    "grid.color": "#d0d0d0",
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.2,
    "figure.dpi": 100,
}
# Okabe-Ito colours with a line style and marker each: distinct in colour, in grey and for colour-blind readers.
_CASE_STYLES = (
    {"color": "#000000", "linestyle": "-", "marker": "o"},
    {"color": "#0072B2", "linestyle": "--", "marker": "s"},
    {"color": "#D55E00", "linestyle": "-.", "marker": "^"},
    {"color": "#009E73", "linestyle": ":", "marker": "D"},
    {"color": "#CC79A7", "linestyle": (0, (5, 1, 1, 1)), "marker": "v"},
)
_REFERENCE = {"color": "#9a9a9a", "linestyle": "-", "linewidth": 3.5, "alpha": 0.6}
_FORMULATION_STYLES = {
    "paper": {"color": "#000000", "linestyle": "-", "marker": "o"},
    "separated": {"color": "#0072B2", "linestyle": "--", "marker": "s"},
    "product": {"color": "#D55E00", "linestyle": "-.", "marker": "^"},
}
_WIDTH = 7.2  # in: a full A4 text width, and the figure's natural width on a desktop screen


def _style(k: int, n: int) -> dict[str, Any]:
    st = dict(_CASE_STYLES[k % len(_CASE_STYLES)])
    st.update(markevery=(0.04 + 0.03 * k, 0.14), markersize=4.5, markerfacecolor="white")
    return st


def _svg(fig: plt.Figure) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _frontier(cert: dict[str, Any], paper: bool) -> str:
    fig, ax = plt.subplots(figsize=(_WIDTH * 0.62, _WIDTH * 0.5))
    top = 0.3
    for f, mu in cert["max_uncertainty"].items():
        pts = np.asarray(sorted(mu["frontier"]), dtype=float).reshape(-1, 2)
        st = dict(_FORMULATION_STYLES.get(f, _CASE_STYLES[3]))
        if pts.size:
            ax.plot(100 * pts[:, 0], 100 * pts[:, 1], label=f"{f} (uniform {maximum_text(mu, 'uniform', pct)})",
                    markersize=3.5, markerfacecolor="white", markevery=max(1, len(pts) // 12), **st)
            top = max(top, float(pts.max()))
    ax.plot([0, 100 * top * 1.05], [0, 100 * top * 1.05], color="#9a9a9a", linestyle=":", linewidth=0.8,
            label="c1 = c2")
    if paper:
        ax.plot([27], [27], marker="*", markersize=13, color="#E69F00", markeredgecolor="black", linestyle="none",
                label="paper: 27 %")
    c1, c2 = cert["spec"]["uncertainty"]["mass"]
    if not paper:
        ax.plot([100 * c1], [100 * c2], marker="X", markersize=9, color="#56B4E9", markeredgecolor="black",
                linestyle="none", label="this spec")
    ax.set_xlabel("c1: uncertainty of M1 [%]")
    ax.set_ylabel("c2: uncertainty of M2 [%]")
    ax.set_xlim(0, 100 * top * 1.05)
    ax.set_ylim(0, 100 * top * 1.05)
    ax.legend(loc="best", framealpha=0.9)
    return _svg(fig)


def _margin(cert: dict[str, Any]) -> str:
    """The robust margin of each formulation as a bar: certified up to the margin, the bracket to the next scale
    probed hatched (undecided) or ended by a cross (refuted), and the spec's box at scale 1."""
    mu = cert["max_uncertainty"]
    fig, ax = plt.subplots(figsize=(_WIDTH * 0.62, 1.2 + 0.55 * len(mu)))
    top, labelled = 1.0, set()

    def once(label: str) -> str | None:  # one legend entry per kind of mark
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for k, (f, e) in enumerate(mu.items()):
        color = _FORMULATION_STYLES.get(f, _CASE_STYLES[3])["color"]
        m = e["margin"] or 0.0
        ax.barh(k, m, color=color, height=0.5, label=once("certified scale"))
        if e["above"] is not None and e["above_status"] in ("undecided", "refuted"):
            undecided = e["above_status"] == "undecided"
            ax.barh(k, e["above"] - m, left=m, height=0.5, color="white", edgecolor=color, linewidth=0.8,
                    hatch="///" if undecided else None,
                    label=once("undecided above" if undecided else "refuted at the end"))
            if not undecided:
                ax.plot([e["above"]], [k], marker="x", color="#a1260d", markersize=7, linestyle="none")
            top = max(top, e["above"])
        top = max(top, m)
    ax.axvline(1.0, color="#9a9a9a", linestyle=":", linewidth=1.0, label="the spec's box (s = 1)")
    ax.set_yticks(range(len(mu)), list(mu))
    ax.set_xlim(0, 1.08 * top)
    ax.set_ylim(-0.6, len(mu) - 0.4)
    ax.set_xlabel("scale s of the parameter box about the nominal")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.35), ncol=2, frameon=False)
    return _svg(fig)


def _groups(sim: SimData) -> dict[str, list[dict[str, Any]]]:
    """The runs the figures show by reference: the proposed controller's (else the first controller's), cases in
    the paper's order (nominal, +, -) or as run."""
    from reports.content import figure_controller

    ctl = figure_controller(sim)
    out: dict[str, list[dict[str, Any]]] = {}
    for m in sim.run_meta():
        if m["controller"] == ctl:
            out.setdefault(m["trajectory"], []).append(m)
    for v in out.values():
        if all("mass_scale" in m for m in v):
            v.sort(key=lambda m: (m["mass_scale"] != 0, -m["mass_scale"]))
    return out


def _label(run: dict[str, Any]) -> str:
    if "mass_scale" in run:
        scale = run["mass_scale"]
        return "nominal masses" if scale == 0 else f"masses {100 * scale:+g} %"
    return case_label(run)


def _path(sim: SimData, groups: dict[str, list[dict[str, Any]]]) -> str:
    n = len(groups)
    # one square panel per reference; a single reference is not drawn a full text width tall
    fig, axes = plt.subplots(1, n, figsize=(_WIDTH, _WIDTH / max(n, 1.6) * 0.95 + 0.5), squeeze=False)
    for ax, (traj, metas) in zip(axes[0], groups.items(), strict=True):
        ref = sim.runs[metas[0]["name"]]["ee_ref"]
        ax.plot(ref[:, 0], ref[:, 1], label="desired", **_REFERENCE)
        for k, m in enumerate(metas):
            ee = sim.runs[m["name"]]["ee"]
            ax.plot(ee[:, 0], ee[:, 1], label=_label(m), linewidth=1.0, **_style(k, len(metas)))
        ax.set_title(traj)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 4), bbox_to_anchor=(0.5, 1.02),
               frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.93 if len(labels) <= 4 else 0.86))
    return _svg(fig)


_SERIES = {
    "error": ("e", "e{j} [rad]"),
    "torque": ("u", "u{j} [N·m]"),
    "sliding": ("s", "s{j} [rad/s]"),
    "gain": ("K", "K{j} [rad/s²]"),
}


def _series(sim: SimData, groups: dict[str, list[dict[str, Any]]], kind: str, delta: float, joints: int) -> str:
    """One panel per joint (rows) and reference (columns)."""
    key, ylabel = _SERIES[kind]
    n = len(groups)
    height = 4.6 if joints == 2 else 1.2 + 1.7 * joints  # the paper's two rows as before; 1.7 in per extra row
    fig, axes = plt.subplots(joints, n, figsize=(_WIDTH, height), squeeze=False, sharex="col")
    for col, (traj, metas) in enumerate(groups.items()):
        for j in range(joints):
            ax = axes[j][col]
            for k, m in enumerate(metas):
                a = sim.runs[m["name"]]
                ax.plot(a["t"], a[key][:, j], label=_label(m), **_style(k, len(metas)))
            if kind == "torque":
                _clip_transient(ax, [sim.runs[m["name"]] for m in metas], key, j)
            if kind == "sliding":
                # Linear inside the boundary layer, logarithmic beyond: both the reaching phase and whether
                # s stays within ±δ are visible.
                ax.set_yscale("symlog", linthresh=delta)
                for sgn in (1, -1):
                    ax.axhline(sgn * delta, color="#9a9a9a", linestyle=":", linewidth=0.8)
            ax.set_ylabel(ylabel.format(j=j + 1))
            if j == 0:
                ax.set_title(traj)
            if j == joints - 1:
                ax.set_xlabel("t [s]")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if kind == "sliding":
        handles.append(plt.Line2D([], [], color="#9a9a9a", linestyle=":", linewidth=0.8))
        labels.append("±δ (boundary layer)")
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 4), bbox_to_anchor=(0.5, 1.0),
               frameon=False)
    legend_rows = -(-len(labels) // 4)
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.06 if legend_rows == 1 else 0.1) * 4.6 / height))
    return _svg(fig)


def _clip_transient(ax: plt.Axes, runs: list[dict[str, np.ndarray]], key: str, j: int) -> None:
    """Scale the axis to the motion after the first 5 % of the time, so an initial spike does not flatten
    the rest; say so on the plot when something is cut off (the peaks are in the simulation table)."""
    t_end = max(float(a["t"][-1]) for a in runs)
    late = np.concatenate([a[key][a["t"] >= 0.05 * t_end, j] for a in runs])
    full = np.concatenate([a[key][:, j] for a in runs])
    if late.size == 0:
        return
    lo, hi = float(late.min()), float(late.max())
    pad = 0.15 * max(hi - lo, 1e-9)
    lo, hi = lo - pad, hi + pad
    if full.min() < lo or full.max() > hi:
        ax.set_ylim(lo, hi)
        peak = float(full[np.argmax(np.abs(full))])
        ax.text(0.98, 0.04, f"initial transient off scale (extreme {peak:.4g})", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, color="#444444",
                bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})


def draw_all(cert: dict[str, Any], sim: SimData | None) -> dict[str, str]:
    """Every figure of the report as SVG text, by name (the simulation's figures only when ``sim`` is given)."""
    paper = is_paper_design(spec_from_dict(cert["spec"]))
    with plt.rc_context(_RC):
        out = {}
        if "max_uncertainty" in cert:
            two_parameter = all("frontier" in e for e in cert["max_uncertainty"].values())
            out["frontier" if two_parameter else "margin"] = (_frontier(cert, paper) if two_parameter
                                                              else _margin(cert))
        if sim is not None:
            groups = _groups(sim)
            if groups:
                out["path"] = _path(sim, groups)
                delta = float(cert["gains"]["boundary_layer"])
                for kind in _SERIES:
                    out[kind] = _series(sim, groups, kind, delta, n_joints(cert))
    return out


_ID = re.compile(r'\bid="([^"]+)"')


def inline_svg(svg: str, prefix: str, title: str) -> str:
    """The SVG made fit to sit inline in HTML: no XML prolog, ids made unique by ``prefix``, a title for
    screen readers, and sized by CSS."""
    svg = svg[svg.index("<svg"):]
    ids = set(_ID.findall(svg))
    for ident in sorted(ids, key=len, reverse=True):
        svg = svg.replace(f'id="{ident}"', f'id="{prefix}-{ident}"')
        svg = svg.replace(f'#{ident}"', f'#{prefix}-{ident}"').replace(f"#{ident})", f"#{prefix}-{ident})")
    svg = re.sub(r'<svg([^>]*?) width="[^"]*" height="[^"]*"', r'<svg\1 role="img"', svg, count=1)
    title = title.replace("&", "&amp;").replace("<", "&lt;")
    return re.sub(r"(<svg[^>]*>)", lambda mo: mo.group(1) + f"<title>{title}</title>", svg, count=1)
