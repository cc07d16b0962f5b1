"""verify.maxunc: maxima of the three formulations for the paper's design, cross-checked independently."""

import math

import numpy as np
import pytest

from verify import maxunc
from verify.bounds import compute_bounds
from verify.exact import m_matrix_test, shifted_identity_minus
from verify.spec import default_spec
from verify.xi import safe_tau

TOL = 1e-3


@pytest.fixture(scope="module")
def result():
    return maxunc.max_uncertainty(default_spec(), rays=4, tol=TOL)


def test_product_maxima_match_closed_form(result):
    # product: B = [[c/(1-c), 0], [*, c/(1-c)]] (lower triangular), an M-matrix iff c/(1-c) < tau
    tau = safe_tau(default_spec())
    r = result["product"]
    assert 0.5 - TOL <= r["uniform"] < 0.5
    assert tau / (1 + tau) - TOL <= r["uniform_tau"] < tau / (1 + tau)
    assert r["undecided"] is False


def test_paper_reproduces_27_percent_and_sound_ones_bracket_it(result):
    assert 0.27 <= result["paper"]["uniform"] < 0.28  # the paper's claim, by its own procedure
    assert result["separated"]["uniform"] < 0.27 < result["product"]["uniform"]


@pytest.mark.parametrize("f", ["separated", "product"])
def test_sound_maxima_are_certified_and_tight(result, f):
    spec = default_spec()
    name = {"separated": "abs_delta_G_abs_M_o", "product": "delta_G_M_o"}[f]
    for c1, c2 in [(result[f]["uniform"],) * 2, *result[f]["frontier"]]:
        upper = compute_bounds(spec.replace_uncertainty(c1, c2), [name])[name].upper
        assert m_matrix_test(shifted_identity_minus(upper))[0]  # certified at the reported point
    # just beyond, a dense float grid already finds values that are not an M-matrix (the search is tight)
    for d, s in [((1.0, 1.0), result[f]["uniform"])]:
        c = ((s + 2 * TOL) * d[0], (s + 2 * TOL) * d[1])
        B, _ = maxunc.grid_B(spec, c, f, (9, 9, 721))
        assert not m_matrix_test(shifted_identity_minus(B))[0]


def test_frontier_shape(result):
    for f, r in result.items():
        front = r["frontier"]
        assert len(front) == 4
        assert front[0][1] == 0.0 and front[-1][0] == pytest.approx(0.0, abs=1e-15)  # the axes
        c1 = [p[0] for p in front]
        assert all(a >= b for a, b in zip(c1, c1[1:], strict=False)), f  # rays sweep from c1 to c2
        assert all(0 <= v < 1 for p in front for v in p)


def test_incremental_is_the_last_step_with_pd(result):
    spec = default_spec()
    oracle = maxunc._Oracle(spec, maxunc.SearchSettings())
    for f, r in result.items():
        c = r["incremental"]
        assert c == pytest.approx(round(c / 0.01) * 0.01)
        assert oracle.decide(f, (c, c), 1.0, "symmetric_pd") is True
        assert oracle.decide(f, (c + 0.01, c + 0.01), 1.0, "symmetric_pd") is not True


@pytest.mark.parametrize("threshold", [0.0003, 0.3712, 0.77, 0.99995])
@pytest.mark.parametrize("guess", [0.1, 0.3712, 0.9])
def test_bracket_finds_threshold(threshold, guess):
    calls = []

    def decide(s):
        calls.append(s)
        return s < threshold

    s, undecided = maxunc._bracket(decide, guess, 1e-4)
    assert threshold - 1e-4 <= s < threshold and not undecided
    assert len(calls) <= 40


def test_bracket_is_conservative_when_undecided():
    s, undecided = maxunc._bracket(lambda s: True if s < 0.3 else (None if s < 0.4 else False), 0.35, 1e-4)
    assert s < 0.3 + 1e-4 and undecided


def test_progress_is_quiet_without_a_terminal(capsys):
    maxunc.max_uncertainty(default_spec(), rays=2, tol=1e-2, progress=True)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_grid_is_below_sound_bounds():
    spec = default_spec()
    for f, name in (("separated", "abs_delta_G_abs_M_o"), ("product", "delta_G_M_o")):
        B, pts = maxunc.grid_B(spec, (0.27, 0.27), f)
        upper = compute_bounds(spec, [name])[name].upper
        assert np.all(B <= upper * (1 + 1e-12) + 1e-12)  # float noise of the grid only
        assert np.allclose(B, upper, rtol=1e-3, atol=1e-12)
    _, pts = maxunc.grid_B(spec, (0.27, 0.27), "paper")
    assert pts[0, 0].tolist() == pytest.approx([-2.7, -0.27, math.pi])


def test_certificate_with_maxima_follows_the_schema(result):
    from certdoc import document

    from verify.check import check_certificate
    from verify.schema import schema_errors

    doc = document(max_uncertainty=result)
    assert schema_errors(doc) == []
    assert check_certificate(doc) == []
    broken = dict(doc, max_uncertainty={"paper": {"uniform": "0.27"}})
    assert schema_errors(broken)
