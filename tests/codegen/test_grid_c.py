"""petal.codegen.safety_c.grid_c_source: the grid's radius and k-nearest queries equal a brute
force exactly (same squared distances, ties by index), on awkward clouds and on 10,000 robots."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from petal.codegen.safety_c import grid_c_source, grid_table_size

from .conftest import SWEEP, c_sweep, dtype_of

N = 300


def brute_force(P, dtype, r2=None, k=None, rows=None):
    """Neighbour lists by brute force in the build's arithmetic (numpy float32 / float64)."""
    P = np.asarray(P, dtype)
    index = np.arange(len(P))
    out = []
    for i in range(len(P)) if rows is None else rows:
        ex, ey = P[:, 0] - P[i, 0], P[:, 1] - P[i, 1]
        with np.errstate(over="ignore"):
            d2 = ex * ex + ey * ey
        if r2 is not None:
            out.append(index[(d2 < r2) & (index != i)])
        else:
            order = np.lexsort((index, d2))
            out.append(np.sort(order[order != i][:k]))
    return out


def clouds(rng, n, precision):
    big = 1e160 if precision == "double" else 3e19     # squared distances overflow to inf
    yield "uniform", rng.uniform(-10, 10, (n, 2))
    yield "duplicates", rng.integers(-3, 4, (n, 2)).astype(float)
    yield "identical", np.full((n, 2), 2.5)
    yield "line-x", np.stack([rng.uniform(-50, 50, n), np.full(n, -3.0)], axis=1)
    t = rng.uniform(-5, 5, n)
    yield "line-diagonal", np.stack([t, 2 * t + 1], axis=1)
    yield "far-offset", rng.uniform(-10, 10, (n, 2)) + [1e12, -1e12]
    yield "huge-spread", rng.uniform(-1e15, 1e15, (n, 2))
    two = rng.normal(size=(n, 2))
    two[n // 2:] += [1e9, -1e9]
    yield "two-clusters", two
    yield "overflow", rng.uniform(-big, big, (n, 2))
    yield "negative", -rng.exponential(1e3, (n, 2))


@pytest.fixture(scope="module", params=["double", "float"])
def grid(request, compiler):
    precision = request.param
    source = grid_c_source("P", precision, N) + SWEEP.replace("REAL", precision)
    return precision, c_sweep(compiler.library(source), precision, N)


def test_table_size_is_a_power_of_two_at_least_2n():
    for n in (1, 2, 3, 4, 5, 100, 1000, 10000):
        t = grid_table_size(n)
        assert t >= 2 * n and t & (t - 1) == 0 and t < 4 * n + 2


def test_queries_equal_brute_force_on_awkward_clouds(grid):
    precision, sweep = grid
    dt = dtype_of(precision)
    rng = np.random.default_rng(30)
    for name, cloud in clouds(rng, N, precision):
        P = cloud.astype(dt)
        X = P.reshape(-1)
        span = float(np.ptp(P.astype(np.float64), axis=0).max())
        for radius in {1.0, 0.01 * span, 0.1 * span, 0.5 * span} - {0.0}:
            r = dt(radius)
            with np.errstate(over="ignore"):
                r2 = r * r
            if not np.isfinite(r2):
                continue
            got = sweep(X, radius=r, r2=r2)
            for i, (g, e) in enumerate(zip(got, brute_force(P, dt, r2=r2), strict=True)):
                assert np.array_equal(g, e), (name, "radius", radius, i)
        for k in (1, 4, 17, N - 2, N - 1, N + 3):
            got = sweep(X, k=k)
            for i, (g, e) in enumerate(zip(got, brute_force(P, dt, k=k), strict=True)):
                assert np.array_equal(g, e), (name, "k", k, i)


def test_query_radius_larger_than_the_build_radius_adds_rings(grid):
    """The radius query is exact for any r2, even when the cells were built for a smaller one."""
    precision, sweep = grid
    dt = dtype_of(precision)
    P = np.random.default_rng(31).uniform(-10, 10, (N, 2)).astype(dt)
    r2 = dt(3.7) * dt(3.7)
    got = sweep(P.reshape(-1), radius=dt(0.5), r2=r2)
    for g, e in zip(got, brute_force(P, dt, r2=r2), strict=True):
        assert np.array_equal(g, e)


COUNTER = ("static long P_visits;\n#define P_GRID_VISIT() (++P_visits)\n",
           "long t_visits(void) { long v = P_visits; P_visits = 0; return v; }\n")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_ten_thousand_robots(compiler, precision):
    """Exact on 10,000 robots, and O(n k): the queries look at a few cells' robots each (the
    count of candidates visited, through the template's P_GRID_VISIT hook), not at all n."""
    n = 10_000
    dt = dtype_of(precision)
    source = (COUNTER[0] + grid_c_source("P", precision, n) + SWEEP.replace("REAL", precision)
              + COUNTER[1])
    lib = compiler.library(source)
    sweep = c_sweep(lib, precision, n)
    lib.t_visits.restype = ctypes.c_long
    rng = np.random.default_rng(32)
    P = rng.uniform(0, 100, (n, 2)).astype(dt)        # one robot per m² on average
    X = P.reshape(-1)
    rows = rng.choice(n, 300, replace=False)
    for label, kw, ref, neighbours in (
            ("radius 1.5 m", dict(radius=dt(1.5), r2=dt(1.5) * dt(1.5)),
             dict(r2=dt(1.5) * dt(1.5)), np.pi * 1.5**2),
            ("6 nearest", dict(k=6), dict(k=6), 6), ("32 nearest", dict(k=32), dict(k=32), 32)):
        lib.t_visits()
        got = sweep(X, cap=64 * n, **kw)
        visits = lib.t_visits()
        for i, e in zip(rows, brute_force(P, dt, rows=rows, **ref), strict=True):
            assert np.array_equal(got[i], e), (label, i)
        # a 3 x 3 block of cells holding about k robots each, and the hashing's strays: a
        # few tens of candidates per neighbour, against n - 1 for a brute force
        assert visits <= 40 * n * neighbours < n * (n - 1) / 5, (label, visits)
        print(f"{precision}, {label}: {visits / n:.1f} candidates per query")
