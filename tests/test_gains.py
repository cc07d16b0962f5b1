"""The gain law of eq (22) (verify.gains): numbers, the premise of the |δN| bound, validity, refusals."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sim_fixture import gains_certificate

from sim.crosscheck import coriolis, mass_matrix
from verify.gains import GainError, gain_law
from verify.model import ArmModel
from verify.spec import default_spec

SPEC = default_spec()
MODEL = ArmModel(SPEC.arm)
CERT = gains_certificate(SPEC)
LAW = gain_law(SPEC, CERT)
L = SPEC.arm.lengths

angle = st.floats(-3.5, 3.5)
rate = st.floats(-20.0, 20.0)
vec = st.tuples(rate, rate)


@settings(max_examples=60, deadline=None)
@given(q=st.tuples(angle, angle), qd=vec, rd=vec, rdd=vec)
def test_K_is_eq22_evaluated_by_hand(q, qd, rd, rdd):
    q, qd, rd, rdd = map(np.array, (q, qd, rd, rdd))
    K, phi = LAW.evaluate(q, qd, rd, rdd)
    g = CERT["gains"]
    dN = SPEC.uncertainty.mass[1] * SPEC.arm.masses[1] * np.abs(coriolis(L, q[1], qd, (0.0, 1.0)))
    lam, eta = np.array(SPEC.controller.lambda_), np.array(SPEC.controller.eta)
    phi_hand = np.array(g["M_inv_upper"]) @ dN + lam * (np.abs(qd) + np.abs(rd)) + np.abs(rdd) + eta
    K_hand = np.array(g["formulations"]["product"]["inverse"]) @ phi_hand
    np.testing.assert_allclose(phi[0], phi_hand, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(K[0], K_hand, rtol=1e-13, atol=1e-13)
    assert np.all(K > 0)


@settings(max_examples=60, deadline=None)
@given(q=st.tuples(angle, angle), qd=vec, m=st.tuples(st.floats(-20, 20), st.floats(-20, 20)))
def test_N_is_linear_in_the_masses_and_independent_of_M1(q, qd, m):
    # The premise of |δN| <= c2 M2 |N(q, qd; (0, 1))|: δN = N(q, qd; δm) = δm2 N(q, qd; (0, 1)).
    got = np.asarray(MODEL.N(q, qd, m)).ravel()
    want = m[1] * np.asarray(MODEL.N(q, qd, [0.0, 1.0])).ravel()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)


def _analytic_M_inv_bound(spec):
    """A sound (loose) entrywise bound of |M⁻¹| over the box: max |adj M| / min det M."""
    (L1, L2), (M1, M2), (c1, c2) = spec.arm.lengths, spec.arm.masses, spec.uncertainty.mass
    m1, m2 = M1 * (1 + c1), M2 * (1 + c2)
    det_min = L1**2 * L2**2 * M1 * (1 - c1) * M2 * (1 - c2)
    m11 = L1**2 * (m1 + m2) + L2**2 * m2 + 2 * L1 * L2 * m2
    m12 = L2**2 * m2 + L1 * L2 * m2
    return np.array([[L2**2 * m2, m12], [m12, m11]]) / det_min


LAW_SOUND_M_INV = gain_law(SPEC, gains_certificate(SPEC, M_inv_upper=_analytic_M_inv_bound(SPEC)))


@settings(max_examples=60, deadline=None)
@given(q=st.tuples(angle, st.floats(0.0, np.pi)), qd=vec, rd=vec, rdd=vec,
       a=st.floats(-1, 1), b=st.floats(-1, 1))
def test_phi_hat_bounds_phi_for_every_mass_in_the_box(q, qd, rd, rdd, a, b):
    law = LAW_SOUND_M_INV
    q, qd, rd, rdd = map(np.array, (q, qd, rd, rdd))
    (M1, M2), (c1, c2) = SPEC.arm.masses, SPEC.uncertainty.mass
    dm = np.array([a * c1 * M1, b * c2 * M2])
    m = np.array([M1, M2]) + dm
    lam, eta = np.array(SPEC.controller.lambda_), np.array(SPEC.controller.eta)
    # φ = -M⁻¹ δN - r̈ + λ(q̇ - ṙ): the uncertain part of ṡ (module docstring of verify.gains)
    phi = -np.linalg.solve(mass_matrix(L, q[1], m), coriolis(L, q[1], qd, dm)) - rdd + lam * (qd - rd)
    _, phi_hat = law.evaluate(q, qd, rd, rdd)
    assert np.all(np.abs(phi) <= phi_hat[0] - eta + 1e-9 * (1 + phi_hat[0]))


def _broken(path, value):
    cert = copy.deepcopy(CERT)
    node = cert
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return cert


@pytest.mark.parametrize("cert, field", [
    (_broken(("gains", "formulations", "product", "inverse"), None), "gains.formulations.product.inverse"),
    (_broken(("gains", "formulations", "product", "feasible"), False), "gains.formulations.product.inverse"),
    (_broken(("gains", "formulations", "product", "inverse"), [[1.0, -0.1], [0.0, 1.0]]), "must be entrywise"),
    (_broken(("gains", "formulations", "product", "inverse"), [[1.0, 0.0], [0.0, 1.0]]), "not the inverse"),
    (_broken(("gains", "tau"), 0.5), "gains.tau"),
    (_broken(("gains", "c2"), 0.1), "gains.c2"),
    (_broken(("gains", "slope"), 10.0), "gains.slope"),
    (_broken(("gains", "M_inv_upper"), [[1.0, float("nan")], [0.0, 1.0]]), "gains.M_inv_upper"),
    (_broken(("gains", "formulations"), {}), "gains.formulations.product: missing"),
    ({}, "gains: missing"),
])
def test_unusable_gains_are_refused_with_one_line(cert, field):
    with pytest.raises(GainError, match=field) as info:
        gain_law(SPEC, cert)
    assert "\n" not in str(info.value)


def test_unknown_formulation_is_refused():
    with pytest.raises(GainError, match="formulation"):
        gain_law(SPEC, CERT, formulation="nonsense")

