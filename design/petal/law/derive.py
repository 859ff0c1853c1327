"""Symbolic derivation of the three-time-scale sliding-mode law with CasADi (paper eqs. 6–29;
docs/concepts.md, "The law").

In Z = Φ_M X the team obeys (paper eq. 6)::

    Z̈ = P Ż + F + R,   P = Φ_M A Φ_M⁻¹,   R = Φ_M C,   F = Φ_M B U

and every level k (intra, inter, …, centroid) gets the same law
(:func:`petal.law.sliding_mode.sliding_mode_level`), with its own λ_k, δ_k, ε_k::

    s_k = λ_k e_k + ė_k                                     (eqs. 10, 17, 24)
    F_k = −λ_k ė_k − P_k Ż − R_k + Z̈_kd − (δ_k/ε_k) sgn(s_k) (eqs. 11–13, 18–20, 25–27)
    U   = B⁻¹ Φ_M⁻¹ F

so that ṡ_k = −(δ_k/ε_k) sgn(s_k). With the collision-avoidance potential (paper §III with
the signs of docs/errata.md item 3, :mod:`petal.model.potential`) a level's surface is
s_k = λ_k e_k + ė_k − F_pot,k and F_k gains
+ dF_pot,k/dt (AD, ``mode = "exact"``). ε_k is the product of the ε's from the root down to the
level (ε_c = 1; the paper's eq. 12 omits it). P Ż + R is evaluated as Φ_M (A Ẋ + C) (factored,
O(n)); the dense symbolic P and R are derived too, for display and cross-checks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..model import potential as pot
from ..model import robot as rb
from .sliding_mode import INTEGRAL_NAME, next_integrals, sliding_mode_level

if TYPE_CHECKING:   # design.py imports this module lazily (Design.symbolic)
    from ..design import Design

INPUT_NAMES = ["t", "X", "Xdot", "theta", "thetadot"]


@dataclass(frozen=True, eq=False)
class Derivation:
    """The derived controller and its symbolic pieces for one design.

    ``controller``: ``casadi.Function`` (t, X, Xdot, theta, thetadot) -> U.
    ``surfaces``: (t, X, Xdot) -> (e, edot, s, Zd, Zd_dot, Zd_ddot, Fpot, Fpot_dot), all in
    Z order; Fpot is the term each level's surface carries (0 where none), Fpot_dot its exact
    rate (reported in the robust mode too, where the controller leaves it out).
    ``virtual_input``: (t, X, Xdot, theta, thetadot) -> F (paper's F = Φ_M B U).
    ``drift_compensation``: the same inputs -> Φ_M (A Ẋ + C), the part of −F that cancels the
    robots' own dynamics (P Ż + R); F + it is what the levels' laws ask for.
    ``controller_given_switching``: (t, X, Xdot, theta, thetadot, sigma) -> U with sw(s) replaced
    by sigma (Z order): U is affine in sigma; sigma = 0 is the equivalent control u_eq, and a
    float target's own switching pattern gives the double reference it should match. For
    super-twisting sigma is the reaching term u itself (K sw(s) → −u).

    A super-twisting design's ``controller`` is (t, X, Xdot, theta, thetadot, v) -> (U, v_next)
    and its ``virtual_input`` takes v too (:data:`INTEGRAL_NAME`).

    With ``[safety] method = "cbf"`` the two controllers hold the CasADi reference filter, whose
    k-nearest masks take O(n³) comparisons to build (50 robots: half a minute): they are built on
    first use (``laws``), and what the compiled backend needs (``safety.nominal``,
    ``safety.torque_map``) is built without it.
    """

    design: Design
    surfaces: ca.Function
    virtual_input: ca.Function
    drift_compensation: ca.Function
    laws: Callable[[], tuple[ca.Function, ca.Function]] = field(repr=False)
    safety: Any = None   # petal.law.filtered_law.FilteredLaw with [safety] method = "cbf"

    @cached_property
    def _laws(self) -> tuple[ca.Function, ca.Function]:
        return self.laws()

    def __getstate__(self) -> dict:
        """Pickled (to a sweep's workers) with the built controllers, not their builder, as
        CasADi functions, which CasADi serialises; the cached dense P and R expressions stay
        behind (an SX pickles only inside a CasADi context) and are rebuilt on first use."""
        state = {k: v for k, v in self.__dict__.items() if k != "_dense"}
        return {**state, "_laws": self._laws, "laws": None}

    @property
    def controller(self) -> ca.Function:
        """(t, X, Xdot, theta, thetadot) -> U."""
        return self._laws[0]

    @property
    def controller_given_switching(self) -> ca.Function:
        """(t, X, Xdot, theta, thetadot, sigma) -> U, sw(s) replaced by sigma."""
        return self._laws[1]

    @cached_property
    def _dense(self) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        n = self.design.n_robots
        theta, thetadot = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
        phi = ca.DM(self.design.cbt.matrix())
        phi_inv = ca.DM(np.kron(self.design.cbt.inverse_coefficients(), np.eye(2)))
        a = ca.diagcat(*[rb.drift_matrix(p, theta[i], thetadot[i])
                         for i, p in enumerate(self.design.robots)])
        c = ca.vertcat(*[rb.centripetal_term(p, theta[i], thetadot[i])
                         for i, p in enumerate(self.design.robots)])
        return theta, thetadot, ca.mtimes(phi, ca.mtimes(a, phi_inv)), ca.mtimes(phi, c)

    @property
    def P(self) -> ca.Function:
        """P(theta, thetadot) = Φ_M A Φ_M⁻¹ (dense, 2n × 2n; for inspection)."""
        theta, thetadot, p, _ = self._dense
        return ca.Function("P", [theta, thetadot], [p], ["theta", "thetadot"], ["P"])

    @property
    def R(self) -> ca.Function:
        """R(theta, thetadot) = Φ_M C (2n)."""
        theta, thetadot, _, r = self._dense
        return ca.Function("R", [theta, thetadot], [r], ["theta", "thetadot"], ["R"])

    @property
    def n_operations(self) -> int:
        """Instructions of the controller's evaluation graph (CasADi SX)."""
        return int(self.controller.n_instructions())


def _blocks(v: ca.SX, n: int) -> list[ca.SX]:
    return [v[2 * i:2 * i + 2] for i in range(n)]


def desired_centroid(design: Design, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """z_cd(t), ż_cd(t), z̈_cd(t) by exact symbolic differentiation of the trajectory."""
    z = ca.vertcat(*[ca.SX(e.evaluate(t, "casadi")) for e in design.trajectory])
    zdot = ca.jacobian(z, t)
    return z, zdot, ca.jacobian(zdot, t)


def potential_mask(design: Design) -> np.ndarray:
    """1 on the Z components of the levels that carry the potential, 0 elsewhere (2n)."""
    mask = np.zeros(2 * design.n_robots)
    for level in design.topology.levels:
        if level.name in design.potential.levels:
            mask[level.slice()] = 1.0
    return mask


def potential_in_z(design: Design, f: ca.SX) -> ca.SX:
    """mask·Φ_M f: the repulsion f (2n, robot order) as the levels' F_pot (Z order). Linear,
    so the same map takes ḟ to dF_pot/dt."""
    F = ca.vertcat(*design.cbt.forward(_blocks(f, f.shape[0] // 2)))
    return F * ca.DM(potential_mask(design))


def potential_terms(design: Design, X: ca.SX, Xdot: ca.SX) -> tuple[ca.SX, ca.SX]:
    """F_pot,k = (Φ_M f)_k on the levels that carry it (0 elsewhere) and its exact rate
    (∂F_pot/∂X) Ẋ by forward-mode AD (``jtimes``); zeros without a potential."""
    n2 = X.shape[0]
    if design.potential is None:
        return ca.SX.zeros(n2), ca.SX.zeros(n2)
    F = potential_in_z(design, pot.repulsion(X, design.potential))
    return F, ca.jtimes(F, X, Xdot)


def desired_formation(design: Design, t: float) -> list[np.ndarray]:
    """Z_d, Ż_d, Z̈_d at time ``t`` (numpy, Z order): the reference of :func:`_reference` (the
    surfaces' outputs 3 to 5) without deriving the law."""
    ts = ca.SX.sym("t")
    shape = design.desired_shape()
    zeros = np.zeros(shape.size)
    centroid = ca.Function("desired_centroid", [ts], list(desired_centroid(design, ts)))
    return [np.concatenate([base, np.array(v).ravel()])
            for base, v in zip((shape, zeros, zeros), centroid(t), strict=True)]


def _reference(design: Design, t: ca.SX, Z: ca.SX, Zdot: ca.SX) -> tuple[ca.SX, ...]:
    """(e, ė, Z_d, Ż_d, Z̈_d) of the formation in Z coordinates at time t."""
    z_cd, z_cd_dot, z_cd_ddot = desired_centroid(design, t)
    shape = design.desired_shape()
    Zd = ca.vertcat(ca.DM(shape), z_cd)
    Zd_dot = ca.vertcat(ca.DM.zeros(shape.size), z_cd_dot)
    Zd_ddot = ca.vertcat(ca.DM.zeros(shape.size), z_cd_ddot)
    return Z - Zd, Zdot - Zd_dot, Zd, Zd_dot, Zd_ddot


def _level_laws(design: Design, error: ca.SX, error_rate: ca.SX, Zd_ddot: ca.SX,
                F_pot: ca.SX, F_pot_rate: ca.SX | None,
                sigma: ca.SX | None = None,
                integral: ca.SX | None = None) -> tuple[list[ca.SX], list[ca.SX]]:
    """Every level's (s_k, G_k) by :func:`sliding_mode_level`; F_pot_rate None leaves the rate
    out (robust mode); ``sigma`` replaces sw(s); ``integral`` is the super-twisting state v
    (Z order). A velocity design's levels are of relative degree one: ``Zd_ddot`` is then the
    desired rate Ż_d."""
    surfaces, partial_inputs = [], []
    period = design.simulation.control_period
    degree = 1 if design.actuation.velocity else 2
    for level, gains in zip(design.topology.levels, design.level_gains(), strict=True):
        sl = level.slice()
        s_k, g_k = sliding_mode_level(
            error[sl], error_rate[sl], Zd_ddot[sl], gains, design.gains.switching,
            design.gains.boundary_layer, F_pot[sl],
            0.0 if F_pot_rate is None else F_pot_rate[sl],
            switching_value=None if sigma is None else sigma[sl], control_period=period,
            relative_degree=degree, integral=None if integral is None else integral[sl])
        surfaces.append(s_k)
        partial_inputs.append(g_k)
    return surfaces, partial_inputs


def _drift(design: Design, theta: ca.SX, thetadot: ca.SX, Xdot: ca.SX) -> ca.SX:
    """P Ż + R = Φ_M (A Ẋ + C), robot by robot then one O(n) transform."""
    return ca.vertcat(*design.cbt.forward(
        [rb.drift_acceleration(p, theta[i], thetadot[i], Xdot[2 * i:2 * i + 2])
         for i, p in enumerate(design.robots)]))


def _torques(design: Design, theta: ca.SX, F: ca.SX) -> ca.SX:
    """U = B⁻¹ Φ_M⁻¹ F, robot by robot."""
    accel = design.cbt.inverse(_blocks(F, design.n_robots))
    return ca.vertcat(*[ca.mtimes(rb.input_matrix_inverse(p, theta[i]), accel[i])
                        for i, p in enumerate(design.robots)])


def _symbols(n: int) -> list[ca.SX]:
    return [ca.SX.sym("t"), ca.SX.sym("X", 2 * n), ca.SX.sym("Xdot", 2 * n),
            ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)]


def law_given_potential(design: Design) -> ca.Function | None:
    """The CasADi part of the generated C when ``potential.cutoff`` is set (None otherwise).

    (t, X, Xdot, theta, thetadot, f, fdot) -> U, the law with F_pot = mask·Φ_M f and
    dF_pot/dt = mask·Φ_M ḟ for a given repulsion f and rate ḟ (2n each, robot order), which
    the C computes by its grid pair loop within r_c (:mod:`petal.codegen.potential_c`); with
    f = :func:`petal.model.potential.repulsion` and ḟ its ``jtimes`` rate it is ``controller``. In
    the robust mode there is no fdot input. With ``[safety] method = "cbf"`` the output is
    a_nom = Φ_M⁻¹ G, the filter's nominal (:mod:`petal.law.filtered_law`). Built without the
    O(n²) all-pairs expressions, so large teams stay cheap to generate.
    """
    spec = design.potential
    if spec is None or spec.cutoff is None:
        return None
    n = design.n_robots
    t, X, Xdot, theta, thetadot = inputs = _symbols(n)
    f, fdot = ca.SX.sym("f", 2 * n), ca.SX.sym("fdot", 2 * n)
    exact = spec.mode == "exact"
    Z = ca.vertcat(*design.cbt.forward(_blocks(X, n)))
    Zdot = ca.vertcat(*design.cbt.forward(_blocks(Xdot, n)))
    error, error_rate, _, _, Zd_ddot = _reference(design, t, Z, Zdot)
    _, partial = _level_laws(design, error, error_rate, Zd_ddot, potential_in_z(design, f),
                             potential_in_z(design, fdot) if exact else None)
    G = ca.vertcat(*partial)
    if design.safety.active:
        out, name = ca.vertcat(*design.cbt.inverse(_blocks(G, n))), "a_nom"
    else:
        out, name = _torques(design, theta, G - _drift(design, theta, thetadot, Xdot)), "U"
    extra = [f, fdot] if exact else [f]
    return ca.Function("law_given_potential", [*inputs, *extra], [out],
                       [*INPUT_NAMES, *(["f", "fdot"] if exact else ["f"])], [name])


def _tracking(design: Design) -> tuple:
    """The symbols (t, X, Xdot, theta, thetadot), the reference's (e, ė, Z_d, Ż_d, Z̈_d) and
    the potential's (F_pot, dF_pot/dt) of a derivation, in this order."""
    n = design.n_robots
    t, X, Xdot, theta, thetadot = _symbols(n)
    Z = ca.vertcat(*design.cbt.forward(_blocks(X, n)))
    Zdot = ca.vertcat(*design.cbt.forward(_blocks(Xdot, n)))
    return (t, X, Xdot, theta, thetadot), _reference(design, t, Z, Zdot), potential_terms(
        design, X, Xdot)


def _surfaces_function(symbols: list, reference: tuple, surface: ca.SX,
                       potential: tuple) -> ca.Function:
    """(t, X, Xdot) -> (e, edot, s, Zd, Zd_dot, Zd_ddot, Fpot, Fpot_dot)."""
    error, error_rate, Zd, Zd_dot, Zd_ddot = reference
    return ca.Function("surfaces", symbols[:3],
                       [error, error_rate, surface, Zd, Zd_dot, Zd_ddot, *potential],
                       ["t", "X", "Xdot"],
                       ["e", "edot", "s", "Zd", "Zd_dot", "Zd_ddot", "Fpot", "Fpot_dot"])


def derive(design: Design) -> Derivation:
    """Derive the controller of ``design`` (docs/concepts.md, "The law") as CasADi functions."""
    if design.actuation.velocity:
        return derive_velocity(design)
    n = design.n_robots
    symbols, reference, (F_pot, F_pot_rate) = _tracking(design)
    t, X, Xdot, theta, thetadot = symbols
    error, error_rate, Zd, Zd_dot, Zd_ddot = reference
    cancel_rate = design.potential is not None and design.potential.mode == "exact"
    law_rate = F_pot_rate if cancel_rate else None

    sigma = ca.SX.sym("sigma", 2 * n)
    twisting = design.gains.super_twisting
    v = ca.SX.sym(INTEGRAL_NAME, 2 * n) if twisting else None
    surfaces, partial_inputs = _level_laws(design, error, error_rate, Zd_ddot, F_pot, law_rate,
                                           integral=v)
    given_inputs = _level_laws(design, error, error_rate, Zd_ddot, F_pot, law_rate, sigma)[1]
    surface = ca.vertcat(*surfaces)
    drift = _drift(design, theta, thetadot, Xdot)
    F = ca.vertcat(*partial_inputs) - drift
    inputs = [t, X, Xdot, theta, thetadot]
    state, names = ([v], [*INPUT_NAMES, INTEGRAL_NAME]) if twisting else ([], INPUT_NAMES)
    law = None
    if design.safety.active:   # U = B⁻¹(filter(Φ_M⁻¹ G) − A Ẋ − C), docs/safety.md
        from .filtered_law import FilteredLaw

        law = FilteredLaw(design, t, X, Xdot, theta, thetadot, ca.vertcat(*partial_inputs))

    def laws() -> tuple[ca.Function, ca.Function]:
        if law is None:
            U, U_given = (_torques(design, theta, F),
                          _torques(design, theta, ca.vertcat(*given_inputs) - drift))
        else:
            U, U_given = (law.torques(ca.vertcat(*partial_inputs)),
                          law.torques(ca.vertcat(*given_inputs)))
        # super-twisting: (…, v) -> (U, v_next), the shared surfaces evaluated once (cse)
        nxt = [next_integrals(design, surfaces, v)] if twisting else []
        return (ca.Function("controller", inputs + state, [U, *nxt], names,
                            ["U", "v_next"][:1 + twisting], {"cse": True} if twisting else {}),
                ca.Function("controller_given_switching", [*inputs, sigma], [U_given],
                            [*INPUT_NAMES, "sigma"], ["U"]))

    surfaces_fn = _surfaces_function(symbols, reference, surface, (F_pot, F_pot_rate))
    virtual = ca.Function("virtual_input", inputs + state, [F], names, ["F"])
    compensation = ca.Function("drift_compensation", inputs, [drift], INPUT_NAMES, ["PZdot_R"])
    derivation = Derivation(design, surfaces_fn, virtual, compensation, laws, law)
    if law is None:   # cheap: built now, as before
        derivation.controller  # noqa: B018
    return derivation


VELOCITY_INPUT_NAMES = ["t", "X", "theta"]


def derive_velocity(design: Design) -> Derivation:
    """The law of a velocity-commanded design (``robot.interface`` twist or wheel_speed;
    docs/concepts.md, "Robots that take velocity commands"): every level of relative degree one,
    G_k = Ż_kd − λ_k s_k − K_k sw(s_k), the commands of :mod:`petal.law.commands`.

    ``controller`` is (t, X, theta) -> U (2n commands); ``controller_given_switching``
    (t, X, Xdot, theta, thetadot, sigma) -> U, the rates unread (the loop's inputs).
    ``virtual_input`` is Φ_M Ẋ_cmd = G (the commanded Ż, the same five inputs as a torque
    design's) and ``drift_compensation`` 0: a kinematic robot has no drift to cancel.
    ``surfaces`` as for torque designs (s_k = e_k − F_pot,k/λ_k).
    """
    from .commands import velocity_commands

    n = design.n_robots
    symbols, reference, (F_pot, F_pot_rate) = _tracking(design)
    t, X, Xdot, theta, thetadot = symbols
    error, error_rate, _, Zd_dot, _ = reference
    surfaces, rates = _level_laws(design, error, error_rate, Zd_dot, F_pot, None)
    sigma = ca.SX.sym("sigma", 2 * n)
    given = _level_laws(design, error, error_rate, Zd_dot, F_pot, None, sigma)[1]
    G = ca.vertcat(*rates)
    law = None
    if design.safety.active:   # U = commands(filter(Φ_M⁻¹ G)), docs/safety.md
        from .velocity_filtered_law import VelocityFilteredLaw

        law = VelocityFilteredLaw(design, t, X, theta, G)
    point_filter = None if law is None else law.point_filter(X)
    U, U_given = (velocity_commands(design, theta, G, point_filter=point_filter),
                  velocity_commands(design, theta, ca.vertcat(*given),
                                    point_filter=point_filter))
    controller = ca.Function("controller", [t, X, theta], [U], VELOCITY_INPUT_NAMES, ["U"])
    inputs = [t, X, Xdot, theta, thetadot]
    # the loop's inputs (rates unread), as a torque design's: the target check's float bound
    # evaluates it on the same state vectors
    given_fn = ca.Function("controller_given_switching", [*inputs, sigma], [U_given],
                           [*INPUT_NAMES, "sigma"], ["U"])
    surfaces_fn = _surfaces_function(symbols, reference, ca.vertcat(*surfaces),
                                     (F_pot, F_pot_rate))
    virtual = ca.Function("virtual_input", inputs, [G], INPUT_NAMES, ["F"])
    compensation = ca.Function("drift_compensation", inputs, [ca.SX.zeros(2 * n)], INPUT_NAMES,
                               ["PZdot_R"])
    return Derivation(design, surfaces_fn, virtual, compensation,
                      lambda: (controller, given_fn), law)


def loop_controller(design: Design) -> ca.Function:
    """The controller as the closed loop calls it, (t, X, Xdot, theta, thetadot) -> U: the
    design's own for torque designs; a velocity design's (t, X, theta) law with the rates
    unused (what the runtime's ``petal_control_fn`` takes)."""
    if not design.actuation.velocity:
        return design.controller
    n = design.n_robots
    t, X, Xdot, theta, thetadot = _symbols(n)
    return ca.Function("loop_controller", [t, X, Xdot, theta, thetadot],
                       [design.controller(t, X, theta)], INPUT_NAMES, ["U"])
