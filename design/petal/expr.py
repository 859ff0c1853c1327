"""Whitelisted arithmetic expressions in ``t``, for desired trajectories.

Design files are data: an expression such as ``"30*sin(0.1*t)"`` is tokenised and parsed here by
a small recursive-descent parser into a tree of tuples, never handed to ``eval`` or ``sympify``.
Allowed: numbers, ``t``, ``pi``, ``+ - * /``, ``**`` and ``^`` (power, right-associative:
``2**3**2`` is ``2**9``), unary minus/plus, parentheses and the functions in :data:`FUNCTIONS`.

The same tree is then evaluated with CasADi (for the controller, so that ż_cd and z̈_cd come from
exact automatic differentiation), with SymPy (independent cross-checks, LaTeX) or with numpy.

Hostile input
-------------
A design file may come from anyone, so parsing is linear in the length of the text and bounded:

* a text longer than :data:`MAX_LENGTH` characters is refused before any other work;
* only ASCII is allowed: numbers ``[0-9]``, names ``[A-Za-z_][A-Za-z0-9_]*``; any other
  character (a Unicode digit such as ``٣`` included) is refused by name and code point;
* a number literal must be a finite double (``1e999`` is refused);
* neither the parentheses (function calls and exponents included) nor the parsed tree may nest
  deeper than :data:`MAX_DEPTH`, so no parser, evaluator or backend recurses deeply.

Chains of ``+``/``-`` (and of ``*``/``/``) are built as a balanced tree, combining neighbours
pairwise level by level: ``a - b - c - d`` becomes ``(a - b) - (c + d)``, ``a/b/c/d`` becomes
``(a/b)/(c*d)``; chains of up to three operands keep their left-to-right shape. Regrouping is not
exact in IEEE arithmetic: the value is the left fold's up to rounding (and, near the ends of the
double range, an intermediate overflow or underflow may appear or disappear). We chose this so
that a 3 000-term sum is 12 operations deep, which neither CasADi nor SymPy (whose flattening of
a left-leaning sum is quadratic) has trouble with.

Evaluation walks the tree with an explicit stack. Numbers are IEEE doubles whatever the backend:
constant sub-expressions (without ``t``) are folded with numpy, so ``2**10000`` is ``inf`` rather
than a Python ``OverflowError``, and a number ``t`` or a number SymPy computes (``t - t + 9``) is
brought back to a double, so SymPy's arbitrary-precision arithmetic never meets a number such as
``9**9**9**9`` (it would take hours); with the numpy backend the caller's ``np.errstate`` applies.
Any other arithmetic error of a backend is reported as a :class:`~petal.errors.DesignError`.
:func:`check_finite` checks that an expression is finite on a grid of times."""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._escape import short_repr
from .errors import DesignError
from .limits import check_text

FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh")
MAX_LENGTH = 10_000
"""Longest expression :func:`parse` accepts, in characters."""
MAX_DEPTH = 64
"""Deepest nesting :func:`parse` accepts: of parentheses, function calls and exponents, and
the height of the parsed tree."""

_NAMES = ("t", "pi") + FUNCTIONS
_TOKEN = re.compile(r"""
      (?P<space>\s+)
    | (?P<num>[0-9]+\.?[0-9]*(?:[eE][+-]?[0-9]+)?|\.[0-9]+(?:[eE][+-]?[0-9]+)?)
    | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
    | (?P<op>\*\*|[-+*/^()])
    | (?P<bad>.)
""", re.ASCII | re.VERBOSE | re.DOTALL)
_BINARY = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv,
           "**": operator.pow}
_NUMPY_FUNCTIONS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
                    "sqrt": np.sqrt, "abs": np.abs, "tanh": np.tanh}


@dataclass(frozen=True)
class Expression:
    """A parsed expression: ``text`` as written and ``tree`` of nested tuples.

    Tree nodes: ``("num", float)``, ``("t",)``, ``("neg", a)``, ``(op, a, b)`` with op one of
    ``+ - * / **``, and ``("call", name, a)``.
    """

    text: str
    tree: tuple

    def evaluate(self, t: Any, backend: str = "casadi") -> Any:
        """Evaluate at ``t`` (a number, numpy array, CasADi or SymPy symbol).

        With ``"numpy"`` the result has the shape of ``t`` (a constant is broadcast); a constant
        is a float with ``"casadi"`` and a ``sympy.Float`` with ``"sympy"``.
        """
        try:
            return _evaluate(self.tree, t, backend)
        except DesignError:
            raise
        except (ArithmeticError, ValueError) as exc:
            detail = f": {short_repr(str(exc))}" if str(exc) else ""
            raise DesignError(f"{short_repr(self.text)}: cannot be evaluated with {backend} "
                              f"({type(exc).__name__}{detail})") from None


def parse(text: str, where: str = "expression") -> Expression:
    """Parse ``text``; raise :class:`DesignError` naming ``where`` and the offending token."""
    check_text(text, where, "a string expression in t", MAX_LENGTH)
    tokens = _tokenise(text, where)
    parser = _Parser(tokens, text, where)
    tree = parser.sum()
    if parser.pos != len(tokens):
        raise parser.unexpected(tokens[parser.pos])
    height = _height(tree)
    if height > MAX_DEPTH:
        raise DesignError(f"{where}: {short_repr(text)} nests {height} levels deep, more than "
                          f"MAX_DEPTH = {MAX_DEPTH}")
    return Expression(text, tree)


def check_finite(expression: Expression, times: Any, where: str = "expression") -> None:
    """Refuse ``expression`` unless it is finite and real at every one of ``times`` (numpy).

    Evaluated with numpy under ``np.errstate`` raising on division by zero, overflow and invalid
    operations (underflow to zero is allowed: ``exp(-t)`` is fine for large ``t``). The
    :class:`DesignError` names ``where``, the first bad time and what happened there.
    """
    times = np.asarray(times, dtype=np.float64).ravel()
    problem = _numpy_problem(expression.tree, times)
    if problem is None:
        return
    for t in times:  # the vectorised evaluation failed: find the first bad time
        reason = _numpy_problem(expression.tree, t)
        if reason is not None:
            raise DesignError(f"{where}: {short_repr(expression.text)} is not finite at "
                              f"t = {repr(float(t)).removesuffix('.0')} ({reason})")
    raise DesignError(f"{where}: {short_repr(expression.text)} is not finite ({problem})")


def _numpy_problem(tree: tuple, t: Any) -> str | None:
    """What goes wrong evaluating ``tree`` at ``t`` with numpy, or None if it is finite."""
    try:
        with np.errstate(divide="raise", over="raise", invalid="raise", under="ignore"):
            value = _evaluate(tree, t, "numpy")
    except FloatingPointError as exc:  # "divide by zero encountered in divide", ...
        what, _, ufunc = str(exc).partition(" encountered in ")
        what = {"divide by zero": "division by zero",
                "invalid value": "nan from an invalid operation"}.get(what, what)
        return f"{what} in {ufunc}" if ufunc in _NUMPY_FUNCTIONS else what
    except ArithmeticError as exc:
        return f"{type(exc).__name__}: {exc}"
    if np.iscomplexobj(value):
        return "complex value"
    finite = np.isfinite(value)
    if not np.all(finite):
        return f"value {np.ravel(value)[np.argmin(np.ravel(finite))]}"
    return None


def _tokenise(text: str, where: str) -> list[tuple[str, str, int]]:
    """``(kind, token, position)`` for each token of ``text``: one linear regex pass."""
    if not text.isascii():  # first, so that 'sín' names 'í' rather than 's'
        raise _bad_character(text, next(i for i, c in enumerate(text) if not c.isascii()), where)
    tokens = []
    for m in _TOKEN.finditer(text):
        kind, token, pos = m.lastgroup, m.group(), m.start()
        if kind == "space":
            continue
        if kind == "bad":
            raise _bad_character(text, pos, where)
        if kind == "name" and token not in _NAMES:
            raise DesignError(f"{where}: name {short_repr(token)} is not allowed in "
                              f"{short_repr(text)} (allowed: {', '.join(_NAMES)})")
        if kind == "num" and not math.isfinite(float(token)):
            raise DesignError(f"{where}: number {short_repr(token)} at position {pos} is not a "
                              f"finite double in {short_repr(text)}")
        tokens.append((kind, token, pos))
    return tokens


def _bad_character(text: str, pos: int, where: str) -> DesignError:
    return DesignError(f"{where}: character {text[pos]!r} (U+{ord(text[pos]):04X}) at position "
                       f"{pos} is not allowed in {short_repr(text)}")


class _Parser:
    # Grammar (one method per rule):
    #   sum     := product (("+" | "-") product)*      built balanced, see _balanced
    #   product := unary (("*" | "/") unary)*          built balanced, see _balanced
    #   unary   := ("+" | "-")* power
    #   power   := atom (("**" | "^") unary)?          right-associative
    #   atom    := number | "t" | "pi" | function "(" sum ")" | "(" sum ")"
    # Each "(" and each exponent opens a nesting level; at most MAX_DEPTH are open at once.
    def __init__(self, tokens: list[tuple[str, str, int]], text: str, where: str):
        self.tokens, self.text, self.where, self.pos, self.depth = tokens, text, where, 0, 0

    def peek(self) -> str | None:
        return self.tokens[self.pos][1] if self.pos < len(self.tokens) else None

    def take(self) -> tuple[str, str, int]:
        if self.pos == len(self.tokens):
            raise DesignError(f"{self.where}: unexpected end of {short_repr(self.text)}")
        self.pos += 1
        return self.tokens[self.pos - 1]

    def expect(self, value: str) -> None:
        token = self.take()
        if token[1] != value:
            raise DesignError(f"{self.where}: expected {value!r}, got {short_repr(token[1])} at "
                              f"position {token[2]} in {short_repr(self.text)}")

    def unexpected(self, token: tuple[str, str, int]) -> DesignError:
        return DesignError(f"{self.where}: unexpected {short_repr(token[1])} at position "
                          f"{token[2]} in {short_repr(self.text)}")

    def nest(self, token: tuple[str, str, int], rule) -> tuple:
        """``rule()`` one nesting level deeper (``token`` opened the level)."""
        if self.depth == MAX_DEPTH:
            raise DesignError(f"{self.where}: {token[1]!r} at position {token[2]} nests deeper "
                              f"than MAX_DEPTH = {MAX_DEPTH} in {short_repr(self.text)}")
        self.depth += 1
        node = rule()
        self.depth -= 1
        return node

    def sum(self) -> tuple:
        terms = [(False, self.product())]
        while self.peek() in ("+", "-"):
            terms.append((self.take()[1] == "-", self.product()))
        return _balanced(terms, "+", "-")

    def product(self) -> tuple:
        factors = [(False, self.unary())]
        while self.peek() in ("*", "/"):
            factors.append((self.take()[1] == "/", self.unary()))
        return _balanced(factors, "*", "/")

    def unary(self) -> tuple:
        negative = False
        while self.peek() in ("+", "-"):
            negative ^= self.take()[1] == "-"
        node = self.power()
        return ("neg", node) if negative else node

    def power(self) -> tuple:
        base = self.atom()
        if self.peek() not in ("**", "^"):
            return base
        return ("**", base, self.nest(self.take(), self.unary))

    def atom(self) -> tuple:
        token = kind, value, _ = self.take()
        if kind == "num":
            return ("num", float(value))
        if value == "t":
            return ("t",)
        if value == "pi":
            return ("num", math.pi)
        if kind == "name":  # one of FUNCTIONS: the tokeniser refused every other name
            opening = self.take()
            if opening[1] != "(":
                raise DesignError(f"{self.where}: expected '(' after {value!r}, got "
                                  f"{short_repr(opening[1])} at position {opening[2]} in "
                                  f"{short_repr(self.text)}")
            return ("call", value, self.nest(opening, self.group))
        if value == "(":
            return self.nest(token, self.group)
        raise self.unexpected(token)

    def group(self) -> tuple:
        node = self.sum()
        self.expect(")")
        return node


def _balanced(operands: list[tuple[bool, tuple]], op: str, inverse: str) -> tuple:
    """One tree for ``a op b inverse c ...``, given as ``[(inverted, node), ...]``.

    Neighbours are combined pairwise, level by level, so the tree is ⌈log2 n⌉ deep; the first
    operand is never inverted, hence neither is any group holding it, the root included.
    """
    while len(operands) > 1:
        paired = []
        for (inverted_a, a), (inverted_b, b) in zip(operands[::2], operands[1::2], strict=False):
            if inverted_a == inverted_b:  # a + b, or -a - b = -(a + b)
                paired.append((inverted_a, (op, a, b)))
            elif inverted_b:  # a - b
                paired.append((False, (inverse, a, b)))
            else:  # -a + b = b - a
                paired.append((False, (inverse, b, a)))
        if len(operands) % 2:
            paired.append(operands[-1])
        operands = paired
    return operands[0][1]


def _height(tree: tuple) -> int:
    """Number of levels of ``tree`` (a leaf is 1), without recursion."""
    height, stack = 0, [(tree, 1)]
    while stack:
        node, level = stack.pop()
        height = max(height, level)
        stack.extend((child, level + 1) for child in node[1:] if isinstance(child, tuple))
    return height


@dataclass(frozen=True)
class _Backend:
    """How one backend evaluates: its FUNCTIONS, how it takes in a constant (a numpy double) and
    how a constant it produced goes back to being one (None: numpy, which needs neither)."""

    functions: dict
    lift: Any = None
    lower: Any = None


def _backend(name: str) -> _Backend:
    if name == "casadi":
        import casadi as ca

        return _Backend({"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp,
                         "log": ca.log, "sqrt": ca.sqrt, "abs": ca.fabs, "tanh": ca.tanh},
                        float, lambda value: value)
    if name == "sympy":
        import sympy as sp

        return _Backend({"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp,
                         "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs, "tanh": sp.tanh},
                        lambda constant: sp.Float(float(constant)), _sympy_lower)
    if name == "numpy":
        return _Backend(_NUMPY_FUNCTIONS)
    raise DesignError(f"unknown backend {name!r} (expected casadi, sympy or numpy)")


def _sympy_lower(value: Any) -> Any:
    """A SymPy number as a double (complex: nan, as numpy's ``sqrt(-1.0)``), so that SymPy's
    arbitrary-precision arithmetic never works on numbers beyond the double range (``9**9**9``
    would take it hours); an expression in ``t`` as it is."""
    if not hasattr(value, "free_symbols") or value.free_symbols:
        return value
    number = complex(value)
    return np.float64(number.real if number.imag == 0 else np.nan)


def _evaluate(tree: tuple, t: Any, backend_name: str) -> Any:
    """Post-order walk of ``tree`` with an explicit stack (see the module docstring)."""
    backend = _backend(backend_name)
    if backend.lower is not None:
        t = backend.lower(t)
    if isinstance(t, int | float) or backend.lift is None:
        t = np.asarray(t, dtype=np.float64)
        t = t[()] if t.ndim == 0 else t  # a number is a constant: an np.float64
    values: list = []
    stack: list = [(tree, False)]
    while stack:
        node, children_done = stack.pop()
        kind = node[0]
        if kind == "num":
            values.append(np.float64(node[1]))
        elif kind == "t":
            values.append(t)
        elif not children_done:
            stack.append((node, True))
            stack.extend((child, False) for child in reversed(node[1:])
                         if isinstance(child, tuple))
        else:
            arity = 2 if kind in _BINARY else 1
            args = values[-arity:]
            del values[-arity:]
            values.append(_apply(node, args, backend))
    (value,) = values
    if backend.lift is None:  # numpy: the shape of t, also for a constant
        return value if np.shape(value) == np.shape(t) else np.full(np.shape(t), value)
    return backend.lift(value) if isinstance(value, np.float64) else value


def _apply(node: tuple, args: list, backend: _Backend) -> Any:
    """One node's operation on its evaluated children, constants folded in numpy."""
    if backend.lift is None:
        return _operate(node, args, backend.functions)
    if all(isinstance(a, np.float64) for a in args):
        with np.errstate(all="ignore"):  # a constant, folded in IEEE double precision
            return _operate(node, args, _NUMPY_FUNCTIONS)
    args = [backend.lift(a) if isinstance(a, np.float64) else a for a in args]
    return backend.lower(_operate(node, args, backend.functions))


def _operate(node: tuple, args: list, functions: dict) -> Any:
    kind = node[0]
    if kind == "neg":
        return -args[0]
    if kind == "call":
        return functions[node[1]](args[0])
    return _BINARY[kind](*args)


def start_centroid(trajectory: Sequence[Expression]) -> np.ndarray:
    """z_cd(0), the trajectory's expressions at t = 0 as numbers (every random start's centre)."""
    return np.array([float(e.evaluate(0.0, "numpy")) for e in trajectory])


def centroid_at(trajectory: Sequence[Expression], t: np.ndarray) -> np.ndarray:
    """z_cd(t) at every time of ``t``, as numbers (not through the derivation), (T, 2)."""
    return np.stack([np.broadcast_to(np.asarray(e.evaluate(t, "numpy"), float), t.shape) for e
                     in trajectory], axis=-1)
