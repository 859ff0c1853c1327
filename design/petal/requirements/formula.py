"""The requirement language: a bounded-time fragment of signal temporal logic (STL), parsed
with a whitelist (never ``eval``), as :mod:`petal.expr` parses trajectories.

Grammar (loosest binding first)::

    formula  :=  formula '->' formula                      (right-associative)
              |  formula 'or' formula  |  formula 'and' formula
              |  formula 'until' [a, b] formula
              |  'not' formula  |  'always' [a, b] formula  |  'eventually' [a, b] formula
              |  affine ('<=' | '>=' | '<' | '>') affine  |  '(' formula ')'
    affine   :=  affine ('+' | '-') affine  |  affine '*' affine  |  affine '/' number
              |  '-' affine  |  number  |  signal  |  '(' affine ')'
    signal   :=  name  |  name '(' argument {',' argument} ')'

``&``, ``|``, ``!`` are accepted for ``and``, ``or``, ``not``, and ``G``/``F`` for ``always`` and
``eventually``. A window ``[a, b]`` is in seconds, 0 ≤ a ≤ b; without one the operator covers the
rest of the run. A product needs one constant factor (an affine comparison has no product of
signals); signals and arguments are checked against the design by :mod:`.signals`.

The parse is one pass (a precedence-climbing parser over the token list, no backtracking), and
every cost is bounded before any work: a formula longer than :data:`MAX_LENGTH` characters is
refused, the parser refuses nesting deeper than :data:`MAX_DEPTH` (parentheses and prefix
operators), ``and``/``or`` chains become one n-ary node and sums one affine map, so the tree has
at most :data:`MAX_NODES` nodes and height at most :data:`MAX_DEPTH`.

Tree nodes (frozen dataclasses): :class:`Atom` (``terms · signals + constant ≥ 0`` after the
comparison is moved to one side), :class:`Not`, :class:`And`, :class:`Or`, :class:`Temporal`
(``always``/``eventually`` with a window), :class:`Until`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .._escape import one_line, short_repr
from ..errors import DesignError
from ..limits import check_text
from .tree import And, Atom, Formula, Not, Or, Signal, Temporal, Until, height, walk

__all__ = ["And", "Atom", "Formula", "Not", "Or", "Signal", "Temporal", "Until", "parse",
           "walk"]

MAX_LENGTH = 4_000
"""Longest formula accepted, in characters."""
MAX_DEPTH = 32
"""Deepest nesting accepted (parentheses, prefix operators, the tree's height)."""
MAX_NODES = 500
"""Most nodes of one formula's tree."""
MAX_ARGUMENTS = 2

_TOKEN = re.compile(r"""
      (?P<space>\s+)
    | (?P<num>[0-9]+\.?[0-9]*(?:[eE][+-]?[0-9]+)?|\.[0-9]+(?:[eE][+-]?[0-9]+)?)
    | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
    | (?P<op><=|>=|->|[-+*/<>()\[\],&|!])
    | (?P<bad>.)
""", re.ASCII | re.VERBOSE | re.DOTALL)

_WORDS = {"and": "&", "or": "|", "not": "!", "always": "G", "eventually": "F", "G": "G",
          "F": "F", "until": "U"}
# binary operators: precedence (higher binds tighter), right-associative?
_BINARY = {"->": (1, True), "|": (2, False), "&": (3, False), "U": (4, False),
           "<=": (6, False), ">=": (6, False), "<": (6, False), ">": (6, False),
           "+": (7, False), "-": (7, False), "*": (8, False), "/": (8, False)}
_PREFIX_LOGIC = 5     # not / always / eventually take an operand binding tighter than until
_PREFIX_MINUS = 9


@dataclass
class _Affine:
    """An arithmetic value during parsing: {signal: coefficient} and a constant."""

    terms: dict
    constant: float

    @property
    def is_constant(self) -> bool:
        return not self.terms


def parse(text: object, where: str = "requirement") -> Formula:
    """Parse ``text``; a :class:`DesignError` naming ``where`` and the offending token."""
    check_text(text, where, "a formula string", MAX_LENGTH)
    parser = _Parser(_tokens(text, where), text, where)
    tree = parser.expression(0)
    if parser.pos != len(parser.tokens):
        raise parser.error("unexpected", parser.tokens[parser.pos])
    if isinstance(tree, _Affine):
        raise DesignError(f"{where}: {short_repr(text)} is a value, not a formula (compare it, "
                          "e.g. `min_pair_distance >= 0.45`)")
    count = sum(1 for _ in walk(tree))
    if count > MAX_NODES:
        raise DesignError(f"{where}: the formula has {count} nodes, more than "
                          f"MAX_NODES = {MAX_NODES}")
    if height(tree) > MAX_DEPTH:
        raise DesignError(f"{where}: the formula nests more than MAX_DEPTH = {MAX_DEPTH} levels")
    return Formula(text, tree)


def _tokens(text: str, where: str) -> list[tuple[str, str, int, str]]:
    """(kind, value, position, text as written); keywords become their operator."""
    out = []
    for m in _TOKEN.finditer(text):
        kind, value = m.lastgroup, m.group()
        if kind == "space":
            continue
        if kind == "bad":
            raise DesignError(f"{where}: character {value!r} (U+{ord(value):04X}) at position "
                              f"{m.start()} is not allowed in a formula")
        if kind == "name" and value in _WORDS:
            kind, value = "op", _WORDS[value]
        out.append((kind, value, m.start(), m.group()))
    return out


class _Parser:
    """Precedence climbing over the tokens; values are tree nodes (formulas) or
    :class:`_Affine` (arithmetic), checked at each operator."""

    def __init__(self, tokens: list, text: str, where: str):
        self.tokens, self.text, self.where = tokens, text, where
        self.pos = 0
        self.depth = 0

    def error(self, what: str, token=None) -> DesignError:
        if token is None:
            return DesignError(f"{self.where}: {what} at the end of {short_repr(self.text)}")
        _, _, at, raw = token
        return DesignError(f"{self.where}: {what} {one_line(raw)[:40]!r} at position {at} "
                           f"of {short_repr(self.text)}")

    def peek(self):
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def take(self, value: str | None = None):
        token = self.peek()
        if token is None:
            raise self.error(f"expected {value!r}" if value else "unexpected end")
        if value is not None and token[1] != value:
            raise self.error(f"expected {value!r}, got", token)
        self.pos += 1
        return token

    def nest(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise DesignError(f"{self.where}: the formula nests more than MAX_DEPTH = "
                              f"{MAX_DEPTH} levels")

    def expression(self, min_prec: int):
        left = self.prefix()
        while True:
            token = self.peek()
            if token is None or token[0] != "op" or token[1] not in _BINARY:
                return left
            prec, right_assoc = _BINARY[token[1]]
            if prec < min_prec:
                return left
            self.pos += 1
            op = token[1]
            window = self.window() if op == "U" else None
            self.nest()
            right = self.expression(prec if right_assoc else prec + 1)
            self.depth -= 1
            left = self.combine(op, left, right, token, window)
            if prec == 6 and (nxt := self.peek()) is not None and nxt[1] in (
                    "<=", ">=", "<", ">"):
                raise self.error("comparisons do not chain; got", nxt)

    def prefix(self):
        token = self.take()
        kind, value = token[0], token[1]
        if kind == "num":
            number = float(value)
            if not math.isfinite(number):
                raise self.error("the number is not a finite double:", token)
            return _Affine({}, number)
        if kind == "name":
            return _Affine({self.signal(value): 1.0}, 0.0)
        if value == "(":
            self.nest()
            inner = self.expression(0)
            self.depth -= 1
            self.take(")")
            return inner
        if value == "-" or value == "+":
            self.nest()
            inner = self.expression(_PREFIX_MINUS)
            self.depth -= 1
            operand = self.arithmetic(inner, token)
            return operand if value == "+" else _scale(operand, -1.0)
        if value in ("!", "G", "F"):
            window = self.window() if value != "!" else None
            self.nest()
            inner = self.formula(self.expression(_PREFIX_LOGIC), token)
            self.depth -= 1
            if value == "!":
                return Not(inner)
            lo, hi = window
            return Temporal(value, lo, hi, inner)
        raise self.error("unexpected", token)

    def signal(self, name: str) -> Signal:
        if self.peek() is None or self.peek()[1] != "(":
            return Signal(name)
        self.take("(")
        args = []
        while True:
            token = self.take()
            if token[0] not in ("name", "num"):
                raise self.error("expected a level name or robot number, got", token)
            args.append(token[1])
            if len(args) > MAX_ARGUMENTS:
                raise self.error(f"a signal takes at most {MAX_ARGUMENTS} arguments; got",
                                 token)
            if self.take()[1] == ")":
                break
            self.pos -= 1
            self.take(",")
        return Signal(name, tuple(args))

    def window(self) -> tuple[float, float | None]:
        if self.peek() is None or self.peek()[1] != "[":
            return 0.0, None
        self.take("[")
        lo = self.bound()
        self.take(",")
        hi = self.bound()
        self.take("]")
        if not 0.0 <= lo <= hi:
            raise DesignError(f"{self.where}: a window [a, b] needs 0 ≤ a ≤ b, got "
                              f"[{lo:g}, {hi:g}] in {short_repr(self.text)}")
        return lo, hi

    def bound(self) -> float:
        token = self.take()
        if token[0] != "num" or not math.isfinite(float(token[1])):
            raise self.error("expected a finite time in seconds, got", token)
        return float(token[1])

    def formula(self, value, token):
        if isinstance(value, _Affine):
            raise self.error("expected a formula (a comparison), got a value near", token)
        return value

    def arithmetic(self, value, token) -> _Affine:
        if not isinstance(value, _Affine):
            raise self.error("expected a value, got a formula near", token)
        return value

    def combine(self, op: str, left, right, token, window):
        if op in ("+", "-", "*", "/"):
            a, b = self.arithmetic(left, token), self.arithmetic(right, token)
            if op == "+":
                return _add(a, b, 1.0)
            if op == "-":
                return _add(a, b, -1.0)
            if op == "*":
                if not (a.is_constant or b.is_constant):
                    raise self.error("a product of two signals is not affine:", token)
                return _scale(b, a.constant) if a.is_constant else _scale(a, b.constant)
            if not b.is_constant or b.constant == 0.0:
                raise self.error("division only by a non-zero number:", token)
            return _scale(a, 1.0 / b.constant)
        if op in ("<=", ">=", "<", ">"):
            a, b = self.arithmetic(left, token), self.arithmetic(right, token)
            # robustness of a ≥ b is a − b, of a ≤ b is b − a (strictness does not change it)
            diff = _add(a, b, -1.0) if op in (">=", ">") else _add(b, a, -1.0)
            if diff.is_constant:
                raise self.error("a comparison must name a signal:", token)
            return Atom(tuple(diff.terms.items()), diff.constant, _atom_text(diff))
        a, b = self.formula(left, token), self.formula(right, token)
        if op == "&":
            return And(_flat(And, a) + _flat(And, b))
        if op == "|":
            return Or(_flat(Or, a) + _flat(Or, b))
        if op == "->":
            return Or((Not(a), b))
        lo, hi = window
        return Until(lo, hi, a, b)


def _atom_text(diff: _Affine) -> str:
    """``Σ c_s s + c_0 >= 0`` as text, e.g. ``min_pair_distance - 0.45 >= 0``."""
    parts = []
    for sig, c in diff.terms.items():
        sign = "-" if c < 0 else "+"
        size = "" if abs(c) == 1.0 else f"{abs(c):g}*"
        parts.append(f"{sign} {size}{sig}")
    if diff.constant:
        parts.append(f"{'-' if diff.constant < 0 else '+'} {abs(diff.constant):g}")
    text = " ".join(parts)
    return (text[2:] if text.startswith("+ ") else "-" + text[2:]) + " >= 0"


def _flat(kind, node) -> tuple:
    return node.children if isinstance(node, kind) else (node,)


def _add(a: _Affine, b: _Affine, sign: float) -> _Affine:
    terms = dict(a.terms)
    for sig, c in b.terms.items():
        terms[sig] = terms.get(sig, 0.0) + sign * c
    return _Affine({s: c for s, c in terms.items() if c != 0.0}, a.constant + sign * b.constant)


def _scale(a: _Affine, c: float) -> _Affine:
    if not math.isfinite(c):
        raise DesignError("requirement: a coefficient is not finite")
    return _Affine({s: v * c for s, v in a.terms.items() if v * c != 0.0}, a.constant * c)
