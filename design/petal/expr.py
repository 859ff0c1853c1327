"""Whitelisted arithmetic expressions in ``t``, for desired trajectories.

Design files are data: an expression such as ``"30*sin(0.1*t)"`` is tokenised and parsed here by
a small recursive-descent parser into a tree of tuples, never handed to ``eval`` or ``sympify``.
Allowed: numbers, ``t``, ``pi``, ``+ - * /``, ``**`` and ``^`` (power, right-associative),
unary minus/plus, parentheses and the functions in :data:`FUNCTIONS`.

The same tree is then evaluated with CasADi (for the controller, so that ż_cd and z̈_cd come from
exact automatic differentiation), with SymPy (independent cross-checks, LaTeX) or with numpy.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from .errors import DesignError

FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh")
_TOKEN = re.compile(r"\s*(?:(?P<num>\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)"
                    r"|(?P<name>[A-Za-z_][A-Za-z_0-9]*)|(?P<op>\*\*|[-+*/^()]))")


@dataclass(frozen=True)
class Expression:
    """A parsed expression: ``text`` as written and ``tree`` of nested tuples.

    Tree nodes: ``("num", float)``, ``("t",)``, ``("neg", a)``, ``(op, a, b)`` with op one of
    ``+ - * / **``, and ``("call", name, a)``.
    """

    text: str
    tree: tuple

    def evaluate(self, t: Any, backend: str = "casadi") -> Any:
        """Evaluate at ``t`` (a number, numpy array, CasADi or SymPy symbol)."""
        return _evaluate(self.tree, t, _backend_functions(backend))


def parse(text: str, where: str = "expression") -> Expression:
    """Parse ``text``; raise :class:`DesignError` naming ``where`` and the offending token."""
    if not isinstance(text, str):
        raise DesignError(f"{where}: expected a string expression in t, got {text!r}")
    tokens = _tokenise(text, where)
    parser = _Parser(tokens, text, where)
    tree = parser.expression()
    if parser.pos != len(tokens):
        raise DesignError(f"{where}: unexpected {tokens[parser.pos][1]!r} in {text!r}")
    return Expression(text, tree)


def _tokenise(text: str, where: str) -> list[tuple[str, str]]:
    tokens, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise DesignError(f"{where}: character {text[pos:].lstrip()[0]!r} is not allowed "
                              f"in {text!r}")
        kind = m.lastgroup
        if kind == "name" and m.group(kind) not in ("t", "pi") + FUNCTIONS:
            raise DesignError(f"{where}: name {m.group(kind)!r} is not allowed in {text!r} "
                              f"(allowed: t, pi, {', '.join(FUNCTIONS)})")
        tokens.append((kind, m.group(kind)))
        pos = m.end()
    return tokens


class _Parser:
    # Grammar:  sum := product (("+"|"-") product)*
    #           product := unary (("*"|"/") unary)*
    #           unary := ("-"|"+") unary | power
    #           power := atom (("**"|"^") unary)?
    #           atom := num | "t" | "pi" | func "(" sum ")" | "(" sum ")"
    def __init__(self, tokens, text, where):
        self.tokens, self.text, self.where, self.pos = tokens, text, where, 0

    def peek(self):
        return self.tokens[self.pos] if self.pos < len(self.tokens) else (None, None)

    def take(self, value=None):
        kind, tok = self.peek()
        if kind is None:
            raise DesignError(f"{self.where}: unexpected end of {self.text!r}")
        if value is not None and tok != value:
            raise DesignError(f"{self.where}: expected {value!r}, got {tok!r} in {self.text!r}")
        self.pos += 1
        return kind, tok

    def expression(self):
        node = self.product()
        while self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            node = (op, node, self.product())
        return node

    def product(self):
        node = self.unary()
        while self.peek()[1] in ("*", "/"):
            op = self.take()[1]
            node = (op, node, self.unary())
        return node

    def unary(self):
        if self.peek()[1] in ("-", "+"):
            op = self.take()[1]
            inner = self.unary()
            return ("neg", inner) if op == "-" else inner
        return self.power()

    def power(self):
        node = self.atom()
        if self.peek()[1] in ("**", "^"):
            self.take()
            node = ("**", node, self.unary())
        return node

    def atom(self):
        kind, tok = self.take()
        if kind == "num":
            return ("num", float(tok))
        if kind == "name":
            if tok == "t":
                return ("t",)
            if tok == "pi":
                return ("num", math.pi)
            if tok in FUNCTIONS:
                self.take("(")
                arg = self.expression()
                self.take(")")
                return ("call", tok, arg)
            raise DesignError(f"{self.where}: name {tok!r} is not allowed in {self.text!r} "
                              f"(allowed: t, pi, {', '.join(FUNCTIONS)})")
        if tok == "(":
            node = self.expression()
            self.take(")")
            return node
        raise DesignError(f"{self.where}: unexpected {tok!r} in {self.text!r}")


def _backend_functions(backend: str) -> dict:
    if backend == "casadi":
        import casadi as ca

        return {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
                "sqrt": ca.sqrt, "abs": ca.fabs, "tanh": ca.tanh}
    if backend == "sympy":
        import sympy as sp

        return {"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp, "log": sp.log,
                "sqrt": sp.sqrt, "abs": sp.Abs, "tanh": sp.tanh}
    if backend == "numpy":
        import numpy as np

        return {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
                "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh}
    raise ValueError(f"unknown backend {backend!r}")


def _evaluate(node: tuple, t: Any, fns: dict) -> Any:
    kind = node[0]
    if kind == "num":
        return node[1]
    if kind == "t":
        return t
    if kind == "neg":
        return -_evaluate(node[1], t, fns)
    if kind == "call":
        return fns[node[1]](_evaluate(node[2], t, fns))
    a, b = _evaluate(node[1], t, fns), _evaluate(node[2], t, fns)
    if kind == "+":
        return a + b
    if kind == "-":
        return a - b
    if kind == "*":
        return a * b
    if kind == "/":
        return a / b
    return a**b
