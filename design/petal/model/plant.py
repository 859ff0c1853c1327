"""The closed-loop plant as CasADi functions: state layouts, outputs and right-hand sides.

Three integrated states (docs/concepts.md, "The robot"):

* ``"constraint-exact"`` (default): x = [p (2n), ṗ (2n), θ (n)] with p̈ of eq. (1) and the
  turn rate *derived* from the nonholonomic constraint, θ̇ = (−sθ ẋ + cθ ẏ)/d, so the
  constraint holds by construction. Differentiating the constraint along eq. (1) gives back
  J θ̈ = (R/r)(τ_r − τ_l) exactly, so this is the same robot. Because Z = Φ_M X and Ż = Φ_M Ẋ are
  linear in this state, RK4 advances each s_k exactly as it advances ṡ_k = −(δ_k/ε_k) sgn(s_k),
  and the reaching times match the closed form to a step even while a faster level chatters;
* ``"wheel-axis"``: x = [q (2n), θ (n), v (n), ω (n)], the wheel-axis point q = p − d[cθ, sθ],
  forward speed and turn rate; also constraint-exact, but p and ṗ are
  nonlinear in it, so the chattering of fast levels leaks integration error into slow levels
  (measured: 11 dt on the paper's centroid reaching time at dt = 1e-4);
* ``"six-state"``, x = [p (2n), ṗ (2n), θ (n), θ̇ (n)] integrated with eq. (1) as written; the
  constraint drifts where the switching chatters.

With torque limits (``robot.max_torque``) the plant applies sat(U) = clip(U, −τ_max, τ_max) per
wheel in ``rhs``: the motors saturate, the controller does not know. With ``robot.actuator_lag``
τ_a the applied torques τ are 2n more states at the end of x (before a lifted plant's
constants), τ̇ = (sat(U) − τ)/τ_a from τ(0) = 0, and eq. (1) is driven by τ: a first-order
motor the controller does not know either.

``output(x) -> (X, Xdot, theta, thetadot)`` and ``rhs(x, U) -> ẋ`` are what both the Python
(CasADi) and the compiled C backends evaluate, so the two run the same arithmetic.

The accelerations come from :mod:`petal.model.lagrangian` (the rigid-body Lagrangian with the
rolling constraint, SymPy), not from :mod:`petal.model.robot`'s A, B, C that the controller is
derived from: the plant verification simulates is derived independently, so a sign or factor error
in the controller's model of eq. (1) shows up as a failed check instead of cancelling itself.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .lagrangian import PARAMETER_NAMES, casadi_dynamics, casadi_point_acceleration
from .robot import RobotParams
from .unicycle import firmware_twist

if TYPE_CHECKING:
    from ..design.actuation import Actuation

KINEMATIC_STATE = "unicycle"
"""A velocity design's ideal plant state: x = [p (2n), θ (n)] (:func:`build_kinematic_plant`)."""


def _parameters(p: RobotParams) -> list[float]:
    """[m, I, d, R, r] of one robot, in the order of
    :data:`petal.model.lagrangian.PARAMETER_NAMES`."""
    return [float(getattr(p, name)) for name in PARAMETER_NAMES]


ROBOT_FUNCTIONS = 4096
"""Distinct robots whose acceleration functions a process keeps (:func:`robot_function`)."""


@lru_cache(maxsize=ROBOT_FUNCTIONS)
def robot_function(direct: Callable[..., Any], params: tuple[float, ...]) -> ca.Function:
    """(θ, θ̇, velocity, u) -> what ``direct`` returns for one robot with ``params``
    [m, I, d, R, r]: :func:`petal.model.lagrangian.casadi_point_acceleration` (p̈ at the point
    velocity ṗ) or :func:`~petal.model.lagrangian.casadi_dynamics` ((q̈, θ̈) at the axle's q̇),
    built once per distinct robot (and per ``direct``, so that a replaced one is never served
    the functions of the one before). A team calls it on each robot's symbols, which inlines
    the same operations (the same generated C) at a tenth of the cost of rebuilding them from
    the Lagrangian's trees."""
    theta, thetadot, velocity, u = (ca.SX.sym("theta"), ca.SX.sym("thetadot"),
                                    ca.SX.sym("velocity", 2), ca.SX.sym("u", 2))
    out = direct(list(params), theta, thetadot, velocity, u)
    return ca.Function("robot_acceleration", [theta, thetadot, velocity, u],
                       list(out) if isinstance(out, tuple) else [out])


def per_robot(robots: Sequence[RobotParams], direct: Callable[..., Any]
              ) -> list[Callable[..., Any]]:
    """One callable per robot of ``direct`` (θ, θ̇, velocity, u) with its parameters: the
    :func:`robot_function` built once per distinct robot for a robot whose parameters another
    robot of the team shares, else ``direct`` itself (the Lagrangian's trees,
    :mod:`petal.model.lagrangian`), which a robot met once builds faster than a function it
    would call once."""
    params = [tuple(_parameters(p)) for p in robots]
    counts = Counter(params)
    return [robot_function(direct, k) if counts[k] > 1 else partial(direct, list(k))
            for k in params]


@dataclass(frozen=True, eq=False)
class Plant:
    state: str
    robots: tuple[RobotParams, ...]
    output: ca.Function
    rhs: ca.Function
    torque_limits: tuple[float | None, ...] = ()
    constants: tuple[float, ...] = ()
    """A lifted plant's constants (:mod:`petal.codegen.lifted_plant`), the tail of its state: the
    graph's constants, then the robots' offsets d (n); empty for a folded plant."""
    offset_entries: tuple[int, ...] = ()
    """A lifted plant's entries of its state holding each robot's offset d."""
    traction_entries: tuple[int, ...] = ()
    """A lifted plant's entries of its state holding each robot's traction scales (two)."""
    lag_states: int = 0
    """2n with ``robot.actuator_lag`` (the applied torques τ, after the physical state), else 0."""

    rates: Any = None
    """A kinematic plant's (:func:`build_kinematic_plant`) map (θ, U) -> (Ẋ, θ̇) (numpy, rows of
    records): its state has no velocity, so its ``output`` gives Ẋ = θ̇ = 0 and a run's records
    take them from the applied command. None for a plant with velocities in its state."""

    @property
    def core_states(self) -> int:
        """Size of the physical state x (without a lifted plant's constants)."""
        per_robot = {"six-state": 6, KINEMATIC_STATE: 3}.get(self.state, 5)
        return per_robot * len(self.robots) + self.lag_states

    @property
    def n_states(self) -> int:
        return self.core_states + len(self.constants)

    def offsets(self, x):
        """The robots' offsets d_i: numbers, or a lifted plant's entries of its state ``x``."""
        if not self.constants:
            return [float(r.offset) for r in self.robots]
        return [x[i] for i in self.offset_entries]

    def traction_scales(self, x):
        """Each robot's :attr:`~petal.model.robot.RobotParams.traction_scales`: numbers, or a lifted
        plant's entries of its state ``x``."""
        if not self.constants:
            return [r.traction_scales for r in self.robots]
        e = self.traction_entries
        return [(x[e[2 * i]], x[e[2 * i + 1]]) for i in range(len(self.robots))]

    def initial_state(self, positions: np.ndarray, headings: np.ndarray, speeds: np.ndarray,
                      turn_rates: np.ndarray) -> np.ndarray:
        """x(0) from p(0), θ(0), v(0), θ̇(0) (ṗ(0) = v[cθ, sθ] + d θ̇[−sθ, cθ])."""
        d = np.array([p.offset for p in self.robots])
        heading = np.stack([np.cos(headings), np.sin(headings)], axis=1)
        normal = np.stack([-np.sin(headings), np.cos(headings)], axis=1)
        constants = np.concatenate([np.zeros(self.lag_states),   # τ(0) = 0: motors at rest
                                    np.asarray(self.constants, float)])
        if self.state == KINEMATIC_STATE:   # no velocity in it: the command moves it
            return np.concatenate([np.asarray(positions, float).ravel(), headings])
        if self.state == "wheel-axis":
            q = positions - d[:, None] * heading
            return np.concatenate([q.ravel(), headings, speeds, turn_rates, constants])
        pdot = speeds[:, None] * heading + (d * turn_rates)[:, None] * normal
        if self.state == "constraint-exact":
            return np.concatenate([positions.ravel(), pdot.ravel(), headings, constants])
        return np.concatenate([positions.ravel(), pdot.ravel(), headings, turn_rates,
                               constants])


def applied_torque(U: np.ndarray, limits: Sequence[float | None]) -> np.ndarray:
    """The wheel torques the motors apply: U (…, 2n) clipped at ±limit per robot (numpy)."""
    if not limits:
        return U
    bound = np.repeat([np.inf if v is None else v for v in limits], 2)
    return np.clip(U, -bound, bound)


def saturate(U: ca.SX, limits: Sequence[float | None]) -> ca.SX:
    """:func:`applied_torque` in CasADi: U clipped at ±limit per robot."""
    if not limits:
        return U
    parts = []
    for i, tau in enumerate(limits):
        u = U[2 * i:2 * i + 2]
        parts.append(u if tau is None else ca.fmin(ca.fmax(u, -tau), tau))
    return ca.vertcat(*parts)


def build_plant(robots: Sequence[RobotParams], state: str = "constraint-exact",
                torque_limits: Sequence[float | None] = (),
                actuation: Actuation | None = None) -> Plant:
    """The plant of eq. (1) for ``robots`` in the chosen integrated ``state``; with
    ``torque_limits`` (one per robot, None for none) the wheel torques saturate. A velocity
    ``actuation`` (``robot.interface`` twist or wheel_speed) gives the kinematic plant of
    :func:`build_kinematic_plant` instead (its wheel loop, if any, is the loop's:
    :mod:`petal.simulation.wheel_loop`)."""
    if actuation is not None and actuation.velocity:
        return build_kinematic_plant(robots, actuation)
    x, U, outputs, xdot = _plant_expressions(robots, state, torque_limits)
    lags = lag_times(robots)
    if lags is not None:   # τ after the physical state: τ̇ = (sat(U) − τ)/τ_a drives eq. (1)
        n = len(robots)
        tau = ca.SX.sym("tau", 2 * n)
        core = ca.Function("core", [x, U], [*outputs, xdot])   # sat(τ) = τ: τ lags sat(U)
        *outputs, xdot = core(x, tau)
        xdot = ca.vertcat(xdot, (saturate(U, torque_limits) - tau) / ca.DM(lags))
        x = ca.vertcat(x, tau)
        outputs = list(outputs)
    output = ca.Function("plant_output", [x], outputs, ["x"], ["X", "Xdot", "theta", "thetadot"])
    rhs = ca.Function("plant_rhs", [x, U], [xdot], ["x", "U"], ["xdot"])
    return Plant(state, tuple(robots), output, rhs, tuple(torque_limits),
                 lag_states=0 if lags is None else 2 * len(robots))


def lag_times(robots: Sequence[RobotParams]) -> np.ndarray | None:
    """τ_a per wheel (2n) of robots with ``robot.actuator_lag``, None without one."""
    if all(p.actuator_lag is None for p in robots):
        return None
    return np.repeat([float(p.actuator_lag) for p in robots], 2)


def _plant_expressions(robots: Sequence[RobotParams], state: str,
                       torque_limits: Sequence[float | None]):
    """``(x, U, [X, Xdot, theta, thetadot], xdot)`` of the plant as SX expressions (``U`` the
    commanded torques, saturated inside)."""
    n = len(robots)
    U_in = ca.SX.sym("U", 2 * n)
    U = saturate(U_in, torque_limits)
    if state in ("constraint-exact", "six-state"):
        x = ca.SX.sym("x", (5 if state == "constraint-exact" else 6) * n)
        pos, vel, theta = x[:2 * n], x[2 * n:4 * n], x[4 * n:5 * n]
        if state == "six-state":
            omega = x[5 * n:]
        else:
            omega = ca.vertcat(*[(-ca.sin(theta[i]) * vel[2 * i]
                                  + ca.cos(theta[i]) * vel[2 * i + 1]) / p.offset
                                 for i, p in enumerate(robots)])
        point = per_robot(robots, casadi_point_acceleration)
        acc = [point[i](theta[i], omega[i], vel[2 * i:2 * i + 2], U[2 * i:2 * i + 2])
               for i in range(n)]
        dx = [vel, *acc, omega]
        if state == "six-state":   # θ̈ of the Lagrangian, at the axle-midpoint velocity
            axle_vel = [vel[2 * i:2 * i + 2] - p.offset * omega[i] * ca.vertcat(
                -ca.sin(theta[i]), ca.cos(theta[i])) for i, p in enumerate(robots)]
            dynamics = per_robot(robots, casadi_dynamics)
            dx.append(ca.vertcat(*[dynamics[i](theta[i], omega[i], axle_vel[i],
                                               U[2 * i:2 * i + 2])[1] for i in range(n)]))
        outputs = [pos, vel, theta, omega]
    elif state == "wheel-axis":
        x = ca.SX.sym("x", 5 * n)
        q, theta, v, omega = x[:2 * n], x[2 * n:3 * n], x[3 * n:4 * n], x[4 * n:]
        X, Xdot, dx = [], [], []
        for i, p in enumerate(robots):
            c, s = ca.cos(theta[i]), ca.sin(theta[i])
            X += [q[2 * i] + p.offset * c, q[2 * i + 1] + p.offset * s]
            Xdot += [v[i] * c - p.offset * omega[i] * s, v[i] * s + p.offset * omega[i] * c]
            dx += [v[i] * c, v[i] * s]
        dx += [omega[i] for i in range(n)]
        # v̇ = e·q̈ (q̈ = v̇ e + θ̇ v n by the rolling constraint) and θ̈, from the Lagrangian
        dynamics = per_robot(robots, casadi_dynamics)
        axis = [dynamics[i](theta[i], omega[i],
                            v[i] * ca.vertcat(ca.cos(theta[i]), ca.sin(theta[i])),
                            U[2 * i:2 * i + 2]) for i in range(n)]
        dx += [ca.cos(theta[i]) * qdd[0] + ca.sin(theta[i]) * qdd[1]
               for i, (qdd, _) in enumerate(axis)]
        dx += [thdd for _, thdd in axis]
        outputs = [ca.vertcat(*X), ca.vertcat(*Xdot), theta, omega]
    else:
        raise ValueError(f"unknown state {state!r}")
    return x, U_in, outputs, ca.vertcat(*dx)


def build_kinematic_plant(robots: Sequence[RobotParams], actuation: Actuation) -> Plant:
    """The ideal plant of a velocity design (``robot.wheel_loop = "ideal"``): each robot a
    unicycle that achieves the command at once, as its firmware applies it
    (:func:`petal.model.unicycle.firmware_twist`: the limits clipped). The axle midpoint q
    moves as q̇ = v e_θ, θ̇ = ω (e_θ = [cθ, sθ], n_θ = [−sθ, cθ]); the state is the controlled
    point p = q + d e_θ and θ, x = [p (2n), θ (n)], which moves as the derivative of that sum::

        ṗ_i = v_i e_θ + d_i ω_i n_θ,   θ̇_i = ω_i

    written from the robot's side, apart from the controller's inverse map M(θ)⁻¹
    (:mod:`petal.model.unicycle`), so that an error in the controller's map shows up in
    verification. p, not q, is integrated because Z = Φ_M X is then linear in the state: RK4
    advances each s_k as it advances ṡ_k, and a chattering fast level leaks no integration
    error into the slow ones (integrating q measured 3.5 dt on a continuous sign design's
    reaching time, as the torque plant's ``wheel-axis`` state does). ``output`` gives
    Ẋ = θ̇ = 0 (no velocity in the state); ``rates`` gives them from the applied command."""
    n = len(robots)
    x, U = ca.SX.sym("x", 3 * n), ca.SX.sym("U", 2 * n)
    theta = x[2 * n:]
    dp, dtheta = [], []
    for i, robot in enumerate(robots):
        v, omega = firmware_twist(robot, actuation.limits(i), actuation.interface,
                                  (U[2 * i], U[2 * i + 1]))
        dp += list(_point_rate(robot.offset, theta[i], v, omega, ca))
        dtheta.append(omega)
    zeros = ca.SX.zeros(2 * n), ca.SX.zeros(n)
    output = ca.Function("plant_output", [x], [x[:2 * n], zeros[0], theta, zeros[1]],
                         ["x"], ["X", "Xdot", "theta", "thetadot"])
    rhs = ca.Function("plant_rhs", [x, U], [ca.vertcat(*dp, *dtheta)], ["x", "U"], ["xdot"])

    def rates(theta_rows: np.ndarray, U_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = np.asarray(theta_rows, float)
        Xdot, omega = np.zeros((len(th), 2 * n)), np.zeros((len(th), n))
        for i, robot in enumerate(robots):
            v, w = firmware_twist(robot, actuation.limits(i), actuation.interface,
                                  (U_rows[:, 2 * i], U_rows[:, 2 * i + 1]), "numpy")
            Xdot[:, 2 * i], Xdot[:, 2 * i + 1] = _point_rate(robot.offset, th[:, i], v, w, np)
            omega[:, i] = w
        return Xdot, omega

    return Plant(KINEMATIC_STATE, tuple(robots), output, rhs, rates=rates)


def _point_rate(offset: float, theta, v, omega, m) -> tuple:
    """ṗ = q̇ + d θ̇ n_θ = v e_θ + d ω n_θ of the unicycle (CasADi or numpy ``m``)."""
    c, s = m.cos(theta), m.sin(theta)
    return v * c - offset * omega * s, v * s + offset * omega * c
