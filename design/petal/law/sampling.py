"""The sampled-data pair row of the acceleration filter (:mod:`petal.law.barrier`, docs/safety.md
"The sampled loop"): the class-K function and the speed margin that keep h ≥ 0 in the loop that
runs, where the filter is evaluated once per control period and its torque held.

With a period T > 0 the filter is evaluated at t_k and its torque held for T. The
continuous row lets h fall at γh³, which over a held period overshoots wherever γh²T > 1
(h > 0.32 m/s at T = 10 ms, γ = 1000). The sampled rows use instead

    ḣ_k ≥ −α(h_k),   α(h) = min(γ e³, κ e / T),   e = h − σ,   κ = SAMPLING_SHARE = ½,
    σ = 2 a_max T   (:func:`sampling_margin`).

Let H bound |ḧ| over the period. Since min(γe³, κe/T) ≤ κe/T for either sign of e, every
row gives ḣ_k ≥ −κ e_k/T, and by Taylor e(t_k + τ) ≥ (1 − κτ/T) e_k − Hτ²/2 for τ ∈ [0, T].
If e_k ≥ −HT²/(2κ), then e(t_k + τ) ≥ −HT²/(2κ) + Hτ(T − τ)/2 ≥ −HT²/(2κ): by induction from
a start with h ≥ σ − HT²/(2κ), at and between the samples
h ≥ σ − HT²/(2κ) = σ − HT². With σ = 2 a_max T, h ≥ 0 holds whenever H ≤ 2 a_max/T (2000 m/s³
at T = 1 ms, 200 m/s³ at 10 ms). H is a premise, not a consequence of the filter: it collects
the held acceleration's drift within the period (the heading turns B(θ) under a held torque),
the nominal's and the normal's turn, and the 1/s term of q near r = D. `petal verify`'s
``barrier`` measures the result. A pair at rest now stops where s ≥ σ, r − D ≥ σ²/(4 a_max) =
a_max T² (1 µm at 1 ms). In continuous time (T = 0) σ = 0 and α(h) = γh³: the rows are the
continuous ones, bit for bit. Walls keep the continuous rows (:mod:`petal.law.walls`).
"""

from __future__ import annotations

import numpy as np

SAMPLING_SHARE = 0.5   # κ: a sampled row lets e = h − σ fall by at most this share per period


def sampling_margin(max_acceleration: float, period: float) -> float:
    """σ = 2 a_max T [m/s], the speed margin a sampled pair row keeps (module docstring,
    "Sampled-data"): the relative speed two robots braking at a_max lose in one period; 0 in
    continuous time."""
    return 2.0 * max_acceleration * period


def sampled_class_k(h, gamma: float, rate: float, margin: float):
    """α(h) = min(γ e³, rate · e), e = h − margin, rate = κ/T (numpy, elementwise; the CasADi
    filter and the C template write the same operations in the same order)."""
    e = h - margin
    return np.minimum(gamma * (e * e * e), rate * e)
