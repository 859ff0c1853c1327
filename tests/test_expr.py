import math
import os
import sys
from contextlib import contextmanager

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from petal import expr
from petal.errors import DesignError

WHERE = "trajectory.centroid[0]"


class OverBudget(Exception):
    """A block made more function calls than its test allows."""


@contextmanager
def call_budget(limit: int):
    """Count the Python and C function calls made inside the block (an operation count, the
    same on every machine, where a wall-clock bound would depend on the machine's load) and
    raise :class:`OverBudget` as soon as there are more than ``limit``, so that a regression to
    quadratic (or unbounded) work fails at once instead of hanging. Yields ``[count]``."""
    count = [0]

    def profile(frame, event, arg):
        if event in ("call", "c_call"):
            count[0] += 1
            if count[0] > limit:
                raise OverBudget(f"more than {limit} function calls")

    previous = sys.getprofile()
    sys.setprofile(profile)
    try:
        yield count
    finally:
        sys.setprofile(previous)


def parse_calls(text: str, limit: int = 10**7) -> int:
    """Function calls :func:`expr.parse` makes on ``text`` (parsed or refused)."""
    with call_budget(limit) as count:
        try:
            expr.parse(text, WHERE)
        except DesignError:
            pass
    return count[0]


def refusal(text: str, where: str = WHERE) -> str:
    """The message of the DesignError ``parse`` raises on ``text``, checked to be one line."""
    with pytest.raises(DesignError) as info:
        expr.parse(text, where)
    message = str(info.value)
    assert message.startswith(f"{where}: ") and "\n" not in message and len(message) < 300
    return message


def casadi_value(e: expr.Expression, t: float, derivative: int = 0) -> float:
    """The CasADi value (or a derivative) at ``t``, through a symbol as the controller uses it."""
    s = ca.SX.sym("t")
    z = ca.SX(e.evaluate(s, "casadi"))
    for _ in range(derivative):
        z = ca.jacobian(z, s)
    return float(ca.Function("z", [s], [z])(t))


def sympy_value(e: expr.Expression, t: float) -> float:
    s = sp.Symbol("t")
    return float(e.evaluate(s, "sympy").subs(s, t))


@pytest.mark.parametrize("text, t, value", [
    ("t", 2.0, 2.0), ("30*sin(0.1*t)", 3.0, 30 * math.sin(0.3)), ("-t^2", 3.0, -9.0),
    ("2**3**2", 0.0, 2.0**9), ("-(1+t)/2", 1.0, -1.0), ("pi*abs(-t)", 2.0, 2 * math.pi),
    ("sqrt(exp(log(4)))+tanh(0)+cos(0)+tan(0)", 0.0, 3.0), ("1.5e1 - .5", 0.0, 14.5),
    ("t - 1 - 2 - 3 + 4", 10.0, 8.0), ("t/2/5*3", 10.0, 3.0), ("2**-t", 1.0, 0.5),
    ("--t", 2.0, 2.0), ("-+-t", 2.0, 2.0), ("t - -t", 2.0, 4.0), ("\tt \n* 2 ", 2.0, 4.0),
])
def test_values_agree_across_backends(text, t, value):
    e = expr.parse(text)
    assert e.evaluate(t, "numpy") == pytest.approx(value)
    assert float(e.evaluate(t, "casadi")) == pytest.approx(value)
    assert casadi_value(e, t) == pytest.approx(value)
    assert float(e.evaluate(sp.Float(t), "sympy")) == pytest.approx(value)
    assert sympy_value(e, t) == pytest.approx(value)


@pytest.mark.parametrize("text, fragment", [
    ("__import__('os').system('touch x')", "not allowed"),
    ("os.system(1)", "not allowed"),
    ("exp2(t)", "exp2"),
    ("t +", "end"),
    ("(t", "end"),
    ("t t", "unexpected"),
    ("lambda: 1", "lambda"),
    ("2t", "unexpected 't' at position 1"),
    ("sin t", "expected '(' after 'sin', got 't' at position 4"),
    ("pi(t)", "unexpected '(' at position 2"),
    ("t)", "unexpected ')' at position 1"),
    ("", "end"),
    ("1.5.3", "unexpected '.3'"),
    ("t . 2", "character '.'"),
    ("t ** * 2", "unexpected '*' at position 5"),
    ("t; 1", "character ';'"),
])
def test_whitelist_refuses(text, fragment, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert fragment in refusal(text)
    assert not os.path.exists("x")


def test_refuses_what_is_not_a_string():
    assert "expected a string" in refusal(b"t")  # type: ignore[arg-type]


def test_vectorised_numpy():
    e = expr.parse("30*sin(0.1*t)")
    t = np.linspace(0, 1, 5)
    assert np.allclose(e.evaluate(t, "numpy"), 30 * np.sin(0.1 * t))


def test_numpy_broadcasts_a_constant_to_the_shape_of_t():
    value = expr.parse("2*pi").evaluate(np.zeros((3, 2)), "numpy")
    assert value.shape == (3, 2) and np.all(value == 2 * math.pi)
    assert np.shape(expr.parse("2").evaluate(1.0, "numpy")) == ()


def test_unknown_backend_is_a_design_error():
    with pytest.raises(DesignError, match="unknown backend 'maple'"):
        expr.parse("t").evaluate(1.0, "maple")


# 1. length: refused before any work; tokenising is linear ---------------------------------------

def test_a_megabyte_is_refused_at_once(monkeypatch):
    text = "t+" * 500_000
    assert parse_calls(text) < 50            # refused before any work on the text
    monkeypatch.setattr(expr, "_tokenise", lambda *a: pytest.fail("tokenised"))
    message = refusal(text)
    assert "1000000 characters" in message and f"MAX_LENGTH = {expr.MAX_LENGTH}" in message
    assert expr.MAX_LENGTH == 10_000


def test_max_length_is_the_limit():
    at_limit = "+".join(["t"] * (expr.MAX_LENGTH // 2)) + " "
    assert len(at_limit) == expr.MAX_LENGTH
    assert expr.parse(at_limit).evaluate(1.0, "numpy") == expr.MAX_LENGTH // 2
    assert "MAX_LENGTH" in refusal(at_limit + " ")


@pytest.mark.parametrize("term", ["t", "sin(t)", "  1.5e-3  "])
def test_a_long_valid_sum_parses_quickly(term):
    text = "+".join([term] * (9_000 // (len(term) + 1)))
    assert 8_000 < len(text) <= 9_000
    # linear: twice the text, at most (a little over) twice the work; quadratic would be 4x
    half = "+".join([term] * (4_500 // (len(term) + 1)))
    assert parse_calls(text) <= 2.2 * parse_calls(half)
    e = expr.parse(text)
    n = text.count("+") + 1
    assert e.evaluate(0.5, "numpy") == pytest.approx(n * expr.parse(term).evaluate(0.5, "numpy"))


def test_a_long_invalid_text_is_refused_quickly():
    assert "character '$'" in refusal("t + " * 2_400 + "$")
    assert "name 'x" in refusal("x" * 9_999)
    # one linear pass: a few calls per character (about 4.5 and 4 measured)
    assert parse_calls("t + " * 2_400 + "$") < 10 * 9_601
    assert parse_calls("x" * 9_999) < 10 * 9_999


# 2. nesting: bounded by MAX_DEPTH, chains built balanced, no recursion anywhere ---------------

@pytest.mark.parametrize("opening, closing", [("(", ")"), ("sin(", ")"), ("t**", "")])
def test_deep_nesting_is_refused(opening, closing):
    for depth in (expr.MAX_DEPTH + 1, 199, 1_000):
        message = refusal(opening * depth + "t" + closing * depth)
        assert f"MAX_DEPTH = {expr.MAX_DEPTH}" in message


def test_nesting_up_to_max_depth_parses():
    n = expr.MAX_DEPTH
    assert expr.parse("(" * n + "t" + ")" * n).tree == ("t",)
    e = expr.parse("-(" * (n - 1) + "t" + ")" * (n - 1))
    assert e.evaluate(2.0, "numpy") == (-2.0 if (n - 1) % 2 else 2.0)
    tower = 0.0
    for _ in range(n - 1):
        tower = 0.5**tower
    assert expr.parse("0.5**" * (n - 1) + "t").evaluate(0.0, "numpy") == tower


def test_a_tree_deeper_than_max_depth_is_refused():
    # 64 function calls around t: the parentheses nest 64 deep, the tree is 65 levels high
    message = refusal("abs(" * expr.MAX_DEPTH + "t" + ")" * expr.MAX_DEPTH)
    assert "65 levels deep" in message


def test_short_chains_keep_left_to_right_shape():
    t, one, two = ("t",), ("num", 1.0), ("num", 2.0)
    assert expr.parse("t - 1 - 2").tree == ("-", ("-", t, one), two)
    assert expr.parse("t / 1 * 2").tree == ("*", ("/", t, one), two)
    assert expr.parse("2**3**t").tree == ("**", two, ("**", ("num", 3.0), t))


def test_long_chains_are_balanced():
    t, n = ("t",), [("num", float(i)) for i in range(4)]
    assert expr.parse("t - 1 - 2 - 3").tree == ("-", ("-", t, n[1]), ("+", n[2], n[3]))
    assert expr.parse("t / 1 / 2 * 3").tree == ("*", ("/", t, n[1]), ("/", n[3], n[2]))
    assert expr.parse("-t + 1 - 2").tree == ("-", ("+", ("neg", t), n[1]), n[2])
    assert expr.parse("-1 + t - 2 + 3").tree == ("+", ("+", ("neg", n[1]), t), ("-", n[3], n[2]))
    assert expr._height(expr.parse("+".join(["t"] * 3_000)).tree) == 13  # ⌈log2 3000⌉ + 1


@pytest.mark.parametrize("n", [1_000, 3_000])
def test_long_chains_evaluate_on_every_backend(n):
    terms = ["sin(t)" if i % 50 == 0 else "t" if i % 2 else str(i % 9) for i in range(n)]
    text = "-".join(terms)
    assert len(text) <= expr.MAX_LENGTH
    e = expr.parse(text)
    t = 0.3
    left_fold = 0.0
    for i, term in enumerate(terms):
        value = expr.parse(term).evaluate(t, "numpy")
        left_fold = value if i == 0 else left_fold - value
    assert e.evaluate(t, "numpy") == pytest.approx(left_fold, rel=1e-12)
    assert casadi_value(e, t) == pytest.approx(left_fold, rel=1e-12)
    assert sympy_value(e, t) == pytest.approx(left_fold, rel=1e-12)
    assert e.evaluate(np.full(4, t), "numpy") == pytest.approx(left_fold, rel=1e-12)


def test_a_long_product_differentiates_in_casadi():
    e = expr.parse("*".join(["(1+t/1000)"] * 800))
    assert casadi_value(e, 0.0) == pytest.approx(1.0)
    assert casadi_value(e, 0.0, derivative=1) == pytest.approx(0.8)
    assert casadi_value(e, 0.0, derivative=2) == pytest.approx(800 * 799 / 1e6)


# 3. ASCII only ---------------------------------------------------------------------------------

@pytest.mark.parametrize("text, character", [
    ("٣*t", "'٣' (U+0663)"), ("t*١٢", "'١' (U+0661)"), ("３*t", "'３' (U+FF13)"),
    ("t²", "'²' (U+00B2)"), ("sín(t)", "'í' (U+00ED)"), ("t+x٣", "'٣' (U+0663)"),
    ("t*\u00a02", "'\\xa0' (U+00A0)"),
    ("t\u202e+1", "'\\u202e' (U+202E)"), ("t\x00", "'\\x00' (U+0000)"), ("ｔ", "'ｔ' (U+FF54)"),
])
def test_only_ascii_is_allowed(text, character):
    message = refusal(text)
    assert f"character {character}" in message and "is not allowed" in message


# 4. numbers are finite doubles -----------------------------------------------------------------

@pytest.mark.parametrize("text", ["1e999", "1e309*t", "t+" + "9" * 400, "1.8e308", ".5e99999"])
def test_non_finite_literals_are_refused(text):
    assert "is not a finite double" in refusal(text)


def test_finite_extremes_are_numbers():
    assert expr.parse("1.7e308").tree == ("num", 1.7e308)
    assert expr.parse("1e-999").tree == ("num", 0.0)


# 5. check_finite ---------------------------------------------------------------------------------

TIMES = np.linspace(0.0, 10.0, 257)


@pytest.mark.parametrize("text, at, reason", [
    ("1/t", "0", "division by zero"),
    ("0/0", "0", "nan from an invalid operation"),
    ("9**9**9**9", "0", "overflow"),
    ("(t-1)**0.5", "0", "nan from an invalid operation"),
    ("log(t)", "0", "division by zero in log"),
    ("exp(1000)", "0", "overflow in exp"),
    ("sqrt(-1)", "0", "nan from an invalid operation in sqrt"),
    ("1/(t-5)", "5", "division by zero"),
    ("exp(t*100)", "7.109375", "overflow in exp"),
    ("log(t-0.0390625)", "0", "nan from an invalid operation in log"),
])
def test_check_finite_refuses(text, at, reason):
    with pytest.raises(DesignError) as info:
        expr.check_finite(expr.parse(text, WHERE), TIMES, WHERE)
    assert str(info.value) == f"{WHERE}: {text!r} is not finite at t = {at} ({reason})"


@pytest.mark.parametrize("text", ["30*sin(0.1*t)", "2", "exp(-t*1000)", "t**0.5", "log(t+1)",
                                  "1/(t+1e-300)", "1e308/4*2"])
def test_check_finite_accepts(text):
    assert expr.check_finite(expr.parse(text), TIMES, WHERE) is None


def test_check_finite_names_the_first_bad_time():
    with pytest.raises(DesignError, match=r"at t = 2.5 \(division by zero\)"):
        expr.check_finite(expr.parse("1/(t-2.5) + 1/(t-7.5)"), TIMES, WHERE)


def test_check_finite_leaves_the_numpy_error_state_alone():
    with np.errstate(all="warn"):
        before = np.geterr()
        with pytest.raises(DesignError):
            expr.check_finite(expr.parse("1/t"), TIMES, WHERE)
        assert np.geterr() == before


# 6. only DesignError escapes ---------------------------------------------------------------------

@pytest.mark.parametrize("text", ["2**10000", "9**9**9**9", "1e308*1e308", "exp(exp(1000))"])
def test_huge_constants_evaluate_to_inf_on_every_backend(text):
    e = expr.parse(text)
    with np.errstate(all="ignore"):
        assert e.evaluate(0.0, "numpy") == math.inf
    assert e.evaluate(0.0, "casadi") == math.inf
    assert e.evaluate(ca.SX.sym("t"), "casadi") == math.inf
    assert e.evaluate(sp.Symbol("t"), "sympy") == sp.oo


@pytest.mark.parametrize("text, t", [
    ("t**t**t**t", 9.0), ("sin((t+1)**1e300)", 2.0), ("exp(exp(exp(1000*t)))", 1.0),
    ("sin((t-t+9)**(t-t+9)**(t-t+9)**(t-t+9))", 2.0), ("t/t", 0.0), ("1/(t-t)", 1.0),
])
def test_sympy_never_leaves_the_double_range(text, t):
    # SymPy's arbitrary precision took hours on (or overflowed, or recursed in) these
    e = expr.parse(text)
    # at most 2e6 function calls (1.4e5 measured for t**t**t**t): arbitrary precision would
    # run over the budget, and stops there
    with np.errstate(all="ignore"), call_budget(2_000_000):
        expected = e.evaluate(t, "numpy")
        assert float(e.evaluate(sp.Float(t), "sympy")) == pytest.approx(expected, nan_ok=True)
        e.evaluate(sp.Symbol("t"), "sympy")


def test_numpy_errors_become_design_errors():
    with np.errstate(all="raise"), pytest.raises(DesignError, match="FloatingPointError"):
        expr.parse("1/t").evaluate(0.0, "numpy")


# Property tests: parse returns an Expression or raises a one-line DesignError, quickly; what
# parses evaluates on every backend to a value or a DesignError, never another exception.
GRAMMAR_PIECES = ("t pi sin( cos( ) + - * / ^ ** 0 1 2 3 4 5 6 7 8 9 . e".split()
                  + [" ", "(", "exp(", "log(", "1e300", "\u0663"])
LEAVES = st.sampled_from(["t", "pi", "0", "1", "9", "0.5", "1e300", "1e-300", "1000"])
EXPRESSIONS = st.recursive(LEAVES, lambda inner: st.one_of(
    st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**", "^"]), inner).map(
        lambda parts: f"({''.join(parts)})"),
    st.tuples(st.sampled_from(expr.FUNCTIONS), inner).map(lambda parts: "{}({})".format(*parts)),
    inner.map(lambda text: f"-{text}")), max_leaves=40)


def parse_or_refuse(text: str) -> expr.Expression | None:
    # linear work: at most 50 function calls per character (about 20 at most measured)
    with call_budget(50 * len(text) + 5_000):
        try:
            e = expr.parse(text, WHERE)
        except DesignError as error:
            assert str(error).startswith(f"{WHERE}: ") and "\n" not in str(error)
            e = None
    assert e is None or isinstance(e, expr.Expression)
    return e


def evaluates_or_refuses(e: expr.Expression) -> None:
    for backend, t in [("numpy", TIMES[:5]), ("numpy", 0.0), ("casadi", ca.SX.sym("t")),
                       ("casadi", 0.0), ("sympy", sp.Symbol("t")), ("sympy", sp.Float(2))]:
        try:
            with np.errstate(all="ignore"):
                e.evaluate(t, backend)
        except DesignError:
            pass
    try:
        expr.check_finite(e, TIMES, WHERE)
    except DesignError as error:
        assert str(error).startswith(f"{WHERE}: ") and "is not finite" in str(error)


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_arbitrary_text_parses_or_is_refused(text):
    parse_or_refuse(text)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(GRAMMAR_PIECES), max_size=60).map("".join))
def test_grammar_soup_parses_or_is_refused(text):
    e = parse_or_refuse(text)
    if e is not None:
        evaluates_or_refuses(e)


@settings(max_examples=150, deadline=None)
@given(EXPRESSIONS)
def test_valid_expressions_evaluate_or_are_refused(text):
    e = parse_or_refuse(text)
    assert e is not None
    evaluates_or_refuses(e)
