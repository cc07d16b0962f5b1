"""The gain law of eq (22): the minimal component-wise gains K(t) of the proposed controller, for any n-link arm.

The plant is M q̈ + N + g + F + d = u (:mod:`verify.chain`: Coriolis N, gravity g, friction F = b∘q̇ + f∘sign(q̇),
a disturbance |d_i| ≤ d̄_i). With u = Mo V + No + go + Fo (eq 23 with the nominal gravity and friction) the
closed loop is, correcting the sign of eq (13) (compare eq 9),

    q̈ = M⁻¹(u - N - g - F - d) = V + ΔG Mo V - M⁻¹ w,    ΔG = M⁻¹ - Mo⁻¹,   w = δN + δg + δF + d,

so on s = ė + λe the sliding dynamics are ṡ = V + ΔG Mo V + φ with φ = -M⁻¹ w - r̈ + λ(q̇ - ṙ). Entrywise,

    |φ| ≤ |φ̂| = |M⁻¹|⁺ |w|⁺ + [λ_i(|q̇_i| + |ṙ_i|) + |r̈_i| + η_i]_i,

where |M⁻¹|⁺ is the certificate's sound bound ``M_inv_upper`` over the box and |w|⁺(q, q̇) bounds |w| for every
parameter in the box: N and g are linear in the inertial parameters π, N + g = Σ_k π_k (n_k + g_k), so
|δN + δg| ≤ Σ_k Δπ_k |n_k(q, q̇) + g_k(q)| (δπ_k is one number in both); |δF_i| ≤ Δb_i |q̇_i| + Δf_i where q̇_i ≠ 0,
and where q̇_i = 0 the Coulomb torque is anything in [-f_i, f_i] while Fo applies 0, so f_o,i is added there; and
|d_i| ≤ d̄_i. For the paper's arm (point masses, no gravity, no friction) N depends on m2 only and this is
|w|⁺ = c2·M̃2·|N(q, q̇; m = (0, 1))|. (η_i is counted inside |φ̂| as in eq 22. After eq (18) the paper writes
|ṙ1| where |r̈1| is meant; eq (20) has it right; this module uses |r̈_i|.)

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

from .chain import coriolis_basis, friction_basis, gravity_basis
from .spec import GAIN_FORMULATIONS, Spec

__all__ = ["GainError", "GainLaw", "gain_formulation", "gain_law", "mismatch_bound", "LAW"]

LAW = ("K = (tau I - B)^-1 |phi_hat|; "
       "|phi_hat| = M_inv_upper |w|+ + [lam_i(|qd_i| + |rd_i|) + |rdd_i| + eta_i], "
       "|w|+ >= |dN + dg + dF + d| over the box")


class GainError(ValueError):
    """The certificate's gains cannot be used for this spec; one line naming the field and the value."""


def mismatch_bound(spec: Spec) -> ca.Function:
    """|w|⁺: (q, q̇) ↦ a bound of |δN + δg + δF + d| over the spec's parameter box (module docstring), n×1 each.

    Built from the parameter bases of :mod:`verify.chain`; the radii there are rounded up, so the box covered
    contains the real one.
    """
    arm, unc = spec.arm, spec.uncertainty
    n = arm.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    terms: dict[str, list] = {}  # parameter name -> [radius, its torque vector]
    cor, grav = coriolis_basis(arm, unc), gravity_basis(arm, unc)
    for basis, args in ((cor, ca.vertcat(q[1:], qd)), (grav, q)):
        for name, radius, y in zip(basis.names, basis.pi_radius, basis.y, strict=True):
            v = ca.substitute(y, basis.x, args)
            entry = terms.setdefault(name, [float(radius), ca.SX.zeros(n)])
            entry[1] = entry[1] + v
    w = ca.SX.zeros(n)
    for radius, v in terms.values():
        if radius > 0:
            w = w + radius * ca.fabs(v)
    fric = friction_basis(arm, unc)
    static = dict.fromkeys(range(n), 0.0)  # the largest Coulomb level f_o,i + Δf_i of each joint
    for name, nominal, radius, y in zip(fric.names, fric.pi_nominal, fric.pi_radius, fric.y, strict=True):
        if radius > 0:
            w = w + radius * ca.fabs(ca.substitute(y, fric.x, qd))
        if name.startswith("fc"):
            static[int(name[2:]) - 1] = math.nextafter(float(nominal) + float(radius), math.inf)
    for i, f_max in static.items():  # at q̇_i = 0 the plant's Coulomb torque is anywhere in [-f_i, f_i], Fo is 0
        if f_max > 0:
            w[i] = w[i] + ca.if_else(qd[i] == 0, f_max, 0.0)
    d = np.zeros(n)
    d[:len(unc.disturbance)] = unc.disturbance
    w = w + ca.DM(d)
    return ca.Function("w_bound", [q, qd], [w], ["q", "qd"], ["w"])


def _matrix(path: str, value: Any, *, nonneg: bool, n: int) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GainError(f"{path} = {value!r}: expected a {n}x{n} matrix of numbers") from None
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise GainError(f"{path} = {value!r}: expected a {n}x{n} matrix of finite numbers")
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
    inverse : (τI - B)⁻¹, n×n, entrywise ≥ 0.
    M_inv_upper : sound entrywise bound of |M⁻¹| over the uncertainty box, n×n.
    lambda_, eta : controller constants (n,).
    tau, slope, delta : τ = tanh(slope·δ), the tanh slope and the boundary layer δ.
    w_bound : CasADi Function (q, qd) -> |w|⁺, :func:`mismatch_bound`.
    function : CasADi Function (q, qd, rd, rdd) -> (K, phi_hat), all n-vectors.
    """

    formulation: str
    inverse: np.ndarray
    M_inv_upper: np.ndarray
    lambda_: np.ndarray
    eta: np.ndarray
    tau: float
    slope: float
    delta: float
    w_bound: ca.Function = field(repr=False)
    function: ca.Function = field(init=False, repr=False)

    def __post_init__(self):
        n = self.inverse.shape[0]
        q, qd, rd, rdd = (ca.SX.sym(name, n) for name in ("q", "qd", "rd", "rdd"))
        phi = self.phi_hat(q, qd, rd, rdd)
        fun = ca.Function("gain_law", [q, qd, rd, rdd], [ca.mtimes(ca.DM(self.inverse), phi), phi],
                          ["q", "qd", "rd", "rdd"], ["K", "phi_hat"])
        object.__setattr__(self, "function", fun)

    def phi_hat(self, q, qd, rd, rdd):
        """|φ̂| of eq (22) as a CasADi expression of the state and the reference."""
        lam, eta = ca.DM(self.lambda_), ca.DM(self.eta)
        return (ca.mtimes(ca.DM(self.M_inv_upper), self.w_bound(q, qd))
                + lam * (ca.fabs(qd) + ca.fabs(rd)) + ca.fabs(rdd) + eta)

    def K(self, q, qd, rd, rdd):
        """The minimal gain vector K = (τI - B)⁻¹ |φ̂| (CasADi expression)."""
        return ca.mtimes(ca.DM(self.inverse), self.phi_hat(q, qd, rd, rdd))

    def evaluate(self, q, qd, rd, rdd) -> tuple[np.ndarray, np.ndarray]:
        """K and |φ̂| for arrays of shape (m, n) (or (n,)): the same expression, evaluated numerically."""
        args = [np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, rd, rdd)]
        m = args[0].shape[0]
        K, phi = self.function.map(m)(*[a.T for a in args])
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
    if "c2" in gains:  # the two-link layout repeats c2 (the arm and its box are compared whole by the caller)
        _same("gains.c2", gains.get("c2"), spec.uncertainty.mass[1])
    n = spec.arm.n
    forms = gains.get("formulations")
    entry = forms.get(formulation) if isinstance(forms, dict) else None
    path = f"gains.formulations.{formulation}"
    if not isinstance(entry, dict):
        why = " (table1 is Table I as printed: the paper's design only)" if formulation == "table1" else ""
        raise GainError(f"{path}: missing from the certificate{why}")
    # Table I's entry carries the paper's printed |M⁻¹|, which the paper's own gains used in |φ̂|
    M_inv_path = f"{path}.M_inv_upper" if "M_inv_upper" in entry else "gains.M_inv_upper"
    M_inv_upper = _matrix(M_inv_path, entry.get("M_inv_upper", gains.get("M_inv_upper")), nonneg=True, n=n)
    if entry.get("feasible") is not True or entry.get("inverse") is None:
        raise GainError(f"{path}.inverse = {entry.get('inverse')!r}: no feasible gain for this formulation "
                        f"(tau I - B is not a nonsingular M-matrix)")
    inverse = _matrix(f"{path}.inverse", entry["inverse"], nonneg=True, n=n)
    matrix = _matrix(f"{path}.matrix", entry.get("matrix"), nonneg=False, n=n)
    residual = float(np.abs(inverse @ matrix - np.eye(n)).max())
    if residual > 1e-9:
        raise GainError(f"{path}.inverse = {inverse.tolist()}: not the inverse of matrix {matrix.tolist()} "
                        f"(residual {residual:.3g})")
    return GainLaw(formulation=formulation, inverse=inverse, M_inv_upper=M_inv_upper,
                   lambda_=np.array(ctl.lambda_, dtype=float), eta=np.array(ctl.eta, dtype=float),
                   tau=tau, slope=slope, delta=delta, w_bound=mismatch_bound(spec))
