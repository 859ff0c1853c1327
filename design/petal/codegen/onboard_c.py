"""The onboard C: one controller per robot, the same code on every robot (``petal generate
--onboard``; docs/c-abi.md, "One controller per robot").

:func:`generate_onboard` writes ``<prefix>_robot.h`` and ``<prefix>_robot.c`` next to the
central folder of :func:`petal.codegen.controller.generate` (whose ``<prefix>.h`` they include
for the real type, the sizes and the return codes). The robot's step is three CasADi functions
of :mod:`petal.law.onboard` printed by :class:`.c_printer.CPrinter` (the desired centroid, one
Z component's level law, the robot's torque map) and the loops of ``templates/robot.c.in``
around them; the team is constant tables in compressed rows, Φ's rows (Z_k from the teammates'
positions) and every robot's row of Φ⁻¹ (the Z components it needs), so the code is the same
for every team size and the tables hold nnz(Φ) + nnz(Φ⁻¹) coefficients.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ..design import Design
from ..law import onboard as law
from ..native import abi
from .c_printer import CPrinter, literal, short_literal
from .controller import GeneratedCode, generate
from .options import CodegenOptions
from .templating import render

SAFE_POLICY = 5
"""``<PREFIX>_SAFE_POLICY``: the step applied the safe policy (a teammate beyond max age)."""
WIRE_BYTES = 23
"""``<PREFIX>_MSG_WIRE_BYTES``: sender (2), flags (1), t, p, v as binary32 (4 × 5)."""
DEFAULT_MAX_AGE = 0.2
"""s: the oldest message a step extrapolates without a ``[network]`` section (at least two
control periods): Linorobot2 brakes after 200 ms without a command."""


def max_age(design: Design) -> float:
    """The step's max age [s]: :data:`DEFAULT_MAX_AGE`, at least two control periods."""
    return max(DEFAULT_MAX_AGE, 2 * design.simulation.control_period)


def compressed_rows(matrix: np.ndarray) -> tuple[list[int], list[int], list[float]]:
    """(start, column, value) of the non-zero entries of ``matrix``, row by row."""
    start, col, val = [0], [], []
    for row in matrix:
        nz = np.flatnonzero(row)
        col += [int(j) for j in nz]
        val += [float(row[j]) for j in nz]
        start.append(len(col))
    return start, col, val


def team_tables(design: Design) -> dict[str, np.ndarray]:
    """The tables of the module doc, by C name (without the prefix)."""
    n = design.n_robots
    phi_start, phi_col, phi_val = compressed_rows(design.cbt.coefficients())
    inv_start, inv_row, inv_val = compressed_rows(design.cbt.inverse_coefficients())
    level_of = np.zeros(n, int)
    for index, level in enumerate(design.topology.levels):
        level_of[level.offset:level.offset + level.size] = index
    gains = [[g.lam, g.reaching_rate] for g in design.level_gains()]
    params = [[getattr(r, name) for name in law.ROBOT_PARAMETERS] for r in design.robots]
    return {"phi_start": np.array(phi_start), "phi_col": np.array(phi_col, int),
            "phi_val": np.array(phi_val), "inv_start": np.array(inv_start),
            "inv_row": np.array(inv_row, int), "inv_val": np.array(inv_val),
            "level_of": level_of, "gains": np.array(gains),
            "zd": np.concatenate([design.desired_shape(), [0.0, 0.0]]),
            "params": np.array(params)}


def table_lines(prefix: str, real: str, name: str, values: np.ndarray,
                precision: str) -> list[str]:
    """One ``static const`` table: ints as ``int``, reals as ``real`` literals of the
    precision; a 2-D table as rows."""
    integer = np.issubdtype(values.dtype, np.integer)
    kind = "int" if integer else real
    text = (lambda v: str(int(v))) if integer else (lambda v: literal(v, precision))
    if values.ndim == 2:
        rows = [", ".join(text(v) for v in row) for row in values]
        body = [f"  {{{row}}}," for row in rows]
        return [f"static const {kind} {prefix}_{name}[{values.shape[0]}][{values.shape[1]}] = {{",
                *body, "};"]
    items = [text(v) for v in values] or ["0"]
    body = [", ".join(items[i:i + 6]) for i in range(0, len(items), 6)]
    return [f"static const {kind} {prefix}_{name}[{max(len(values), 1)}] = {{",
            *(f"  {line}," for line in body), "};"]


def printed_functions(design: Design, printer: CPrinter, prefix: str, real: str) -> list[str]:
    """The three CasADi functions of :mod:`petal.law.onboard` as static C functions."""
    return [
        *printer.function([f"static void {prefix}_robot_reference(const {real} t_in[1], "
                           f"{real} zcd[2], {real} zcd_dot[2], {real} zcd_ddot[2]) {{"],
                          law.reference_function(design), real, ["t_in"],
                          ["zcd", "zcd_dot", "zcd_ddot"]),
        *printer.function([f"static void {prefix}_robot_level(const {real} e[2], const {real} "
                           f"edot[2], const {real} zdd[2],",
                           f"    const {real} gains[2], {real} G[2]) {{"],
                          law.level_function(design), real, ["e", "edot", "zdd", "gains"], ["G"]),
        *printer.function([f"static void {prefix}_robot_torque(const {real} params[5], const "
                           f"{real} theta[1], const {real} thetadot[1],",
                           f"    const {real} Xdot[2], const {real} a[2], {real} U[2]) {{"],
                          law.torque_function(), real,
                          ["params", "theta", "thetadot", "Xdot", "a"], ["U"])]


def onboard_files(design: Design, prefix: str, precision: str, banner: str) -> dict[str, str]:
    """``<prefix>_robot.h`` and ``<prefix>_robot.c`` of ``design``."""
    law.check_onboard(design)
    real = f"{prefix}_real"
    printer = CPrinter(precision)
    tables: list[str] = []
    for name, values in team_tables(design).items():
        tables += table_lines(prefix, real, name, values, precision)
    values = {"banner": banner, "prefix": prefix, "P": prefix.upper(), "real": real,
              "n": design.n_robots, "n2": 2 * design.n_robots, "err_argument": abi.ERR_ARGUMENT,
              "safe_policy": SAFE_POLICY, "wire_bytes": WIRE_BYTES,
              "max_age": short_literal(max_age(design), precision),
              "brake_rate": short_literal(law.brake_rate(design), precision),
              "law_doc": "The robot's torques [tau_r, tau_l] of the team's law (docs/concepts.md).",
              "tables": _lines(tables), "functions": _lines(printed_functions(design, printer,
                                                                               prefix, real)),
              "zero": printer.const(0.0), "zdd_index": 4}
    return {f"{prefix}_robot.h": render("robot.h.in", values),
            f"{prefix}_robot.c": render("robot.c.in", values)}


def generate_onboard(design: Design, options: CodegenOptions | None = None) -> GeneratedCode:
    """The central folder of :func:`generate` plus the onboard files (and the CMake target's
    ``<prefix>_robot.c``)."""
    options = (options or CodegenOptions()).checked()
    central = generate(design, options)
    banner = central.files[f"{central.prefix}.h"].split("\n", 2)
    files = onboard_files(design, central.prefix, options.precision,
                          banner[0] + "\n" + banner[1] + "\n")
    info = None if central.info is None else replace(central.info, onboard=True)
    return GeneratedCode(central.prefix, {**central.files, **files}, info)


def _lines(lines: Sequence[str]) -> str:
    return "".join(line + "\n" for line in lines)
