"""The scalar C printer: one C statement per CasADi instruction, and the literals and math
names of one precision.

Each SX function is printed from its instruction list (:class:`.instructions.Program`), in
CasADi's order and on CasADi's work-vector slots (the controller's libm calls of its inputs
alone may run first: :meth:`CPrinter.early_calls`), so the compiled double build performs the
same IEEE operations as CasADi's virtual machine (and gives the same bits, compiled without
``-ffast-math`` and with ``-ffp-contract=off``). Owning the printer gives what CasADi's own
``casadi_real=float`` mode does not: float constants (``1.5f``), float math (``sinf``…), no
silent promotion, and the names and layout of Petal's ABI. :meth:`CPrinter.function` is the
one place a C function is built around such a body (the controller, the plant model, the fused
stage, the probe, the signals, the potential's law, the filter's nominal and torque map, the
firmware's surface); :mod:`.lanes` prints the same statements on vectors of runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import DesignError
from .instructions import Program

# The scalar C of each CasADi operation (here, and per lane in .lanes)
UNARY = {"OP_SIN": "sin", "OP_COS": "cos", "OP_TAN": "tan", "OP_EXP": "exp", "OP_LOG": "log",
         "OP_SQRT": "sqrt", "OP_FABS": "fabs", "OP_TANH": "tanh"}
BINARY_FN = {"OP_FMIN": "fmin", "OP_FMAX": "fmax", "OP_POW": "pow", "OP_CONSTPOW": "pow"}
INFIX = {"OP_ADD": "+", "OP_SUB": "-", "OP_MUL": "*", "OP_DIV": "/"}
# Comparisons and logic (AD of fmin/fmax emits them): CasADi's value is 1 or 0.
COMPARE = {"OP_LT": "<", "OP_LE": "<=", "OP_EQ": "==", "OP_NE": "!="}
# Operations printed from a template ({a}, {b} the operands, {one}, {zero} the constants).
# OP_SIGN is CasADi's sign: sgn(0) = 0, and NaN passes through.
TEMPLATES = {
    "OP_NOT": "{a} == {zero} ? {one} : {zero}",
    "OP_AND": "({a} != {zero} && {b} != {zero}) ? {one} : {zero}",
    "OP_OR": "({a} != {zero} || {b} != {zero}) ? {one} : {zero}",
    "OP_IF_ELSE_ZERO": "{a} != {zero} ? {b} : {zero}",
    "OP_NEG": "-{a}",
    "OP_SQ": "{a} * {a}",
    "OP_TWICE": "{a} + {a}",
    "OP_INV": "{one} / {a}",
    "OP_ASSIGN": "{a}",
    "OP_SIGN": "{a} < {zero} ? -{one} : ({a} > {zero} ? {one} : {a})",
}
#: Every operation the printers know (the lanes print the same ones).
KNOWN = frozenset({*INFIX, *UNARY, *BINARY_FN, *COMPARE, *TEMPLATES})
#: The operations that are calls into libm, which :meth:`CPrinter.body` can run early.
CALLS = frozenset({"OP_SIN", "OP_COS", "OP_TAN", "OP_EXP", "OP_LOG", "OP_TANH"})
#: How many distinct calls ahead of CasADi's order an early call runs: one angle's sine and
#: cosine (:meth:`CPrinter.early_calls`).
LEAD = 2


def literal(value: float, precision: str) -> str:
    """``value`` as a C constant of ``precision``: the double nearest it in double; in float
    the float nearest it, written as the double of that float and suffixed ``f`` (exact: the
    compiler reads back the same float). A non-finite value is a :class:`DesignError`."""
    text = repr(float(np.float32(value))) if precision == "float" else repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise DesignError(f"codegen: non-finite constant {text} in the generated C")
    if "." not in text and "e" not in text:
        text += ".0"
    return text + ("f" if precision == "float" else "")


def short_literal(value: float, precision: str) -> str:
    """``value`` as a C constant of ``precision`` in its shortest round-trip form (``0.001f``:
    the float nearest 0.001; ``0.001`` in double), for the macros a person reads."""
    text = str(np.float32(value)) if precision == "float" else repr(float(value))
    if "." not in text and "e" not in text and "inf" not in text:
        text += ".0"
    return text + ("f" if precision == "float" else "")


@dataclass(frozen=True)
class CPrinter:
    """The scalar C of one ``precision`` (``"double"`` or ``"float"``: every constant and
    libm call of that type, ``"f"`` suffixes in float)."""

    precision: str = "double"

    @property
    def suffix(self) -> str:
        return "f" if self.precision == "float" else ""

    def const(self, value: float) -> str:
        """A constant (:func:`literal`)."""
        return literal(value, self.precision)

    def fn(self, name: str) -> str:
        """The libm function ``name`` of this precision (``sinf`` in float)."""
        return name + self.suffix

    def body(self, f: ca.Function, real: str, in_names: Sequence[str],
             out_names: Sequence[str], taps: Mapping[int, tuple[str, int]] | None = None,
             calls_first: bool = False) -> list[str]:
        """The statements evaluating SX function ``f`` with its work vector of ``real``:
        input ``i`` is the array ``in_names[i]``, output ``j`` the array ``out_names[j]``;
        ``taps`` maps an instruction's index to (C lvalue, slot): that slot's value is copied
        there just before the instruction (a guard's term, :mod:`.finite_guard`).
        ``calls_first``: the libm calls of the inputs and constants alone run early
        (:meth:`early_calls`)."""
        program = Program(f)
        if not program.dense_inputs():
            raise ValueError(f"{f.name()}: an input is not dense")
        before, early = self.early_calls(program, in_names) if calls_first else ({}, {})
        size = sum(len(statements) for statements in before.values())
        lines = [f"  {real} w[{max(program.work_size, 1)}];",
                 *([f"  {real} early[{size}];"] if size else []), "  (void)w;"]
        lines += [f"  (void){name};" for name in in_names]
        zero, one = self.const(0.0), self.const(1.0)
        taps = taps or {}
        for k, ins in enumerate(program):
            lines += before.get(k, [])
            if k in taps:
                lines.append(f"  {taps[k][0]} = w[{taps[k][1]}];")
            op, a, o = ins.op, ins.operands, ins.slot
            if k in early:
                lines.append(f"  w[{o}] = {early[k]};")
            elif op == "OP_INPUT":
                lines.append(f"  w[{o}] = {in_names[ins.place[0]]}[{ins.place[1]}];")
            elif op == "OP_OUTPUT":
                lines.append(f"  {out_names[ins.place[0]]}[{ins.place[1]}] = w[{a[0]}];")
            elif op == "OP_CONST":
                lines.append(f"  w[{o}] = {self.const(ins.value)};")
            elif op in INFIX:
                lines.append(f"  w[{o}] = w[{a[0]}] {INFIX[op]} w[{a[1]}];")
            elif op in UNARY:
                lines.append(f"  w[{o}] = {self.fn(UNARY[op])}(w[{a[0]}]);")
            elif op in BINARY_FN:
                lines.append(f"  w[{o}] = {self.fn(BINARY_FN[op])}(w[{a[0]}], w[{a[1]}]);")
            elif op in COMPARE:
                lines.append(f"  w[{o}] = w[{a[0]}] {COMPARE[op]} w[{a[1]}] ? {one} : {zero};")
            elif op in TEMPLATES:
                operands = {"a": f"w[{a[0]}]", "b": f"w[{a[1]}]" if len(a) > 1 else ""}
                lines.append(f"  w[{o}] = " + TEMPLATES[op].format(**operands, one=one,
                                                                   zero=zero) + ";")
            else:
                raise NotImplementedError(f"codegen: CasADi operation {op} is not supported")
        for i, nz in program.unwritten():
            lines.append(f"  {out_names[i]}[{nz}] = {zero};")
        return lines

    def early_calls(self, program: Program, in_names: Sequence[str]
                    ) -> tuple[dict[int, list[str]], dict[int, str]]:
        """The libm calls (:data:`CALLS`) of ``program`` whose operand is an input, a constant
        or ``+ − × /`` of such (``sin θ_i``, ``cos 0.1 t``), each distinct one computed once
        into ``early[]`` with the arithmetic it needs, :data:`LEAD` distinct calls ahead of
        where CasADi's order first needs it (the first ones at the start). Fewer values of the
        law are then live across a call (x86-64 keeps no floating register across one: each
        such value is stored and reloaded around it), and each call's latency overlaps the
        arithmetic of the one before; all calls at the start left that arithmetic beyond the
        processor's reach during the calls, slower on an idle core. Each is the same
        operation on the same operands as in CasADi's order, so the results are the same
        bits. Returns the statements to print before each instruction index (0: the start),
        and by instruction index the ``early[]`` entry a call's value is."""
        node: dict[int, tuple | None] = {}   # work slot -> the value as a tree over inputs
        entry: dict[tuple, str] = {}          # a tree's early[] entry
        statements: list[str] = []

        def operand(tree: tuple) -> str:   # an input, a constant, or an early[] entry
            if tree[0] in ("input", "const"):
                return tree[1]
            if tree not in entry:
                if tree[0] in INFIX:
                    text = f"{operand(tree[1])} {INFIX[tree[0]]} {operand(tree[2])}"
                else:
                    text = f"{self.fn(UNARY[tree[0]])}({operand(tree[1])})"
                entry[tree] = f"early[{len(entry)}]"
                statements.append(f"  {entry[tree]} = {text};")
            return entry[tree]

        early, firsts, groups = {}, [], []   # firsts: where each distinct call is first needed
        for k, ins in enumerate(program):
            trees = [node.get(s) for s in ins.operands]
            if ins.op == "OP_INPUT":
                node[ins.slot] = ("input", f"{in_names[ins.place[0]]}[{ins.place[1]}]")
            elif ins.op == "OP_CONST":
                node[ins.slot] = ("const", self.const(ins.value))
            elif ins.op in INFIX and None not in trees:
                node[ins.slot] = (ins.op, *trees)
            elif ins.op in CALLS and None not in trees:
                node[ins.slot] = (ins.op, *trees)
                done = len(statements)
                early[k] = operand(node[ins.slot])
                if len(statements) > done:   # a new distinct call (and its arithmetic)
                    firsts.append(k)
                    groups.append(statements[done:])
            elif ins.op != "OP_OUTPUT":
                node[ins.slot] = None
        before: dict[int, list[str]] = {}
        for n, group in enumerate(groups):
            before.setdefault(firsts[n - LEAD] if n >= LEAD else 0, []).extend(group)
        return before, early

    def function(self, signature: Sequence[str], f: ca.Function, real: str,
                 in_names: Sequence[str], out_names: Sequence[str],
                 before: Sequence[str] = (), after: Sequence[str] = ()) -> list[str]:
        """A C function around :meth:`body`: the ``signature`` lines (ending in ``{``), the
        ``before`` statements, the body, the ``after`` statements, the closing brace and an
        empty line."""
        return [*signature, *before, *self.body(f, real, in_names, out_names), *after, "}", ""]
