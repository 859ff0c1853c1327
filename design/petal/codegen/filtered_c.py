"""The generated C controller of a design with ``[safety] method = "cbf"``.

:func:`petal.codegen.generate` emits ``<prefix>_control_eval`` from the CasADi controller's
instruction list. With the filter the controller is filter ∘ nominal
(:mod:`petal.law.filtered_law`), and the filter is not emitted from CasADi (its CasADi form visits
every pair, O(n²) code) but from the hand-written, heap-free C of :mod:`.safety_c` with its
uniform-grid neighbour search, O(n·k) per step. ``<prefix>_control_eval`` then reads::

    a_nom = <prefix>_nominal_eval(t, X, Xdot, theta, thetadot)     (CasADi-emitted, Φ_M⁻¹ G)
    a     = <prefix>_cbf_filter(X, Xdot, a_nom)                    (templates/cbf.c.in)
    U     = <prefix>_torque_eval(Xdot, theta, thetadot, a)         (CasADi-emitted, B⁻¹(a − AẊ − C))

(with ``potential.cutoff`` set the nominal also takes the repulsion f and its rate ḟ from
the grid pair loop of :mod:`petal.codegen.potential_c`, evaluated first; the grid source is shared),
and ``<prefix>_control`` keeps its finite-input and finite-output guards (``ERR_NONFINITE``,
``ERR_NONFINITE_OUTPUT``), so a non-finite filtered torque is never returned with OK. The
filter is also exported as ``<prefix>_safety_filter`` (it reports diag = [robots changed, largest
residual, robots above the residual tolerance, deadlock turns]), with the same guards: a
non-finite input is ``ERR_NONFINITE``, a non-finite acceleration or diag ``ERR_NONFINITE_OUTPUT``,
and ``a``, ``diag`` are written only with OK. Every name is the design's
checked C prefix; no text from the design file reaches the C. The structured form
(:mod:`.structured_c`) puts the same filter and export between its loops' nominal and its
robots' kernels (:func:`structured_filter_values`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..law.derive import law_given_potential
from .c_printer import CPrinter
from .finite_guard import elements, nonfinite
from .potential_c import law_lines, pair_loop_call, potential_c_source
from .safety_c import cbf_c_source, grid_c_source, velocity_cbf_c_source
from .team_c import c_text

if TYPE_CHECKING:
    from ..design import Design

FILTER_DOC = ("/* CBF safety filter (docs/safety.md): a = the least-squares change of a_nom that\n"
              " * keeps every neighbour pair's braking barrier h_ij >= 0; a_nom, a are the\n"
              " * controlled points' accelerations [x1, y1, x2, y2, ...]. diag = [robots whose\n"
              " * acceleration changed, largest residual, robots with a residual above the\n"
              " * tolerance, deadlock turns]. Returns {P}_OK, {P}_ERR_NONFINITE (an input is NaN\n"
              " * or infinite) or {P}_ERR_NONFINITE_OUTPUT (finite inputs gave a non-finite a or\n"
              " * diag); a and diag are written only with {P}_OK (a may be a_nom). Heap-free,\n"
              " * reentrant. */")


def header_lines(prefix: str, real: str) -> list[str]:
    """The declaration of ``<prefix>_safety_filter`` for ``<prefix>.h``."""
    return [FILTER_DOC.format(P=prefix.upper()),
            f"int {prefix}_safety_filter(const {real} X[], const {real} Xdot[], "
            f"const {real} a_nom[],", f"    {real} a[], {real} diag[4]);", ""]


def exported_filter_lines(prefix: str, real: str, n: int, inputs_nonfinite: str,
                          outputs_nonfinite: str) -> list[str]:
    """``int <prefix>_safety_filter(X, Xdot, a_nom, a, diag)`` of :data:`FILTER_DOC` around
    ``<prefix>_cbf_filter``, with ``_control``'s guards (never OK with a non-finite output):
    ``inputs_nonfinite``, a C condition true when some entry of X, Xdot, a_nom is not finite,
    ``outputs_nonfinite`` the same of a_new and diag_new (the straight-line form's guards
    name every entry, the structured form's loop over the arrays)."""
    P = prefix.upper()
    return [f"int {prefix}_safety_filter(const {real} X[], const {real} Xdot[], "
            f"const {real} a_nom[],", f"    {real} a[], {real} diag[4]) {{",
            f"  {real} a_new[{2 * n}], diag_new[4];", "  int i;",
            f"  if ({inputs_nonfinite}) {{",
            f"    return {P}_ERR_NONFINITE;", "  }",
            f"  if ({prefix}_cbf_filter(X, Xdot, a_nom, a_new, diag_new) != 0 ||",
            f"      {outputs_nonfinite}) {{",
            f"    return {P}_ERR_NONFINITE_OUTPUT;", "  }",
            f"  for (i = 0; i < {2 * n}; ++i) a[i] = a_new[i];",
            "  for (i = 0; i < 4; ++i) diag[i] = diag_new[i];",
            f"  return {P}_OK;", "}"]


def velocity_control_eval_lines(design: Design, printer: CPrinter, real: str,
                                prefix: str) -> list[str]:
    """The filtered ``<prefix>_control_eval(t, X, theta, U)`` of a velocity design (up to its
    closing brace) and its helpers::

        u_nom = <prefix>_nominal_eval(t, X, theta)      (CasADi-emitted, Φ_M⁻¹ G)
        u     = <prefix>_vcbf_filter(X, u_nom)          (templates/vcbf.c.in)
        U     = <prefix>_command_eval(theta, u)         (CasADi-emitted, M(θ)⁻¹ u, limits)

    It returns the filter's count of rows that are not finite (0: U is commands ∘ filter)."""
    law = design.symbolic.safety
    n, precision = design.n_robots, printer.precision
    lines = printer.function(
        [f"static void {prefix}_nominal_eval(const {real} t_in[], const {real} X[], "
         f"const {real} theta[], {real} u_nom[]) {{"],
        law.nominal, real, ["t_in", "X", "theta"], ["u_nom"])
    lines += printer.function(
        [f"static void {prefix}_command_eval(const {real} theta[], const {real} u[], "
         f"{real} U[]) {{"], law.command_map, real, ["theta", "u"], ["U"])
    lines += grid_c_source(prefix, precision, n).splitlines()
    lines += velocity_cbf_c_source(prefix, precision, law.spec, n).splitlines()
    return lines + [
        "", f"static int {prefix}_control_eval({real} t, const {real} X[], "
        f"const {real} theta[], {real} U[]) {{",
        f"  const {real} t_in[1] = {{t}};",
        f"  {real} u_nom[{2 * n}], u[{2 * n}], diag[4];", "  int rows_not_finite;",
        f"  {prefix}_nominal_eval(t_in, X, theta, u_nom);",
        f"  rows_not_finite = {prefix}_vcbf_filter(X, u_nom, u, diag);",
        f"  {prefix}_command_eval(theta, u, U);",
        "  return rows_not_finite;   /* non-zero: _control reports ERR_NONFINITE_OUTPUT */"]


def control_eval_lines(design: Design, printer: CPrinter, real: str, prefix: str) -> list[str]:
    """The C of the filtered ``<prefix>_control_eval`` up to (not including) its closing brace,
    preceded by its helpers. It returns the filter's count of barrier rows that are not finite
    (0: U is filter ∘ nominal)."""
    if design.actuation.velocity:
        return velocity_control_eval_lines(design, printer, real, prefix)
    law = design.symbolic.safety
    n, precision = design.n_robots, printer.precision
    given = law_given_potential(design)   # potential.cutoff: f, fdot from the grid pair loop
    if given is None:
        lines = printer.function(
            [f"static void {prefix}_nominal_eval(const {real} t_in[], const {real} X[], "
             f"const {real} Xdot[],",
             f"    const {real} theta[], const {real} thetadot[], {real} a_nom[]) {{"],
            law.nominal, real, ["t_in", "X", "Xdot", "theta", "thetadot"], ["a_nom"])
        declare, extra = [], ""
    else:
        lines = law_lines(given, printer, real, prefix, "nominal_eval", "a_nom")
        declare, extra = pair_loop_call(design, real, prefix)
    lines += printer.function(
        [f"static void {prefix}_torque_eval(const {real} Xdot[], "
         f"const {real} theta[], const {real} thetadot[],",
         f"    const {real} a[], {real} U[]) {{"],
        law.torque_map, real, ["Xdot", "theta", "thetadot", "a"], ["U"])
    lines += grid_c_source(prefix, precision, n).splitlines()
    lines += cbf_c_source(prefix, precision, law.spec, n).splitlines()
    if given is not None:
        lines += potential_c_source(prefix, precision, design.potential, n).splitlines()
    lines += [""] + exported_filter_lines(
        prefix, real, n,
        nonfinite([t for a in ("X", "Xdot", "a_nom") for t in elements(a, 2 * n)]),
        nonfinite(elements("a_new", 2 * n) + elements("diag_new", 4)))
    lines += ["", f"static int {prefix}_control_eval({real} t, const {real} X[], "
              f"const {real} Xdot[],",
              f"    const {real} theta[], const {real} thetadot[], {real} U[]) {{",
              f"  const {real} t_in[1] = {{t}};",
              f"  {real} a_nom[{2 * n}], a[{2 * n}], diag[4];", "  int rows_not_finite;",
              *declare,
              f"  {prefix}_nominal_eval(t_in, X, Xdot, theta, thetadot{extra}, a_nom);",
              f"  rows_not_finite = {prefix}_cbf_filter(X, Xdot, a_nom, a, diag);",
              f"  {prefix}_torque_eval(Xdot, theta, thetadot, a, U);",
              "  return rows_not_finite;   /* non-zero: _control reports ERR_NONFINITE_OUTPUT */"]
    return lines


def structured_filter_values(design: Design, prefix: str, real: str, precision: str,
                             robot_step: str, inputs_nonfinite: str,
                             outputs_nonfinite: str) -> dict[str, str]:
    """The values of the structured form's template (:mod:`.structured_c`) for
    ``[safety] method = "cbf"``: control = the robots' maps ∘ filter ∘ nominal, as the
    straight-line form, on the same filter and grid (:mod:`.safety_c`). The per-robot loop
    stores each robot's nominal a_nom,i = Σ_k Φ⁻¹[i, k] G_k (a velocity design's point
    velocity) in U, the filter maps all of them into ``a_safe``, and a second loop runs
    ``robot_step`` (the torque or command kernel) on a_safe,i; ``_control_eval`` returns the
    filter's count of non-finite barrier rows (non-zero: ``ERR_NONFINITE_OUTPUT``). A torque
    design exports the filter as ``<prefix>_safety_filter`` with the structured form's guards
    (``inputs_nonfinite``, ``outputs_nonfinite``: :func:`exported_filter_lines`). Without the
    filter: the kernel in the one loop, and none of this."""
    if not design.safety.active:
        return {"filter_source": "", "filter_declare": "", "filter_step": "",
                "filter_doc": "", "eval_return": "0"}
    n, spec, velocity = design.n_robots, design.symbolic.safety.spec, design.actuation.velocity
    # with potential.cutoff the pair loop's source already holds the grid (once per file)
    shared_grid = design.potential is not None and design.potential.cutoff is not None
    source = "" if shared_grid else grid_c_source(prefix, precision, n) + "\n"
    source += (velocity_cbf_c_source if velocity else cbf_c_source)(prefix, precision, spec, n)
    values = {"filter_doc": " after the safety filter of every robot's share (docs/safety.md)",
              "filter_declare": f"  {real} a_safe[{2 * n}], diag[4];\n"
                                "  int rows_not_finite;\n",
              "robot_step": "    U[2 * i] = a[0];   /* a_nom, the filter's input */\n"
                            "    U[2 * i + 1] = a[1];\n",
              "filter_step": (f"  rows_not_finite = {prefix}_{'vcbf' if velocity else 'cbf'}"
                              f"_filter(X, {'' if velocity else 'Xdot, '}U, a_safe, diag);\n"
                              f"  for (i = 0; i < {prefix.upper()}_N_ROBOTS; ++i) {{\n"
                              "    a[0] = a_safe[2 * i];\n    a[1] = a_safe[2 * i + 1];\n"
                              f"{robot_step}  }}\n"),
              "eval_return": "rows_not_finite"}
    if not velocity:   # the torque filter is exported on its own too, as the straight form's
        exported = exported_filter_lines(prefix, real, n, inputs_nonfinite, outputs_nonfinite)
        source += "\n" + c_text(exported)
        values["safety_filter"] = c_text(header_lines(prefix, real))
    values["filter_source"] = "\n" + source
    return values
