"""The velocity safety filter in the control loop of a velocity-commanded design:
U = commands(θ, filter(X, Φ_M⁻¹ G)).

The law of relative degree one (:func:`petal.law.derive.derive_velocity`) gives the levels'
rates G, and the points' velocities it asks for are u_nom = Φ_M⁻¹ G, a function of (t, X).
With ``[safety] method = "cbf"`` the filter of :mod:`petal.law.velocity_barrier` replaces u_nom
by the closest u that keeps every pair's h_ij = ‖Δp‖² − D² and every wall's barrier, and the
commands are those of u: (v, ω) = M(θ)⁻¹ u, then the limit scaling (filter first, then
limit: the module docstring of :mod:`petal.law.velocity_barrier` says why the limits cannot
break the barrier). :class:`VelocityFilteredLaw` holds the pieces as CasADi functions; the
generated C (:mod:`petal.codegen.filtered_c`) evaluates the same nominal and command functions
around the hand-written C filter with its grid neighbour search.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import casadi as ca

from .commands import commands_of_point_velocities
from .filtered_law import barrier_spec_of
from .velocity_filter import velocity_filter_function

if TYPE_CHECKING:
    from ..design import Design


class VelocityFilteredLaw:
    """The filter ∘ nominal pieces of a velocity design's controller (module docstring).

    ``nominal``: (t, X, theta) → u_nom = Φ_M⁻¹ G (θ unread); ``filter``: (X, u_nom) →
    (u, diag), :func:`~petal.law.velocity_filter.velocity_filter_function`, built on first use
    (its k-nearest masks cost O(n³) comparisons); ``command_map``: (theta, u) → U.
    """

    velocity = True

    def __init__(self, design: Design, t: ca.SX, X: ca.SX, theta: ca.SX, G: ca.SX):
        n = design.n_robots
        self.design = design
        self.spec = barrier_spec_of(design)
        rates = design.cbt.inverse([G[2 * i:2 * i + 2] for i in range(n)])
        self.nominal = ca.Function("nominal_velocity", [t, X, theta], [ca.vertcat(*rates)],
                                   ["t", "X", "theta"], ["u_nom"])
        u = ca.SX.sym("u", 2 * n)
        self.command_map = ca.Function(
            "command_map", [theta, u],
            [commands_of_point_velocities(design, theta,
                                          [(u[2 * i], u[2 * i + 1]) for i in range(n)])],
            ["theta", "u"], ["U"])

    @cached_property
    def filter(self) -> ca.Function:
        return velocity_filter_function(self.spec, "velocity_filter")

    def point_filter(self, X: ca.SX):
        """u_nom ↦ the filtered u at the points X (SX), for
        :func:`petal.law.commands.velocity_commands`."""
        return lambda u_nom: self.filter(X, u_nom)[0]
