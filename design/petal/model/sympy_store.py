"""SymPy expressions to and from plain JSON trees, without ``eval``.

The Lagrangian derivation of the robot (:mod:`petal.model.lagrangian`) takes SymPy about a second
and a half in every process; its result is kept in the build cache as a tree of the few node kinds
it uses (sums, products, powers, sin, cos, integers, rationals, named symbols). The plant's
CasADi expressions are built from the trees directly (:func:`casadi_from_tree`), node for node
in the order SymPy held the arguments, so they are the same operations in the same order as
from the SymPy expressions (the same generated C), and a new process does not import SymPy.
:func:`from_tree` rebuilds the SymPy expression with ``evaluate=False`` (every node keeps its
argument order). SymPy's own ``srepr``/``sympify`` round trip would ``eval`` the text, and
pickle would run code from the cache; a tree is checked node by node (:func:`check_tree`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import casadi as ca

if TYPE_CHECKING:
    import sympy as sp

MAX_DEPTH = 200          # the model's trees are about 20 deep
MAX_NODES = 200_000


class TreeError(ValueError):
    """A tree that is not one :func:`to_tree` writes (the caller derives the model again)."""


def to_tree(expr: sp.Expr) -> Any:
    """``expr`` as nested lists: ``["sym", name]``, ``["int", k]``, ``["rat", p, q]``,
    ``[kind, arg, …]`` for kind in add, mul, pow, sin, cos. Refuses any other node."""
    import sympy as sp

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


_ARITY = {"pow": 2, "sin": 1, "cos": 1}
_NODES = ("add", "mul", "pow", "sin", "cos")


def check_tree(tree: Any, names: set[str] | Mapping[str, Any]) -> None:
    """Refuse (:class:`TreeError`) anything but a tree :func:`to_tree` writes over ``names``:
    bounded depth and size, known node kinds and arities, integer numbers."""
    count = [0]

    def visit(node: Any, depth: int) -> None:
        count[0] += 1
        if depth > MAX_DEPTH or count[0] > MAX_NODES:
            raise TreeError("sympy_store: tree too deep or too large")
        if not isinstance(node, list) or not node or not isinstance(node[0], str):
            raise TreeError("sympy_store: a node is not [kind, ...]")
        kind, args = node[0], node[1:]
        if kind == "sym" and len(args) == 1 and isinstance(args[0], str) and args[0] in names:
            return
        if kind == "int" and len(args) == 1 and type(args[0]) is int:
            return
        if kind == "rat" and len(args) == 2 and all(type(a) is int for a in args) and args[1] > 0:
            return
        if kind in _NODES and args and len(args) == _ARITY.get(kind, len(args)):
            for arg in args:
                visit(arg, depth + 1)
            return
        raise TreeError(f"sympy_store: bad node {kind[:20]!r}")

    visit(tree, 0)


def from_tree(tree: Any, symbols: Mapping[str, sp.Symbol]) -> sp.Expr:
    """The expression of a :func:`to_tree` tree (checked by :func:`check_tree` first); names
    resolve in ``symbols`` only."""
    import sympy as sp

    check_tree(tree, symbols)
    build = {"add": lambda args: sp.Add(*args, evaluate=False),
             "mul": lambda args: sp.Mul(*args, evaluate=False),
             "pow": lambda args: sp.Pow(*args, evaluate=False),
             "sin": lambda args: sp.sin(*args, evaluate=False),
             "cos": lambda args: sp.cos(*args, evaluate=False)}

    def rebuild(node: list) -> sp.Expr:
        kind, args = node[0], node[1:]
        if kind == "sym":
            return symbols[args[0]]
        if kind == "int":
            return sp.Integer(args[0])
        if kind == "rat":
            return sp.Rational(args[0], args[1])
        return build[kind]([rebuild(arg) for arg in args])

    return rebuild(tree)


_CASADI_FUNCTIONS: dict[str, Callable[[Any], Any]] = {"sin": ca.sin, "cos": ca.cos}


def casadi_from_tree(tree: list, env: dict[str, Any], memo: dict[tuple, Any]) -> Any:
    """A tree (checked by the caller) rebuilt from CasADi operations (SX, MX or numbers in
    ``env``, by symbol name), node for node in the SymPy expression's argument order;
    ``memo`` shares repeated subexpressions (equal subtrees, as SymPy's structural
    equality). A tree given as nested tuples (:func:`frozen`) is its own memo key, hashed
    by Python instead of converted at every node."""
    key = tree if isinstance(tree, tuple) else _frozen(tree)
    if key in memo:
        return memo[key]
    kind, args = tree[0], tree[1:]
    if kind == "sym":
        value = env[args[0]]
    elif kind == "int":
        value = float(args[0])
    elif kind == "rat":
        value = args[0] / args[1]   # int / int: correctly rounded, as float(Rational)
    elif kind in ("add", "mul"):
        parts = [casadi_from_tree(arg, env, memo) for arg in args]
        value = parts[0]
        for part in parts[1:]:
            value = value + part if kind == "add" else value * part
    elif kind == "pow":
        base, exponent = args
        b = casadi_from_tree(base, env, memo)
        if list(exponent) == ["int", -1]:
            value = 1.0 / b
        elif exponent[0] == "int" and exponent[1] > 0:
            value = b ** int(exponent[1])
        else:
            value = b ** casadi_from_tree(exponent, env, memo)
    elif kind in _CASADI_FUNCTIONS:
        value = _CASADI_FUNCTIONS[kind](casadi_from_tree(args[0], env, memo))
    else:
        raise TreeError(f"sympy_store: no CasADi translation for node {kind[:20]!r}")
    memo[key] = value
    return value


def frozen(tree: list) -> tuple:
    """A tree as nested tuples (hashable: its own memo key in :func:`casadi_from_tree`)."""
    return _frozen(tree)


def _frozen(tree: Any) -> Any:
    return tuple(_frozen(t) for t in tree) if isinstance(tree, list) else tree
