"""One CasADi SX function evaluated at many points at once, bit for bit as CasADi evaluates it point by point.

The outputs of a closed-loop run (e, s, ṡ, u, K, the end effector, the disturbance) are one SX function of the
state and the reference, evaluated on the 5001 points of the output grid. CasADi's virtual machine runs the
function's algorithm once per point; for n ≥ 3 that costs several times the integration itself. :class:`Vectorized`
runs the same algorithm once, each instruction on a whole row of samples:

* + − × ÷, √, |·|, sign, min/max, the comparisons and the logical operations with NumPy (IEEE-754 rounds each of
  them correctly, so NumPy and CasADi's C++ agree to the last bit);
* every other operation (sin, cos, tanh, exp, pow, ...) by CasADi itself, on the whole row: a CasADi function of
  the row applies the operation element by element with the same C library calls as the virtual machine (NumPy's
  own tanh and exp are SIMD approximations that differ in the last bit);
* inputs that are the same at every point (parameters) as scalars, so whatever depends on them alone is computed
  once, not once per point.

The instructions, their order and their operands are CasADi's (``instruction_id``, ``instruction_input``, ...),
so every output equals the virtual machine's exactly (``tests/test_vectorized.py`` asserts equality, not a
tolerance).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

__all__ = ["Vectorized"]


def _copied(value, out: np.ndarray) -> np.ndarray:
    """``value`` written into the row ``out`` (broadcast, cast to float)."""
    out[...] = value
    return out


def _flag(fun):
    """A NumPy predicate written into a float row as CasADi's 1.0 / 0.0."""
    return lambda *args, out: _copied(fun(*args), out)


def _sign(x, out: np.ndarray) -> np.ndarray:
    """CasADi's sign: -1, 1, or x itself at ±0 and NaN (NumPy's gives +0 at -0); ``out`` may be ``x``."""
    return _copied(np.where(np.equal(x, 0.0), x, np.sign(x)), out)


# operations that IEEE-754 arithmetic rounds exactly: NumPy's result is CasADi's (casadi_math.hpp's definitions);
# each takes its operands (rows or scalars) and the row ``out`` to write
_NUMPY = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_NEG: np.negative, ca.OP_FABS: np.fabs, ca.OP_SQRT: np.sqrt, ca.OP_SIGN: _sign,
    ca.OP_SQ: lambda x, out: np.multiply(x, x, out=out), ca.OP_TWICE: lambda x, out: np.add(x, x, out=out),
    ca.OP_INV: lambda x, out: np.divide(1.0, x, out=out), ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax,
    ca.OP_LT: _flag(np.less), ca.OP_LE: _flag(np.less_equal), ca.OP_EQ: _flag(np.equal),
    ca.OP_NE: _flag(np.not_equal), ca.OP_NOT: _flag(np.logical_not), ca.OP_AND: _flag(np.logical_and),
    ca.OP_OR: _flag(np.logical_or),
    ca.OP_IF_ELSE_ZERO: lambda c, x, out: _copied(np.where(np.not_equal(c, 0.0), x, 0.0), out),
}


def _scalar(op: int, *args: float) -> float:
    """CasADi's operation ``op`` on one or two numbers (a value that depends on the fixed inputs only)."""
    x = [ca.DM(float(a)) for a in args]
    return float(ca.DM.unary(op, x[0]) if len(x) == 1 else ca.DM.binary(op, x[0], x[1]))


class _RowOp:
    """CasADi's own operation ``op`` applied element by element to rows of ``size`` samples."""

    def __init__(self, op: int, arity: int, size: int):
        xs = [ca.SX.sym(f"x{k}", size) for k in range(arity)]
        y = ca.SX.unary(op, xs[0]) if arity == 1 else ca.SX.binary(op, xs[0], xs[1])
        self.size = size
        self._buf, self._eval = ca.Function(f"row_op{op}", xs, [y]).buffer()

    def __call__(self, *args, out: np.ndarray) -> np.ndarray:
        rows = [np.ascontiguousarray(np.broadcast_to(a, (self.size,)), dtype=float) for a in args]
        for k, r in enumerate(rows):
            self._buf.set_arg(k, memoryview(r))
        # an operand that is the output row itself (a work slot overwritten in place) is read before it is written
        target = np.empty(self.size) if any(np.may_share_memory(r, out) for r in rows) else out
        self._buf.set_res(0, memoryview(target))
        self._eval()
        if target is not out:
            out[:] = target
        return out


# the kinds of step of an evaluation (Vectorized.__init__), the most frequent first
_BINARY, _UNARY, _ROW_INPUT, _OUTPUT, _CONST, _INPUT, _ROW_ASSIGN, _ASSIGN, _SCALAR = range(9)


class Vectorized:
    """The SX function ``fun`` evaluated at ``size`` points in one pass over its algorithm (module docstring).

    Parameters
    ----------
    fun : an SX function with dense inputs and outputs.
    size : the number of points N.
    fixed : the inputs that are the same at every point (given as one vector, not one column per point).

    An evaluation writes into the object's own work matrix (sz_w × N): one evaluation at a time per object.

    Raises
    ------
    ValueError
        When ``fun`` is not an SX function, has sparse inputs or outputs, or holds an instruction that is not an
        elementwise operation (a call of another function): those need CasADi's own ``map``.
    """

    def __init__(self, fun: ca.Function, size: int, fixed: Sequence[int] = ()):
        if not fun.is_a("SXFunction"):
            raise ValueError(f"Vectorized: {fun.name()} is a {fun.class_name()}, not an SX function")
        for k in range(fun.n_in()):
            if not fun.sparsity_in(k).is_dense():
                raise ValueError(f"Vectorized: input {fun.name_in(k)} of {fun.name()} is sparse")
        for k in range(fun.n_out()):
            if not fun.sparsity_out(k).is_dense():
                raise ValueError(f"Vectorized: output {fun.name_out(k)} of {fun.name()} is sparse")
        self.fun, self.size, self.fixed = fun, int(size), frozenset(int(k) for k in fixed)
        # the algorithm as a list of steps, one per instruction, over the work slots w of CasADi's algorithm. A
        # slot that holds a row (a value that differs between points) is written into its own row of one work
        # matrix (no allocation per instruction); a slot that depends on fixed inputs only holds a number.
        self._work = np.empty((fun.sz_w(), self.size))
        ops: dict[tuple[int, int], Callable] = {}
        row = [False] * fun.sz_w()
        steps = []
        for k in range(fun.n_instructions()):
            op, i, o = fun.instruction_id(k), list(fun.instruction_input(k)), list(fun.instruction_output(k))
            if op == ca.OP_INPUT:
                row[o[0]] = i[0] not in self.fixed
                steps.append((_ROW_INPUT if row[o[0]] else _INPUT, o[0], i[0], i[1]))
            elif op == ca.OP_OUTPUT:
                steps.append((_OUTPUT, i[0], o[0], o[1]))
            elif op == ca.OP_CONST:
                row[o[0]] = False
                steps.append((_CONST, o[0], float(fun.instruction_constant(k)), None))
            elif len(o) != 1 or not 1 <= len(i) <= 2 or op in (ca.OP_CALL, ca.OP_PARAMETER):
                raise ValueError(f"Vectorized: instruction {k} of {fun.name()} (operation {op}) is not elementwise")
            else:
                w = o[0]
                row[w] = any(row[j] for j in i)
                if not row[w]:
                    steps.append((_ASSIGN, w, i[0], None) if op == ca.OP_ASSIGN else (_SCALAR, w, op, i))
                elif op == ca.OP_ASSIGN:
                    steps.append((_ROW_ASSIGN, w, i[0], self._work[w]))
                else:
                    if (op, len(i)) not in ops:
                        ops[op, len(i)] = _NUMPY[op] if op in _NUMPY else _RowOp(op, len(i), self.size)
                    steps.append((_UNARY if len(i) == 1 else _BINARY, w, (ops[op, len(i)], *i), self._work[w]))
        self._steps = steps

    def __call__(self, inputs: Sequence[np.ndarray], outputs: Sequence[np.ndarray]) -> None:
        """Evaluate at every point: ``inputs[k]`` is (nnz_in(k), N), row j holding nonzero j at every point, or
        (nnz_in(k),) for a fixed input; the results are written into ``outputs[k]`` (nnz_out(k), N).

        Division by zero and the like give inf and nan without a warning, as in CasADi."""
        w: list = [None] * self.fun.sz_w()
        with np.errstate(all="ignore"):
            for kind, o, a, b in self._steps:
                if kind == _BINARY:
                    w[o] = a[0](w[a[1]], w[a[2]], out=b)
                elif kind == _UNARY:
                    w[o] = a[0](w[a[1]], out=b)
                elif kind == _ROW_INPUT:
                    w[o] = inputs[a][b]
                elif kind == _OUTPUT:
                    outputs[a][b] = w[o]
                elif kind == _CONST:
                    w[o] = a
                elif kind == _INPUT:
                    w[o] = float(inputs[a][b])
                elif kind == _ROW_ASSIGN:
                    np.copyto(b, w[a])
                    w[o] = b
                elif kind == _ASSIGN:
                    w[o] = w[a]
                else:
                    w[o] = _scalar(a, *(w[j] for j in b))
