"""The velocity safety filter three ways: the generated C (double: bit for bit with the CasADi
filter, close to the numpy reference; float: close to double), heap-free, no mutable statics,
clean under AddressSanitizer and UBSan."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from petal.codegen.safety_c import grid_c_source, velocity_cbf_c_source
from petal.law.barrier import SafetySpec
from petal.law.velocity_barrier import filter_velocities
from petal.law.velocity_filter import velocity_filter_function

from .conftest import CFLAGS, SANITIZE, dtype_of, pointer

N = 7
SPECS = {
    "k3": dict(neighbors=3),
    "all-walls": dict(neighbors=6, boundary=(-1.0, 1.2, -1.1, 0.9)),
    "radius-walls": dict(neighbors=0.9, distance=0.45, boundary=(-1.6, 1.6, -1.0, 1.0)),
    "no-rule": dict(neighbors=2, deadlock_resolution=False, iterations=4),
}
WRAPPER = r"""
int t_vfilter(const REAL *X, const REAL *U, REAL *u, REAL *d)
{
    return P_vcbf_filter(X, U, u, d);
}
"""
MAIN = r"""
#include <stdio.h>
int main(void)
{
    double X[2 * NN], U[2 * NN], u[2 * NN], d[4];
    int i;
    while (1) {
        for (i = 0; i < 2 * NN; ++i) if (scanf("%lf", &X[i]) != 1) return 0;
        for (i = 0; i < 2 * NN; ++i) if (scanf("%lf", &U[i]) != 1) return 1;
        if (P_vcbf_filter(X, U, u, d) != 0) return 2;
        for (i = 0; i < 2 * NN; ++i) printf("%.17g ", u[i]);
        printf("%.17g %.17g %.17g %.17g\n", d[0], d[1], d[2], d[3]);
    }
}
"""


def make_spec(name, n=N):
    return SafetySpec(radii=tuple(0.1 + 0.01 * i for i in range(n)), max_acceleration=1.0,
                      gain=3.0, **SPECS[name])


def source(spec, precision):
    n = spec.n_robots
    return (grid_c_source("P", precision, n) + velocity_cbf_c_source("P", precision, spec, n)
            + WRAPPER.replace("REAL", precision))


def states(seed, n=N, count=200):
    """Random points in a 2 m box (many pairs within D, some discs outside the walls), random
    nominal velocities; a head-on pair, coincident robots, a team at rest."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-1.2, 1.2, 2 * n), rng.normal(size=2 * n) * 0.3
    X = rng.uniform(-1, 1, 2 * n)
    X[:4] = [-0.2, 0.0, 0.2, 0.0]
    U = rng.normal(size=2 * n) * 0.1
    U[:4] = [0.2, 0.0, -0.2, 0.0]                                   # exactly head-on
    yield X, U
    X2 = X.copy()
    X2[2:4] = X2[0:2]
    yield X2, U                                                      # coincident
    yield X, np.zeros(2 * n)


def c_run(lib, precision, n):
    dt = dtype_of(precision)

    def run(X, U):
        X, U = (np.ascontiguousarray(v, dtype=dt) for v in (X, U))
        u, d = np.zeros(2 * n, dt), np.zeros(4, dt)
        assert lib.t_vfilter(pointer(X), pointer(U), pointer(u), pointer(d)) == 0
        return u, d
    return run


@pytest.fixture(scope="module", params=sorted(SPECS))
def builds(request, compiler):
    spec = make_spec(request.param)
    runs = {p: c_run(compiler.library(source(spec, p)), p, N) for p in ("double", "float")}
    return spec, velocity_filter_function(spec), runs


def test_double_c_is_bit_identical_to_casadi_and_close_to_numpy(builds):
    spec, f, runs = builds
    acted = turned = 0
    for X, U in states(30):
        u_c, d_c = runs["double"](X, U)
        u_ca, d_ca = (np.array(v).ravel() for v in f(X, U))
        assert np.array_equal(u_c, u_ca) and np.array_equal(d_c, d_ca), (X, U)
        u_np, d_np = filter_velocities(X, U, spec)
        assert np.max(np.abs(u_c - u_np) / (1 + np.abs(u_np))) <= 1e-9
        assert np.array_equal(d_c[[0, 2, 3]], d_np[[0, 2, 3]])
        acted += d_c[0] > 0
        turned += d_c[3] > 0
    assert acted > 100 and (turned > 0) == spec.deadlock_resolution


def test_float_c_is_close_to_double(builds):
    """Float: same decisions on most states; the filtered velocity within 1e-4 m/s of the
    double one on the states whose decisions (rule firing, active rows) agree."""
    spec, f, runs = builds
    close = 0
    for X, U in states(31):
        Xf, Uf = (v.astype(np.float32).astype(np.float64) for v in (X, U))
        u_d, d_d = (np.array(v).ravel() for v in f(Xf, Uf))
        u_f, d_f = runs["float"](Xf, Uf)
        assert u_f.dtype == np.float32 and np.all(np.isfinite(u_f))
        if d_f[3] == d_d[3]:
            close += np.max(np.abs(u_f - u_d)) <= 1e-4
    assert close >= 180


def test_no_heap_no_mutable_statics_and_sanitizer_clean(compiler):
    for precision in ("double", "float"):
        obj = compiler.object(source(make_spec("radius-walls"), precision))
        undefined = set(subprocess.run(["nm", "-u", obj], capture_output=True, text=True,
                                       check=True).stdout.split()) - {"U"}
        assert undefined <= {"sqrt", "fmax", "sqrtf", "fmaxf"}, undefined
        table = subprocess.run(["objdump", "-t", obj], capture_output=True, text=True,
                               check=True).stdout
        assert not [line for line in table.splitlines()
                    if re.search(r"\s(\.data|\.bss|\*COM\*)", line)
                    and not line.rstrip().endswith((".data", ".bss"))]
    spec = make_spec("all-walls")
    program = (grid_c_source("P", "double", N) + velocity_cbf_c_source("P", "double", spec, N)
               + MAIN.replace("NN", str(N)))
    exe = compiler.run(program, ".exe", ["-std=c99", "-Wall", "-Wextra", "-Werror", *SANITIZE])
    cases = list(states(32, count=40))
    text = "\n".join(" ".join(repr(float(x)) for x in np.concatenate(c)) for c in cases)
    done = subprocess.run([exe], input=text, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and not done.stderr, done.stderr
    f = velocity_filter_function(spec)
    for (X, U), line in zip(cases, done.stdout.splitlines(), strict=True):
        out = np.array([float(v) for v in line.split()])
        assert np.array_equal(out, np.concatenate([np.array(v).ravel() for v in f(X, U)]))


def test_compiles_with_the_warning_flags_and_without_a_caller(compiler):
    for precision in ("double", "float"):
        compiler.run(grid_c_source("q", precision, 3)
                     + velocity_cbf_c_source("q", precision, make_spec("k3", 3), 3),
                     ".o", [*CFLAGS, "-c"])


def test_the_generated_controller_of_a_filtered_velocity_design_equals_casadi():
    """robot.interface = "twist" with [safety]: <prefix>_control (nominal, the hand-written
    filter, the commands with their limits) equals the CasADi controller bit for bit in double
    on random states, many of them inside D or outside the arena."""
    from petal.codegen.host import build
    from petal.design import load

    design = load("robotarium-9")
    lib = build(design)
    rng = np.random.default_rng(33)
    acted = 0
    for _ in range(150):
        X, theta = rng.uniform(-1.3, 1.3, 18), rng.uniform(-np.pi, np.pi, 9)
        t = float(rng.uniform(0, 60))
        U_c = lib.control(t, X, theta)
        U_ca = np.array(design.controller(t, X, theta)).ravel()
        assert np.array_equal(U_c, U_ca)
        u_nom = np.array(design.symbolic.safety.nominal(t, X, theta)).ravel()
        _, diag = design.symbolic.safety.filter(X, u_nom)
        acted += float(diag[0]) > 0
    assert acted > 100


def test_the_compiled_commands_keep_every_row_after_the_limits():
    """Filter first, then limit: at safe states (pairs ≥ D apart, discs inside the arena) the
    point velocities u = M(θ)(v, ω) of the compiled controller's limited commands meet every
    pair and wall row of the filter, although the limits scaled many of them down."""
    from petal.codegen.host import build
    from petal.design import load
    from petal.law.filtered_law import barrier_spec_of
    from petal.law.velocity_barrier import pair_rows, wall_rows

    design = load("robotarium-9")
    lib, spec, d = build(design), barrier_spec_of(design), 0.05
    rng = np.random.default_rng(34)
    worst, limited = 0.0, 0
    for _ in range(60):
        P = []
        while len(P) < 9:
            p = rng.uniform([-1.45, -0.85], [1.45, 0.85])
            if all(np.linalg.norm(p - q) > 0.25 for q in P):
                P.append(p)
        X, theta = np.array(P).ravel(), rng.uniform(-np.pi, np.pi, 9)
        U = lib.control(float(rng.uniform(0, 60)), X, theta).reshape(9, 2)
        wheel = (np.abs(U[:, 0]) + 0.0525 * np.abs(U[:, 1])) / 0.016
        limited += int(np.sum((np.abs(U[:, 0]) >= 0.2 * (1 - 1e-5)) | (wheel >= 12.5 * (1 - 1e-5))
                              | (np.abs(U[:, 1]) >= 3.6 * (1 - 1e-5))))
        for i in range(9):
            c, s = np.cos(theta[i]), np.sin(theta[i])
            u = np.array([c * U[i, 0] - d * s * U[i, 1], s * U[i, 0] + d * c * U[i, 1]])
            G, b = pair_rows(X, i, [j for j in range(9) if j != i], spec)
            W, bw = wall_rows(X, i, spec)
            worst = max(worst, float(np.max(np.concatenate([b - G @ u, bw - W @ u]))))
    assert limited > 20 and worst <= 1e-9
