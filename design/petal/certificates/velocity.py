"""Part 1 of the symbolic certificate for a robot that takes velocity commands
(``robot.interface`` twist or wheel_speed; docs/verdicts.md, docs/concepts.md).

The law turns the controlled point's commanded velocity u = Ẋ_cmd,i into a command,
(v, ω) = M(θ)⁻¹ u (:func:`petal.model.unicycle.twist_of_point_velocity`) and, for wheel
speeds, (ω_r, ω_l) = ((v + Rω/2)/r, (v − Rω/2)/r) (:func:`petal.model.unicycle.wheel_speeds`),
read from the CasADi expressions Petal builds (never retyped). The robot is written here on
its own, in SymPy: its wheels give v = r_p(ω_r + ω_l)/2, ω = r_p(ω_r − ω_l)/R_p, its axle
midpoint q moves as q̇ = v (cos θ, sin θ), θ̇ = ω, and its controlled point is
p = q + d_p (cos θ, sin θ), differentiated by SymPy. The identity ṗ − u ≡ 0 (simplified on
sin² + cos² = 1) is part 1; a plant whose offset, axle or wheel radius differs from the
model's (the ``_p`` values) leaves it non-zero.
"""

from __future__ import annotations

from functools import cache

import casadi as ca

from ..model import unicycle as uc
from .arithmetic import evaluate, sympy_ops
from .identity import Outcome, on_the_circle


@cache
def velocity_robot_residual(interface: str, plant_ratio: tuple[float, ...] = (1.0,) * 5):
    """ṗ − u for the law's command, the plant's offset, axle and wheel radius the model's
    times ``plant_ratio[2:5]``; an :class:`~petal.certificates.identity.Outcome`."""
    import sympy as sp

    d, axle, radius, theta = (ca.SX.sym(n) for n in ("d", "R", "r", "theta"))
    u = ca.SX.sym("u", 2)
    v, omega = uc.twist_of_point_velocity(d, theta, (u[0], u[1]))
    command = ([v, omega] if interface == "twist"
               else list(uc.wheel_speeds(axle, radius, v, omega)))
    law = ca.Function("velocity_map", [d, axle, radius, theta, u], [ca.vertcat(*command)])
    sd, sR, sr = sp.symbols("d R r", positive=True)
    th, ux, uy = sp.symbols("theta u_x u_y", real=True)
    ops, constant = sympy_ops()
    out = evaluate(law, [[sd], [sR], [sr], [th], [ux, uy]], ops, constant)[0]
    ratio = [sp.Rational(repr(x)) for x in plant_ratio]
    d_p, R_p, r_p = sd * ratio[2], sR * ratio[3], sr * ratio[4]
    if interface == "twist":
        speed, turn = out[0], out[1]
    else:   # the robot's own wheels turn the wheel speeds into its motion
        speed, turn = r_p * (out[0] + out[1]) / 2, r_p * (out[0] - out[1]) / R_p
    t = sp.Symbol("t", real=True)
    x, y, heading = (sp.Function(n)(t) for n in ("x", "y", "heading"))
    point = (x + d_p * sp.cos(heading), y + d_p * sp.sin(heading))
    motion = {x.diff(t): speed * sp.cos(heading), y.diff(t): speed * sp.sin(heading),
              heading.diff(t): turn}
    residual = []
    for coordinate, target in zip(point, (ux, uy), strict=True):
        rate = coordinate.diff(t).subs(motion).subs(heading, th)
        residual.append(on_the_circle(rate - target, th))
    residual = tuple(residual)
    return Outcome(residual, "; ".join(f"ṗ_{xy} − u_{xy} = {sp.sstr(e)}"
                                       for xy, e in zip("xy", residual, strict=True)))
