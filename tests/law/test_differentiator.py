"""The velocity estimators (petal.law.differentiator) by two roads: the law's CasADi step
against verify's numpy form of the equations (petal.verification.differentiator), the implicit
Euler inclusion itself, a ramp's exactness, and the measured constants of the bound."""

from __future__ import annotations

import numpy as np
import pytest

from petal.law.differentiator import (
    DifferentiatorGains,
    differentiator_step,
    estimator_function,
    initial_state,
)
from petal.verification.differentiator import (
    NOISE_CONSTANT,
    SAMPLING_CONSTANT,
    numpy_differentiator,
)

GAINS = DifferentiatorGains.levant(20.0, 1.1, 1.5)
T = 1e-3


def law_sequence(f: np.ndarray, gains=GAINS) -> np.ndarray:
    """z1 of the law's step on the samples f (P,), from z0 = f0, z1 = 0."""
    z0, z1, out = f[0], 0.0, []
    for sample in f:
        z0, z1 = differentiator_step(z0, z1, sample, gains, T, backend="numpy")
        out.append(float(z1))
    return np.array(out)


def test_one_step_solves_the_implicit_euler_inclusion():
    rng = np.random.default_rng(1)
    z0, z1 = rng.normal(size=200), rng.normal(size=200) * 3
    f = z0 + T * z1 + rng.normal(size=200) * np.logspace(-9, -1, 200)   # every regime of |w|
    a0, a1 = differentiator_step(z0, z1, f, GAINS, T, backend="numpy")
    sigma = a0 - f
    selection = (z1 - a1) / (T * GAINS.k2)
    assert np.all(np.abs(selection) <= 1 + 1e-12)
    # σ⁺ + k1 T |σ⁺|^½ ς + k2 T² ς = w with ς ∈ Sgn(σ⁺): the implicit Euler step itself
    w = z0 + T * z1 - f
    residual = (sigma + GAINS.k1 * T * np.sqrt(np.abs(sigma)) * selection
                + GAINS.k2 * T * T * selection - w)
    assert np.abs(residual).max() <= 1e-12 * (1 + np.abs(w).max())
    moving = np.abs(sigma) > 0
    assert np.allclose(selection[moving], np.sign(sigma[moving]), rtol=0, atol=1e-9)


def test_law_and_numpy_form_agree_on_a_short_noisy_sequence():
    rng = np.random.default_rng(2)
    t = np.arange(300) * T
    f = np.sin(3 * t) + rng.uniform(-1e-3, 1e-3, t.size)
    law = law_sequence(f)
    independent = numpy_differentiator(f[:, None], np.array([GAINS.k1]),
                                       np.array([GAINS.k2]), T)[:, 0]
    # the two root formulas round z0 differently by an ulp, which reaches z1 through w/T
    assert np.abs(law - independent).max() <= 1e-11 * (1 + np.abs(law).max())
    assert np.abs(law).max() > 0.5   # it did estimate something


def test_a_ramp_is_a_fixed_point_and_the_casadi_function_is_the_law():
    n = 2
    fn = estimator_function("differentiator", n, T, GAINS, DifferentiatorGains.levant(
        50.0, 1.1, 1.5))
    slope = np.array([0.3, -1.2, 2.0, 0.7, -0.4, 5.0])
    state = initial_state("differentiator", np.zeros(3 * n))
    for j in range(1, 4000):
        state, v = fn(state, slope * j * T)
    assert np.allclose(np.array(v).ravel(), slope, rtol=0, atol=1e-9)
    diff = estimator_function("difference", n, T)
    _, v = diff(np.zeros(3 * n), slope * T)
    assert np.allclose(np.array(v).ravel(), slope, rtol=1e-12)


@pytest.mark.parametrize("L, eps", [(10.0, 1e-3), (100.0, 1e-4), (1000.0, 1e-5)])
def test_the_stated_bound_holds_on_a_signal_it_was_not_measured_on(L, eps):
    """f = A cos(ωt) + A/3 cos(2.7 ωt) (|f̈| ≤ L) and uniform noise: not among the calibration's
    signals (scripts/differentiator_constants.py)."""
    rng = np.random.default_rng(3)
    t = np.arange(4000) * T
    omega = 1.3
    A = L / (omega**2 * (1 + 2.7**2 / 3))
    f = A * (np.cos(omega * t) + np.cos(2.7 * omega * t) / 3)
    rate = -A * omega * (np.sin(omega * t) + 2.7 * np.sin(2.7 * omega * t) / 3)
    gains = DifferentiatorGains.levant(L, 1.1, 1.5)
    v = numpy_differentiator((f + rng.uniform(-eps, eps, t.size))[:, None],
                             np.array([gains.k1]), np.array([gains.k2]), T)[:, 0]
    err = np.abs(v - rate)[t >= 1.0].max()
    bound = NOISE_CONSTANT * np.sqrt(L * eps) + SAMPLING_CONSTANT * L * T
    assert err <= bound
    assert err > bound / 50   # the bound is not vacuous


