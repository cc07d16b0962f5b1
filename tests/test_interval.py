"""Interval rules and the graph walker against python-flint arb, an independent rigorous library."""

import casadi as ca
import flint
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from verify.graph import Program, UnsupportedOperation, walk
from verify.interval import NumpyIntervals
from verify.model import ArmModel
from verify.spec import default_spec

IA = NumpyIntervals()


@pytest.fixture(autouse=True)
def _high_precision():
    """arb at 256 bits: its balls around exact values are far thinner than one binary64 ulp."""
    old = flint.ctx.prec
    flint.ctx.prec = 256
    yield
    flint.ctx.prec = old


class ArbArithmetic:
    """Ball arithmetic from python-flint (arb), the independent reference."""

    def const(self, c, like):
        return flint.arb(c)

    add = staticmethod(lambda a, b: a + b)
    sub = staticmethod(lambda a, b: a - b)
    mul = staticmethod(lambda a, b: a * b)
    div = staticmethod(lambda a, b: a / b)
    neg = staticmethod(lambda a: -a)
    twice = staticmethod(lambda a: 2 * a)
    sq = staticmethod(lambda a: a * a)
    inv = staticmethod(lambda a: 1 / a)
    sqrt = staticmethod(lambda a: a.sqrt())
    cos = staticmethod(lambda a: a.cos())
    sin = staticmethod(lambda a: a.sin())
    fabs = staticmethod(lambda a: abs(a))


def _arb_point(v: float):
    return flint.arb(v)  # exact: every float is an arb midpoint with radius 0


def _contains(lo, hi, ball) -> bool:
    """[lo, hi] meets the arb ball around an exact value (radius ~1e-77 at 256 bits, so a miss by more is caught).

    Compared exactly in arb; 'meets' rather than 'contains' because a ball centred on an exact endpoint (cos 0 = 1)
    pokes out by its radius.
    """
    return bool(flint.arb(lo) <= ball.upper()) and bool(ball.lower() <= flint.arb(hi))


FINITE = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


@st.composite
def intervals(draw, positive=False):
    a, b = draw(FINITE), draw(FINITE)
    lo, hi = min(a, b), max(a, b)
    if positive:
        lo, hi = abs(lo) + 0.1, abs(hi) + 0.2
        lo, hi = min(lo, hi), max(lo, hi)
    return lo, hi


def _check_rule(name, args, points_of_args):
    """The interval of rule `name` contains the arb value at sample points of its arguments."""
    ivs = [(np.array([lo]), np.array([hi])) for lo, hi in args]
    lo, hi = getattr(IA, name)(*ivs)
    for pts in points_of_args:
        exact = getattr(ArbArithmetic, name)(*[_arb_point(p) for p in pts])
        assert _contains(float(lo[0]), float(hi[0]), exact), (name, args, pts, lo, hi, exact)


def _samples(args, n=6):
    rng = np.random.default_rng(0)
    out = [tuple(a[0] for a in args), tuple(a[1] for a in args)]
    out += [tuple(rng.uniform(a[0], a[1]) for a in args) for _ in range(n)]
    return out


@settings(max_examples=150, deadline=None)
@given(intervals(), intervals())
def test_binary_rules_contain_exact_values(a, b):
    for name in ("add", "sub", "mul"):
        _check_rule(name, [a, b], _samples([a, b]))


@settings(max_examples=150, deadline=None)
@given(intervals(), intervals(positive=True))
def test_division_contains_exact_values(a, b):
    _check_rule("div", [a, b], _samples([a, b]))
    _check_rule("inv", [b], _samples([b]))
    _check_rule("sqrt", [b], _samples([b]))


@settings(max_examples=300, deadline=None)
@given(intervals())
def test_unary_rules_contain_exact_values(a):
    for name in ("sq", "neg", "twice", "fabs", "sin", "cos"):
        _check_rule(name, [a], _samples([a]))


def test_trig_extrema_inside_interval():
    lo, hi = IA.cos((np.array([0.0]), np.array([np.pi])))
    assert lo[0] == -1.0 and hi[0] == 1.0
    lo, hi = IA.sin((np.array([0.1]), np.array([3.0])))
    assert hi[0] == 1.0 and lo[0] < np.sin(0.1)
    lo, hi = IA.cos((np.array([0.2]), np.array([0.3])))  # monotone piece: tight
    assert np.cos(0.3) - 1e-14 < lo[0] < np.cos(0.3) and np.cos(0.2) < hi[0] < np.cos(0.2) + 1e-14


def test_sq_is_nonnegative_but_x_times_x_is_not():
    """sq gets its own rule: x·x on [-1, 2] is [-2, 4], sq is [0, 4]."""
    x = (np.array([-1.0]), np.array([2.0]))
    assert IA.sq(x)[0][0] == 0.0
    assert IA.mul(x, x)[0][0] < -1.9


def test_division_by_interval_holding_zero_is_whole_line():
    lo, hi = IA.div((np.array([1.0]), np.array([2.0])), (np.array([-1.0]), np.array([1.0])))
    assert lo[0] == -np.inf and hi[0] == np.inf


def test_walker_refuses_operations_without_rule():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.exp(x)])
    with pytest.raises(UnsupportedOperation, match="exp"):
        walk(Program(f), [[(np.array([0.0]), np.array([1.0]))]], IA)


@pytest.fixture(scope="module")
def model_graph():
    m = ArmModel(default_spec().arm)
    f = m.box_functions()
    outs = ca.vertcat(ca.vec(f["M_inv"]), ca.vec(f["delta_G"]), ca.vec(f["delta_G_M_o"]), f["delta_G_eig"])
    return Program(ca.Function("F", [f["x"]], [outs]))


@settings(max_examples=40, deadline=None)
@given(st.floats(-2.7, 2.7), st.floats(-0.27, 0.27), st.floats(0.0, np.pi),
       st.floats(1e-6, 1.0), st.floats(1e-6, 0.1), st.floats(1e-6, 0.5))
def test_model_graph_enclosures_agree_with_arb(model_graph, a, b, q, wa, wb, wq):
    """On the raw Lagrangian graph: our enclosure over a box and arb's over the same box both contain arb's
    value at the centre, and ours is never disjoint from arb's."""
    lo = np.array([a - wa, b - wb, q - wq])
    hi = np.array([a + wa, b + wb, q + wq])
    ours = walk(model_graph, [[(np.array([l]), np.array([h])) for l, h in zip(lo, hi)]], IA)[0]
    boxes = [flint.arb(float(l)).union(flint.arb(float(h))) for l, h in zip(lo, hi)]
    theirs = walk(model_graph, [boxes], ArbArithmetic())[0]
    centre = walk(model_graph, [[flint.arb(float(v)) for v in (a, b, q)]], ArbArithmetic())[0]
    for (olo, ohi), ball, c in zip(ours, theirs, centre):
        if not (np.isfinite(olo[0]) and np.isfinite(ohi[0])) or not c.is_finite():
            continue  # the whole line (a denominator holding 0), or arb's sqrt of a ball around 0
        assert _contains(float(olo[0]), float(ohi[0]), c)
        if ball.is_finite():
            assert not (flint.arb(float(ohi[0])) < ball.lower()) and not (ball.upper() < flint.arb(float(olo[0])))


def test_round_up_and_down_reach_the_next_float_and_stay_within_two_ulps():
    """round_up / round_down against numpy's nextafter on every kind of float: random magnitudes over the whole
    exponent range, subnormals, zeros, the largest floats, the binade edges, ±inf and NaN."""
    from verify.interval import round_down, round_up

    rng = np.random.default_rng(7)
    tiny, big = 2.0**-1074, np.finfo(float).max
    edges = [2.0**e for e in range(-1074, 1024, 7)]
    x = np.concatenate([
        rng.standard_normal(20000) * 10.0 ** rng.uniform(-320, 308, 20000),
        np.array(edges), -np.array(edges), np.nextafter(np.array(edges), 0), np.nextafter(np.array(edges), np.inf),
        np.array([0.0, -0.0, tiny, -tiny, 3 * tiny, big, -big, np.inf, -np.inf, 2.2250738585072014e-308]),
    ])
    with np.errstate(over="ignore"):
        up, down = round_up(x), round_down(x)
        nu, nd = np.nextafter(x, np.inf), np.nextafter(x, -np.inf)
    assert np.all(up >= nu) and np.all(down <= nd)
    assert np.all(up <= np.nextafter(np.nextafter(nu, np.inf), np.inf))  # at most two ulps beyond the next
    assert np.all(down >= np.nextafter(np.nextafter(nd, -np.inf), -np.inf))
    assert np.isnan(round_up(np.nan)) and np.isnan(round_down(np.nan))
