"""The velocity commands of a robot that takes them (``robot.interface`` twist or wheel_speed;
docs/concepts.md, "Robots that take velocity commands").

From the levels' rates G (Z order, :func:`petal.law.sliding_mode.sliding_mode_level` with
relative degree one)::

    Ẋ_cmd = Φ_M⁻¹ G,   (v_i, ω_i) = M(θ_i)⁻¹ Ẋ_cmd,i,   α_i = min(1, limits/|command|)
    twist: (α v_i, α ω_i);  wheel_speed: α (ω_r, ω_l) = α ((v + Rω/2)/r, (v − Rω/2)/r)

with α = α_i per robot (``limit_scaling = "robot"``: each command shrinks along its own
direction) or α = min_i α_i (``"team"``: every command by one factor, the formation's geometry
kept); interleaved per robot, robot 1's pair first, as the torques U.
"""

from __future__ import annotations

import casadi as ca

from ..model import unicycle as uc


def velocity_commands(design, theta: ca.SX, G: ca.SX, limits: bool = True,
                      point_filter=None) -> ca.SX:
    """The 2n commands of the module doc for the levels' rates ``G`` (2n, Z order);
    ``limits=False`` leaves the scaling out (a level's share of the command).
    ``point_filter`` (with ``[safety]``) maps the points' velocities Ẋ_cmd (2n, robot order)
    to the filtered ones before the twists and the limits (filter first, then limit:
    :mod:`petal.law.velocity_barrier` says why the limits then cannot break the barrier)."""
    n = design.n_robots
    rates = design.cbt.inverse([G[2 * i:2 * i + 2] for i in range(n)])
    if point_filter is not None:
        u = point_filter(ca.vertcat(*rates))
        rates = [(u[2 * i], u[2 * i + 1]) for i in range(n)]
    return commands_of_point_velocities(design, theta, rates, limits)


def commands_of_point_velocities(design, theta: ca.SX, rates, limits: bool = True) -> ca.SX:
    """The 2n commands for the points' velocities ``rates`` ((u_x, u_y) per robot)."""
    n = design.n_robots
    act = design.actuation
    limited = act.limited and limits
    twists, factors = [], []
    for i, robot in enumerate(design.robots):
        v, omega = uc.twist_of_point_velocity(robot.offset, theta[i], (rates[i][0], rates[i][1]))
        twists.append((v, omega))
        factors.append(uc.command_factor(robot, act.limits(i), v, omega))
    if act.limit_scaling == "team" and limited:
        team = factors[0]
        for f in factors[1:]:
            team = ca.fmin(team, f)
        factors = [team] * n
    out = []
    for robot, (v, omega), alpha in zip(design.robots, twists, factors, strict=True):
        pair = ((v, omega) if act.interface == "twist"
                else uc.wheel_speeds(robot.axle, robot.wheel_radius, v, omega))
        out += [alpha * pair[0], alpha * pair[1]] if limited else list(pair)
    return ca.vertcat(*out)
