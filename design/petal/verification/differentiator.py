"""Verify's view of estimated velocities (``[simulation.sensing] velocities``): the estimators
in an independent numpy form, and the ``differentiator-error`` check (docs/verification.md).

The numpy form (:func:`numpy_estimates`) is written from the equations of docs/concepts.md, not
from :mod:`petal.law.differentiator`: the implicit Euler inclusion
σ_{j+1} + k1 T |σ_{j+1}|^½ ς + k2 T² ς ∋ w is solved with the selection ς = clip(w/(k2 T²))
and the rationalised root |σ_{j+1}|^½ = 2ρ/(k1 T + √(k1² T² + 4ρ)), ρ = (|w| − k2 T²)⁺
(the law's form is the other root formula, (√(k1² T² + 4ρ) − k1 T)/2): the two agree to
rounding (``tests/verification/test_differentiator.py``), and sensing-replay replays the
controller on this form's estimates.

The bound (:func:`error_bound`): Levant's accuracy of the first-order differentiator under
noise |ν| ≤ ε and sampling T, for |f̈| ≤ L once converged, has the form

    |v̂ − ḟ| ≤ μ_ε √(L ε) + μ_T L T

(Levant 1998 and 2003; the constants depend on λ0, λ1 only). They are not known in closed
form; :data:`NOISE_CONSTANT` and :data:`SAMPLING_CONSTANT` are **measured** for λ0 = 1.1,
λ1 = 1.5 (``scripts/differentiator_constants.py``: the worst ratio over signals
f = A cos(ωt) with A ω² = L, noise ±ε of every pattern there (constant, alternating,
uniform, Gaussian clipped at ε) and L T²/ε from 10⁻⁴ to 10²: μ_ε = 1.862, μ_T = 0.500 at
T = 1 ms, times a margin of 1.5), and the check holds only for those gains (another λ0, λ1 is
judged with the same constants and says so). ε is the run's realised noise bound: the
largest |ν| of the seeded table (positions or headings) plus half the position quantum.
"""

from __future__ import annotations

import numpy as np

from .report import Check

NOISE_CONSTANT = 2.8
"""μ_ε of the bound (measured, with margin; module doc)."""
SAMPLING_CONSTANT = 0.75
"""μ_T of the bound (measured, with margin; module doc)."""
CALIBRATED_GAINS = (1.1, 1.5)
"""(λ0, λ1) the constants were measured for."""


def numpy_differentiator(samples: np.ndarray, k1: np.ndarray, k2: np.ndarray, T: float,
                         start: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """v̂_j (P, k) of the implicit differentiator on samples f_j (P, k), started at z0 = f_0,
    z1 = 0, or at ``start`` = (z0, z1) (the module doc's form)."""
    z0, z1 = ((samples[0].astype(float).copy(), np.zeros(samples.shape[1])) if start is None
              else (np.array(start[0], float), np.array(start[1], float)))
    reach = k2 * T * T
    out = np.empty_like(samples, dtype=float)
    for j, f in enumerate(samples):
        w = z0 + T * z1 - f
        selection = np.clip(w / reach, -1.0, 1.0)
        rho = np.maximum(np.abs(w) - reach, 0.0)
        root = 2 * rho / (k1 * T + np.sqrt((k1 * T) ** 2 + 4 * rho))
        z1 = z1 - k2 * T * selection
        z0 = f + np.sign(w) * root * root   # σ_{j+1} = sgn(w) r², zero when |w| ≤ k2 T²
        out[j] = z1
    return out


def team_gains(sensing, n: int) -> tuple[np.ndarray, np.ndarray]:
    """k1, k2 of every coordinate of p = [X (2n), θ (n)]."""
    spec = sensing.differentiator
    L = np.concatenate([np.full(2 * n, spec.lipschitz), np.full(n, spec.heading_lipschitz)])
    return spec.lambda1 * np.sqrt(L), spec.lambda0 * L


def numpy_estimates(sensing, n: int, T: float, p: np.ndarray) -> np.ndarray:
    """The estimates [Ẋ̂, θ̇̂] (P, 3n) of ``sensing.velocities`` on the samples p (P, 3n)."""
    if sensing.velocities == "difference":
        return np.vstack([np.zeros((1, p.shape[1])), np.diff(p, axis=0) / T])
    return numpy_differentiator(p, *team_gains(sensing, n), T)


def noise_bounds(sensing, n: int, periods: int) -> tuple[float, float]:
    """ε of positions and of headings: the largest error of the run's seeded noise table
    (:func:`petal.simulation.sampled.noise_table`), plus δq/2 on positions."""
    from ..simulation.sampled import noise_table

    table = noise_table(sensing, n, periods)
    quantum = (sensing.position_quantum or 0.0) / 2
    if table is None:
        return quantum, 0.0
    return (float(np.abs(table[:, :2 * n]).max()) + quantum,
            float(np.abs(table[:, 4 * n:5 * n]).max()))


def error_bound(lipschitz: float, noise: float, T: float) -> float:
    """μ_ε √(L ε) + μ_T L T (module doc)."""
    return NOISE_CONSTANT * np.sqrt(lipschitz * noise) + SAMPLING_CONSTANT * lipschitz * T


def true_rates(run) -> tuple[np.ndarray, np.ndarray]:
    """(keep, rates): which control samples t_j fall on a record, and the true [Ẋ, θ̇] there."""
    T = run.loop.period
    idx = np.minimum(np.searchsorted(run.t, run.t_samples - 1e-9 * T), len(run.t) - 1)
    keep = np.abs(run.t[idx] - run.t_samples) <= 1e-9 * T
    return keep, np.hstack([run.Xdot, run.thetadot])[idx]


def differentiator_check(run) -> Check | None:
    """``differentiator-error`` (velocities = "differentiator"): the largest velocity error
    after ``settle`` over its bound, positions and headings each against their own L and ε;
    and the hypothesis |f̈| ≤ L, the true accelerations between records after ``settle``
    (a loop whose robots accelerate beyond L has no bound: the check fails then too)."""
    d = run.design
    sensing = d.simulation.sensing
    if sensing.velocities != "differentiator" or run.velocity_estimates is None:
        return None
    spec, n, T, delay = sensing.differentiator, d.n_robots, run.loop.period, sensing.delay
    keep, rates = true_rates(run)
    late = np.maximum(np.arange(len(run.t_samples)) - delay, 0)   # the sample it was made of
    est = run.velocity_estimates
    judged = keep[late] & (run.t_samples >= spec.settle)
    judged = judged[:len(est)]
    if not judged.any():   # nothing after the settle time: no verdict, said so
        return Check("differentiator-error", True, None, 1.0,
                     f"no period after the settle time t = {spec.settle:g} s (informational)",
                     required=False)
    eps_p, eps_h = noise_bounds(sensing, n, len(run.t_samples))
    bounds = (error_bound(spec.lipschitz, eps_p, T), error_bound(spec.heading_lipschitz, eps_h, T))
    err = np.abs(est - rates[late][:len(est)])[judged]
    worst = [float(err[:, :2 * n].max()) if err.size else 0.0,
             float(err[:, 2 * n:].max()) if err.size else 0.0]
    after = run.t[1:] >= spec.settle
    acc = np.abs(np.diff(np.hstack([run.Xdot, run.thetadot]), axis=0)
                 / np.diff(run.t)[:, None])[after]
    acc_p = float(acc[:, :2 * n].max()) if acc.size else 0.0
    acc_h = float(acc[:, 2 * n:].max()) if acc.size else 0.0
    ratio = max(worst[0] / bounds[0], worst[1] / bounds[1], acc_p / spec.lipschitz,
                acc_h / spec.heading_lipschitz)
    calibrated = (spec.lambda0, spec.lambda1) == CALIBRATED_GAINS
    return Check("differentiator-error", ratio <= 1.0, ratio, 1.0,
                 f"after t = {spec.settle:g} s over {int(judged.sum())} periods: max|v̂ − ẋ| "
                 f"{worst[0]:.3g} m/s against {bounds[0]:.3g} (L = {spec.lipschitz:g} m/s², "
                 f"ε = {eps_p:.3g} m), max|ω̂ − θ̇| {worst[1]:.3g} rad/s against "
                 f"{bounds[1]:.3g} (L_θ = {spec.heading_lipschitz:g} rad/s², ε = {eps_h:.3g} "
                 f"rad); bound {NOISE_CONSTANT:g}√(Lε) + {SAMPLING_CONSTANT:g} L T, constants "
                 "measured" + ("" if calibrated else " for λ0 = 1.1, λ1 = 1.5 (not this "
                                                      "design's gains)")
                 + f"; hypothesis max|ẍ| {acc_p:.3g} ≤ L, max|θ̈| {acc_h:.3g} ≤ L_θ; "
                 "the largest of the four ratios")
