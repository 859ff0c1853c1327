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
* :func:`level_function` — (e_k, ė_k, Z̈_kd, [λ_k, K_k], F_pot,k, dF_pot,k/dt) → G_k for one
  Z component (a velocity design's relative degree one: Ż_kd in place of Z̈_kd, ė_k and the
  rate unread; the rate is unread in the robust mode too);
* :func:`pair_function` — with a ``[potential]``: (p_j − p_l, ṗ_j − ṗ_l) → (f_jl, ḟ_jl), one
  pair's repulsion and its exact rate, from which the robot sums every teammate's f_j and
  ḟ_j (all pairs: F_pot,k = mask_k Σ_j Φ[k, j] f_j, as :func:`petal.law.derive.potential_terms`);
* :func:`torque_function` — ([m, I, d, R, r], θ_i, θ̇_i, Ẋ_i, a_i) → U_i =
  B_i⁻¹ (a_i − A_i Ẋ_i − C_i), with the robot's parameters as inputs (paper eq. 1);
* :func:`command_function` — a velocity design's (``robot.interface`` twist or wheel_speed)
  ([d, R, r, limits…], θ_i, a_i) → (U_i, α_i a_i): the kinematic map of
  :mod:`petal.law.commands` for one robot, a_i = Σ_k Φ⁻¹[i, k] G_k its point velocity, and
  the point velocity its limited command makes (what its messages carry).

What a robot cannot compute from its teammates' positions and velocities is refused here (one
line): the safety filter, which needs every robot's heading and rate,
``limit_scaling = "team"``, every robot's limit factor, and (not built yet) the super-twisting
laws' integral state.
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


#: Who the refusals of :func:`check_onboard` speak of by default.
PER_ROBOT_STEP = "the per-robot step (--onboard, or a [network] run)"


def check_onboard(design: Design, what: str = PER_ROBOT_STEP,
                  team_filter: bool = False) -> None:
    """Refuse, in one line naming the key, a design whose law one robot cannot evaluate from
    its teammates' positions and velocities with this version (``what``: the code that
    refuses, also :mod:`petal.codegen.structured_c`, which shares the kernels).
    ``team_filter``: the code sees the whole team's state in one call (the structured central
    controller), so it runs the safety filter between the nominal and the robots' maps; the
    per-robot step does not (the filter needs every robot's state)."""
    if design.actuation.velocity and design.actuation.limit_scaling == "team":
        raise DesignError(f"robot.limit_scaling = 'team': {what} scales each robot's command "
                          "by its own limits only (the team's factor needs every robot's "
                          "heading)")
    if design.safety.active and not team_filter:
        raise DesignError(f"safety.method = {design.safety.method!r}: {what} does not carry "
                          "the safety filter yet")
    if design.gains.super_twisting:
        raise DesignError(f"gains.switching = {design.gains.switching!r}: {what} does not "
                          "carry the super-twisting integral state yet")


@dataclass(frozen=True)
class _SymbolicGains:
    """λ_k and K_k as CasADi symbols: the one level construction with the gains as inputs."""

    lam: Any
    reaching_rate: Any
    exponents: tuple[float, float] | tuple[()] = ()   # the fixed-time law's (a, b), one pair


def reference_function(design: Design) -> ca.Function:
    """t → (z_cd, ż_cd, z̈_cd) (2 each)."""
    t = ca.SX.sym("t")
    # dense: the C writes every component (a constant rate's zero too)
    return ca.Function("reference", [t], [ca.densify(v) for v in desired_centroid(design, t)],
                       ["t"],
                       ["zcd", "zcd_dot", "zcd_ddot"])


def level_function(design: Design, surface: bool = False) -> ca.Function:
    """(e, edot, zdd, gains, fpot, fpot_dot) → G for one Z component (2-vectors;
    gains = [λ_k, K_k]; fpot, fpot_dot 0 on a level without the potential); ``surface``: →
    (G, s), the sliding surface s of the same construction too (the measuring probe's)."""
    e, edot, zdd = ca.SX.sym("e", 2), ca.SX.sym("edot", 2), ca.SX.sym("zdd", 2)
    gains, fpot, fpot_dot = ca.SX.sym("gains", 2), ca.SX.sym("fpot", 2), ca.SX.sym("fpot_dot", 2)
    spec = design.potential
    exact = spec is not None and spec.mode == "exact" and not design.actuation.velocity
    exponents = design.gains.exponents if design.gains.fixed_time else ()
    sigma, g = sliding_mode_level(e, edot, zdd, _SymbolicGains(gains[0], gains[1], exponents),
                              design.gains.switching, design.gains.boundary_layer,
                              fpot if spec is not None else 0.0,
                              fpot_dot if exact else 0.0,
                              control_period=design.simulation.control_period,
                              relative_degree=1 if design.actuation.velocity else 2)
    outputs, names = ([ca.densify(g), ca.densify(sigma)], ["G", "s"]) if surface else \
        ([ca.densify(g)], ["G"])
    return ca.Function("level", [e, edot, zdd, gains, fpot, fpot_dot], outputs,
                       ["e", "edot", "zdd", "gains", "fpot", "fpot_dot"], names)


def pair_function(design: Design) -> ca.Function:
    """(d, ddot) → (f, fdot): f = g(d·d) d of one pair (d = p_j − p_l) and its rate along
    ddot by forward-mode AD, as the team law's ``jtimes``."""
    d, ddot = ca.SX.sym("d", 2), ca.SX.sym("ddot", 2)
    f = design.potential.pair_gain(ca.dot(d, d)) * d
    return ca.Function("pair", [d, ddot], [ca.densify(f), ca.densify(ca.jtimes(f, d, ddot))],
                       ["d", "ddot"], ["f", "fdot"])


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


#: The kinematic parameters of :func:`command_function`'s first input, then its limits.
KINEMATIC_PARAMETERS = ("offset", "axle", "wheel_radius")
LIMITS = ("max_speed", "max_turn_rate", "max_wheel_speed")


def limit_table(design: Design, largest: float) -> tuple[tuple[bool, ...], list[list[float]]]:
    """Which limits any robot has, and per robot its [d, R, r, those limits], ``largest`` (the
    precision's largest finite real) for a robot without one: L'/max(|q|, L') is then 1."""
    act = design.actuation
    present = tuple(any(v is not None for v in getattr(act, name)) for name in LIMITS)
    rows = []
    for i, robot in enumerate(design.robots):
        limits = act.limits(i)
        rows.append([getattr(robot, k) for k in KINEMATIC_PARAMETERS]
                    + [largest if limits[j] is None else limits[j]
                       for j in range(3) if present[j]])
    return present, rows


def command_function(design: Design) -> ca.Function:
    """(params, theta, a) → (U, u): one robot's command for its point velocity a (the module
    doc), params = [d, R, r] and the limits of :func:`limit_table`; u = α a."""
    from ..model import unicycle as uc

    present, _ = limit_table(design, 1.0)
    params = ca.SX.sym("params", len(KINEMATIC_PARAMETERS) + sum(present))
    theta, a = ca.SX.sym("theta"), ca.SX.sym("a", 2)
    offset, axle, radius = params[0], params[1], params[2]
    limits, k = [], 3
    for has in present:
        limits.append(params[k] if has else None)
        k += has
    v, omega = uc.twist_of_point_velocity(offset, theta, (a[0], a[1]))
    robot = _Kinematics(axle, radius)
    alpha = uc.command_factor(robot, tuple(limits), v, omega) if any(present) else 1.0
    pair = ((v, omega) if design.actuation.interface == "twist"
            else uc.wheel_speeds(axle, radius, v, omega))
    U = ca.vertcat(alpha * pair[0], alpha * pair[1]) if any(present) else ca.vertcat(*pair)
    return ca.Function("command", [params, theta, a], [ca.densify(U), ca.densify(alpha * a)],
                       ["params", "theta", "a"], ["U", "u"])


@dataclass(frozen=True)
class _Kinematics:
    """The robot's axle R and wheel radius r as CasADi symbols (what command_factor reads)."""

    axle: Any
    wheel_radius: Any


def brake_rate(design: Design) -> float:
    """λ_b of the safe policy Ẍ_i = −λ_b Ẋ_i (the point brakes to rest, and with it the
    wheels: Ẋ = v e_θ + d θ̇ n_θ is invertible for d ≠ 0): the largest level's λ_k, the
    fastest decay the design's own gains already ask of an error rate."""
    return max(g.lam for g in design.level_gains())
