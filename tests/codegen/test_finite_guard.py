"""The branch-free finite guards of the public C calls (petal.codegen.finite_guard): every
input slot, every non-finite kind, both precisions; finite extremes pass the input guard."""

import re
import shutil

import numpy as np
import pytest

import petal
from petal.codegen.finite_guard import WIDTH, elements, nonfinite
from petal.codegen.host import build
from petal.native.abi import ERR_NONFINITE

from ..conftest import random_state

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


def test_guard_text_has_every_term_once_balanced_and_wrapped():
    terms = ["t", *elements("X", 37), *elements("theta", 5)]
    text = nonfinite(terms, indent="  ")
    assert text.startswith("!isfinite(")
    found = re.findall(r"\b(t|X\[\d+\]|theta\[\d+\]) \* 0", text)
    assert sorted(found) == sorted(terms)
    assert all(len(line) <= WIDTH for line in text.splitlines())
    depth, deepest = 0, 0
    for c in text:
        depth += (c == "(") - (c == ")")
        deepest = max(deepest, depth)
    assert depth == 0 and deepest <= 2 + int(np.ceil(np.log2(len(terms))))   # balanced
    with pytest.raises(ValueError):
        nonfinite([])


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
