"""The gain law of eq (22): the minimal component-wise gains K(t) of the proposed controller.

With u = Mo V + No (eq 23) the closed loop is, correcting the sign of eq (13) (compare eq 9),

    q̈ = M⁻¹(u - N) = V + ΔG Mo V - M⁻¹ δN,            ΔG = M⁻¹ - Mo⁻¹,

so on s = ė + λe the sliding dynamics are ṡ = V + ΔG Mo V + φ with φ = -M⁻¹ δN - r̈ + λ(q̇ - ṙ). Entrywise,

    |φ| ≤ |φ̂| = |M⁻¹|⁺ |δN|⁺ + [λ_i(|q̇_i| + |ṙ_i|) + |r̈_i| + η_i]_i,

where |M⁻¹|⁺ is the certificate's sound bound ``M_inv_upper`` over the box and, since N is linear in the
masses and depends on M2 only, |δN| = |δm2|·|N(q, q̇; m = (0, 1))| ≤ c2·M̃2·|N(q, q̇; (0, 1))| =: |δN|⁺.
(η_i is counted inside |φ̂| as in eq 22. After eq (18) the paper writes |ṙ1| where |r̈1| is meant; eq (20) has
it right; this module uses |r̈_i|.)

The smoothed law V = -K∘tanh(slope·s) delivers at least τ = tanh(slope·δ) of K wherever |s_i| ≥ δ, and
|V| ≤ K always, so with B the formulation's entrywise bound of |ΔG Mo| over the box (from the certificate)
and |φ_i| ≤ |φ̂_i| - η_i, wherever |s_i| ≥ δ

    s_i ṡ_i ≤ -τ K_i |s_i| + (B K)_i |s_i| + |φ_i| |s_i| ≤ -((τI - B) K - |φ̂|)_i |s_i| - η_i |s_i|,

which is ≤ -η_i |s_i| (the reachability condition, eq 19 and 21) whenever (τI - B) K ≥ |φ̂|.

For a nonsingular M-matrix τI - B the smallest such K is K = (τI - B)⁻¹ |φ̂|, evaluated on the current state:
that is :meth:`GainLaw.K`. Inside the boundary layer |s_i| < δ nothing is claimed.

The inverse (τI - B)⁻¹ is read from the certificate (``gains.formulations[name].inverse``) and refused if
it is missing, marked infeasible, not entrywise non-negative, or not the inverse of the listed matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .model import ArmModel
from .spec import GAIN_FORMULATIONS, Spec

__all__ = ["GainError", "GainLaw", "gain_formulation", "gain_law", "LAW"]

LAW = ("K = (tau I - B)^-1 |phi_hat|; "
       "|phi_hat| = M_inv_upper |dN| + [lam_i(|qd_i| + |rd_i|) + |rdd_i| + eta_i]")


class GainError(ValueError):
    """The certificate's gains cannot be used for this spec; one line naming the field and the value."""


def _matrix(path: str, value: Any, *, nonneg: bool) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GainError(f"{path} = {value!r}: expected a 2x2 matrix of numbers") from None
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise GainError(f"{path} = {value!r}: expected a 2x2 matrix of finite numbers")
    if nonneg and np.any(a < 0):
        raise GainError(f"{path} = {a.tolist()}: must be entrywise >= 0")
    return a


def _same(path: str, cert_value: Any, spec_value: float) -> float:
    if isinstance(cert_value, bool) or not isinstance(cert_value, int | float) or not math.isfinite(cert_value):
        raise GainError(f"{path} = {cert_value!r}: expected a finite number")
    if not math.isclose(float(cert_value), spec_value, rel_tol=1e-12, abs_tol=0.0):
        raise GainError(f"{path} = {cert_value!r}: the certificate was made for {spec_value!r} in this spec")
    return float(cert_value)


@dataclass(frozen=True)
class GainLaw:
    """K(q, q̇, ṙ, r̈) = (τI - B)⁻¹ |φ̂| of one certificate formulation (see the module docstring).

    Attributes
    ----------
    formulation : name of the formulation whose (τI - B)⁻¹ is used.
    inverse : (τI - B)⁻¹, 2×2, entrywise ≥ 0.
    M_inv_upper : sound entrywise bound of |M⁻¹| over the uncertainty box.
    c2 : relative uncertainty of M2.
    lambda_, eta : controller constants (2,).
    tau, slope, delta : τ = tanh(slope·δ), the tanh slope and the boundary layer δ.
    function : CasADi Function (q, qd, rd, rdd) -> (K, phi_hat), all 2-vectors.
    """

    formulation: str
    inverse: np.ndarray
    M_inv_upper: np.ndarray
    c2: float
    lambda_: np.ndarray
    eta: np.ndarray
    tau: float
    slope: float
    delta: float
    model: ArmModel = field(repr=False)
    function: ca.Function = field(init=False, repr=False)

    def __post_init__(self):
        q, qd, rd, rdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "rd", "rdd"))
        phi = self.phi_hat(q, qd, rd, rdd)
        fun = ca.Function("gain_law", [q, qd, rd, rdd], [ca.mtimes(ca.DM(self.inverse), phi), phi],
                          ["q", "qd", "rd", "rdd"], ["K", "phi_hat"])
        object.__setattr__(self, "function", fun)

    def delta_N_bound(self, q, qd):
        """|δN|⁺ = c2·M̃2·|N(q, q̇; m = (0, 1))| (CasADi expression)."""
        return self.c2 * self.model.masses[1] * ca.fabs(self.model.N(q, qd, ca.DM([0.0, 1.0])))

    def phi_hat(self, q, qd, rd, rdd):
        """|φ̂| of eq (22) as a CasADi expression of the state and the reference."""
        lam, eta = ca.DM(self.lambda_), ca.DM(self.eta)
        return (ca.mtimes(ca.DM(self.M_inv_upper), self.delta_N_bound(q, qd))
                + lam * (ca.fabs(qd) + ca.fabs(rd)) + ca.fabs(rdd) + eta)

    def K(self, q, qd, rd, rdd):
        """The minimal gain vector K = (τI - B)⁻¹ |φ̂| (CasADi expression)."""
        return ca.mtimes(ca.DM(self.inverse), self.phi_hat(q, qd, rd, rdd))

    def evaluate(self, q, qd, rd, rdd) -> tuple[np.ndarray, np.ndarray]:
        """K and |φ̂| for arrays of shape (n, 2) (or (2,)): the same expression, evaluated numerically."""
        args = [np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, rd, rdd)]
        n = args[0].shape[0]
        K, phi = self.function.map(n)(*[a.T for a in args])
        return np.asarray(K).T, np.asarray(phi).T


def gain_formulation(spec: Spec, certificate: dict[str, Any]) -> str | None:
    """The formulation whose gains ``proposed`` uses: the spec's ``controller.formulation`` if set, else the one
    that decided the certificate's verdict (``gains.decided_by``; None when the design is not certified)."""
    if spec.controller.formulation is not None:
        return spec.controller.formulation
    gains = certificate.get("gains") if isinstance(certificate, dict) else None
    return gains.get("decided_by") if isinstance(gains, dict) else None


def gain_law(spec: Spec, certificate: dict[str, Any], formulation: str | None = None) -> GainLaw:
    """The gain law of ``formulation`` (default: :func:`gain_formulation`) from a certificate.

    Only ``certificate["gains"]`` is read (layout in ``verify/certificate.schema.json``); its τ, slope, boundary
    layer and c2 must be those of ``spec``. Raises :class:`GainError` with a one-line message otherwise, also
    when no formulation is named and none decided the verdict.
    """
    gains = certificate.get("gains") if isinstance(certificate, dict) else None
    if not isinstance(gains, dict):
        raise GainError("gains: missing from the certificate")
    formulation = gain_formulation(spec, certificate) if formulation is None else formulation
    if formulation is None:
        raise GainError(f"gains.decided_by = null: the design is {certificate.get('verdict')!r}, so no formulation "
                        "has certified gains (name one in controller.formulation to run it anyway)")
    if formulation not in GAIN_FORMULATIONS:
        raise GainError(f"formulation = {formulation!r}: must be one of {', '.join(GAIN_FORMULATIONS)}")
    ctl = spec.controller
    tau = _same("gains.tau", gains.get("tau"), ctl.tau)
    slope = _same("gains.slope", gains.get("slope"), ctl.tanh_slope)
    delta = _same("gains.boundary_layer", gains.get("boundary_layer"), ctl.delta)
    c2 = _same("gains.c2", gains.get("c2"), spec.uncertainty.mass[1])
    forms = gains.get("formulations")
    entry = forms.get(formulation) if isinstance(forms, dict) else None
    path = f"gains.formulations.{formulation}"
    if not isinstance(entry, dict):
        why = " (table1 is Table I as printed: the paper's design only)" if formulation == "table1" else ""
        raise GainError(f"{path}: missing from the certificate{why}")
    # Table I's entry carries the paper's printed |M⁻¹|, which the paper's own gains used in |φ̂|
    M_inv_path = f"{path}.M_inv_upper" if "M_inv_upper" in entry else "gains.M_inv_upper"
    M_inv_upper = _matrix(M_inv_path, entry.get("M_inv_upper", gains.get("M_inv_upper")), nonneg=True)
    if entry.get("feasible") is not True or entry.get("inverse") is None:
        raise GainError(f"{path}.inverse = {entry.get('inverse')!r}: no feasible gain for this formulation "
                        f"(tau I - B is not a nonsingular M-matrix)")
    inverse = _matrix(f"{path}.inverse", entry["inverse"], nonneg=True)
    matrix = _matrix(f"{path}.matrix", entry.get("matrix"), nonneg=False)
    residual = float(np.abs(inverse @ matrix - np.eye(2)).max())
    if residual > 1e-9:
        raise GainError(f"{path}.inverse = {inverse.tolist()}: not the inverse of matrix {matrix.tolist()} "
                        f"(residual {residual:.3g})")
    return GainLaw(formulation=formulation, inverse=inverse, M_inv_upper=M_inv_upper, c2=c2,
                   lambda_=np.array(ctl.lambda_, dtype=float), eta=np.array(ctl.eta, dtype=float),
                   tau=tau, slope=slope, delta=delta, model=ArmModel(spec.arm))
