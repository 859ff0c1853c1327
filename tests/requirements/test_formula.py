"""The requirement language's parser: what it accepts, and hostile formulas refused in
bounded time with one line naming the requirement."""

from __future__ import annotations

import pytest

from petal.errors import DesignError
from petal.requirements.formula import (
    MAX_DEPTH,
    MAX_LENGTH,
    MAX_NODES,
    And,
    Atom,
    Not,
    Or,
    Signal,
    Temporal,
    Until,
    parse,
)


def test_the_issue_examples_parse_with_their_windows_and_horizons():
    sep = parse("always[0, 20](min_pair_distance >= 0.45)")
    assert isinstance(sep.tree, Temporal) and (sep.tree.lo, sep.tree.hi) == (0.0, 20.0)
    atom = sep.tree.child
    assert atom.terms == ((Signal("min_pair_distance"), 1.0),) and atom.constant == -0.45
    settles = parse("eventually[0, 10](always[0, 10](formation_error <= 0.01))")
    assert settles.horizon() == 20.0
    assert parse("always(speed(1) <= 2)").horizon() is None


def test_precedence_and_sugar():
    f = parse("not x >= 1 and G[0,1] y <= 2 or z > 0 -> w < 1")
    assert isinstance(f.tree, Or) and isinstance(f.tree.children[0], Not)
    inner = f.tree.children[0].child
    assert isinstance(inner, Or) and isinstance(inner.children[0], And)
    assert isinstance(inner.children[0].children[0], Not)
    u = parse("(x >= 0) until[1, 2] (y >= 0) & !(z <= 1)")
    assert isinstance(u.tree, And) and isinstance(u.tree.children[0], Until)
    chain = parse(" and ".join(f"x >= {k}" for k in range(100)))
    assert isinstance(chain.tree, And) and len(chain.tree.children) == 100   # one n-ary node


def test_affine_arithmetic_is_folded():
    f = parse("2*(x - 3*y)/4 + 1 >= y - 0.5")
    assert isinstance(f.tree, Atom)
    assert dict(f.tree.terms) == {Signal("x"): 0.5, Signal("y"): -2.5}
    assert f.tree.constant == 1.5


@pytest.mark.parametrize("text, message", [
    ("always[0, 20](min_pair_distance >= )", "unexpected '\\)' at position 35"),
    ("x * y >= 1", "not affine"),
    ("x / y >= 1", "division only by"),
    ("x / 0 >= 1", "division only by"),
    ("always[3, 1](x >= 0)", "0 ≤ a ≤ b"),
    ("always[-1, 1](x >= 0)", "expected a finite time"),
    ("x >= 1e400", "not a finite double"),
    ("1 <= 2", "must name a signal"),
    ("x", "is a value, not a formula"),
    ("(x >= 1) + 2 >= 0", "expected a value"),
    ("not 3", "expected a formula"),
    ("x >= 1 <= 2", "do not chain"),
    ("x >= 0; import os", "not allowed"),
    ("__import__('os') >= 0", "not allowed"),
    ("x ≥ 0", "not allowed"),
    ("speed(1, 2, 3) >= 0", "at most 2 arguments"),
    ("always[0, 1]", "unexpected end"),
])
def test_bad_formulas_are_one_line_naming_the_requirement(text, message):
    with pytest.raises(DesignError, match=message) as info:
        parse(text, "requirements.r")
    assert str(info.value).startswith("requirements.r:") and "\n" not in str(info.value)


def test_hostile_formulas_are_refused_up_front():
    with pytest.raises(DesignError, match="MAX_LENGTH"):
        parse("x >= 0 and " * (MAX_LENGTH // 10) + "x >= 0")
    with pytest.raises(DesignError, match="MAX_DEPTH"):
        parse("(" * (MAX_DEPTH + 1) + "x >= 0" + ")" * (MAX_DEPTH + 1))
    with pytest.raises(DesignError, match="MAX_DEPTH"):
        parse("not " * (MAX_DEPTH + 1) + "x >= 0")
    with pytest.raises(DesignError, match="MAX_DEPTH"):
        parse(" -> ".join(["x >= 0"] * (MAX_DEPTH + 2)))
    with pytest.raises(DesignError, match="MAX_NODES"):
        parse(" or ".join(f"G(x>={k % 10})" for k in range(MAX_NODES // 2 + 1)))
    # a long affine sum is one atom, not a deep tree
    assert isinstance(parse(" + ".join(f"{k}*x" for k in range(300)) + " >= 0").tree, Atom)


def test_a_run_too_long_to_monitor_is_refused_at_load():
    from ..sweeps.real import small_design

    with pytest.raises(DesignError, match="MAX_MONITORED_SAMPLES"):
        small_design(simulation={"t_final": 3.0, "dt": 1e-6},
                     requirements={"r": "always(max_speed <= 1)"})
