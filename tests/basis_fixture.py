"""Test helper: :class:`InertiaBasis` objects for planar chains, built here until part A's model lands.

M(q; π) = Σ_k π_k Y_k(q) for a planar serial chain whose link i has mass m_i with its centre of mass at c_i
along the link and rotational inertia I_i about it, plus an optional point payload at the tip:

* mass m_i contributes Y = J_ciᵀ J_ci, J_ci the position Jacobian of the centre of mass of link i;
* inertia I_i contributes Y = J_ωiᵀ J_ωi with J_ωi = (1, …, 1, 0, …, 0) (i ones): the angular velocity of link i
  is q̇1 + … + q̇i;
* the payload contributes Y = J_tipᵀ J_tip.

The Jacobians come from CasADi's ``jacobian`` of the forward kinematics, so for two point masses at the link tips
this is M of the paper's eq (3). q1 is set to 0: M does not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["InertiaBasis", "point_mass_basis", "rod_chain_basis", "paper_basis", "scale_family"]


@dataclass(frozen=True)
class InertiaBasis:
    """M(q; π) = Σ_k π_k Y_k(q): the mass matrix is linear in the inertial parameters π."""

    n: int
    q: ca.SX
    Y: tuple
    pi_nominal: np.ndarray
    pi_radius: np.ndarray
    names: tuple


def _chain(n: int):
    """Symbols q2..qn, the full joint vector (q1 a symbol too, for ``jacobian``) and the absolute link angles."""
    full = ca.SX.sym("q", n)
    theta = [ca.sum1(full[: i + 1]) for i in range(n)]
    return full[1:], full, theta


def _drop_q1(Y: ca.SX, full: ca.SX) -> ca.SX:
    """Y with q1 = 0 (M does not depend on q1: only differences of link angles remain after simplification)."""
    return ca.simplify(ca.substitute(Y, full[0], 0))


def rod_chain_basis(lengths, masses, com=None, inertia=None, payload: float = 0.0, *, mass_rel=0.1,
                    inertia_rel=0.1, payload_rel=0.2, point_masses: bool = False) -> InertiaBasis:
    """Basis of a planar chain; ``com`` defaults to the link length (point mass at the tip), ``inertia`` to 0.

    With ``point_masses`` the inertia parameters are left out (the paper's model: masses only).
    """
    n = len(lengths)
    com = list(lengths) if com is None else list(com)
    inertia = [0.0] * n if inertia is None else list(inertia)
    mass_rel = np.broadcast_to(np.asarray(mass_rel, dtype=float), (n,))
    inertia_rel = np.broadcast_to(np.asarray(inertia_rel, dtype=float), (n,))
    q, full, theta = _chain(n)
    joint = ca.SX.zeros(2, 1)
    Y, pi0, rad, names = [], [], [], []
    for i in range(n):
        u = ca.vertcat(ca.cos(theta[i]), ca.sin(theta[i]))
        c = joint + com[i] * u
        Jc = ca.jacobian(c, full)
        Y.append(_drop_q1(ca.mtimes(Jc.T, Jc), full))
        pi0.append(masses[i])
        rad.append(mass_rel[i] * masses[i])
        names.append(f"m{i + 1}")
        if not point_masses:
            Jw = ca.DM([[1.0] * (i + 1) + [0.0] * (n - i - 1)])
            Y.append(ca.SX(ca.mtimes(Jw.T, Jw)))
            pi0.append(inertia[i])
            rad.append(inertia_rel[i] * inertia[i])
            names.append(f"I{i + 1}")
        joint = joint + lengths[i] * u
    if payload:
        Jt = ca.jacobian(joint, full)
        Y.append(_drop_q1(ca.mtimes(Jt.T, Jt), full))
        pi0.append(payload)
        rad.append(payload_rel * payload)
        names.append("payload")
    return InertiaBasis(n, q, tuple(Y), np.array(pi0, dtype=float), np.array(rad, dtype=float), tuple(names))


def point_mass_basis(lengths, masses, rel) -> InertiaBasis:
    """Point masses at the link tips, |δm_i| ≤ rel_i·m_i (the paper's model for n = 2)."""
    return rod_chain_basis(lengths, masses, mass_rel=rel, point_masses=True)


def paper_basis(spec) -> tuple[InertiaBasis, np.ndarray, np.ndarray]:
    """The paper's arm of a :class:`verify.spec.Spec`: the basis and its q2 box (lo, hi).

    The parameter radii are the float products c_i·M̃_i rounded *outwards* (as :func:`verify.bounds.box_of`
    does), so this box contains the real one.
    """
    from verify.bounds import box_of

    box = box_of(spec)
    b = point_mass_basis(spec.arm.lengths, spec.arm.masses, spec.uncertainty.mass)
    b = InertiaBasis(b.n, b.q, b.Y, b.pi_nominal, np.array(box.hi[:2]), b.names)
    return b, np.array([box.lo[2]]), np.array([box.hi[2]])


def scale_family(n: int) -> tuple[InertiaBasis, np.ndarray, np.ndarray]:
    """The benchmark family of issue 9: rod links, payload, ±10 % masses and inertias, ±20 % payload, q ∈ [−π, π].

    Links of 0.5 m and 2 kg, uniform rods (com at the middle, I = m L²/12), payload 0.5 kg at the tip.
    """
    L, m = 0.5, 2.0
    b = rod_chain_basis([L] * n, [m] * n, [L / 2] * n, [m * L * L / 12] * n, payload=0.5)
    return b, np.full(n - 1, -np.pi), np.full(n - 1, np.pi)


def example_spec(name: str):
    """A spec of examples/nlink/ by name; ``arm4_full`` is arm4.toml over its box before it was narrowed to a
    task envelope: full joint turns, ±10 % masses and inertias, ±20 % payload (the hard case of the engine's
    tests: the stretched-out arm inside, where the E-forms fail and Mo is worst conditioned)."""
    import dataclasses
    import math
    from pathlib import Path

    from verify.spec import load_spec

    here = Path(__file__).parent.parent / "examples" / "nlink"
    if name != "arm4_full":
        return load_spec(here / f"{name}.toml")
    spec = load_spec(here / "arm4.toml")
    n = spec.arm.n
    unc = dataclasses.replace(spec.uncertainty, mass=(0.1,) * n, inertia=(0.1,) * n, payload=0.2,
                              q=((-math.pi, math.pi),) * (n - 1))
    return dataclasses.replace(spec, uncertainty=unc)
