"""The safety filter in the control loop: U = B⁻¹ (filter(a_nom) − A Ẋ − C).

The derived law (:mod:`petal.law.derive`) gives, per level, the part G_k of the virtual input that
is not P Ż + R, so that F = G − Φ_M (A Ẋ + C) and U = B⁻¹ Φ_M⁻¹ F. The acceleration the law
asks of robot i's controlled point is therefore

    a_nom = Φ_M⁻¹ G         (p̈ = A Ẋ + B U + C = Φ_M⁻¹ G, robot by robot),

a function of (t, X, Ẋ) alone. With ``[safety] method = "cbf"`` the filter of
:mod:`petal.law.barrier` replaces a_nom by the least-squares closest a that satisfies every
pair row, and the torques are the same map applied to it:

    U_i = B_i(θ_i)⁻¹ (a_i − A_i(θ_i, θ̇_i) ṗ_i − C_i(θ_i, θ̇_i)).

Where the filter leaves a_nom alone (a = a_nom bit for bit, no row violated) U equals the
unfiltered law up to rounding (Φ_M⁻¹ is applied before, not after, the drift is subtracted).
:class:`FilteredLaw` holds the three pieces as CasADi functions; the generated C
(:mod:`petal.codegen.filtered_c`) evaluates the same nominal and torque functions around the
hand-written C filter with its grid neighbour search.
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..model.robot import drift_acceleration, input_matrix_inverse
from .barrier import SafetySpec
from .safety_filter import filter_function

if TYPE_CHECKING:   # only for annotations: petal.design imports petal.design.safety
    from ..design import Design


def _blocks(v: ca.SX, n: int) -> list[ca.SX]:
    return [v[2 * i:2 * i + 2] for i in range(n)]


def barrier_spec_of(design: Design) -> SafetySpec:
    """The design's :class:`~petal.law.barrier.SafetySpec` (radii from ``robot.radius``; an
    acceleration filter sampled at ``simulation.control_period`` carries that period; a
    velocity design's carries its formation slots, which orient the pair turn)."""
    velocity = design.actuation.velocity
    period = 0.0 if velocity else design.simulation.control_period
    slots = (tuple(map(tuple, np.asarray(design.basis, float).reshape(-1, 2).tolist()))
             if velocity else None)
    return design.safety.barrier_spec(tuple(p.radius for p in design.robots), period, slots)


class FilteredLaw:
    """The filter ∘ nominal pieces of one design's controller (module docstring).

    ``filter``: (X, Xdot, a_nom) → (a, diag), :func:`~petal.law.safety_filter.filter_function`,
    built on first use (its k-nearest masks cost O(n³) comparisons); ``torque_map``:
    (Xdot, theta, thetadot, a) → U; ``nominal``: (t, X, Xdot, theta, thetadot) → a_nom, from the
    law's G (2n, Z order, an SX expression of the inputs).
    """

    def __init__(self, design: Design, t: ca.SX, X: ca.SX, Xdot: ca.SX, theta: ca.SX,
                 thetadot: ca.SX, G: ca.SX):
        self.design = design
        self.inputs = [t, X, Xdot, theta, thetadot]
        self.spec = barrier_spec_of(design)
        n = design.n_robots
        a = ca.SX.sym("a", 2 * n)
        torque = []
        for i, p in enumerate(design.robots):
            drift = drift_acceleration(p, theta[i], thetadot[i], Xdot[2 * i:2 * i + 2])
            torque.append(ca.mtimes(input_matrix_inverse(p, theta[i]),
                                    a[2 * i:2 * i + 2] - drift))
        self.torque_map = ca.Function("torque_map", [Xdot, theta, thetadot, a],
                                      [ca.vertcat(*torque)], ["Xdot", "theta", "thetadot", "a"],
                                      ["U"])
        self.nominal = ca.Function("nominal_acceleration", self.inputs,
                                   [self.nominal_acceleration(G)],
                                   ["t", "X", "Xdot", "theta", "thetadot"], ["a_nom"])

    @cached_property
    def filter(self) -> ca.Function:
        return filter_function(self.spec, "cbf_filter")

    def __getstate__(self) -> dict:
        """Pickled (a sweep's worker processes) as its CasADi functions, which CasADi
        serialises, without the SX symbols the law was built from (an SX pickles only inside
        a CasADi context): an unpickled law evaluates but builds no new expression."""
        return {**self.__dict__, "inputs": None}

    def nominal_acceleration(self, G: ca.SX) -> ca.SX:
        """a_nom = Φ_M⁻¹ G (2n, robot order) of the law's G (2n, Z order)."""
        n = self.design.n_robots
        return ca.vertcat(*self.design.cbt.inverse(_blocks(G, n)))

    def torques(self, G: ca.SX) -> ca.SX:
        """U of the filtered law for the law's G (an SX expression of the inputs)."""
        if self.inputs is None:
            raise RuntimeError("FilteredLaw.torques: an unpickled law builds no expression "
                               "(derive the design again)")
        a_nom = self.nominal_acceleration(G)
        _, X, Xdot, theta, thetadot = self.inputs
        a, _ = self.filter(X, Xdot, a_nom)
        return self.torque_map(Xdot, theta, thetadot, a)
