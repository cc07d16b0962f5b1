"""The n-link torque floor against Pinocchio: the integrand τ_ref(t) = M(r) r̈ + N(r, ṙ) + g(r) + F(ṙ) at nominal
(π, φ) against ``pin.rnea`` (plus friction written out here), and ∫‖τ_ref‖₂ dt against scipy's adaptive ``quad`` of
Pinocchio's torques, for the shipped 2-, 3- and 4-link vertical arms (gravity; Coulomb friction on the 2-link one)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import quad
from test_chain_pinocchio import pinocchio_model

from sim import reference, torque_floor
from verify.chain import ChainModel
from verify.spec import load_spec

HERE = Path(__file__).parent.parent / "examples" / "nlink"
CASES = [("arm2_vertical.toml", "joint-sines"), ("arm3.toml", "joint-sines"), ("arm3.toml", "circle"),
         ("arm4.toml", "joint-move")]


def _coulomb_zeros(traj, tf: float) -> list[float]:
    """Where ṙ_i of a one-tone cos reference changes sign: t = k / (2 f_i), by hand (no root finding)."""
    if traj.kind != "sines":
        return []
    out = []
    for (f,) in traj.frequency:
        out += [k / (2 * f) for k in range(1, math.ceil(2 * f * tf)) if k / (2 * f) < tf]
    return sorted(out)


@pytest.mark.parametrize("name,traj_name", CASES, ids=[f"{a[:-5]}-{b}" for a, b in CASES])
def test_torque_floor_agrees_with_pinocchio_rnea(name, traj_name):
    spec = load_spec(HERE / name)
    arm = spec.arm
    traj = next(t for t in spec.trajectory if t.name == traj_name)
    ref = reference(traj, arm)
    assert arm.gravity == 9.81 and arm.n == int(name[3])
    model, data = pinocchio_model(arm)
    b = np.array([k.viscous for k in arm.links])
    f = np.array([k.coulomb for k in arm.links])

    def tau_pin(t: float) -> np.ndarray:
        _, r, rd, rdd = (np.asarray(v, dtype=float).ravel() for v in ref.function(t))
        return pin.rnea(model, data, r, rd, rdd) + b * rd + f * np.sign(rd)

    chain = ChainModel(arm)
    tau = ref.torque(chain)
    t = np.linspace(0.0, traj.tf, 401)[1:-1]
    ours = np.asarray(tau.map(t.size)(t[None, :], chain.pi_o, chain.phi_o)).T
    theirs = np.array([tau_pin(s) for s in t])
    assert np.abs(ours - theirs).max() <= 1e-10 * np.abs(theirs).max()
    assert np.abs(theirs).max() > 1.0  # gravity and motion: a torque worth comparing

    points = _coulomb_zeros(traj, traj.tf) if f.any() else []
    assert (len(points) > 0) == (name == "arm2_vertical.toml")
    for reading, integrand, finish in (("INU", lambda s: np.linalg.norm(tau_pin(s)), lambda v: v),
                                       ("INU_L2", lambda s: float(np.sum(tau_pin(s) ** 2)), math.sqrt)):
        want, err = quad(integrand, 0.0, traj.tf, points=points or None, limit=500, epsabs=0.0, epsrel=1e-12)
        assert err <= 1e-10 * want
        assert torque_floor(spec, chain, ref, reading=reading) == pytest.approx(finish(want), rel=1e-9), reading
