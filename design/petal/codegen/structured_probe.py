"""The measuring probe in the structured form: ``<prefix>_probe`` (``petal_probe_fn``,
``runtime/petal_measure.h``) as loops over the structured controller's tables around its small
kernels (:mod:`.structured_c`, :mod:`.team_c`), so a measuring library can be built for a team
whose one-graph probe (:func:`petal.codegen.measuring.probe_function`) does not compile in
reasonable time.

The column is the one of ``probe_function``, component by component:

* U, s, e, F_pot, dF_pot/dt, Z, Ż: the structured controller's passes (``team_passes.c.in``,
  the one text both files render) record each Z component's values as they form its level law
  G_k (the level kernel writes the sliding surface s_k too: :func:`petal.law.onboard.
  level_function` with ``surface``); U_i = B_i⁻¹ (a_i − A_i Ẋ_i − C_i) with a = Φ_M⁻¹ G, the
  controller's operations;
* τ_l (:func:`petal.law.level_torques.level_torques_function`): the same passes with only the
  G_k of level l (the others 0), then B_i⁻¹ of each robot's share (:func:`wheel_function`);
  the passes are linear in G, so the τ_l and τ_drift sum to U;
* τ_drift = B_i⁻¹ (−A_i Ẋ_i − C_i): Φ_M⁻¹ Φ_M (A Ẋ + C) is each robot's own drift (the torque
  kernel at a = 0);
* the constraint drift d_i θ̇_i − (−sin θ_i ẋ_i + cos θ_i ẏ_i) and each wheel's traction ratio
  ρ (:func:`petal.model.traction.wheel_ratios` at the applied torque): one kernel per robot
  kind (its offset, traction scales and torque limit folded in, :func:`robot_function`);
* xdot = the structured plant's rhs at U.

Per call it is O(n (L + 1)): the passes run once for U and once per level. What it does not
carry is refused in one line naming the key (:func:`check_structured_probe`).
"""

from __future__ import annotations

import casadi as ca

from ..design import Design
from ..errors import DesignError
from ..law.onboard import ROBOT_PARAMETERS
from ..model import robot as rb
from ..model.plant import Plant, saturate
from ..model.traction import wheel_ratios
from .c_printer import CPrinter
from .structured_c import (
    check_structured,
    common_subexpressions,
    controller_tables,
    potential_values,
    robot_kinds,
)
from .team_c import c_text, n_nodes, printed_functions
from .templating import render


def check_structured_probe(design: Design, plant: Plant | None = None) -> None:
    """Refuse, in one line naming the key, what the structured probe does not carry: what the
    structured form refuses (:func:`.structured_c.check_structured`), the safety filter, a
    velocity design, and ``[requirements]`` (their signals function is the one-graph form)."""
    check_structured(design, plant)
    if design.safety.active:   # the structured controller carries it; the probe's U would not
        raise DesignError(f"safety.method = {design.safety.method!r}: the structured measuring "
                          "probe does not carry the safety filter yet")
    if design.actuation.velocity:
        raise DesignError(f"robot.interface = {design.actuation.interface!r}: the structured "
                          "measuring probe carries torque designs only yet")
    if design.requirements:
        raise DesignError("requirements: the structured measuring probe does not carry the "
                          "requirements' signals yet")


def carries_probe(design: Design, plant: Plant | None = None) -> bool:
    """True when :func:`check_structured_probe` accepts ``design`` (with ``plant``)."""
    try:
        check_structured_probe(design, plant)
    except DesignError:
        return False
    return True


def wheel_function() -> ca.Function:
    """(params, theta, a) → τ = B(θ)⁻¹ a of one robot (its parameters
    :data:`petal.law.onboard.ROBOT_PARAMETERS` as inputs): a level's share of the torques."""
    params, theta, a = ca.SX.sym("params", len(ROBOT_PARAMETERS)), ca.SX.sym("theta"), \
        ca.SX.sym("a", 2)
    robot = rb.RobotParams(**{name: params[i] for i, name in enumerate(ROBOT_PARAMETERS)})
    tau = ca.mtimes(rb.input_matrix_inverse(robot, theta), a)
    return ca.Function("wheel", [params, theta, a], [ca.densify(tau)],
                       ["params", "theta", "a"], ["tau"])


def robot_function(robot: rb.RobotParams, limit: float | None) -> ca.Function:
    """(theta, thetadot, Xdot, U) → (drift, rho) of one robot: its constraint drift
    d θ̇ − (−sin θ ẋ + cos θ ẏ) and its wheels' traction ratios at the applied torque (U
    clipped at ±``limit``), as :func:`petal.codegen.measuring.probe_function` forms them."""
    theta, thetadot = ca.SX.sym("theta"), ca.SX.sym("thetadot")
    xdot, U = ca.SX.sym("Xdot", 2), ca.SX.sym("U", 2)
    drift = float(robot.offset) * thetadot - (-ca.sin(theta) * xdot[0]
                                              + ca.cos(theta) * xdot[1])
    applied = saturate(U, (limit,)) if limit is not None else U
    rho = wheel_ratios(robot.traction_scales, applied, theta, thetadot, xdot[0], xdot[1],
                       ops=ca)
    return ca.Function("robot", [theta, thetadot, xdot, U], [drift, ca.vertcat(*rho)],
                       ["theta", "thetadot", "Xdot", "U"], ["drift", "rho"])


def probe_layout(design: Design) -> dict[str, int]:
    """Where each part of the column starts (``runtime/petal_measure.h``; m = 2n)."""
    n2, L = 2 * design.n_robots, len(design.topology.levels)
    parts = [("s", n2), ("e", n2)]
    parts += [("fpot", n2), ("fpot_dot", n2)] if design.potential is not None else []
    parts += [("tau", n2 * L), ("drift", n2 // 2), ("z", n2), ("zdot", n2),
              ("drift_torque", n2), ("rho", n2)]
    at, where = n2, {}
    for name, size in parts:
        where[name] = at
        at += size
    return {**where, "size": at}


def structured_probe_source(design: Design, prefix: str, plant: Plant) -> str:
    """C (double) of ``<prefix>_probe`` in the structured form, compiled beside the structured
    controller and plant of ``generate(design, CodegenOptions(precision="double",
    form="structured"), plant=plant)`` (it calls ``<prefix>_plant_output`` and ``_rhs``)."""
    check_structured_probe(design, plant)
    real, n = f"{prefix}_real", design.n_robots
    printer = CPrinter("double")
    first, kind_of = robot_kinds(design, plant)
    limits = tuple(plant.torque_limits)
    functions = printed_functions(design, printer, prefix, real, common_subexpressions,
                                  surface=True)
    functions += printer.function([f"static void {prefix}_robot_wheel(const {real} params[5], "
                                   f"const {real} theta[1], const {real} a[2], {real} tau[2]) {{"],
                                  common_subexpressions(wheel_function()), real,
                                  ["params", "theta", "a"], ["tau"])
    for k, i in enumerate(first):
        functions += printer.function(
            [f"static void {prefix}_probe_robot_{k}(const {real} theta[1], const {real} "
             f"thetadot[1], const {real} Xdot[2],", f"    const {real} U[2], {real} drift[1], "
             f"{real} rho[2]) {{"],
            common_subexpressions(robot_function(plant.robots[i], limits[i] if limits else None)),
            real, ["theta", "thetadot", "Xdot", "U"], ["drift", "rho"])
    at = probe_layout(design)
    label = [f"case {k}" for k in range(len(first) - 1)] + ["default"]
    cases = "".join(f"    {label[k]}: {prefix}_probe_robot_{k}(th, thd, Xdot + 2 * i, out + 2 * i, "
                    f"out + {at['drift']} + i, out + {at['rho']} + 2 * i); break;\n"
                    for k in range(len(first)))
    values = {"prefix": prefix, "P": prefix.upper(), "real": real, "n2": 2 * n, "n4": 4 * n,
              "n5": 5 * n, "n_nodes": n_nodes(design), "zero": printer.const(0.0),
              "one": printer.const(1.0), "zdd_index": 4, "n_levels": len(design.topology.levels),
              "tables": c_text(controller_tables(design, prefix, real, "double", kind_of)),
              "functions": c_text(functions), "robot_cases": cases,
              **{f"at_{name}": where for name, where in at.items()},
              "at_fpot": (f"out + {at['fpot']}, out + {at['fpot_dot']}"
                          if design.potential is not None else "0, 0"),
              **potential_values(design, prefix, real, printer, rate=True)}
    values["team_passes"] = render("team_passes.c.in", values)
    return render("probe_structured.c.in", values)


__all__ = ["carries_probe", "check_structured_probe", "probe_layout",
           "robot_function", "structured_probe_source", "wheel_function"]
