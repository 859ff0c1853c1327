"""The finite guards of the public C calls: "never OK with a non-finite output" (docs/c-abi.md).

A guard is one C condition over a list of reals, true when some real is not finite, in two
stages that are one test on the path a finite call takes:

* ``!isfinite(Σ v)``, one add per term (which x86 folds with the term's load), in
  :data:`CHAINS` interleaved chains added at the end (a quarter of one chain's latency): a sum
  with a NaN or infinite term is not finite, so when this sum is finite every term is;
* only when it is not (a non-finite term, or finite terms whose sum overflows),
  ``!isfinite(Σ v·0)``: for a finite v the product v·0 is ±0, for ±∞ or NaN it is NaN, so this
  sum, written straight-line and balanced, is finite exactly when every term is.

So the condition is exactly "some term is not finite", with no branch per real: a loop of
``isfinite`` tests costs a compare and a branch per real and the loop's own counting.

:func:`unreached_inputs` says which input entries of a straight-line law a guard of its
outputs would miss: an input whose non-finite value surely makes some output non-finite is
guarded by that output (``+ − ×``, a dividend, a square, ``sin``…), one that an operation can
make finite (``sign(∞) = 1``, ``fmin``, ``x/∞ = 0``, ``exp(−∞) = 0``, a comparison…) is not.
:func:`guard_terms` covers those with values the law computes anyway (the operands of the
losing operations) or, failing that, the inputs themselves. The public call evaluates the law
first and tests one sum of the outputs and these terms; the exact input test runs only when
that fails, to return ``ERR_NONFINITE`` rather than ``ERR_NONFINITE_OUTPUT`` (docs/c-abi.md).
On the Cortex-M4F the paper's float controller took 3,414 instructions per call with a loop
of ``isfinite`` tests, 3,100 with one product sum per guard, 2,846 so (``petal resources
sarkar-kar-3x3``).

It relies on IEEE arithmetic, as ``isfinite`` itself does: the C must not be compiled with
``-ffast-math`` or ``-ffinite-math-only`` (docs/c-abi.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from .instructions import Program

WIDTH = 96   # columns of the emitted condition's lines
CHAINS = 4   # independent chains of the summed stage

#: The operations whose result is not finite whenever an operand is (IEEE 754: NaN in gives
#: NaN; ±∞ gives ±∞ or, as in ∞ − ∞, ∞·0, sin ∞, NaN). Division keeps its dividend only
#: (x/∞ = 0); every other operation (sign, fmin/fmax, exp, tanh, 1/x, pow, comparisons,
#: if_else_zero…) may turn a non-finite operand into a finite result.
REACHING = frozenset({"OP_ADD", "OP_SUB", "OP_MUL", "OP_NEG", "OP_SQ", "OP_TWICE", "OP_FABS",
                      "OP_SQRT", "OP_LOG", "OP_SIN", "OP_COS", "OP_TAN", "OP_ASSIGN"})


def elements(array: str, length: int) -> list[str]:
    """``array[0]`` … ``array[length − 1]``, the terms of a guard over a C array."""
    return [f"{array}[{i}]" for i in range(length)]


def nonfinite(terms: Sequence[str], indent: str = "      ") -> str:
    """The C condition "some term is not finite" over ``terms`` (C expressions of reals; at
    least one): the summed test, and the exact product test when the sum is not finite (module
    doc), wrapped at :data:`WIDTH` with continuation lines indented by ``indent``."""
    if not terms:
        raise ValueError("a finite guard needs at least one term")
    chains = [" + ".join(terms[i::CHAINS]) for i in range(min(CHAINS, len(terms)))]
    summed = "!isfinite(" + " + ".join(f"({c})" if " " in c else c for c in chains) + ")"
    return _wrapped(f"({summed} && {nonfinite_exact(terms, indent=None)})", indent)


def nonfinite_exact(terms: Sequence[str], indent: str | None = "      ") -> str:
    """The product test alone, ``!isfinite(Σ term·0)``: one sum, true exactly when some term is
    not finite (the failure path's input test; ``indent`` None: one line)."""
    if not terms:
        raise ValueError("a finite guard needs at least one term")
    text = f"!isfinite({_zero_sum(list(terms))})"
    return text if indent is None else _wrapped(text, indent)


@dataclass(frozen=True)
class GuardTerms:
    """What a guard of a straight-line law's outputs must test besides the outputs, so that
    every input is covered (:func:`guard_terms`): ``taps``, (instruction index, work slot) of
    values inside the program, each read just before that instruction runs, and ``inputs``,
    (input, entry) of input entries tested themselves."""

    taps: tuple[tuple[int, int], ...]
    inputs: tuple[tuple[int, int], ...]


def reach(f: ca.Function) -> tuple[list[frozenset], list[tuple[int, int, frozenset]]]:
    """Run the straight-line SX function ``f``'s program on sets of input entries (input,
    entry): an operation in :data:`REACHING` unites its operands' sets (division takes its
    dividend's), every other gives the empty set. Returns the sets of the output entries, and
    (instruction index, slot, set) of every operand those other operations read (the values
    whose non-finiteness they may lose)."""
    empty: frozenset[tuple[int, int]] = frozenset()
    program = Program(f)
    w: list[frozenset] = [empty] * max(program.work_size, 1)
    outputs, lossy = [], []
    for k, ins in enumerate(program):
        if ins.op == "OP_INPUT":
            w[ins.slot] = frozenset({ins.place})
        elif ins.op == "OP_OUTPUT":
            outputs.append(w[ins.operands[0]])
        elif ins.op == "OP_CONST":
            w[ins.slot] = empty
        elif ins.op in REACHING or ins.op == "OP_DIV":
            kept = ins.operands if ins.op in REACHING else ins.operands[:1]
            lossy += [(k, s, w[s]) for s in ins.operands[len(kept):]]
            w[ins.slot] = empty.union(*(w[s] for s in kept))
        else:
            lossy += [(k, s, w[s]) for s in ins.operands]
            w[ins.slot] = empty
    return outputs, lossy


def unreached_inputs(f: ca.Function) -> list[tuple[int, int]]:
    """(input, entry) of every input entry of the straight-line SX function ``f`` whose
    non-finite value does not surely make an output non-finite (module doc, :func:`reach`),
    in input order: the entries a guard of ``f``'s outputs alone would miss."""
    outputs, _ = reach(f)
    reached = frozenset().union(*outputs)
    return [(i, k) for i in range(f.n_in()) for k in range(f.nnz_in(i))
            if (i, k) not in reached]


def guard_terms(f: ca.Function) -> GuardTerms:
    """The fewest terms, chosen greedily, that cover :func:`unreached_inputs` of ``f``: the
    operand of a losing operation (``sign``'s…) whose set holds the most uncovered entries
    (the latest on a tie: the shortest wait for the guard), again until none adds one; then
    each entry still uncovered itself. In the paper's law two ``sign`` operands, each a sum
    over one coordinate of every robot's position, cover the 18 positions."""
    _, lossy = reach(f)
    left = set(unreached_inputs(f))
    taps = []
    while left and lossy:
        k, slot, covered = max(lossy, key=lambda c: (len(c[2] & left), c[0]))
        if not covered & left:
            break
        taps.append((k, slot))
        left -= covered
    return GuardTerms(tuple(taps), tuple(sorted(left)))


def _wrapped(text: str, indent: str) -> str:
    """``text`` broken only between a sum's terms or before ``&&``, lines of at most
    :data:`WIDTH` columns, continuation lines indented by ``indent``."""
    pieces = text.replace(" && ", " + && ").split(" + ")
    lines = [pieces[0]]
    for piece in pieces[1:]:
        joint, piece = (" ", piece) if piece.startswith("&& ") else (" + ", piece)
        # room for the joint, the piece and a trailing " +" should the next line break
        if len(indent) + len(lines[-1]) + len(joint) + len(piece) + 2 > WIDTH:
            lines[-1] += joint.rstrip()
            lines.append(piece)
        else:
            lines[-1] += joint + piece
    return f"\n{indent}".join(lines)


def _zero_sum(terms: list[str]) -> str:
    """Σ term·0 as a balanced sum of the halves."""
    if len(terms) == 1:
        return f"{terms[0]} * 0"
    half = len(terms) // 2
    return f"({_zero_sum(terms[:half])} + {_zero_sum(terms[half:])})"
