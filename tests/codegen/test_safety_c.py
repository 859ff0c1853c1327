"""petal.codegen.safety_c: the generated C filter, compiled with Petal's warning flags, against the
CasADi filter (double: bit for bit; float: a first-order rounding bound) and the numpy reference;
heap-free, no mutable statics, clean under AddressSanitizer and UBSan."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from petal.codegen.safety_c import cbf_c_source, grid_c_source
from petal.errors import DesignError
from petal.law.barrier import (
    ROOT_FLOOR_DISTANCE,
    SafetySpec,
    filter_accelerations,
    select_neighbors,
)
from petal.law.safety_filter import filter_function

from .conftest import SANITIZE, c_filter, filter_source, random_team

N = 6
SPECS = {
    "k3": dict(neighbors=3),
    "k1": dict(neighbors=1),
    "radius": dict(neighbors=1.1),
    "all": dict(neighbors=9, distance=0.5, iterations=5, deadlock_resolution=False),
    "walls": dict(neighbors=3, boundary=(-1.2, 1.4, -1.0, 1.3)),
    "walls-radius": dict(neighbors=1.1, distance=0.5, boundary=(-1.6, 1.6, -1.0, 1.0)),
    "sampled": dict(neighbors=3, period=0.5),   # α(h) = min(γ e³, κ e / T) takes both branches
}
U_FLOAT = 2.0**-24


def make_spec(name, n=N):
    radii = tuple(0.1 + 0.03 * i for i in range(n))
    return SafetySpec(radii=radii, max_acceleration=1.3, gain=0.7, **SPECS[name])


def states(seed, n=N, count=150):
    """Random team states, plus edge cases: coincident robots, a line, far coordinates."""
    rng = np.random.default_rng(seed)
    for t in range(count):
        yield random_team(rng, n, t=t)
    X, V, A = random_team(rng, n, t=1)
    X[2:4] = X[0:2]                                    # two robots at one point
    yield X, V, A
    line = np.zeros(2 * n)
    line[0::2] = rng.uniform(-1, 1, n)
    yield line, V, A                                   # all on the x axis
    yield X + 1e6, V, A                                # far from the origin


@pytest.fixture(scope="module", params=sorted(SPECS))
def builds(request, compiler):
    spec = make_spec(request.param)
    libs = {p: c_filter(compiler.library(filter_source(spec, p)), p, N)
            for p in ("double", "float")}
    return spec, filter_function(spec), libs


def test_double_c_is_bit_identical_to_casadi_and_close_to_numpy(builds):
    spec, f, libs = builds
    acted = 0
    worst_numpy = 0.0
    for X, V, A in states(20):
        a_c, d_c = libs["double"](X, V, A)
        a_ca, d_ca = (np.array(v).ravel() for v in f(X, V, A))
        assert np.array_equal(a_c, a_ca) and np.array_equal(d_c, d_ca), (X, V, A)
        a_np, d_np = filter_accelerations(X, V, A, spec)
        err = np.max(np.abs(a_c - a_np) / (1 + np.abs(a_np)))
        assert err <= 1e-9 and np.array_equal(d_c[[0, 2, 3]], d_np[[0, 2, 3]])
        worst_numpy = max(worst_numpy, err)
        acted += d_c[0] > 0
    assert acted > 50
    print(f"\n{spec.neighbors!r}: C double == CasADi bit for bit; vs numpy ≤ {worst_numpy:.2e}")


def float_error_bound(X, V, A, a, spec):
    """First-order rounding estimate of |a_float − a_double| per robot (max over x, y).

    With u = 2⁻²⁴ and exact float inputs, each C operation adds a relative error ≤ u; to first
    order, for robot i's row k (Δp, Δv, r, n̂, v_n, s, h as in petal.law.barrier):
    δv_n ≲ 4u‖Δv‖₁; δw ≲ 2u(r + D) for w = r − D (D is rounded too); δs ≲ 2a δw / s_d + u s;
    T1 = (‖Δv‖² − v_n²)/r: δT1 ≲ (4u(‖Δv‖² + v_n²) + 2|v_n| δv_n)/r + 4u|T1|;
    T2 = 2a v_n/s_d: δT2 ≲ |T2|(δs/s_d + 4u) + 2a δv_n/s_d;
    T3 = γh³: δT3 ≲ 3γh²(δs + δv_n + 2u(s + |v_n|)) + 4u|T3|;  δb_k ≲ (δT1 + δT2 + δT3)/2 + 2u|c|.
    Each Hildreth step moves a by a unit row times a step that is 1-Lipschitz in b_k and a, so
    over sweeps·m steps the data errors add at most that often, plus each step's own rounding:
    δa_i ≲ (1 + sweeps·m) (Σ_k δb_k + 8u S_i), S_i = ‖a_nom,i‖₁ + ‖a_i‖₁ + Σ_k |b_k|.
    A wall row (w = ±(p − lim), v_n = ±ṗ exact, s = √(2a w)): δw ≲ 2u(|p| + |lim|),
    δs ≲ a δw / s_d + u s, T2 = a v_n / s_d and T3 as above, δb ≲ δT2 + δT3 + 2u|b|.
    """
    P, W = X.reshape(-1, 2), V.reshape(-1, 2)
    am, u = spec.max_acceleration, U_FLOAT
    s_floor = np.sqrt(4 * am * ROOT_FLOOR_DISTANCE)
    out = np.zeros(len(P))
    for i, nb in enumerate(select_neighbors(X, spec)):
        db = 0.0
        scale = np.abs(A[2 * i:2 * i + 2]).sum() + np.abs(a[2 * i:2 * i + 2]).sum()
        for j in nb:
            dp, dv = P[i] - P[j], W[i] - W[j]
            r, D = max(np.hypot(*dp), 1e-6), spec.pair_distance(i, j)
            vn, w = dp @ dv / r, r - D
            s = np.sqrt(4 * am * max(w, 0.0))
            sd = max(s, s_floor)
            dvn = 4 * u * np.abs(dv).sum()
            ds = (2 * am * 2 * u * (r + D) / sd if w > 0 else 0.0) + u * s
            T1, T2, h = (dv @ dv - vn * vn) / r, 2 * am * vn / sd, s + vn
            T3 = spec.gain * h**3
            dT1 = (4 * u * (dv @ dv + vn * vn) + 2 * abs(vn) * dvn) / r + 4 * u * abs(T1)
            dT2 = abs(T2) * (ds / sd + 4 * u) + 2 * am * dvn / sd
            dT3 = 3 * spec.gain * h * h * (ds + dvn + 2 * u * (s + abs(vn))) + 4 * u * abs(T3)
            c = T1 + T2 + T3
            db += 0.5 * (dT1 + dT2 + dT3) + 2 * u * abs(c)
            scale += abs(0.5 * c)
        rows = len(nb)
        if spec.boundary is not None:                # the four wall rows (one robot's braking)
            rows += 4
            lo_x, hi_x, lo_y, hi_y = spec.wall_limits(i)
            s_wall = np.sqrt(2 * am * ROOT_FLOOR_DISTANCE)
            for pos, lim, vn in ((P[i, 0], lo_x, W[i, 0]), (P[i, 0], hi_x, -W[i, 0]),
                                 (P[i, 1], lo_y, W[i, 1]), (P[i, 1], hi_y, -W[i, 1])):
                w = pos - lim if lim in (lo_x, lo_y) else lim - pos
                dw = 2 * u * (abs(pos) + abs(lim))
                s = np.sqrt(2 * am * max(w, 0.0))
                sd = max(s, s_wall)
                ds = (am * dw / sd if w > 0 else 0.0) + u * s
                h = s + vn
                T2, T3 = am * vn / sd, spec.gain * h**3
                dT2 = abs(T2) * (ds / sd + 3 * u)
                dT3 = 3 * spec.gain * h * h * (ds + 2 * u * (s + abs(vn))) + 4 * u * abs(T3)
                db += dT2 + dT3 + 2 * u * abs(T2 + T3)
                scale += abs(T2 + T3)
        sweeps = spec.iterations if rows > 1 else 1
        out[i] = (1 + sweeps * rows) * (db + 8 * u * scale)
    return out


def test_float_c_is_within_the_rounding_bound_of_casadi(builds):
    spec, f, libs = builds
    worst_ratio, worst_rel = 0.0, 0.0
    for X, V, A in states(21):
        Xf, Vf, Af = (v.astype(np.float32).astype(np.float64) for v in (X, V, A))
        a_d, d_d = (np.array(v).ravel() for v in f(Xf, Vf, Af))
        a_f, d_f = libs["float"](Xf, Vf, Af)
        assert a_f.dtype == np.float32 and d_f[3] == d_d[3]       # same deadlock decisions
        err = np.abs(a_f - a_d).reshape(-1, 2).max(axis=1)
        bound = float_error_bound(Xf, Vf, Af, a_d, spec)
        assert np.all(err <= bound), (err, bound)
        worst_ratio = max(worst_ratio, float(np.max(err / bound)))
        worst_rel = max(worst_rel, float(np.max(np.abs(a_f - a_d) / (1 + np.abs(a_d)))))
    print(f"\n{spec.neighbors!r}: float C vs CasADi: error/bound ≤ {worst_ratio:.3f}, "
          f"relative error ≤ {worst_rel:.2e}")


def test_larger_team_through_the_grid_matches_numpy(compiler):
    n = 80
    for neighbors in (4, 0.9):
        spec = SafetySpec(radii=(0.15,) * n, max_acceleration=1.0, gain=1.0, neighbors=neighbors)
        run = c_filter(compiler.library(filter_source(spec, "double")), "double", n)
        rng = np.random.default_rng(22)
        for t in range(5):
            X, V, A = random_team(rng, n, box=4.0, t=t)
            a_c, d_c = run(X, V, A)
            a_np, d_np = filter_accelerations(X, V, A, spec)
            assert np.max(np.abs(a_c - a_np) / (1 + np.abs(a_np))) <= 1e-9
            assert np.array_equal(d_c[[0, 2, 3]], d_np[[0, 2, 3]]) and d_c[0] > 0


BRUTE_NEAREST = r"""
/* The k nearest robots j != i by (squared distance, index) by brute force, ascending index:
 * pick after pick, the smallest (d2, j) above the previous pick. */
static int t_brute_nearest(const REAL X[], int i, int k, int out[])
{
    int m, j, q, t, last = -1;
    REAL lastd = (REAL)0, d2;
    for (m = 0; m < k && m < P_GRID_N - 1; ++m) {
        int best = -1;
        REAL bestd = (REAL)0;
        for (j = 0; j < P_GRID_N; ++j) {
            REAL ex = X[2 * j] - X[2 * i], ey = X[2 * j + 1] - X[2 * i + 1];
            d2 = ex * ex + ey * ey;
            if (j == i || (last >= 0 && (d2 < lastd || (d2 == lastd && j <= last)))) continue;
            if (best < 0 || d2 < bestd || (d2 == bestd && j < best)) {
                best = j;
                bestd = d2;
            }
        }
        out[m] = last = best;
        lastd = bestd;
    }
    for (j = 1; j < m; ++j) {
        t = out[j];
        for (q = j; q > 0 && out[q - 1] > t; --q) out[q] = out[q - 1];
        out[q] = t;
    }
    return m;
}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("extra", [{}, {"period": 0.05}, {"boundary": (-9.0, 9.0, -9.0, 9.0)}],
                         ids=["plain", "sampled", "walls"])
def test_filter_through_the_grid_is_bit_identical_to_brute_force_neighbours(compiler, precision,
                                                                            extra):
    """The grid's k-nearest query is only a faster way to the same neighbour lists: the filter
    with it and the filter with a brute-force selection give the same bytes (n = 400, k = 8)."""
    n = 400
    radii = tuple(0.1 + 0.05 * (i % 3) for i in range(n))
    spec = SafetySpec(radii=radii, max_acceleration=1.0, gain=1.0, neighbors=8, **extra)
    source = filter_source(spec, precision, sweep=False)
    query = "P_grid_nearest(&grid, X, i, 8, nb, near)"
    assert source.count(query) == 1
    brute = source.replace(query, "t_brute_nearest(X, i, 8, nb); (void)near")
    brute = brute.replace("/* ---- P: CBF safety filter",
                          BRUTE_NEAREST.replace("REAL", precision) + "/* ---- P: CBF safety filter")
    grid_run, brute_run = (c_filter(compiler.library(src), precision, n) for src in (source, brute))
    rng = np.random.default_rng(29)
    for t in range(12):
        X, V, A = random_team(rng, n, box=8.0, t=t)
        if t % 4 == 3:
            X[2:40] = X[0:38].copy()                     # coincident robots: ties by index
        if t % 4 == 2:
            X = np.round(X)                              # a lattice: many equal distances
        a_g, d_g = grid_run(X, V, A)
        a_b, d_b = brute_run(X, V, A)
        assert a_g.tobytes() == a_b.tobytes() and d_g.tobytes() == d_b.tobytes(), t
        assert d_g[0] > 0


def strip_comments(source: str) -> str:
    return re.sub(r"/\*.*?\*/", "", source, flags=re.S)


def test_float_source_has_only_float_constants_and_calls():
    spec = SafetySpec(radii=(0.2, 0.3, 0.25), max_acceleration=1, gain=2, neighbors=1.5)
    code = strip_comments(grid_c_source("p", "float", 3) + cbf_c_source("p", "float", spec, 3))
    literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?f?|\d+e[+-]?\d+f?)(?![\w.])", code)
    assert literals and all(x.endswith("f") for x in literals), literals
    assert "double" not in code
    assert not re.search(r"\b(sqrt|fmax|fabs|floor)\s*\(", code)
    assert "sqrtf(" in code and "fmaxf(" in code


def test_sources_without_callers_compile_cleanly(compiler):
    """The grid alone (the potential may use only its radius query) raises no unused-function
    error under -Wall -Werror, in both precisions."""
    for precision in ("double", "float"):
        compiler.object(grid_c_source("q", precision, 5)
                        + cbf_c_source("q", precision, make_spec("k3", 5), 5))
        compiler.object(grid_c_source("q", precision, 5))


@pytest.mark.parametrize("n", [1, 2])
def test_tiny_teams(compiler, n):
    spec = SafetySpec(radii=(0.2,) * n, max_acceleration=1, gain=1, neighbors=1)
    run = c_filter(compiler.library(filter_source(spec, "double")), "double", n)
    X, V = np.arange(2.0 * n) * 0.1, -np.arange(2.0 * n)
    A = np.linspace(-1, 1, 2 * n)
    a_c, d_c = run(X, V, A)
    a_ca, d_ca = (np.array(v).ravel() for v in filter_function(spec)(X, V, A))
    assert np.array_equal(a_c, a_ca) and np.array_equal(d_c, d_ca)
    assert (d_c[0] == 0 and a_c.tobytes() == A.tobytes()) if n == 1 else d_c[0] > 0


def test_no_heap_and_no_mutable_statics(compiler):
    for precision in ("double", "float"):
        for name in ("k3", "radius"):
            obj = compiler.object(filter_source(make_spec(name), precision))
            undefined = set(subprocess.run(["nm", "-u", obj], capture_output=True, text=True,
                                           check=True).stdout.split()) - {"U"}
            assert undefined <= {"sqrt", "fmax", "fmin", "sqrtf", "fmaxf", "fminf"}, undefined
            table = subprocess.run(["objdump", "-t", obj], capture_output=True, text=True,
                                   check=True).stdout
            writable = [line for line in table.splitlines()
                        if re.search(r"\s(\.data|\.bss|\*COM\*)", line)
                        and not line.rstrip().endswith((".data", ".bss"))]
            assert not writable, writable


MAIN = r"""
#include <stdio.h>
int main(void)
{
    double X[2 * P_GRID_N], V[2 * P_GRID_N], A[2 * P_GRID_N], a[2 * P_GRID_N], d[4];
    int counts[P_GRID_N], flat[P_GRID_N * P_GRID_N], i;
    long t, q;
    for (;;) {
        for (i = 0; i < 2 * P_GRID_N; ++i) if (scanf("%lf", &X[i]) != 1) return 0;
        for (i = 0; i < 2 * P_GRID_N; ++i) if (scanf("%lf", &V[i]) != 1) return 1;
        for (i = 0; i < 2 * P_GRID_N; ++i) if (scanf("%lf", &A[i]) != 1) return 1;
        t_filter(X, V, A, a, d);
        for (i = 0; i < 2 * P_GRID_N; ++i) printf("%.17g ", a[i]);
        for (i = 0; i < 4; ++i) printf("%.17g ", d[i]);
        t = t_sweep(X, 0.0, 2, 0.0, counts, flat, P_GRID_N * P_GRID_N);
        for (q = 0; q < t; ++q) printf("%d ", flat[q]);
        printf("| ");
        t = t_sweep(X, 0.7, 0, 0.7 * 0.7, counts, flat, P_GRID_N * P_GRID_N);
        for (q = 0; q < t; ++q) printf("%d ", flat[q]);
        printf("\n");
    }
}
"""


def test_runs_clean_under_address_and_undefined_behaviour_sanitizers(compiler):
    spec = make_spec("k3")
    run = c_filter(compiler.library(filter_source(spec, "double")), "double", N)
    source = filter_source(spec, "double") + MAIN
    exe = compiler.run(source, ".exe", ["-std=c99", "-Wall", "-Wextra", "-Werror", *SANITIZE])
    cases = list(states(23, count=30))
    text = "\n".join(" ".join(repr(float(x)) for x in np.concatenate(c)) for c in cases)
    done = subprocess.run([exe], input=text, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and not done.stderr, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == len(cases)
    k2 = SafetySpec(radii=spec.radii, max_acceleration=1, gain=1, neighbors=2)
    within = SafetySpec(radii=spec.radii, max_acceleration=1, gain=1, neighbors=0.7)
    for (X, V, A), line in zip(cases, lines, strict=True):
        values, radius_part = line.split("|")
        values = values.split()
        out = np.array([float(x) for x in values[:2 * N + 4]])
        assert np.array_equal(out, np.concatenate(run(X, V, A)))
        expected = np.concatenate(select_neighbors(X, k2))
        assert np.array_equal(np.array(values[2 * N + 4:], dtype=int), expected)
        expected = np.concatenate(select_neighbors(X, within))
        assert np.array_equal(np.array(radius_part.split(), dtype=int), expected)


def test_refuses_bad_arguments():
    spec = make_spec("k3")
    for prefix in ("1abc", "a b", "x;y", ""):
        with pytest.raises(DesignError, match="prefix"):
            grid_c_source(prefix, "double", N)
    with pytest.raises(DesignError, match="precision"):
        cbf_c_source("p", "half", spec, N)
    with pytest.raises(DesignError, match="radii"):
        cbf_c_source("p", "double", spec, N + 1)
