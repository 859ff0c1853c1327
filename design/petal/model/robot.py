"""The differential-drive robot model of paper eq. (1) (docs/concepts.md, "The robot").

``p = [x, y]`` is the point at distance ``d`` ahead of the wheel axis, ``θ`` the heading and
``u = [τ_r, τ_l]`` the wheel torques::

    p̈ = A(θ, θ̇) ṗ + B(θ) u + C(θ, θ̇),      J θ̈ = (R/r)(τ_r − τ_l),   J = I − m d²

The same robot in its constraint-exact state (wheel-axis point q = p − d[cθ, sθ], θ, forward
speed v, turn rate ω) is ``q̇ = v[cθ, sθ], θ̇ = ω, v̇ = (τ_r + τ_l)/(m r), ω̇ = R(τ_r − τ_l)/(J r)``;
the nonholonomic constraint d θ̇ = −sθ ẋ + cθ ẏ then holds by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import casadi as ca

from ..errors import DesignError

STANDARD_GRAVITY = 9.81
"""g [m/s²]: the wheels' loads (:mod:`petal.verification.traction`) and the MuJoCo plant's
gravity (its default too)."""


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot (SI units).

    mass m [kg], inertia I [kg m²] (about the centre of mass), offset d [m] from the wheel axis
    to the controlled point, axle R [m] (distance between the wheels, as the paper), and
    wheel_radius r [m]. The defaults are Petal's (the paper gives no values). ``radius`` [m] is
    geometry, not dynamics: the disc centred on the controlled point p that the ``collision``
    check keeps apart from the others' (:mod:`petal.verification.world`). ``friction`` μ is the
    wheel–floor contact: the ground force a wheel can take, μ times its load
    (:mod:`petal.verification.traction`), and the MuJoCo plant's grip (:mod:`petal.engine`).
    """

    mass: float = 4.0
    inertia: float = 0.5
    offset: float = 0.1
    axle: float = 0.3
    wheel_radius: float = 0.05
    radius: float = 0.2
    friction: float = 0.8
    actuator_lag: float | None = None
    """τ_a [s] of a first-order lag between the commanded and the applied wheel torque, in the
    plant only (:mod:`petal.model.plant`; the controller's model has none); None: none."""

    @property
    def J(self) -> float:
        """J = I − m d², the paper's reduced inertia."""
        return self.inertia - self.mass * self.offset**2

    @property
    def traction_scales(self) -> tuple[float, float]:
        """(1/(r μ N), m/(2 μ N)) with N = m g/2 the load of each wheel (the centre of mass on
        the axle midpoint): a wheel's traction ratio is √((τ/r)² + (m θ̇ v/2)²)/(μ N), its
        ground force over what the floor gives (:mod:`petal.verification.traction`)."""
        capacity = self.friction * self.mass * STANDARD_GRAVITY / 2
        return 1.0 / (self.wheel_radius * capacity), self.mass / (2 * capacity)

    def validate(self, who: str = "robot") -> RobotParams:
        """Refuse parameters for which B(θ) is singular or the model meaningless."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "actuator_lag" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or v != v or abs(v) == float(
                    "inf"):
                raise DesignError(f"{who}: {f.name} must be a finite number, got {v!r}")
        for key in ("mass", "axle", "wheel_radius", "inertia", "radius", "friction",
                    "actuator_lag"):
            if getattr(self, key) is not None and getattr(self, key) <= 0:
                raise DesignError(f"{who}: {key} must be > 0, got {getattr(self, key)}")
        if self.offset == 0:
            raise DesignError(f"{who}: offset d must be non-zero (B(θ) is singular at d = 0: "
                              "det B = −2 d R / (m J r²); so is the velocity interfaces' "
                              "M(θ), det M = d)")
        if self.J <= 0:
            raise DesignError(f"{who}: J = I − m d² = {self.J:.6g} must be > 0 "
                              f"(inertia {self.inertia}, mass {self.mass}, offset {self.offset})")
        # B(θ) and B(θ)⁻¹ are built from these; a product of tiny or huge parameters can
        # underflow to 0 or overflow (1e-200 · 1e-200), which no double model survives
        products = {"m r": self.mass * self.wheel_radius, "d R": self.offset * self.axle,
                    "J r": self.J * self.wheel_radius}
        for name, value in products.items():
            if not (math.isfinite(value) and value != 0 and math.isfinite(1 / value)):
                raise DesignError(f"{who}: {name} = {value:g} is not a usable double (the "
                                  "parameters are too small or too large for B(θ) and B(θ)⁻¹)")
        return self

    def perturbed(self, relative: dict[str, float], signs: dict[str, float]) -> RobotParams:
        """A copy with each parameter scaled by (1 + sign·relative error)."""
        return replace(self, **{k: getattr(self, k) * (1 + signs[k] * e)
                                for k, e in relative.items()})


def perturbed_robots(robots, plant_errors, who: str) -> tuple:
    """``robots`` with each parameter scaled by 1 + its error (``plant_errors``: pairs of
    ``plant.<parameter>`` (or the bare parameter name) and one error per robot)."""
    errors = dict(plant_errors)
    out = []
    for j, robot in enumerate(robots):
        changes = {}
        for key, per_robot in errors.items():
            name = key.removeprefix("plant.")
            scale = 1.0 + per_robot[j]
            if not scale > 0:
                raise DesignError(f"{who}: {key}[{j}] = {per_robot[j]!r} makes the parameter "
                                  "≤ 0 (a relative error must be > -1)")
            changes[name] = getattr(robot, name) * scale
        perturbed = replace(robot, **changes) if changes else robot
        if changes and hasattr(perturbed, "validate"):
            perturbed = perturbed.validate(f"{who}, robot {j}")
        out.append(perturbed)
    return tuple(out)


def drift_matrix(p: RobotParams, theta: Any, thetadot: Any) -> Any:
    """A(θ, θ̇) of eq. (1)."""
    s, c = ca.sin(theta), ca.cos(theta)
    return thetadot * ca.vertcat(ca.horzcat(-s * c, -s * s), ca.horzcat(c * c, s * c))


def input_matrix(p: RobotParams, theta: Any) -> Any:
    """B(θ) of eq. (1)."""
    s, c = ca.sin(theta), ca.cos(theta)
    a, b = 1.0 / (p.mass * p.wheel_radius), p.offset * p.axle / (p.J * p.wheel_radius)
    return ca.vertcat(ca.horzcat(a * c - b * s, a * c + b * s),
                      ca.horzcat(a * s + b * c, a * s - b * c))


def input_matrix_inverse(p: RobotParams, theta: Any) -> Any:
    """B(θ)⁻¹ in closed form: (r/2) [[m cθ − k sθ, m sθ + k cθ], [m cθ + k sθ, m sθ − k cθ]],
    k = J/(d R). Row sums/differences read as τ_r + τ_l = m r a_∥ and τ_r − τ_l = (J r/(d R)) a_⊥.
    """
    s, c = ca.sin(theta), ca.cos(theta)
    h, m, k = 0.5 * p.wheel_radius, p.mass, p.J / (p.offset * p.axle)
    return h * ca.vertcat(ca.horzcat(m * c - k * s, m * s + k * c),
                          ca.horzcat(m * c + k * s, m * s - k * c))


def centripetal_term(p: RobotParams, theta: Any, thetadot: Any) -> Any:
    """C(θ, θ̇) = −d θ̇² [cθ, sθ] of eq. (1)."""
    return -p.offset * thetadot**2 * ca.vertcat(ca.cos(theta), ca.sin(theta))


def drift_acceleration(p: RobotParams, theta: Any, thetadot: Any, pdot: Any) -> Any:
    """A(θ, θ̇) ṗ + C(θ, θ̇): the part of p̈ in eq. (1) that no torque causes (what the law
    cancels)."""
    return ca.mtimes(drift_matrix(p, theta, thetadot), pdot) + centripetal_term(p, theta, thetadot)


def point_acceleration(p: RobotParams, theta: Any, thetadot: Any, pdot: Any,
                       torque: Any) -> Any:
    """p̈ = A(θ, θ̇) ṗ + B(θ) u + C(θ, θ̇), eq. (1)."""
    return drift_acceleration(p, theta, thetadot, pdot) + ca.mtimes(input_matrix(p, theta),
                                                                    torque)
