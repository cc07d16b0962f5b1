"""References r(t) for any number of joints: task space (paper eq 24, 25) through a well-posed inverse kinematics,
or joint space (a minimum-jerk point-to-point move, a sum of sines).

Every reference is one CasADi SX expression of time; ṙ and r̈ are exact derivatives by CasADi's algorithmic
differentiation (through the IK for task space), not finite differences.

Task space (``circle``, ``figure8``). The world path p(t) is eq (24) / (25). For n = 2, r(t) is eq (2) on the
spec's elbow branch, exactly as in the paper. For n ≥ 3 the redundancy is resolved by holding the end-effector
orientation θ_n = q_1 + … + q_n at ``orientation`` and, for n ≥ 4, q_4..q_n at ``hold``: the links 3..n are then a
rigid body of known absolute angles, so the wrist point (joint 3) is w(t) = p(t) − Σ_{j≥3} L_j (cos θ_j, sin θ_j),
(q_1, q_2) is eq (2) for (L_1, L_2) at w, and q_3 = θ_3 − q_1 − q_2 (closed form, no iteration).

A task-space reference is refused (:class:`~sim.errors.SimError`, one line) when any point of it, or the start
point, puts the wrist (the tip for n = 2) outside the open annulus |L1 - L2| < ‖w‖ < L1 + L2: on its boundary
sin q2 = 0 (the elbow singularity, |C| = 1) and outside it eq (2) has no real solution. Eq (2) is evaluated in a
frame turned towards the centre of the wrist's path so that r1 is continuous; a path that winds around the base
(r1 would jump by 2π, and e = q - r with it) is refused.

Joint space (``quintic``, ``sines``) needs no IK and has no singularity.

The certified q ranges (``uncertainty.q``, for q2..qn, up to whole turns as :func:`verify.spec.one_period`) are
*flagged*, not refused: a reference that leaves them is a legitimate simulation, only one that the certificate does
not cover. :func:`q_range_excursions` says where it leaves them (sim warns, and the metrics of each run say whether
the run stayed inside), as the elbow angle of the paper's figure-8 with the q2 range [0, π] does today.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from verify.chain import ChainModel
from verify.model import ArmModel, inverse_kinematics
from verify.spec import JOINT_KINDS, Arm, Trajectory, Uncertainty

from .errors import SimError

__all__ = ["Reference", "reference", "world_path", "end_effector", "chain_tip", "outside_q_ranges",
           "q_range_excursions", "describe_excursions", "SINGULARITY_MARGIN"]

SINGULARITY_MARGIN = 1e-6
"""Smallest |sin q2| = sqrt(1 - C²) a reference may come to: closer than this is treated as crossing."""

_SCAN_POINTS = 20001  # grid on which |C|, the continuity of r, the q ranges and the zeros of ṙ are scanned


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


def chain_tip(lengths, q):
    """Tip (x, y) of the planar chain at relative angles q (eq 1 for n links; CasADi, or numpy with q (n, ...))."""
    lib = ca if isinstance(q, ca.SX | ca.MX) else np
    x = y = theta = 0.0
    for i, L in enumerate(lengths):
        theta = theta + q[i]
        x, y = x + L * lib.cos(theta), y + L * lib.sin(theta)
    return x, y


def _cos_elbow(lengths, x, y):
    """C of eq (2): cos q2 of the point (x, y) for the first two links."""
    L1, L2 = lengths[:2]
    return (x**2 + y**2 - L1**2 - L2**2) / (2 * L1 * L2)


@dataclass(frozen=True)
class Reference:
    """A validated joint-space reference for an n-joint arm.

    Attributes
    ----------
    trajectory : the spec's trajectory.
    lengths : link lengths (L_1..L_n).
    function : CasADi Function t -> (p, r, rdot, rddot), p the tip's reference (2,), r etc. joint space (n,).
    q0 : (n,) joint angles the arm starts from, at rest: the IK of ``start`` (task space, q1 unwrapped to within π
        of r1(0)), or r(0) (joint space).
    min_sin_q2 : smallest |sin q2| of the IK along the reference (after local refinement); None in joint space.
    """

    trajectory: Trajectory
    lengths: tuple[float, ...]
    function: ca.Function
    q0: np.ndarray
    min_sin_q2: float | None

    @property
    def tf(self) -> float:
        return self.trajectory.tf

    @property
    def n(self) -> int:
        return len(self.lengths)

    def symbolic(self, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """(p, r, ṙ, r̈) as SX expressions of the time symbol ``t``."""
        return tuple(self.function(t))

    def torque(self, model: ChainModel | ArmModel) -> ca.Function:
        """τ_ref(t, π, φ) = M(r; π) r̈ + N(r, ṙ; π) + g(r; π) + F(ṙ; φ): the inverse dynamics along the reference.

        It is the torque a perfect tracker spends and, on the sliding manifold near the reference, the
        equivalent control of any sliding-mode law on s = ė + λe. Coulomb friction enters as f∘sign(ṙ), as in
        :class:`verify.chain.ChainModel` (the integrand of the torque floor jumps where a ṙ_i changes sign:
        :meth:`smooth_pieces`).

        Given the paper engine's :class:`verify.model.ArmModel` (two point masses, no gravity), the Function is
        (t, m) -> M(r; m) r̈ + N(r, ṙ; m), the signature sim used before it moved to ChainModel.
        """
        t = ca.SX.sym("t")
        _, r, rdot, rddot = self.symbolic(t)
        if isinstance(model, ArmModel):
            m = ca.SX.sym("m", 2)
            tau = ca.mtimes(model.M(r, m), rddot) + model.N(r, rdot, m)
            return ca.Function("torque", [t, m], [tau], ["t", "m"], ["tau"])
        pi, phi = ca.SX.sym("pi", model.pi_o.size), ca.SX.sym("phi", 2 * model.n)
        tau = model.tau(r, rdot, rddot, pi, phi)
        return ca.Function("torque", [t, pi, phi], [tau], ["t", "pi", "phi"], ["tau"])

    def evaluate(self, t) -> dict[str, np.ndarray]:
        """p, r, rdot, rddot on the time grid ``t`` (shape (N,)): p (N, 2), the others (N, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = self.function.map(t.size)(t[None, :])
        return {k: np.asarray(v).T for k, v in zip(("p", "r", "rdot", "rddot"), out, strict=True)}

    def smooth_pieces(self, joints) -> np.ndarray:
        """[0, t_1, …, t_f]: the times in (0, t_f) where ṙ_i changes sign for some i in ``joints`` (0-based).

        Between them f∘sign(ṙ) is constant, so the inverse dynamics with Coulomb friction is smooth on each piece.
        Sign changes are found on a dense grid and each is refined by Brent's method to solver precision; a zero
        that the grid does not resolve (two sign changes closer than a grid step) is missed, which only costs a
        quadrature its fast convergence on that piece.
        """
        zeros: list[float] = []
        if len(joints) == 0:
            return np.array([0.0, self.tf])
        tt = np.linspace(0.0, self.tf, _SCAN_POINTS)
        rdot = self.evaluate(tt)["rdot"]
        for i in joints:
            sign = np.sign(rdot[:, i])
            nonzero = np.flatnonzero(sign)
            for a, b in zip(nonzero[:-1], nonzero[1:], strict=True):
                if sign[a] != sign[b]:
                    zeros.append(brentq(lambda s, i=i: float(self.function(s)[2][i]), tt[a], tt[b], xtol=1e-14))
        inner = sorted(z for z in zeros if 0.0 < z < self.tf)
        return np.array([0.0, *inner, self.tf])


def reference(traj: Trajectory, arm: Arm) -> Reference:
    """Build and validate the joint-space reference of ``traj`` for ``arm``; raise SimError if unusable."""
    if traj.kind in JOINT_KINDS:
        return _joint_space(traj, arm)
    return _task_space(traj, arm)


def _joint_space(traj: Trajectory, arm: Arm) -> Reference:
    """quintic: q_start + (q_end − q_start)(10s³ − 15s⁴ + 6s⁵), s = t/t_f; sines: offset + Σ a sin(2π f t + φ)."""
    n, t = arm.n, ca.SX.sym("t")
    if traj.kind == "quintic":
        s = t / traj.tf
        blend = s**3 * (10 - 15 * s + 6 * s**2)
        r = ca.DM(traj.q_start) + (ca.DM(traj.q_end) - ca.DM(traj.q_start)) * blend
    else:
        phase = traj.phase or tuple((0.0,) * len(a) for a in traj.amplitude)
        r = ca.vertcat(*(traj.offset[i] + sum(a * ca.sin(2 * math.pi * f * t + ph) for a, f, ph in
                                              zip(traj.amplitude[i], traj.frequency[i], phase[i], strict=True))
                         for i in range(n)))
    fun = _function(t, ca.vertcat(*chain_tip(arm.lengths, r)), r)
    q0 = np.asarray(fun(0.0)[1], dtype=float).ravel()
    return Reference(traj, tuple(arm.lengths), fun, q0, None)


def _function(t: ca.SX, p: ca.SX, r: ca.SX) -> ca.Function:
    """t -> (p, r, ṙ, r̈) with the derivatives by AD."""
    rdot = ca.jacobian(r, t)
    rddot = ca.jacobian(rdot, t)
    return ca.Function("reference", [t], [p, r, rdot, rddot], ["t"], ["p", "r", "rdot", "rddot"])


def _tail(traj: Trajectory, lengths) -> tuple[float, tuple[float, float]]:
    """(θ_3, d): the absolute angle of link 3 and the constant vector from joint 3 to the tip, with the
    orientation θ_n and q_4..q_n held; (0, (0, 0)) for two links."""
    if len(lengths) == 2:
        return 0.0, (0.0, 0.0)
    hold = tuple(traj.hold or ())
    theta3 = traj.orientation - math.fsum(hold)
    thetas = [theta3 + math.fsum(hold[:j]) for j in range(len(lengths) - 2)]  # θ_3..θ_n, θ_n = orientation
    return theta3, (math.fsum(L * math.cos(a) for L, a in zip(lengths[2:], thetas, strict=True)),
                    math.fsum(L * math.sin(a) for L, a in zip(lengths[2:], thetas, strict=True)))


def _task_space(traj: Trajectory, arm: Arm) -> Reference:
    lengths, n = tuple(arm.lengths), arm.n
    theta3, (dx, dy) = _tail(traj, lengths)
    t = ca.SX.sym("t")
    x, y = world_path(traj, t)
    wx, wy = (x, y) if n == 2 else (x - dx, y - dy)  # the wrist point: the tip itself for two links

    def wrist(s):  # numpy, for the scans
        px, py = world_path(traj, s)
        return px - dx, py - dy

    # eq (2) on the wrist path rotated by its centre's polar angle θc, then q1 += θc: the same angles mod 2π, but
    # r1 stays continuous for every path that does not wind around the base.
    theta_c = math.atan2(traj.center[1] - dy, traj.center[0] - dx)
    cs, sn = math.cos(theta_c), math.sin(theta_c)
    q1, q2 = inverse_kinematics(lengths[:2], cs * wx + sn * wy, -sn * wx + cs * wy, traj.elbow)
    r = _joints(q1 + theta_c, q2, theta3, traj, n)
    fun = _function(t, ca.vertcat(x, y), r)

    where = f"trajectory {traj.name!r}"
    what = "" if n == 2 else f" (wrist point, orientation held at {traj.orientation:g} rad)"
    x0, y0 = traj.start
    w0 = (x0 - dx, y0 - dy)
    c_start = _cos_elbow(lengths, *w0)
    if not abs(c_start) < 1:
        raise SimError(f"{where}: start = [{x0}, {y0}] is unreachable or at the elbow singularity{what} "
                       f"(cos q2 = {c_start:.6g}; needs |L1 - L2| < distance from base < L1 + L2)")
    if math.sqrt(1 - c_start**2) < SINGULARITY_MARGIN:
        raise SimError(f"{where}: start = [{x0}, {y0}] is at the elbow singularity (sin q2 ≈ 0){what}")

    min_sin, t_min = _min_sin_q2(wrist, traj.tf, lengths)
    if min_sin < 0:
        raise SimError(f"{where}: the reference leaves the workspace near t = {t_min:.6g} s{what} "
                       f"(|cos q2| = {1 - min_sin:.6g} > 1)")
    if min_sin < SINGULARITY_MARGIN:
        raise SimError(f"{where}: the reference crosses the elbow singularity near t = {t_min:.6g} s{what} "
                       f"(sin q2 = {min_sin:.3g} < {SINGULARITY_MARGIN:g})")

    tt = np.linspace(0.0, traj.tf, _SCAN_POINTS)
    r_scan = np.asarray(fun.map(tt.size)(tt[None, :])[1]).T
    jumps = np.abs(np.diff(r_scan, axis=0)).max(axis=1)
    if np.any(jumps > math.pi / 2):
        k = int(np.argmax(jumps > math.pi / 2))
        raise SimError(f"{where}: the reference winds around the base (r1 would jump by 2π near "
                       f"t = {tt[k]:.6g} s); not supported")

    s1, s2 = inverse_kinematics(lengths[:2], np.float64(w0[0]), np.float64(w0[1]), traj.elbow)
    s1 += 2 * math.pi * round((r_scan[0, 0] - s1) / (2 * math.pi))
    q0 = np.array(_joints(float(s1), float(s2), theta3, traj, n) if n > 2 else [s1, s2], dtype=float).ravel()
    return Reference(traj, lengths, fun, q0, min_sin)


def _joints(q1, q2, theta3: float, traj: Trajectory, n: int):
    """(q1, q2) for two links; (q1, q2, θ3 − q1 − q2, q4..qn held) for n ≥ 3 (CasADi or floats)."""
    if n == 2:
        return ca.vertcat(q1, q2) if isinstance(q1, ca.SX) else [q1, q2]
    rest = [theta3 - q1 - q2, *(traj.hold or ())]
    return ca.vertcat(q1, q2, *rest) if isinstance(q1, ca.SX) else [q1, q2, *rest]


def _sin_q2_abs(point, lengths, t: float) -> float:
    """|sin q2| of the IK at ``point(t)``; negative values report how far outside the workspace it is."""
    x, y = point(np.float64(t))
    c = _cos_elbow(lengths, x, y)
    return float(math.sqrt(1 - c * c)) if abs(c) <= 1 else float(1 - abs(c))


def _min_sin_q2(point, tf: float, lengths) -> tuple[float, float]:
    """(smallest |sin q2| along the point's path over [0, tf], its time): a dense scan, then a bounded local
    search around each local minimum. Negative values are 1 - |C| where |C| > 1 (outside the workspace).

    The path is smooth, so between scan points |C| cannot stray far from its sampled values; the local search
    closes the gap to the true minimum to solver precision. This decides whether a reference is usable, not a
    certificate claim.
    """
    tt = np.linspace(0.0, tf, _SCAN_POINTS)
    x, y = point(tt)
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
        lo, hi = max(0.0, tt[k] - h), min(tf, tt[k] + h)
        res = minimize_scalar(lambda s: _sin_q2_abs(point, lengths, s), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})
        if float(res.fun) < best:
            best, t_best = float(res.fun), float(res.x)
    return best, t_best


def outside_q_ranges(q: np.ndarray, ranges) -> np.ndarray:
    """(N, n − 1) distances (rad) of q_2..q_n (q (N, n)) outside their certified ranges, 0 inside.

    A range [lo, hi] stands for every angle lo + 2πk … hi + 2πk (the bounds depend on the angles through sin and
    cos only, and a range wider than one period is one period, :func:`verify.spec.one_period`): an angle is
    reduced to w in [lo, lo + 2π) and is outside when w > hi, by min(w − hi, lo + 2π − w).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    out = np.zeros((q.shape[0], len(ranges)))
    for k, (lo, hi) in enumerate(ranges):
        w = lo + np.mod(q[:, k + 1] - lo, 2 * np.pi)
        out[:, k] = np.where((w > hi) & ~((q[:, k + 1] >= lo) & (q[:, k + 1] <= hi)),
                             np.minimum(w - hi, lo + 2 * np.pi - w), 0.0)
    return out


def q_range_excursions(ref: Reference, uncertainty: Uncertainty) -> list[dict[str, Any]]:
    """Where the reference leaves the certified q ranges: one entry per joint that does (empty: it stays inside).

    Each entry: ``joint`` (2..n), ``range`` [lo, hi], ``t_first`` and ``t_last`` (first and last grid time
    outside), ``share`` (of the grid points outside) and ``worst`` (largest distance outside, rad). Read on a
    grid of 20001 points: a diagnostic flag, not a certificate claim.
    """
    tt = np.linspace(0.0, ref.tf, _SCAN_POINTS)
    dist = outside_q_ranges(ref.evaluate(tt)["r"], uncertainty.q)
    out = []
    for k, (lo, hi) in enumerate(uncertainty.q):
        bad = np.flatnonzero(dist[:, k] > 0)
        if bad.size:
            out.append({"joint": k + 2, "range": [float(lo), float(hi)], "t_first": float(tt[bad[0]]),
                        "t_last": float(tt[bad[-1]]), "share": float(bad.size / tt.size),
                        "worst": float(dist[:, k].max())})
    return out


def describe_excursions(ref: Reference, excursions: list[dict[str, Any]]) -> str | None:
    """One line for sim's warning (None when the reference stays in the certified q ranges)."""
    if not excursions:
        return None
    parts = [f"q{e['joint']} outside [{e['range'][0]:.4g}, {e['range'][1]:.4g}] for t in "
             f"[{e['t_first']:.4g}, {e['t_last']:.4g}] s (by up to {e['worst']:.3g} rad)" for e in excursions]
    return (f"trajectory {ref.trajectory.name!r} leaves the certified q range: {'; '.join(parts)}; the runs on it "
            "are not covered by the certificate there")


def end_effector(lengths, q: np.ndarray) -> np.ndarray:
    """End-effector positions (N, 2) of joint angles q (N, n)."""
    x, y = chain_tip(lengths, np.asarray(q, dtype=float).T)
    return np.column_stack([x, y])
