"""Run a CasADi SX function's instruction list on other number types: SymPy expressions (the
symbolic certificate reads Petal's CasADi model and law as exact formulas) and mpmath
intervals (the interval certificate bounds them), so that both certify the expressions the
controller is built from, not a second transcription of them.

Constants become exact (``sympy.Rational`` of the double, or the degenerate interval);
only the operations those expressions use are known, any other is a ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca

_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def evaluate(f: ca.Function, inputs: Sequence[Sequence[Any]], ops: dict[str, Callable],
             constant: Callable[[float], Any]) -> list[list[Any]]:
    """The outputs of ``f`` (each a list of its entries, column-major) with input ``i``
    given as the list of its entries; ``ops`` maps op names (``"OP_ADD"``…) to functions."""
    outputs = [[constant(0.0)] * f.numel_out(i) for i in range(f.n_out())]
    places = [f.sparsity_out(i).find() for i in range(f.n_out())]
    w: list[Any] = [None] * max(f.sz_w(), 1)
    for k in range(f.n_instructions()):
        op = _NAMES[f.instruction_id(k)]
        a, o = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_INPUT":
            w[o[0]] = inputs[a[0]][a[1]]
        elif op == "OP_OUTPUT":
            outputs[o[0]][places[o[0]][o[1]]] = w[a[0]]
        elif op == "OP_CONST":
            w[o[0]] = constant(float(f.instruction_constant(k)))
        elif op not in ops:
            raise ValueError(f"{f.name()}: operation {op} is not supported here")
        else:
            args = [w[a[0]]] if op in UNARY else [w[a[0]], w[a[1]]]
            w[o[0]] = ops[op](*args)
    return outputs


UNARY = {"OP_NEG", "OP_SIN", "OP_COS", "OP_SQ", "OP_TWICE", "OP_INV", "OP_SQRT", "OP_ASSIGN",
         "OP_FABS", "OP_EXP"}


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
