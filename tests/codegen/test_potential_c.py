"""petal.codegen.potential_c: the generated C pair loop over the grid's radius-r_c neighbours gives
the all-pairs repulsion f and its rate ḟ (CasADi's ``repulsion`` and ``jtimes``, and an
independent numpy evaluation) to rounding, on random clouds and on the awkward ones: pairs just
inside, at and just outside r_c, coincident robots, whole clusters in one cell."""

from __future__ import annotations

import ctypes
import subprocess

import casadi as ca
import numpy as np
import pytest

from petal.codegen.potential_c import potential_c_source
from petal.codegen.safety_c import grid_c_source
from petal.model.potential import PotentialSpec, repulsion, repulsion_numpy

from .conftest import CFLAGS, SANITIZE, dtype_of, pointer

N = 40
CUTOFF = 2.5
SPECS = {"exact": PotentialSpec(b=4.0, c=2.0, cutoff=CUTOFF, levels=()),
         "robust": PotentialSpec(b=3.0, c=5.0, cutoff=CUTOFF, levels=(), mode="robust")}

WRAPPER = r"""
void t_potential(const REAL *X, const REAL *V, REAL *f, REAL *fdot)
{
#if P_POTENTIAL_RATE
    P_potential_eval(X, V, f, fdot);
#else
    (void)V;
    (void)fdot;
    P_potential_eval(X, f);
#endif
}
"""

MAIN = r"""
#include <stdio.h>
int main(void)
{
    double X[2 * P_GRID_N], V[2 * P_GRID_N], f[2 * P_GRID_N], fdot[2 * P_GRID_N];
    int i;
    for (;;) {
        for (i = 0; i < 2 * P_GRID_N; ++i) if (scanf("%lf", &X[i]) != 1) return 0;
        for (i = 0; i < 2 * P_GRID_N; ++i) if (scanf("%lf", &V[i]) != 1) return 1;
        t_potential(X, V, f, fdot);
        for (i = 0; i < 2 * P_GRID_N; ++i) printf("%.17g %.17g ", f[i], fdot[i]);
        printf("\n");
    }
}
"""


def source(spec: PotentialSpec, precision: str) -> str:
    return (grid_c_source("P", precision, N) + potential_c_source("P", precision, spec, N)
            + WRAPPER.replace("REAL", precision))



def c_potential(lib, precision: str):
    dt = dtype_of(precision)

    def run(X, V):
        X, V = (np.ascontiguousarray(v, dtype=dt) for v in (X, V))
        f, fdot = np.zeros(2 * N, dt), np.zeros(2 * N, dt)
        lib.t_potential(pointer(X), pointer(V), pointer(f), pointer(fdot))
        return f.astype(float), fdot.astype(float)
    return run


def casadi_reference(spec: PotentialSpec) -> ca.Function:
    X, V = ca.SX.sym("X", 2 * N), ca.SX.sym("V", 2 * N)
    f = repulsion(X, spec)
    return ca.Function("ref", [X, V], [f, ca.jtimes(f, X, V)])


def numpy_terms(P, W, spec: PotentialSpec):
    """Σ_j f_ij and Σ_j ḟ_ij with ḟ_ij = 2 g'(r²)(dᵀḋ) d + g(r²) ḋ, and their Σ_j |·| (the
    scale rounding errors are measured against)."""
    d, dv = P[:, None, :] - P[None, :, :], W[:, None, :] - W[None, :, :]
    r2 = np.sum(d * d, axis=-1)
    q = np.maximum(0.0, 1 - r2 / spec.cutoff**2)
    e = spec.b * np.exp(-r2 / spec.c)
    g, gp = e * q**3, -e * q * q * (q / spec.c + 3 / spec.cutoff**2)
    off = 1 - np.eye(len(P))
    f_ij = (g * off)[..., None] * d
    fd_ij = (off * 2 * gp * np.sum(d * dv, axis=-1))[..., None] * d + (g * off)[..., None] * dv
    return (f_ij.sum(1).ravel(), fd_ij.sum(1).ravel(), np.abs(f_ij).sum(1).ravel(),
            np.abs(fd_ij).sum(1).ravel())


def clouds(rng):
    """(name, positions (N, 2)): random, boundary pairs, coincident robots, one cell, a line."""
    yield "uniform", rng.uniform(-6, 6, (N, 2))
    yield "dense", rng.uniform(-1.5, 1.5, (N, 2))
    edge = rng.uniform(-40, 40, (N, 2))     # far apart, then pairs placed around r_c
    for k, rel in enumerate((0.0, 1e-15, -1e-15, 1e-9, -1e-9, 1e-3, -1e-3, 2e-16, -2e-16)):
        angle = rng.uniform(0, 2 * np.pi) if k else 0.0     # k = 0: exactly r_c along x
        edge[2 * k + 1] = edge[2 * k] + CUTOFF * (1 + rel) * np.array([np.cos(angle),
                                                                    np.sin(angle)])
    yield "boundary", edge
    same = rng.uniform(-5, 5, (N, 2))
    same[1:6] = same[0]                       # six robots at one point (d = 0)
    same[6:20] = same[0] + rng.uniform(-0.01, 0.01, (14, 2))
    yield "coincident", same
    yield "one-cell", rng.uniform(0, 0.2, (N, 2))
    line = np.zeros((N, 2))
    line[:, 0] = np.linspace(0, CUTOFF * N / 3, N)          # spacing r_c/3 along x
    yield "line", line
    yield "far-offset", rng.uniform(-4, 4, (N, 2)) + [1e6, -1e6]


@pytest.mark.parametrize("mode", sorted(SPECS))
@pytest.mark.parametrize("precision", ["double", "float"])
def test_pair_loop_equals_all_pairs(compiler, mode, precision):
    spec = SPECS[mode]
    run = c_potential(compiler.library(source(spec, precision)), precision)
    ref = casadi_reference(spec)
    rng = np.random.default_rng(17)
    dt = dtype_of(precision)
    rtol = 1e-13 if precision == "double" else 1e-5
    for name, P in clouds(rng):
        P = P.astype(dt).astype(float)           # both sides see the build's inputs
        W = rng.normal(size=(N, 2)).astype(dt).astype(float)
        f, fdot = run(P.ravel(), W.ravel())
        f_ca, fdot_ca = (np.array(v).ravel() for v in ref(P.ravel(), W.ravel()))
        f_np, fdot_np, f_scale, fdot_scale = numpy_terms(P, W, spec)
        assert np.abs(f_np - f_ca).max() <= 1e-13 * max(f_scale.max(), 1e-300), name
        assert np.abs(fdot_np - fdot_ca).max() <= 1e-13 * max(fdot_scale.max(), 1e-300), name
        assert np.allclose(f_ca, repulsion_numpy(P, spec).ravel(), rtol=0,
                           atol=1e-13 * max(f_scale.max(), 1e-300)), name
        if precision == "double":    # the same operations in the same order as CasADi
            assert np.array_equal(f + 0.0, f_ca + 0.0), name
        assert np.abs(f - f_ca).max() <= rtol * max(f_scale.max(), 1e-30), name
        if mode == "exact":
            assert np.abs(fdot - fdot_ca).max() <= rtol * max(fdot_scale.max(), 1e-30), name
        else:
            assert not fdot.any()


def test_pairs_beyond_the_cutoff_are_skipped_and_zero(compiler):
    """Two robots at exactly r_c and two at r_c (1 − 1e-9): the first pair contributes
    nothing (q = 0 in CasADi, not a neighbour in C), the second a tiny but equal force."""
    spec = SPECS["exact"]
    run = c_potential(compiler.library(source(spec, "double")), "double")
    P = np.arange(2 * N, dtype=float).reshape(N, 2) * 100.0
    P[1] = P[0] + [CUTOFF, 0.0]
    P[2] = [-50.0, -50.0]
    P[3] = P[2] + [0.0, CUTOFF * (1 - 1e-9)]
    f, _ = run(P.ravel(), np.ones(2 * N))
    assert not f[:4].any() and f[4:8].any()
    f_ca, _ = casadi_reference(spec)(P.ravel(), np.ones(2 * N))
    assert np.array_equal(f + 0.0, np.array(f_ca).ravel() + 0.0)


def test_warning_free_and_sanitizer_clean(compiler):
    spec = SPECS["exact"]
    for precision in ("double", "float"):     # -Werror -pedantic -Wdouble-promotion
        compiler.run(source(spec, precision), ".o", [*CFLAGS, "-c"])
    run = c_potential(compiler.library(source(spec, "double")), "double")
    exe = compiler.run(source(spec, "double") + MAIN, ".exe",
                       ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *SANITIZE])
    rng = np.random.default_rng(5)
    cases = [(P.ravel(), rng.normal(size=2 * N)) for _, P in clouds(rng)]
    text = "\n".join(" ".join(repr(float(x)) for x in np.concatenate(c)) for c in cases)
    done = subprocess.run([exe], input=text, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and not done.stderr, done.stderr
    for (X, V), line in zip(cases, done.stdout.splitlines(), strict=True):
        out = np.array([float(x) for x in line.split()])
        f, fdot = run(X, V)
        assert np.array_equal(out[0::2], f) and np.array_equal(out[1::2], fdot)


def test_needs_a_cutoff():
    with pytest.raises(ValueError, match="cutoff"):
        potential_c_source("P", "double", PotentialSpec(b=1.0, c=1.0, cutoff=None, levels=()), N)


def test_library_symbols_are_static(compiler):
    """Only the wrapper is exported: the pair loop is a static helper of the controller file."""
    lib = compiler.library(source(SPECS["exact"], "double"))
    assert hasattr(lib, "t_potential")
    with pytest.raises(AttributeError):
        ctypes.CDLL.__getattr__(lib, "P_potential_eval")
