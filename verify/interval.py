"""Sound interval arithmetic on numpy arrays of boxes, with outward rounding.

An interval is a pair ``(lo, hi)`` of float64 arrays of the same shape; each element is one box of a batch.
Every rule returns an enclosure of the exact real result for all reals in the operands:

* ``+ - * /`` and ``sqrt`` are correctly rounded in IEEE 754, so moving each end one ulp outwards
  (to at least the next float, :func:`round_up` / :func:`round_down`) encloses the real result;
* ``sin``/``cos`` come from libm/numpy, which are not correctly rounded: their ends are widened by
  :data:`TRIG_SLACK` (absolute; 16 ulp of 1, beyond the ≤ 4 ulp error of glibc and of numpy's SIMD kernels)
  and clipped to [-1, 1]; extrema inside the interval are detected with a safety margin, so a near miss
  includes the extremum rather than dropping it;
* a NaN from ``inf - inf`` or ``0 · inf`` becomes the whole line; division by an interval holding 0 gives
  the whole line.

The rules are methods named after CasADi opcodes, so :func:`verify.graph.walk` can drive them. They produce
inf and NaN on purpose and rely on the caller to silence numpy's warnings for the whole walk
(:meth:`NumpyIntervals.walk`), which is much cheaper than doing it per operation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NumpyIntervals", "TRIG_SLACK", "point", "contains"]

TRIG_SLACK = 16 * 2.0**-53
_INF = np.inf
_PI = np.pi


_MAX = np.finfo(float).max
_ULP = 2.0**-52  # the spacing of floats is at most |x|·2⁻⁵² (normal x) or 2⁻¹⁰⁷⁴ (subnormal, zero)
_TINY = 2.0**-1074


def round_up(x):
    """A float ≥ nextafter(x, +inf) for every float x (NaN stays NaN): the upward rounding of every enclosure.

    x + t with t = fl(|x|·2⁻⁵² + 2⁻¹⁰⁷⁴) ≥ the gap from x to the next float (the product is exact for normal
    results, off by ≤ 2⁻¹⁰⁷⁵ when subnormal, which the added 2⁻¹⁰⁷⁴ covers), and round-to-nearest is monotone,
    so fl(x + t) ≥ the next float. At most two ulps above it, and about 40× cheaper than ``np.nextafter``
    (measured: 0.88 ms against 0.02 ms per 37 800 entries; the upward roundings were a quarter of the n-link
    engine's time). −inf (an overflowed negative value) goes to −max first, as nextafter does.
    """
    x = np.maximum(x, -_MAX)
    return x + (np.abs(x) * _ULP + _TINY)  # overflows (to +inf, as nextafter) only from +max


def round_down(x):
    """A float ≤ nextafter(x, −inf) for every float x (see :func:`round_up`)."""
    x = np.minimum(x, _MAX)
    return x - (np.abs(x) * _ULP + _TINY)


_down, _up = round_down, round_up


def _out(lo, hi):
    """Round outwards and turn NaN (undefined forms) into the whole line."""
    # fmax/fmin return the non-NaN operand: NaN ends become -inf / +inf in one pass.
    return np.fmax(_down(lo), -_INF), np.fmin(_up(hi), _INF)


def point(x):
    """The degenerate interval [x, x]."""
    x = np.asarray(x, dtype=float)
    return x, x


def contains(iv, x) -> np.ndarray:
    """Elementwise test lo ≤ x ≤ hi."""
    return (iv[0] <= x) & (x <= iv[1])


class NumpyIntervals:
    """Interval rules for :func:`verify.graph.walk`; values are ``(lo, hi)`` array pairs."""

    def walk(self, program, inputs):
        """:func:`verify.graph.walk` with numpy's floating-point warnings silenced (inf, NaN are intended)."""
        from .graph import walk

        with np.errstate(all="ignore"):
            return walk(program, inputs, self)

    def const(self, c, like):
        shape = np.shape(like[0]) if like is not None else ()
        v = np.full(shape, float(c))
        return v, v

    def add(self, a, b):
        return _out(a[0] + b[0], a[1] + b[1])

    def sub(self, a, b):
        return _out(a[0] - b[1], a[1] - b[0])

    def neg(self, a):
        return -a[1], -a[0]

    def twice(self, a):
        return 2.0 * a[0], 2.0 * a[1]  # exact unless it overflows to ±inf, which is still an enclosure

    def mul(self, a, b):
        p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
        lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
        hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
        # 0·inf is NaN in floats; np.minimum propagates it and _out widens it to the whole line.
        return _out(lo, hi)

    def sq(self, a):
        lo2, hi2 = a[0] * a[0], a[1] * a[1]
        lo = np.where(a[0] >= 0, lo2, np.where(a[1] <= 0, hi2, 0.0))
        hi = np.maximum(lo2, hi2)
        lo, hi = _out(lo, hi)
        return np.maximum(lo, 0.0), hi

    def inv(self, a):
        straddles = (a[0] <= 0) & (a[1] >= 0)
        lo, hi = _out(1.0 / a[1], 1.0 / a[0])
        return np.where(straddles, -_INF, lo), np.where(straddles, _INF, hi)

    def div(self, a, b):
        return self.mul(a, self.inv(b))

    def sqrt(self, a):
        lo, hi = np.sqrt(np.maximum(a[0], 0.0)), np.sqrt(np.maximum(a[1], 0.0))
        lo, hi = _out(lo, hi)
        return np.maximum(lo, 0.0), hi

    def fabs(self, a):
        lo = np.where(a[0] >= 0, a[0], np.where(a[1] <= 0, -a[1], 0.0))
        hi = np.maximum(-a[0], a[1])
        return lo, hi

    def sign(self, a):
        return np.sign(a[0]), np.sign(a[1])

    def fmax(self, a, b):
        return np.maximum(a[0], b[0]), np.maximum(a[1], b[1])

    def fmin(self, a, b):
        return np.minimum(a[0], b[0]), np.minimum(a[1], b[1])

    def cos(self, a):
        return _periodic(np.cos, a, 0.0)

    def sin(self, a):
        return _periodic(np.sin, a, 0.5)


def _periodic(fn, a, phase):
    """Enclosure of sin or cos: extrema sit at x = (n + phase)·π, a maximum for even n, a minimum for odd n."""
    lo, hi = a
    fa, fb = fn(lo), fn(hi)
    vlo = np.minimum(fa, fb) - TRIG_SLACK
    vhi = np.maximum(fa, fb) + TRIG_SLACK
    ta = lo / _PI - phase
    tb = hi / _PI - phase
    margin = 1e-9 * (1.0 + np.abs(ta) + np.abs(tb))  # the float π and division errors are far smaller
    n_lo = np.ceil(ta - margin)
    n_hi = np.floor(tb + margin)
    count = n_hi - n_lo + 1  # extrema that may lie in [lo, hi]
    first_even = np.mod(n_lo, 2) == 0
    has_max = (count >= 2) | ((count == 1) & first_even)
    has_min = (count >= 2) | ((count == 1) & ~first_even)
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (count > 2)
    vhi = np.where(has_max | wide, 1.0, np.minimum(vhi, 1.0))
    vlo = np.where(has_min | wide, -1.0, np.maximum(vlo, -1.0))
    return vlo, vhi
