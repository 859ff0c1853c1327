"""Shared helpers of the code-generation tests: compiling emitted C into a ctypes library, random
team states, a closed-loop double-integrator simulation in CasADi."""

from __future__ import annotations

import ctypes
import hashlib
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from petal.codegen.safety_c import cbf_c_source, grid_c_source
from petal.law.barrier import SafetySpec
from petal.law.safety_filter import filter_expression

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion", "-O2"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1"]

WRAPPER = r"""
int t_filter(const REAL *X, const REAL *V, const REAL *A, REAL *a, REAL *d)
{
    return P_cbf_filter(X, V, A, a, d);
}
"""

SWEEP = r"""
long t_sweep(const REAL *X, REAL radius, int k, REAL r2, int *counts, int *flat, long cap)
{
    P_grid g;
    int nb[P_GRID_N], i, q, m;
    REAL d[P_GRID_N];
    long total = 0;
    P_grid_build(&g, X, radius, k);
    for (i = 0; i < P_GRID_N; ++i) {
        m = radius > 0 ? P_grid_radius(&g, X, i, r2, nb) : P_grid_nearest(&g, X, i, k, nb, d);
        counts[i] = m;
        for (q = 0; q < m; ++q) {
            if (total < cap) flat[total] = nb[q];
            ++total;
        }
    }
    return total;
}
"""


def dtype_of(precision: str):
    return np.float64 if precision == "double" else np.float32


class Compiler:
    """gcc with Petal's warning flags into a session temp folder (one file per source)."""

    def __init__(self, folder):
        self.folder = folder
        self.gcc = shutil.which("gcc")

    def path(self, source: str, suffix: str):
        return self.folder / (hashlib.sha256(source.encode()).hexdigest()[:16] + suffix)

    def run(self, source: str, suffix: str, flags) -> str:
        src, out = self.path(source, ".c"), self.path(source + " ".join(flags), suffix)
        src.write_text(source)
        if not out.exists():
            done = subprocess.run([self.gcc, *flags, str(src), "-o", str(out), "-lm"],
                                  capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
        return str(out)

    def library(self, source: str, flags=CFLAGS) -> ctypes.CDLL:
        return ctypes.CDLL(self.run(source, ".so", [*flags, "-shared", "-fPIC"]))

    def object(self, source: str) -> str:
        return self.run(source, ".o", [*CFLAGS, "-c"])


@pytest.fixture(scope="session")
def compiler(tmp_path_factory):
    c = Compiler(tmp_path_factory.mktemp("safety_c"))
    if c.gcc is None:
        pytest.skip("gcc not found")
    return c


def filter_source(spec: SafetySpec, precision: str, sweep: bool = True) -> str:
    n = spec.n_robots
    return (grid_c_source("P", precision, n) + cbf_c_source("P", precision, spec, n)
            + WRAPPER.replace("REAL", precision) + (SWEEP.replace("REAL", precision)
                                                    if sweep else ""))


def pointer(v):
    return v.ctypes.data_as(ctypes.c_void_p)


def c_filter(lib, precision: str, n: int):
    """A numpy-facing wrapper of t_filter: (X, Xdot, a_nom) → (a, diag) in the build's type."""
    dt = dtype_of(precision)

    def run(X, V, A):
        X, V, A = (np.ascontiguousarray(v, dtype=dt) for v in (X, V, A))
        a, d = np.zeros(2 * n, dt), np.zeros(4, dt)
        assert lib.t_filter(pointer(X), pointer(V), pointer(A), pointer(a), pointer(d)) == 0
        return a, d
    return run


def c_sweep(lib, precision: str, n: int):
    """(X, radius, k, r2) → the list of neighbour arrays of every robot, from t_sweep."""
    dt = dtype_of(precision)
    scalar = ctypes.c_double if precision == "double" else ctypes.c_float
    lib.t_sweep.restype = ctypes.c_long
    lib.t_sweep.argtypes = [ctypes.c_void_p, scalar, ctypes.c_int, scalar, ctypes.c_void_p,
                            ctypes.c_void_p, ctypes.c_long]

    def run(X, radius=0.0, k=0, r2=0.0, cap=None):
        X = np.ascontiguousarray(X, dtype=dt)
        cap = n * n if cap is None else cap
        counts, flat = np.zeros(n, np.intc), np.zeros(cap, np.intc)
        total = lib.t_sweep(pointer(X), radius, k, r2, pointer(counts), pointer(flat), cap)
        assert total <= cap
        return np.split(flat[:total], np.cumsum(counts)[:-1])
    return run


def random_team(rng, n, box=1.5, slow_every=3, t=0):
    """Positions in a box (many pairs close), velocities (slow every few draws, so the
    deadlock rule fires), nominal accelerations."""
    X = rng.uniform(-box, box, 2 * n)
    V = rng.normal(size=2 * n) * (0.02 if t % slow_every == 0 else 1.0)
    return X, V, rng.normal(size=2 * n)


def closed_loop(spec: SafetySpec, P0, goals, dt: float, steps: int, filtered: bool = True):
    """RK4 of p̈_i = a_i with a PD nominal toward the goals, saturated at a_max, filtered at
    every RK4 stage. Returns the positions (steps+1, n, 2), velocities and diag per step."""
    n, a_max = spec.n_robots, spec.max_acceleration
    goal = ca.DM(np.asarray(goals, float).reshape(-1))
    x = ca.SX.sym("x", 4 * n)

    def field(x):
        X, V = x[:2 * n], x[2 * n:]
        parts = []
        for i in range(n):
            u = (goal[2 * i:2 * i + 2] - X[2 * i:2 * i + 2]) - 1.5 * V[2 * i:2 * i + 2]
            parts.append(u * (a_max / ca.fmax(a_max, ca.norm_2(u))))
        a_nom = ca.vertcat(*parts)
        a, diag = filter_expression(X, V, a_nom, spec) if filtered else (a_nom, ca.SX.zeros(4))
        return ca.vertcat(V, a), diag

    k1, diag = field(x)
    k2, _ = field(x + dt / 2 * k1)
    k3, _ = field(x + dt / 2 * k2)
    k4, _ = field(x + dt * k3)
    step = ca.Function("step", [x], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), diag])
    x0 = np.concatenate([np.asarray(P0, float).reshape(-1), np.zeros(2 * n)])
    xs, diags = step.mapaccum(steps)(x0)
    traj = np.vstack([x0, np.array(xs).T])
    return (traj[:, :2 * n].reshape(-1, n, 2), traj[:, 2 * n:].reshape(-1, n, 2),
            np.array(diags).T)


def run_sanitized_harness(folder, code, harness: str,
                          precision: str) -> subprocess.CompletedProcess:
    """Write the generated ``code`` and ``harness`` (PREFIX and PFX replaced by the prefix in
    lower and upper case) into ``folder``, compile them with the runtime's stepper under the
    project's warning flags and ASan/UBSan, and run the result."""
    from petal.native.compiler import WARNINGS
    from petal.native.runtime_files import runtime_dir

    code.write(folder)
    p = code.prefix
    (folder / "harness.c").write_text(harness.replace("PREFIX", p).replace("PFX", p.upper()))
    exe, rt = folder / "harness", runtime_dir()
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, *WARNINGS, "-O1", "-g", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", f"-DPETAL_REAL={precision}", f"-I{rt}",
                    f"-I{folder}", str(folder / "harness.c"), str(folder / f"{p}.c"),
                    str(folder / f"{p}_model.c"), str(rt / "petal_stepper.c"), "-lm", "-o",
                    str(exe)], check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], capture_output=True, text=True)
