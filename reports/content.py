"""The report's content as plain data: sections of paragraphs, numbered tables and figures.

Both outputs (HTML and PDF) are laid out from this one structure, so they carry the same strings. Figures are
referred to by name; :mod:`reports.figures` draws them.
"""

from __future__ import annotations

from typing import Any

from reports.claims import PAPER_TABLE1, paper_claims
from reports.data import SimData
from reports.fmt import angle, flag, mat, num, para, pct, sci, table, vec
from sim.metrics import box_label
from verify.certificate import certificate_hash, frontier_text, maximum_text
from verify.paper import TABLE3, is_paper_design
from verify.spec import spec_from_dict

__all__ = ["VERDICT_LABEL", "FIGURE_CAPTIONS", "build_content", "has_gains", "number_blocks", "mass_label"]

VERDICT_LABEL = {"certified": "Certified", "not_certified": "Not certified", "undecided": "Undecided"}
_ENTRIES = ((0, 0), (0, 1), (1, 0), (1, 1))
_BOUND_TITLE = {
    "delta_G": "ΔG = M⁻¹ - Mo⁻¹ (Mo at the same q2)",
    "M_inv": "M⁻¹ = (Mo + δM)⁻¹",
    "delta_G_M_o": "ΔG·Mo",
    "abs_delta_G_abs_M_o": "|ΔG|·|Mo|",
}


def mass_label(scale: float) -> str:
    """A mass case as the paper names it: 0 -> "nominal", 0.27 -> "+27 %"."""
    return "nominal" if scale == 0 else f"{100 * scale:+g} %"


def _verdict(cert: dict[str, Any]) -> dict[str, Any]:
    spec, box = cert["spec"], cert["box"]
    c1, c2 = spec["uncertainty"]["mass"]
    q2 = spec["uncertainty"]["q2"]
    unc = (f"c1 = {pct(c1)}, c2 = {pct(c2)}: δm1 ∈ [{num(box['delta_m1'][0])}, {num(box['delta_m1'][1])}] kg, "
           f"δm2 ∈ [{num(box['delta_m2'][0])}, {num(box['delta_m2'][1])}] kg, for q2 ∈ [{angle(q2[0])}, "
           f"{angle(q2[1])}] rad")
    rows = []
    for f, xi in cert["xi"].items():
        mu = cert.get("max_uncertainty", {}).get(f, {})
        rows.append([f, flag(_yn(xi["m_matrix"]["holds"]), xi["m_matrix"]["holds"]),
                     flag(_yn(xi["tau"]["m_matrix"]["holds"]), xi["tau"]["m_matrix"]["holds"]),
                     *(maximum_text(mu, k, pct) if mu else pct(None)
                       for k in ("uniform", "uniform_tau", "incremental"))])
    return {
        "kind": "verdict",
        "status": cert["verdict"],
        "label": VERDICT_LABEL[cert["verdict"]],
        "reason": cert["verdict_reason"],
        "uncertainty": unc,
        "formulation": _formulations(cert),
        "table": table("tab-verdict", "Feasibility at this box and maximal uncertainty, by formulation",
                       ["Formulation", "ξ M-matrix", "τI - B M-matrix", "Max uniform c", "Max uniform c (τ)",
                        "Incremental (paper)"], rows),
    }


def _formulations(cert: dict[str, Any]) -> str:
    """Which formulations certify the box, and which one the gains use."""
    xi = cert["xi"]
    plain = [f for f, x in xi.items() if x["m_matrix"]["holds"]]
    tau = [f for f, x in xi.items() if x["tau"]["m_matrix"]["holds"]]
    return (f"ξ an M-matrix for: {', '.join(plain) or 'none'}; τI - B an M-matrix for: {', '.join(tau) or 'none'}; "
            f"gains use: {gains_label(cert)}")


def _yn(v: bool | None) -> str:
    return "yes" if v is True else "no" if v is False else "undecided"


def _design(cert: dict[str, Any]) -> list[dict[str, Any]]:
    spec, pp, bounds = cert["spec"], cert["paper_procedure"], cert["bounds"]
    arm, unc, ctl = spec["arm"], spec["uncertainty"], spec["controller"]
    g = cert["gains"]
    rows = [
        ["M̃1, M̃2 (nominal masses)", "10 kg, 1 kg", f"{arm['masses'][0]:g} kg, {arm['masses'][1]:g} kg"],
        ["L1, L2", "1 m", f"{arm['lengths'][0]:g} m, {arm['lengths'][1]:g} m"],
        ["δm1", "0.27 M̃1", f"|δm1| ≤ {unc['mass'][0]:g} M̃1"],
        ["δm2", "0.27 M̃2", f"|δm2| ≤ {unc['mass'][1]:g} M̃2"],
        ["q2 range of the bounds", "[0, π] (step 2)", f"[{angle(unc['q2'][0])}, {angle(unc['q2'][1])}] rad"],
        ["λ1, λ2", "5", ", ".join(f"{v:g}" for v in ctl["lambda"])],
        ["η1, η2", "0.01", ", ".join(f"{v:g}" for v in ctl["eta"])],
        ["tanh slope (eq 26)", "1000", f"{ctl['tanh_slope']:g}"],
        ["boundary layer δ, τ = tanh(slope·δ)", "-", f"δ = {g['boundary_layer']:g}, τ = {num(g['tau'], 6)}"],
        ["formulation of the gains", "paper", gains_label(cert)],
        ["G = Mo⁻¹ (q2 = π/2)", {"m": [["12", "1"], ["1", "1"]], "sup": "-1"},
         {**mat(_mo_half_pi(cert)), "sup": "-1"}],
        ["ΔG (paper's procedure)", mat(PAPER_TABLE1["delta_G"]), mat(pp["delta_G"])],
        ["sup |ΔG| over the box (sound)", "-", mat(bounds["delta_G"]["upper"])],
        ["|M⁻¹| (paper's procedure)", mat(PAPER_TABLE1["M_inv_abs"]), mat(pp["M_inv_abs"])],
        ["sup |M⁻¹| over the box (sound)", "-", mat(bounds["M_inv"]["upper"])],
    ]
    traj_rows = []
    for t in spec["trajectory"]:
        shape = (f"radius {t['radius']:g} m" if t["kind"] == "circle"
                 else f"length {t['length']:g} m, width {t['width']:g} m")
        traj_rows.append([t["name"], t["kind"], f"({t['center'][0]:g}, {t['center'][1]:g}) m", shape,
                          f"{t['tf']:g} s", f"({t['start'][0]:g}, {t['start'][1]:g}) m", t["elbow"]])
    return [
        para("The design under analysis, beside the paper's Table I. The paper's procedure evaluates ΔG with Mo "
             "frozen at q2 = π/2 at the maximiser of ‖ΔG‖₂; the sound suprema are entrywise over the whole box, "
             "with Mo at the same q2."),
        table("tab-design", "The design (analogue of the paper's Table I)", ["Parameter", "Paper (Table I)",
                                                                             "This analysis"], rows),
        table("tab-traj", "References (analogue of the paper's Table II)",
              ["Name", "Kind", "Centre", "Shape", "t_f", "Start", "Elbow"], traj_rows),
    ]


def _mo_half_pi(cert: dict[str, Any]) -> list[list[float]]:
    """Mo at q2 = π/2 from the spec (point masses: m11 = L1²(M1+M2) + L2²M2, m12 = m22 = L2²M2)."""
    (L1, L2), (M1, M2) = cert["spec"]["arm"]["lengths"], cert["spec"]["arm"]["masses"]
    return [[L1**2 * (M1 + M2) + L2**2 * M2, L2**2 * M2], [L2**2 * M2, L2**2 * M2]]


def _bounds(cert: dict[str, Any]) -> list[dict[str, Any]]:
    box = cert["box"]
    blocks = [para(f"Box: δm1 ∈ [{num(box['delta_m1'][0], 6)}, {num(box['delta_m1'][1], 6)}] kg, "
                   f"δm2 ∈ [{num(box['delta_m2'][0], 6)}, {num(box['delta_m2'][1], 6)}] kg, "
                   f"q2 ∈ [{num(box['q2'][0], 6)}, {num(box['q2'][1], 6)}] rad (outward rounded). Upper: a sound "
                   "bound on the supremum of |entry| over the box; lower: the value attained at the witness "
                   "(δm1 [kg], δm2 [kg], q2 [rad]); gap = upper - lower.")]
    rows = []
    for name, b in cert["bounds"].items():
        if name == "delta_G_norm2":
            continue
        for i, j in _ENTRIES:
            rows.append([_BOUND_TITLE.get(name, name), f"{i + 1}{j + 1}", num(b["upper"][i][j], 7),
                         num(b["lower"][i][j], 7), sci(b["gap"][i][j]), vec(b["witness"][i][j]),
                         b["status"][i][j]])
    n2 = cert["bounds"]["delta_G_norm2"]
    rows.append(["‖ΔG‖₂", "-", num(n2["upper"], 7), num(n2["lower"], 7), sci(n2["gap"]), vec(n2["witness"]),
                 n2["status"]])
    blocks.append(table("tab-bounds", "Worst-case bounds over the box, entry by entry",
                        ["Quantity", "Entry", "Upper", "Lower", "Gap", "Witness", "Status"], rows))
    xi_rows = []
    for f, xi in cert["xi"].items():
        mm, tm, pd = xi["m_matrix"], xi["tau"]["m_matrix"], xi["symmetric_pd"]
        xi_rows.append([f, mat(xi["B"]), mat(xi["matrix"]), flag(_yn(mm["holds"]), mm["holds"]),
                        vec(mm["x"], 6), mm["status"], num(pd["margin"]) if pd["margin"] is not None else "-",
                        flag(_yn(tm["holds"]), tm["holds"]), vec(tm["x"], 6) if tm.get("x") else "-"])
    blocks.append(para("ξ = I - B for each formulation: paper B = |ΔG|·|Mo| with the entrywise sups; separated "
                       "B = sup|ΔG|·sup|Mo|; product B = sup |ΔG·Mo|. ξ⁻¹ ≥ 0 (feasible gains) holds iff some "
                       "x > 0 has ξx > 0 (ξ a nonsingular M-matrix); the PD margin is λmin of (ξ + ξᵀ)/2. "
                       f"With the smoothed law the condition is on τI - B, τ = {num(cert['gains']['tau'], 6)}."))
    blocks.append(table("tab-xi", "ξ of each formulation with its M-matrix certificate x and PD margin",
                        ["Formulation", "B", "ξ = I - B", "M-matrix", "x", "Status", "PD margin",
                         "τI - B M-matrix", "x (τ)"], xi_rows))
    g_rows = []
    for f, gf in cert["gains"]["formulations"].items():
        g_rows.append([f, mat(gf["matrix"]), mat(gf["inverse"]), flag(_yn(gf["feasible"]), gf["feasible"])])
    blocks.append(table("tab-gains", "Gain law K = (τI - B)⁻¹ |φ̂| by formulation",
                        ["Formulation", "τI - B", "(τI - B)⁻¹", "Feasible"], g_rows,
                        note=cert["gains"].get("guarantee", "")))
    return blocks


def _uncertainty(cert: dict[str, Any]) -> list[dict[str, Any]]:
    if "max_uncertainty" not in cert:
        return [para("Not computed: the certificate was made without the maximal-uncertainty search.")]
    rows = []
    for f, mu in cert["max_uncertainty"].items():
        rows.append([f, *(maximum_text(mu, k, pct) for k in ("uniform", "uniform_tau", "incremental")),
                     frontier_text(mu)])
    return [
        para("Uniform: the largest c with c1 = c2 = c certified; incremental: the paper's three-step procedure "
             "(‖ΔG‖₂ with Mo at π/2, then ξ symmetric PD); frontier: certified (c1, c2) pairs. "
             "“≥ c (undecided above)”: c is certified, but the search above it met a box that could be neither "
             "certified nor refuted, so the maximum may be larger."),
        table("tab-maxunc", "Maximal uncertainty by formulation",
              ["Formulation", "Uniform c", "Uniform c (τ)", "Incremental", "Frontier points"], rows),
        {"kind": "figure", "name": "frontier",
         "caption": "Certified (c1, c2) frontier of each formulation; the paper's 27 % is marked"},
    ]


def _floor(metrics: dict[str, Any], run: dict[str, Any], reading: str = "INU") -> float | None:
    """The torque floor of a run in one INU reading: the reference entry of its trajectory (and mass case)."""
    best = None
    for ref in metrics["reference"]:
        if ref.get("trajectory") != run["trajectory"]:
            continue
        if "mass_scale" in ref and ref["mass_scale"] != run["mass_scale"]:
            continue
        best = ref.get(reading)
    return best


def _paper_table3(sim: SimData) -> list[dict[str, Any]]:
    """The paper's Table III as printed beside the measured runs of the same reference and mass case."""
    runs = {m["controller"]: m for m in sim.run_meta()
            if m["trajectory"] == TABLE3["trajectory"] and m["mass_scale"] == TABLE3["mass_scale"]}
    rows = []
    for ctl, printed in TABLE3["controllers"].items():
        m = runs.get(ctl, {})
        floors = {k: _floor(sim.metrics, m, k) if m else None for k in ("INU", "INU_L2")}
        rows.append([ctl, f"{printed['INE']:g}", num(m.get("INE")), f"{printed['INU']:g}", num(m.get("INU")),
                     num(floors["INU"]), num(m.get("INU_L2")), num(floors["INU_L2"]), f"{printed['peak']:g}",
                     num(max(m["peak_torque"])) if m else "-"])
    return [
        para(f"The paper's Table III as printed beside this analysis ({TABLE3['trajectory']}, nominal masses: "
             "the paper names no reference; it discusses the table with the first scenario). INU is given in two "
             "readings with the torque floor of each: ∫‖u‖₂ dt, the paper's definition read literally, and the "
             "signal 2-norm (∫‖u‖₂² dt)^½. Nothing is tuned to the printed numbers."),
        table("tab-table3", "The paper's Table III beside the measured runs", [
            "Controller", "INE (paper)", "INE", "INU (paper)", "∫‖u‖₂ dt", "Floor", "(∫‖u‖₂² dt)^½", "Floor",
            "Peak (paper)", "Peak"], rows),
    ]


def _tag(t: Any) -> str:
    return "never" if t is None else num(t, 3)


def has_gains(cert: dict[str, Any]) -> bool:
    """Whether the proposed controller can run: a formulation is chosen (the verdict's, or the spec's) and its
    gains are feasible."""
    g = cert["gains"]
    f = g["default_formulation"]
    return f is not None and bool(g["formulations"][f]["feasible"])


def gains_label(cert: dict[str, Any]) -> str:
    """Which gains the proposed controller uses, in words."""
    g = cert["gains"]
    f = g["default_formulation"]
    if f is None:
        return "none: not certified, so the proposed controller is not run"
    if f == g["decided_by"]:
        return f"{f} (the formulation that decided the verdict)"
    return f"{f} (named in the spec; the verdict was decided by {g['decided_by'] or 'none'})"


def _simulation(cert: dict[str, Any], sim: SimData | None, trajectories: list[str]) -> list[dict[str, Any]]:
    if sim is None:
        if cert["gains"]["default_formulation"] is not None and not has_gains(cert):
            return [para(f"No simulation: the gains of the {cert['gains']['default_formulation']} formulation are "
                         "infeasible for this box, so the proposed controller cannot be run.")]
        return [para("No simulation was given.")]
    rows = []
    order = {"proposed": 0, "componentwise": 1, "vector": 2}
    metas = sorted(sim.run_meta(), key=lambda m: (trajectories.index(m["trajectory"])
                                                  if m["trajectory"] in trajectories else 99,
                                                  order.get(m["controller"], 9), m["mass_scale"] != 0,
                                                  -m["mass_scale"]))
    for m in metas:
        floor = _floor(sim.metrics, m)
        ratio = m["INU"] / floor if floor else None
        rows.append([m["trajectory"], m["controller"], mass_label(m["mass_scale"]),
                     box_label(m), num(m["INE"]), num(m["INU"]), num(floor),
                     num(ratio), num(m["peak_torque"][0]), num(m["peak_torque"][1]),
                     f"{_tag(m['reach_time'][0])}, {_tag(m['reach_time'][1])}",
                     flag(str(m["reachability_violations"]),
                          m["reachability_violations"] == 0 if m["in_certified_box"] else None)])
    inside = [m for m in sim.run_meta() if m["in_certified_box"] and m["controller"] == "proposed"]
    v = sum(m["reachability_violations"] for m in inside)
    reach = (f"Reachability check: over the {len(inside)} runs of the proposed controller inside the certified "
             f"box, {v} samples violate s_i·ṡ_i ≤ -η_i|s_i| where |s_i| ≥ δ.")
    skipped = [para(f"{name}: {why}.") for name, why in sim.metrics.get("skipped", {}).items()]
    blocks = [
        *skipped,
        para(f"Gains of the proposed controller: {gains_label(cert)}."),
        para("INE = ∫‖e‖ dt [rad·s]; INU = ∫‖u‖ dt [N·m·s]; floor: the INU of the exact inverse-dynamics "
             "torque M(r) r̈ + N(r, ṙ) along the reference with nominal masses; reach: the first time |s_i| "
             "≤ δ [s]; violations: samples where the reaching condition fails outside the boundary layer."),
        table("tab-sim", "Simulation (analogue of the paper's Table III) for every controller, reference and mass "
              "case", ["Reference", "Controller", "Masses", "In box", "INE", "INU", "Floor", "INU/floor",
                       "Peak |u1|", "Peak |u2|", "Reach t1, t2", "Violations"], rows),
        para(reach),
    ]
    if is_paper_design(spec_from_dict(cert["spec"])):
        blocks += _paper_table3(sim)
    for name, caption in FIGURE_CAPTIONS:
        blocks.append({"kind": "figure", "name": name, "caption": caption})
    return blocks


FIGURE_CAPTIONS = (
    ("path", "End-effector path, desired and actual, proposed controller, three mass cases (analogue of Fig 2)"),
    ("error", "Joint tracking errors e = q - r (analogue of Fig 3)"),
    ("torque", "Control torques u (analogue of Fig 4)"),
    ("sliding", "Sliding variables s = ė + λe (analogue of Fig 5)"),
    ("gain", "Controller gains K (analogue of Fig 6)"),
)


def _provenance(cert: dict[str, Any], sim: SimData | None, command: str, versions: dict[str, str]
                ) -> list[dict[str, Any]]:
    ok = cert["sha256"] == certificate_hash(cert)
    rows = [["spec sha256", cert["spec_sha256"]],
            ["certificate sha256", flag(cert["sha256"] + (" (matches its content)" if ok else " (MISMATCH)"), ok)],
            ["schema version", cert["schema_version"]]]
    if sim is not None:
        rows.append(["simulation", f"{len(sim.run_meta())} runs; metrics for certificate "
                                   f"{sim.metrics['certificate_sha256'][:16]}..."])
    soft = dict(cert["software"])
    soft.update(versions)
    rows += [[k, str(v)] for k, v in sorted(soft.items())]
    return [table("tab-prov", "Provenance", ["Item", "Value"], rows),
            {"kind": "code", "text": command}]


def build_content(cert: dict[str, Any], sim: SimData | None, command: str, versions: dict[str, str]
                  ) -> dict[str, Any]:
    """The whole report as data: ``{"title", "subtitle", "sections": [{"id", "title", "blocks"}]}``."""
    trajectories = [t["name"] for t in cert["spec"]["trajectory"]]
    claims = paper_claims(cert, sim)
    sections = [
        ("verdict", "Verdict", [_verdict(cert)]),
        ("design", "The design", _design(cert)),
        ("bounds", "Bounds", _bounds(cert)),
        ("uncertainty", "Maximal uncertainty", _uncertainty(cert)),
        ("simulation", "Simulation", _simulation(cert, sim, trajectories)),
        ("paper", "The paper and this analysis", [
            para("Each statement of the paper that this analysis checked, with what was found; every finding is "
                 "computed from the model, the certificate and the simulation of this report."),
            table("tab-claims", "The paper's claims and equations, checked",
                  ["Item", "The paper", "This analysis", "Finding"], claims, widths=[3, 4, 7, 4])]),
        ("provenance", "Provenance", _provenance(cert, sim, command, versions)),
    ]
    return {
        "title": "Verification report: component-wise sliding-mode control of a two-link arm",
        "subtitle": f"spec {cert['spec_sha256'][:12]} · certificate {cert['sha256'][:12]}",
        "verdict": cert["verdict"],
        "sections": [{"id": i, "title": t, "blocks": b} for i, t, b in sections],
    }


def number_blocks(content: dict[str, Any], figures: set[str]) -> dict[str, Any]:
    """Drop figures that were not drawn and number tables and figures in reading order (as typst does)."""
    n_tab = n_fig = 0
    for sec in content["sections"]:
        kept = []
        for b in sec["blocks"]:
            if b["kind"] == "figure":
                if b["name"] not in figures:
                    continue
                n_fig += 1
                b["number"] = n_fig
            tab = b["table"] if b["kind"] == "verdict" else b if b["kind"] == "table" else None
            if tab is not None:
                n_tab += 1
                tab["number"] = n_tab
            kept.append(b)
        sec["blocks"] = kept
    return content
