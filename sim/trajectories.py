"""References of paper Section IV: circle (eq 24) and figure-8 (eq 25) mapped to joint space by eq (2).

The world path is written once as a CasADi SX expression of time; r(t) is the inverse kinematics of eq (2) on
the spec's elbow branch, and ṙ, r̈ are exact derivatives by CasADi's algorithmic differentiation through the
IK, not finite differences.

A reference is refused (:class:`~sim.errors.SimError`) when any point of it, or the start point, is outside
the open annulus |L1 - L2| < ‖p‖ < L1 + L2: on its boundary sin q2 = 0 (the elbow singularity, |C| = 1) and
outside it eq (2) has no real solution. Eq (2) is evaluated in a frame turned towards the path's centre so that
r1 is continuous; a path that winds around the base (r1 would jump by 2π, and e = q - r with it) is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from verify.model import ArmModel, forward_kinematics, inverse_kinematics
from verify.spec import Arm, Trajectory

from .errors import SimError

__all__ = ["Reference", "reference", "world_path", "end_effector", "SINGULARITY_MARGIN"]

SINGULARITY_MARGIN = 1e-6
"""Smallest |sin q2| = sqrt(1 - C²) a reference may come to: closer than this is treated as crossing."""

_SCAN_POINTS = 20001  # grid on which |C| and the r1 continuity are scanned before local refinement


def world_path(traj: Trajectory, t):
    """End-effector reference (x_d, y_d) of eq (24) / (25) at time t (CasADi or numpy)."""
    lib = ca if isinstance(t, ca.SX | ca.MX) else np
    phase = 2 * math.pi * t / traj.tf
    psi = phase - lib.sin(phase)
    xc, yc = traj.center
    if traj.kind == "circle":
        return xc + traj.radius * lib.cos(psi), yc + traj.radius * lib.sin(psi)
    if traj.kind == "figure8":
        return xc + traj.length * lib.cos(psi), yc + traj.width * lib.sin(psi) * lib.cos(psi)
    raise SimError(f"trajectory {traj.name!r}: kind = {traj.kind!r} is not circle or figure8")


def _cos_elbow(lengths, x, y):
    """C of eq (2): cos q2 of the point (x, y)."""
    L1, L2 = lengths
    return (x**2 + y**2 - L1**2 - L2**2) / (2 * L1 * L2)


@dataclass(frozen=True)
class Reference:
    """A validated joint-space reference.

    Attributes
    ----------
    trajectory : the spec's trajectory.
    lengths : link lengths (L1, L2).
    function : CasADi Function t -> (p, r, rdot, rddot), p the world point (2,), r etc. joint space (2,).
    q0 : joint angles of the start point on the same elbow branch, q1 unwrapped to within π of r1(0).
    min_sin_q2 : smallest |sin q2| along the reference (after local refinement).
    """

    trajectory: Trajectory
    lengths: tuple[float, float]
    function: ca.Function
    q0: np.ndarray
    min_sin_q2: float

    @property
    def tf(self) -> float:
        return self.trajectory.tf

    def symbolic(self, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """(p, r, ṙ, r̈) as SX expressions of the time symbol ``t``."""
        return tuple(self.function(t))

    def torque(self, model: ArmModel) -> ca.Function:
        """τ_ref(t, m) = M(r; m) r̈ + N(r, ṙ; m): the inverse dynamics along the reference for masses m.

        It is the torque a perfect tracker spends and, on the sliding manifold near the reference, the
        equivalent control of any sliding-mode law on s = ė + λe.
        """
        t, m = ca.SX.sym("t"), ca.SX.sym("m", 2)
        _, r, rdot, rddot = self.symbolic(t)
        tau = ca.mtimes(model.M(r, m), rddot) + model.N(r, rdot, m)
        return ca.Function("torque", [t, m], [tau], ["t", "m"], ["tau"])

    def evaluate(self, t) -> dict[str, np.ndarray]:
        """p, r, rdot, rddot on the time grid ``t`` (shape (n,)), each (n, 2)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = self.function.map(t.size)(t[None, :])
        return {k: np.asarray(v).T for k, v in zip(("p", "r", "rdot", "rddot"), out, strict=True)}


def reference(traj: Trajectory, arm: Arm) -> Reference:
    """Build and validate the joint-space reference of ``traj`` for ``arm``; raise SimError if unusable."""
    lengths = tuple(arm.lengths)
    t = ca.SX.sym("t")
    x, y = world_path(traj, t)
    # eq (2) on the path rotated by the centre's polar angle θc, then q1 += θc: the same angles mod 2π, but
    # r1 stays continuous for every path that does not wind around the base.
    theta_c = math.atan2(traj.center[1], traj.center[0])
    cs, sn = math.cos(theta_c), math.sin(theta_c)
    q1, q2 = inverse_kinematics(lengths, cs * x + sn * y, -sn * x + cs * y, traj.elbow)
    r = ca.vertcat(q1 + theta_c, q2)
    rdot = ca.jacobian(r, t)
    rddot = ca.jacobian(rdot, t)
    p = ca.vertcat(x, y)
    fun = ca.Function("reference", [t], [p, r, rdot, rddot], ["t"], ["p", "r", "rdot", "rddot"])

    where = f"trajectory {traj.name!r}"
    x0, y0 = traj.start
    c_start = _cos_elbow(lengths, x0, y0)
    if not abs(c_start) < 1:
        raise SimError(f"{where}: start = [{x0}, {y0}] is unreachable or at the elbow singularity "
                       f"(cos q2 = {c_start:.6g}; needs |L1 - L2| < distance from base < L1 + L2)")
    if math.sqrt(1 - c_start**2) < SINGULARITY_MARGIN:
        raise SimError(f"{where}: start = [{x0}, {y0}] is at the elbow singularity (sin q2 ≈ 0)")

    min_sin, t_min = _min_sin_q2(traj, lengths)
    if min_sin < 0:
        raise SimError(f"{where}: the reference leaves the workspace near t = {t_min:.6g} s "
                       f"(|cos q2| = {1 - min_sin:.6g} > 1)")
    if min_sin < SINGULARITY_MARGIN:
        raise SimError(f"{where}: the reference crosses the elbow singularity near t = {t_min:.6g} s "
                       f"(sin q2 = {min_sin:.3g} < {SINGULARITY_MARGIN:g})")

    tt = np.linspace(0.0, traj.tf, _SCAN_POINTS)
    r_scan = np.asarray(fun.map(tt.size)(tt[None, :])[1]).T
    jumps = np.abs(np.diff(r_scan, axis=0)).max(axis=1)
    if np.any(jumps > math.pi / 2):
        k = int(np.argmax(jumps > math.pi / 2))
        raise SimError(f"{where}: the reference winds around the base (r1 would jump by 2π near "
                       f"t = {tt[k]:.6g} s); not supported")

    q0 = np.array(inverse_kinematics(lengths, np.float64(x0), np.float64(y0), traj.elbow), dtype=float)
    q0[0] += 2 * math.pi * round((r_scan[0, 0] - q0[0]) / (2 * math.pi))
    return Reference(traj, lengths, fun, q0, min_sin)


def _sin_q2_abs(traj: Trajectory, lengths, t: float) -> float:
    """|sin q2| of the reference at t; negative values report how far outside the workspace it is."""
    x, y = world_path(traj, np.float64(t))
    c = _cos_elbow(lengths, x, y)
    return float(math.sqrt(1 - c * c)) if abs(c) <= 1 else float(1 - abs(c))


def _min_sin_q2(traj: Trajectory, lengths) -> tuple[float, float]:
    """(smallest |sin q2| along the path, its time): a dense scan, then a bounded local search around each
    local minimum. Negative values are 1 - |C| where |C| > 1 (outside the workspace).

    The path is smooth, so between scan points |C| cannot stray far from its sampled values; the local search
    closes the gap to the true minimum to solver precision. This decides whether a reference is usable, not a
    certificate claim.
    """
    tt = np.linspace(0.0, traj.tf, _SCAN_POINTS)
    x, y = world_path(traj, tt)
    c = np.abs(_cos_elbow(lengths, x, y))
    if np.any(c >= 1):
        k = int(np.argmax(c))
        return float(1 - c[k]), float(tt[k])
    sin = np.sqrt(1 - c * c)
    k = int(np.argmin(sin))
    best, t_best = float(sin[k]), float(tt[k])
    h = tt[1] - tt[0]
    interior = np.flatnonzero((sin[1:-1] <= sin[:-2]) & (sin[1:-1] <= sin[2:])) + 1
    for k in [0, *interior.tolist(), tt.size - 1]:
        lo, hi = max(0.0, tt[k] - h), min(traj.tf, tt[k] + h)
        res = minimize_scalar(lambda s: _sin_q2_abs(traj, lengths, s), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})
        if float(res.fun) < best:
            best, t_best = float(res.fun), float(res.x)
    return best, t_best


def end_effector(lengths, q: np.ndarray) -> np.ndarray:
    """End-effector positions (n, 2) of joint angles q (n, 2)."""
    x, y = forward_kinematics(lengths, q.T)
    return np.column_stack([x, y])
