import math
import os

import numpy as np
import pytest

from petal import expr
from petal.errors import DesignError


@pytest.mark.parametrize("text, t, value", [
    ("t", 2.0, 2.0), ("30*sin(0.1*t)", 3.0, 30 * math.sin(0.3)), ("-t^2", 3.0, -9.0),
    ("2**3**2", 0.0, 2.0**9), ("-(1+t)/2", 1.0, -1.0), ("pi*abs(-t)", 2.0, 2 * math.pi),
    ("sqrt(exp(log(4)))+tanh(0)+cos(0)+tan(0)", 0.0, 3.0), ("1.5e1 - .5", 0.0, 14.5),
])
def test_values_agree_across_backends(text, t, value):
    e = expr.parse(text)
    assert e.evaluate(t, "numpy") == pytest.approx(value)
    assert float(e.evaluate(t, "casadi")) == pytest.approx(value)
    import sympy as sp

    assert float(e.evaluate(sp.Float(t), "sympy")) == pytest.approx(value)


@pytest.mark.parametrize("text, fragment", [
    ("__import__('os').system('touch x')", "not allowed"),
    ("os.system(1)", "not allowed"),
    ("exp2(t)", "exp2"),
    ("t +", "end"),
    ("(t", "end"),
    ("t t", "unexpected"),
    ("lambda: 1", "lambda"),
])
def test_whitelist_refuses(text, fragment, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(DesignError, match=fragment):
        expr.parse(text, "trajectory.centroid[0]")
    assert not os.path.exists("x")


def test_vectorised_numpy():
    e = expr.parse("30*sin(0.1*t)")
    t = np.linspace(0, 1, 5)
    assert np.allclose(e.evaluate(t, "numpy"), 30 * np.sin(0.1 * t))
