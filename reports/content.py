"""The report's content as plain data: sections of paragraphs, numbered tables and figures.

Both outputs (HTML and PDF) are laid out from this one structure, so they carry the same strings. Figures are
referred to by name; :mod:`reports.figures` draws them.

Every section is about the arm of the certificate, for any number of joints n: n×n matrices, per-joint columns,
one figure panel per joint. Two certificate layouts are read: the two-link engine's (box δm1, δm2, q2; maximal
uncertainty c in the mass plane) and the n-link engine's (``model = "chain"``: q ranges and a parameter box;
the robust margin, a scale of the whole box). What is about the paper alone (Table I and Table III beside ours,
the errata and claims) comes from :mod:`reports.paper`, and only for the paper's design.
"""

from __future__ import annotations

import re
from typing import Any

from reports.data import SimData, case_label, mass_label, n_joints, torque_floor_of
from reports.fmt import angle, flag, mat, num, para, pct, sci, table, vec
from reports.paper import paper_design, paper_section, paper_table3
from sim.metrics import box_label
from verify.certificate import certificate_hash, frontier_text, maximum_text
from verify.chain import parameter_names
from verify.paper import is_paper_design
from verify.spec import spec_from_dict

__all__ = ["VERDICT_LABEL", "build_content", "has_gains", "gains_label", "number_blocks", "mass_label",
           "margin_text", "is_chain", "figure_captions"]

VERDICT_LABEL = {"certified": "Certified", "not_certified": "Not certified", "undecided": "Undecided"}
_BOUND_TITLE = {
    "delta_G": "ΔG = M⁻¹ - Mo⁻¹ (Mo at the same q2)",
    "M_inv": "M⁻¹ = (Mo + δM)⁻¹",
    "delta_G_M_o": "ΔG·Mo",
    "abs_delta_G_abs_M_o": "|ΔG|·|Mo|",
}
_B_OF = {"paper": "|ΔG|·|Mo|", "separated": "sup|ΔG|·sup|Mo|", "product": "sup |ΔG·Mo|"}
# units of the inertial parameters of the n-link engine (verify.chain.parameter_names)
_UNIT = {"m": "kg", "I": "kg·m²"}


def is_chain(cert: dict[str, Any]) -> bool:
    """True for a certificate of the n-link engine (q ranges and a parameter box)."""
    return cert.get("model") == "chain"


def _yn(v: bool | None) -> str:
    return "yes" if v is True else "no" if v is False else "undecided"


def _joints(n: int, sym: str) -> str:
    return ", ".join(f"{sym}{i + 1}" for i in range(n))


def _values(v: Any, unit: str = "") -> str:
    return ", ".join(f"{x:g}" for x in v) + (f" {unit}" if unit else "")


def margin_text(entry: dict[str, Any]) -> str:
    """The robust margin of one formulation as printed: a certified scale of the whole box, marked
    ``≥ … (undecided above)`` when the next scale probed was undecided (the margin may be larger)."""
    m, status = entry["margin"], entry["above_status"]
    if m is None:
        return f"- ({status})"
    if status == "undecided":
        return f"≥ {num(m, 3)} (undecided above)"
    if status == "refuted":
        return f"{num(m, 3)} (refuted at {num(entry['above'], 3)})"
    if status == "limit":
        return f"{num(m, 3)} (the largest box: a mass would reach 0 beyond)"
    return f"{num(m, 3)} ({status})"


# --- verdict ---------------------------------------------------------------------------------------------------
def _uncertainty_summary(cert: dict[str, Any]) -> str:
    """One line of what the certificate covers."""
    spec, box = cert["spec"], cert["box"]
    if not is_chain(cert):
        c1, c2 = spec["uncertainty"]["mass"]
        q2 = spec["uncertainty"]["q2"]
        return (f"c1 = {pct(c1)}, c2 = {pct(c2)}: δm1 ∈ [{num(box['delta_m1'][0])}, {num(box['delta_m1'][1])}] "
                f"kg, δm2 ∈ [{num(box['delta_m2'][0])}, {num(box['delta_m2'][1])}] kg, for q2 ∈ "
                f"[{angle(q2[0])}, {angle(q2[1])}] rad")
    p = box["parameters"]
    unc = spec["uncertainty"]
    parts = [f"{name} = {num(nom)} ± {num(r)}" for name, nom, r in zip(p["names"], p["nominal"], p["radius"],
                                                                          strict=True)]
    if any(unc.get("friction", [])):
        parts.append(f"friction b, f ± {_values([100 * c for c in unc['friction']])} %")
    if any(unc.get("disturbance", [])):
        parts.append(f"|d| ≤ ({_values(unc['disturbance'])}) N·m")
    qs = "; ".join(f"q{k + 2} ∈ [{angle(lo)}, {angle(hi)}]" for k, (lo, hi) in enumerate(box["q"]))
    return ", ".join(parts) + f"; for {qs} rad"


def _known(cert: dict[str, Any]) -> str | None:
    """What an undecided certificate still tells, with the safe side of each number said."""
    if cert["verdict"] != "undecided":
        return None
    if cert["sha256"] is None:
        return ("nothing is certified and nothing refuted: no sound upper bound is finite within the bound budget, "
                "so no certificate was written and the proposed controller has no gains; the design, the box and "
                "the baselines' runs follow")
    text = ("the upper bounds are sound (no parameter point in the box exceeds them) but too loose to certify; the "
            "lower bounds are attained at the witnesses; neither ξ nor τI - B is proved or refuted an M-matrix")
    mu = cert.get("max_uncertainty", {})
    if is_chain(cert) and mu:
        text += "; certified margins (safe lower ends): " + ", ".join(f"{f} {margin_text(e)}" for f, e in mu.items())
    elif mu:
        text += "; certified uniform c (safe lower ends): " + ", ".join(
            f"{f} {maximum_text(e, 'uniform', pct)}" for f, e in mu.items())
    return text


def _verdict(cert: dict[str, Any]) -> dict[str, Any]:
    rows = []
    chain = is_chain(cert)
    for f, xi in cert["xi"].items():
        mu = cert.get("max_uncertainty", {}).get(f, {})
        if chain:
            extra = [margin_text(mu) if mu else "-", num(mu.get("above"), 3) if mu else "-",
                     mu.get("above_status", "-") if mu else "-"]
        else:
            extra = [maximum_text(mu, k, pct) if mu else pct(None) for k in ("uniform", "uniform_tau", "incremental")]
        rows.append([f, _holds(cert, xi["m_matrix"]["holds"]), _holds(cert, xi["tau"]["m_matrix"]["holds"]), *extra])
    if not rows:  # no certificate: no formulation was decided
        rows = [[f, flag("undecided", None), flag("undecided", None), "-", "-", "-"] for f in ("product", "separated")]
    header = (["Formulation", "ξ M-matrix", "τI - B M-matrix", "Margin (scale of the box)", "Next scale probed",
               "Its outcome"] if chain else
              ["Formulation", "ξ M-matrix", "τI - B M-matrix", "Max uniform c", "Max uniform c (τ)",
               "Incremental (paper)"])
    title = ("Feasibility at this box and robust margin, by formulation" if chain else
             "Feasibility at this box and maximal uncertainty, by formulation")
    return {
        "kind": "verdict",
        "status": cert["verdict"],
        "label": VERDICT_LABEL[cert["verdict"]],
        "reason": cert["verdict_reason"],
        "uncertainty": _uncertainty_summary(cert),
        "formulation": _formulations(cert),
        "known": _known(cert),
        "table": table("tab-verdict", title, header, rows),
    }


def _holds(cert: dict[str, Any], holds: bool | None) -> dict[str, str]:
    """Whether a matrix is an M-matrix, with the sound upper bounds; in an undecided certificate a "no" is not a
    refutation (the bounds are only too loose), so it is not flagged as one."""
    if holds is False and cert["verdict"] == "undecided":
        return flag("no with the upper bounds (not refuted)", None)
    return flag(_yn(holds), holds)


def _formulations(cert: dict[str, Any]) -> str:
    """Which formulations certify the box, and which one the gains use."""
    xi = cert["xi"]
    plain = [f for f, x in xi.items() if x["m_matrix"]["holds"]]
    tau = [f for f, x in xi.items() if x["tau"]["m_matrix"]["holds"]]
    return (f"ξ an M-matrix for: {', '.join(plain) or 'none'}; τI - B an M-matrix for: {', '.join(tau) or 'none'}; "
            f"gains use: {gains_label(cert)}")


# --- the design ------------------------------------------------------------------------------------------------
def _arm_rows(spec: dict[str, Any]) -> list[list[Any]]:
    """One row per link: length, mass, centre of mass, inertia, friction (either spec layout)."""
    arm = spec["arm"]
    links = arm.get("link") or [{"length": L, "mass": m} for L, m in zip(arm["lengths"], arm["masses"], strict=True)]
    rows = []
    for i, k in enumerate(links):
        com = k.get("com")
        rows.append([f"link {i + 1}", f"{k['length']:g}", f"{k['mass']:g}",
                     f"{k['length']:g} (point mass at the end)" if com is None else f"{com:g}",
                     f"{k.get('inertia', 0.0):g}", f"{k.get('viscous', 0.0):g}", f"{k.get('coulomb', 0.0):g}"])
    return rows


def _uncertain_rows(cert: dict[str, Any]) -> list[list[Any]]:
    """Every uncertain quantity with its nominal value and ± range, as the certificate's box has it."""
    spec, box = cert["spec"], cert["box"]
    unc = spec["uncertainty"]
    rows = []
    if is_chain(cert):
        p = box["parameters"]
        for name, nom, r in zip(p["names"], p["nominal"], p["radius"], strict=True):
            unit = "kg" if name == "m_payload" else _UNIT[name[0]]
            rows.append([name, num(nom, 6), f"± {num(r, 6)} ({pct(r / nom if nom else None, 1)})",
                         f"[{num(nom - r, 6)}, {num(nom + r, 6)}]", unit])
    else:
        for i, key in enumerate(("delta_m1", "delta_m2")):
            nom = spec["arm"]["masses"][i]
            lo, hi = box[key]
            rows.append([f"m{i + 1}", num(nom, 6), f"± {pct(unc['mass'][i], 1)}", f"[{num(nom + lo, 6)}, "
                         f"{num(nom + hi, 6)}]", "kg"])
    links = spec["arm"].get("link", [])
    for i, c in enumerate(unc.get("friction", [])):
        for sym, key, unit in (("b", "viscous", "N·m·s/rad"), ("f", "coulomb", "N·m")):
            nom = links[i].get(key, 0.0) if i < len(links) else 0.0
            if c and nom:
                rows.append([f"{sym}{i + 1}", num(nom, 6), f"± {num(c * nom, 6)} ({pct(c, 1)})",
                             f"[{num(nom * (1 - c), 6)}, {num(nom * (1 + c), 6)}]", unit])
    for i, d in enumerate(unc.get("disturbance", [])):
        if d:
            rows.append([f"d{i + 1}(t)", "0", f"|d{i + 1}| ≤ {num(d, 6)}", f"[{num(-d, 6)}, {num(d, 6)}]", "N·m"])
    qs = box["q"] if is_chain(cert) else [box["q2"]]
    for k, (lo, hi) in enumerate(qs):
        rows.append([f"q{k + 2}", "-", "range of the bounds", f"[{angle(lo)}, {angle(hi)}]", "rad"])
    return rows


def _controller_rows(cert: dict[str, Any]) -> list[list[Any]]:
    ctl, g = cert["spec"]["controller"], cert["gains"]
    n = len(ctl["lambda"])
    return [[_joints(n, "λ"), _values(ctl["lambda"], "1/s")], [_joints(n, "η"), _values(ctl["eta"], "rad/s²")],
            ["tanh slope (eq 26)", f"{ctl['tanh_slope']:g}"],
            ["boundary layer δ, τ = tanh(slope·δ)", f"δ = {g['boundary_layer']:g}, τ = {num(g['tau'], 6)}"],
            ["formulation of the gains", gains_label(cert)]]


def _field(v: Any) -> str:
    """A spec value as printed: numbers to 4 significant digits (multiples of π/2 named), lists in parentheses."""
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_field(x) for x in v) + ")"
    if isinstance(v, float):
        named = angle(v)
        return named if "π" in named or named == "0" else f"{v:.4g}"
    return str(v)


def _trajectory_table(spec: dict[str, Any]) -> dict[str, Any]:
    """The references: the paper's columns for circles and figure-8s, every field otherwise."""
    trajs = spec["trajectory"]
    paper_keys = {"name", "kind", "center", "tf", "start", "radius", "length", "width", "elbow"}
    if all(t["kind"] in ("circle", "figure8") and {k for k, v in t.items() if v is not None} <= paper_keys
           for t in trajs):
        rows = []
        for t in trajs:
            shape = (f"radius {t['radius']:g} m" if t["kind"] == "circle"
                     else f"length {t['length']:g} m, width {t['width']:g} m")
            rows.append([t["name"], t["kind"], f"({t['center'][0]:g}, {t['center'][1]:g}) m", shape,
                         f"{t['tf']:g} s", f"({t['start'][0]:g}, {t['start'][1]:g}) m", t["elbow"]])
        return table("tab-traj", "References (analogue of the paper's Table II)",
                     ["Name", "Kind", "Centre", "Shape", "t_f", "Start", "Elbow"], rows)
    joint_space = ("quintic", "sines")  # no inverse kinematics: the elbow branch does not apply
    rows = [[t["name"], t["kind"], f"{t['tf']:g} s",
             "; ".join(f"{k} = {_field(v)}" for k, v in t.items() if k not in ("name", "kind", "tf") and v is not None
                       and not (k == "elbow" and t["kind"] in joint_space))]
            for t in trajs]
    return table("tab-traj", "References", ["Name", "Kind", "t_f", "Parameters"], rows)


def _design(cert: dict[str, Any], paper: bool) -> list[dict[str, Any]]:
    spec = cert["spec"]
    traj = _trajectory_table(spec) if spec.get("trajectory") else para("No reference in the spec.")
    if paper:
        return [*paper_design(cert, gains_label(cert)), traj]
    arm = spec["arm"]
    n = n_joints(cert)
    payload = (arm.get("payload") or {}).get("mass", 0.0)
    plane = (f"a vertical plane, gravity {arm['gravity']:g} m/s² along -y" if arm.get("gravity")
             else "a horizontal plane (no gravity)")
    return [
        para(f"A planar arm of {n} revolute joints in {plane}" + (f", carrying a payload of {payload:g} kg at the "
                                                                  "tip" if payload else "") + "."),
        table("tab-arm", "The arm, base to tip", ["Link", "L [m]", "m [kg]", "Centre of mass r [m]",
                                                  "I about it [kg·m²]", "Viscous b [N·m·s/rad]",
                                                  "Coulomb f [N·m]"], _arm_rows(spec)),
        table("tab-unc", "What is uncertain: every parameter of the certified box", ["Parameter", "Nominal", "±",
                                                                                     "Range", "Unit"],
              _uncertain_rows(cert), note="The certificate covers every parameter point of this box at once, "
              "every disturbance signal within its bound and every configuration in the q ranges (q1 does not "
              "enter M)."),
        table("tab-ctl", "The controller", ["Parameter", "Value"], _controller_rows(cert)),
        traj,
    ]


# --- bounds, ξ, gains -------------------------------------------------------------------------------------------
def _bound_title(cert: dict[str, Any], name: str) -> str:
    title = _BOUND_TITLE.get(name, name)
    return title.replace("same q2", "same q") if is_chain(cert) else title


def _bound_entries(cert: dict[str, Any]) -> dict[str, Any]:
    """Two joints: every entry on its own row, with its witness."""
    rows = []
    for name, b in cert["bounds"].items():
        if name == "delta_G_norm2":
            continue
        for i in range(2):
            for j in range(2):
                rows.append([_bound_title(cert, name), f"{i + 1}{j + 1}", num(b["upper"][i][j], 7),
                             num(b["lower"][i][j], 7), sci(b["gap"][i][j]), vec(b["witness"][i][j]),
                             b["status"][i][j]])
    n2 = cert["bounds"].get("delta_G_norm2")
    if n2 is not None:
        rows.append(["‖ΔG‖₂", "-", num(n2["upper"], 7), num(n2["lower"], 7), sci(n2["gap"]), vec(n2["witness"]),
                     n2["status"]])
    return table("tab-bounds", "Worst-case bounds over the box, entry by entry",
                 ["Quantity", "Entry", "Upper", "Lower", "Gap", "Witness", "Status"], rows)


def _bound_matrices(cert: dict[str, Any]) -> dict[str, Any]:
    """n > 2 joints: each quantity as its upper (sound) and lower (attained) n×n matrices; the witnesses of the
    n² entries are in the certificate."""
    rows = []
    for name, b in cert["bounds"].items():
        upper, lower = b["upper"], b["lower"]
        rel = [(u - lo) / u for ru, rl in zip(upper, lower, strict=True) for u, lo in zip(ru, rl, strict=True) if u]
        status = [s for row in b["status"] for s in row]
        counts = ", ".join(f"{status.count(k)} {k}" for k in dict.fromkeys(status))
        rows.append([_bound_title(cert, name), mat(upper), mat(lower), num(max(rel, default=0.0), 3), counts])
    n = n_joints(cert)
    return table("tab-bounds", f"Worst-case bounds over the box: sound upper and attained lower, {n}×{n}",
                 ["Quantity", "Upper (sound)", "Lower (attained)", "Largest gap / upper", "Entries"], rows,
                 note="The witness of every entry (where the lower bound is attained) is in certificate.json, "
                      "bounds.<quantity>.witness; budget: the bound budget was spent before the tolerance.")


def _witness_coordinates(cert: dict[str, Any]) -> str:
    if is_chain(cert):
        qs = [f"q{k + 2} [rad]" for k in range(len(cert["box"]["q"]))]
        return ", ".join(qs + [f"δ{name}" for name in cert["box"]["parameters"]["names"]])
    return "δm1 [kg], δm2 [kg], q2 [rad]"


def _box_text(cert: dict[str, Any]) -> str:
    box = cert["box"]
    if is_chain(cert):
        p = box["parameters"]
        return (", ".join(f"δ{name} ∈ [{num(-r, 6)}, {num(r, 6)}]" for name, r in zip(p["names"], p["radius"],
                                                                                       strict=True))
                + ", " + ", ".join(f"q{k + 2} ∈ [{num(lo, 6)}, {num(hi, 6)}]" for k, (lo, hi) in enumerate(box["q"]))
                + " rad")
    return (f"δm1 ∈ [{num(box['delta_m1'][0], 6)}, {num(box['delta_m1'][1], 6)}] kg, "
            f"δm2 ∈ [{num(box['delta_m2'][0], 6)}, {num(box['delta_m2'][1], 6)}] kg, "
            f"q2 ∈ [{num(box['q2'][0], 6)}, {num(box['q2'][1], 6)}] rad")


def _bounds(cert: dict[str, Any]) -> list[dict[str, Any]]:
    n = n_joints(cert)
    if not cert["bounds"]:
        return [para(f"Box: {_box_text(cert)}. No sound bound: {cert['verdict_reason']}. Without a finite upper bound "
                     "of |ΔG·Mo| no ξ can be formed and no gain is sized.")]
    blocks = [para(f"Box: {_box_text(cert)} (outward rounded). Upper: a sound bound on the supremum of |entry| over "
                   "the box (the safe side); lower: the value attained at the witness "
                   f"({_witness_coordinates(cert)}); gap = upper - lower.")]
    if is_chain(cert):
        proof = cert["proof"]
        blocks.append(para(f"n-link engine: {proof['boxes']} boxes processed in {num(proof['seconds'], 3)} s; the "
                           f"proof partition has {len(proof['partition'].get('delta_pi', []))} boxes, each with its "
                           "enclosures (python -m verify.check re-proves them)."))
    blocks.append(_bound_entries(cert) if n == 2 else _bound_matrices(cert))
    xi_rows = []
    for f, xi in cert["xi"].items():
        mm, tm, pd = xi["m_matrix"], xi["tau"]["m_matrix"], xi["symmetric_pd"]
        xi_rows.append([f, mat(xi["B"]), mat(xi["matrix"]), _holds(cert, mm["holds"]),
                        vec(mm["x"], 6), mm["status"], num(pd["margin"]) if pd["margin"] is not None else "-",
                        _holds(cert, tm["holds"]), vec(tm["x"], 6) if tm.get("x") else "-"])
    kinds = "; ".join(f"{f} B = {_B_OF.get(f, f)}" for f in cert["xi"])
    blocks.append(para(f"ξ = I - B for each formulation, with the entrywise sups: {kinds}. ξ⁻¹ ≥ 0 (feasible "
                       "gains) holds iff some x > 0 has ξx > 0 (ξ a nonsingular M-matrix); the PD margin is λmin "
                       "of (ξ + ξᵀ)/2. "
                       f"With the smoothed law the condition is on τI - B, τ = {num(cert['gains']['tau'], 6)}."))
    blocks.append(table("tab-xi", "ξ of each formulation with its M-matrix certificate x and PD margin",
                        ["Formulation", "B", "ξ = I - B", "M-matrix", "x", "Status", "PD margin",
                         "τI - B M-matrix", "x (τ)"], xi_rows))
    g_rows = []
    for f, gf in cert["gains"]["formulations"].items():
        g_rows.append([f, mat(gf["matrix"], n=n), mat(gf["inverse"], n=n), flag(_yn(gf["feasible"]), gf["feasible"])])
    blocks.append(table("tab-gains", "Gain law K = (τI - B)⁻¹ |φ̂| by formulation",
                        ["Formulation", "τI - B", "(τI - B)⁻¹", "Feasible"], g_rows,
                        note=cert["gains"].get("guarantee", "")))
    return blocks


# --- maximal uncertainty / robust margin ------------------------------------------------------------------------
def _uncertainty(cert: dict[str, Any], paper: bool) -> list[dict[str, Any]]:
    if cert["sha256"] is None:
        return [para("Not computed: without a bound of the spec's box there is no margin to search.")]
    if "max_uncertainty" not in cert:
        return [para("Not computed: the certificate was made without the maximal-uncertainty search.")]
    if is_chain(cert):
        rows = [[f, margin_text(mu), num(mu["above"], 3), mu["above_status"],
                 ", ".join(f"{num(float(s), 4)}: {o}" for s, o in sorted(mu["probes"].items(),
                                                                        key=lambda kv: float(kv[0])))]
                for f, mu in cert["max_uncertainty"].items()]
        return [
            para("Robust margin: the largest factor s by which the whole inertial-parameter box (every radius "
                 "times s, about the nominal) stays certified, found by bisection to the tolerance. Friction and "
                 "the disturbance bound change the gains, not their existence, so they are not scaled. s ≥ 1: "
                 "the spec's box is certified with room to spare. “≥ s (undecided above)”: s is certified, but the "
                 "next scale probed could be neither certified nor refuted within the bound budget, so the margin "
                 "may be larger; “refuted at”: the attained values already fail there, the margin is exact to the "
                 "tolerance."),
            table("tab-maxunc", "Robust margin by formulation",
                  ["Formulation", "Margin", "Next scale", "Its outcome", "Probes (scale: outcome)"], rows),
            {"kind": "figure", "name": "margin",
             "caption": "Robust margin of each formulation: certified scale of the box (solid), the bracket to the "
                        "next scale probed (hatched), the spec's box at s = 1"},
        ]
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
         "caption": "Certified (c1, c2) frontier of each formulation" + ("; the paper's 27 % is marked" if paper
                                                                         else "; this spec's box is marked")},
    ]


# --- simulation -------------------------------------------------------------------------------------------------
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


def _run_order(sim: SimData, trajectories: list[str]) -> list[dict[str, Any]]:
    """Reference, then controller, then the case: the paper's mass cases nominal, +, -; other cases as run."""
    order = {"proposed": 0, "componentwise": 1, "vector": 2}
    metas = sim.run_meta()
    first = {id(m): k for k, m in enumerate(metas)}
    return sorted(metas, key=lambda m: (trajectories.index(m["trajectory"]) if m["trajectory"] in trajectories
                                        else 99, order.get(m["controller"], 9),
                                        (m["mass_scale"] != 0, -m["mass_scale"]) if "mass_scale" in m
                                        else (False, first[id(m)])))


def figure_controller(sim: SimData) -> str | None:
    """The controller whose runs the figures show: the proposed one, else the first that ran."""
    ctls = [m["controller"] for m in sim.run_meta()]
    return "proposed" if "proposed" in ctls else (ctls[0] if ctls else None)


def figure_captions(sim: SimData | None) -> tuple[tuple[str, str], ...]:
    """(name, caption) of the simulation's figures (one panel per joint and reference)."""
    ctl = figure_controller(sim) if sim is not None else "proposed"
    who = f"{ctl} controller" + ("" if ctl == "proposed" else " (the proposed controller did not run)")
    labels = {case_label(m) for m in sim.run_meta() if m["controller"] == ctl} if sim is not None else set()
    count = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five"}.get(len(labels), str(len(labels)))
    kind = "mass" if sim is not None and all("mass_scale" in m for m in sim.run_meta()) else "parameter"
    return (
        ("path", f"End-effector path, desired and actual, {who}, {count} {kind} cases (analogue of Fig 2)"),
        ("error", "Joint tracking errors e = q - r (analogue of Fig 3)"),
        ("torque", "Control torques u (analogue of Fig 4)"),
        ("sliding", "Sliding variables s = ė + λe (analogue of Fig 5)"),
        ("gain", "Controller gains K (analogue of Fig 6)"),
    )


def _simulation(cert: dict[str, Any], sim: SimData | None, trajectories: list[str], paper: bool
                ) -> list[dict[str, Any]]:
    if sim is None:
        if cert["gains"]["default_formulation"] is not None and not has_gains(cert):
            return [para(f"No simulation: the gains of the {cert['gains']['default_formulation']} formulation are "
                         "infeasible for this box, so the proposed controller cannot be run.")]
        return [para("No simulation was given.")]
    n = n_joints(cert)
    rows = []
    for m in _run_order(sim, trajectories):
        floor = torque_floor_of(sim.metrics, m)
        ratio = m["INU"] / floor if floor else None
        rows.append([m["trajectory"], m["controller"], case_label(m), box_label(m), num(m["INE"]), num(m["INU"]),
                     num(floor), num(ratio), *(num(v) for v in m["peak_torque"]),
                     ", ".join(_tag(t) for t in m["reach_time"]),
                     flag(str(m["reachability_violations"]),
                          m["reachability_violations"] == 0 if m["in_certified_box"] else None)])
    inside = [m for m in sim.run_meta() if m["in_certified_box"] and m["controller"] == "proposed"]
    v = sum(m["reachability_violations"] for m in inside)
    reach = (f"Reachability check: over the {len(inside)} runs of the proposed controller inside the certified "
             f"box, {v} samples violate s_i·ṡ_i ≤ -η_i|s_i| where |s_i| ≥ δ." if inside else
             "Reachability check: no run of the proposed controller inside the certified box, so nothing the "
             "certificate claims is tested here; the baselines' violations are measured, not claimed.")
    skipped = [para(f"{name}: {why}.") for name, why in sim.metrics.get("skipped", {}).items()]
    blocks = [*skipped, para(f"Gains of the proposed controller: {gains_label(cert)}.")]
    excursions = _excursions_table(sim)
    if excursions is not None:
        blocks.append(excursions)
    cases = _cases_table(sim)
    if cases is not None:
        blocks.append(cases)
    floor_text = ("M(r) r̈ + N(r, ṙ) along the reference with nominal masses" if paper or not is_chain(cert) else
                  "M(r) r̈ + N(r, ṙ) + g(r) + F(ṙ) along the reference with the nominal parameters")
    case_col = "Masses" if all("mass_scale" in m for m in sim.run_meta()) else "Case"
    blocks += [
        para(f"INE = ∫‖e‖ dt [rad·s]; INU = ∫‖u‖ dt [N·m·s]; floor: the INU of the exact inverse-dynamics torque "
             f"{floor_text}; reach: the first time |s_i| ≤ δ [s]; violations: samples where the reaching condition "
             "fails outside the boundary layer."),
        table("tab-sim", f"Simulation (analogue of the paper's Table III) for every controller, reference and "
              f"{'mass' if case_col == 'Masses' else 'parameter'} case",
              ["Reference", "Controller", case_col, "In box", "INE", "INU", "Floor", "INU/floor",
               *(f"Peak |u{j + 1}|" for j in range(n)), f"Reach {_joints(n, 't')}", "Violations"], rows),
        para(reach),
    ]
    if paper:
        blocks += paper_table3(sim)
    for name, caption in figure_captions(sim):
        blocks.append({"kind": "figure", "name": name, "caption": caption})
    return blocks


def _excursions_table(sim: SimData) -> dict[str, Any] | None:
    """Where a reference leaves the certified q ranges (``reference[].q_range_excursions`` of metrics.json): the
    runs along it are not covered by the certificate there."""
    rows = [[ref["trajectory"], f"q{e['joint']}", f"[{angle(e['range'][0])}, {angle(e['range'][1])}]",
             f"{num(e['t_first'], 3)} to {num(e['t_last'], 3)}", pct(e["share"], 1), num(e["worst"], 3)]
            for ref in sim.metrics["reference"] for e in ref.get("q_range_excursions") or []]
    if not rows:
        return None
    return table("tab-excursions", "References outside the certified q ranges: the runs along them are not "
                 "covered by the certificate there", ["Reference", "Angle", "Certified range [rad]",
                                                      "Outside for t in [s]", "Share of t", "By up to [rad]"],
                 rows, note="Read on a grid of the reference (a flag, not a claim of the certificate).")


def _cases_table(sim: SimData) -> dict[str, Any] | None:
    """The parameter point of every case the runs name (π and φ at physical values), once per case; none for the
    paper's mass cases (the masses column says it all)."""
    if all("mass_scale" in m for m in sim.run_meta()):
        return None
    seen: dict[str, dict[str, Any]] = {}
    for m in sim.run_meta():
        if "case" in m and "pi" in m and m["case"] not in seen:
            seen[m["case"]] = m
    if not seen:
        return None
    present = {k for m in seen.values() for k in (*m["pi"], *m.get("phi", {}))}
    n = len(next(iter(seen.values()))["peak_torque"])
    order = [*parameter_names(n), *(f"{f}{i + 1}" for f in ("b", "fc", "f") for i in range(n))]  # as the model's
    names = [k for k in order if k in present] + sorted(present - set(order))
    rows = [[case, *(num({**m["pi"], **m.get("phi", {})}.get(k)) for k in names)] for case, m in seen.items()]
    return table("tab-cases", "The parameter cases of the runs (physical values: kg, kg·m², N·m·s/rad, N·m)",
                 ["Case", *names], rows)


# --- provenance -------------------------------------------------------------------------------------------------
def _provenance(cert: dict[str, Any], sim: SimData | None, command: str, versions: dict[str, str]
                ) -> list[dict[str, Any]]:
    rows = [["spec sha256", cert["spec_sha256"]]]
    if cert["sha256"] is None:
        rows.append(["certificate", flag("none: no sound bound within the budget, nothing written", None)])
    else:
        ok = cert["sha256"] == certificate_hash(cert)
        rows += [["certificate sha256", flag(cert["sha256"] + (" (matches its content)" if ok else " (MISMATCH)"),
                                             ok)],
                 ["schema version", cert["schema_version"]]]
    rows.append(["bound engine", "n-link (verify.bnb)" if is_chain(cert) else "two-link (verify.bounds)"])
    if sim is not None:
        made_for = sim.metrics["certificate_sha256"]
        rows.append(["simulation", f"{len(sim.run_meta())} runs; " + (f"metrics for certificate {made_for[:16]}..."
                                                                      if made_for else "no certificate")])
    soft = dict(cert["software"])
    soft.update(versions)
    rows += [[k, str(v)] for k, v in sorted(soft.items())]
    return [table("tab-prov", "Provenance", ["Item", "Value"], rows),
            {"kind": "code", "text": command}]


def _title(cert: dict[str, Any], paper: bool) -> str:
    if paper:
        return "Verification report: component-wise sliding-mode control of a two-link arm"
    spec = spec_from_dict(cert["spec"])
    arm = spec.arm
    plane = "vertical" if arm.gravity else "horizontal"
    load = " with payload" if arm.payload.mass else ""
    return f"Verification report: component-wise sliding-mode control of a {arm.n}-link {plane} arm{load}"


def build_content(cert: dict[str, Any], sim: SimData | None, command: str, versions: dict[str, str]
                  ) -> dict[str, Any]:
    """The whole report as data: ``{"title", "subtitle", "sections": [{"id", "title", "blocks"}]}``."""
    trajectories = [t["name"] for t in cert["spec"].get("trajectory", [])]
    # the paper's comparisons need its procedure's numbers: none without a certificate
    paper = is_paper_design(spec_from_dict(cert["spec"])) and "paper_procedure" in cert
    sections = [
        {"id": "verdict", "title": "Verdict", "blocks": [_verdict(cert)]},
        {"id": "design", "title": "The design", "blocks": _design(cert, paper)},
        {"id": "bounds", "title": "Bounds", "blocks": _bounds(cert)},
        {"id": "uncertainty", "title": "Robust margin" if is_chain(cert) else "Maximal uncertainty",
         "blocks": _uncertainty(cert, paper)},
        {"id": "simulation", "title": "Simulation", "blocks": _simulation(cert, sim, trajectories, paper)},
    ]
    if paper:
        sections.append(paper_section(cert, sim))
    sections.append({"id": "provenance", "title": "Provenance",
                     "blocks": _provenance(cert, sim, command, versions)})
    if not paper:
        _drop_analogues(sections)
    return {
        "title": _title(cert, paper),
        "subtitle": f"spec {cert['spec_sha256'][:12]} · "
                    + (f"certificate {cert['sha256'][:12]}" if cert["sha256"] else "no certificate"),
        "verdict": cert["verdict"],
        "sections": sections,
    }


_ANALOGUE = re.compile(r" \(analogue of [^)]*\)")


def _drop_analogues(sections: list[dict[str, Any]]) -> None:
    """A report about another arm names no table or figure of the paper: drop the "(analogue of …)" notes."""
    for sec in sections:
        for b in sec["blocks"]:
            t = b["table"] if b["kind"] == "verdict" else b
            if "caption" in t:
                t["caption"] = _ANALOGUE.sub("", t["caption"])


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
