"""Evaluate a CasADi SX Function instruction by instruction, in any arithmetic.

CasADi exposes the algorithm of an SX Function as a list of instructions (``instruction_id``, ``_input``,
``_output``, ``_constant``). :func:`walk` replays it with the operations of an *arithmetic* object, so the same
expression graph that defines the model is evaluated in sound intervals (:mod:`verify.interval`), in
python-flint ``arb`` balls (the independent cross-check), in sympy (exact zero proofs) or in mpmath.

An arithmetic implements ``const(value, like)`` and one method per operation it supports, named after the
CasADi opcode in lower case (``add``, ``mul``, ``sq``, ``cos``, ...). An operation with no method is refused
with :class:`UnsupportedOperation`, never approximated.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca

__all__ = ["UnsupportedOperation", "Program", "OperatorArithmetic", "walk"]


class UnsupportedOperation(NotImplementedError):
    """The expression uses an operation the chosen arithmetic has no rule for."""


_OPNAMES = {getattr(ca, n): n[3:].lower() for n in dir(ca) if n.startswith("OP_")}
_UNARY = {"sign", "neg", "sq", "sqrt", "sin", "cos", "fabs", "twice", "inv", "exp", "log", "tanh", "assign"}
_BINARY = {"add", "sub", "mul", "div", "fmax", "fmin"}


class Program:
    """The instruction list of an SX Function, decoded once.

    Parameters
    ----------
    f : casadi.Function
        An SX Function (MX Functions are expanded first).
    """

    def __init__(self, f: ca.Function):
        if not f.is_a("SXFunction"):
            f = f.expand()
        self.function = f
        self.n_in = f.n_in()
        self.n_out = f.n_out()
        self.out_shapes = [f.size_out(i) for i in range(self.n_out)]
        self.out_sparsity = [f.sparsity_out(i) for i in range(self.n_out)]
        self.work_size = f.sz_w()
        code = []
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            name = _OPNAMES.get(op, f"op{op}")
            code.append((name, f.instruction_output(k), f.instruction_input(k), f.instruction_constant(k)))
        self.code = code
        self.ops = sorted({c[0] for c in code} - {"input", "output", "const"})

    def check(self, arithmetic: Any) -> None:
        """Raise :class:`UnsupportedOperation` if ``arithmetic`` lacks a rule this program needs."""
        missing = [op for op in self.ops if not hasattr(arithmetic, op) and op != "assign"]
        if missing:
            raise UnsupportedOperation(
                f"{type(arithmetic).__name__} has no rule for CasADi operation(s): {', '.join(missing)}"
            )


class OperatorArithmetic:
    """The rules of :func:`walk` for number types whose Python operators are already the arithmetic wanted
    (exact field elements, arb balls); subclasses add ``const`` and the functions (sin, cos, sqrt, ...)."""

    def add(self, a, b):
        return a + b

    def sub(self, a, b):
        return a - b

    def mul(self, a, b):
        return a * b

    def div(self, a, b):
        return a / b

    def neg(self, a):
        return -a

    def twice(self, a):
        return 2 * a

    def sq(self, a):
        return a * a

    def inv(self, a):
        return 1 / a


def walk(program: Program, inputs: Sequence[Sequence[Any]], arithmetic: Any) -> list[list[Any]]:
    """Replay ``program`` on ``inputs`` (one sequence of scalar values per Function input, one per nonzero).

    Returns one list per output holding its nonzeros (column-major, as CasADi stores them); structural zeros
    are not returned, see ``program.out_sparsity``.
    """
    program.check(arithmetic)
    like = inputs[0][0] if inputs and len(inputs[0]) else None
    w: list[Any] = [None] * program.work_size
    outs = [[None] * program.out_sparsity[i].nnz() for i in range(program.n_out)]
    for name, o, i, c in program.code:
        if name == "input":
            w[o[0]] = inputs[i[0]][i[1]]
        elif name == "output":
            outs[o[0]][o[1]] = w[i[0]]
        elif name == "const":
            w[o[0]] = arithmetic.const(c, like)
        elif name == "assign":
            w[o[0]] = w[i[0]]
        elif name in _BINARY:
            w[o[0]] = getattr(arithmetic, name)(w[i[0]], w[i[1]])
        elif name in _UNARY:
            w[o[0]] = getattr(arithmetic, name)(w[i[0]])
        else:
            raise UnsupportedOperation(f"no rule for CasADi operation {name!r}")
    return outs
