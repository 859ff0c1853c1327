"""The team as C: the tree's constant tables and the per-robot kernels, shared by the per-robot
step (:mod:`.onboard_c`) and the structured central controller (:mod:`.structured_c`).

The tables are the tree (:func:`tree_tables`), not Φ: every node's children and their weights
(its centroid, a weighted mean), each Z component's Jacobi scale a_l, each robot's and node's
parent, and the law's per-component and per-robot constants (:func:`team_tables`). The kernels
are the CasADi functions of :mod:`petal.law.onboard` printed as static C functions
(:func:`printed_functions`): the desired centroid, one Z component's level law, one pair's
repulsion, one robot's torque or command map.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from ..design import Design
from ..law import onboard as law
from ..law.derive import potential_mask
from ..model.topology import Node
from .c_printer import CPrinter, literal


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
                      kernel: Callable[[ca.Function], ca.Function] = _as_derived,
                      surface: bool = False) -> list[str]:
    """The three CasADi functions of :mod:`petal.law.onboard` as static C functions, each
    through ``kernel`` first (the structured C's common subexpressions; here as derived);
    ``surface``: the level kernel writes the sliding surface s too (the structured form's
    passes, which the measuring probe records)."""
    return [
        *printer.function([f"static void {prefix}_robot_reference(const {real} t_in[1], "
                           f"{real} zcd[2], {real} zcd_dot[2], {real} zcd_ddot[2]) {{"],
                          kernel(law.reference_function(design)), real, ["t_in"],
                          ["zcd", "zcd_dot", "zcd_ddot"]),
        *printer.function([f"static void {prefix}_robot_level(const {real} e[2], const {real} "
                           f"edot[2], const {real} zdd[2],",
                           f"    const {real} gains[2], const {real} fpot[2], const {real} "
                           f"fpot_dot[2], {real} G[2]{f', {real} s[2]' if surface else ''}) "
                           "{"], kernel(law.level_function(design, surface)), real,
                          ["e", "edot", "zdd", "gains", "fpot", "fpot_dot"],
                          ["G", "s"] if surface else ["G"]),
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


def c_text(lines: Sequence[str]) -> str:
    """Lines of C as the text a template takes for them (each line ended)."""
    return "".join(line + "\n" for line in lines)
