"""The n-link planar chain in CasADi SX: M, N, gravity and friction derived from the Lagrangian, linear in
their parameters.

Joint i turns about z; θ_i = q_1 + … + q_i is the absolute angle of link i, p_i its joint (p_1 = 0),
c_i = p_i + r_i (cos θ_i, sin θ_i) its centre of mass and p_{n+1} the tip, where the payload sits. With the
geometry (L_i, r_i) fixed, the Lagrangian is linear in the inertial parameters π = (m_1..m_n, I_1..I_n, m_p):

    T = Σ_i ½ m_i |ċ_i|² + ½ I_i θ̇_i² + ½ m_p |ṗ_{n+1}|²,   V = g (Σ_i m_i c_i,y + m_p p_{n+1},y)

(gravity along −y of the base), so M(q; π) = Σ_k π_k Y_k(q), N(q, q̇; π) = Σ_k π_k n_k(q, q̇) and
g(q; π) = Σ_k π_k y_k(q), each term derived from the energy of one parameter at unit value. Friction
F(q̇) = b∘q̇ + f∘sign(q̇) is linear in (b, f). The uncertain parameters are exactly these coordinates (a link's
mass scales m_i, m_i r_i and m_i r_i² together because r_i is fixed), so a box of relative uncertainties is a
box in π.

Constants are folded in floating point when the numeric geometry enters the graph (e.g. L_1·r_2 is one rounded
number); :attr:`InertiaBasis.fold` bounds what that costs (:func:`_fold_bounds`), so that consumers (the bound
engine) work on the exact real model, where every Y_k(q) is positive semidefinite.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .spec import Arm, Uncertainty

__all__ = ["InertiaBasis", "VectorBasis", "ChainModel", "parameter_names", "inertia_basis", "coriolis_basis",
           "gravity_basis", "friction_basis"]


@dataclass(frozen=True)
class InertiaBasis:
    """M(q; π) = Σ_k π_k Y_k(q): the mass matrix is linear in the inertial parameters π."""

    n: int                      # joints
    q: ca.SX                    # (n-1)×1 symbols: the relative angles q2..qn (M does not depend on q1)
    Y: tuple[ca.SX, ...]        # p matrices n×n, each a function of q only
    pi_nominal: np.ndarray      # (p,)
    pi_radius: np.ndarray       # (p,) ≥ 0: |δπ_k| ≤ pi_radius[k] is the uncertainty box (rounded up: it covers
    #                             the real box c_k·π_k)
    names: tuple[str, ...]      # e.g. "m1", "I1", ..., "m_payload"
    fold: np.ndarray | None = None  # (p,): per entry, |graph − exact| of Y_k and of ∂Y_k/∂q for every q
    psd: bool = False           # every exact Y_k(q) is positive semidefinite (a kinetic energy's Hessian)


@dataclass(frozen=True)
class VectorBasis:
    """v(x; π) = Σ_k π_k y_k(x): a vector of joint torques linear in its parameters π.

    Parameters with the same name in two bases are the same number (``m1`` in :func:`inertia_basis` and in
    :func:`gravity_basis` is one δm1), so a consumer can keep their perturbations correlated.
    """

    n: int                      # joints
    x: ca.SX                    # the symbols the y_k depend on (see the function that builds the basis)
    y: tuple[ca.SX, ...]        # p vectors n×1
    pi_nominal: np.ndarray      # (p,)
    pi_radius: np.ndarray       # (p,) ≥ 0: |δπ_k| ≤ pi_radius[k]
    names: tuple[str, ...]


def parameter_names(n: int) -> tuple[str, ...]:
    """Names of the inertial parameters π of an n-link chain, in the order of :class:`ChainModel`."""
    return (*(f"m{i + 1}" for i in range(n)), *(f"I{i + 1}" for i in range(n)), "m_payload")


def _symbols(n: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(q, q_rel, q̇): q = (q1; q_rel) with q_rel = q2..qn its own symbol, so that Y_k(q_rel) are Functions."""
    q_rel, qd = ca.SX.sym("q_rel", n - 1), ca.SX.sym("qd", n)
    return ca.vertcat(ca.SX.sym("q1"), q_rel), q_rel, qd


def _points(arm: Arm, q: ca.SX) -> tuple[list[ca.SX], ca.SX]:
    """Centres of mass c_i and the tip p_{n+1} in the base frame, as 2×1 SX (for the potential energy)."""
    theta, coms, joint = q[0], [], ca.SX.zeros(2)
    for i, link in enumerate(arm.links):
        if i:
            theta = theta + q[i]
        u = ca.vertcat(ca.cos(theta), ca.sin(theta))
        coms.append(joint + link.r * u)
        joint = joint + link.length * u
    return coms, joint


def _speed2(levers: list[float], q: ca.SX, omega: list[ca.SX]) -> ca.SX:
    """|v|² of the point Σ_a ℓ_a (cos θ_a, sin θ_a), v = Σ_a ℓ_a ω_a (−sin θ_a, cos θ_a).

    Expanded with e⊥(θ_a)·e⊥(θ_b) = cos(θ_a − θ_b) and θ_a − θ_b = q_{b+1} + … + q_a, so the kinetic energy, and
    with it M and N, are written in the relative angles only (the short closed forms, e.g. M11 = L1² + L2² +
    2 L1 L2 cos q2, rather than a sin² + cos² that interval arithmetic would overestimate).
    """
    total = ca.SX(0)
    for a, la in enumerate(levers):
        total += la * la * omega[a] ** 2
        for b in range(a):
            total += 2 * la * levers[b] * omega[a] * omega[b] * ca.cos(ca.sum1(q[b + 1:a + 1]))
    return total


@functools.lru_cache(maxsize=64)
def _terms(arm: Arm) -> tuple:
    """Per inertial parameter (at unit value): Y_k(q_rel), n_k(q_rel, q̇) and the gravity torque y_k(q)."""
    n = arm.n
    q, q_rel, qd = _symbols(n)
    omega = [ca.sum1(qd[:i + 1]) for i in range(n)]  # absolute angular rates θ̇_i
    L = list(arm.lengths)
    coms, tip = _points(arm, q)
    kinetic = [0.5 * _speed2(L[:i] + [link.r], q, omega) for i, link in enumerate(arm.links)]  # m_i
    kinetic += [0.5 * w**2 for w in omega]  # I_i
    kinetic.append(0.5 * _speed2(L, q, omega))  # m_payload, a point mass at the tip
    potential = [c[1] for c in coms] + [ca.SX(0)] * n + [tip[1]]  # per unit mass and unit g (gravity along −y)
    Y, N, G = [], [], []
    for T, V in zip(kinetic, potential):
        dT_dqd = ca.gradient(T, qd)
        Y.append(ca.simplify(ca.jacobian(dT_dqd, qd)))
        # Lagrange: d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q = M q̈ + N + g, with N = (∂/∂q ∂T/∂q̇) q̇ − ∂T/∂q; T is free of q1
        N.append(ca.simplify(ca.mtimes(ca.jacobian(dT_dqd, q_rel), qd[1:]) - ca.gradient(T, q)))
        G.append(ca.simplify(arm.gravity * ca.gradient(V, q)))
    return q, q_rel, qd, tuple(Y), tuple(N), tuple(G), tip


def _radius(rel, nominal) -> np.ndarray:
    """|δπ_k| ≤ c_k·π_k as floats rounded upward, so that the box covers the real one."""
    from .bounds import _product_rounded  # the one rounding rule of the box (imported late: bounds is heavy)

    return np.array([_product_rounded(float(c), float(p))[1] for c, p in zip(rel, nominal)], dtype=float)


def _pi(arm: Arm, unc: Uncertainty | None) -> tuple[np.ndarray, np.ndarray]:
    """Nominal π and its radius (relative uncertainty × nominal, rounded up), in :func:`parameter_names` order."""
    n = arm.n
    nominal = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass], dtype=float)
    if unc is None:
        return nominal, np.zeros_like(nominal)
    inertia = unc.inertia or (0.0,) * n
    return nominal, _radius([*unc.mass, *inertia, unc.payload], nominal)


def _keep(nominal: np.ndarray, radius: np.ndarray, usable) -> list[int]:
    """Parameters that can contribute: a zero nominal with zero radius adds nothing and is left out."""
    return [k for k in range(nominal.size) if usable(k) and (nominal[k] != 0 or radius[k] != 0)]


def inertia_basis(arm: Arm, uncertainty: Uncertainty | None = None) -> InertiaBasis:
    """M(q; π) = Σ_k π_k Y_k(q2..qn) with the uncertainty box of ``uncertainty`` (None: exact parameters).

    Parameters that are zero and exact (e.g. I_i of a point mass, an absent payload) are left out.
    """
    _, q_rel, _, Y, _, _, _ = _terms(arm)
    nominal, radius = _pi(arm, uncertainty)
    keep = _keep(nominal, radius, lambda k: True)
    names = parameter_names(arm.n)
    fold = _fold_bounds(arm)
    return InertiaBasis(n=arm.n, q=q_rel, Y=tuple(Y[k] for k in keep), pi_nominal=nominal[keep],
                        pi_radius=radius[keep], names=tuple(names[k] for k in keep),
                        fold=np.array([fold[k] for k in keep]), psd=True)


def _fold_bounds(arm: Arm) -> list[float]:
    """Per parameter, a bound on |Y_k,graph − Y_k| entrywise (and on the same for ∂Y_k/∂q_i), for every q.

    The exact Y_k(q) = Tᵀ K T with K_ab = ℓ_a ℓ_b cos(θ_a − θ_b) (``_speed2``; T the 0/1 map q̇ ↦ ω) is a Gram
    matrix, so positive semidefinite for every q: the property :func:`verify.enclose` needs from the *real*
    model. The graph differs from it only in its constants, each an exact combination of the ℓ_a ℓ_b rounded
    by CasADi's constant folding (products, and sums of like terms in ``simplify``: at most n² + 8 correctly
    rounded operations per constant, each off by ≤ u relative), multiplied by cos, sin and 0/1 integers; so
    |graph − exact| ≤ γ_{n²+8}·Σ_{a,b} ℓ_a ℓ_b ≤ 2(n² + 8)u·(Σ ℓ_a)², doubled here for room. Inertia terms (ω²)
    have exact constants. ``tests/test_enclose.py`` compares the graph with an arb evaluation of the exact model.
    """
    n = arm.n
    L = list(arm.lengths)
    u = 2.0**-53
    bound = lambda levers: 4.0 * (n * n + 8) * u * sum(abs(x) for x in levers) ** 2  # noqa: E731
    masses = [bound(L[:i] + [link.r]) for i, link in enumerate(arm.links)]
    return [*masses, *([0.0] * n), bound(L)]


def coriolis_basis(arm: Arm, uncertainty: Uncertainty | None = None) -> VectorBasis:
    """N(q, q̇; π) = Σ_k π_k n_k(q2..qn, q̇); ``x`` = (q2..qn; q̇), (2n − 1)×1. Same parameters as M."""
    _, q_rel, qd, _, N, _, _ = _terms(arm)
    nominal, radius = _pi(arm, uncertainty)
    keep = _keep(nominal, radius, lambda k: True)
    y = tuple(N[k] for k in keep)
    names = parameter_names(arm.n)
    return VectorBasis(n=arm.n, x=ca.vertcat(q_rel, qd), y=y, pi_nominal=nominal[keep], pi_radius=radius[keep],
                       names=tuple(names[k] for k in keep))


def gravity_basis(arm: Arm, uncertainty: Uncertainty | None = None) -> VectorBasis:
    """g(q; π) = Σ_k π_k y_k(q), ``x`` = q (n×1, absolute q1 included); only masses (and payload) enter.

    Empty (no parameters) when ``arm.gravity`` is 0.
    """
    q, _, _, _, _, G, _ = _terms(arm)
    nominal, radius = _pi(arm, uncertainty)
    n = arm.n
    is_mass = (lambda k: not n <= k < 2 * n) if arm.gravity != 0 else (lambda k: False)
    keep = _keep(nominal, radius, is_mass)
    names = parameter_names(n)
    return VectorBasis(n=n, x=q, y=tuple(G[k] for k in keep), pi_nominal=nominal[keep], pi_radius=radius[keep],
                       names=tuple(names[k] for k in keep))


def friction_basis(arm: Arm, uncertainty: Uncertainty | None = None) -> VectorBasis:
    """F(q̇) = Σ_i b_i q̇_i e_i + f_i sign(q̇_i) e_i, ``x`` = q̇; parameters ``b<i>`` and ``fc<i>``.

    sign(0) = 0 here; a bound needs only |f_i sign(q̇_i)| ≤ f_i, which holds for any value in [-1, 1].
    """
    n = arm.n
    qd = ca.SX.sym("qd", n)
    e = [ca.DM.eye(n)[:, i] for i in range(n)]
    y = [qd[i] * e[i] for i in range(n)] + [ca.sign(qd[i]) * e[i] for i in range(n)]
    nominal = np.array([*(k.viscous for k in arm.links), *(k.coulomb for k in arm.links)], dtype=float)
    rel = 2 * (uncertainty.friction or (0.0,) * n) if uncertainty is not None else (0.0,) * (2 * n)
    radius = _radius(rel, nominal)
    keep = _keep(nominal, radius, lambda k: True)
    names = (*(f"b{i + 1}" for i in range(n)), *(f"fc{i + 1}" for i in range(n)))
    return VectorBasis(n=n, x=qd, y=tuple(ca.SX(y[k]) for k in keep), pi_nominal=nominal[keep],
                       pi_radius=radius[keep], names=tuple(names[k] for k in keep))


class ChainModel:
    """The dynamics M(q) q̈ + N(q, q̇) + g(q) + F(q̇) = τ of an arm, with the parameters as inputs.

    Attributes (CasADi Functions; π in :func:`parameter_names` order, φ = (b_1..b_n, f_1..f_n))
    ----------------------------------------------------------------------------------------------
    M(q, pi) : n×n mass matrix.
    N(q, qd, pi) : n×1 Coriolis/centrifugal torques.
    g(q, pi) : n×1 gravity torques (gravity along −y of the base).
    F(qd, phi) : n×1 friction torques.
    tau(q, qd, qdd, pi, phi) : inverse dynamics M q̈ + N + g + F.
    tip(q) : 2×1 position of the tip (where the payload is).
    pi_o, phi_o : nominal parameters (numpy).
    """

    def __init__(self, arm: Arm):
        self.arm, self.n = arm, arm.n
        q, q_rel, qd, Y, N, G, tip = _terms(arm)
        n = self.n
        self.names = parameter_names(n)
        self.pi_o, _ = _pi(arm, None)
        self.phi_o = np.array([*(k.viscous for k in arm.links), *(k.coulomb for k in arm.links)], dtype=float)
        pi, phi, qdd = ca.SX.sym("pi", len(Y)), ca.SX.sym("phi", 2 * n), ca.SX.sym("qdd", n)
        M_rel = sum((pi[k] * Y[k] for k in range(len(Y))), ca.SX.zeros(n, n))
        M = ca.substitute(M_rel, q_rel, q[1:])
        Nv = sum((pi[k] * N[k] for k in range(len(N))), ca.SX.zeros(n))
        Gv = sum((pi[k] * G[k] for k in range(len(G))), ca.SX.zeros(n))
        Fv = phi[:n] * qd + phi[n:] * ca.sign(qd)
        self.M = ca.Function("M", [q, pi], [M], ["q", "pi"], ["M"])
        self.N = ca.Function("N", [q, qd, pi], [Nv], ["q", "qd", "pi"], ["N"])
        self.g = ca.Function("g", [q, pi], [Gv], ["q", "pi"], ["g"])
        self.F = ca.Function("F", [qd, phi], [Fv], ["qd", "phi"], ["F"])
        self.tau = ca.Function("tau", [q, qd, qdd, pi, phi], [ca.mtimes(M, qdd) + Nv + Gv + Fv],
                               ["q", "qd", "qdd", "pi", "phi"], ["tau"])
        self.tip = ca.Function("tip", [q], [tip], ["q"], ["tip"])
