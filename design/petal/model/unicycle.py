"""The robot commanded in velocity (docs/concepts.md, "Robots that take velocity commands").

The controlled point p = q + d e_θ (q the axle midpoint, e_θ = [cθ, sθ]) of a unicycle
q̇ = v e_θ, θ̇ = ω moves as ṗ = M(θ) (v, ω) with::

    M(θ) = [[cθ, −d sθ], [sθ, d cθ]],   M(θ)⁻¹ = [[cθ, sθ], [−sθ/d, cθ/d]],   det M = d

and the wheels turn at ω_r = (v + R ω/2)/r, ω_l = (v − R ω/2)/r (v = r(ω_r + ω_l)/2,
ω = r(ω_r − ω_l)/R). The controller's side (:func:`twist_of_point_velocity`,
:func:`wheel_speeds`, :func:`limit_factor`) and the robot's own side (:func:`twist_of_wheels`,
:func:`firmware_twist`: what its firmware does with a command) are written apart, so that the
verified plant (:mod:`petal.model.plant`) does not share the controller's map.

Every function takes a ``backend``: ``"casadi"`` (SX expressions) or ``"numpy"`` (arrays, one
entry per robot).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

LIMIT_MARGIN = 2.0 ** -20
"""Relative margin of the controller's limit scaling: a command is scaled onto
(1 − LIMIT_MARGIN)·limit, so that it stays below the limit after any computation of at most 16
roundings in single precision (or 2^32 in double): a scaled component is fl(α q) with
α = fl(L'/|q|), |fl(α q)| ≤ L'(1 + u)² and every further rounding (the robot's own conversion
to wheel speeds, u = 2⁻²⁴ in float) multiplies by at most 1 + u, while
(1 − 2⁻²⁰)(1 + 2⁻²⁴)¹⁸ < 1. A command scaled exactly onto the limit exceeds it by an ulp after
the robot's wheel-speed arithmetic (the Robotarium counts that as an actuator error)."""


def _m(backend: str):
    return ca if backend == "casadi" else np


def twist_of_point_velocity(offset: float, theta: Any, u: tuple[Any, Any],
                            backend: str = "casadi") -> tuple[Any, Any]:
    """(v, ω) = M(θ)⁻¹ u: the twist that moves the controlled point at ``u`` = (u_x, u_y)."""
    m = _m(backend)
    c, s = m.cos(theta), m.sin(theta)
    return c * u[0] + s * u[1], (c * u[1] - s * u[0]) / offset


def wheel_speeds(axle: float, wheel_radius: float, v: Any, omega: Any) -> tuple[Any, Any]:
    """(ω_r, ω_l) = ((v + R ω/2)/r, (v − R ω/2)/r), the controller's conversion."""
    half = axle / 2
    return (v + half * omega) / wheel_radius, (v - half * omega) / wheel_radius


def limit_factor(magnitude: Any, limit: float | None, backend: str = "casadi") -> Any:
    """α = L'/max(|q|, L') with L' = (1 − :data:`LIMIT_MARGIN`)·``limit``: 1 exactly while the
    command's ``magnitude`` |q| ≤ L', else the factor that scales it onto L' (no division by
    zero: |q| = 0 gives 1). 1 without a limit."""
    if limit is None:
        return 1.0
    reduced = limit * (1 - LIMIT_MARGIN)
    return reduced / _m(backend).fmax(magnitude, reduced)


def command_factor(robot, limits: tuple, v: Any, omega: Any, backend: str = "casadi") -> Any:
    """α_i = min(1, L'_v/|v|, L'_ω/|ω|, L'_w/max(|ω_r|, |ω_l|)) of one robot's twist (v, ω)
    (``limits`` = (max_speed, max_turn_rate, max_wheel_speed), None where unlimited);
    max(|ω_r|, |ω_l|) = (|v| + R|ω|/2)/r."""
    m = _m(backend)
    max_speed, max_turn_rate, max_wheel_speed = limits
    wheel = (m.fabs(v) + robot.axle / 2 * m.fabs(omega)) / robot.wheel_radius
    alpha = limit_factor(m.fabs(v), max_speed, backend)
    for magnitude, limit in ((m.fabs(omega), max_turn_rate), (wheel, max_wheel_speed)):
        if limit is not None:
            alpha = m.fmin(alpha, limit_factor(magnitude, limit, backend))
    return alpha


def twist_of_wheels(axle: float, wheel_radius: float, w_right: Any, w_left: Any
                    ) -> tuple[Any, Any]:
    """(v, ω) = (r(ω_r + ω_l)/2, r(ω_r − ω_l)/R): the robot's own kinematics."""
    return wheel_radius * (w_right + w_left) / 2, wheel_radius * (w_right - w_left) / axle


def _clip(m, value: Any, limit: float | None) -> Any:
    return value if limit is None else m.fmin(m.fmax(value, -limit), limit)


def firmware_twist(robot, limits: tuple, interface: str, command: tuple[Any, Any],
                   backend: str = "casadi") -> tuple[Any, Any]:
    """The twist (v, ω) a robot applies for its ``command`` as firmware does: a twist robot
    clips |v| and |ω| at their limits separately, then its wheel speeds at max_wheel_speed; a
    wheel-speed robot clips its wheel speeds, then the twist they make. Written from the robot's
    side (wheel speeds as the motors see them), not from the controller's map."""
    m = _m(backend)
    max_speed, max_turn_rate, max_wheel_speed = limits
    R, r = robot.axle, robot.wheel_radius
    if interface == "twist":
        v, omega = _clip(m, command[0], max_speed), _clip(m, command[1], max_turn_rate)
        if max_wheel_speed is None:
            return v, omega
        w_r, w_l = (v + omega * R / 2) / r, (v - omega * R / 2) / r
    else:
        w_r, w_l = command
    v, omega = twist_of_wheels(R, r, _clip(m, w_r, max_wheel_speed),
                               _clip(m, w_l, max_wheel_speed))
    return _clip(m, v, max_speed), _clip(m, omega, max_turn_rate)
