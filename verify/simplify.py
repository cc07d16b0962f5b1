"""Exact simplification of the model's expression graphs, and the rebuild as CasADi SX.

The mass matrix derived from the Lagrangian carries cos²+sin² pairs and products that do not cancel in
CasADi (its ``simplify`` does not cancel rational functions), and interval arithmetic pays for every repeated
variable. Here an SX expression of x = (δm1, δm2, q2) is replayed (:func:`verify.graph.walk`) in sympy's field
of rational functions Q(δm1, δm2, sin q2, cos q2), every float constant as the exact rational it is, so each
step cancels exactly; numerator and denominator are then reduced modulo sin² + cos² - 1 and factored. The result
is rebuilt as an SX graph whose constants are exact: a rational that is not a binary64 number becomes a symbol
whose value interval arithmetic receives as an enclosure (CasADi would fold a constant expression in floating
point, so it cannot be written into the graph). The lengths and nominal masses enter the derived graph as
symbols for the same reason, and are given their exact values in the field. Every step is exact, so the
rebuilt graph is the same function on the box as the derived one (tests confirm it numerically).
"""

from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca
import sympy as sp

from .graph import OperatorArithmetic, Program, walk

__all__ = ["FieldArithmetic", "Constants", "simplify_entry", "to_casadi", "SYMBOLS"]

SYMBOLS = sp.symbols("dm1 dm2 q2 c s")


_FIELD, _F_DM1, _F_DM2, _F_S, _F_C = sp.field("dm1, dm2, s, c", sp.QQ)  # lex order: s² is the leading term
_CIRCLE = (_F_S**2 + _F_C**2 - 1).numer


class _Q2:
    """Marker for the elbow angle: the graph may use it only as cos q2 or sin q2."""


class FieldArithmetic(OperatorArithmetic):
    """Arithmetic in the field of rational functions Q(δm1, δm2, s, c), cancelled at every step."""

    def const(self, value, like):
        return _FIELD(sp.Rational(Fraction(value)))

    def cos(self, a):
        if a is not _Q2:
            raise ValueError("cos of something other than q2")
        return _F_C

    def sin(self, a):
        if a is not _Q2:
            raise ValueError("sin of something other than q2")
        return _F_S


def simplify_entry(expr: ca.SX, x: ca.SX, params: ca.SX | None = None, values=()) -> sp.Expr:
    """Exact cancelled form of a rational function of (δm1, δm2, cos q2, sin q2), in symbols dm1, dm2, c, s.

    ``params`` (SX symbols the expression may use besides ``x``, such as the link lengths) take the exact
    rational ``values``. Numerator and denominator are reduced modulo s² + c² - 1 (so s appears at most
    linearly), cancelled and factored.
    """
    inputs = [x] if params is None else [x, params]
    args = [[_F_DM1, _F_DM2, _Q2]]
    if params is not None:
        args.append([_FIELD(sp.Rational(Fraction(v))) for v in values])
    out = walk(Program(ca.Function("e", inputs, [expr])), args, FieldArithmetic())[0][0]
    if out is None:
        return sp.Integer(0)
    num = out.numer.rem([_CIRCLE])
    den = out.denom.rem([_CIRCLE])
    reduced = _FIELD(num) / _FIELD(den)
    dm1, dm2, _, c, s = SYMBOLS
    names = dict(zip(_FIELD.symbols, (dm1, dm2, s, c), strict=True))
    # Factored numerator and denominator: a factor such as (M̃2 + δm2) keeps its sign visible to interval
    # arithmetic, where the expanded polynomial would cancel large terms against each other.
    num_expr = sp.factor(reduced.numer.as_expr().xreplace(names))
    den_expr = sp.factor(reduced.denom.as_expr().xreplace(names))
    return num_expr / den_expr


class Constants:
    """The rational constants of rebuilt graphs that are not binary64 numbers, as SX symbols.

    CasADi folds constant subexpressions in floating point, so such a constant cannot be written into the
    graph exactly; it becomes a symbol here, and interval arithmetic is given an enclosure of its exact value.
    """

    def __init__(self):
        self.symbols: list[ca.SX] = []
        self.values: list[Fraction] = []
        self._index: dict[Fraction, int] = {}

    def __call__(self, value: Fraction) -> ca.SX:
        if Fraction(float(value)) == value:
            return ca.SX(float(value))
        if value not in self._index:
            self._index[value] = len(self.values)
            self.values.append(value)
            self.symbols.append(ca.SX.sym(f"k{len(self.values) - 1}"))
        return self.symbols[self._index[value]]

    @property
    def vector(self) -> ca.SX:
        return ca.vertcat(*self.symbols) if self.symbols else ca.SX(0, 1)

    def nearest(self) -> list[float]:
        """The nearest float of each constant (for float evaluation, which proves nothing)."""
        return [float(v) for v in self.values]

    def enclosures(self) -> tuple[list[float], list[float]]:
        """Floats (lo, hi) with lo ≤ value ≤ hi for each constant, one ulp apart at most."""
        lo, hi = [], []
        for v in self.values:
            f = float(v)
            lo.append(f if Fraction(f) <= v else math.nextafter(f, -math.inf))
            hi.append(f if Fraction(f) >= v else math.nextafter(f, math.inf))
        return lo, hi


def to_casadi(expr: sp.Expr, x: ca.SX, constants: Constants) -> ca.SX:
    """Rebuild a sympy expression in (dm1, dm2, c, s) as SX of ``x``, with c = cos x[2], s = sin x[2].

    Rational constants that are not binary64 numbers become symbols of ``constants``.
    """
    dm1, dm2, _, c, s = SYMBOLS
    leaves = {dm1: x[0], dm2: x[1], c: ca.cos(x[2]), s: ca.sin(x[2])}
    cache: dict = {}

    def rec(e):
        if e in cache:
            return cache[e]
        if e in leaves:
            out = leaves[e]
        elif e.is_Rational:
            out = constants(Fraction(int(e.p), int(e.q)))
        elif e.is_Add:
            out = 0
            for a in e.args:
                out = out + rec(a)
        elif e.is_Mul:
            out = 1
            for a in e.args:
                out = out * rec(a)
        elif isinstance(e, sp.Abs):
            out = ca.fabs(rec(e.args[0]))
        elif e.is_Pow and e.exp == sp.Rational(1, 2):
            out = ca.sqrt(rec(e.base))
        elif e.is_Pow and e.exp.is_Integer:
            n = int(e.exp)
            base = rec(e.base)
            p = _power(base, abs(n))
            out = 1 / p if n < 0 else p
        else:
            raise ValueError(f"cannot rebuild {type(e).__name__} in CasADi")
        cache[e] = out
        return out

    return rec(sp.sympify(expr))


def _power(base: ca.SX, n: int) -> ca.SX:
    """base**n by squaring, using sq so interval arithmetic knows the even powers are non-negative."""
    if n == 1:
        return base
    half = _power(base, n // 2)
    sq = half**2  # CasADi records x**2 as OP_SQ
    return sq * base if n % 2 else sq
