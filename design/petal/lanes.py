"""Lanes: one CasADi graph evaluated for several runs at once, each operation on a vector of
runs (SIMD across runs), with the bits of the scalar code of :func:`petal.codegen.emit_body`.

A sweep integrates many runs of the same compiled closed loop that differ only in their
state (the initial state and, on a lifted plant, the plant's constants,
:mod:`petal.lifted_plant`). :func:`emit_lanes_body` prints the graph's instruction list as
statements on ``petal_lane``, a GNU C vector of :data:`LANES` doubles: lane l holds run l.
Every arithmetic operation is the scalar one applied to each lane (IEEE addition,
subtraction, multiplication, division and negation are exact per lane, and contraction is
off in every Petal build), so each lane's results are the bits the scalar code gives for its
run; CasADi's sign, the comparisons, ``fabs`` and ``if_else_zero`` are selects and masks on
the bits, exact too. Operations without such a vector form (libm's: sin, cos, sqrt, pow, …;
fmin, fmax and CasADi's logic) are evaluated lane by lane with the scalar code's own
expression. The vector is one AVX register on a build tuned to a CPU with AVX, two SSE2
registers on the portable build.

Arrays are lane-minor: entry i of lane l is at ``a[i * LANES + l]``; an input listed as shared
is one scalar for all lanes (the time t). This needs GCC's or Clang's vector extension, so
it is used in host builds only (never in a generated folder or firmware).
"""

from __future__ import annotations

import casadi as ca

from .codegen import BINARY_FN, COMPARE, INFIX, OPNAMES, TEMPLATES, UNARY, Printer

#: Runs per lane vector (four doubles: one AVX register; two SSE registers without AVX).
LANES = 4

#: The vector types and their loads and stores (unaligned: the caller's arrays are any doubles).
PRELUDE = f"""typedef double petal_lane __attribute__((vector_size({8 * LANES})));
typedef long long petal_lane_bits __attribute__((vector_size({8 * LANES})));
typedef double petal_lane_u __attribute__((vector_size({8 * LANES}), aligned(8)));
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


def supported(f: ca.Function) -> bool:
    """Whether every instruction of ``f`` has a lane form (all of :func:`emit_body`'s)."""
    names = {OPNAMES[f.instruction_id(k)] for k in range(f.n_instructions())}
    known = {"OP_INPUT", "OP_OUTPUT", "OP_CONST", *INFIX, *UNARY, *BINARY_FN, *COMPARE,
             *TEMPLATES}
    return names <= known and all(f.sparsity_in(i).is_dense() for i in range(f.n_in()))


def emit_lanes_body(f: ca.Function, in_names: list[str], out_names: list[str],
                    shared: frozenset[str] = frozenset(),
                    guard: tuple[int, int, int] | None = None) -> list[str]:
    """The statements evaluating SX function ``f`` (double) on :data:`LANES` runs: inputs and
    outputs are the named lane-minor arrays; ``shared`` inputs are scalars for all lanes.
    ``guard = (limited, finite, count)`` also writes ``bad`` (``petal_lanes_fn``): per lane,
    1 if an entry of output ``limited`` has !(|v| <= ``limit``), then 1 if one of the first
    ``count`` entries of output ``finite`` is not finite."""
    pr = Printer("double")
    zero, one = pr.const(0.0), pr.const(1.0)

    def splat(value: str) -> str:
        return "((petal_lane){" + ", ".join([value] * LANES) + "})"

    consts = {"zero": splat(zero), "one": splat(one), "negzero": splat("-0.0")}
    # one variable per work slot, not an array: a third less compile time for the same code
    lines = (["  petal_lane " + ", ".join(f"w{k}" for k in range(f.sz_w())) + ";"]
             if f.sz_w() else [])
    if guard:
        lines += ["  const petal_lane limit_all = " + splat("limit") + ", finite_all = "
                  + splat("DBL_MAX") + ";", "  petal_lane_bits beyond = {0}, not_finite = {0};"]
    lines += [f"  (void){name};" for name in in_names]
    written = set()
    for k in range(f.n_instructions()):
        op = OPNAMES[f.instruction_id(k)]
        a, o = f.instruction_input(k), f.instruction_output(k)
        out = f"w{o[0]}"
        if op == "OP_INPUT":
            name = in_names[a[0]]
            value = (splat(f"{name}[{a[1]}]") if name in shared
                     else f"PETAL_LANE_LOAD({name} + {a[1] * LANES})")
            lines.append(f"  {out} = {value};")
        elif op == "OP_OUTPUT":
            lines.append(f"  PETAL_LANE_STORE({out_names[o[0]]} + {o[1] * LANES}, w{a[0]});")
            written.add((o[0], o[1]))
            if guard and o[0] == guard[0]:
                lines.append(f"  beyond |= ~({_abs(f'w{a[0]}', consts)} <= limit_all);")
            if guard and o[0] == guard[1] and o[1] < guard[2]:
                lines.append(f"  not_finite |= ~({_abs(f'w{a[0]}', consts)} <= finite_all);")
        elif op == "OP_CONST":
            lines.append(f"  {out} = {splat(pr.const(f.instruction_constant(k)))};")
        elif op in INFIX:
            lines.append(f"  {out} = w{a[0]} {INFIX[op]} w{a[1]};")
        elif op in COMPARE:
            lines.append(f"  {out} = PETAL_LANE_REAL((w{a[0]} {COMPARE[op]} w{a[1]}) & "
                         f"PETAL_LANE_BITS({consts['one']}));")
        elif op in _VECTOR:
            operands = {"a": f"w{a[0]}", "b": f"w{a[1]}" if len(a) > 1 else ""}
            lines.append(f"  {out} = " + _VECTOR[op].format(**operands, **consts) + ";")
        else:
            lines += _lane_by_lane(op, a, o, pr, zero, one)
    for i in range(f.n_out()):
        for nz in range(f.nnz_out(i)):
            if (i, nz) not in written:
                lines.append(f"  PETAL_LANE_STORE({out_names[i]} + {nz * LANES}, "
                             f"{consts['zero']});")
    if guard:
        lines += [f"  PETAL_LANE_STORE(bad, PETAL_LANE_REAL(beyond & PETAL_LANE_BITS("
                  f"{consts['one']})));",
                  f"  PETAL_LANE_STORE(bad + {LANES}, PETAL_LANE_REAL(not_finite & "
                  f"PETAL_LANE_BITS({consts['one']})));"]
    return lines


def _abs(value: str, consts: dict[str, str]) -> str:
    return _VECTOR["OP_FABS"].format(a=value, **consts)


def _lane_by_lane(op: str, a: list[int], o: list[int], pr: Printer, zero: str, one: str
                  ) -> list[str]:
    """An operation without an exact vector form, as the scalar code's expression per lane."""
    lines = []
    for lane in range(LANES):
        x, y = f"w{a[0]}[{lane}]", f"w{a[1]}[{lane}]" if len(a) > 1 else ""
        if op in UNARY:
            value = f"{pr.fn(UNARY[op])}({x})"
        elif op in BINARY_FN:
            value = f"{pr.fn(BINARY_FN[op])}({x}, {y})"
        elif op in TEMPLATES:
            value = TEMPLATES[op].format(a=x, b=y, one=one, zero=zero)
        else:
            raise NotImplementedError(f"lanes: CasADi operation {op} is not supported")
        lines.append(f"  w{o[0]}[{lane}] = {value};")
    return lines


def lanes_source(prefix: str, functions: dict[str, ca.Function], torques: int,
                 header: str) -> str:
    """C of ``<prefix>_<name>_lanes`` (``petal_lanes_fn``) for each ``name: f`` of
    ``functions``: f(t, x) -> (Y, out, xdot) on lane-minor arrays with t shared, guarded on Y
    and on out's first ``torques`` entries; ``header`` declares ``petal_real``."""
    lines = ["/* Lane-parallel evaluations of a sweep's measuring loop (written by petal;",
             " * petal.lanes): lane l of every array is run l. */", "#include <float.h>",
             "#include <math.h>", f'#include "{header}"', "",
             f"#if PETAL_LANES != {LANES}", '#error "petal.native.abi.LANES is not PETAL_LANES"',
             "#endif", PRELUDE]
    for name, f in functions.items():
        lines += [f"void {prefix}_{name}_lanes(petal_real t, petal_real limit, "
                  "const petal_real x[],",
                  "    petal_real Y[], petal_real out[], petal_real xdot[], petal_real bad[]) {",
                  "  const petal_real t_in[1] = {t};"]
        lines += emit_lanes_body(f, ["t_in", "x"], ["Y", "out", "xdot"], frozenset({"t_in"}),
                                 guard=(0, 1, torques))
        lines += ["}", ""]
    return "\n".join(lines)
