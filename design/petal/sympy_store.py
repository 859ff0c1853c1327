"""SymPy expressions to and from plain JSON trees, without ``eval``.

The Lagrangian derivation of the robot (:mod:`petal.lagrangian`) takes SymPy about a second and
a half in every process; its result is kept in the build cache as a tree of the few node kinds
it uses (sums, products, powers, sin, cos, integers, rationals, named symbols). A tree is read
back node by node with ``evaluate=False``, so every node keeps the argument order it was
written with and the CasADi expressions rebuilt from it (``lagrangian._to_casadi``) are the
same operations in the same order: the same generated C. SymPy's own ``srepr``/``sympify``
round trip would ``eval`` the text, and pickle would run code from the cache.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import sympy as sp

MAX_DEPTH = 200          # the model's trees are about 20 deep
MAX_NODES = 200_000


class TreeError(ValueError):
    """A tree that is not one :func:`to_tree` writes (the caller derives the model again)."""


def to_tree(expr: sp.Expr) -> Any:
    """``expr`` as nested lists: ``["sym", name]``, ``["int", k]``, ``["rat", p, q]``,
    ``[kind, arg, …]`` for kind in add, mul, pow, sin, cos. Refuses any other node."""
    if expr.is_Symbol:
        return ["sym", expr.name]
    if expr.is_Integer:
        return ["int", int(expr)]
    if expr.is_Rational:
        return ["rat", int(expr.p), int(expr.q)]
    for kind, test in (("add", expr.is_Add), ("mul", expr.is_Mul), ("pow", expr.is_Pow),
                       ("sin", isinstance(expr, sp.sin)), ("cos", isinstance(expr, sp.cos))):
        if test:
            return [kind, *(to_tree(arg) for arg in expr.args)]
    raise TreeError(f"sympy_store: no tree form for {type(expr).__name__}")


_BUILD = {"add": lambda args: sp.Add(*args, evaluate=False),
          "mul": lambda args: sp.Mul(*args, evaluate=False),
          "pow": lambda args: sp.Pow(*args, evaluate=False),
          "sin": lambda args: sp.sin(*args, evaluate=False),
          "cos": lambda args: sp.cos(*args, evaluate=False)}
_ARITY = {"pow": 2, "sin": 1, "cos": 1}


def from_tree(tree: Any, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    """The expression of a :func:`to_tree` tree; names resolve in ``symbols`` only."""
    count = [0]

    def build(node: Any, depth: int) -> sp.Expr:
        count[0] += 1
        if depth > MAX_DEPTH or count[0] > MAX_NODES:
            raise TreeError("sympy_store: tree too deep or too large")
        if not isinstance(node, list) or not node or not isinstance(node[0], str):
            raise TreeError("sympy_store: a node is not [kind, ...]")
        kind, args = node[0], node[1:]
        if kind == "sym" and len(args) == 1 and args[0] in symbols:
            return symbols[args[0]]
        if kind == "int" and len(args) == 1 and type(args[0]) is int:
            return sp.Integer(args[0])
        if kind == "rat" and len(args) == 2 and all(type(a) is int for a in args) and args[1] > 0:
            return sp.Rational(args[0], args[1])
        if kind in _BUILD and args and len(args) == _ARITY.get(kind, len(args)):
            return _BUILD[kind]([build(arg, depth + 1) for arg in args])
        raise TreeError(f"sympy_store: bad node {kind[:20]!r}")

    return build(tree, 0)
