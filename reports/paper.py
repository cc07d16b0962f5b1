"""Everything about the paper, in one place: its Table I beside this analysis, its Table III beside the runs, and
the section "The paper and this analysis" (each claim and equation of the paper, checked against the data).

:mod:`reports.content` adds these only when the spec is the paper's design (:func:`verify.paper.is_paper_design`);
any other arm gets a report about that arm alone.

Every finding is computed here from the certificate, the simulation and the Lagrangian model; the only typed
numbers are the paper's own (Table I), which are what is being checked. A row is
``[item, what the paper says, what this analysis found, finding]``; the finding is flagged ``ok`` where the
paper's statement holds, ``bad`` where it does not (an erratum or a failed claim) and ``undecided`` where the
data cannot tell.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from reports.data import torque_floor_of
from reports.fmt import angle, flag, mat, num, para, pct, sci, table, vec
from sim.metrics import INU_READINGS
from verify.certificate import maximum_text, undecided_maxima
from verify.model import ArmModel
from verify.paper import TABLE1, TABLE3, is_paper_design
from verify.spec import spec_from_dict

__all__ = ["PAPER_TABLE1", "PAPER_UNCERTAINTY", "paper_claims", "paper_design", "paper_table3",
           "paper_section"]

# The paper's Table I, as printed: the claims under test.
PAPER_TABLE1 = {"M_o": [[12.0, 1.0], [1.0, 1.0]], **TABLE1}  # G = Mo^-1 with Mo at q2 = π/2; ΔG, |M^-1| as printed
PAPER_UNCERTAINTY = 0.27  # "maximum permissible uncertainties ... up to 27 % in link masses"
_PRINTED = 0.5e-4  # Table I prints 4 decimals: agreement means within half a unit of the last place
_EXACT = 1e-9  # identities of the model evaluated in floating point

Row = list[Any]


def _np(x: Any) -> np.ndarray:
    return np.array(ca.DM(x)).astype(float)


def _probe(spec: dict[str, Any]) -> tuple[list[float], list[float], list[float]]:
    """A fixed generic point (q, q̇, δm) inside the spec's box for the identity checks."""
    c1, c2 = spec["uncertainty"]["mass"]
    m1, m2 = spec["arm"]["masses"]
    lo, hi = spec["uncertainty"]["q2"]
    return [0.4, lo + 0.37 * (hi - lo)], [0.7, -1.3], [0.8 * c1 * m1, -0.6 * c2 * m2]


def _model_rows(model: ArmModel, spec: dict[str, Any]) -> list[Row]:
    q, qd, dm = _probe(spec)
    m_nom = list(model.masses)
    m_true = [a + b for a, b in zip(m_nom, dm, strict=True)]
    L1, L2 = model.lengths
    where = f"at q = {vec(q, 3)}, q̇ = {vec(qd, 3)}, δm = {vec(dm, 3)}"
    rows: list[Row] = []

    M, Mp = _np(model.M(q, m_true)), _np(model.M_paper(q, m_true))
    d = float(np.max(np.abs(M - Mp)))
    rows.append(["Eq (3)-(4): M(q)", "m11, m12, m22 as printed",
                 f"Lagrangian M; max |difference| {sci(d)} {where}", flag("agrees" if d < _EXACT else "differs",
                                                                         d < _EXACT)])
    N, Np = _np(model.N(q, qd, m_true)).ravel(), _np(model.N_paper(q, qd, m_true)).ravel()
    n1_fixed = -L1 * L2 * m_true[1] * (2 * qd[0] * qd[1] + qd[1] ** 2) * math.sin(q[1])
    ok_fixed = abs(n1_fixed - N[0]) < _EXACT
    differs = abs(Np[0] - N[0]) > 1e-6
    rows.append(["Eq (4): n1", "n1 = -L1 L2 M2 (2 q̇1 q̇2 - q̇2²) sin q2",
                 f"Lagrangian n1 = {num(N[0], 6)}, printed n1 = {num(Np[0], 6)}; "
                 f"with + q̇2²: {num(n1_fixed, 6)} {where}",
                 flag("erratum confirmed: + q̇2²" if differs and ok_fixed else
                      "printed n1 agrees" if not differs else "neither form matches", not differs)])
    d2 = abs(Np[1] - N[1])
    rows.append(["Eq (4): n2", "n2 = L1 L2 M2 q̇1² sin q2", f"max |difference| {sci(d2)}",
                 flag("agrees" if d2 < _EXACT else "differs", d2 < _EXACT)])

    No, dN = _np(model.N_o(q, qd)).ravel(), _np(model.delta_N(q, qd, dm)).ravel()
    dsplit = float(np.max(np.abs(No + dN - N)))
    dm1_only = _np(model.N(q, qd, [dm[0], 0.0])).ravel()
    ok = dsplit < _EXACT and float(np.max(np.abs(dm1_only))) < _EXACT
    rows.append(["Eq (7)-(8): N = No + δN", "printed 'I = (No + δN)', and x2, x3 for q2, q̇1",
                 f"N = No + δN to {sci(dsplit)}; δN depends on δm2 only (|δN(δm1 alone)| = "
                 f"{sci(float(np.max(np.abs(dm1_only))))}); read N for I, q for x",
                 flag("holds as intended (typos: I for N, x for q)" if ok else "does not hold", None if ok else False)])

    dM, dMp = _np(model.delta_M(q, dm)), _np(model.dM_paper(q, dm))
    miss12 = L1 * L2 * dm[1] * math.cos(q[1])
    ok12 = abs(dM[0, 1] - dMp[0, 1] - miss12) < _EXACT
    ok22 = abs(dM[1, 1] - L2**2 * dm[1]) < _EXACT
    ok11 = abs(dM[0, 0] - dMp[0, 0]) < _EXACT
    rows.append(["Eq (11): δM", "δM12 = L2² δm2; δM22 not written",
                 f"δM12 = {num(dM[0, 1], 6)} vs printed {num(dMp[0, 1], 6)} (missing L1 L2 δm2 cos q2 = "
                 f"{num(miss12, 6)}); δM22 = {num(dM[1, 1], 6)} = L2² δm2; δM11 as printed: "
                 f"{'yes' if ok11 else 'no'}",
                 flag("erratum confirmed" if ok12 and ok22 and ok11 else "differs otherwise", False)])

    dG, dGl = _np(model.delta_G(q, dm)), _np(model.delta_G_lemma(q, dm))
    dl = float(np.max(np.abs(dG - dGl)))
    rows.append(["Eq (12): ΔG = -G (G + δM⁻¹)⁻¹ G", "matrix inversion lemma",
                 f"agrees with M⁻¹ - Mo⁻¹ to {sci(dl)} {where}", flag("agrees" if dl < 1e-9 else "differs",
                                                                       dl < 1e-9)])

    us = np.array([1.0, -0.5])
    Minv = np.linalg.inv(M)
    G = np.linalg.inv(_np(model.M_o(q)))
    true_acc = Minv @ (us - dN)
    printed = G @ us + dG @ us + Minv @ dN
    fixed = G @ us + dG @ us - Minv @ dN
    e_p, e_f = float(np.max(np.abs(printed - true_acc))), float(np.max(np.abs(fixed - true_acc)))
    ok = e_f < 1e-9 and e_p > 1e-6
    rows.append(["Eq (13): sign of M⁻¹ δN", "ż2 = G us + ΔG us + M⁻¹ δN",
                 f"from eq (9) ż2 = M⁻¹(us - δN): printed form off by {sci(e_p)}, with - M⁻¹ δN off by "
                 f"{sci(e_f)} (us = (1, -0.5))",
                 flag("erratum confirmed: - M⁻¹ δN" if ok else "no sign error found", not ok)])
    return rows


def _phi_row(spec: dict[str, Any], sim: Any) -> Row:
    """|φ1| after eq (18) has |ṙ1| where |r̈1| is meant: test both bounds on the nominal-mass runs (δN = 0)."""
    lam1 = spec["controller"]["lambda"][0]
    item, paper = "After eq (18): |φ1|", "|φ1| = [1 0]|M⁻¹||δN| + |ṙ1| + λ1|q̇1| + λ1|ṙ1|"
    if sim is None:
        return [item, paper, "no simulation in this report", flag("not checked", None)]
    n = bad_printed = bad_fixed = 0
    for meta in sim.run_meta():
        if meta["mass_scale"] != 0:
            continue
        a = sim.runs[meta["name"]]
        phi1 = -a["rddot"][:, 0] + lam1 * (a["qdot"][:, 0] - a["rdot"][:, 0])  # δN = 0 at nominal masses
        base = lam1 * np.abs(a["qdot"][:, 0]) + lam1 * np.abs(a["rdot"][:, 0])
        bad_printed += int(np.sum(np.abs(phi1) > base + np.abs(a["rdot"][:, 0]) + 1e-12))
        bad_fixed += int(np.sum(np.abs(phi1) > base + np.abs(a["rddot"][:, 0]) + 1e-12))
        n += phi1.size
    if n == 0:
        return [item, paper, "no nominal-mass run in this simulation", flag("not checked", None)]
    found = (f"on the nominal-mass runs ({n} samples): the printed bound fails at {bad_printed} samples, "
             f"the bound with |r̈1| (as in eq 20) at {bad_fixed}")
    if bad_fixed:
        return [item, paper, found, flag("even the corrected bound fails", False)]
    if bad_printed:
        return [item, paper, found, flag("erratum confirmed: |r̈1|", False)]
    return [item, paper, found + "; the printed form does not follow from φ1's definition",
            flag("erratum by derivation; not violated here", None)]


def _xi_rows(cert: dict[str, Any]) -> list[Row]:
    rows = []
    for f, xi in cert["xi"].items():
        X = np.asarray(xi["matrix"], dtype=float)
        asym = abs(X[0, 1] - X[1, 0])
        mm, pd = xi["m_matrix"], xi["symmetric_pd"]
        inv = cert["gains"]["formulations"][f]["inverse"]
        found = (f"ξ12 - ξ21 = {sci(X[0, 1] - X[1, 0])}; M-matrix (ξ⁻¹ ≥ 0): {_yn(mm['holds'])} "
                 f"[{mm['status']}]; symmetric part PD: {_yn(pd['holds'])}, margin {num(pd['margin'])}")
        if inv is not None:
            found += f"; (τI - B)⁻¹ = {_inline(inv)}"
        agree = mm["holds"] == pd["holds"]
        decided = mm["holds"] is not None and pd["holds"] is not None
        note = ("ξ is not symmetric" if asym > 0 else "ξ is symmetric here") + (
            "; the two tests agree" if agree else "; the tests disagree" if decided else "; a test is undecided")
        rows.append([f"Remark 2 ({f})", "ξ symmetric positive definite ⇔ ξ⁻¹ > 0", found,
                     flag(note, None if not decided else asym == 0 and agree)])
    return rows


def _yn(v: bool | None) -> str:
    return "yes" if v is True else "no" if v is False else "undecided"


def _inline(m: Any) -> str:
    return "[" + "; ".join(", ".join(num(v) for v in row) for row in m) + "]"


def _table1_rows(cert: dict[str, Any], model: ArmModel) -> list[Row]:
    rows = []
    Mo = _np(model.M_o([0.0, math.pi / 2]))
    d = float(np.max(np.abs(Mo - np.asarray(PAPER_TABLE1["M_o"]))))
    rows.append(["Table I: G = Mo⁻¹ at q2 = π/2", "[[12, 1], [1, 1]]⁻¹", f"Mo(π/2) = {_inline(Mo)}",
                 flag("agrees" if d < _EXACT else "differs", d < _EXACT)])
    G = np.linalg.inv(np.asarray(PAPER_TABLE1["M_o"]))
    consistent = np.abs(np.abs(G + np.asarray(PAPER_TABLE1["delta_G"])) - np.asarray(PAPER_TABLE1["M_inv_abs"]))
    c = float(np.max(consistent))
    rows.append(["Table I: |M⁻¹| = |G + ΔG|", f"|M⁻¹| = {_inline(PAPER_TABLE1['M_inv_abs'])}",
                 f"|G + ΔG| from the printed G and ΔG: max |difference| {sci(c)}",
                 flag("consistent" if c <= 1.5 * _PRINTED else "inconsistent", c <= 1.5 * _PRINTED)])
    pp = cert["paper_procedure"]
    t1 = pp["table1"]
    for key, label in (("delta_G", "ΔG"), ("M_inv_abs", "|M⁻¹|")):
        printed = np.asarray(PAPER_TABLE1[key])
        proc = np.asarray(pp[key], dtype=float)
        dp = float(np.max(np.abs(proc - printed)))
        found = (f"the paper's procedure (max ‖ΔG‖₂, Mo at π/2) gives {_inline(proc)} at (δm1, δm2, q2) = "
                 f"{vec(pp['witness'])}; max |difference| {sci(dp)}; the printed values are met at "
                 f"{vec(t1['reproduced_at'])} (to {sci(t1['max_abs_diff'])})")
        bound = "delta_G" if key == "delta_G" else "M_inv"
        found += f"; sound sup over the box (Mo at the same q2): {_inline(cert['bounds'][bound]['upper'])}"
        ok = dp <= _PRINTED
        rows.append([f"Table I: {label}", _inline(printed), found,
                     flag("reproduced by the procedure" if ok else
                          "not the procedure's value; met elsewhere in the box" if t1["max_abs_diff"] <= _PRINTED
                          else "not reproduced", ok)])
    return rows


def _uncertainty_rows(cert: dict[str, Any]) -> list[Row]:
    rows = []
    if "max_uncertainty" not in cert:
        return [["27 % claim", "feasible gains up to 27 % in both link masses",
                 "the certificate was made without the maximal-uncertainty search", flag("not checked", None)]]
    for f, mu in cert["max_uncertainty"].items():
        # an undecided maximum is a certified lower bound: below 27 % it decides nothing
        certified = (True if mu["uniform"] >= PAPER_UNCERTAINTY else
                     None if "uniform" in undecided_maxima(mu) else False)
        rows.append([f"27 % claim ({f}): certified", "feasible gains up to 27 % in both link masses",
                     f"largest certified uniform c = {maximum_text(mu, 'uniform', pct)} (with τ: "
                     f"{maximum_text(mu, 'uniform_tau', pct)})",
                     flag({True: "holds", False: "does not hold", None: "undecided"}[certified], certified)])
        procedure = abs(mu["incremental"] - PAPER_UNCERTAINTY) < 0.005
        rows.append([f"27 % claim ({f}): the paper's procedure", "the three-step procedure gives 27 %",
                     f"the incremental procedure stops at {maximum_text(mu, 'incremental', pct)}",
                     flag("reproduced" if procedure else "not reproduced", procedure)])
    return rows


def _table3_rows(sim: Any) -> list[Row]:
    if sim is None:
        return [["Table III", "proposed: lowest INU and peak; vector: marginally smaller INE",
                 "no simulation in this report", flag("not checked", None)]]
    rows = []
    nominal = [m for m in sim.run_meta() if m["mass_scale"] == 0]
    for traj in dict.fromkeys(m["trajectory"] for m in nominal):
        by = {m["controller"]: m for m in nominal if m["trajectory"] == traj}
        if "proposed" not in by or len(by) < 2:
            continue
        p = by["proposed"]
        others = {k: v for k, v in by.items() if k != "proposed"}
        low_inu = all(p["INU"] < o["INU"] for o in others.values())
        peak = {k: max(v["peak_torque"]) for k, v in by.items()}
        low_peak = all(peak["proposed"] < peak[k] for k in others)
        rows.append([f"Table III ({traj}): INU", "proposed has the lowest INU",
                     "; ".join(f"{k} {num(v['INU'])}" for k, v in by.items()) + " N·m·s",
                     flag("holds" if low_inu else "does not hold", low_inu)])
        rows.append([f"Table III ({traj}): peak", "proposed has the smallest peak control action",
                     "; ".join(f"{k} {num(v)}" for k, v in peak.items()) + " N·m",
                     flag("holds" if low_peak else "does not hold", low_peak)])
        if "componentwise" in by:
            ok = p["INE"] < by["componentwise"]["INE"]
            rows.append([f"Table III ({traj}): INE vs [60] component-wise", "proposed has the smaller INE",
                         f"proposed {num(p['INE'])}, componentwise {num(by['componentwise']['INE'])} rad·s",
                         flag("holds" if ok else "does not hold", ok)])
        if "vector" in by:
            ratio = by["vector"]["INE"] / p["INE"] if p["INE"] else math.inf
            ok = ratio < 1
            rows.append([f"Table III ({traj}): INE vs [60] vector", "vector control: marginally smaller INE",
                         f"vector/proposed INE = {num(ratio)}",
                         flag(("holds" if ok else "does not hold") + f" ({num(100 * (1 - ratio), 3)} % smaller)"
                              if ok else "does not hold", ok)])
    return rows


def _table3_printed_rows(sim: Any) -> list[Row]:
    """The printed Table III against the torque floor of each INU reading, and against the measured runs."""
    if sim is None:
        return []
    floors = {ref["trajectory"]: ref for ref in sim.metrics["reference"]}
    runs = [m for m in sim.run_meta() if m["trajectory"] == TABLE3["trajectory"]
            and m["mass_scale"] == TABLE3["mass_scale"]]
    printed = TABLE3["controllers"]
    rows = []
    for key, (formula, _, _) in INU_READINGS.items():
        if not all(key in ref for ref in floors.values()):
            continue  # a simulation folder from before this reading existed
        below = {t: ref[key] for t, ref in floors.items() if printed["proposed"]["INU"] < ref[key]}
        # the floor is at nominal masses: compare the nominal runs only
        measured = [m[key] / floors[m["trajectory"]][key] for m in sim.run_meta() if key in m and m["mass_scale"] == 0]
        p = next((m for m in runs if m["controller"] == "proposed" and key in m), None)
        per_ref = "; ".join(f"{t} {num(r[key])}" for t, r in floors.items())
        found = (f"torque floor (exact tracking, nominal masses) {per_ref}"
                 + (f"; every nominal-mass run measured here spends ≥ {num(min(measured), 3)} × its floor"
                    if measured else "")
                 + (f"; proposed on the {TABLE3['trajectory']} {num(p[key])}" if p else ""))
        if below:
            verdict = flag(f"cannot be {formula} of this plant on {' or '.join(below)} (below the floor)", False)
        else:
            verdict = flag("consistent: not below the floor of either reference"
                           + (f" (printed / measured = {num(printed['proposed']['INU'] / p[key], 3)})" if p else ""),
                           True)
        rows.append([f"Table III as printed, INU read as {formula}",
                     f"proposed {printed['proposed']['INU']:g}, component-wise [60] "
                     f"{printed['componentwise']['INU']:g}, vector [60] {printed['vector']['INU']:g}",
                     found, verdict])
    for metric, unit in (("INE", "rad·s"), ("peak", "N·m")):
        here = {m["controller"]: (max(m["peak_torque"]) if metric == "peak" else m["INE"]) for m in runs}
        rows.append([f"Table III as printed, {metric}", "; ".join(f"{c} {v[metric]:g}" for c, v in printed.items())
                     + f" {unit}", "; ".join(f"{c} {num(v)}" for c, v in here.items()) + f" {unit} (measured, "
                     f"{TABLE3['trajectory']}, nominal)", flag("measured", None)])
    return rows


def _sliding_rows(sim: Any, spec: dict[str, Any]) -> list[Row]:
    if sim is None:
        return []
    rows = []
    for ctl in dict.fromkeys(m["controller"] for m in sim.run_meta()):
        metas = [m for m in sim.run_meta() if m["controller"] == ctl]
        inside = [m for m in metas if m["in_certified_box"]]
        v = sum(m["reachability_violations"] for m in inside)
        never = sum(1 for m in inside for t in m["reach_time"] if t is None)
        paper = ("once on the manifold, it stays (Fig 5)" if ctl == "proposed" else
                 "[60]'s sliding variable crosses zero and returns" if ctl == "componentwise" else "-")
        found = (f"{len(inside)} runs in the certified box: {v} samples violate s·ṡ ≤ -η|s| outside the boundary "
                 f"layer; {never} surfaces never reached")
        ok = (v == 0 and never == 0) if ctl == "proposed" else None
        rows.append([f"Reachability ({ctl})", paper, found,
                     flag("holds" if ok else "violated" if ok is False else "measured", ok)])
    # Fig 6: "the controller gains remain consistent across all cases once on the manifolds".
    for traj in dict.fromkeys(m["trajectory"] for m in sim.run_meta()):
        metas = [m for m in sim.run_meta() if m["controller"] == "proposed" and m["trajectory"] == traj]
        if len(metas) < 2 or any(t is None for m in metas for t in m["reach_time"]):
            continue
        t0 = max(max(m["reach_time"]) for m in metas)
        Ks = [sim.runs[m["name"]]["K"][sim.runs[m["name"]]["t"] >= t0] for m in metas]
        n = min(k.shape[0] for k in Ks)
        if n == 0:
            continue
        Ks = [k[:n] for k in Ks]
        spread = max(float(np.max(np.abs(a - b))) for a in Ks for b in Ks)
        rel = spread / max(float(np.max(np.abs(k))) for k in Ks)
        ok = rel < 0.05
        rows.append([f"Fig 6 ({traj}): gains K", "K is the same in every mass case once on the manifolds",
                     f"after t = {num(t0, 3)} s the mass cases differ by at most {num(spread)} "
                     f"({pct(rel, 1)} of max K)",
                     flag("holds (within 5 %)" if ok else "does not hold (more than 5 %)", ok)])
    return rows


def paper_claims(cert: dict[str, Any], sim: Any) -> list[Row]:
    """Every checked claim of the paper, in the paper's order."""
    spec = cert["spec"]
    from verify.spec import Arm

    model = ArmModel(Arm(lengths=tuple(spec["arm"]["lengths"]), masses=tuple(spec["arm"]["masses"])))
    rows = _model_rows(model, spec)
    rows.append(_phi_row(spec, sim))
    rows += _xi_rows(cert)
    rows += _table1_rows(cert, model)
    rows += _uncertainty_rows(cert)
    rows += _table3_rows(sim)
    if is_paper_design(spec_from_dict(spec)):
        rows += _table3_printed_rows(sim)
    rows += _sliding_rows(sim, spec)
    return rows



def _mo_half_pi(cert: dict[str, Any]) -> list[list[float]]:
    """Mo at q2 = π/2 from the spec (point masses: m11 = L1²(M1+M2) + L2²M2, m12 = m22 = L2²M2)."""
    (L1, L2), (M1, M2) = cert["spec"]["arm"]["lengths"], cert["spec"]["arm"]["masses"]
    return [[L1**2 * (M1 + M2) + L2**2 * M2, L2**2 * M2], [L2**2 * M2, L2**2 * M2]]


def paper_design(cert: dict[str, Any], gains_label: str) -> list[dict[str, Any]]:
    """The design beside the paper's Table I (a paragraph and a table); ``gains_label``: which gains are used."""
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
        ["formulation of the gains", "paper", gains_label],
        ["G = Mo⁻¹ (q2 = π/2)", {"m": [["12", "1"], ["1", "1"]], "sup": "-1"},
         {**mat(_mo_half_pi(cert)), "sup": "-1"}],
        ["ΔG (paper's procedure)", mat(PAPER_TABLE1["delta_G"]), mat(pp["delta_G"])],
        ["sup |ΔG| over the box (sound)", "-", mat(bounds["delta_G"]["upper"])],
        ["|M⁻¹| (paper's procedure)", mat(PAPER_TABLE1["M_inv_abs"]), mat(pp["M_inv_abs"])],
        ["sup |M⁻¹| over the box (sound)", "-", mat(bounds["M_inv"]["upper"])],
    ]
    return [
        para("The design under analysis, beside the paper's Table I. The paper's procedure evaluates ΔG with Mo "
             "frozen at q2 = π/2 at the maximiser of ‖ΔG‖₂; the sound suprema are entrywise over the whole box, "
             "with Mo at the same q2."),
        table("tab-design", "The design (analogue of the paper's Table I)", ["Parameter", "Paper (Table I)",
                                                                             "This analysis"], rows),
    ]


def paper_table3(sim: Any) -> list[dict[str, Any]]:
    """The paper's Table III as printed beside the measured runs of the same reference and mass case."""
    runs = {m["controller"]: m for m in sim.run_meta()
            if m["trajectory"] == TABLE3["trajectory"] and m.get("mass_scale") == TABLE3["mass_scale"]}
    rows = []
    for ctl, printed in TABLE3["controllers"].items():
        m = runs.get(ctl, {})
        floors = {k: torque_floor_of(sim.metrics, m, k) if m else None for k in ("INU", "INU_L2")}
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


def paper_section(cert: dict[str, Any], sim: Any) -> dict[str, Any]:
    """The section "The paper and this analysis": every checked claim of the paper with its finding."""
    return {"id": "paper", "title": "The paper and this analysis", "blocks": [
        para("Each statement of the paper that this analysis checked, with what was found; every finding is "
             "computed from the model, the certificate and the simulation of this report."),
        table("tab-claims", "The paper's claims and equations, checked",
              ["Item", "The paper", "This analysis", "Finding"], paper_claims(cert, sim), widths=[3, 4, 7, 4])]}
