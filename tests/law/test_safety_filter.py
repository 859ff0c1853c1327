"""petal.law.safety_filter: the SX filter equals the numpy reference; masks are exact."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from petal.errors import DesignError
from petal.law.barrier import SafetySpec, filter_accelerations, select_neighbors
from petal.law.safety_filter import filter_expression, filter_function, neighbor_masks

from ..codegen.conftest import random_team

N = 6
SPECS = {
    "k3": dict(neighbors=3),
    "k1": dict(neighbors=1, deadlock_resolution=False),
    "radius": dict(neighbors=1.1),
    "all": dict(neighbors=12, distance=0.5, iterations=5),
    "sampled": dict(neighbors=3, period=0.5),   # α(h) = min(γ e³, κ e / T) takes both branches
}


def make_spec(name, n=N):
    radii = tuple(0.1 + 0.03 * i for i in range(n))
    return SafetySpec(radii=radii, max_acceleration=1.3, gain=0.7, **SPECS[name])


@pytest.fixture(scope="module", params=sorted(SPECS))
def case(request):
    spec = make_spec(request.param)
    return spec, filter_function(spec)


def evaluate(f, X, V, A):
    a, d = f(X, V, A)
    return np.array(a).ravel(), np.array(d).ravel()


def test_casadi_filter_matches_the_numpy_reference(case):
    spec, f = case
    rng = np.random.default_rng(10)
    acted = deadlocks = 0
    for t in range(120):
        X, V, A = random_team(rng, N, t=t)
        a, d = evaluate(f, X, V, A)
        a_ref, d_ref = filter_accelerations(X, V, A, spec)
        np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12 * (1 + np.abs(a_ref).max()))
        assert np.array_equal(d[[0, 2, 3]], d_ref[[0, 2, 3]])
        assert d[1] == pytest.approx(d_ref[1], rel=1e-9, abs=1e-12)
        acted += d[0] > 0
        deadlocks += d[3]
    assert acted > 50                                  # the random states exercise the filter
    assert deadlocks > 0 or not spec.deadlock_resolution


@pytest.mark.parametrize("neighbors", [1, 2, 4, 1.0])
def test_masks_select_the_brute_force_neighbours_with_ties(neighbors):
    n = 7
    spec = SafetySpec(radii=(0.1,) * n, max_acceleration=1, gain=1, neighbors=neighbors)
    X = ca.SX.sym("X", 2 * n)
    masks = neighbor_masks(X, spec)
    flat = [masks[i][j] for i in range(n) for j in range(n) if i != j]
    f = ca.Function("m", [X], [ca.vertcat(*[ca.SX(1) if m is True else m for m in flat])])
    rng = np.random.default_rng(11)
    for trial in range(40):
        grid = rng.integers(-2, 3, size=2 * n).astype(float)   # many equal distances
        pos = grid if trial % 2 else rng.normal(size=2 * n)
        got = np.array(f(pos)).ravel().reshape(n, n - 1)
        for i, nb in enumerate(select_neighbors(pos, spec)):
            expected = np.isin([j for j in range(n) if j != i], nb)
            assert np.array_equal(got[i] == 1, expected), (pos, i)


def test_masked_out_rows_leave_a_bit_for_bit_unchanged():
    """Far robots rushing at robot 0 would violate its rows, but they are outside the radius."""
    spec = SafetySpec(radii=(0.2,) * 3, max_acceleration=1, gain=1, neighbors=2.0)
    f = filter_function(spec)
    X = np.array([0.0, 0.0, 5.0, 0.0, 0.0, -5.0])
    V = np.array([0.0, 0.0, -9.0, 0.0, 0.0, 9.0])
    rng = np.random.default_rng(12)
    for _ in range(50):
        A = rng.normal(size=6) * 10.0 ** rng.integers(-30, 30)
        a, d = evaluate(f, X, V, A)
        assert a.tobytes() == A.tobytes() and np.array_equal(d, np.zeros(4))
    unmasked = SafetySpec(radii=(0.2,) * 3, max_acceleration=1, gain=1, neighbors=2)
    a, d = evaluate(filter_function(unmasked), X, V, np.zeros(6))
    assert d[0] == 3                                 # the same rows do act when selected


def test_coincident_robots_get_a_fixed_antisymmetric_normal():
    spec = SafetySpec(radii=(0.2, 0.2), max_acceleration=1, gain=1, neighbors=1)
    X, V, A = np.zeros(4), np.array([0.5, 0.0, 0.0, 0.0]), np.zeros(4)
    a, d = evaluate(filter_function(spec), X, V, A)
    a_ref, _ = filter_accelerations(X, V, A, spec)
    assert np.all(np.isfinite(a)) and np.allclose(a, a_ref, rtol=1e-12)
    assert a[1] == 0 and a[3] == 0 and a[0] * a[2] <= 0


def test_wrong_sizes_are_refused():
    spec = make_spec("k3")
    with pytest.raises(DesignError, match="X"):
        filter_expression(ca.SX.sym("X", 3), ca.SX.sym("V", 2 * N), ca.SX.sym("A", 2 * N), spec)
