"""The n-link |w|⁺ of verify.gains: it bounds δN + δg + δF + d for every parameter in the box, checked against
Pinocchio's RNEA at perturbed parameters (a peer that no one here wrote), and it is tight at the box's vertices."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from test_chain_pinocchio import pinocchio_model, random_arm

from verify.gains import mismatch_bound
from verify.spec import Uncertainty, default_spec

SLACK = 1e-9  # relative: the bound is evaluated in floats; a violation would be O(1), not O(1e-16)


def _spec(arm, rng, friction=True):
    n = arm.n
    links = tuple(dataclasses.replace(k, viscous=rng.uniform(0, 2), coulomb=rng.uniform(0, 3)) if friction else k
                  for k in arm.links)
    arm = dataclasses.replace(arm, links=links)
    unc = Uncertainty(mass=tuple(rng.uniform(0, 0.5, n)), q=((-np.pi, np.pi),) * (n - 1),
                      inertia=tuple(rng.uniform(0, 0.5, n)), payload=float(rng.uniform(0, 0.5)),
                      friction=tuple(rng.uniform(0, 0.5, n)), disturbance=tuple(rng.uniform(0, 2, n)))
    base = default_spec()
    ctl = dataclasses.replace(base.controller, lambda_=(5.0,) * n, eta=(0.01,) * n)
    return dataclasses.replace(base, arm=arm, uncertainty=unc, controller=ctl)


def _nominal_pi(arm):
    return np.array([*arm.masses, *(k.inertia for k in arm.links), arm.payload.mass])


def _box_radius(spec):
    arm, unc = spec.arm, spec.uncertainty
    return _nominal_pi(arm) * np.array([*unc.mass, *unc.inertia, unc.payload])


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_w_bound_holds_at_random_points_of_the_box(n):
    rng = np.random.default_rng(300 + n)
    spec = _spec(random_arm(rng, n), rng)
    arm, unc = spec.arm, spec.uncertainty
    w_bound = mismatch_bound(spec)
    model_o, data_o = pinocchio_model(arm)
    pi_o, radius = _nominal_pi(arm), _box_radius(spec)
    b_o, f_o = (np.array([getattr(k, a) for k in arm.links]) for a in ("viscous", "coulomb"))
    tight = 0.0
    for trial in range(60):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n)
        vertex = trial % 2 == 0  # half at vertices of the parameter box, where |δN + δg| attains its sup
        u = rng.choice([-1.0, 1.0], size=pi_o.size) if vertex else rng.uniform(-1, 1, pi_o.size)
        model, data = pinocchio_model(arm, pi_o + u * radius)
        dNg = pin.rnea(model, data, q, qd, 0 * qd) - pin.rnea(model_o, data_o, q, qd, 0 * qd)
        cf = np.array(unc.friction)
        dF = rng.uniform(-1, 1, n) * cf * b_o * qd + rng.uniform(-1, 1, n) * cf * f_o * np.sign(qd)
        d = rng.uniform(-1, 1, n) * np.array(unc.disturbance)
        w = np.abs(dNg + dF + d)
        bound = np.array(w_bound(q, qd)).ravel()
        assert np.all(w <= bound * (1 + SLACK) + SLACK), (w, bound)
        if vertex:
            tight = max(tight, float(np.max(np.abs(dNg) / (bound - np.array(unc.disturbance) - cf * (b_o * np.abs(qd)
                                                                                              + f_o)))))
    assert tight > 0.3  # the bound is not vacuous: a vertex reaches a good part of it


def test_static_coulomb_friction_is_covered_at_zero_velocity():
    rng = np.random.default_rng(7)
    spec = _spec(random_arm(rng, 3), rng)
    w = mismatch_bound(spec)
    qd = np.array([0.0, 0.5, -0.2])
    f_max = spec.arm.links[0].coulomb * (1 + spec.uncertainty.friction[0])
    at_zero = np.array(w(np.zeros(3), qd)).ravel()[0]
    moving = np.array(w(np.zeros(3), qd + np.array([1e-9, 0, 0]))).ravel()[0]
    assert at_zero >= f_max + spec.uncertainty.disturbance[0] - 1e-12
    assert at_zero > moving  # static friction is where the controller's f_o sign(q̇) helps nothing


def test_paper_arm_w_bound_is_the_c2_term():
    """For the paper's arm |w|⁺ = c2·M̃2·|N(q, q̇; m = (0, 1))| (N depends on m2 only; no gravity, no friction)."""
    from sim.crosscheck import coriolis

    spec = default_spec()
    w = mismatch_bound(spec)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 2), rng.normal(0, 3, 2)
        want = 0.27 * 1.0 * np.abs(coriolis(spec.arm.lengths, q[1], qd, (0.0, 1.0)))
        np.testing.assert_allclose(np.array(w(q, qd)).ravel(), want, rtol=1e-14, atol=1e-15)
