"""The onboard C: one controller per robot, the same code on every robot (``petal generate
--onboard``; docs/c-abi.md, "One controller per robot").

:func:`generate_onboard` writes ``<prefix>_robot.h`` and ``<prefix>_robot.c`` next to the
central folder of :func:`petal.codegen.forms.generate` (whose ``<prefix>.h`` they include for
the real type, the sizes and the return codes). The robot's step is three CasADi functions of
:mod:`petal.law.onboard` printed by :class:`.c_printer.CPrinter` (the desired centroid, one Z
component's level law, the robot's torque map) and the loops of ``templates/robot.c.in`` around
them. The team is constant tables of the tree (:func:`.team_c.tree_tables`), not of Φ: every
node's children and their weights (its centroid, a weighted mean), each Z component's Jacobi
scale a_l, each robot's and node's parent. A step forms every node's centroid once, children
before parents, then walks from the robot to the root: at each node the running means of
:class:`petal.model.cbt.NodeTransform` give its shape vectors Z_l (paper eqs. 3–5), each one's
level law G_l, and, by the same running means run backwards
(:meth:`~petal.model.cbt.NodeTransform.children`), the robot's share Σ_l Φ⁻¹[i, l] G_l. Tables
and work are O(n) (Φ and Φ⁻¹ of a flat group of k robots hold O(k²) non-zeros: 20,299 and 39,291
for k = 200); only a ``custom`` node's user rows and their inverse are tabled as given, (k − 1)
k and k (k − 1) coefficients.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..design import Design
from ..law import onboard as law
from ..native import abi
from .c_printer import CPrinter, literal, short_literal
from .controller import VELOCITY_OUTPUTS, GeneratedCode
from .forms import generate
from .options import CodegenOptions
from .team_c import c_text, n_nodes, printed_functions, table_lines, team_tables
from .templating import render

SAFE_POLICY = abi.SAFE_POLICY
WIRE_BYTES = 23
"""``<PREFIX>_MSG_WIRE_BYTES``: sender (2), flags (1), t, p, v as binary32 (4 × 5)."""
DEFAULT_MAX_AGE = 0.2
"""s: the oldest message a step extrapolates without a ``[network]`` section (at least two
control periods): Linorobot2 brakes after 200 ms without a command."""


def max_age(design: Design) -> float:
    """The step's max age [s]: :data:`DEFAULT_MAX_AGE`, at least two control periods."""
    return max(DEFAULT_MAX_AGE, 2 * design.simulation.control_period)


PAIR_LOOP = """
/* Every robot's repulsion f_j and its rate (channels 2, 3), summed over all pairs in the team
 * law's order (f_j += f_jl, f_l -= f_jl for j < l). */
static void {p}_robot_pairs({p}_robot *robot) {{
  int j, l;
  {real} d[2], ddot[2], f[2], fdot[2];
  const {real} *pos = robot->team[0], *vel = robot->team[1];
  {real} *fj = robot->team[2], *fjdot = robot->team[3];
  for (j = 0; j < 2 * {P}_N_ROBOTS; ++j) fj[j] = fjdot[j] = {zero};
  for (j = 0; j < {P}_N_ROBOTS - 1; ++j) {{
    for (l = j + 1; l < {P}_N_ROBOTS; ++l) {{
      d[0] = pos[2 * j] - pos[2 * l];
      d[1] = pos[2 * j + 1] - pos[2 * l + 1];
      ddot[0] = vel[2 * j] - vel[2 * l];
      ddot[1] = vel[2 * j + 1] - vel[2 * l + 1];
      {p}_robot_pair(d, ddot, f, fdot);
      fj[2 * j] += f[0];
      fj[2 * j + 1] += f[1];
      fj[2 * l] -= f[0];
      fj[2 * l + 1] -= f[1];
      fjdot[2 * j] += fdot[0];
      fjdot[2 * j + 1] += fdot[1];
      fjdot[2 * l] -= fdot[0];
      fjdot[2 * l + 1] -= fdot[1];
    }}
  }}
}}
"""
SHAPE_POTENTIAL = """  if ({p}_pot_mask[k]) {{   /* F_pot,k: Z_k of the repulsions, and its rate */
    fpot[0] = Z[2][0];
    fpot[1] = Z[2][1];
    fpot_dot[0] = Z[3][0];
    fpot_dot[1] = Z[3][1];
  }}
"""
GRID_PAIRS = """
/* Every robot's repulsion f_j and its rate (channels 2, 3) over the grid's radius-r_c
 * neighbours, O(n k) for k neighbours (pairs beyond r_c are exact zeros; the all-pairs order). */
static void {p}_robot_pairs({p}_robot *robot) {{
{call}}}
"""
ROOT_POTENTIAL = """  if ({p}_pot_mask[{P}_N_ROBOTS - 1]) {{
    fpot[0] = robot->team[2][root];
    fpot[1] = robot->team[2][root + 1];
    fpot_dot[0] = robot->team[3][root];
    fpot_dot[1] = robot->team[3][root + 1];
  }}
"""


def pair_loop(design: Design, prefix: str, real: str, zero: str, precision: str) -> str:
    """``<prefix>_robot_pairs``: all n(n−1)/2 pairs, or with ``potential.cutoff`` the central
    C's grid loop (:func:`.potential_c.potential_c_source`) over the radius-r_c neighbours."""
    names = {"p": prefix, "P": prefix.upper(), "real": real, "zero": zero}
    spec = design.potential
    if spec.cutoff is None:
        return PAIR_LOOP.format(**names)
    from .potential_c import potential_c_source
    from .safety_c import grid_c_source

    team = "robot->team"
    call = (f"  {prefix}_potential_eval({team}[0], {team}[1], {team}[2], {team}[3]);\n"
            if spec.mode == "exact" else
            f"  int j;\n  {prefix}_potential_eval({team}[0], {team}[2]);\n"
            f"  for (j = 0; j < 2 * {prefix.upper()}_N_ROBOTS; ++j) {team}[3][j] = {zero};\n")
    return "\n".join([grid_c_source(prefix, precision, design.n_robots),
                      potential_c_source(prefix, precision, spec, design.n_robots,
                                         out_of_line=True),
                      GRID_PAIRS.format(p=prefix, call=call)])


def potential_values(design: Design, prefix: str, real: str, zero: str,
                     precision: str) -> dict[str, str]:
    """The template values of the potential: every pair's repulsion once per step (two more
    channels, whose Z_k is F_pot,k), read on a level that carries it (without a
    ``[potential]``: two channels, none of this)."""
    keys = ("shape_potential", "root_potential", "pair_loop", "law_init", "channel_doc")
    if design.potential is None:
        return {**dict.fromkeys(keys, ""), "channels": 2}
    names = {"p": prefix, "P": prefix.upper(), "real": real, "zero": zero}
    return {"shape_potential": SHAPE_POTENTIAL.format(**names),
            "root_potential": ROOT_POTENTIAL.format(**names),
            "pair_loop": pair_loop(design, prefix, real, zero, precision),
            "law_init": f"  {prefix}_robot_pairs(robot);\n",
            "channel_doc": ", repulsion, its rate", "channels": 4}


def interface_values(design: Design, prefix: str, real: str, precision: str) -> dict[str, str]:
    """The template values a torque and a velocity design differ in: the step's and the
    message's parameters, the guards, the safe policy and the command map's call."""
    P, act = prefix.upper(), design.actuation
    common = f"{prefix}_robot *robot, {real} t, const {real} X[2]"
    if act.velocity:
        return {
            "step_params": f"{common}, {real} theta,\n    {real} U[2], {prefix}_msg *out",
            "message_params": f"const {common},\n    {prefix}_msg *out",
            "message_velocity": "robot->cmd", "message_args": "",
            "message_doc": ": v is the point velocity of its last command",
            "measurement": "X, theta", "null_inputs": "", "step_locals": ", u_new[2]",
            "nonfinite_inputs": "!isfinite(t) || !isfinite(X[0]) || !isfinite(X[1]) || "
                                "!isfinite(theta)",
            "own_velocity": "robot->cmd",
            "brake_doc": "stop (a zero point velocity is a zero command)",
            "brake": "    a[0] = a[1] = " + literal(0.0, precision) + ";\n",
            "command": f"  {prefix}_robot_command({prefix}_params[me], th, a, U_new, u_new);\n",
            "finite_extra": " || !isfinite(u_new[0]) || !isfinite(u_new[1])",
            "commit": "  robot->cmd[0] = u_new[0];\n  robot->cmd[1] = u_new[1];\n",
            "velocity": 1, "interface": act.interface,
            "brake_macro": "/* the safe policy: U = 0 (the robot stops) */",
            "law_doc": f"The robot's command {VELOCITY_OUTPUTS[act.interface]} of the team's "
                       "law, within its own limits (docs/concepts.md)."}
    return {
        "step_params": f"{common},\n    const {real} Xdot[2], {real} theta, {real} thetadot, "
                       f"{real} U[2], {prefix}_msg *out",
        "message_params": f"const {common},\n    const {real} Xdot[2], {prefix}_msg *out",
        "message_velocity": "Xdot", "message_args": "Xdot, ",
        "message_doc": "", "measurement": "X, Xdot, theta, thetadot",
        "null_inputs": " || Xdot == 0", "step_locals": f";\n  const {real} thd[1] = {{thetadot}}",
        "nonfinite_inputs": "!isfinite(t) || !isfinite(X[0]) || !isfinite(X[1]) || "
                            "!isfinite(Xdot[0]) ||\n      !isfinite(Xdot[1]) || "
                            "!isfinite(theta) || !isfinite(thetadot)",
        "own_velocity": "Xdot",
        "brake_doc": "brake the point (and so the wheels) to rest",
        "brake": f"    a[0] = -{P}_BRAKE_RATE * Xdot[0];\n    a[1] = -{P}_BRAKE_RATE * Xdot[1];\n",
        "command": f"  {prefix}_robot_torque({prefix}_params[me], th, thd, Xdot, a, U_new);\n",
        "finite_extra": "", "commit": "", "velocity": 0, "interface": act.interface,
        "brake_macro": f"#define {P}_BRAKE_RATE "
                       f"{short_literal(law.brake_rate(design), precision)}   "
                       "/* 1/s: the safe policy Xddot = -BRAKE_RATE Xdot */",
        "law_doc": "The robot's torques [tau_r, tau_l] of the team's law (docs/concepts.md)."}


def onboard_files(design: Design, prefix: str, precision: str, banner: str,
                  age: float | None = None) -> dict[str, str]:
    """``<prefix>_robot.h`` and ``<prefix>_robot.c`` of ``design`` (``age``: the max age [s],
    default :func:`max_age`)."""
    law.check_onboard(design)
    real = f"{prefix}_real"
    printer = CPrinter(precision)
    tables: list[str] = []
    largest = float(np.finfo(np.float32 if precision == "float" else np.float64).max)
    for name, values in team_tables(design, largest).items():
        tables += table_lines(prefix, real, name, values, precision)
    values = {"banner": banner, "prefix": prefix, "P": prefix.upper(), "real": real,
              "n": design.n_robots, "n2": 2 * design.n_robots, "n_nodes": n_nodes(design),
              "n_entries2": 2 * (design.n_robots + n_nodes(design)),
              "err_argument": abi.ERR_ARGUMENT,
              "safe_policy": SAFE_POLICY, "wire_bytes": WIRE_BYTES,
              "max_age": short_literal(max_age(design) if age is None else age, precision),
              **interface_values(design, prefix, real, precision),
              **potential_values(design, prefix, real, printer.const(0.0), precision),
              "tables": c_text(tables), "functions": c_text(printed_functions(design, printer,
                                                                               prefix, real)),
              "zero": printer.const(0.0), "zdd_index": 2 if design.actuation.velocity else 4}
    return {f"{prefix}_robot.h": render("robot.h.in", values),
            f"{prefix}_robot.c": render("robot.c.in", values)}


def generate_onboard(design: Design, options: CodegenOptions | None = None,
                     age: float | None = None) -> GeneratedCode:
    """The central folder of :func:`generate` plus the onboard files (and the CMake target's
    ``<prefix>_robot.c``); ``age`` the max age [s] (default :func:`max_age`)."""
    options = (options or CodegenOptions()).checked()
    central = generate(design, options)
    banner = central.files[f"{central.prefix}.h"].split("\n", 2)
    files = onboard_files(design, central.prefix, options.precision,
                          banner[0] + "\n" + banner[1] + "\n", age)
    info = None if central.info is None else replace(central.info, onboard=True)
    return GeneratedCode(central.prefix, {**central.files, **files}, info)


def host_source(prefix: str, precision: str) -> str:
    """``<prefix>_robot_host.c``: the host build's array-only calls of the step
    (:mod:`petal.simulation.onboard`)."""
    return render("robot_host.c.in", {"prefix": prefix, "P": prefix.upper(),
                                      "real": f"{prefix}_real"})
