"""Each level's share of the wheel torques (verify's level torques, the measuring probe).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

from ..model import robot as rb
from .sliding_mode import INTEGRAL_NAME

if TYPE_CHECKING:
    from ..design import Design


def level_torques_function(design: Design) -> ca.Function:
    """(t, X, Xdot, theta, thetadot) -> (τ_1, …, τ_L, τ_drift): the wheel torques
    B(θ)⁻¹ Φ_M⁻¹ of each level's law alone (its slice of F with the drift compensation taken
    out) and of the share that cancels the robots' own dynamics, −Φ_M (A Ẋ + C). U is their
    sum, so a robot spun fast shows its centripetal torque under drift, not under the level
    whose rows of Φ_M it shares. B⁻¹ is the controller's model (:mod:`petal.model.robot`); verify
    and the measuring probe split the torques by it. A velocity design's are each level's
    share of the command, unlimited (:func:`petal.law.commands.velocity_commands`), and 0.
    A super-twisting design's takes the integral state v as a sixth input."""
    n = design.n_robots
    t, X, Xdot = ca.SX.sym("t"), ca.SX.sym("X", 2 * n), ca.SX.sym("Xdot", 2 * n)
    theta, thetadot = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
    inputs = (t, X, Xdot, theta, thetadot)
    drift = design.symbolic.drift_compensation(*inputs)
    if design.gains.super_twisting:   # the integral state held by the period: a sixth input
        inputs = (*inputs, ca.SX.sym(INTEGRAL_NAME, 2 * n))
    laws = design.symbolic.virtual_input(*inputs) + drift

    def wheel_torques(blocks: list) -> ca.SX:
        if design.actuation.velocity:
            from .commands import velocity_commands

            return velocity_commands(design, theta, ca.vertcat(*blocks), limits=False)
        acc = design.cbt.inverse(blocks)
        return ca.vertcat(*[ca.mtimes(rb.input_matrix_inverse(p, theta[i]), acc[i])
                            for i, p in enumerate(design.robots)])

    outputs = []
    for lv in design.topology.levels:
        own = range(lv.offset, lv.offset + lv.size)
        outputs.append(wheel_torques([laws[2 * c:2 * c + 2] if c in own else ca.SX.zeros(2)
                                      for c in range(n)]))
    outputs.append(wheel_torques([-drift[2 * c:2 * c + 2] for c in range(n)]))
    return ca.Function("level_torques", list(inputs), outputs)
