"""One level's sliding-mode law: the construction every level shares (paper eqs. 10–13,
17–20, 24–27; docs/concepts.md, "The law"), and the switching laws it may use.

For level k with error e_k = Z_k − Z_kd, gains λ_k, δ_k, ε_k and K_k = δ_k/ε_k::

    s_k = λ_k e_k + ė_k − F_pot,k                          (eqs. 10, 17, 24; 34)
    G_k = −λ_k ė_k + Z̈_kd + dF_pot,k/dt − K_k sw(s_k)     (eqs. 11–13, 18–20, 25–27; 35)

and the team's virtual input is F_k = G_k − (P_k Ż + R_k) (:mod:`petal.law.derive`), so that
ṡ_k = −K_k sw(s_k) on every level. A robot commanded in velocity (``robot.interface`` twist or
wheel_speed) makes Z a relative-degree-one system Ż = Φ_M Ẋ, Ẋ the commanded point velocities;
its level is the same construction with ``relative_degree = 1``::

    s_k = e_k − F_pot,k/λ_k,    G_k = Ż_kd − λ_k s_k − K_k sw(s_k)     (a velocity)

so that ṡ_k = −λ_k s_k − K_k sw(s_k) − (dF_pot,k/dt)/λ_k (the potential's rate is a
disturbance: the robust mode). On s_k = 0, λ_k e_k = F_pot,k, the torque law's residual. The
implicit law is fully implicit there (backward Euler of ṡ = −λ s − K σ, σ ∈ Sgn(s), over one
period T): G_k = Ż_kd − (λ_k s_k + K_k proj_[−1,1](s_k/(K_k T)))/(1 + λ_k T), which lands s_k on 0
in one period once |s_k| ≤ K_k T (docs/concepts.md, "Robots that take velocity commands").

Super-twisting (``gains.switching = "super-twisting"`` or ``"implicit-super-twisting"``, torque
robots, sampled at T > 0) replaces the reaching term −K_k sw(s_k) by u_k, a second-order law
with an integral state v_k per component (docs/concepts.md, "Super-twisting")::

    ṡ_k = u_k = −k1 |s_k|^½ sgn(s_k) + v_k,   v̇_k = −k2 sgn(s_k)        (continuous time)

explicit (forward Euler at T, the state the caller keeps from one period to the next)::

    u_j = −k1 |s_j|^½ sgn(s_j) + v_j,   v_{j+1} = v_j − T k2 sgn(s_j)

implicit (backward Euler of both equations, Brogliato, Polyakov & Efimov's implicit
super-twisting): s_{j+1} = s_j + T u_j with u_j = −k1 |s_{j+1}|^½ σ + v_{j+1},
v_{j+1} = v_j − T k2 σ, σ ∈ Sgn(s_{j+1}). With w = s_j + T v_j this is
s_{j+1} + T k1 |s_{j+1}|^½ σ + T² k2 σ ∋ w, whose unique solution per component is::

    σ = proj_[−1,1](w/(k2 T²)),   r = |s_{j+1}|^½ = max(0, (−k1 T + √(k1² T² + 4(|w| − k2 T²)))/2)
    u_j = −k1 r σ + v_j − T k2 σ,  v_{j+1} = v_j − T k2 σ

(|w| ≤ k2 T²: s_{j+1} = 0, σ = w/(k2 T²), u_j = −s_j/T; else σ = sgn(w) and r the positive
root of r² + k1 T r + k2 T² = |w|). Without a perturbation it lands s on 0 and keeps it there;
with the held torque's drift D_j = O(T²) per period both forms keep |s| = O(T²) (the band).

The fixed-time law (``gains.switching = "fixed-time"``, Polyakov's reaching law on the same
linear surface; docs/concepts.md, "Fixed-time reaching") is a first-order law whose switching
value is sw(s) = sig(s)^a + sig(s)^b, sig(s)^p = |s|^p sgn(s), 0 < a < 1 < b::

    ṡ_k = −K_k (sig(s_k)^a + sig(s_k)^b),   reaching within T_max,k = (1/(1 − a) + 1/(b − 1))/K_k

from every start (:func:`petal.design.fixed_time.fixed_time_bound`). Its powers are positive:
sw(0) = 0 with nothing singular evaluated, in CasADi, numpy and the generated C alike.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from ..design import LevelGains

FIXED_TIME = "fixed-time"
"""The ``gains.switching`` value of the fixed-time reaching law (module doc)."""


def switching_function(s: Any, kind: str, boundary_layer: Any, backend: str = "casadi",
                       exponents: tuple[float, float] | tuple[()] = ()) -> Any:
    """sgn(s) (``"sign"``, with sgn(0) = 0), sat(s/φ) or tanh(s/φ), componentwise; for
    ``"implicit"`` the projection proj_[−1,1](s/φ) with φ = K_k T (see :func:`implicit_layer`);
    for ``"fixed-time"`` sig(s)^a + sig(s)^b with ``exponents`` = (a, b) (φ unused).
    ``backend="numpy"`` evaluates the same law on arrays (φ may then be one per component)."""
    m = ca if backend == "casadi" else np
    if kind == "sign":
        return m.sign(s)
    if kind == FIXED_TIME:
        if not exponents:
            raise ValueError("the fixed-time law needs its exponents (a, b)")
        magnitude, sign = m.fabs(s), m.sign(s)
        return sign * sum(magnitude ** p for p in exponents)
    if kind in ("sat", "implicit"):
        return m.fmin(m.fmax(s / boundary_layer, -1), 1)
    if kind == "tanh":
        return m.tanh(s / boundary_layer)
    raise ValueError(f"unknown switching function {kind!r}")


def implicit_layer(gains: LevelGains, control_period: float) -> float:
    """φ_k = K_k T of the implicit (backward-Euler) law (Acary & Brogliato 2010; Huber, Acary &
    Brogliato 2016; docs/verification.md). Discretising ṡ = −K sgn(s) over one period,
    s_{j+1} = s_j − T K σ_{j+1} with σ_{j+1} ∈ Sgn(s_{j+1}); per component this inclusion has the
    closed-form solution σ = proj_[−1,1](s_j/(K T)): the set-valued sign becomes a saturation
    whose layer is exactly one period's reach, so s lands on 0 and stays there."""
    if control_period <= 0:
        raise ValueError("the implicit law needs a control period T > 0")
    return gains.reaching_rate * control_period


def super_twisting_update(surface: Any, integral: Any, gains: LevelGains, implicit: bool,
                          control_period: float, backend: str = "casadi") -> tuple[Any, Any]:
    """(u_j, v_{j+1}) of the super-twisting law of the module doc for the surface s_j and the
    integral state v_j (componentwise; ``implicit`` the backward-Euler form), at the period
    T = ``control_period`` with the level's k1, k2. ``backend="numpy"`` on arrays."""
    m = ca if backend == "casadi" else np
    T, k1, k2 = control_period, gains.k1, gains.k2
    if T <= 0:
        raise ValueError("the super-twisting law needs a control period T > 0")
    if not implicit:
        sign = m.sign(surface)
        return -k1 * m.sqrt(m.fabs(surface)) * sign + integral, integral - T * k2 * sign
    w = surface + T * integral
    sigma = m.fmin(m.fmax(w / (k2 * T * T), -1), 1)
    root = m.sqrt(m.fmax(k1 * k1 * T * T + 4 * (m.fabs(w) - k2 * T * T), 0))
    r = m.fmax((root - k1 * T) / 2, 0)
    integral_next = integral - T * k2 * sigma
    return -k1 * r * sigma + integral_next, integral_next


INTEGRAL_NAME = "v"
"""A super-twisting controller's extra input, the integral state v (2n, Z order); its second
output is the next value ``v_next``."""


def next_integrals(design, surfaces: list[ca.SX], integral: ca.SX) -> ca.SX:
    """v_{j+1} of every level's super-twisting law (Z order) from its surface s_k and state."""
    implicit = design.gains.switching == "implicit-super-twisting"
    return ca.vertcat(*[
        super_twisting_update(s_k, integral[level.slice()], gains, implicit,
                              design.simulation.control_period)[1]
        for level, gains, s_k in zip(design.topology.levels, design.level_gains(), surfaces,
                                     strict=True)])


def sliding_mode_level(error: ca.SX, error_rate: ca.SX, desired_accel: ca.SX,
                       gains: LevelGains, switching: str, boundary_layer: float,
                       potential: ca.SX | float = 0.0,
                       potential_rate: ca.SX | float = 0.0,
                       switching_value: ca.SX | None = None,
                       control_period: float = 0.0,
                       relative_degree: int = 2,
                       integral: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
    """One level's sliding surface and the part of its virtual input that is not P Ż + R.

    Returns ``(s_k, G_k)`` with s_k = λ_k e_k + ė_k − F_pot,k and
    G_k = −λ_k ė_k + Z̈_kd + dF_pot,k/dt − (δ_k/ε_k) sw(s_k), so that F_k = G_k − (P_k Ż + R_k)
    gives ṡ_k = −(δ_k/ε_k) sw(s_k). The same construction serves every level (intra, inter,
    centroid); ``potential`` and ``potential_rate`` are 0 where the level carries no potential
    (and the rate is 0 in the robust mode). ``switching_value`` replaces sw(s_k) by a given
    vector (σ = 0 gives the equivalent control u_eq). ``switching = "implicit"`` uses the layer
    K_k T of :func:`implicit_layer` (``control_period`` = T) in place of ``boundary_layer``.

    ``relative_degree = 1`` is the velocity-commanded level of the module doc: ``desired_accel``
    is then the desired rate Ż_kd, ``error_rate`` and ``potential_rate`` are not used, and G_k
    is a velocity (s_k = e_k − F_pot,k/λ_k, G_k = Ż_kd − λ_k s_k − K_k sw(s_k); implicit: the
    fully implicit step).

    With ``switching`` super-twisting (torque levels), ``integral`` is the level's state v_k
    and the reaching term is u_k of :func:`super_twisting_update`:
    G_k = −λ_k ė_k + Z̈_kd + dF_pot,k/dt + u_k; ``switching_value`` is then the reaching term
    u_k itself (0 still gives the equivalent control; the held-drift prediction freezes u_j
    as it freezes the first-order laws' σ_j). The state's next value is that function's
    second output (:func:`next_integrals`, the controller's ``v_next``).
    """
    if relative_degree == 1:
        surface = error - potential / gains.lam
    else:
        surface = gains.lam * error + error_rate - potential
    if switching in ("super-twisting", "implicit-super-twisting"):
        if relative_degree != 2:
            raise ValueError("super-twisting is built for torque levels")
        if switching_value is None:
            if integral is None:
                raise ValueError("super-twisting needs its integral state")
            u, _ = super_twisting_update(surface, integral, gains,
                                         switching == "implicit-super-twisting", control_period)
        else:
            u = switching_value
        return surface, -gains.lam * error_rate + desired_accel + potential_rate + u
    if switching == "implicit":
        boundary_layer = implicit_layer(gains, control_period)
    if switching_value is None:
        switching_value = switching_function(surface, switching, boundary_layer,
                                             exponents=gains.exponents if switching == FIXED_TIME
                                             else ())
    reaching = gains.reaching_rate * switching_value
    if relative_degree == 1:
        restoring = gains.lam * surface + reaching
        if switching == "implicit":
            restoring = restoring / (1 + gains.lam * control_period)
        return surface, desired_accel - restoring
    return surface, -gains.lam * error_rate + desired_accel + potential_rate - reaching
