"""petal.law.barrier: the barrier math, the per-robot filter and the guarantee in simulation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from petal.errors import DesignError
from petal.law.barrier import (
    COLLISION_MARGIN,
    SafetySpec,
    acceleration_bound,
    barrier_values,
    closest_acceleration,
    default_max_acceleration,
    filter_accelerations,
    filter_robot,
    pair_barrier,
    robot_rows,
    select_neighbors,
)

from ..codegen.conftest import closed_loop

A_MAX, GAMMA, D = 1.3, 0.7, 0.45


def spec_for(n, **kw):
    base = {"radii": (0.2,) * n, "max_acceleration": A_MAX, "gain": GAMMA, "neighbors": n - 1}
    return SafetySpec(**(base | kw))


@pytest.mark.parametrize("key, value", [("radii", ()), ("radii", (0.2, -1.0)),
                                        ("max_acceleration", 0.0), ("gain", float("nan")),
                                        ("neighbors", 0), ("neighbors", True),
                                        ("neighbors", -1.5), ("iterations", 0),
                                        ("distance", -0.1), ("deadlock_cosine", 1.0),
                                        ("deadlock_resolution", 1)])
def test_spec_refuses_bad_values(key, value):
    with pytest.raises(DesignError, match=key.split("_")[0]):
        spec_for(2, **{key: value})


def test_pair_distance():
    s = SafetySpec(radii=(0.1, 0.3), max_acceleration=1, gain=1, neighbors=1)
    assert s.pair_distance(0, 1) == 0.1 + 0.3 + COLLISION_MARGIN
    assert spec_for(2, distance=0.7).pair_distance(1, 0) == 0.7


def test_acceleration_bound_is_the_inscribed_circle_of_the_reachable_rhombus():
    m, inertia, d, R, r, tau = 4.0, 0.5, 0.1, 0.3, 0.05, 2.0
    J = inertia - m * d**2
    M = np.array([[1 / (m * r), 1 / (m * r)], [d * R / (J * r), -d * R / (J * r)]])
    # along direction u the largest reachable |a| is τ / ‖M⁻¹ u‖∞ (box constraint on τ)
    ang = np.linspace(0, 2 * np.pi, 20001)
    reach = tau / np.abs(np.linalg.solve(M, np.stack([np.cos(ang), np.sin(ang)]))).max(axis=0)
    bound = acceleration_bound(m, inertia, d, R, r, tau)
    assert reach.min() == pytest.approx(bound, rel=1e-6)
    assert reach.min() >= bound * (1 - 1e-12)
    assert default_max_acceleration(m, inertia, d, R, r, tau) == 0.5 * bound
    with pytest.raises(DesignError):
        acceleration_bound(m, 0.01, d, R, r, tau)     # J ≤ 0


def motion(p, v, a, t):
    """Position and velocity of double integrators under constant acceleration."""
    return p + v * t + 0.5 * a * t**2, v + a * t


def test_h_and_hdot_match_finite_differences_along_double_integrator_motion():
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 200:
        p, v, a = rng.normal(size=(3, 2, 2)) * np.array([3.0, 1.0, 1.0])[:, None, None]
        t, eps = rng.uniform(0, 1), 1e-5

        (p0, v0), (pp, vp), (pm, vm) = (motion(p, v, a, t + dt) for dt in (0, eps, -eps))
        if np.linalg.norm(p0[0] - p0[1]) < D + 0.2:
            continue
        h, n_hat, q = pair_barrier(p0[0] - p0[1], v0[0] - v0[1], D, A_MAX)
        r = np.linalg.norm(p0[0] - p0[1])
        assert h == pytest.approx(math.sqrt(4 * A_MAX * (r - D))
                                  + (p0[0] - p0[1]) @ (v0[0] - v0[1]) / r, rel=1e-13)
        hp = pair_barrier(pp[0] - pp[1], vp[0] - vp[1], D, A_MAX)[0]
        hm = pair_barrier(pm[0] - pm[1], vm[0] - vm[1], D, A_MAX)[0]
        hdot = n_hat @ (a[0] - a[1]) + q
        assert (hp - hm) / (2 * eps) == pytest.approx(hdot, rel=1e-6, abs=1e-7)
        checked += 1


def test_rows_are_exactly_the_pair_constraint_when_both_robots_apply_their_halves():
    rng = np.random.default_rng(2)
    spec = spec_for(2, distance=D)
    for _ in range(200):
        X, V = rng.normal(size=4) * 2, rng.normal(size=4)
        if np.linalg.norm(X[:2] - X[2:]) < D + 0.05:
            continue
        (g0,), (b0,) = robot_rows(X, V, 0, [1], spec)
        (g1,), (b1,) = robot_rows(X, V, 1, [0], spec)
        assert b0 == b1 and np.array_equal(g0, -g1)
        h, n_hat, q = pair_barrier(X[:2] - X[2:], V[:2] - V[2:], D, A_MAX)
        tangent = np.array([-n_hat[1], n_hat[0]])
        slack = rng.uniform(0, 1, 2) * [0, 1][rng.integers(2)]     # on the boundary or inside
        a0 = (b0 + slack[0]) * g0 + rng.normal() * tangent
        a1 = (b1 + slack[1]) * g1 + rng.normal() * tangent
        value = n_hat @ (a0 - a1) + q + GAMMA * h**3
        scale = abs(q) + GAMMA * abs(h) ** 3 + abs(a0).sum() + abs(a1).sum()
        assert value == pytest.approx(slack.sum(), abs=1e-13 * scale)


def test_barrier_values_symmetric_and_infinite_diagonal():
    rng = np.random.default_rng(3)
    spec = SafetySpec(radii=(0.1, 0.2, 0.3, 0.2), max_acceleration=1, gain=1, neighbors=3)
    X, V = rng.normal(size=8) * 3, rng.normal(size=8)
    h = barrier_values(X, V, spec)
    assert np.all(np.isinf(np.diag(h))) and np.allclose(h, h.T, rtol=1e-14)
    dp, dv = X[:2] - X[6:], V[:2] - V[6:]
    r = np.linalg.norm(dp)
    expected = math.sqrt(4 * max(0.0, r - spec.pair_distance(0, 3))) + dp @ dv / r
    assert h[0, 3] == pytest.approx(expected, rel=1e-13)


# -- the per-robot filter ------------------------------------------------------------------------

def test_one_active_row_is_the_exact_half_space_projection():
    rng = np.random.default_rng(4)
    for _ in range(100):
        a0, g = rng.normal(size=2), rng.normal(size=2)
        b = g @ a0 + rng.uniform(0.1, 2)                  # violated
        a, residual, changed = filter_robot(a0, [g], [b], iterations=16)
        expected = a0 + (b - g @ a0) / (g @ g) * g
        np.testing.assert_allclose(a, expected, rtol=1e-15, atol=1e-15)
        assert changed and residual <= 1e-14 * (1 + abs(b))
        assert g @ a >= b - 1e-14 * (1 + abs(b))


def test_inactive_filter_returns_a_nom_exactly():
    rng = np.random.default_rng(5)
    for m in range(0, 5):
        a0, G = rng.normal(size=2), rng.normal(size=(m, 2))
        b = G @ a0 - rng.uniform(0.01, 1, m)               # all satisfied
        a, residual, changed = filter_robot(a0, G, b, iterations=16)
        assert a.tobytes() == a0.tobytes() and residual == 0.0 and not changed


def qp_by_active_sets(a0, G, b):
    """min ‖a − a0‖² s.t. G a ≥ b in 2-D: the best feasible candidate over active sets of
    size 0, 1 and 2 (the projection onto their boundaries' intersection)."""
    best = None
    for size in (0, 1, 2):
        for act in itertools.combinations(range(len(b)), size):
            Ga, ba = G[list(act)], b[list(act)]
            if size == 0:
                a = a0.copy()
            elif size == 1:
                a = a0 + (ba[0] - Ga[0] @ a0) / (Ga[0] @ Ga[0]) * Ga[0]
            else:
                if abs(np.linalg.det(Ga)) < 1e-9:
                    continue
                a = np.linalg.solve(Ga, ba)
            if np.all(G @ a >= b - 1e-10) and (best is None
                                               or np.sum((a - a0) ** 2) < np.sum((best - a0)**2)):
                best = a
    return best


def qp_by_slsqp(a0, G, b):
    res = minimize(lambda x: np.sum((x - a0) ** 2), a0, jac=lambda x: 2 * (x - a0),
                   constraints=[{"type": "ineq", "fun": lambda x: G @ x - b, "jac": lambda x: G}],
                   method="SLSQP", options={"ftol": 1e-14, "maxiter": 200})
    assert res.success
    return res.x


def test_several_rows_match_independent_qp_solutions():
    rng = np.random.default_rng(6)
    for _ in range(60):
        m = int(rng.integers(2, 6))
        angles = rng.uniform(-np.pi / 2, np.pi / 2, m)         # normals in a half-plane: feasible
        G = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        a0 = rng.normal(size=2) * 2
        b = G @ a0 + rng.normal(size=m)
        a, residual, _ = filter_robot(a0, G, b, iterations=2000)
        assert residual == pytest.approx(max(0.0, np.max(b - G @ a)), abs=0)
        assert np.all(G @ a >= b - residual - 1e-15)
        exact = qp_by_active_sets(a0, G, b)
        np.testing.assert_allclose(a, exact, atol=1e-6)
        np.testing.assert_allclose(a, qp_by_slsqp(a0, G, b), atol=1e-6)


def test_default_sweeps_report_their_residual():
    rng = np.random.default_rng(7)
    for _ in range(100):
        G = rng.normal(size=(4, 2))
        a0, b = rng.normal(size=2), rng.normal(size=4)
        a, residual, _ = filter_robot(a0, G, b, iterations=16)
        assert residual == max(0.0, float(np.max(b - G @ a)))


def test_team_filter_leaves_far_apart_robots_alone():
    spec = spec_for(4)
    X = np.array([0, 0, 10, 0, 0, 10, 10, 10.0])
    a_nom = np.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.0, 1.0, 2.0])
    a, diag = filter_accelerations(X, np.zeros(8), a_nom, spec)
    assert a.tobytes() == a_nom.tobytes() and np.array_equal(diag, np.zeros(4))


def test_brute_force_neighbours_break_ties_by_index():
    X = np.array([0, 0, 1, 0, -1, 0, 0, 1, 0, -1, 3, 3.0])
    assert [list(nb) for nb in select_neighbors(X, spec_for(6, neighbors=2))][0] == [1, 2]
    assert list(select_neighbors(X, spec_for(6, neighbors=3))[0]) == [1, 2, 3]
    assert list(select_neighbors(X, spec_for(6, neighbors=1.0001))[0]) == [1, 2, 3, 4]


# -- the guarantee in simulation -----------------------------------------------------------------

def head_on(n):
    if n == 2:
        P0 = np.array([[-2.0, 0.0], [2.0, 0.0]])
    else:
        ang = np.deg2rad([90.0, 210.0, 330.0])
        P0 = 2.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return P0, -P0


def pair_stats(P, V, spec):
    n = P.shape[1]
    dist = min(np.linalg.norm(P[:, i] - P[:, j], axis=1).min()
               for i in range(n) for j in range(i + 1, n))
    h = min(pair_barrier(P[:, i] - P[:, j], V[:, i] - V[:, j], spec.pair_distance(i, j),
                         spec.max_acceleration)[0].min()
            for i in range(n) for j in range(i + 1, n))
    return dist, h


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("deadlock_resolution", [True, False])
def test_head_on_robots_keep_their_distance_with_the_filter(n, deadlock_resolution):
    spec = spec_for(n, max_acceleration=1.0, gain=1.0, deadlock_resolution=deadlock_resolution)
    P0, goals = head_on(n)
    D_pair = spec.pair_distance(0, 1)
    P, V, diag = closed_loop(spec, P0, goals, dt=2e-3, steps=7500)
    dist, h = pair_stats(P, V, spec)
    assert dist >= D_pair - 1e-3 and h >= -1e-3
    assert diag[:, 1].max() < 1e-9 and diag[:, 0].max() > 0    # feasible, and it acted
    reached = np.abs(P[-1] - goals).max() < 0.05
    assert reached == deadlock_resolution                      # the right-hand rule unlocks them
    assert (diag[:, 3].sum() > 0) == deadlock_resolution


@pytest.mark.parametrize("n", [2, 3])
def test_head_on_robots_collide_without_the_filter(n):
    spec = spec_for(n, max_acceleration=1.0, gain=1.0)
    P0, goals = head_on(n)
    P, V, _ = closed_loop(spec, P0, goals, dt=2e-3, steps=3000, filtered=False)
    assert pair_stats(P, V, spec)[0] < 0.1 * spec.pair_distance(0, 1)


# -- the exact per-robot solve of the acceleration filter -----------------------------------------

def unit_rows(rng, m, spread=np.pi / 2):
    angles = rng.uniform(-spread, spread, m)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def test_the_exact_solve_matches_independent_qp_solutions():
    """closest_acceleration against the active-set enumeration (and SLSQP up to 5 rows, where
    it converges reliably) on feasible rows (unit normals in a half-plane) of up to 12 rows:
    equal to rounding, residual ≤ 1e-12."""
    rng = np.random.default_rng(61)
    for _ in range(200):
        m = int(rng.integers(1, 13))
        G = unit_rows(rng, m)
        a0 = rng.normal(size=2) * 2
        b = G @ a0 + rng.normal(size=m)
        a, residual, changed = closest_acceleration(a0, G, b)
        assert residual <= 1e-12 * (1 + np.abs(b).max())
        np.testing.assert_allclose(a, qp_by_active_sets(a0, G, b), atol=1e-9)
        if m <= 5:
            np.testing.assert_allclose(a, qp_by_slsqp(a0, G, b), atol=1e-6)
        assert changed == bool(np.any(G @ a0 < b))


def test_the_exact_solve_leaves_a_satisfied_start_alone():
    rng = np.random.default_rng(62)
    for m in range(0, 6):
        a0, G = rng.normal(size=2), unit_rows(rng, m, np.pi)
        b = G @ a0 - rng.uniform(0.01, 1, m)
        a, residual, changed = closest_acceleration(a0, G, b)
        assert a.tobytes() == a0.tobytes() and residual == 0.0 and not changed


def test_the_exact_solve_converges_where_sixteen_sweeps_do_not():
    """Seeded fault (the old solver): nearly parallel rows, as a robot pressed between
    neighbours in a crowd has them (circle-swap's 76 'infeasible' samples at T = 1 ms were all
    feasible by LP). Hildreth's 16 sweeps leave a residual; the exact solve leaves none."""
    angles = np.array([0.19016203, -0.18330598, -0.26035895])   # a random search's worst
    G = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    a0, b = np.zeros(2), np.array([0.83738077, 0.8670422, 0.85275945])
    _, hildreth, _ = filter_robot(a0, G, b, iterations=16)
    a, residual, _ = closest_acceleration(a0, G, b)
    assert hildreth > 1e-3 and residual <= 1e-12
    np.testing.assert_allclose(a, qp_by_active_sets(a0, G, b), atol=1e-9)


def test_jointly_infeasible_rows_are_reported_not_hidden():
    """Two opposite rows that both demand +1 m/s² (a robot squeezed between two neighbours that
    close on it at their braking limit): no a meets both, the later row wins and the residual
    says so. A cutting row that no point meets together with the earlier ones: the same."""
    G, b = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, 1.0])
    a, residual, _ = closest_acceleration(np.zeros(2), G, b)
    assert residual == pytest.approx(2.0) and a[0] == pytest.approx(-1.0)
    G = np.array([[1.0, 0.0], [0.0, 1.0], [-np.sqrt(0.5), -np.sqrt(0.5)]])
    a, residual, _ = closest_acceleration(np.zeros(2), G, np.array([1.0, 1.0, 0.0]))
    assert G[2] @ a == pytest.approx(0.0, abs=1e-12) and residual > 0.5
