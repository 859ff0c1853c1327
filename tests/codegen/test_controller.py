"""Generated C against the CasADi functions it came from; strictness, sanitizers, symbols."""

import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import petal
from petal._escape import default_c_prefix as default_prefix
from petal.codegen import CodegenOptions, generate
from petal.codegen.host import build
from petal.native.compiler import WARNINGS
from petal.native.runtime_files import runtime_dir
from petal.simulation import simulate

from ..conftest import make_design, random_state
from .conftest import run_sanitized_harness

ROOT = Path(__file__).resolve().parents[2]
CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


def _states(design, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(0, 20), *random_state(design.n_robots, rng))


def test_calls_first_give_casadis_bits(paper):
    """The law's sin/cos of the inputs run first (CPrinter.early_calls), each distinct one
    once, and the guard's taps sit inside the body: the double C still gives the bits of
    CasADi's own evaluation (the same operations on the same operands), state by state."""
    text = generate(paper).files["sarkar_kar_3x3.c"]
    eval_body = text.split("static int sarkar_kar_3x3_control_eval(")[1].split("\n}\n")[0]
    calls = [line for line in eval_body.splitlines() if "sin(" in line or "cos(" in line]
    assert len(calls) == 20 == len(set(c.split(" = ")[1] for c in calls))   # 9 θ and 0.1 t
    assert all(c.startswith("  early[") for c in calls)
    lib = build(paper)
    for t, *state in _states(paper, 300, 11):
        assert np.array_equal(lib.control(t, *state),
                              np.array(paper.controller(t, *state)).ravel())


@pytest.mark.parametrize("preset", ["sarkar-kar-3x3",
                                    pytest.param("petal-flower", marks=pytest.mark.slow),
                                    "sarkar-kar-3x3-avoid", "crossing-groups"])
def test_double_matches_casadi(preset):
    design = petal.load(preset)
    lib = build(design)
    worst = 0.0
    for t, *state in _states(design, 1000, 1):
        ref = np.array(design.controller(t, *state)).ravel()
        worst = max(worst, np.abs(lib.control(t, *state) - ref).max() / np.abs(ref).max())
    assert worst <= 1e-12


@pytest.mark.parametrize("cutoff, mode, safety", [(None, "exact", False), (2.5, "exact", False),
                                                  (2.5, "robust", False), (2.5, "exact", True)])
def test_double_matches_casadi_with_potential_active(cutoff, mode, safety):
    """Robots packed within a few metres, so that every pair's repulsion (and, with a cut-off,
    both sides of r_c) is exercised: the C double build equals design.controller (all pairs in
    CasADi) to 1e-12; with a cut-off the C takes f, ḟ from its grid pair loop, also before the
    CBF filter."""
    potential = {"b": 4.0, "c": 2.0, "mode": mode} | ({} if cutoff is None
                                                      else {"cutoff": cutoff})
    design = make_design([2, 3, 4], potential=potential,
                         **({"safety": {"method": "cbf"}} if safety else {}))
    assert ("_potential_eval(" in generate(design).files[f"{default_prefix(design.name)}.c"]) \
        == (cutoff is not None)
    lib = build(design)
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(300):
        X, Xdot, theta, thetadot = random_state(design.n_robots, rng, scale=1.5)
        ref = np.array(design.controller(1.0, X, Xdot, theta, thetadot)).ravel()
        got = lib.control(1.0, X, Xdot, theta, thetadot)
        worst = max(worst, np.abs(got - ref).max() / np.abs(ref).max())
    assert worst <= 1e-12


def test_float_error_is_bounded(paper):
    """Float build vs double reference, norm-wise: ‖U_f − U_d‖∞ ≤ 1e-4 ‖U_d‖∞.

    Why 1e-4: inputs are rounded to float (relative 6e-8); positions of ~30 m enter s_k with
    weights up to λ and the 1/√2 CBT factors, so s is known to ~1e-5 m/s absolute; the control
    has ~50 operations in series with cancellations of terms ~10× larger than U (−λė against
    −P Ż − R), i.e. ~3e-6 relative; 1e-4 leaves a 30× margin. States whose |s_k,i| is within
    1e-3 of the switching surface are excluded: there sgn may flip in float, a jump of 2δ/ε
    by design, not an error.
    """
    lib = build(paper, precision="float")
    errors = []
    surfaces = paper.symbolic.surfaces
    for t, *state in _states(paper, 1000, 2):
        s = np.array(surfaces(t, state[0], state[1])[2]).ravel()
        if np.abs(s).min() < 1e-3:
            continue
        ref = np.array(paper.controller(t, *state)).ravel()
        errors.append(np.abs(lib.control(t, *state) - ref).max() / np.abs(ref).max())
    assert len(errors) > 900
    assert max(errors) <= 1e-4
    assert max(errors) > 1e-9            # it really is a float build


def test_closed_loop_c_matches_python(paper):
    a = simulate(paper, t_final=1.0)
    b = simulate(paper, t_final=1.0, backend="c")
    assert np.abs(a.x_final - b.x_final).max() <= 1e-9
    assert np.abs(a.s - b.s).max() <= 1e-9


def test_nonfinite_inputs_leave_U_untouched(paper):
    lib = build(paper)
    t, X, Xd, th, thd = next(_states(paper, 1, 3))
    sentinel = np.full(18, 7.0)
    for bad in (np.nan, np.inf, -np.inf):
        for which in range(5):
            args = [t, X.copy(), Xd.copy(), th.copy(), thd.copy()]
            if which == 0:
                args[0] = bad
            else:
                args[which][which % len(args[which])] = bad
            rc, U = lib.control_raw(*args, U=sentinel)
            assert rc == 1 and np.array_equal(U, sentinel)


def test_reentrant_threads(paper):
    """Two threads calling one library give the single-thread answers; a thread that raises
    (or computes nothing) fails the test, it is not skipped over."""
    lib = build(paper)
    states = list(_states(paper, 200, 4))
    expected = [lib.control(*s) for s in states]
    results: list[dict[int, np.ndarray]] = [{}, {}]
    errors: list[BaseException] = []

    def worker(k):
        try:
            for _ in range(20):
                for i in range(k, len(states), 2):
                    results[k][i] = lib.control(*states[i])
        except BaseException as exc:   # reported below: a crashed thread fails the test
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, f"a thread raised: {errors[0]!r}"
    for k in range(2):
        assert sorted(results[k]) == list(range(k, len(states), 2))
        for i, u in results[k].items():
            assert np.array_equal(u, expected[i])


def test_deterministic_and_fresh(paper):
    a = generate(paper, CodegenOptions(precision="float")).files
    b = generate(petal.load("sarkar-kar-3x3"), CodegenOptions(precision="float")).files
    assert a == b
    banner = a["sarkar_kar_3x3.c"].splitlines()[0]
    assert petal.__version__ in banner and paper.fingerprint()[:16] in banner
    assert "20" + "26" not in banner
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "regenerate.py"), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, ("generated/ is stale; refresh it with "
                                  "`python scripts/regenerate.py` and commit:\n" + proc.stdout)


def test_prefix():
    assert default_prefix("sarkar-kar-3x3") == "sarkar_kar_3x3"
    assert default_prefix("3x3") == "d_3x3"   # no leading underscore (reserved in C)


def _compile_objects(tmp_path, design, precision):
    code = generate(design, CodegenOptions(precision=precision))
    code.write(tmp_path)
    objs = []
    for src in (f"{code.prefix}.c", f"{code.prefix}_model.c"):
        obj = tmp_path / (src + ".o")
        subprocess.run([CC, *WARNINGS, "-O2", f"-DPETAL_REAL={precision}",
                        f"-I{runtime_dir()}", f"-I{tmp_path}", "-c", str(tmp_path / src), "-o",
                        str(obj)], check=True, capture_output=True, text=True)
        objs.append(obj)
    return code, objs


def _symbols(obj):
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    return [line.split() for line in out.splitlines() if line.strip()]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_symbols_heap_free_static_free(tmp_path, paper, precision):
    code, objs = _compile_objects(tmp_path, paper, precision)
    for obj in objs:
        syms = _symbols(obj)
        undefined = {s[-1] for s in syms if s[0] == "U"}
        assert not undefined & {"malloc", "free", "calloc", "realloc"}
        # no mutable static state: no object in .data or .bss (the const model descriptor of
        # function pointers lives in .data.rel.ro, read-only after relocation)
        table = subprocess.run(["objdump", "-t", str(obj)], capture_output=True, text=True,
                               check=True).stdout
        mutable = [line for line in table.splitlines()
                   if " O " in line and (" .data\t" in line or " .bss\t" in line
                                         or ".data " in line or ".bss " in line)]
        assert not mutable, mutable
        if precision == "float":
            assert not undefined & {"sin", "cos", "sqrt", "exp", "tan", "tanh", "log", "pow",
                                    "sincos", "fmin", "fmax", "fabs"}, undefined


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "petal.h"
#include "PREFIX.h"
#include "PREFIX_model.h"
int main(void) {
  enum { N = PFX_N_ROBOTS, NS = PFX_N_STATES };
  PREFIX_real X[2 * N], Xd[2 * N], th[N], thd[N], U[2 * N], x[NS];
  petal_real work[8 * N + 5 * NS], rX[10 * 2 * N], rU[10 * 2 * N];
  petal_records rec = {rX, NULL, NULL, NULL, rU};
  long done = 0;
  int i, k, rc;
  unsigned s = 1u;
  for (k = 0; k < 200; ++k) {
    for (i = 0; i < 2 * N; ++i) {
      s = s * 1103515245u + 12345u;
      X[i] = (PREFIX_real)(s % 1000) / 50;
      Xd[i] = (PREFIX_real)(s % 77) / 40;
    }
    for (i = 0; i < N; ++i) {
      th[i] = (PREFIX_real)(i % 7) - 3;
      thd[i] = (PREFIX_real)(k % 5) / 10;
    }
    if (PREFIX_control((PREFIX_real)k / 10, X, Xd, th, thd, U) != 0) return 1;
  }
  X[3] = (PREFIX_real)NAN;
  if (PREFIX_control(0, X, Xd, th, thd, U) != PFX_ERR_NONFINITE) return 2;
  for (i = 0; i < NS; ++i) x[i] = (PREFIX_real)((i * 7) % 11) - 5;
  rc = petal_simulate(&PREFIX_model, (petal_real)1e-3, 0, 100, 10, 0, x, work, &rec, &done);
  if (rc != 0 || done != 100) return 3;
  for (i = 0; i < NS; ++i) if (!isfinite(x[i])) return 4;
  rc = petal_simulate(&PREFIX_model, 0, 0, 10, 1, 0, x, work, NULL, NULL);
  if (rc != PETAL_ERR_ARGUMENT) return 5;
  puts("ok");
  return 0;
}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
def test_sanitizers(tmp_path, precision):
    design = make_design([2, 3, 4], gains={"switching": "tanh"},
                         potential={"b": 3.0, "c": 2.0, "cutoff": 3.0})
    code = generate(design, CodegenOptions(precision=precision))
    proc = run_sanitized_harness(tmp_path, code, HARNESS, precision)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr


def test_code_size_is_linear():
    sizes = {}
    for n, groups in ((9, [3, 3, 3]), (100, [[10] * 5] * 2)):
        d = make_design(groups, gains={"epsilon": 0.2})
        sizes[n] = len(generate(d).files[f"{default_prefix(d.name)}.c"])
    per_robot = {n: s / n for n, s in sizes.items()}
    assert per_robot[100] / per_robot[9] < 1.3


def test_code_size_is_linear_with_a_potential_cutoff():
    """With potential.cutoff the pairs are a C loop, not n(n−1)/2 emitted terms; generating
    needs no all-pairs derivation (a 200-robot design generates in seconds)."""
    sizes = {}
    for n, groups in ((20, [[5] * 2] * 2), (200, [[10] * 5] * 4)):
        d = make_design(groups, gains={"epsilon": 0.2},
                        potential={"b": 3.0, "c": 2.0, "cutoff": 2.0})
        sizes[n] = len(generate(d).files[f"{default_prefix(d.name)}.c"])
        assert "symbolic" not in d.__dict__      # the O(n²) CasADi controller was not built
    assert sizes[200] / 200 / (sizes[20] / 20) < 1.3
