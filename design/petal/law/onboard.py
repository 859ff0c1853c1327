"""The law one robot evaluates onboard (docs/c-abi.md, "One controller per robot").

The team's law (:mod:`petal.law.derive`) gives robot i the torques

    U_i = B_i(θ_i)⁻¹ (Σ_k Φ⁻¹[i, k] G_k − (A_i Ẋ_i + C_i))

because Φ_M⁻¹ Φ_M (A Ẋ + C) is robot i's own drift: of the other robots it needs only the
Z components k with Φ⁻¹[i, k] ≠ 0 (its groups' shape vectors, the shape vectors of every node
above it and z_c) and their rates, each Z_k = Σ_j Φ[k, j] X_j from the teammates' positions
and velocities (paper eqs. 3–5). Every G_k is the same construction,
:func:`petal.law.sliding_mode.sliding_mode_level` on one 2-vector with that level's λ_k and
K_k = δ_k/ε_k as inputs, so the robot's code is three small functions whatever the team's size,
and the team enters only through constant tables (:mod:`petal.codegen.onboard_c`):

* :func:`reference_function` — t → (z_cd, ż_cd, z̈_cd), the desired centroid and its exact
  derivatives (the team law's :func:`petal.law.derive.desired_centroid`);
* :func:`level_function` — (e_k, ė_k, Z̈_kd, [λ_k, K_k]) → G_k for one Z component
  (a velocity design's relative degree one: Ż_kd in place of Z̈_kd, ė_k unread);
* :func:`torque_function` — ([m, I, d, R, r], θ_i, θ̇_i, Ẋ_i, a_i) → U_i =
  B_i⁻¹ (a_i − A_i Ẋ_i − C_i), with the robot's parameters as inputs (paper eq. 1).

What a robot cannot compute from positions and velocities alone is refused here (one line):
the potential's repulsion and the safety filter couple every pair's state, and a velocity
design's commands are the kinematic map of :mod:`petal.law.commands`, not this torque map.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca

from ..errors import DesignError
from ..model import robot as rb
from .derive import desired_centroid
from .sliding_mode import sliding_mode_level

if TYPE_CHECKING:
    from ..design import Design

#: The parameters of :func:`torque_function`'s first input, in its order.
ROBOT_PARAMETERS = ("mass", "inertia", "offset", "axle", "wheel_radius")


def check_onboard(design: Design) -> None:
    """Refuse, in one line naming the key, a design whose law one robot cannot evaluate from
    its teammates' positions and velocities with this version."""
    if design.actuation.velocity:
        raise DesignError(f"robot.interface = {design.actuation.interface!r}: --onboard "
                          "emits the torque interface only so far")
    if design.potential is not None:
        raise DesignError("potential: --onboard does not carry the collision-avoidance "
                          "potential yet (each robot would need every pair's repulsion)")
    if design.safety.active:
        raise DesignError(f"safety.method = {design.safety.method!r}: --onboard does not "
                          "carry the safety filter yet")


@dataclass(frozen=True)
class _SymbolicGains:
    """λ_k and K_k as CasADi symbols: the one level construction with the gains as inputs."""

    lam: Any
    reaching_rate: Any


def reference_function(design: Design) -> ca.Function:
    """t → (z_cd, ż_cd, z̈_cd) (2 each)."""
    t = ca.SX.sym("t")
    # dense: the C writes every component (a constant rate's zero too)
    return ca.Function("reference", [t], [ca.densify(v) for v in desired_centroid(design, t)],
                       ["t"],
                       ["zcd", "zcd_dot", "zcd_ddot"])


def level_function(design: Design) -> ca.Function:
    """(e, edot, zdd, gains) → G for one Z component (2-vectors; gains = [λ_k, K_k])."""
    e, edot, zdd = ca.SX.sym("e", 2), ca.SX.sym("edot", 2), ca.SX.sym("zdd", 2)
    gains = ca.SX.sym("gains", 2)
    _, g = sliding_mode_level(e, edot, zdd, _SymbolicGains(gains[0], gains[1]),
                              design.gains.switching, design.gains.boundary_layer,
                              control_period=design.simulation.control_period,
                              relative_degree=1 if design.actuation.velocity else 2)
    return ca.Function("level", [e, edot, zdd, gains], [ca.densify(g)],
                       ["e", "edot", "zdd", "gains"], ["G"])


def torque_function() -> ca.Function:
    """(params, theta, thetadot, Xdot, a) → U: B⁻¹ (a − A Ẋ − C) of one robot (eq. 1), its
    parameters (:data:`ROBOT_PARAMETERS`) as inputs so every robot shares the function."""
    params = ca.SX.sym("params", len(ROBOT_PARAMETERS))
    theta, thetadot = ca.SX.sym("theta"), ca.SX.sym("thetadot")
    xdot, a = ca.SX.sym("Xdot", 2), ca.SX.sym("a", 2)
    robot = rb.RobotParams(**{name: params[i] for i, name in enumerate(ROBOT_PARAMETERS)})
    u = ca.mtimes(rb.input_matrix_inverse(robot, theta),
                  a - rb.drift_acceleration(robot, theta, thetadot, xdot))
    return ca.Function("torque", [params, theta, thetadot, xdot, a], [ca.densify(u)],
                       ["params", "theta", "thetadot", "Xdot", "a"], ["U"])


def brake_rate(design: Design) -> float:
    """λ_b of the safe policy Ẍ_i = −λ_b Ẋ_i (the point brakes to rest, and with it the
    wheels: Ẋ = v e_θ + d θ̇ n_θ is invertible for d ≠ 0): the largest level's λ_k, the
    fastest decay the design's own gains already ask of an error rate."""
    return max(g.lam for g in design.level_gains())
