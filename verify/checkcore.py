"""What the two checkers share: the report, the exact re-checks of ξ, the gains and the verdict (any n).

Part of the independent checker (:mod:`verify.check` for the paper's two-link layout, :mod:`verify.checkchain`
for chains); like them it imports none of the producer's modules, only the shared format and exact arithmetic.
"""

from __future__ import annotations

import hashlib
import json

from flint import arb

from .exact import (
    check_m_certificate,
    exact_float,
    exact_inverse,
    m_matrix_test,
    shifted_identity_minus,
    symmetric_pd_test,
)

SOUND_BOUND = {"separated": "abs_delta_G_abs_M_o", "product": "delta_G_M_o"}
MATRIX_BOUNDS = ("delta_G", "M_inv", "delta_G_M_o", "abs_delta_G_abs_M_o")


class _Report:
    def __init__(self):
        self.failures: list[str] = []

    def require(self, cond: bool, message: str) -> bool:
        if not cond:
            self.failures.append(message)
        return cond


def _spec_hash(spec: dict) -> str:
    # the definition of verify.spec.spec_sha256, applied to the stored dict
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _value_check(r: _Report, where: str, upper: float, lower: float, value: arb, status: str) -> None:
    """upper ≥ |value| ≥ lower, proved in ball arithmetic (or both 0 for an entry proved identically zero)."""
    v = abs(value)
    if status == "zero":
        r.require(upper == 0.0 and lower == 0.0 and v.contains(0),
                  f"{where}: status zero needs upper = lower = 0 and value 0 at the witness, got {upper!r}, "
                  f"{lower!r}, {v.str(5)}")
        return
    r.require(arb(upper) >= v, f"{where}: upper {upper!r} is not >= the value at the witness {v.str(20)}")
    # |value| ≥ 0 whatever the ball: a lower of 0 needs no evaluation (a ball around 0 cannot prove 0 ≤ it)
    r.require(lower <= 0 or arb(lower) <= v, f"{where}: lower {lower!r} is not <= the value at the witness {v.str(20)}")


def _check_m(r: _Report, where: str, m: dict, B, tau: float) -> bool | None:
    """Re-check one m_matrix answer exactly; returns the holds value when it stands."""
    A = shifted_identity_minus(B, tau)
    is_m, why = m_matrix_test(A)
    if m["holds"] is True:
        ok, msg = check_m_certificate(A, m["x"]) if m["x"] is not None else (False, "no x stored")
        r.require(ok, f"{where}: holds true but the certificate fails: {msg}")
        return True if ok else None
    if m["holds"] is False:
        r.require(not is_m, f"{where}: holds false but the exact test finds an M-matrix ({why})")
        return False
    return None


def _check_xi_entry(r: _Report, where: str, e: dict, B, tau: float) -> tuple[bool | None, bool | None]:
    """One ``xi.<f>`` entry for its bound matrix B: ξ = I − B and τI − B exact, the M-matrix answers re-checked
    (returned: holds at τ = 1 and at τ), the symmetric-PD answer exact. Any n."""
    r.require(e["matrix"] == exact_float(shifted_identity_minus(B)), f"{where}.matrix is not I - B")
    r.require(e["tau"]["value"] == tau, f"{where}.tau.value != gains.tau")
    r.require(e["tau"]["matrix"] == exact_float(shifted_identity_minus(B, tau)),
              f"{where}.tau.matrix is not tau I - B")
    holds = _check_m(r, f"{where}.m_matrix", e["m_matrix"], B, 1.0)
    holds_tau = _check_m(r, f"{where}.tau.m_matrix", e["tau"]["m_matrix"], B, tau)
    pd, _ = symmetric_pd_test(shifted_identity_minus(B))
    r.require(e["symmetric_pd"]["holds"] == pd, f"{where}.symmetric_pd.holds should be {pd}")
    return holds, holds_tau


def _check_tau(doc, r: _Report) -> None:
    """tanh(slope·δ) − 2⁻⁴⁸ ≤ τ ≤ tanh(slope·δ) rigorously, and the boundary layer δ is the spec's."""
    tau = doc["gains"]["tau"]
    ctl = doc["spec"]["controller"]
    delta = ctl["boundary_layer"] if ctl["boundary_layer"] is not None else 3.0 / ctl["tanh_slope"]
    t = (arb(ctl["tanh_slope"]) * arb(delta)).tanh()
    r.require(arb(tau) <= t, f"gains.tau = {tau!r} is not <= tanh(slope * boundary_layer)")
    # ... and no smaller than rounding needs (a few ulp): a smaller tau would refute designs falsely
    r.require(arb(tau) >= t - arb(2.0**-48), f"gains.tau = {tau!r} is below tanh(slope * boundary_layer) "
                                             "by more than rounding")
    r.require(doc["gains"]["boundary_layer"] == delta, "gains.boundary_layer is not the spec's boundary layer")


def _decided_by(holds) -> str | None:
    """The formulation that certifies (product first): both I − B and τI − B nonsingular M-matrices."""
    return next((f for f in ("product", "separated") if holds[f] is True and holds[f + ".tau"] is True), None)


def _check_gain_entries(doc, holds, r: _Report, formulations) -> None:
    """gains.formulations.<f>: τI − B as in xi, feasible iff its M-test holds, and then its exact inverse."""
    g, xi = doc["gains"], doc["xi"]
    for f in formulations:
        gf, where = g["formulations"][f], f"gains.formulations.{f}"
        r.require(gf["matrix"] == xi[f]["tau"]["matrix"], f"{where}.matrix is not xi.{f}.tau.matrix")
        feasible = holds[f + ".tau"] is True
        r.require(gf["feasible"] == feasible, f"{where}.feasible should be {feasible}")
        if feasible:
            inv = exact_float(exact_inverse(shifted_identity_minus(xi[f]["B"], g["tau"])))
            r.require(gf["inverse"] == inv, f"{where}.inverse is not the exact inverse of tau I - B")
        else:
            r.require(gf["inverse"] is None, f"{where}.inverse must be null when not feasible")


def _expected_verdict(doc, holds) -> str:
    # certified: feasible gains for the deployed law, i.e. both I - B and tau I - B are M-matrices
    if any(holds[f] is True and holds[f + ".tau"] is True for f in ("product", "separated")):
        return "certified"
    # the attained values of the product bound refute exactly (at tau = 1 or at tau), or nothing is decided
    lower = doc["bounds"]["delta_G_M_o"]["lower"]
    for t in (1.0, doc["xi"]["product"]["tau"]["value"]):
        attained_is_m, _ = m_matrix_test(shifted_identity_minus(lower, t))
        if not attained_is_m:
            return "not_certified"
    return "undecided"
