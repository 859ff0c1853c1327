"""The plant with its constants as runtime inputs: one compiled plant for every set of robot
parameters (a model-mismatch sweep, ``plant.*`` varied, compiles nothing per run).

The plant's ``output`` and ``rhs`` (:mod:`petal.model.plant`) are CasADi graphs in which the robot
parameters m, I, d, R, r have been folded into constants. :func:`lift_constants` rebuilds such
a graph with every *use* of a constant replaced by an input q_k; the graph is otherwise the
same instruction for instruction, so evaluating it at q = the constants is the same IEEE
operations on the same values: the same bits as the folded plant.

Two parameter sets give the same lifted graph when folding built the same structure from them
(it does, except where a folded value is exactly 0 or ±1 and CasADi simplifies the operation
away, e.g. x·1 → x); :func:`constants_for` checks this instruction by instruction and returns
None when it fails, and the caller then compiles that plant as before.

The lifted :class:`~petal.model.plant.Plant` integrates the augmented state x̃ = [x, q, c, d]: the
plant state x, the constants q, each robot's two traction scales c (for the measuring probe's
traction ratios, :mod:`petal.verification.traction`) and the robots' offsets d (for its
constraint residual), with q̇ = 0, ċ = 0 and ḋ = 0. RK4 keeps a state whose derivative is
zero bit for bit (x + h·0 = x), so the C stepper, the measuring loop and the sampled loop
need no new argument: the constants ride in the state the caller already passes
(``Plant.initial_state`` appends them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import cache

import casadi as ca

from ..model.plant import Plant, build_plant
from ..model.robot import RobotParams
from .instructions import DATA, OPERATIONS, Program


class _Constant(float):
    """A constant's value in the work vector (each use of it becomes a fresh input)."""


def lift_constants(f: ca.Function) -> tuple[ca.Function, tuple[float, ...]]:
    """(g, q): ``g(inputs..., q)`` is ``f`` with the k-th use of a constant read from ``q[k]``
    (uses counted in the order of ``f``'s instructions), and ``q`` those constants."""
    program = Program(f)
    ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    uses: list[float] = []
    q_entries: list = []

    def use(value):
        if isinstance(value, _Constant):     # a use of a constant: a fresh input
            uses.append(float(value))
            q_entries.append(ca.SX.sym(f"q_{len(uses) - 1}"))
            return q_entries[-1]
        return value

    ops = {op: _rebuild(code) for op, code in _CODES.items()}
    values = program.evaluate([[x.nz[k] for k in range(x.nnz())] for x in ins], ops, _Constant,
                              zero=0.0, use=use)
    outs = []
    for i in range(f.n_out()):
        out, found = ca.SX(f.sparsity_out(i)), f.sparsity_out(i).find()
        for nz, place in enumerate(found):
            out.nz[nz] = values[i][place]
        outs.append(out)
    q = ca.vertcat(*q_entries) if q_entries else ca.SX.sym("q", 0)
    return ca.Function(f"{f.name()}_lifted", [*ins, q], outs), tuple(uses)


#: Every operation by its CasADi number, rebuilt as the same SX operation.
_CODES = {name: code for code, name in OPERATIONS.items() if name not in DATA}


def _rebuild(code: int):
    def op(*operands):
        return (ca.SX.unary(code, operands[0]) if len(operands) == 1
                else ca.SX.binary(code, operands[0], operands[1]))
    return op


def constant_uses(f: ca.Function) -> tuple[tuple, tuple[float, ...]]:
    """(structure, values) of ``f``: its instructions with each operand named by the
    instruction that computed it, or as a constant, and the constants' values use by use (the
    order of :func:`lift_constants`'s q). Two plants with one structure run on one lifted
    graph; CasADi's sharing of equal constants does not change the structure."""
    constant: dict[int, float] = {}
    producer: dict[int, int] = {}
    structure: list[tuple] = []
    values: list[float] = []
    for ins in Program(f):
        if ins.op == "OP_CONST":
            constant[ins.slot] = ins.value
            continue
        if ins.op == "OP_INPUT":
            structure.append((ins.code, *ins.place))
        else:
            operands = []
            for slot in ins.operands:
                if slot in constant:
                    values.append(constant[slot])
                    operands.append(-1)
                else:
                    operands.append(producer[slot])
            structure.append((ins.code, tuple(operands),
                              ins.place if ins.op == "OP_OUTPUT" else ()))
        if ins.op != "OP_OUTPUT":
            producer[ins.slot] = len(structure) - 1
            constant.pop(ins.slot, None)
    return tuple(structure), tuple(values)


def lifted_plant(plant: Plant) -> Plant:
    """``plant`` over the augmented state [x, q, d] (module docstring), at its own constants."""
    g_out, q_out = lift_constants(plant.output)
    g_rhs, q_rhs = lift_constants(plant.rhs)
    n, core = len(plant.robots), plant.core_states
    nq = len(q_out) + len(q_rhs)
    x_aug, U = ca.SX.sym("x", core + nq + 3 * n), ca.SX.sym("U", 2 * n)
    x, q = x_aug[:core], x_aug[core:core + nq]
    outputs = g_out(x, q[:len(q_out)])
    # q̇ = 0, ċ = 0 and ḋ = 0 as dense zeros: the C rhs writes every entry of ẋ
    xdot = ca.densify(ca.vertcat(g_rhs(x, U, q[len(q_out):]), ca.SX.zeros(nq + 3 * n, 1)))
    output = ca.Function("plant_output", [x_aug], list(outputs), ["x"],
                         ["X", "Xdot", "theta", "thetadot"])
    rhs = ca.Function("plant_rhs", [x_aug, U], [xdot], ["x", "U"], ["xdot"])
    return replace(plant, output=output, rhs=rhs,
                   constants=_state_tail(q_out, q_rhs, plant.robots),
                   offset_entries=_offset_entries(outputs[3], x_aug, core + nq + 2 * n),
                   traction_entries=tuple(range(core + nq, core + nq + 2 * n)))


def _offset_entries(thetadot: ca.SX, x_aug: ca.SX, tail: int) -> tuple[int, ...]:
    """Per robot, the state entry the probe reads d from. Where the plant's turn rate is
    v / d (the constraint-exact state), it is that divisor's entry: in the folded plant the
    probe's d and the divisor are one constant, and CasADi simplifies d·(v/d) to v; the
    lifted graph must see one symbol there too to do the same. Else the tail entry of d."""
    entries = []
    for i in range(thetadot.numel()):
        rate, entry = thetadot[i], tail + i
        if rate.is_op(ca.OP_DIV) and rate.dep(1).is_symbolic():
            entry = next(j for j in range(x_aug.numel())
                         if ca.is_equal(rate.dep(1), x_aug[j]))
        entries.append(entry)
    return tuple(entries)


@cache
def _lifted_model(robots: tuple[RobotParams, ...], state: str,
                  torque_limits: tuple) -> tuple[Plant, tuple]:
    folded = build_plant(robots, state, torque_limits)
    structure = (constant_uses(folded.output)[0], constant_uses(folded.rhs)[0])
    return lifted_plant(folded), structure


def lifted_for(model_robots: Sequence[RobotParams], state: str, torque_limits: Sequence,
               robots: Sequence[RobotParams]) -> Plant | None:
    """The lifted plant of ``model_robots`` (the graph a library is compiled from) carrying
    the constants of ``robots``, or None when the plant of ``robots`` folds to another
    structure (then it must be compiled itself), or with ``robot.actuator_lag`` (its τ
    states sit where the lifted constants go: compiled itself too)."""
    if any(r.actuator_lag is not None for r in (*model_robots, *robots)):
        return None
    nominal, structure = _lifted_model(tuple(model_robots), state, tuple(torque_limits))
    folded = build_plant(tuple(robots), state, tuple(torque_limits))
    (out_structure, out_values), (rhs_structure, rhs_values) = (
        constant_uses(folded.output), constant_uses(folded.rhs))
    if (out_structure, rhs_structure) != structure:
        return None
    return replace(nominal, robots=tuple(robots),
                   constants=_state_tail(out_values, rhs_values, robots))


def _state_tail(output_uses: tuple, rhs_uses: tuple, robots) -> tuple[float, ...]:
    """The lifted state's tail [q, c, d]: the output's constants, the rhs's, the traction
    scales, the offsets."""
    return (*output_uses, *rhs_uses, *(float(c) for r in robots for c in r.traction_scales),
            *(float(r.offset) for r in robots))

