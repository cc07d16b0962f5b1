"""verify.xi: the three formulations, the LP and SDP certificates re-checked exactly, minimal K, the verdict."""

import math

import numpy as np
import pytest
from certdoc import bounds_of, document
from flint import arb
from hypothesis import given, settings
from hypothesis import strategies as st

from verify import xi
from verify.bounds import evaluate
from verify.exact import m_matrix_test, shifted_identity_minus, symmetric_pd_test
from verify.schema import schema_errors
from verify.spec import default_spec


@pytest.fixture(scope="module")
def doc():
    return document()


def test_paper_design_is_certified_by_product(doc):
    assert schema_errors(doc) == []
    assert doc["verdict"] == "certified"
    assert doc["verdict_reason"].startswith("product:")
    x = doc["xi"]
    assert x["product"]["m_matrix"]["holds"] is True
    assert x["separated"]["m_matrix"]["holds"] is False  # separated is too loose at 27 %
    assert "det" in x["separated"]["m_matrix"]["reason"]
    # the paper's xi is an M-matrix but not symmetric-PD: Remark 2's test and the right condition disagree
    assert x["paper"]["m_matrix"]["holds"] is True and x["paper"]["symmetric_pd"]["holds"] is False
    assert x["paper"]["conditions"]["agree"] is False
    for f in xi.FORMULATIONS:
        ok, _ = m_matrix_test(shifted_identity_minus(x[f]["B"]))
        assert x[f]["m_matrix"]["holds"] is ok  # independent exact cross-check
        assert x[f]["symmetric_pd"]["holds"] is symmetric_pd_test(shifted_identity_minus(x[f]["B"]))[0]


def test_product_bound_matches_closed_form(doc):
    # sup |dG Mo| has diagonal c/(1 - c) and a zero (1,2) entry for the paper's arm: the sound bound is close above
    c = 0.27
    B = np.array(doc["xi"]["product"]["B"])
    assert B[0, 1] == 0.0
    assert c / (1 - c) <= B[0, 0] <= c / (1 - c) * (1 + 2e-3)


def test_table1_reproduced_and_true_maximiser_elsewhere(doc):
    pp = doc["paper_procedure"]
    assert pp["table1"]["max_abs_diff"] < 5e-5  # the printed 4 digits
    assert pp["table1"]["reproduced_at"] == [2.7, -0.27, math.pi]
    w = pp["witness"]
    assert w[:2] != [2.7, -0.27]
    spec = default_spec()
    n_w = evaluate(spec, "delta_G_norm2", w, q2_for_M_o=math.pi / 2)
    n_t = evaluate(spec, "delta_G_norm2", pp["table1"]["reproduced_at"], q2_for_M_o=math.pi / 2)
    assert n_w > n_t  # Table I's dG is not the maximiser of ||dG||_2


def test_sixty_percent_is_not_certified():
    d = document(default_spec().replace_uncertainty(0.6, 0.6))
    assert schema_errors(d) == []
    assert d["verdict"] == "not_certified"
    assert all(d["xi"][f]["m_matrix"]["holds"] is False for f in ("separated", "product"))


@pytest.mark.parametrize("status", ["optimal_inaccurate", "infeasible", "unbounded", "solver_error: forced",
                                    "user_limit"])
def test_forced_solver_failure_is_undecided(monkeypatch, status):
    spec = default_spec()
    bounds, paper = bounds_of(spec)
    monkeypatch.setattr(xi, "_solve", lambda problem, solver: status)
    out = xi.certify(spec, bounds, paper)
    assert out["verdict"] == "undecided"
    assert out["xi"]["product"]["m_matrix"]["holds"] is None
    assert out["xi"]["product"]["m_matrix"]["x"] is None
    # a refutation stays exact without any solver
    assert out["xi"]["separated"]["m_matrix"]["holds"] is False


def test_inaccurate_x_is_not_trusted(monkeypatch):
    # a solver claiming "optimal" with a wrong x: the exact check rejects it
    def bogus(problem, solver):
        problem.variables()[0].value = np.array([1.0, -1.0])
        return "optimal"

    monkeypatch.setattr(xi, "_solve", bogus)
    m = xi.m_matrix([[0.1, 0.1], [0.1, 0.1]])
    assert m["holds"] is None


matrices = st.lists(st.floats(0.0, 1.5, allow_nan=False, allow_subnormal=False), min_size=4, max_size=4).map(
    lambda v: [[v[0], v[1]], [v[2], v[3]]])


@settings(max_examples=40, deadline=None)
@given(matrices)
def test_lp_agrees_with_exact_2x2_test(B):
    m = xi.m_matrix(B)
    exact, _ = m_matrix_test(shifted_identity_minus(B))
    if m["holds"] is None:  # only allowed on the boundary, where the LP is ill-posed
        A = np.eye(2) - np.array(B)
        assert abs(np.linalg.det(A)) < 1e-9 or min(A[0, 0], A[1, 1]) < 1e-9
        return
    assert m["holds"] is exact
    if exact:
        inv = np.linalg.inv(np.eye(2) - np.array(B))
        assert np.all(inv >= -1e-9)  # M-matrix: inverse entrywise >= 0


@settings(max_examples=25, deadline=None)
@given(matrices)
def test_sdp_margin_is_lambda_min(B):
    pd = xi.symmetric_pd(B)
    A = np.eye(2) - np.array(B)
    lam = np.linalg.eigvalsh((A + A.T) / 2)[0]
    assert pd["margin"] == pytest.approx(lam, abs=1e-6)
    if abs(lam) > 1e-9:
        assert pd["holds"] is bool(lam > 0)
    # for a Z-matrix, PD symmetric part implies M-matrix, never the converse failing
    if pd["holds"]:
        assert m_matrix_test(shifted_identity_minus(B))[0]


def test_compare_conditions_names_the_disagreement():
    B = [[0.2, 0.0], [1.8, 0.2]]  # triangular M-matrix with a large off-diagonal: symmetric part indefinite
    m, pd = xi.m_matrix(B), xi.symmetric_pd(B)
    assert m["holds"] is True and pd["holds"] is False
    c = xi.compare_conditions(m, pd)
    assert c["agree"] is False and "Remark 2" in c["note"]


def test_tau_variant_is_stricter():
    B = [[0.97, 0.0], [0.3, 0.5]]
    e = xi.formulation_entry(B, 0.95)
    assert e["m_matrix"]["holds"] is True and e["tau"]["m_matrix"]["holds"] is False
    assert "diagonal entry (1,1)" in e["tau"]["m_matrix"]["reason"]
    assert e["tau"]["matrix"][0][0] < 0 < e["matrix"][0][0]


@settings(max_examples=20, deadline=None)
@given(matrices, st.lists(st.floats(0.01, 100.0), min_size=2, max_size=2))
def test_minimal_gains_equals_inverse(B, phi):
    A = np.eye(2) - np.array(B)
    exact, _ = m_matrix_test(shifted_identity_minus(B))
    g = xi.minimal_gains(A, phi)
    if exact and np.linalg.cond(A) < 1e6:
        assert g.agree
        # LP feasibility up to the solver's tolerance, measured as a backward error (A may be ill-conditioned)
        assert np.all(A @ g.K >= np.array(phi) - 1e-6 * (np.abs(A) @ np.abs(g.K)))
    if not exact:
        assert not g.agree


def test_safe_tau_is_below_tanh():
    spec = default_spec()
    t = xi.safe_tau(spec)
    assert t < spec.controller.tau
    assert arb(t) < (arb(spec.controller.tanh_slope) * arb(spec.controller.delta)).tanh()


def test_certified_needs_gains_for_the_deployed_tanh_law():
    """c = 0.4993: ξ = I − B is an M-matrix (product: B11 = c/(1 − c) < 1) but τI − B is not (τ ≈ 0.99505 <
    B11 ≈ 0.9972): no gains exist for the smoothed law, so the verdict is not_certified, refuted exactly."""
    spec = default_spec().replace_uncertainty(0.4993, 0.4993)
    doc = document(spec)
    assert doc["xi"]["product"]["m_matrix"]["holds"] is True
    assert doc["xi"]["product"]["tau"]["m_matrix"]["holds"] is False
    assert doc["verdict"] == "not_certified" and "tau I - B" in doc["verdict_reason"]
    assert doc["gains"]["formulations"]["product"]["feasible"] is False


def test_singular_paper_matrix_does_not_abort_the_certificate():
    """c = 0.8: with Mo frozen at π/2, Mo(π/2) + δM(q2) is singular in the box, so the paper's ‖ΔG‖₂ has no
    finite sup; its procedure still reports its maximiser, and product refutes the design exactly."""
    from verify.check import check_certificate

    doc = document(default_spec().replace_uncertainty(0.8, 0.8))
    assert doc["verdict"] == "not_certified"
    assert check_certificate(doc) == []
