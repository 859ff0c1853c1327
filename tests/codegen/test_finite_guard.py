"""The branch-free finite guards of the public C calls (petal.codegen.finite_guard): the
condition is exactly "some real is not finite", the analysis of which inputs the outputs cover,
every input slot and non-finite kind, both precisions; finite extremes pass the input guard;
each guard seeded away lets a non-finite call return OK."""

import re
import shutil

import numpy as np
import pytest

import petal
from petal.codegen.finite_guard import WIDTH, elements, nonfinite, nonfinite_exact
from petal.codegen.host import build
from petal.native.abi import ERR_NONFINITE, ERR_NONFINITE_OUTPUT, OK

from ..conftest import random_state

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


def test_guard_text_sums_every_term_then_tests_the_balanced_products():
    terms = ["t", *elements("X", 37), *elements("theta", 5)]
    text = nonfinite(terms, indent="  ")
    summed, exact = text.split(" && ") if " && " in text else text.split("\n  && ")
    assert summed.startswith("(!isfinite(") and exact.startswith("!isfinite(")
    name = r"\b(theta\[\d+\]|X\[\d+\]|t\b)"
    assert sorted(re.findall(name + r"(?! \* 0)", summed)) == sorted(terms)   # each once
    assert sorted(re.findall(name + r" \* 0", exact)) == sorted(terms)
    assert all(len(line) <= WIDTH for line in text.splitlines())
    depth, deepest = 0, 0
    for c in nonfinite_exact(terms, indent=None):
        depth += (c == "(") - (c == ")")
        deepest = max(deepest, depth)
    assert depth == 0 and deepest <= 2 + int(np.ceil(np.log2(len(terms))))   # balanced
    with pytest.raises(ValueError):
        nonfinite([])


CONDITION = r"""
#include <math.h>
int t_nonfinite(const REAL v[]) { return %s; }
"""


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_two_stage_condition_is_exactly_some_term_not_finite(tmp_path, precision):
    """The compiled condition against numpy on arrays with a NaN or ±∞ in any place, and on
    finite arrays whose plain sum overflows (the second stage must say finite)."""
    import ctypes
    import subprocess

    n = 7
    real, dtype = (precision, np.float64) if precision == "double" else ("float", np.float32)
    source = tmp_path / "guard.c"
    source.write_text(f"#define REAL {real}\n" + CONDITION % nonfinite(elements("v", n)))
    library = tmp_path / "guard.so"
    cc = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
                    "-shared", "-fPIC", str(source), "-o", str(library)], check=True)
    condition = ctypes.CDLL(str(library)).t_nonfinite
    big = np.finfo(dtype).max
    rng = np.random.default_rng(3)
    cases = [np.full(n, big), np.full(n, -big), np.array([big, big, -big, big, 0, -0.0, 1]),
             rng.normal(size=n), np.zeros(n)]
    for place in range(n):
        for bad in (np.nan, np.inf, -np.inf):
            for base in (rng.normal(size=n), np.full(n, big)):
                v = base.copy()
                v[place] = bad
                cases.append(v)
        both = np.full(n, big)
        both[place], both[(place + 1) % n] = np.inf, -np.inf   # inf - inf: NaN in the sum
        cases.append(both)
    for v in cases:
        v = np.ascontiguousarray(v, dtype)
        assert bool(condition(v.ctypes.data_as(ctypes.c_void_p))) == (not np.all(np.isfinite(v)))


def test_reaching_operations_never_make_a_non_finite_operand_finite():
    """The analysis' rule (finite_guard.REACHING, and a division's dividend) checked by numpy:
    every such operation of a non-finite operand and any other operand is not finite."""
    from petal.codegen.finite_guard import REACHING

    unary = {"OP_NEG": np.negative, "OP_SQ": np.square, "OP_TWICE": lambda a: a + a,
             "OP_FABS": np.fabs, "OP_SQRT": np.sqrt, "OP_LOG": np.log, "OP_SIN": np.sin,
             "OP_COS": np.cos, "OP_TAN": np.tan, "OP_ASSIGN": lambda a: a}
    binary = {"OP_ADD": np.add, "OP_SUB": np.subtract, "OP_MUL": np.multiply}
    assert REACHING == frozenset(unary) | frozenset(binary)
    bad = np.array([np.nan, np.inf, -np.inf])
    other = np.array([0.0, -0.0, 1.0, -2.5, 1e-310, 1e308, -1e308, np.nan, np.inf, -np.inf])
    with np.errstate(all="ignore"):
        for f in unary.values():
            assert not np.isfinite(f(bad)).any()
        for f in binary.values():
            assert not np.isfinite(f(bad[:, None], other[None, :])).any()
            assert not np.isfinite(f(other[None, :], bad[:, None])).any()
        assert not np.isfinite(np.divide(bad[:, None], other[None, :])).any()   # dividend
        assert np.isfinite(np.divide(1.0, np.inf))   # the divisor's ∞ is lost: not kept


def test_the_paper_law_loses_its_positions_to_sign_and_two_taps_cover_them():
    """In the paper's law the positions reach the torques only through sign() (sign(±∞) = ±1):
    the analysis finds exactly them, and two sign operands cover all 18."""
    from petal.codegen.finite_guard import guard_terms, reach, unreached_inputs

    f = petal.load("sarkar-kar-3x3").controller
    assert unreached_inputs(f) == [(1, k) for k in range(18)]
    terms = guard_terms(f)
    assert len(terms.taps) == 2 and terms.inputs == ()
    _, lossy = reach(f)
    covered = set().union(*(s for k, slot, s in lossy if (k, slot) in terms.taps))
    assert covered >= set(unreached_inputs(f))
    # a robot at (∞, ∞) really gives 18 finite torques (what the taps are for); one ∞
    # coordinate alone gives NaN (∞ − ∞ in the formation's sums)
    X, Xdot, theta, thetadot = random_state(9, np.random.default_rng(8))
    X[8:10] = np.inf
    with np.errstate(invalid="ignore"):
        assert np.all(np.isfinite(np.array(f(0.5, X, Xdot, theta, thetadot))))


def test_without_the_taps_an_infinite_position_would_be_ok(monkeypatch):
    """Seeded fault: a guard of the torques alone (no tapped sign operands) returns OK for a
    robot at (∞, ∞), whose torques are finite; the real guard refuses it, in both
    precisions."""
    from petal.codegen import controller
    from petal.codegen.finite_guard import GuardTerms

    design = petal.load("sarkar-kar-3x3")
    X, Xdot, theta, thetadot = random_state(9, np.random.default_rng(8))
    X[8:10] = np.inf
    for precision in ("double", "float"):
        lib = build(design, precision=precision)
        assert lib.control_raw(0.5, X, Xdot, theta, thetadot)[0] == ERR_NONFINITE
    monkeypatch.setattr(controller, "guard_terms", lambda f: GuardTerms((), ()))
    for precision in ("double", "float"):
        rc, U = build(design, precision=precision).control_raw(0.5, X, Xdot, theta, thetadot)
        assert rc == OK and np.all(np.isfinite(U)), precision


@pytest.mark.parametrize("precision, big", [("double", 1e160), ("float", 1e21)])
def test_finite_inputs_with_an_overflowing_torque_are_refused(precision, big, monkeypatch):
    """θ̇ so large that a torque overflows: ERR_NONFINITE_OUTPUT, U untouched; seeded fault:
    without the output guard the same call returns OK with a non-finite torque."""
    from petal.codegen import controller

    design = petal.load("sarkar-kar-3x3")
    X, Xdot, theta, thetadot = random_state(9, np.random.default_rng(10))
    thetadot[2] = big
    sentinel = np.full(18, 7.0)
    rc, U = build(design, precision=precision).control_raw(0.5, X, Xdot, theta, thetadot,
                                                           U=sentinel)
    assert rc == ERR_NONFINITE_OUTPUT and np.array_equal(U, sentinel)
    guards = controller.control_guards
    monkeypatch.setattr(controller, "control_guards",
                        lambda *a: {**guards(*a), "nonfinite_outputs": "0"})
    rc, U = build(design, precision=precision).control_raw(0.5, X, Xdot, theta, thetadot)
    assert rc == OK and not np.all(np.isfinite(U))


@pytest.fixture(scope="module")
def paper_libs():
    design = petal.load("sarkar-kar-3x3")
    return design, {p: build(design, precision=p) for p in ("double", "float")}


@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_input_slot_and_kind_is_refused_with_U_untouched(paper_libs, precision):
    design, libs = paper_libs
    lib, n = libs[precision], design.n_robots
    rng = np.random.default_rng(5)
    t, state = 1.5, random_state(n, rng)
    sentinel = np.full(2 * n, 7.0)
    slots = [(0, None)] + [(k + 1, i) for k, a in enumerate(state) for i in range(len(a))]
    assert len(slots) == 1 + 6 * n
    for which, i in slots:
        for bad in (np.nan, np.inf, -np.inf):
            args = [t, *(a.copy() for a in state)]
            if i is None:
                args[0] = bad
            else:
                args[which][i] = bad
            rc, U = lib.control_raw(*args, U=sentinel)
            assert rc == ERR_NONFINITE, (which, i, bad)
            assert np.array_equal(U, sentinel)


@pytest.mark.parametrize("precision, big", [("double", 1e300), ("float", 3e38)])
def test_finite_extremes_pass_the_input_guard(paper_libs, precision, big):
    """x·0 is 0 for every finite x, however large or small: the guard never calls a finite
    input non-finite (the law itself may then overflow: that is the output guard's job)."""
    design, libs = paper_libs
    lib, n = libs[precision], design.n_robots
    state = random_state(n, np.random.default_rng(6))
    for value in (big, -big, 5e-324 if precision == "double" else 1e-45, -0.0):
        args = [a.copy() for a in state]
        args[0][0] = value
        rc, _ = lib.control_raw(0.25, *args)
        assert rc != ERR_NONFINITE, value


def test_velocity_design_guards_every_slot():
    design = petal.load("robotarium-9")
    lib, n = build(design), design.n_robots
    X, _, theta, _ = random_state(n, np.random.default_rng(7), scale=0.5)
    for which, length in ((0, 1), (1, 2 * n), (2, n)):
        for i in range(length):
            args = [0.5, X.copy(), theta.copy()]
            if which == 0:
                args[0] = np.nan
            else:
                args[which][i] = np.inf
            assert lib.control_raw(*args)[0] == ERR_NONFINITE, (which, i)


def test_call_benchmark_check_runs_both_calls_on_one_state():
    """scripts/call_benchmark.py --check: Petal's guarded call and CasADi's own C of the same
    Function compile into one harness and give the same torques on one state (the timing it
    prints is not asserted: a benchmark, not a timed test)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "call_benchmark.py"
    proc = subprocess.run([sys.executable, str(script), "--check"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "ratio" in proc.stdout
    worst = float(proc.stdout.rsplit(":", 1)[1])
    assert worst <= 1e-12
