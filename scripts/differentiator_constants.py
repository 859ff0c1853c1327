"""Measure the constants of the differentiator's accuracy bound (docs/verification.md,
``differentiator-error``; :mod:`petal.verification.differentiator`):

    |v̂ − ḟ| ≤ μ_ε √(L ε) + μ_T L T       (|f̈| ≤ L, |noise| ≤ ε, after the settle time)

on signals f = A cos(ωt) with A ω² = L (|f̈| reaches L; ḟ(0) = 0, so that the estimator
starts converged, z0 = f(0), z1 = 0: the bound is the converged accuracy), at λ0 = 1.1,
λ1 = 1.5, with noise of bound ε in four patterns (constant +ε, alternating ±ε, uniform,
Gaussian clipped at ε) and L T²/ε from 1e-4 to 1e2, the largest error after 1 s: μ_T the
smallest constant that bounds the noise-free runs by μ_T L T, μ_ε the smallest that then
bounds every noisy run.

    python scripts/differentiator_constants.py      # prints the measured μ_T and μ_ε
"""

from __future__ import annotations

import numpy as np

from petal.verification.differentiator import numpy_differentiator

LAMBDA0, LAMBDA1 = 1.1, 1.5
T = 1e-3
SETTLE = 1.0
DURATION = 4.0


def worst_error(L: float, omega: float, noise: np.ndarray) -> float:
    """max |v̂ − ḟ| after SETTLE of the implicit differentiator on A cos(ωt) + noise."""
    t = np.arange(noise.size) * T
    A = L / omega**2
    f = A * np.cos(omega * t) + noise
    k1, k2 = np.array([LAMBDA1 * np.sqrt(L)]), np.array([LAMBDA0 * L])
    v = numpy_differentiator(f[:, None], k1, k2, T)[:, 0]
    late = t >= SETTLE
    return float(np.abs(v + A * omega * np.sin(omega * t))[late].max())


def patterns(eps: float, count: int, rng) -> dict[str, np.ndarray]:
    return {"constant": np.full(count, eps), "alternating": eps * (-1.0) ** np.arange(count),
            "uniform": rng.uniform(-eps, eps, count),
            "gaussian": np.clip(rng.standard_normal(count) * eps / 3, -eps, eps)}


def measure() -> tuple[float, float]:
    """(μ_T, μ_ε): the smallest constants that bound every run (module doc)."""
    rng = np.random.default_rng(0)
    count = int(DURATION / T)
    mu_T = 0.0
    for L in (1.0, 10.0, 100.0, 1000.0):
        for omega in (0.5, 2.0, 8.0):
            mu_T = max(mu_T, worst_error(L, omega, np.zeros(count)) / (L * T))
    mu_eps = 0.0
    for L in (1.0, 10.0, 100.0, 1000.0):
        for ratio in (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2):   # L T² / ε
            eps = L * T * T / ratio
            for noise in patterns(eps, count, rng).values():
                for omega in (0.5, 4.0):
                    err = worst_error(L, omega, noise) - mu_T * L * T
                    mu_eps = max(mu_eps, err / np.sqrt(L * eps))
    return mu_T, mu_eps


if __name__ == "__main__":
    mu_T, mu_eps = measure()
    print(f"measured μ_T = {mu_T:.3f}, μ_ε = {mu_eps:.3f} (λ0 = {LAMBDA0}, λ1 = {LAMBDA1}, "
          f"T = {T} s)")
