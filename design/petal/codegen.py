"""C99 code generation from CasADi functions, by an emitter of Petal's own.

Each CasADi SX function is emitted from its instruction list (``Function.instruction_*``): one
C statement per instruction, in CasADi's order and on CasADi's work-vector slots, so the
compiled double build performs the same IEEE operations as CasADi's virtual machine (and gives
the same bits, compiled without ``-ffast-math`` and with ``-ffp-contract=off``). Owning the
printer gives what CasADi's own ``casadi_real=float`` mode does not: float constants (``1.5f``),
float math (``sinf``…), no silent promotion, and names and layout of Petal's ABI.

Generated files (``<prefix>.h``, ``<prefix>.c``, ``<prefix>_model.c``) are deterministic (no
dates: the banner names the Petal version and the design's hash), heap-free and reentrant
(work vectors live on the caller's stack; the only statics are ``const`` descriptors).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ._escape import c_comment, check_c_prefix, default_c_prefix
from ._io import atomic_write_bytes
from ._version import __version__
from .c_contract import call_contract
from .c_contract import header_lines as contract_lines
from .c_folder import CodeInfo, folder_files
from .design import Design
from .errors import DesignError
from .model.plant import Plant, build_plant

PRECISIONS = ("double", "float")
ERR_NONFINITE = 1          # an input is NaN or infinite (as PETAL_ERR_NONFINITE)
ERR_NONFINITE_OUTPUT = 3   # finite inputs gave a NaN/inf torque (as PETAL_ERR_NONFINITE_OUTPUT)


@dataclass(frozen=True)
class CodegenOptions:
    """Options of one C output.

    precision: ``"double"`` or ``"float"`` (the type of every real, constant and math call);
    prefix: the C identifier prefix of every symbol (default: the design name with
    non-identifier characters turned into ``_``, see :func:`petal._io.default_c_prefix`). An
    explicit prefix must be a valid, non-reserved C identifier that does not collide with the
    runtime's ``petal_*`` symbols (:func:`petal._io.check_c_prefix`).
    """

    precision: str = "double"
    prefix: str | None = None

    def resolved_prefix(self, design: Design) -> str:
        if self.prefix is None:
            return default_c_prefix(design.name)
        return check_c_prefix(self.prefix, "--prefix")


# The scalar C of each CasADi operation (emit_body here, and petal.lanes per lane).
UNARY = {"OP_SIN": "sin", "OP_COS": "cos", "OP_TAN": "tan", "OP_EXP": "exp", "OP_LOG": "log",
         "OP_SQRT": "sqrt", "OP_FABS": "fabs", "OP_TANH": "tanh"}
BINARY_FN = {"OP_FMIN": "fmin", "OP_FMAX": "fmax", "OP_POW": "pow", "OP_CONSTPOW": "pow"}
INFIX = {"OP_ADD": "+", "OP_SUB": "-", "OP_MUL": "*", "OP_DIV": "/"}
# Comparisons and logic (AD of fmin/fmax emits them): CasADi's value is 1 or 0.
COMPARE = {"OP_LT": "<", "OP_LE": "<=", "OP_EQ": "==", "OP_NE": "!="}
OPNAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


class Printer:
    """C literals and libm names of one precision (``"f"`` suffixes for float)."""

    def __init__(self, precision: str):
        self.float = precision == "float"
        self.suffix = "f" if self.float else ""

    def const(self, value: float) -> str:
        if self.float:
            text = repr(float(np.float32(value)))
        else:
            text = repr(float(value))
        if text in ("inf", "-inf", "nan"):
            raise DesignError(f"codegen: non-finite constant {text} in the controller")
        if "." not in text and "e" not in text:
            text += ".0"
        return text + self.suffix

    def fn(self, name: str) -> str:
        return name + self.suffix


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


def emit_body(f: ca.Function, precision: str, real: str,
              in_names: list[str], out_names: list[str]) -> list[str]:
    """The statements evaluating SX function ``f``: inputs/outputs are the named arrays."""
    pr = Printer(precision)
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense():
            raise ValueError(f"{f.name()}: input {i} is not dense")
    lines = [f"  {real} w[{max(f.sz_w(), 1)}];", "  (void)w;"]
    lines += [f"  (void){name};" for name in in_names]
    zero, one = pr.const(0.0), pr.const(1.0)
    written = set()
    for k in range(f.n_instructions()):
        op = OPNAMES[f.instruction_id(k)]
        a, o = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_INPUT":
            lines.append(f"  w[{o[0]}] = {in_names[a[0]]}[{a[1]}];")
        elif op == "OP_OUTPUT":
            lines.append(f"  {out_names[o[0]]}[{o[1]}] = w[{a[0]}];")
            written.add((o[0], o[1]))
        elif op == "OP_CONST":
            lines.append(f"  w[{o[0]}] = {pr.const(f.instruction_constant(k))};")
        elif op in INFIX:
            lines.append(f"  w[{o[0]}] = w[{a[0]}] {INFIX[op]} w[{a[1]}];")
        elif op in UNARY:
            lines.append(f"  w[{o[0]}] = {pr.fn(UNARY[op])}(w[{a[0]}]);")
        elif op in BINARY_FN:
            lines.append(f"  w[{o[0]}] = {pr.fn(BINARY_FN[op])}(w[{a[0]}], w[{a[1]}]);")
        elif op in COMPARE:
            lines.append(f"  w[{o[0]}] = w[{a[0]}] {COMPARE[op]} w[{a[1]}] ? {one} : {zero};")
        elif op in TEMPLATES:
            operands = {"a": f"w[{a[0]}]", "b": f"w[{a[1]}]" if len(a) > 1 else ""}
            lines.append(f"  w[{o[0]}] = "
                         + TEMPLATES[op].format(**operands, one=one, zero=zero) + ";")
        else:
            raise NotImplementedError(f"codegen: CasADi operation {op} is not supported")
    for i in range(f.n_out()):
        for nz in range(f.nnz_out(i)):
            if (i, nz) not in written:
                lines.append(f"  {out_names[i]}[{nz}] = {zero};")
    return lines


@dataclass(frozen=True)
class GeneratedCode:
    """The text of the generated files, by file name, and what the folder around them says
    (``info``; see :mod:`petal.c_folder`)."""

    prefix: str
    files: dict[str, str]
    info: CodeInfo | None = None

    def folder(self) -> dict[str, bytes]:
        """Every file of the standalone folder (generated C, runtime copies, petal_config.h,
        CMakeLists.txt, README.md), by name; just the generated C without ``info``."""
        if self.info is None:
            return {name: text.encode() for name, text in self.files.items()}
        return folder_files(self.prefix, self.files, self.info)

    def write(self, folder: str | Path) -> list[Path]:
        """Write the folder's files (each written whole, then renamed into place)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        return [atomic_write_bytes(folder / name, data) for name, data in self.folder().items()]


def generate(design: Design, options: CodegenOptions = CodegenOptions(),
             plant: Plant | None = None) -> GeneratedCode:
    """Emit the controller and the plant model of ``design`` as C99 (see the module doc)."""
    if options.precision not in PRECISIONS:
        raise DesignError(f"precision: {options.precision!r} is not double or float")
    prefix = options.resolved_prefix(design)
    P = prefix.upper()
    real = f"{prefix}_real"
    plant = plant or build_plant(design.robots, design.simulation.state, design.torque_limits)
    n = design.n_robots
    contract = call_contract(design, prefix, options.precision)
    # The design's name is text from a file: c_comment() makes it inert inside the comment.
    banner = (f"/* Generated by Petal {__version__} from design '{c_comment(design.name)}' "
              f"(design sha256 {design.fingerprint()[:16]}), {options.precision} precision.\n"
              " * Do not edit: regenerate with `petal generate`. */\n")
    header = [banner, f"#ifndef {P}_H", f"#define {P}_H", "",
              f"typedef {options.precision} {real};", "",
              f"#define {P}_N_ROBOTS {n}",
              f"#define {P}_N_STATES {plant.n_states}   /* integrated plant state, "
              f"'{plant.state}' */",
              f"#define {P}_OK 0",
              f"#define {P}_ERR_NONFINITE {ERR_NONFINITE}   /* an input is NaN or infinite; "
              "outputs untouched */",
              f"#define {P}_ERR_NONFINITE_OUTPUT {ERR_NONFINITE_OUTPUT}   /* finite inputs gave "
              "a NaN or infinite torque; outputs untouched */", "",
              *contract_lines(contract),
              "/* Controller (docs/concepts.md): U = B^-1 Phi_M^-1 F, per robot [tau_r, tau_l].",
              f" * Sizes: X, Xdot {P}_X_LEN; theta, thetadot {P}_THETA_LEN; U {P}_U_LEN.",
              " * Reentrant, heap-free; returns OK, ERR_NONFINITE or ERR_NONFINITE_OUTPUT",
              " * (U is written only with OK). */",
              f"int {prefix}_control({real} t, const {real} X[], const {real} Xdot[],",
              f"    const {real} theta[], const {real} thetadot[], {real} U[]);", "",
              "/* Plant model, eq. (1): outputs p, pdot, theta, thetadot of the state x. */",
              f"void {prefix}_plant_output(const {real} x[], {real} X[], {real} Xdot[],",
              f"    {real} theta[], {real} thetadot[]);",
              "/* Plant model, eq. (1): xdot = f(x, U). */",
              f"void {prefix}_plant_rhs(const {real} x[], const {real} U[], {real} xdot[]);",
              "", f"#endif /* {P}_H */", ""]
    # 1 when every one of v[0..n-1] is finite: the guards of _control (and _safety_filter)
    c = [banner, "#include <math.h>", f'#include "{prefix}.h"', "",
         f"static int {prefix}_finite(const {real} v[], int n) {{", "  int i;",
         "  for (i = 0; i < n; ++i) {", "    if (!isfinite(v[i])) return 0;", "  }",
         "  return 1;", "}", ""]
    params = ["t_in", "X", "Xdot", "theta", "thetadot"]
    if design.safety.active:   # filter ∘ nominal, the filter from its own C (docs/safety.md)
        from .safety.c_loop import control_eval_lines, header_lines

        header[-3:-3] = header_lines(prefix, real)
        c += control_eval_lines(design, options.precision, real, prefix, emit_body)
    elif design.potential is not None and design.potential.cutoff is not None:
        # the potential by the grid pair loop within r_c, O(n·k) (petal.potential_c)
        from .potential_c import control_eval_lines as pair_loop_lines

        c += pair_loop_lines(design, options.precision, real, prefix, emit_body)
    else:
        c += [f"static int {prefix}_control_eval({real} t, const {real} X[], "
              f"const {real} Xdot[],",
              f"    const {real} theta[], const {real} thetadot[], {real} U[]) {{",
              f"  const {real} t_in[1] = {{t}};"]
        c += emit_body(design.controller, options.precision, real, params, ["U"])
        c += ["  return 0;"]
    # A motor driver must never get a non-finite torque with OK: the law is evaluated into a
    # local buffer and U is written only when every component is finite (and the safety
    # filter, if any, evaluated every barrier row: _control_eval returns non-zero if not).
    c += ["}", "",
          f"int {prefix}_control({real} t, const {real} X[], const {real} Xdot[],",
          f"    const {real} theta[], const {real} thetadot[], {real} U[]) {{",
          f"  {real} U_new[{2 * n}];", "  int i;",
          f"  if (!isfinite(t) || !{prefix}_finite(X, {2 * n}) || "
          f"!{prefix}_finite(Xdot, {2 * n}) ||",
          f"      !{prefix}_finite(theta, {n}) || !{prefix}_finite(thetadot, {n})) {{",
          f"    return {P}_ERR_NONFINITE;", "  }",
          f"  if ({prefix}_control_eval(t, X, Xdot, theta, thetadot, U_new) != 0 ||",
          f"      !{prefix}_finite(U_new, {2 * n})) {{",
          f"    return {P}_ERR_NONFINITE_OUTPUT;", "  }",
          f"  for (i = 0; i < {2 * n}; ++i) U[i] = U_new[i];",
          f"  return {P}_OK;", "}", ""]
    c += [f"void {prefix}_plant_output(const {real} x[], {real} X[], {real} Xdot[],",
          f"    {real} theta[], {real} thetadot[]) {{"]
    c += emit_body(plant.output, options.precision, real, ["x"],
                   ["X", "Xdot", "theta", "thetadot"])
    c += ["}", "", f"void {prefix}_plant_rhs(const {real} x[], const {real} U[], "
          f"{real} xdot[]) {{"]
    c += emit_body(plant.rhs, options.precision, real, ["x", "U"], ["xdot"])
    c += ["}", ""]
    model = [banner, '#include "petal.h"', f'#include "{prefix}.h"', "",
             "/* The runtime is built with the same real type as the generated code. */",
             f"typedef char {prefix}_real_matches_petal_real"
             f"[(sizeof({real}) == sizeof(petal_real)) ? 1 : -1];", "",
             f"const petal_model {prefix}_model = {{",
             f"  {P}_N_ROBOTS, {P}_N_STATES, {prefix}_control, {prefix}_plant_output,",
             f"  {prefix}_plant_rhs, 0   /* stage: host builds link one (petal.stage) */",
             "};", ""]
    # One translation unit sees one petal.h (its include guard): this folder's, through the
    # quoted include next to this header. A file that includes the model headers of two folders
    # of different precision stops here; one file per folder steps each with its own runtime.
    model_h = [banner, f"#ifndef {P}_MODEL_H", f"#define {P}_MODEL_H", '#include "petal.h"',
               f'#include "{prefix}.h"', "",
               "/* petal.h must be this folder's: include the model headers of folders of "
               "different", " * precision from different files. */",
               f"typedef char {prefix}_model_needs_its_own_petal_h"
               f"[(sizeof({real}) == sizeof(petal_real)) ? 1 : -1];", "",
               f"extern const petal_model {prefix}_model;", "#endif", ""]
    files = {f"{prefix}.h": "\n".join(header), f"{prefix}.c": "\n".join(c),
             f"{prefix}_model.c": "\n".join(model), f"{prefix}_model.h": "\n".join(model_h)}
    info = CodeInfo(__version__, design.name, design.fingerprint(), options.precision, n,
                    plant.n_states, plant.state, contract)
    return GeneratedCode(prefix, files, info)
