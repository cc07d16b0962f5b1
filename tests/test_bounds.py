"""Worst-case bounds: soundness (random points never exceed), closure, witnesses, zero proofs, other boxes."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from verify.bounds import BOUND_NAMES, _groups, box_of, compute_bounds, evaluate
from verify.spec import default_spec

MATRICES = [n for n in BOUND_NAMES if n != "delta_G_norm2"]


def _value(spec, name, x):
    if name == "delta_G_norm2":
        return abs(evaluate(spec, name, x))
    return np.abs(evaluate(spec, name, x))


def _spec(c, q2):
    s = default_spec()
    return dataclasses.replace(s, uncertainty=dataclasses.replace(s.uncertainty, mass=c, q2=q2))


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1))
def test_random_points_never_exceed_upper(default_bounds, spec, u, v, w):
    box = box_of(spec)
    x = box.inner_lo + np.array([u, v, w]) * (box.inner_hi - box.inner_lo)
    for name in BOUND_NAMES:
        assert np.all(_value(spec, name, x) <= np.asarray(default_bounds[name].upper))


def test_default_bounds_close_to_tolerance(default_bounds, spec):
    for name in BOUND_NAMES:
        b = default_bounds[name]
        up, lo = np.atleast_1d(b.upper).ravel(), np.atleast_1d(b.lower).ravel()
        status = np.atleast_1d(b.status).ravel()
        assert np.all(lo <= up), name
        largest = lo.max()
        for u, l, s in zip(up, lo, status):
            assert s in ("closed", "zero"), (name, s)
            if s == "zero":
                assert u == l == 0
            elif l > 1e-6 * largest:
                assert u <= l * (1 + 1e-6) * (1 + 1e-15), (name, u, l)
            else:
                assert u - l <= 1e-6 * largest


def test_lower_bounds_are_values_at_their_witnesses(default_bounds, spec):
    box = box_of(spec)
    for name in BOUND_NAMES:
        b = default_bounds[name]
        w = np.asarray(b.witness).reshape(-1, 3)
        lows = np.atleast_1d(b.lower).ravel()
        for k, (x, low) in enumerate(zip(w, lows)):
            assert np.all(box.inner_lo <= x) and np.all(x <= box.inner_hi)
            v = np.atleast_1d(_value(spec, name, x)).ravel()
            assert v[k if v.size > 1 else 0] == pytest.approx(low, rel=1e-12, abs=1e-15)


def test_dense_grid_agrees(default_bounds, spec):
    """Independent check: the max over a dense grid is ≤ upper and ≥ lower/(1 + 2e-6) (the gap is closed)."""
    box = box_of(spec)
    axes = [np.linspace(box.inner_lo[i], box.inner_hi[i], n) for i, n in enumerate((21, 21, 181))]
    pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
    for name in BOUND_NAMES:
        g = _groups((1.0, 1.0), (10.0, 1.0), None)[name]
        vals = np.abs(np.array(ca.Function("v", [g.x], [ca.vec(g.signed)]).map(pts.shape[1])(pts)))
        grid_max = vals.max(axis=1)
        upper = np.atleast_1d(np.asarray(default_bounds[name].upper).T.ravel())  # column-major like ca.vec
        lower = np.atleast_1d(np.asarray(default_bounds[name].lower).T.ravel())
        assert np.all(grid_max <= upper), name
        assert np.all(grid_max * (1 - 2e-6) <= lower + 1e-15), name


def test_zero_entry_is_proved_not_bounded(default_bounds):
    """(ΔG·Mo)12 = -(M⁻¹δM)12 ≡ 0 for the point-mass arm: proved by exact cancellation."""
    b = default_bounds["delta_G_M_o"]
    assert b.status[0][1] == "zero" and b.upper[0][1] == 0.0


def test_simplified_graph_equals_derived_graph():
    exact = _groups((0.7, 1.3), (2.5, 0.4), None)
    raw = _groups((0.7, 1.3), (2.5, 0.4), None, exact=False)
    rng = np.random.default_rng(3)
    for name in BOUND_NAMES:
        f = ca.Function("a", [exact[name].x], [ca.vec(exact[name].signed)])
        g = ca.Function("b", [raw[name].x], [ca.vec(raw[name].signed)])
        for _ in range(30):
            x = np.array([rng.uniform(-0.7, 0.7), rng.uniform(-0.1, 0.1), rng.uniform(-4, 4)])
            np.testing.assert_allclose(np.array(f(x)), np.array(g(x)), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("c,q2", [((0.1, 0.35), (0.3, 2.5)), ((0.2, 0.05), (-3.0, -0.2)), ((0.0, 0.2), (0.0, 6.0))])
def test_other_boxes_are_sound_and_close(c, q2):
    spec = _spec(c, q2)
    bounds = compute_bounds(spec)
    box = box_of(spec)
    rng = np.random.default_rng(7)
    for name in BOUND_NAMES:
        b = bounds[name]
        assert np.all(np.asarray(b.lower) <= np.asarray(b.upper))
        assert set(np.atleast_1d(b.status).ravel()) <= {"closed", "zero"}
        for _ in range(200):
            x = box.inner_lo + rng.uniform(size=3) * (box.inner_hi - box.inner_lo)
            assert np.all(_value(spec, name, x) <= np.asarray(b.upper))


def test_degenerate_uncertainty_proves_zeros():
    """With c = (0, 0) the box is degenerate in δm and every entry of ΔG and ΔG·Mo is exactly zero."""
    bounds = compute_bounds(_spec((0.0, 0.0), (0.0, 3.0)), ["delta_G", "delta_G_M_o"])
    for name in ("delta_G", "delta_G_M_o"):
        assert np.all(bounds[name].status == "zero") and np.all(bounds[name].upper == 0)


def test_box_is_outward_rounded():
    box = box_of(default_spec())
    # 0.27 * 10 is not exact in binary64: the outer end lies above the real product, the inner one below.
    from fractions import Fraction
    real = Fraction(0.27) * Fraction(10.0)
    assert Fraction(float(box.hi[0])) >= real >= Fraction(float(box.inner_hi[0]))
    assert Fraction(float(-box.lo[0])) >= real


def test_budget_exhausted_reports_the_gap_reached():
    s = default_spec()
    tight = dataclasses.replace(s, bounds=dataclasses.replace(s.bounds, max_boxes=3, rel_tol=1e-12))
    b = compute_bounds(tight, ["delta_G"])["delta_G"]
    assert "budget" in set(b.status.ravel())
    assert np.all(b.gap >= 0) and np.all(np.isfinite(b.upper))
    assert np.all(b.upper >= compute_bounds(s, ["delta_G"])["delta_G"].lower)


def test_constants_stay_exact_for_any_spec():
    """(ΔG·Mo)12 ≡ 0 in real arithmetic for every arm. With lengths and masses that are not short binary
    fractions, a graph with rounded folded constants would leave a ~1e-17 residue; the exact one proves zero."""
    s = default_spec()
    spec = dataclasses.replace(s, arm=dataclasses.replace(s.arm, lengths=(1.224, 1.89), masses=(7.539, 0.101)))
    b = compute_bounds(spec, ["delta_G_M_o"])["delta_G_M_o"]
    assert b.status[0][1] == "zero" and b.upper[0][1] == 0.0 and b.lower[0][1] == 0.0
    g = _groups((1.224, 1.89), (7.539, 0.101), None)["M_inv"]
    assert len(g.constants.values) > 0  # rationals that are not binary64 numbers, carried as enclosures
    lo, hi = g.constants.enclosures()
    from fractions import Fraction
    assert all(Fraction(a) <= v <= Fraction(b) for a, b, v in zip(lo, hi, g.constants.values))
