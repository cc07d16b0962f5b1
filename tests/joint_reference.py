"""A joint-space reference for n-joint tests and the benchmark, with the attributes of :class:`sim.Reference`.

:func:`joint_reference`: r_i(t) = a_i + (b_i - a_i) σ(t/t_f), σ(s) = 10s³ - 15s⁴ + 6s⁵ (minimum jerk: at rest at
both ends); :func:`sine_reference`: r_i(t) = o_i + A_i sin(2π t/t_f) (ṙ_i changes sign at t_f/4 and 3t_f/4). Each
is written once as a CasADi expression; ṙ, r̈ by algorithmic differentiation.
The tip reference p is the chain's forward kinematics.
Test-local: the spec's own joint-space references belong to :mod:`sim.trajectories`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from verify.chain import ChainModel
from verify.spec import Trajectory


@dataclass(frozen=True)
class JointReference:
    trajectory: Trajectory
    function: ca.Function
    q0: np.ndarray

    @property
    def tf(self) -> float:
        return self.trajectory.tf

    def symbolic(self, t):
        return tuple(self.function(t))

    def evaluate(self, t) -> dict[str, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = self.function.map(t.size)(t[None, :])
        return {k: np.asarray(v).T for k, v in zip(("p", "r", "rdot", "rddot"), out, strict=True)}

    def torque(self, model: ChainModel) -> ca.Function:
        t, pi, phi = ca.SX.sym("t"), ca.SX.sym("pi", model.pi_o.size), ca.SX.sym("phi", 2 * model.n)
        _, r, rd, rdd = self.symbolic(t)
        return ca.Function("torque", [t, pi, phi], [model.tau(r, rd, rdd, pi, phi)], ["t", "pi", "phi"], ["tau"])


def _reference(arm, t, r, tf: float, name: str) -> JointReference:
    rd = ca.jacobian(r, t)
    rdd = ca.jacobian(rd, t)
    p = ChainModel(arm).tip(r)
    fun = ca.Function("reference", [t], [p, r, rd, rdd], ["t"], ["p", "r", "rdot", "rddot"])
    traj = Trajectory(name=name, kind="joint", center=(0.0, 0.0), tf=tf, start=(0.0, 0.0))
    return JointReference(traj, fun, np.asarray(fun(0.0)[1]).ravel())


def joint_reference(arm, start, end, tf: float = 2.0, name: str = "joint") -> JointReference:
    """The minimum-jerk move from ``start`` to ``end`` (n,) in ``tf`` seconds for ``arm``."""
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    t = ca.SX.sym("t")
    s = t / tf
    return _reference(arm, t, ca.DM(a) + ca.DM(b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5), tf, name)


def sine_reference(arm, offset, amplitude, tf: float = 2.0, name: str = "sine") -> JointReference:
    """r_i = offset_i + amplitude_i sin(2π t/tf) for ``arm``."""
    t = ca.SX.sym("t")
    r = ca.DM(np.asarray(offset, dtype=float)) + ca.DM(np.asarray(amplitude, dtype=float)) * ca.sin(2 * np.pi * t / tf)
    return _reference(arm, t, r, tf, name)
