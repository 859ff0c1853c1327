"""The tree of a parsed requirement (:mod:`.formula` builds it): atoms, the Boolean
connectives and the temporal operators, as frozen dataclasses; walked without recursion."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Signal:
    """A signal named in a formula: ``name`` with its arguments (level names, robot numbers)."""

    name: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        return self.name + (f"({', '.join(self.args)})" if self.args else "")


@dataclass(frozen=True)
class Atom:
    """Σ_s c_s · s + c_0 ≥ 0 (``terms`` = ((signal, c_s), …), ``constant`` = c_0); its
    robustness is the left side's value, in the signals' unit. ``text`` is the comparison
    as written."""

    terms: tuple[tuple[Signal, float], ...]
    constant: float
    text: str


@dataclass(frozen=True)
class Not:
    child: object


@dataclass(frozen=True)
class And:
    children: tuple


@dataclass(frozen=True)
class Or:
    children: tuple


@dataclass(frozen=True)
class Temporal:
    """``always`` (op ``"G"``) or ``eventually`` (``"F"``) over t + [lo, hi] (hi None: to the
    end of the run)."""

    op: str
    lo: float
    hi: float | None
    child: object


@dataclass(frozen=True)
class Until:
    """left until[lo, hi] right."""

    lo: float
    hi: float | None
    left: object
    right: object


@dataclass(frozen=True)
class Formula:
    """A parsed requirement: its ``text`` and ``tree``."""

    text: str
    tree: object

    def signals(self) -> tuple[Signal, ...]:
        """Every signal the formula names, once each, in order of appearance."""
        seen: dict[Signal, None] = {}
        for node in walk(self.tree):
            if isinstance(node, Atom):
                for sig, _ in node.terms:
                    seen.setdefault(sig)
        return tuple(seen)

    def horizon(self) -> float | None:
        """The time after t = 0 the formula looks at (None: to the end of the run)."""
        return _horizon(self.tree)


def walk(tree: object):
    """Every node of ``tree`` (iteratively: no recursion on the tree)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(children(node))


def children(node: object) -> tuple:
    if isinstance(node, And | Or):
        return node.children
    if isinstance(node, Not | Temporal):
        return (node.child,)
    if isinstance(node, Until):
        return (node.left, node.right)
    return ()


def _horizon(node: object) -> float | None:
    if isinstance(node, Atom):
        return 0.0
    spans = [_horizon(c) for c in children(node)]
    if any(s is None for s in spans):
        return None
    inner = max(spans)
    if isinstance(node, Temporal | Until):
        return None if node.hi is None else node.hi + inner
    return inner


def height(tree: object) -> int:
    """The tree's height (1 for an atom)."""
    best, stack = 0, [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        best = max(best, depth)
        stack.extend((c, depth + 1) for c in children(node))
    return best
