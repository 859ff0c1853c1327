"""The robustness monitor against a brute-force evaluation of its definition on random
signals and formulas (Hypothesis), and against rtamt, an independent STL library."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from petal.errors import DesignError
from petal.requirements.formula import And, Atom, Not, Or, Signal, Temporal, Until, parse
from petal.requirements.monitor import MAX_UNTIL_WORK, robustness, trace

X, Y = Signal("x"), Signal("y")


def brute(node, t, values, j) -> float:
    """ρ(node) at sample j, straight from the definition (docs/verdicts.md), sample by
    sample: windows by comparing times, min/max over explicit loops."""
    if isinstance(node, Atom):   # c0 + c1 s1 + c2 s2 + …, summed left to right as documented
        value = node.constant
        for s, c in node.terms:
            value = value + c * values[s][j]
        return value
    if isinstance(node, Not):
        return -brute(node.child, t, values, j)
    if isinstance(node, And):
        return min(brute(c, t, values, j) for c in node.children)
    if isinstance(node, Or):
        return max(brute(c, t, values, j) for c in node.children)
    tol = 1e-6 * min(np.diff(t)) if len(t) > 1 else 1e-6
    hi = math.inf if node.hi is None else node.hi

    def inside(k):
        return t[j] + node.lo - tol <= t[k] <= t[j] + hi + tol

    if isinstance(node, Temporal):
        window = [brute(node.child, t, values, k) for k in range(len(t)) if inside(k)]
        if node.op == "G":
            return min(window, default=math.inf)
        return max(window, default=-math.inf)
    assert isinstance(node, Until)
    best = -math.inf
    for k in range(j, len(t)):
        if inside(k):
            before = min((brute(node.left, t, values, i) for i in range(j, k)),
                         default=math.inf)
            best = max(best, min(brute(node.right, t, values, k), before))
    return best


def formulas(max_leaves: int = 5):
    atoms = st.sampled_from(["x >= 0.2", "x <= -0.1", "y >= 0", "x - y <= 0.5",
                             "2*x + y >= 1", "y <= 0.3", "-x >= -0.7"])
    windows = st.sampled_from(["", "[0, 1]", "[0.5, 2]", "[1, 3]", "[0, 0]", "[2, 2.5]"])

    def extend(inner):
        return st.one_of(
            st.tuples(st.sampled_from(["always", "eventually"]), windows, inner).map(
                lambda p: f"{p[0]}{p[1]}({p[2]})"),
            inner.map(lambda a: f"not ({a})"),
            st.tuples(inner, st.sampled_from(["and", "or", "->"]), inner).map(
                lambda p: f"({p[0]}) {p[1]} ({p[2]})"),
            st.tuples(inner, windows, inner).map(lambda p: f"({p[0]}) until{p[1]} ({p[2]})"))

    return st.recursive(atoms, extend, max_leaves=max_leaves)


samples = st.integers(2, 14).flatmap(lambda n: st.tuples(
    st.lists(st.floats(-2, 2, allow_nan=False, width=32), min_size=n, max_size=n),
    st.lists(st.floats(-2, 2, allow_nan=False, width=32), min_size=n, max_size=n),
    st.sampled_from([0.25, 0.5, 1.0])))


@settings(max_examples=150, deadline=None)
@given(formulas(), samples)
def test_monitor_equals_the_definition(text, data):
    xs, ys, spacing = data
    t = np.arange(len(xs)) * spacing
    values = {X: np.array(xs, float), Y: np.array(ys, float)}
    f = parse(text)
    got = trace(f, t, values)
    want = [brute(f.tree, t, values, j) for j in range(len(t))]
    np.testing.assert_array_equal(got, np.array(want))


def _rtamt(text: str, t, xs, ys) -> list[float]:
    rtamt = pytest.importorskip("rtamt")
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("y", "float")
    spec.spec = text.replace(", ", ":")
    spec.parse()
    return [v for _, v in spec.evaluate({"time": list(t), "x": list(xs), "y": list(ys)})]


# rtamt's discrete time: unit steps and integer windows; windows past the trace are padded as
# ours (+inf for always, -inf for eventually), so every sample compares
RTAMT_CASES = [
    "always[0, 3](x >= 0.2)",
    "eventually[1, 4](y <= 0.3)",
    "(x >= 0) until[1, 3] (y >= 0.5)",
    "(x >= 0) until[0, 2] (y >= 0.5)",
    "always[0, 2](eventually[0, 3](x - y <= 0.5))",
    "not (always[2, 4](x >= -0.5) or y >= 0)",
    "(eventually[0, 2](x >= 0.2)) and (always[1, 1](y <= 1))",
]


@pytest.mark.parametrize("text", RTAMT_CASES)
def test_monitor_equals_rtamt(text):
    rng = np.random.default_rng(len(text))
    t = np.arange(40)
    xs, ys = rng.normal(size=40), rng.normal(size=40)
    got = trace(parse(text), t.astype(float), {X: xs, Y: ys})
    want = np.array(_rtamt(text, t, xs, ys), float)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_rtamt_and_the_definition_agree_on_until_excluding_its_last_sample():
    """Where a reading could differ (does φ have to hold at the sample where ψ holds?) both
    say no: φ until ψ holds at once when ψ holds now, whatever φ."""
    t = np.arange(4.0)
    xs, ys = np.array([-1.0, -1.0, -1.0, -1.0]), np.array([1.0, -1.0, -1.0, -1.0])
    text = "(x >= 0) until[0, 2] (y >= 0.5)"
    assert robustness(parse(text), t, {X: xs, Y: ys}) == 0.5
    assert _rtamt(text, t, xs, ys)[0] == 0.5


def test_window_beyond_the_run_counts_missing_samples_as_neutral():
    t = np.arange(5.0)
    values = {X: np.array([1.0, 2.0, 3.0, 4.0, 5.0])}
    assert list(trace(parse("always[0, 3](x >= 0)"), t, values)) == [1, 2, 3, 4, 5]
    assert list(trace(parse("eventually[2, 3](x >= 0)"), t, values)[-2:]) == [-math.inf,
                                                                              -math.inf]


def test_until_work_is_bounded():
    t = np.arange(20_000.0)
    values = {X: np.zeros(20_000), Y: np.zeros(20_000)}
    assert 20_000 * 20_000 > MAX_UNTIL_WORK
    with pytest.raises(DesignError, match="MAX_UNTIL_WORK"):
        trace(parse("(x >= 0) until (y >= 0)"), t, values, "requirements.r")
