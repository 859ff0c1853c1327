"""The finite guards of the public C calls: "never OK with a non-finite output" (docs/c-abi.md).

A guard is one C condition over a list of reals, true when some real is not finite. It is
written as ``!isfinite(Σ v·0)``: for a finite v the product v·0 is ±0, for ±∞ or NaN it is NaN,
and a sum is finite exactly when every term is. The sum is emitted straight-line and balanced
(depth log₂ of the terms), so a guard costs one multiply and one add per real and a single
branch, where a loop of ``isfinite`` tests costs a compare and a branch per real and the loop's
own counting: on the Cortex-M4F this took the paper's controller from 3,414 to 3,100
instructions per call (README, "Resources").

It relies on IEEE arithmetic, as ``isfinite`` itself does: the C must not be compiled with
``-ffast-math`` or ``-ffinite-math-only`` (docs/c-abi.md).
"""

from __future__ import annotations

from collections.abc import Sequence

WIDTH = 96   # columns of the emitted condition's lines


def elements(array: str, length: int) -> list[str]:
    """``array[0]`` … ``array[length − 1]``, the terms of a guard over a C array."""
    return [f"{array}[{i}]" for i in range(length)]


def nonfinite(terms: Sequence[str], indent: str = "      ") -> str:
    """The C condition "some term is not finite" over ``terms`` (C expressions of reals; at
    least one), wrapped at :data:`WIDTH` with continuation lines indented by ``indent``."""
    if not terms:
        raise ValueError("a finite guard needs at least one term")
    pieces = f"!isfinite({_zero_sum(list(terms))})".split(" + ")
    lines = [pieces[0]]
    for piece in pieces[1:]:   # break lines only between the sum's terms
        if len(indent) + len(lines[-1]) + len(piece) + 3 > WIDTH:
            lines[-1] += " +"
            lines.append(piece)
        else:
            lines[-1] += " + " + piece
    return f"\n{indent}".join(lines)


def _zero_sum(terms: list[str]) -> str:
    """Σ term·0 as a balanced sum of the halves."""
    if len(terms) == 1:
        return f"{terms[0]} * 0"
    half = len(terms) // 2
    return f"({_zero_sum(terms[:half])} + {_zero_sum(terms[half:])})"
