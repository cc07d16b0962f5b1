"""The two-link arm in CasADi SX: Lagrangian dynamics, kinematics, nominal/perturbation split.

M(q) and N(q, q̇) are *derived* from the Lagrangian of the point-mass arm (paper Fig. 1, planar, no
gravity), not typed in. Because M and N are linear in the masses, the perturbation terms of eq (8) and (11) are
the same functions evaluated at the mass perturbations: δM(q; δm) = M(q; δm), δN(q, q̇; δm) = N(q, q̇; δm).

Errata of the paper that this module corrects (tests compare against the printed forms):

* eq (4): n1 = -L1 L2 M2 (2 q̇1 q̇2 + q̇2²) sin q2; the paper prints ``- q̇2²``.
* eq (11): δM12 = L2² δm2 + L1 L2 δm2 cos q2 (the paper drops the cosine term) and δM22 = L2² δm2 (not written).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from .spec import Arm

__all__ = ["ArmModel", "lagrangian", "box_expressions", "inv2", "forward_kinematics", "inverse_kinematics",
           "spectral_norm_sym2"]


def inv2(A: ca.SX) -> ca.SX:
    """Inverse of a 2×2 matrix by the adjugate: a short expression graph that interval arithmetic can walk."""
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = a * d - b * c
    return ca.vertcat(ca.horzcat(d, -b), ca.horzcat(-c, a)) / det


def spectral_norm_sym2(S: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(λmax, -λmin) of a symmetric 2×2 matrix; ‖S‖₂ is the larger of the two.

    Returned separately because each is smooth where the discriminant is positive, which lets branch and bound
    use the mean-value form; their maximum is not.
    """
    mean = (S[0, 0] + S[1, 1]) / 2
    radius = ca.sqrt(((S[0, 0] - S[1, 1]) / 2) ** 2 + S[0, 1] ** 2)
    return mean + radius, radius - mean


def forward_kinematics(lengths, q):
    """End-effector position (eq 1) for CasADi or numpy q; returns (x, y)."""
    L1, L2 = lengths
    lib = ca if isinstance(q, ca.SX | ca.MX) else np
    x = L1 * lib.cos(q[0]) + L2 * lib.cos(q[0] + q[1])
    y = L1 * lib.sin(q[0]) + L2 * lib.sin(q[0] + q[1])
    return x, y


def inverse_kinematics(lengths, x, y, elbow: str = "positive"):
    """Joint angles (eq 2) for CasADi or numpy (x, y).

    ``elbow="positive"`` takes D = +sqrt(1 - C²), so q2 ∈ [0, π]; ``"negative"`` the other branch.
    Points outside the workspace (|C| > 1) give NaN in numpy; callers check :func:`ik_reachable`.
    """
    L1, L2 = lengths
    lib = ca if isinstance(x, ca.SX | ca.MX) else np
    C = (x**2 + y**2 - L1**2 - L2**2) / (2 * L1 * L2)
    sign = 1.0 if elbow == "positive" else -1.0
    D = sign * lib.sqrt(1 - C**2)
    q2 = lib.arctan2(D, C) if lib is np else ca.atan2(D, C)
    atan2 = np.arctan2 if lib is np else ca.atan2
    q1 = atan2(y, x) - atan2(L2 * lib.sin(q2), L1 + L2 * lib.cos(q2))
    return q1, q2


@functools.cache
def lagrangian() -> tuple[ca.Function, ca.Function]:
    """M(q, m, L) and N(q, q̇, m, L) derived from the Lagrangian, with the lengths L as symbols too.

    Deriving with symbolic lengths keeps every constant of the graph exact: CasADi folds constant
    subexpressions in floating point, so numeric lengths would leave rounded products such as L1·L2 in it.
    """
    q, qd, m, L = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("m", 2), ca.SX.sym("L", 2)
    # Lagrangian of two point masses: T = ½ M1 |v1|² + ½ M2 |v2|², V = 0 (horizontal plane).
    p1 = ca.vertcat(L[0] * ca.cos(q[0]), L[0] * ca.sin(q[0]))
    p2 = p1 + ca.vertcat(L[1] * ca.cos(q[0] + q[1]), L[1] * ca.sin(q[0] + q[1]))
    v1, v2 = ca.jtimes(p1, q, qd), ca.jtimes(p2, q, qd)
    T = 0.5 * m[0] * ca.dot(v1, v1) + 0.5 * m[1] * ca.dot(v2, v2)
    dT_dqd = ca.gradient(T, qd)
    M = ca.simplify(ca.jacobian(dT_dqd, qd))
    # d/dt ∂T/∂q̇ - ∂T/∂q = M q̈ + N with N = (∂/∂q ∂T/∂q̇) q̇ - ∂T/∂q.
    N = ca.simplify(ca.mtimes(ca.jacobian(dT_dqd, q), qd) - ca.gradient(T, q))
    return (ca.Function("M_L", [q, m, L], [M], ["q", "m", "L"], ["M"]),
            ca.Function("N_L", [q, qd, m, L], [N], ["q", "qd", "m", "L"], ["N"]))


def box_expressions(lengths, masses, q2_for_M_o=None) -> dict[str, ca.SX]:
    """The matrices over the uncertainty box as SX expressions of the symbol ``x = (δm1, δm2, q2)``.

    ``lengths`` and ``masses`` (nominal) may be numbers or SX symbols. Returns a dict with the symbol under
    ``"x"`` and the 2×2 matrices ``delta_G``, ``M_inv``, ``delta_G_M_o`` (= ΔG·Mo = -M⁻¹δM),
    ``abs_delta_G_abs_M_o`` (= |ΔG|·|Mo|), ``M_o`` and the pair ``delta_G_eig`` = (λmax, -λmin) of ΔG. With
    ``q2_for_M_o`` given, Mo (and so G) is frozen at that elbow angle while δM follows q2: the paper's
    procedure of Section III, step 2.
    """
    M_L, _ = lagrangian()
    L, m_o = ca.vertcat(*lengths), ca.vertcat(*masses)
    x = ca.SX.sym("x", 3)
    q = ca.vertcat(0, x[2])
    q_o = q if q2_for_M_o is None else ca.vertcat(0, q2_for_M_o)
    M_o = M_L(q_o, m_o, L)
    M_inv = inv2(M_o + M_L(q, x[:2], L))  # δM(q; δm) = M(q; δm) by linearity in the masses
    delta_G = M_inv - inv2(M_o)
    return {
        "x": x,
        "M_o": M_o,
        "M_inv": M_inv,
        "delta_G": delta_G,
        "delta_G_M_o": ca.mtimes(delta_G, M_o),
        "abs_delta_G_abs_M_o": ca.mtimes(ca.fabs(delta_G), ca.fabs(M_o)),
        "delta_G_eig": ca.vertcat(*spectral_norm_sym2(delta_G)),
    }


class ArmModel:
    """Symbolic model of the arm of a spec.

    Attributes (CasADi Functions)
    ------------------------------
    M(q, m) : mass matrix from the Lagrangian, 2×2.
    N(q, q̇, m) : Coriolis/centrifugal vector from the Lagrangian, 2×1.
    M_paper(q, m), N_paper(q, q̇, m) : eq (3)-(4) exactly as printed (for comparison only).
    dM_paper(q, dm) : eq (11) exactly as printed (δM12 = L2² δm2, δM22 taken as 0 since it is not written).
    """

    def __init__(self, arm: Arm):
        self.arm = arm
        self.lengths = tuple(arm.lengths)
        self.masses = tuple(arm.masses)
        L1, L2 = self.lengths
        q, qd, m = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("m", 2)
        self._q, self._qd, self._m = q, qd, m
        M_L, N_L = lagrangian()
        L = ca.DM(self.lengths)
        self.M = ca.Function("M", [q, m], [M_L(q, m, L)], ["q", "m"], ["M"])
        self.N = ca.Function("N", [q, qd, m], [N_L(q, qd, m, L)], ["q", "qd", "m"], ["N"])

        c2, s2 = ca.cos(q[1]), ca.sin(q[1])
        m11 = L1**2 * (m[0] + m[1]) + L2**2 * m[1] + 2 * L1 * L2 * m[1] * c2
        m12 = L2**2 * m[1] + L1 * L2 * m[1] * c2
        m22 = L2**2 * m[1]
        n1 = -L1 * L2 * m[1] * (2 * qd[0] * qd[1] - qd[1] ** 2) * s2  # the printed (wrong) sign
        n2 = L1 * L2 * m[1] * qd[0] ** 2 * s2
        self.M_paper = ca.Function("M_paper", [q, m], [ca.vertcat(ca.horzcat(m11, m12), ca.horzcat(m12, m22))])
        self.N_paper = ca.Function("N_paper", [q, qd, m], [ca.vertcat(n1, n2)])
        dm = m  # eq (11) as printed, read with δm in place of M
        d11 = L1**2 * (dm[0] + dm[1]) + L2**2 * dm[1] + 2 * L1 * L2 * dm[1] * c2
        d12 = L2**2 * dm[1]
        self.dM_paper = ca.Function("dM_paper", [q, m], [ca.vertcat(ca.horzcat(d11, d12), ca.horzcat(d12, 0))])

    # --- nominal / perturbation split (eq 6-12) -------------------------------------------------------------
    def nominal_masses(self) -> ca.DM:
        return ca.DM(self.masses)

    def M_o(self, q) -> ca.SX:
        """Nominal mass matrix Mo(q) (eq 10)."""
        return self.M(q, self.nominal_masses())

    def delta_M(self, q, dm) -> ca.SX:
        """Perturbation δM(q; δm) = M(q; M̃ + δm) - M(q; M̃) = M(q; δm), by linearity in the masses."""
        return self.M(q, dm)

    def N_o(self, q, qd) -> ca.SX:
        """Nominal Coriolis vector No (eq 8), the feed-forward u0 of eq (23)."""
        return self.N(q, qd, self.nominal_masses())

    def delta_N(self, q, qd, dm) -> ca.SX:
        """Perturbation δN (eq 8) = N(q, q̇; δm)."""
        return self.N(q, qd, dm)

    def G(self, q) -> ca.SX:
        """G = Mo⁻¹ (eq 12)."""
        return inv2(self.M_o(q))

    def delta_G(self, q, dm) -> ca.SX:
        """ΔG = M⁻¹ - Mo⁻¹ by direct inversion, with M = Mo + δM."""
        return inv2(self.M_o(q) + self.delta_M(q, dm)) - self.G(q)

    def delta_G_lemma(self, q, dm) -> ca.SX:
        """ΔG = -G (G + δM⁻¹)⁻¹ G by the matrix-inversion lemma (eq 12); needs δM invertible."""
        G = self.G(q)
        return -ca.mtimes([G, inv2(G + inv2(self.delta_M(q, dm))), G])

    # --- worst-case functions of x = (δm1, δm2, q2) ---------------------------------------------------------
    def box_functions(self, q2_for_M_o=None) -> dict[str, ca.SX]:
        """:func:`box_expressions` for this arm's (numeric) lengths and nominal masses."""
        return box_expressions(self.lengths, self.masses, q2_for_M_o)
