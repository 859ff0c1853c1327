"""Lanes: one CasADi graph evaluated for several runs at once, each operation on a vector of
runs (SIMD across runs), with the bits of the scalar code of :class:`.c_printer.CPrinter`.

A sweep integrates many runs of the same compiled closed loop that differ only in their
state (the initial state and, on a lifted plant, the plant's constants,
:mod:`.lifted_plant`). :meth:`LanePrinter.body` prints the graph's instruction list as
statements on ``petal_lane``, a GNU C vector of :attr:`.options.LaneOptions.lanes` doubles:
lane l holds run l. Every arithmetic operation is the scalar one applied to each lane (IEEE
addition, subtraction, multiplication, division and negation are exact per lane, and contraction is
off in every Petal build), so each lane's results are the bits the scalar code gives for its
run; CasADi's sign, the comparisons, ``fabs`` and ``if_else_zero`` are selects and masks on
the bits, exact too. Operations without such a vector form (libm's: sin, cos, sqrt, pow, …;
fmin, fmax and CasADi's logic) are evaluated lane by lane with the scalar code's own
expression. The vector is one AVX register on a build tuned to a CPU with AVX, two SSE2
registers on the portable build.

Arrays are lane-minor: entry i of lane l is at ``a[i * lanes + l]``; an input listed as shared
is one scalar for all lanes (the time t). This needs GCC's or Clang's vector extension, so
it is used in host builds only (never in a generated folder or firmware).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .c_printer import BINARY_FN, COMPARE, INFIX, KNOWN, TEMPLATES, UNARY, CPrinter
from .instructions import Program
from .options import LaneOptions

#: The vector types and their loads and stores (unaligned: the caller's arrays are any
#: doubles), for vectors of ``size`` bytes.
PRELUDE = """typedef double petal_lane __attribute__((vector_size({size})));
typedef long long petal_lane_bits __attribute__((vector_size({size})));
typedef double petal_lane_u __attribute__((vector_size({size}), aligned(8)));
#define PETAL_LANE_LOAD(p) (*(const petal_lane_u *)(p))
#define PETAL_LANE_STORE(p, v) (*(petal_lane_u *)(p) = (v))
#define PETAL_LANE_BITS(v) ((petal_lane_bits)(v))
#define PETAL_LANE_REAL(b) ((petal_lane)(b))
"""

# operations that are one vector expression, from the operands' names
_VECTOR = {
    "OP_NEG": "-{a}", "OP_SQ": "{a} * {a}", "OP_TWICE": "{a} + {a}", "OP_INV": "{one} / {a}",
    "OP_ASSIGN": "{a}",
    "OP_FABS": "PETAL_LANE_REAL(PETAL_LANE_BITS({a}) & ~PETAL_LANE_BITS({negzero}))",
    # sgn: -1 where a < 0, 1 where a > 0, else a itself (0, -0 and NaN pass through)
    "OP_SIGN": ("PETAL_LANE_REAL((({a} < {zero}) & PETAL_LANE_BITS(-{one})) | "
                "(({a} > {zero}) & PETAL_LANE_BITS({one})) | "
                "(~(({a} < {zero}) | ({a} > {zero})) & PETAL_LANE_BITS({a})))"),
    "OP_IF_ELSE_ZERO": "PETAL_LANE_REAL(({a} != {zero}) & PETAL_LANE_BITS({b}))",
}


@dataclass(frozen=True)
class LanePrinter:
    """The vector C of :class:`.options.LaneOptions` (always double: lane l of every array is
    run l, the module docstring)."""

    options: LaneOptions = LaneOptions()

    @property
    def lanes(self) -> int:
        return self.options.lanes

    def supported(self, f: ca.Function) -> bool:
        """Whether every instruction of ``f`` has a lane form (all of the scalar printer's)."""
        program = Program(f)
        return program.operations() <= KNOWN and program.dense_inputs()

    def _splat(self, value: str) -> str:
        return "((petal_lane){" + ", ".join([value] * self.lanes) + "})"

    def body(self, f: ca.Function, in_names: list[str], out_names: list[str],
             shared: frozenset[str] = frozenset(),
             guard: tuple[int, int, int] | None = None) -> list[str]:
        """The statements evaluating SX function ``f`` (double) on :attr:`lanes` runs: inputs
        and outputs are the named lane-minor arrays; ``shared`` inputs are scalars for all
        lanes. ``guard = (limited, finite, count)`` also writes ``bad`` (``petal_lanes_fn``):
        per lane, 1 if an entry of output ``limited`` has !(|v| <= ``limit``), then 1 if one of
        the first ``count`` entries of output ``finite`` is not finite."""
        program, lanes, splat = Program(f), self.lanes, self._splat
        scalar = CPrinter("double")
        zero, one = scalar.const(0.0), scalar.const(1.0)
        consts = {"zero": splat(zero), "one": splat(one), "negzero": splat("-0.0")}
        # one variable per work slot, not an array: a third less compile time for the same code
        lines = (["  petal_lane " + ", ".join(f"w{k}" for k in range(program.work_size)) + ";"]
                 if program.work_size else [])
        if guard:
            lines += ["  const petal_lane limit_all = " + splat("limit") + ", finite_all = "
                      + splat("DBL_MAX") + ";",
                      "  petal_lane_bits beyond = {0}, not_finite = {0};"]
        lines += [f"  (void){name};" for name in in_names]
        for ins in program:
            op, a, out = ins.op, ins.operands, f"w{ins.slot}"
            if op == "OP_INPUT":
                name, entry = in_names[ins.place[0]], ins.place[1]
                value = (splat(f"{name}[{entry}]") if name in shared
                         else f"PETAL_LANE_LOAD({name} + {entry * lanes})")
                lines.append(f"  {out} = {value};")
            elif op == "OP_OUTPUT":
                target, nz = ins.place
                lines.append(f"  PETAL_LANE_STORE({out_names[target]} + {nz * lanes}, "
                             f"w{a[0]});")
                if guard and target == guard[0]:
                    lines.append(f"  beyond |= ~({_abs(f'w{a[0]}', consts)} <= limit_all);")
                if guard and target == guard[1] and nz < guard[2]:
                    lines.append(f"  not_finite |= ~({_abs(f'w{a[0]}', consts)} <= "
                                 "finite_all);")
            elif op == "OP_CONST":
                lines.append(f"  {out} = {splat(scalar.const(ins.value))};")
            elif op in INFIX:
                lines.append(f"  {out} = w{a[0]} {INFIX[op]} w{a[1]};")
            elif op in COMPARE:
                lines.append(f"  {out} = PETAL_LANE_REAL((w{a[0]} {COMPARE[op]} w{a[1]}) & "
                             f"PETAL_LANE_BITS({consts['one']}));")
            elif op in _VECTOR:
                operands = {"a": f"w{a[0]}", "b": f"w{a[1]}" if len(a) > 1 else ""}
                lines.append(f"  {out} = " + _VECTOR[op].format(**operands, **consts) + ";")
            else:
                lines += self._lane_by_lane(op, a, ins.slot, scalar, zero, one)
        for i, nz in program.unwritten():
            lines.append(f"  PETAL_LANE_STORE({out_names[i]} + {nz * lanes}, "
                         f"{consts['zero']});")
        if guard:
            lines += [f"  PETAL_LANE_STORE(bad, PETAL_LANE_REAL(beyond & PETAL_LANE_BITS("
                      f"{consts['one']})));",
                      f"  PETAL_LANE_STORE(bad + {lanes}, PETAL_LANE_REAL(not_finite & "
                      f"PETAL_LANE_BITS({consts['one']})));"]
        return lines

    def _lane_by_lane(self, op: str, a: tuple[int, ...], slot: int, scalar: CPrinter,
                      zero: str, one: str) -> list[str]:
        """An operation without an exact vector form, as the scalar code's expression per
        lane."""
        lines = []
        for lane in range(self.lanes):
            x, y = f"w{a[0]}[{lane}]", f"w{a[1]}[{lane}]" if len(a) > 1 else ""
            if op in UNARY:
                value = f"{scalar.fn(UNARY[op])}({x})"
            elif op in BINARY_FN:
                value = f"{scalar.fn(BINARY_FN[op])}({x}, {y})"
            elif op in TEMPLATES:
                value = TEMPLATES[op].format(a=x, b=y, one=one, zero=zero)
            else:
                raise NotImplementedError(f"lanes: CasADi operation {op} is not supported")
            lines.append(f"  w{slot}[{lane}] = {value};")
        return lines

    def prelude(self) -> str:
        """The vector types and their loads and stores."""
        return PRELUDE.format(size=8 * self.lanes)

    def source(self, prefix: str, functions: dict[str, ca.Function], torques: int,
               header: str) -> str:
        """C of ``<prefix>_<name>_lanes`` (``petal_lanes_fn``) for each ``name: f`` of
        ``functions``: f(t, x) -> (Y, out, xdot) on lane-minor arrays with t shared, guarded on
        Y and on out's first ``torques`` entries; ``header`` declares ``petal_real``."""
        lines = ["/* Lane-parallel evaluations of a sweep's measuring loop (written by petal;",
                 " * petal.codegen.lanes): lane l of every array is run l. */",
                 "#include <float.h>", "#include <math.h>", f'#include "{header}"', "",
                 f"#if PETAL_LANES != {self.lanes}",
                 '#error "petal.native.abi.LANES is not PETAL_LANES"', "#endif",
                 self.prelude()]
        for name, f in functions.items():
            lines += [f"void {prefix}_{name}_lanes(petal_real t, petal_real limit, "
                      "const petal_real x[],",
                      "    petal_real Y[], petal_real out[], petal_real xdot[], "
                      "petal_real bad[]) {", "  const petal_real t_in[1] = {t};"]
            lines += self.body(f, ["t_in", "x"], ["Y", "out", "xdot"], frozenset({"t_in"}),
                               guard=(0, 1, torques))
            lines += ["}", ""]
        return "\n".join(lines)


def _abs(value: str, consts: dict[str, str]) -> str:
    return _VECTOR["OP_FABS"].format(a=value, **consts)
