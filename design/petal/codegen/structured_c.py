"""The structured C of a design (``CodegenOptions(form="structured")``, ``petal generate
--form structured``; docs/c-abi.md): the same ``<prefix>.h`` and public calls as the
straight-line form of :func:`petal.codegen.controller.generate`, written as loops over constant
tables around small kernels, so that the code's size does not grow with the team and only the
tables do.

``<prefix>_control`` is O(n) per call, on the per-robot step's kernels and tables
(:mod:`petal.law.onboard`, :mod:`.team_c`, shared as they are): one bottom-up pass forms every
internal node's centroid c_m = Σ w_e c_e (point and velocity) from the tree's tables; at each
node the running means of :class:`petal.model.cbt.NodeTransform` give its shape vectors Z_l
(paper eqs. 3–5) and ``level_function`` (the one
:func:`petal.law.sliding_mode.sliding_mode_level` construction) their G_l, and the same running
means backwards give each child's offset from the node's share of Φ_M⁻¹ G; at the root G_c of
z_c; one top-down pass sums each robot's row Σ_k Φ⁻¹[i, k] G_k as its parent's share plus its
offset, and ``torque_function`` (B_i⁻¹ (a_i − A_i Ẋ_i − C_i), eq. 1, the robot's parameters a
table row) gives U_i; a velocity design's levels are of relative degree one and
``command_function`` maps each robot's point velocity to its command within its own limits. The
straight-line form evaluates the same law on Φ_M's rows; the two agree to rounding
(tests/codegen/test_structured_c.py: 1e-12 relative).

With ``[safety] method = "cbf"`` the control is the robots' maps ∘ filter ∘ nominal, as the
straight-line form's (:mod:`.filtered_c`): the robot loop stores every robot's a_nom,i, the
same hand-written filter with its grid neighbour search (:mod:`.safety_c`) filters them all,
and a second loop runs each robot's torque or command kernel on its filtered value
(:func:`.filtered_c.structured_filter_values`; tests/codegen/test_structured_safety.py:
1e-12 relative against the straight line and the CasADi controller).

The plant model (``<prefix>_plant_output``, ``<prefix>_plant_rhs``) is the design's plant of one
robot (:func:`petal.model.plant.build_plant` of that robot alone) per distinct robot
(parameters, torque or velocity limits), looped over the robots with each one's slice of the
state: the plant is robot by robot, so this is the same arithmetic.

What the form does not carry yet is refused in one line naming the key
(:func:`check_structured`); ``form = "auto"`` then falls back to the straight-line form, as it
does below :data:`CROSSOVER` robots, where the straight line is the faster call
(scripts/large_team_benchmark.py measures both).
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from .._version import __version__
from ..design import Design
from ..errors import DesignError
from ..law.onboard import LIMITS, check_onboard
from ..model.plant import KINEMATIC_STATE, Plant, build_plant
from ..native import abi
from .c_contract import call_contract
from .c_contract import header_lines as contract_lines
from .c_folder import CodeInfo
from .c_printer import CPrinter
from .controller import GeneratedCode, banner_text, control_interface
from .differentiator_c import differentiator_files
from .filtered_c import structured_filter_values
from .finite_guard import nonfinite
from .options import CodegenOptions
from .team_c import c_text, n_nodes, printed_functions, table_lines, team_tables
from .templating import render

CROSSOVER = 30
"""Robots from which ``form = "auto"`` writes the structured form: below it the straight-line
call is faster (``scripts/large_team_benchmark.py --crossover``, gcc -O2, flat groups of 10,
the best of five interleaved runs: straight/structured ns per robot 0.66 at 3 robots, 0.69 at
10, 0.96 at 20, 1.10 at 30, 1.12 at 100 in one run; 1.05 at 100 in another)."""

MAX_ROBOT_KINDS = 16
"""Distinct robots (parameters, torque limit) the structured plant has a kernel for."""

#: Per robot, the widths of the plant state's blocks (each block is width × n in x).
STATE_BLOCKS = {"constraint-exact": (2, 2, 1), "six-state": (2, 2, 1, 1),
                "wheel-axis": (2, 1, 1, 1), KINEMATIC_STATE: (2, 1)}

#: The tables of :func:`.team_c.team_tables` the structured controller reads.
TABLES = ("up", "weight", "node_start", "node_child", "node_z", "node_custom", "scale",
          "custom", "level_of", "gains", "zd")


def check_structured(design: Design, plant: Plant | None = None) -> None:
    """Refuse, in one line naming the key, what the structured form does not carry yet: what
    the per-robot step refuses but the safety filter (:func:`petal.law.onboard.check_onboard`:
    the super-twisting state, a velocity design's team limit factor), a velocity design's
    potential, a lifted plant, actuator lags on some robots only, more than
    :data:`MAX_ROBOT_KINDS` distinct robots."""
    check_onboard(design, "the structured form (--form structured)", team_filter=True)
    act = design.actuation
    if act.velocity and design.potential is not None:
        raise DesignError(f"potential: the structured form (--form structured) carries the "
                          f"potential of torque designs only yet (robot.interface = "
                          f"{act.interface!r})")
    if plant is not None and plant.constants:
        raise DesignError("plant: the structured form does not carry a lifted plant")
    if plant is not None and tuple(plant.robots) != tuple(design.robots):
        # one robot table serves the controller's kernels and the plant's
        raise DesignError("plant: the structured form builds the controller and the plant "
                          "from one robot table; a plant whose robots differ from the "
                          "design's is not carried")
    robots = design.robots if plant is None else plant.robots
    lags = {r.actuator_lag is None for r in robots}
    if len(lags) > 1:
        raise DesignError("robot.actuator_lag: the structured form's plant needs it on every "
                          "robot or on none")
    if len(robot_kinds(design, plant)[0]) > MAX_ROBOT_KINDS:
        raise DesignError(f"robot.overrides: the structured form's plant has a kernel per "
                          f"distinct robot, at most {MAX_ROBOT_KINDS}")


def carries(design: Design, plant: Plant | None = None) -> bool:
    """True when :func:`check_structured` accepts ``design`` (with ``plant``)."""
    try:
        check_structured(design, plant)
    except DesignError:
        return False
    return True


def generate_structured(design: Design, options: CodegenOptions,
                        plant: Plant | None = None) -> GeneratedCode | None:
    """The folder of :func:`petal.codegen.controller.generate` in the structured form, or
    None where ``options.form == "auto"`` picks the straight line (fewer than
    :data:`CROSSOVER` robots, or a design the form does not carry)."""
    if options.form == "auto" and (design.n_robots < CROSSOVER or not carries(design, plant)):
        return None
    check_structured(design, plant)
    prefix = options.resolved_prefix(design)
    real, precision, n = f"{prefix}_real", options.precision, design.n_robots
    printer = CPrinter(precision)
    kinds, kind_of = robot_kinds(design, plant)
    plants = [_robot_plant(design, plant, kind) for kind in kinds]
    state = plants[0].state
    contract = call_contract(design, prefix, precision)
    blocks = STATE_BLOCKS[state] + ((2,) if plants[0].lag_states else ())
    values = {"banner": banner_text(design, precision), "prefix": prefix, "P": prefix.upper(),
              "real": real, "precision": precision, "n": n, "n2": 2 * n,
              "ns": sum(blocks) * n, "state": state, "ok": abi.OK,
              "err_nonfinite": abi.ERR_NONFINITE,
              "err_nonfinite_output": abi.ERR_NONFINITE_OUTPUT,
              "contract": c_text(contract_lines(contract)), "safety_filter": "",
              **control_interface(design, prefix, real),
              "nonfinite_inputs": _array_guard(prefix, ["t"], [("X", 2 * n), ("theta", n)]
                                               if design.actuation.velocity else
                                               [("X", 2 * n), ("Xdot", 2 * n), ("theta", n),
                                                ("thetadot", n)]),
              "nonfinite_outputs": _array_guard(prefix, [], [("U_new", 2 * n)]),
              "n_nodes": n_nodes(design), "zero": printer.const(0.0),
              "one": printer.const(1.0),
              "tables": c_text(controller_tables(design, prefix, real, precision, kind_of)),
              **_robot_values(design, prefix, real),
              "functions": c_text(printed_functions(design, printer, prefix, real,
                                                    common_subexpressions, surface=True)
                                  + _plant_kernels(plants, printer, prefix, real)),
              **_plant_loops(blocks, len(kinds), prefix),
              **potential_values(design, prefix, real, printer)}
    n2 = 2 * n   # the filter's and its export's guards: loops, as _control's
    values.update(structured_filter_values(
        design, prefix, real, precision, values["robot_step"],
        _array_guard(prefix, [], [("X", n2), ("Xdot", n2), ("a_nom", n2)]),
        _array_guard(prefix, [f"diag_new[{k}]" for k in range(4)], [("a_new", n2)])))
    values["team_passes"] = render("team_passes.c.in", values)
    files = {f"{prefix}.h": render("controller.h.in", values),
             f"{prefix}.c": render("controller_structured.c.in", values),
             f"{prefix}_model.c": render("model.c.in", values),
             f"{prefix}_model.h": render("model.h.in", values),
             **differentiator_files(design, values, precision)}
    info = CodeInfo(__version__, design.name, design.fingerprint(), precision, n,
                    values["ns"], state, contract, design.actuation.interface, False,
                    differentiator=design.simulation.sensing.velocities == "differentiator")
    return GeneratedCode(prefix, files, info)


def common_subexpressions(f: ca.Function) -> ca.Function:
    """``f`` with its repeated subexpressions computed once (:func:`casadi.cse`): the same
    operations on the same values, so the same results; the torque kernel's sin θ and cos θ,
    evaluated three times each as derived (each is a libm call, which the C compiler may not
    merge: sin and cos may set errno), once."""
    inputs = f.sx_in()
    return ca.Function(f.name(), inputs, ca.cse(f.call(inputs)), f.name_in(), f.name_out())


def robot_kinds(design: Design, plant: Plant | None) -> tuple[list[int], list[int]]:
    """The first robot of each distinct kind (parameters, torque limit, velocity limits), in
    order of appearance, and each robot's kind."""
    robots = design.robots if plant is None else plant.robots
    limits = tuple(design.torque_limits if plant is None else plant.torque_limits)
    keys: list[tuple] = []
    first, kind_of = [], []
    for i, robot in enumerate(robots):
        key = (robot, limits[i] if limits else None, design.actuation.limits(i))
        if key not in keys:
            keys.append(key)
            first.append(i)
        kind_of.append(keys.index(key))
    return first, kind_of


def _robot_plant(design: Design, plant: Plant | None, i: int) -> Plant:
    """The design's plant of robot ``i`` alone (its torque limit, its velocity limits)."""
    robots = design.robots if plant is None else plant.robots
    limits = tuple(design.torque_limits if plant is None else plant.torque_limits)
    state = design.simulation.state if plant is None else plant.state
    act = design.actuation
    alone = replace(act, **{name: (getattr(act, name)[i],) for name in LIMITS
                            if getattr(act, name)})
    return build_plant([robots[i]], state, (limits[i],) if limits else (), alone)


def _robot_values(design: Design, prefix: str, real: str) -> dict[str, str | int]:
    """The template values a torque and a velocity design differ in: the evaluation's
    parameters, the per-robot locals and kernel call, and which reference the root reads
    (a velocity design's levels are of relative degree one: ż_cd in place of z̈_cd; its
    velocities are not inputs, and the law does not read them: zeros in their place)."""
    kernel = f"{prefix}_kind_params[{prefix}_robot_kind[i]]"
    if design.actuation.velocity:
        return {"eval_params": f"{real} t, const {real} X[], const {real} theta[], {real} U[]",
                "robot_locals": f"th[1], u[2], Xdot[{2 * design.n_robots}] = {{0}}",
                "robot_step": f"    th[0] = theta[i];\n"
                              f"    {prefix}_robot_command({kernel}, th, a, U + 2 * i, u);\n",
                "zdd_index": 2}
    return {"eval_params": f"{real} t, const {real} X[], const {real} Xdot[],\n"
                           f"    const {real} theta[], const {real} thetadot[], {real} U[]",
            "robot_locals": "th[1], thd[1]",
            "robot_step": f"    th[0] = theta[i];\n    thd[0] = thetadot[i];\n"
                          f"    {prefix}_robot_torque({kernel}, th, thd, Xdot + 2 * i, a, "
                          "U + 2 * i);\n",
            "zdd_index": 4}


def controller_tables(design: Design, prefix: str, real: str, precision: str,
            kind_of: list[int]) -> list[str]:
    """The controller's tables (:data:`TABLES`), each robot kind's parameters (the torque
    kernel's [m, I, d, R, r], the command kernel's [d, R, r, limits]) and each robot's kind
    (its parameters' row and plant kernel: n ints where a row per robot was 5n reals, less
    memory for a large team's call)."""
    largest = float(np.finfo(np.float32 if precision == "float" else np.float64).max)
    tables = team_tables(design, largest)
    first = [kind_of.index(k) for k in range(max(kind_of) + 1)]
    params = tables["params"][first]
    lines: list[str] = []
    for name in TABLES + (("pot_mask",) if design.potential is not None else ()):
        lines += table_lines(prefix, real, name, tables[name], precision)
    return (lines + table_lines(prefix, real, "kind_params", params, precision)
            + table_lines(prefix, real, "robot_kind", np.array(kind_of, int), precision))


ALL_PAIRS = """
/* Every robot's repulsion f_j and its rate, summed over all n(n-1)/2 pairs in the team law's
 * order (f_j += f_jl, f_l -= f_jl for j < l; no potential.cutoff: O(n^2) per call). */
static void {p}_pairs(const {real} X[], const {real} Xdot[], {real} f[], {real} fdot[]) {{
  int j, l;
  {real} d[2], ddot[2], fjl[2], fjl_dot[2];
  for (j = 0; j < 2 * {P}_N_ROBOTS; ++j) f[j] = fdot[j] = {zero};
  for (j = 0; j < {P}_N_ROBOTS - 1; ++j) {{
    for (l = j + 1; l < {P}_N_ROBOTS; ++l) {{
      d[0] = X[2 * j] - X[2 * l];
      d[1] = X[2 * j + 1] - X[2 * l + 1];
      ddot[0] = Xdot[2 * j] - Xdot[2 * l];
      ddot[1] = Xdot[2 * j + 1] - Xdot[2 * l + 1];
      {p}_robot_pair(d, ddot, fjl, fjl_dot);
      f[2 * j] += fjl[0];
      f[2 * j + 1] += fjl[1];
      f[2 * l] -= fjl[0];
      f[2 * l + 1] -= fjl[1];
      fdot[2 * j] += fjl_dot[0];
      fdot[2 * j + 1] += fjl_dot[1];
      fdot[2 * l] -= fjl_dot[0];
      fdot[2 * l + 1] -= fjl_dot[1];
    }}
  }}
}}
"""
NODE_POTENTIAL = """    if ({p}_pot_mask[k]) {{   /* F_pot,k: Z_k of the repulsions, and its rate */
      fpot = Z[2];
      fpot_dot = Z[3];
    }} else {{
      fpot = fpot_dot = zero;
    }}
"""
ROOT_POTENTIAL = """  if ({p}_pot_mask[{P}_N_ROBOTS - 1]) {{   /* z_c: the mean repulsion */
    fpot = c[2] + root;
    fpot_dot = c[3] + root;
  }}
"""


def potential_values(design: Design, prefix: str, real: str, printer: CPrinter,
                     rate: bool = False) -> dict[str, str | int]:
    """The template values of the potential: the robots' repulsions f_j and rates ḟ_j as two
    more channels of the tree (their Z_k is F_pot,k, read on a level that carries it), by
    the grid pair loop within ``potential.cutoff`` (:mod:`.potential_c`, O(n k)) or all
    pairs through the per-robot step's pair kernel (O(n²)); without a ``[potential]`` two
    channels and none of this. ``rate``: the rate in the robust mode too, which its law does
    not read (the measuring probe reports it)."""
    P, n2 = prefix.upper(), 2 * design.n_robots
    spec = design.potential
    if spec is None:
        return {"channels": 2, "channel_doc": "", "mask_doc": "", "node_potential": "",
                "root_potential": "", "pair_source": "",
                "pair_declare": f"  const {real} *const team[{P}_CHANNELS] = {{X, Xdot}};\n",
                "pair_call": ""}
    names = {"p": prefix, "P": P, "real": real, "zero": printer.const(0.0)}
    if spec.cutoff is None:
        source = ALL_PAIRS.format(**names)
        call = f"  {prefix}_pairs(X, Xdot, f, fdot);\n"
    else:
        from .potential_c import potential_c_source
        from .safety_c import grid_c_source

        exact = spec.mode == "exact" or rate
        source = "\n" + grid_c_source(prefix, printer.precision, design.n_robots) + "\n" + \
            potential_c_source(prefix, printer.precision,
                               replace(spec, mode="exact") if exact else spec, design.n_robots)
        call = (f"  {prefix}_potential_eval(X, Xdot, f, fdot);\n" if exact else
                f"  {prefix}_potential_eval(X, f);\n"
                f"  for (i = 0; i < {n2}; ++i) fdot[i] = {names['zero']};   /* robust: unread */\n")
    return {"channels": 4, "channel_doc": ", repulsion, its rate",
            "mask_doc": " and whether it carries the potential",
            "node_potential": NODE_POTENTIAL.format(**names),
            "root_potential": ROOT_POTENTIAL.format(**names), "pair_source": source,
            "pair_declare": f"  {real} f[{n2}], fdot[{n2}];\n"
                            f"  const {real} *const team[{P}_CHANNELS] = {{X, Xdot, f, fdot}};\n",
            "pair_call": call}


def _array_guard(prefix: str, scalars: list[str], arrays: list[tuple[str, int]]) -> str:
    """The finite guard (:func:`.finite_guard.nonfinite`) of ``scalars`` and of each array
    through ``<prefix>_zero_sum`` (a loop: the guard's text does not grow with the team)."""
    return nonfinite([*scalars, *(f"{prefix}_zero_sum({name}, {length})"
                                  for name, length in arrays)])


def _plant_kernels(plants: list[Plant], printer: CPrinter, prefix: str,
                   real: str) -> list[str]:
    """``<prefix>_plant_output_<k>`` and ``<prefix>_plant_rhs_<k>`` of each robot kind."""
    lines: list[str] = []
    for k, plant in enumerate(plants):
        lines += printer.function([f"static void {prefix}_plant_output_{k}(const {real} x[], "
                                   f"{real} X[], {real} Xdot[],",
                                   f"    {real} theta[], {real} thetadot[]) {{"],
                                  common_subexpressions(plant.output), real, ["x"],
                                  ["X", "Xdot", "theta", "thetadot"])
        lines += printer.function([f"static void {prefix}_plant_rhs_{k}(const {real} x[], "
                                   f"const {real} U[], {real} xdot[]) {{"],
                                  common_subexpressions(plant.rhs), real, ["x", "U"], ["xdot"])
    return lines


def _plant_loops(blocks: tuple[int, ...], kinds: int, prefix: str) -> dict[str, str]:
    """The plant loops' gather of robot i's state slice, the calls of its kind's kernels and
    the scatter of its state's rate (blocks: per robot widths, each block width × n in x)."""
    P = prefix.upper()
    gather, scatter, at, start = [], [], 0, 0
    for width in blocks:
        for j in range(width):
            where = f"{start} * {P}_N_ROBOTS + {width} * i + {j}" if start else f"{width} * i + {j}"
            gather.append(f"    xi[{at}] = x[{where}];")
            scatter.append(f"    xdot[{where}] = dxi[{at}];")
            at += 1
        start += width
    # the last kind is the default: every path writes the rate (the table holds 0..kinds−1)
    label = [f"case {k}" for k in range(kinds - 1)] + ["default"]
    output = "".join(f"    {label[k]}: {prefix}_plant_output_{k}(xi, X + 2 * i, Xdot + 2 * i, "
                     f"theta + i, thetadot + i); break;\n" for k in range(kinds))
    rhs = "".join(f"    {label[k]}: {prefix}_plant_rhs_{k}(xi, U + 2 * i, dxi); break;\n"
                  for k in range(kinds))
    return {"gather": c_text(gather), "scatter": c_text(scatter), "output_cases": output,
            "rhs_cases": rhs, "robot_states": at,
            "blocks": "blocks of " + ", ".join(f"{w}" for w in blocks) + " per robot"}
