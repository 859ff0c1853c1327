"""The filter in the loop: design.controller is filter ∘ nominal, and the generated C (host
library, generated folder, firmware) evaluates the same thing with the hand-written filter and
its grid neighbour search; to rounding on random states, heap-free, guarded."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from petal.codegen import generate
from petal.codegen.host import build
from petal.law.barrier import filter_accelerations
from petal.native.abi import ERR_NONFINITE, ERR_NONFINITE_OUTPUT

from ..conftest import make_design

BASIS = [[2.0, 0.5], [2.0, -0.5], [-2.0, 0.5], [-2.0, -0.5], [0.0, 2.0]]


@pytest.fixture(scope="module")
def guarded():
    """Five robots, k = 2 nearest (the grid's k-nearest query is exercised)."""
    return make_design([2, 3], basis=BASIS, safety={"method": "cbf", "neighbors": 2})


def _states(rng, n, count):
    """Robots packed in a 2 m box (many pairs near D), moving: the filter is active."""
    for _ in range(count):
        yield (rng.uniform(-1.0, 1.0, 2 * n), rng.normal(size=2 * n),
               rng.uniform(-np.pi, np.pi, n), rng.normal(size=n))


def test_controller_is_filter_of_nominal(guarded):
    """U of design.controller = the torque map of the numpy reference filter applied to the
    nominal acceleration, and differs from the unfiltered law where the filter acts."""
    law = guarded.symbolic.safety
    spec = law.spec
    plain = make_design([2, 3], basis=BASIS)
    rng = np.random.default_rng(1)
    changed = 0
    for X, V, th, w in _states(rng, 5, 30):
        a_nom = np.array(law.nominal(0.3, X, V, th, w)).ravel()
        a, diag = filter_accelerations(X, V, a_nom, spec)
        U = np.array(guarded.controller(0.3, X, V, th, w)).ravel()
        U_ref = np.array(law.torque_map(V, th, w, a)).ravel()
        np.testing.assert_allclose(U, U_ref, rtol=1e-9, atol=1e-9 * np.abs(U_ref).max())
        U_plain = np.array(plain.controller(0.3, X, V, th, w)).ravel()
        if diag[0] == 0:
            np.testing.assert_allclose(U, U_plain, rtol=1e-9, atol=1e-9)
        else:
            changed += not np.allclose(U, U_plain)
    assert changed >= 10


@pytest.fixture(scope="module")
def compiled(guarded):
    return build(guarded)


def test_generated_c_equals_the_casadi_controller(guarded, compiled):
    rng = np.random.default_rng(2)
    for X, V, th, w in _states(rng, 5, 40):
        U_c = compiled.control(0.7, X, V, th, w)
        U_ref = np.array(guarded.controller(0.7, X, V, th, w)).ravel()
        np.testing.assert_allclose(U_c, U_ref, rtol=1e-10, atol=1e-10 * np.abs(U_ref).max())


def test_exported_c_filter_equals_its_casadi_reference(guarded, compiled):
    law = guarded.symbolic.safety
    f = getattr(compiled.lib, f"{compiled.prefix}_safety_filter")
    f.restype = ctypes.c_int
    rng = np.random.default_rng(3)
    active = 0
    for X, V, _, _ in _states(rng, 5, 60):
        A = rng.normal(size=10) * 5
        a, d = np.zeros(10), np.zeros(4)
        args = [np.ascontiguousarray(v) for v in (X, V, A)]
        assert f(*(v.ctypes.data_as(ctypes.c_void_p) for v in (*args, a, d))) == 0
        a_ref, d_ref = (np.array(v).ravel() for v in law.filter(X, V, A))
        np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12 * np.abs(a_ref).max())
        assert d[0] == d_ref[0] and d[2] == d_ref[2] and d[3] == d_ref[3]
        active += d[0] > 0
    assert active >= 30


def test_a_non_finite_filtered_torque_is_never_ok(guarded, compiled):
    """A finite but huge closing speed along the pair's normal overflows the barrier (h³ =
    −inf, so the row asks for an infinite acceleration): the C returns ERR_NONFINITE_OUTPUT and
    leaves U alone; the unfiltered law's torque there is finite."""
    X = np.array([0.0, 0.0, 0.5, 0.0, 3.0, 3.0, -3.0, 3.0, 0.0, -3.0])
    V = np.zeros(10)
    V[0] = 1e120
    th, w = np.zeros(5), np.zeros(5)
    U0 = np.full(10, 7.0)
    rc, U = compiled.control_raw(0.0, X, V, th, w, U0)
    assert rc == ERR_NONFINITE_OUTPUT and np.array_equal(U, U0)
    plain = build(make_design([2, 3], basis=BASIS))
    rc_plain, U_plain = plain.control_raw(0.0, X, V, th, w)
    assert rc_plain == 0 and np.isfinite(U_plain).all()


def _exported_filter(compiled, X, V, A, a, d):
    f = getattr(compiled.lib, f"{compiled.prefix}_safety_filter")
    f.restype = ctypes.c_int
    args = [np.ascontiguousarray(v, np.float64) for v in (X, V, A)]
    return f(*(v.ctypes.data_as(ctypes.c_void_p) for v in (*args, a, d)))


@pytest.mark.parametrize("speed", [1e120, 1e160, 1e300])
def test_the_exported_filter_is_never_ok_with_a_non_finite_output(compiled, speed):
    """The same extreme finite closing speeds: <prefix>_safety_filter returns
    ERR_NONFINITE_OUTPUT and leaves a and diag alone (it returned 0 with NaN accelerations);
    a non-finite input is ERR_NONFINITE."""
    X = np.array([0.0, 0.0, 0.5, 0.0, 3.0, 3.0, -3.0, 3.0, 0.0, -3.0])
    V = np.zeros(10)
    V[0] = speed
    A = np.ones(10)
    a, d = np.full(10, 7.0), np.full(4, 9.0)
    assert _exported_filter(compiled, X, V, A, a, d) == ERR_NONFINITE_OUTPUT
    assert np.all(a == 7.0) and np.all(d == 9.0)
    # beyond 1e154 the row's coefficient is NaN (inf - inf), which the projection's fmax would
    # drop silently: that is a non-finite output too, of the filter and of _control
    rc, U = compiled.control_raw(0.0, X, V, np.zeros(5), np.zeros(5), np.full(10, 7.0))
    assert rc == ERR_NONFINITE_OUTPUT and np.all(U == 7.0)
    for bad in (np.nan, np.inf):
        Xb = X.copy()
        Xb[3] = bad
        assert _exported_filter(compiled, Xb, np.zeros(10), A, a, d) == ERR_NONFINITE
        assert np.all(a == 7.0) and np.all(d == 9.0)
    # and an ordinary call writes both, in place over a_nom too
    A2 = A.copy()
    assert _exported_filter(compiled, X, np.zeros(10), A2, A2, d) == 0 and np.isfinite(d).all()


def test_float_build_is_warning_clean_and_close(guarded):
    """The float build compiles with -Werror -pedantic -Wdouble-promotion (build's flags) and
    tracks the double controller where no decision of the filter flips."""
    single = build(guarded, precision="float")
    rng = np.random.default_rng(4)
    errors = []
    for X, V, th, w in _states(rng, 5, 40):
        U_f = single.control(0.2, X, V, th, w)
        U_ref = np.array(guarded.controller(0.2, X, V, th, w)).ravel()
        errors.append(np.abs(U_f - U_ref).max() / max(1.0, np.abs(U_ref).max()))
    assert np.isfinite(errors).all() and np.median(errors) < 1e-4


def test_generated_source_is_heap_free_and_carries_the_grid(guarded):
    text = generate(guarded).files["test_design.c"]
    for word in ("malloc", "calloc", "realloc", "free("):
        assert word not in text
    assert "test_design_grid_nearest" in text and "test_design_cbf_filter" in text
    header = generate(guarded).files["test_design.h"]
    assert "int test_design_safety_filter(" in header
