"""Findings 9-10: the generated C never returns OK with a non-finite torque, and the Python
binding refuses shapes, types and run arguments it would misread."""

from __future__ import annotations

import numpy as np
import pytest

import petal
from petal.codegen.host import build

OK, ERR_NONFINITE, ERR_NONFINITE_OUTPUT = 0, 1, 3


@pytest.fixture(scope="module")
def paper_libs():
    design = petal.load("sarkar-kar-3x3")
    return design, build(design), build(design, precision="float")


def _state(n, rng, scale=1.0):
    return (rng.normal(size=2 * n) * scale, rng.normal(size=2 * n), rng.uniform(-3, 3, n),
            rng.normal(size=n))


@pytest.mark.parametrize("precision, spin", [("double", 1e155), ("float", 1e20)])
def test_huge_finite_input_gives_an_error_not_nan(paper_libs, precision, spin):
    design, lib64, lib32 = paper_libs
    lib = lib64 if precision == "double" else lib32
    n = design.n_robots
    X, Xd, th, thd = _state(n, np.random.default_rng(0))
    thd[:] = spin
    sentinel = np.full(2 * n, 7.0)
    rc, U = lib.control_raw(0.0, X, Xd, th, thd, U=sentinel)
    assert rc == ERR_NONFINITE_OUTPUT
    assert np.array_equal(U, sentinel)          # untouched
    with pytest.raises(ValueError, match="non-finite output"):
        lib.control(0.0, X, Xd, th, thd)


def test_nan_input_is_still_refused(paper_libs):
    design, lib, _ = paper_libs
    n = design.n_robots
    X, Xd, th, thd = _state(n, np.random.default_rng(1))
    X[3] = np.nan
    assert lib.control_raw(0.0, X, Xd, th, thd)[0] == ERR_NONFINITE


def test_avoidance_never_ok_with_non_finite(tmp_path):
    """Huge positions in the avoidance preset gave NaN torques with OK in 7,571 of 20,000
    random calls in round 1."""
    design = petal.load("sarkar-kar-3x3-avoid")
    lib = build(design)
    n = design.n_robots
    rng = np.random.default_rng(2)
    codes = []
    for _ in range(2000):
        X, Xd, th, thd = _state(n, rng, scale=10.0 ** rng.uniform(0, 300))
        thd *= 10.0 ** rng.uniform(0, 200)
        rc, U = lib.control_raw(0.0, X, Xd, th, thd)
        codes.append(rc)
        assert rc != OK or np.all(np.isfinite(U))
    assert OK in codes and ERR_NONFINITE_OUTPUT in codes   # both branches were exercised


def test_binding_refuses_wrong_shapes_and_types(paper_libs):
    design, lib, _ = paper_libs
    n = design.n_robots
    X, Xd, th, thd = _state(n, np.random.default_rng(3))
    with pytest.raises(ValueError, match=r"X: expected shape \(18,\)"):
        lib.control(0.0, X.reshape(2, n), Xd, th, thd)      # would be read in the wrong order
    with pytest.raises(ValueError, match="real numbers"):
        lib.control(0.0, X.astype(complex), Xd, th, thd)
    with pytest.raises(ValueError, match="real numbers"):
        lib.control(0.0, X.astype(object), Xd, th, thd)
    # an explicit conversion of a non-contiguous or integer array is fine
    U = lib.control(0.0, np.repeat(X, 2)[::2], Xd, th, thd.astype(np.float32))
    assert np.all(np.isfinite(U))


@pytest.mark.parametrize("kwargs, fragment", [
    ({"chunk": 0}, "chunk"), ({"n_steps": 0}, "n_steps"), ({"n_steps": -5}, "n_steps"),
    ({"record_every": 0}, "record_every"), ({"dt": 0.0}, "dt"), ({"dt": float("nan")}, "dt"),
    ({"n_steps": 2.5}, "n_steps"),
])
def test_binding_refuses_bad_run_arguments(paper_libs, kwargs, fragment):
    design, lib, _ = paper_libs
    from petal.simulation import initial_state

    args = {"dt": 1e-4, "n_steps": 10, "record_every": 1, "chunk": 100, **kwargs}
    with pytest.raises(ValueError, match=fragment):
        lib.run(initial_state(design), args["dt"], args["n_steps"], args["record_every"],
                chunk=args["chunk"])
