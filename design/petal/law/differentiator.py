"""Velocities from measured positions (``[simulation.sensing] velocities``; docs/concepts.md,
"Velocities from positions"): the estimators a sampled controller may read instead of a
measured Ẋ, θ̇, run per robot per coordinate (x, y, θ) once per control period T on the
measured f_j (position or heading at t_j).

``"differentiator"`` — Levant's robust exact differentiator (first order, Levant 1998) of a
signal with |f̈| ≤ L, in continuous time::

    ż0 = −k1 |z0 − f|^½ sgn(z0 − f) + z1,   ż1 = −k2 sgn(z0 − f),   k1 = λ1 √L, k2 = λ0 L

discretised by implicit (backward) Euler at T, the set-valued sign Sgn included, as the
implicit super-twisting law (:func:`petal.law.sliding_mode.super_twisting_update`; the
differentiator *is* a super-twisting loop on σ = z0 − f). With σ_{j+1} = z0_{j+1} − f_{j+1}::

    z0_{j+1} = z0_j + T (−k1 |σ_{j+1}|^½ ς + z1_{j+1}),   z1_{j+1} = z1_j − T k2 ς,
    ς ∈ Sgn(σ_{j+1})

so that with the prediction error w = z0_j + T z1_j − f_{j+1} the unique solution is
ς = proj_[−1,1](w/(k2 T²)), |σ_{j+1}|^½ the positive root r of r² + k1 T r + k2 T² = |w|
(0 when |w| ≤ k2 T²). It does not chatter (no sign is evaluated on a stale σ) and has no bias:
a ramp f = a + b t is a fixed point (w = 0, z1 = b) from any period on. The estimate is
v̂_j = z1 after the step on f_j; the state starts at z0 = f_0, z1 = 0.

``"difference"`` — the quotient v̂_j = (f_j − f_{j−1})/T (v̂_0 = 0): the baseline, whose noise
of std ν becomes √2 ν/T.

Headings are the plant's continuous θ (as measured; never wrapped), so both estimators read
them as they read positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .sliding_mode import super_twisting_update

if TYPE_CHECKING:
    from ..design import SensingSpec

ESTIMATORS = ("differentiator", "difference")


@dataclass(frozen=True)
class DifferentiatorGains:
    """k1 = λ1 √L and k2 = λ0 L of one coordinate (the names super-twisting's gains use)."""

    k1: float
    k2: float

    @classmethod
    def levant(cls, lipschitz: float, lambda0: float, lambda1: float) -> DifferentiatorGains:
        return cls(lambda1 * math.sqrt(lipschitz), lambda0 * lipschitz)


def differentiator_step(z0: Any, z1: Any, f: Any, gains: DifferentiatorGains, T: float,
                        backend: str = "casadi") -> tuple[Any, Any]:
    """(z0_{j+1}, z1_{j+1}) of the implicit differentiator (module doc) on the sample f_{j+1}
    (componentwise; ``backend="numpy"`` on arrays)."""
    rate, z1_next = super_twisting_update(z0 - f, z1, gains, True, T, backend)
    return z0 + T * rate, z1_next


def state_size(kind: str, n: int) -> int:
    """Reals the estimator ``kind`` carries per team of n robots between periods: z0, z1 of
    3n coordinates, or the previous sample of each."""
    return 6 * n if kind == "differentiator" else 3 * n


def estimator_function(kind: str, n: int, T: float, position: DifferentiatorGains | None = None,
                       heading: DifferentiatorGains | None = None) -> ca.Function:
    """estimate(state, p) -> (state_next, velocity) for the team: p = [X (2n), θ (n)] the
    measured sample, velocity = [Ẋ̂ (2n), θ̇̂ (n)]; the differentiator's state [z0 (3n), z1 (3n)]
    (``position`` gains for X, ``heading`` for θ), the difference's the previous p."""
    p = ca.SX.sym("p", 3 * n)
    state = ca.SX.sym("state", state_size(kind, n))
    if kind == "difference":
        return ca.Function("estimate", [state, p], [p, (p - state) / T],
                           ["state", "p"], ["state_next", "velocity"])
    if kind != "differentiator":
        raise ValueError(f"unknown velocity estimator {kind!r}")
    z0, z1 = state[:3 * n], state[3 * n:]
    parts = [differentiator_step(z0[s], z1[s], p[s], g, T)
             for s, g in ((slice(0, 2 * n), position), (slice(2 * n, 3 * n), heading))]
    z0n = ca.vertcat(*(a for a, _ in parts))
    z1n = ca.vertcat(*(b for _, b in parts))
    return ca.Function("estimate", [state, p], [ca.vertcat(z0n, z1n), z1n],
                       ["state", "p"], ["state_next", "velocity"])


def sensing_gains(sensing: SensingSpec) -> tuple[DifferentiatorGains, DifferentiatorGains]:
    """The differentiator's gains of positions (L) and headings (L_θ) of ``sensing``."""
    spec = sensing.differentiator
    return (DifferentiatorGains.levant(spec.lipschitz, spec.lambda0, spec.lambda1),
            DifferentiatorGains.levant(spec.heading_lipschitz, spec.lambda0, spec.lambda1))


def sensing_estimator(sensing: SensingSpec, n: int, T: float) -> ca.Function:
    """:func:`estimator_function` of ``sensing.velocities`` for n robots at the period T."""
    gains = sensing_gains(sensing) if sensing.velocities == "differentiator" else (None, None)
    return estimator_function(sensing.velocities, n, T, *gains)


def initial_state(kind: str, p0: Any) -> Any:
    """The estimator's state before period 0 from the first sample p0 (3n): z0 = p0, z1 = 0
    (so that period 0 estimates 0), or p0 as the previous sample."""
    p0 = np.asarray(p0, float)
    return np.concatenate([p0, np.zeros_like(p0)]) if kind == "differentiator" else p0.copy()
