"""petal.law.velocity_barrier: the facts its docstring states, on random states and closed
loops: u = 0 is feasible at a safe state, the limit scaling after the filter keeps every row,
a blocked pair's turn is a rotation whatever its nominals' sideways parts, the continuous loop
keeps every pair at D, the sampled unicycle loop within the stated sampling margin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from petal.errors import DesignError
from petal.law.barrier import SafetySpec, select_neighbors
from petal.law.velocity_barrier import (
    barrier_values,
    filter_velocities,
    pair_rows,
    pair_turn_start,
    point_deviation,
    sampling_margin,
    wall_rows,
)
from petal.law.walls import wall_gaps

ARENA = (-1.6, 1.6, -1.0, 1.0)


def spec_of(n, **kw):
    return SafetySpec(radii=(0.11,) * n, max_acceleration=1.0, gain=kw.pop("gain", 3.0),
                      neighbors=kw.pop("neighbors", n - 1), boundary=ARENA,
                      deadlock_cosine=0.7, **kw)


def safe_state(rng, n, spec):
    """Random points with every pair ≥ D apart and every disc inside the arena."""
    P = []
    while len(P) < n:
        p = rng.uniform([-1.45, -0.85], [1.45, 0.85])
        if all(np.linalg.norm(p - q) > spec.pair_distance(0, 1) for q in P):
            P.append(p)
    return np.array(P).reshape(-1)


def rows_of(X, spec):
    out = []
    for i, nb in enumerate(select_neighbors(X, spec)):
        G, b = pair_rows(X, i, nb, spec)
        W, bw = wall_rows(X, i, spec)
        out.append((np.vstack([G, W]), np.concatenate([b, bw])))
    return out


def test_zero_is_feasible_and_scaling_after_the_filter_keeps_every_row():
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(60):
        n = int(rng.integers(2, 12))
        spec = spec_of(n)
        X = safe_state(rng, n, spec)
        u_nom = rng.normal(size=2 * n) * 0.5
        u, diag = filter_velocities(X, u_nom, spec)
        theta = rng.uniform(-np.pi, np.pi, n)
        for i, (G, b) in enumerate(rows_of(X, spec)):
            assert np.all(b <= 0)                         # u = 0 meets every row
            ui = u[2 * i:2 * i + 2]
            # the unicycle's limit scaling multiplies (v, ω), hence u = M(θ)(v, ω), by α ≤ 1
            c, s, d = math.cos(theta[i]), math.sin(theta[i]), 0.05
            v, w = c * ui[0] + s * ui[1], (-s * ui[0] + c * ui[1]) / d
            for alpha in (1.0, 0.7, 0.3, 1e-3, 0.0):
                scaled = np.array([c * alpha * v - d * s * alpha * w,
                                   s * alpha * v + d * c * alpha * w])
                worst = max(worst, float(np.max(b - G @ scaled)))
        assert diag[1] <= 1e-9 or diag[2] == 0
    assert worst <= 1e-9


def test_a_blocked_pair_circles_to_its_right_whatever_its_nominals_sideways_parts():
    """The pair turn replaces each start's component along t̂ by ρ = ½ sin φ ‖Δu‖: the pair's
    relative start is a pure rotation of 2ρ to its right, whatever sideways pull the
    formation law adds (the restoring pull that undid the earlier additive rule), and the
    normal components are the nominals'."""
    spec = spec_of(2)
    X = np.array([-0.12, 0.0, 0.12, 0.0])            # inside D: both rows bind
    rows, rhs = pair_rows(X, 0, [1], spec)
    rows_j, rhs_j = pair_rows(X, 1, [0], spec)
    t_hat = np.array([-rows[0, 1], rows[0, 0]])
    n_hat = rows[0]
    for U in (np.array([0.3, 0.05, -0.3, 0.05]),      # both drift up
              np.array([0.3, 0.2, -0.3, -0.2]),       # i pulled up, j down (a restoring pull)
              np.array([0.3, -0.2, -0.3, 0.2]),       # the opposite pull
              np.array([0.3, 0.0, -0.3, 0.0])):       # exactly head-on
        si, ti = pair_turn_start(U[:2], U[2:][None], rows, rhs, spec)
        sj, tj = pair_turn_start(U[2:], U[:2][None], rows_j, rhs_j, spec)
        assert ti and tj
        rho = 0.5 * np.sin(spec.deadlock_angle) * np.linalg.norm(U[:2] - U[2:])
        assert np.isclose(si @ t_hat, rho) and np.isclose(sj @ -t_hat, rho)   # to its right
        assert np.isclose(si @ n_hat, U[:2] @ n_hat) and np.isclose(sj @ n_hat, U[2:] @ n_hat)
    apart = np.array([-0.6, 0.0, 0.6, 0.0])             # far apart: no row binds, no turn
    rows_far, rhs_far = pair_rows(apart, 0, [1], spec)
    U = np.array([0.3, 0.2, -0.3, -0.2])
    start, turned = pair_turn_start(U[:2], U[2:][None], rows_far, rhs_far, spec)
    assert not turned and np.array_equal(start, U[:2])


def _unicycle_step(q, theta, v, w, T):
    """Exact unicycle motion over T with (v, ω) held (the axle midpoint q, heading θ)."""
    small = np.abs(w) < 1e-9
    ws = np.where(small, 1.0, w)
    dx = np.where(small, v * T * np.cos(theta), v / ws * (np.sin(theta + w * T) - np.sin(theta)))
    dy = np.where(small, v * T * np.sin(theta), -v / ws * (np.cos(theta + w * T)
                                                            - np.cos(theta)))
    return q + np.stack([dx, dy], 1), theta + w * T


def swap_loop(n, spec, T, steps, d=0.05, v_max=0.2, wheel_max=12.5, r=0.016, R=0.105):
    """n robots on a circle swap to the antipodes: nominal u = 0.5 (goal − p) capped at
    0.2 m/s, filtered, (v, ω) = M(θ)⁻¹ u, scaled into the GRITSbot wheel and speed limits,
    integrated exactly with (v, ω) held over T. Returns the min pair distance and wall gap."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.1
    P0 = np.stack([0.8 * np.cos(ang), 0.8 * np.sin(ang) * 0.9], 1)
    goal = -P0
    theta = ang + np.pi
    q = P0 - d * np.stack([np.cos(theta), np.sin(theta)], 1)
    dmin, gmin, turned = np.inf, np.inf, 0
    for _ in range(steps):
        p = q + d * np.stack([np.cos(theta), np.sin(theta)], 1)
        err = goal - p
        u_nom = 0.5 * err
        speed = np.linalg.norm(u_nom, axis=1, keepdims=True)
        u_nom = u_nom * np.minimum(1.0, 0.2 / np.maximum(speed, 1e-12))
        u, diag = filter_velocities(p.ravel(), u_nom.ravel(), spec)
        turned += diag[3] > 0
        U = u.reshape(n, 2)
        c, s = np.cos(theta), np.sin(theta)
        v, w = c * U[:, 0] + s * U[:, 1], (-s * U[:, 0] + c * U[:, 1]) / d
        wheels = np.maximum(np.abs(v + R * w / 2), np.abs(v - R * w / 2)) / r
        alpha = np.minimum(1.0, np.minimum(v_max / np.maximum(np.abs(v), 1e-12),
                                           wheel_max / np.maximum(wheels, 1e-12)))
        q, theta = _unicycle_step(q, theta, alpha * v, alpha * w, T)
        p = q + d * np.stack([np.cos(theta), np.sin(theta)], 1)
        h = barrier_values(p.ravel(), spec)
        D = spec.pair_distance(0, 1)
        dmin = min(dmin, math.sqrt(max(0.0, float(h.min()) + D * D)))
        gmin = min(gmin, float(wall_gaps(p, spec).min()))
    final = float(np.linalg.norm(p - goal, axis=1).max())
    return dmin, gmin, final, turned


@pytest.mark.parametrize("n", [4, 6, 8])
def test_the_sampled_unicycle_swap_stays_within_the_stated_margin(n):
    spec = spec_of(n)
    T = 0.033
    dmin, gmin, final, turned = swap_loop(n, spec, T, int(20 / T))   # they meet by 10 s
    w_max = 2 * 0.016 * 12.5 / 0.105
    margin = sampling_margin(0.05, 0.2, w_max, T, spec.gain)
    D = spec.pair_distance(0, 1)
    assert 0 < margin < D - 2 * 0.11                  # the 2 cm of D covers it
    assert dmin >= D - margin and dmin >= 2 * 0.11    # discs never overlap
    assert gmin >= -margin / 2 and turned > 0
    # (whether the exactly symmetric swap resolves is not the barrier's promise: with this
    # P-law nominal 8 robots do, 4 and 6 jam near the centre; docs/safety.md)
    print(f"\nswap of {n}: min distance {dmin:.4f} m (D {D:.3f}, margin {margin * 1e3:.1f} mm), "
          f"min wall gap {gmin * 1e3:.2f} mm, final {final:.4f} m")


def test_continuous_loop_keeps_every_pair_at_D():
    """Small steps (T = 1 ms, nearly continuous): the barrier holds to within O(T)."""
    spec = spec_of(4)
    dmin, gmin, _, _ = swap_loop(4, spec, 1e-3, 4000)
    assert dmin >= spec.pair_distance(0, 1) - 1e-4 and gmin >= -1e-4


def test_the_sampling_margin_numbers_and_its_premise():
    delta = point_deviation(0.05, 0.2, 3.64, 0.033)
    assert delta == pytest.approx(0.05 * (3.64 * 0.033) ** 2 / 2
                                  + 0.2 * 3.64 * 0.033**2 / 2)
    assert 7e-4 < delta < 8e-4
    assert sampling_margin(0.05, 0.2, 3.64, 0.033, 3.0) == pytest.approx(2 * delta / 0.099)
    with pytest.raises(DesignError, match="γT ≤ 1"):
        sampling_margin(0.05, 0.2, 3.64, 0.033, 40.0)
