"""The operations of a CasADi SX function's instruction list on other number types: SymPy
expressions (the symbolic certificate reads Petal's CasADi model and law as exact formulas)
and mpmath intervals (the interval certificate bounds them), so that both certify the
expressions the controller is built from, not a second transcription of them. The program is
run by the one interpreter of the instruction list,
:meth:`petal.codegen.instructions.Program.evaluate`.

Constants become exact (``sympy.Rational`` of the double, or the degenerate interval);
only the operations those expressions use are known, any other is a ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca

from ..codegen.instructions import Program


def evaluate(f: ca.Function, inputs: Sequence[Sequence[Any]], ops: dict[str, Callable],
             constant: Callable[[float], Any]) -> list[list[Any]]:
    """The outputs of ``f`` (each a list of its entries, column-major) with input ``i``
    given as the list of its entries; ``ops`` maps op names (``"OP_ADD"``…) to functions."""
    values = Program(f).evaluate(inputs, ops, constant, zero=constant(0.0))
    return [values[i] for i in range(f.n_out())]


def sympy_ops() -> tuple[dict[str, Callable], Callable[[float], Any]]:
    """The op table and the exact constant of SymPy."""
    import sympy as sp

    ops = {"OP_ADD": lambda a, b: a + b, "OP_SUB": lambda a, b: a - b,
           "OP_MUL": lambda a, b: a * b, "OP_DIV": lambda a, b: a / b,
           "OP_NEG": lambda a: -a, "OP_SIN": sp.sin, "OP_COS": sp.cos,
           "OP_SQ": lambda a: a**2, "OP_TWICE": lambda a: 2 * a, "OP_INV": lambda a: 1 / a,
           "OP_SQRT": sp.sqrt, "OP_ASSIGN": lambda a: a, "OP_FABS": sp.Abs, "OP_EXP": sp.exp,
           "OP_POW": lambda a, b: a**b, "OP_CONSTPOW": lambda a, b: a**b}
    return ops, lambda x: sp.Rational(x)


def interval_ops() -> tuple[dict[str, Callable], Callable[[float], Any]]:
    """The op table and the constant of mpmath's interval arithmetic (outward rounding)."""
    from mpmath import iv

    ops = {"OP_ADD": lambda a, b: a + b, "OP_SUB": lambda a, b: a - b,
           "OP_MUL": lambda a, b: a * b, "OP_DIV": lambda a, b: a / b,
           "OP_NEG": lambda a: -a, "OP_SIN": iv.sin, "OP_COS": iv.cos,
           "OP_SQ": lambda a: a**2, "OP_TWICE": lambda a: 2 * a, "OP_INV": lambda a: 1 / a,
           "OP_SQRT": iv.sqrt, "OP_ASSIGN": lambda a: a, "OP_EXP": iv.exp,
           "OP_CONSTPOW": lambda a, b: a**b}
    return ops, lambda x: iv.mpf(x)
