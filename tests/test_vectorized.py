"""sim.vectorized against CasADi's own evaluation point by point (its map): equal to the last bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from sim.vectorized import Vectorized

N = 257

# every operation the closed loop's outputs use, and the rest of CasADi's elementwise ones, on operands (x, y, c)
UNARY = [ca.sin, ca.cos, ca.tan, ca.tanh, ca.exp, ca.log, ca.sqrt, ca.fabs, ca.sign, ca.erf, ca.atan, ca.asinh,
         ca.cosh, ca.sinh, ca.floor, ca.ceil, lambda v: -v, lambda v: v ** 2, lambda v: 2 * v, lambda v: 1 / v,
         ca.logic_not, ca.expm1, ca.log1p]
BINARY = [lambda a, b: a + b, lambda a, b: a - b, lambda a, b: a * b, lambda a, b: a / b, ca.power, ca.atan2,
          ca.fmin, ca.fmax, ca.fmod, ca.hypot, lambda a, b: a < b, lambda a, b: a <= b, lambda a, b: a == b,
          lambda a, b: a != b, ca.logic_and, ca.logic_or, lambda a, b: ca.if_else(a > b, a * b, 0.0),
          lambda a, b: a ** 3.0]


def _function():
    x, y, c = ca.SX.sym("x", 2), ca.SX.sym("y"), ca.SX.sym("c", 2)
    pos = ca.fabs(x[0]) + 0.5  # a positive operand for log, sqrt
    outs = [f(pos if k in (5, 6, 22) else x[k % 2]) for k, f in enumerate(UNARY)]
    outs += [f(x[k % 2] + c[0], y * c[1]) for k, f in enumerate(BINARY)]
    # a chain through parameter-only values (c alone: computed once), constants and a repeated subexpression
    pc = ca.sin(c[0]) * ca.exp(c[1]) + 3.0
    outs += [pc, pc * x[0] + ca.tanh(1000 * (x[1] - y)), ca.SX(7.5), ca.if_else(x[0] > 0, ca.sin(x[1]), y)]
    # chains that CasADi evaluates in place (one work slot read and written): sign(-0.0) = -0.0, tanh(sin(·))
    outs += [ca.sign(-ca.fabs(x[0]) * 0.0), ca.tanh(ca.sin(ca.cos(x[1]) * y))]
    return ca.Function("f", [x, y, c], [ca.cse(ca.vertcat(*outs)), ca.densify(ca.vertcat(x[0] * c[0], y))])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equal_to_the_virtual_machine_to_the_last_bit(seed):
    f = _function()
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, (2, N))
    X[:, :3] = [[0.0, -0.0, 1.0], [0.0, 2.0, 1.0]]  # zeros, signed zero, ties (x == y)
    Y = rng.uniform(-3, 3, (1, N))
    Y[0, :3] = [0.0, 2.0, 1.0]
    C = rng.uniform(-1, 1, 2)
    with np.errstate(all="ignore"):
        ref = [np.asarray(v) for v in f.map("vm", "serial", N, [2], [])(X, Y, C)]
    outs = [np.full((f.nnz_out(k), N), np.nan) for k in range(f.n_out())]
    Vectorized(f, N, fixed=[2])([X, Y, C], outs)
    for a, b in zip(outs, ref, strict=True):
        # bitwise: same NaNs, same signed zeros, same last bits
        np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))


def test_fixed_inputs_may_also_vary():
    """An input left out of ``fixed`` may be a row that is the same everywhere: the same values."""
    f = _function()
    rng = np.random.default_rng(5)
    X, Y, C = rng.uniform(-3, 3, (2, N)), rng.uniform(-3, 3, (1, N)), rng.uniform(-1, 1, 2)
    a = [np.zeros((f.nnz_out(k), N)) for k in range(f.n_out())]
    b = [np.zeros((f.nnz_out(k), N)) for k in range(f.n_out())]
    Vectorized(f, N, fixed=[2])([X, Y, C], a)
    Vectorized(f, N)([X, Y, np.repeat(C[:, None], N, 1)], b)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)


def test_what_is_not_elementwise_is_refused():
    x, xm = ca.SX.sym("x", 2), ca.MX.sym("x", 2)
    with pytest.raises(ValueError, match="not an SX function"):
        Vectorized(ca.Function("m", [xm], [2 * xm]), 3)
    with pytest.raises(ValueError, match="sparse"):
        Vectorized(ca.Function("s", [x], [ca.SX(ca.Sparsity.lower(2))]), 3)
    lookup = ca.interpolant("t", "linear", [[0.0, 1.0, 2.0]], [0.0, 1.0, 4.0])
    with pytest.raises(ValueError, match="not elementwise"):
        Vectorized(ca.Function("c", [x], [lookup(x[0]) + x[1]]), 3)


@pytest.mark.parametrize("controller", ["proposed", "vector"])
def test_whole_run_outputs_of_a_three_link_arm_are_the_point_by_point_ones(controller):
    """ClosedLoop.simulate's grid outputs (vectorised) against each piece evaluated on its own at every grid point
    by CasADi's virtual machine: the loop's right-hand side (q̈ for ṡ), the control law (u, K), the tip, the
    disturbance; q, q̇ and the quadratures against a plain integrator call."""
    from sim_fixture import chain_gains_certificate
    from test_sim_nlink import REF3, SPEC3

    from sim import ClosedLoop, control_law
    from sim.cases import points
    from verify.chain import ChainModel
    from verify.gains import gain_law

    model = ChainModel(SPEC3.arm)
    law = control_law(controller, SPEC3, model, REF3, gain_law(SPEC3, chain_gains_certificate(SPEC3)))
    loop = ClosedLoop(SPEC3, model, REF3, law, horizon=0.5)
    point, offset = points(SPEC3)[2], np.array([0.04, -0.03, 0.02])
    res = loop.simulate(point, offset=offset)
    a, n, t = res.arrays, 3, loop.tgrid
    p = loop.parameters(point)
    plain = loop.integrator(x0=np.r_[REF3.q0 + offset, np.zeros(n)], p=p)
    np.testing.assert_array_equal(np.hstack([a["q"], a["qdot"]]), np.asarray(plain["xf"]).T)
    assert [res.INE, res.INU, res.INU_L2 ** 2] == pytest.approx(np.asarray(plain["qf"])[:, -1], rel=1e-15)
    m = t.size
    X = np.hstack([a["q"], a["qdot"]]).T
    u, K, _ = (np.asarray(v).T for v in law.function.map(m)(a["q"].T, a["qdot"].T, a["r"].T, a["rdot"].T,
                                                                a["rddot"].T))
    qdd = np.asarray(loop.rhs.map(m)(t[None, :], X, p)).T[:, n:]
    lam = np.asarray(SPEC3.controller.lambda_)
    th = loop._ntheta
    expected = {"e": a["q"] - a["r"], "s": a["qdot"] - a["rdot"] + lam * (a["q"] - a["r"]), "u": u, "K": K,
                "sdot": qdd - a["rddot"] + lam * (a["qdot"] - a["rdot"]),
                "ee": np.asarray(model.tip.map(m)(a["q"].T)).T,
                "d": loop.disturbance.evaluate(t, p[th:th + loop.disturbance.n_params])}
    assert np.abs(expected["d"]).max() > 0.05 and np.abs(expected["sdot"]).max() > 1.0  # not trivially zero
    for k, v in expected.items():
        assert a[k].shape == v.shape, k
        np.testing.assert_allclose(a[k], v, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(v).max()), err_msg=k)
