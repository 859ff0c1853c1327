"""The generated C of the collision-avoidance potential with a cut-off: a grid pair loop.

Without ``potential.cutoff`` the potential stays inside the CasADi controller (all n(n−1)/2
pairs, O(n²) code). With it every pair beyond r_c is an exact zero (:mod:`petal.model.potential`),
so the generated ``<prefix>_control_eval`` computes the repulsion f and its rate ḟ by a
hand-written, heap-free loop over the uniform grid's radius-r_c neighbours
(:func:`petal.codegen.safety_c.grid_c_source`, O(n·k) per step) and hands them to the CasADi
rest of the law (:func:`petal.law.derive.law_given_potential`)::

    f, fdot = <prefix>_potential_eval(X, Xdot)                  (templates/potential.c.in)
    U       = <prefix>_law_eval(t, X, Xdot, theta, thetadot, f, fdot)   (CasADi-emitted)

In the robust mode the law has no fdot and the loop computes f alone. With
``[safety] method = "cbf"`` the CasADi part is the filter's nominal a_nom and
:mod:`petal.codegen.filtered_c` places the same call before the filter (one grid source per file).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

from ..law.derive import law_given_potential
from ..model.potential import PotentialSpec
from .c_printer import CPrinter, literal
from .safety_c import grid_c_source
from .templating import render

if TYPE_CHECKING:
    from ..design import Design


def potential_c_source(prefix: str, precision: str, spec: PotentialSpec, n: int,
                       out_of_line: bool = False) -> str:
    """``static void <prefix>_potential_eval(X, Xdot, f, fdot)`` (robust mode: ``(X, f)``) for
    n robots (C99); needs :func:`~petal.codegen.safety_c.grid_c_source` with the same prefix and
    n emitted before it. ``prefix`` must be a checked C identifier. ``out_of_line`` asks GCC
    and Clang not to inline it (the onboard step's: its caller's code then has the same size
    for every team, where the inliner's stack-growth limit inlines it for small teams only)."""
    if spec.cutoff is None:
        raise ValueError("the pair loop needs potential.cutoff")
    suffix = "f" if precision == "float" else ""

    def lit(value: float) -> str:
        return literal(value, precision)

    rc2 = spec.cutoff**2
    values = {"prefix": prefix, "real": precision, "N": str(n),
              "rate": "1" if spec.mode == "exact" else "0",
              "zero": lit(0.0), "one": lit(1.0), "minus_two": lit(-2.0),
              "b": lit(spec.b), "c": lit(spec.c), "cutoff": lit(spec.cutoff),
              "cutoff2": lit(rc2), "inv_c": lit(1.0 / spec.c),
              "three_over_cutoff2": lit(3.0 / rc2),
              "b_text": f"{spec.b!r}", "c_text": f"{spec.c!r}",
              "cutoff_text": f"{spec.cutoff!r}",
              "exp": "exp" + suffix, "fmax": "fmax" + suffix,
              "out_of_line": ("#if defined(__GNUC__)\n__attribute__((noinline))\n#endif\n"
                              if out_of_line else "")}
    return render("potential.c.in", values)


def law_lines(law: ca.Function, printer: CPrinter, real: str, prefix: str, name: str,
              out: str) -> list[str]:
    """``static void <prefix>_<name>(t_in, X, Xdot, theta, thetadot, f[, fdot], out[])``, the
    CasADi law of :func:`petal.law.derive.law_given_potential`."""
    inputs = [law.name_in(i) for i in range(law.n_in())]
    given = ", ".join(f"const {real} {nm}[]" for nm in inputs[5:])
    signature = [f"static void {prefix}_{name}(const {real} t_in[], const {real} X[], "
                 f"const {real} Xdot[],",
                 f"    const {real} theta[], const {real} thetadot[], {given}, {real} {out}[]) {{"]
    params = ["t_in", "X", "Xdot", "theta", "thetadot", *inputs[5:]]
    return printer.function(signature, law, real, params, [out])


def pair_loop_call(design: Design, real: str, prefix: str) -> tuple[list[str], str]:
    """The declarations and the call of ``<prefix>_potential_eval`` inside a control function,
    and the extra arguments (``, f, fdot`` or ``, f``) to pass to the law."""
    n2 = 2 * design.n_robots
    if design.potential.mode == "exact":
        return ([f"  {real} f[{n2}], fdot[{n2}];",
                 f"  {prefix}_potential_eval(X, Xdot, f, fdot);"], ", f, fdot")
    return [f"  {real} f[{n2}];", f"  {prefix}_potential_eval(X, f);"], ", f"


def control_eval_lines(design: Design, printer: CPrinter, real: str, prefix: str) -> list[str]:
    """The C of the unfiltered ``<prefix>_control_eval`` with the pair loop, up to (not
    including) its closing brace (it returns 0), preceded by its helpers."""
    precision = printer.precision
    law = law_given_potential(design)
    lines = law_lines(law, printer, real, prefix, "law_eval", "U")
    lines += grid_c_source(prefix, precision, design.n_robots).splitlines()
    lines += potential_c_source(prefix, precision, design.potential,
                                design.n_robots).splitlines()
    declare, extra = pair_loop_call(design, real, prefix)
    return lines + ["", f"static int {prefix}_control_eval({real} t, const {real} X[], "
                    f"const {real} Xdot[],",
                    f"    const {real} theta[], const {real} thetadot[], {real} U[]) {{",
                    f"  const {real} t_in[1] = {{t}};", *declare,
                    f"  {prefix}_law_eval(t_in, X, Xdot, theta, thetadot{extra}, U);",
                    "  return 0;"]
