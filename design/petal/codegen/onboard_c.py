"""The onboard C: one controller per robot, the same code on every robot (``petal generate
--onboard``; docs/c-abi.md, "One controller per robot").

:func:`generate_onboard` writes ``<prefix>_robot.h`` and ``<prefix>_robot.c`` next to the
central folder of :func:`petal.codegen.controller.generate` (whose ``<prefix>.h`` they include
for the real type, the sizes and the return codes). The robot's step is three CasADi functions
of :mod:`petal.law.onboard` printed by :class:`.c_printer.CPrinter` (the desired centroid, one
Z component's level law, the robot's torque map) and the loops of ``templates/robot.c.in``
around them. The team is constant tables of the tree (:func:`tree_tables`), not of Φ: every
node's children and their weights (its centroid, a weighted mean), each Z component's Jacobi
scale a_l, each robot's and node's parent. A step forms every node's centroid once, children
before parents, then walks from the robot to the root: at each node the running means of
:class:`petal.model.cbt.NodeTransform` give its shape vectors Z_l (paper eqs. 3–5), each one's
level law G_l, and, by the same running means run backwards
(:meth:`~petal.model.cbt.NodeTransform.children`), the robot's share Σ_l Φ⁻¹[i, l] G_l. Tables
and work are O(n) (Φ and Φ⁻¹ of a flat group of k robots hold O(k²) non-zeros: 20,299 and
39,291 for k = 200); only a ``custom`` node's user rows and their inverse are tabled as given,
(k − 1) k and k (k − 1) coefficients.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import casadi as ca
import numpy as np

from ..design import Design
from ..law import onboard as law
from ..law.derive import potential_mask
from ..model.topology import Node
from ..native import abi
from .c_printer import CPrinter, literal, short_literal
from .controller import VELOCITY_OUTPUTS, GeneratedCode, generate
from .options import CodegenOptions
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


def _post_order(root: Node) -> list[Node]:
    """The internal nodes, children before parents (the root last)."""
    out: list[Node] = []

    def visit(node: Node) -> None:
        for child in node.children:
            if not child.is_robot:
                visit(child)
        out.append(node)

    visit(root)
    return out


def tree_tables(design: Design) -> dict[str, np.ndarray]:
    """The tree as tables (the module doc). Entries 0..n−1 are the robots, n + m the m-th
    internal node of :func:`_post_order`; per entry its parent node (−1: the root) and 1-based
    place among the parent's children, and its weight in the parent's centroid (its robots over
    the parent's); per node its children (compressed rows), the Z index of its first shape
    vector and the start of its custom rows in ``custom`` (−1: a Jacobi node); per Z component
    a_l of z_l = a_l (c_{l+1} − mean(c_1..c_l)) (1 for a custom node's)."""
    topology, n = design.topology, design.n_robots
    nodes = _post_order(topology.root)
    index = {node.path: n + m for m, node in enumerate(nodes)}

    def entry(node: Node) -> int:
        return node.first_robot if node.is_robot else index[node.path]

    z_first = {}
    for level in topology.levels[:-1]:
        pos = level.offset
        for node in level.nodes:
            z_first[node.path] = pos
            pos += node.n_shape_vectors
    up, slot = np.full(n + len(nodes), -1), np.zeros(n + len(nodes), int)
    weight = np.ones(n + len(nodes))
    start, child, first, custom_at = [0], [], [], []
    scale, custom = np.ones(n), []
    for m, node in enumerate(nodes):
        transform = design.cbt.nodes[node.path]
        for place, ch in enumerate(node.children):
            e = entry(ch)
            up[e], slot[e], weight[e] = m, place + 1, transform.weights[place]
            child.append(e)
        start.append(len(child))
        k0 = z_first.get(node.path, 0)
        first.append(k0)
        if transform.kind == "custom":
            custom_at.append(len(custom))
            custom += [float(v) for v in transform.rows.ravel()]
            custom += [float(v) for v in transform.inverse[:, :-1].ravel()]
        else:
            custom_at.append(-1)
            scale[k0:k0 + node.n_shape_vectors] = transform.jacobi_scale
    return {"up": up, "slot": slot, "weight": weight, "node_start": np.array(start),
            "node_child": np.array(child, int), "node_z": np.array(first, int),
            "node_custom": np.array(custom_at, int), "scale": scale,
            "custom": np.array(custom, float)}


def team_tables(design: Design, largest: float = float(np.finfo(np.float64).max)
                ) -> dict[str, np.ndarray]:
    """The tables of the module doc, by C name (without the prefix); ``largest`` stands for a
    velocity limit a robot does not have."""
    n = design.n_robots
    level_of = np.zeros(n, int)
    for index, level in enumerate(design.topology.levels):
        level_of[level.offset:level.offset + level.size] = index
    gains = [[g.lam, g.reaching_rate] for g in design.level_gains()]
    if design.actuation.velocity:
        params = law.limit_table(design, largest)[1]
    else:
        params = [[getattr(r, name) for name in law.ROBOT_PARAMETERS] for r in design.robots]
    mask = (potential_mask(design)[::2].astype(int) if design.potential is not None
            else np.zeros(0, int))
    return {**tree_tables(design), "level_of": level_of, "gains": np.array(gains),
            "zd": np.concatenate([design.desired_shape(), [0.0, 0.0]]),
            "params": np.array(params), **({"pot_mask": mask} if mask.size else {})}


def n_nodes(design: Design) -> int:
    """The internal nodes of the design's tree (entries n..n + M − 1 of :func:`tree_tables`)."""
    return len(design.topology.internal_nodes())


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


def _as_derived(f: ca.Function) -> ca.Function:
    return f


def printed_functions(design: Design, printer: CPrinter, prefix: str, real: str,
                      kernel: Callable[[ca.Function], ca.Function] = _as_derived) -> list[str]:
    """The three CasADi functions of :mod:`petal.law.onboard` as static C functions, each
    through ``kernel`` first (the structured C's common subexpressions; here as derived)."""
    return [
        *printer.function([f"static void {prefix}_robot_reference(const {real} t_in[1], "
                           f"{real} zcd[2], {real} zcd_dot[2], {real} zcd_ddot[2]) {{"],
                          kernel(law.reference_function(design)), real, ["t_in"],
                          ["zcd", "zcd_dot", "zcd_ddot"]),
        *printer.function([f"static void {prefix}_robot_level(const {real} e[2], const {real} "
                           f"edot[2], const {real} zdd[2],",
                           f"    const {real} gains[2], const {real} fpot[2], const {real} "
                           f"fpot_dot[2], {real} G[2]) {{"],
                          kernel(law.level_function(design)), real,
                          ["e", "edot", "zdd", "gains", "fpot", "fpot_dot"], ["G"]),
        *([] if design.potential is None or design.potential.cutoff is not None
          else printer.function(
            [f"static void {prefix}_robot_pair(const {real} d[2], const {real} ddot[2], "
             f"{real} f[2], {real} fdot[2]) {{"], kernel(law.pair_function(design)), real,
            ["d", "ddot"], ["f", "fdot"])),
        *command_lines(design, printer, prefix, real, kernel)]


def command_lines(design: Design, printer: CPrinter, prefix: str, real: str,
                  kernel: Callable[[ca.Function], ca.Function] = _as_derived) -> list[str]:
    """The robot's map from its point acceleration (torque) or velocity (velocity designs) to
    its command."""
    if design.actuation.velocity:
        size = len(law.limit_table(design, 1.0)[1][0])
        return printer.function([f"static void {prefix}_robot_command(const {real} params"
                                 f"[{size}], const {real} theta[1],",
                                 f"    const {real} a[2], {real} U[2], {real} u[2]) {{"],
                                kernel(law.command_function(design)), real,
                                ["params", "theta", "a"], ["U", "u"])
    return printer.function([f"static void {prefix}_robot_torque(const {real} params[5], const "
                             f"{real} theta[1], const {real} thetadot[1],",
                             f"    const {real} Xdot[2], const {real} a[2], {real} U[2]) {{"],
                            kernel(law.torque_function()), real,
                            ["params", "theta", "thetadot", "Xdot", "a"], ["U"])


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
              "tables": _lines(tables), "functions": _lines(printed_functions(design, printer,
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


def _lines(lines: Sequence[str]) -> str:
    return "".join(line + "\n" for line in lines)


def host_source(prefix: str, precision: str) -> str:
    """``<prefix>_robot_host.c``: the host build's array-only calls of the step
    (:mod:`petal.simulation.onboard`)."""
    return render("robot_host.c.in", {"prefix": prefix, "P": prefix.upper(),
                                      "real": f"{prefix}_real"})
