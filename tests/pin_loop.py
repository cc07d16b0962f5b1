"""The closed loop written with Pinocchio, for cross-checks (tests) and the benchmark: ABA for the true plant,
CRBA/RNEA for the nominal model and the unit-parameter models of |w|⁺; nothing from verify.chain or CasADi.

Controllers: ``proposed`` (eq 23 with nominal gravity and friction, K = (τI - B)⁻¹|φ̂| from a gain law's numbers)
and ``componentwise``; the reference is a numpy function t -> (r, ṙ, r̈).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp
from test_chain_pinocchio import crba, pinocchio_model


def quintic(start, end, tf: float):
    """t -> (r, ṙ, r̈) of the minimum-jerk move (closed form)."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    d = end - start

    def fun(t):
        s = t / tf
        return (start + d * (10 * s**3 - 15 * s**4 + 6 * s**5), d * (30 * s**2 - 60 * s**3 + 30 * s**4) / tf,
                d * (60 * s - 180 * s**2 + 120 * s**3) / tf**2)

    return fun


class PinocchioLoop:
    """One controller at one parameter point ``point`` (π, φ physical) of ``spec``, reference ``reference``."""

    def __init__(self, spec, point, controller, reference, gains=None, U=None):
        arm, n = spec.arm, spec.arm.n
        self.n, self.spec, self.controller, self.reference, self.gains, self.U = n, spec, controller, reference, \
            gains, U
        self.true = pinocchio_model(arm, point.pi)
        pi_o = np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass])
        self.nominal = pinocchio_model(arm, pi_o)
        self.phi, self.phi_o = point.phi, np.array([*(k.viscous for k in arm.links), *(k.coulomb for k in arm.links)])
        unc = spec.uncertainty
        rel = np.array([*unc.mass, *unc.inertia, unc.payload])
        self.units = [(r * p, pinocchio_model(arm, np.eye(pi_o.size)[k])) for k, (r, p) in enumerate(zip(rel, pi_o))
                      if r * p > 0]
        self.dphi = np.r_[unc.friction, unc.friction] * self.phi_o
        sim = spec.simulation
        self.a = np.asarray(sim.disturbance_amplitude) if sim.disturbance == "sine" else np.zeros(n)
        self.w = 2 * np.pi * sim.disturbance_frequency
        self.vs = sim.coulomb_smoothing
        ctl = spec.controller
        self.lam, self.eta, self.slope = np.asarray(ctl.lambda_), np.asarray(ctl.eta), ctl.tanh_slope

    def friction(self, qd, phi):
        return phi[:self.n] * qd + phi[self.n:] * np.tanh(qd / self.vs)

    def control(self, t, q, qd):
        r, rd, rdd = self.reference(t)
        s = (qd - rd) + self.lam * (q - r)
        if self.controller == "componentwise":
            return -self.U * np.tanh(self.slope * s)
        g = self.gains
        w = sum((d * np.abs(pin.rnea(*model, q, qd, 0 * qd)) for d, model in self.units), np.zeros(self.n))
        w = w + self.dphi[:self.n] * np.abs(qd) + self.dphi[self.n:] + np.asarray(self.spec.uncertainty.disturbance)
        K = g.inverse @ (g.M_inv_upper @ w + self.lam * (np.abs(qd) + np.abs(rd)) + np.abs(rdd) + self.eta)
        V = -K * np.tanh(self.slope * s)
        return (crba(*self.nominal, q) @ V + pin.rnea(*self.nominal, q, qd, 0 * qd)
                + self.friction(qd, self.phi_o))

    def rhs(self, t, x):
        q, qd = x[:self.n], x[self.n:]
        u = self.control(t, q, qd) + self.a * np.sin(self.w * t)
        return np.r_[qd, pin.aba(*self.true, q, qd, u - self.friction(qd, self.phi))]

    def solve(self, x0, t_eval, rtol: float, atol: float):
        """solve_ivp BDF over [t_eval[0], t_eval[-1]]; RuntimeError if scipy reports failure."""
        sol = solve_ivp(self.rhs, (t_eval[0], t_eval[-1]), x0, method="BDF", t_eval=t_eval, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        return sol
