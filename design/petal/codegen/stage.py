"""The fused closed-loop stage of host builds: one RK4 stage's output, control and plant
right-hand side evaluated as one CasADi graph with its common subexpressions once.

The stepper's stage (``petal_field`` in ``runtime/petal_stepper.c``) calls the plant's
``output``, the controller and the plant's ``rhs`` one after the other; each of the three
evaluates sin θ_i and cos θ_i (the controller and the Lagrangian plant several times over), so
libm's ``sincos`` was about 40 % of a run's instructions. :func:`stage_function` composes the
three CasADi functions symbolically, which inlines the very same operations, and
``casadi.cse`` evaluates each distinct one once: the results are the same bits (the same IEEE
operations on the same values), with about a third of the operations and a seventh of the
trigonometric calls.

:func:`stage_source` emits it as ``<prefix>_stage`` with the controller's guards (a non-finite
``t`` or output is ``PETAL_ERR_NONFINITE``, a non-finite torque ``PETAL_ERR_NONFINITE_OUTPUT``;
U and ẋ are written only with OK) and the host model ``<prefix>_host_model``: the generated
``<prefix>_model`` with its ``stage`` set. Only host builds link it; a generated folder (and the
firmware) keeps the three functions alone. Designs with a safety filter (its C is not a CasADi
graph) get no stage: their host model's stage is 0 and the stepper calls the three functions.
"""

from __future__ import annotations

import casadi as ca

from ..design import Design
from ..law.derive import loop_controller
from ..model.plant import Plant
from .c_printer import CPrinter


def has_stage(design: Design) -> bool:
    """Whether host builds of ``design`` fuse the stage (not with a safety filter, nor for a
    super-twisting law, which no stateless stage can run)."""
    return not design.safety.active and not design.gains.super_twisting


def _loop_wrapped(design: Design) -> bool:
    """Whether the model's control is ``<prefix>_loop_control`` (not ``<prefix>_control``)."""
    return design.actuation.velocity or design.gains.super_twisting


def stage_function(design: Design, plant: Plant) -> ca.Function:
    """stage(t, x) -> (Y, U, xdot): Y = [X, Xdot, theta, thetadot] = output(x),
    U = controller(t, Y), xdot = rhs(x, U), common subexpressions once."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", plant.n_states)
    X, Xdot, theta, thetadot = plant.output(x)
    U = loop_controller(design)(t, X, Xdot, theta, thetadot)
    xdot = plant.rhs(x, U)
    return ca.Function("stage", [t, x], ca.cse([ca.vertcat(X, Xdot, theta, thetadot), U, xdot]),
                       ["t", "x"], ["Y", "U", "xdot"])


def stage_source(design: Design, plant: Plant, prefix: str, precision: str,
                 fused: bool = True) -> str:
    """C of ``<prefix>_stage`` (``petal_stage_fn``) and ``<prefix>_host_model``; without
    ``fused`` (a structured build, whose one-graph stage would be the team's whole unrolled
    graph) the host model's stage is 0 and the stepper calls the three functions."""
    n, ns = design.n_robots, plant.n_states
    model = [f"const petal_model {prefix}_host_model = {{",
             f"  {n}, {ns}, {prefix}_{'loop_' if _loop_wrapped(design) else ''}control, "
             f"{prefix}_plant_output, {prefix}_plant_rhs,"]
    lines = ["/* The fused closed-loop stage of a host build (written by petal; "
             "petal.codegen.stage). */",
             "#include <math.h>", '#include "petal.h"', f'#include "{prefix}.h"', ""]
    if not fused or not has_stage(design):
        return "\n".join(lines + model + ["  0", "};", ""])
    f = stage_function(design, plant)
    lines += CPrinter(precision).function(
        [f"static void {prefix}_stage_eval(petal_real t, const petal_real x[], petal_real Y[],",
         "    petal_real U[], petal_real xdot[]) {"], f, "petal_real", ["t_in", "x"],
        ["Y", "U", "xdot"], before=["  const petal_real t_in[1] = {t};"])
    lines += ["/* no early exit: the loop is a few vector compares */",
              f"static int {prefix}_stage_finite(const petal_real v[], int n) {{",
              "  int i, finite = 1;", "  for (i = 0; i < n; ++i) finite &= isfinite(v[i]) != 0;",
              "  return finite;", "}", "",
              "/* Y = output(x), U = control(t, Y), xdot = rhs(x, U), with control's guards. */",
              f"static int {prefix}_stage(petal_real t, const petal_real x[], petal_real Y[],",
              "    petal_real U[], petal_real xdot[]) {",
              f"  petal_real U_new[{2 * n}], xdot_new[{ns}];", "  int i;",
              f"  {prefix}_stage_eval(t, x, Y, U_new, xdot_new);",
              f"  if (!isfinite(t) || !{prefix}_stage_finite(Y, {6 * n})) "
              "return PETAL_ERR_NONFINITE;",
              f"  if (!{prefix}_stage_finite(U_new, {2 * n})) return PETAL_ERR_NONFINITE_OUTPUT;",
              f"  for (i = 0; i < {2 * n}; ++i) U[i] = U_new[i];",
              f"  for (i = 0; i < {ns}; ++i) xdot[i] = xdot_new[i];",
              "  return PETAL_OK;", "}", ""]
    return "\n".join(lines + model + [f"  {prefix}_stage", "};", ""])
