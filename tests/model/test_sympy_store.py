"""The Lagrangian model kept in the build cache as JSON trees (petal.model.sympy_store): read back
node for node, the same CasADi plant; hostile trees refused without eval."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import sympy as sp

from petal.model import lagrangian
from petal.model.sympy_store import TreeError, from_tree, to_tree


def test_the_model_round_trips_node_for_node():
    model = lagrangian.wheel_axis_model()
    names = {s.name: s for s in model.parameters + model.state}
    for expr in model.axis_acceleration + model.point_acceleration:
        back = from_tree(json.loads(json.dumps(to_tree(expr))), names)
        assert sp.srepr(back) == sp.srepr(expr)      # same nodes, same argument order
        assert back == expr


def test_a_stored_model_gives_the_derived_one(tmp_path):
    """In a fresh process with an empty cache the model is derived and stored; in a second
    one it is read back: both print the same plant accelerations."""
    code = ("import sympy as sp; from petal.model import lagrangian as L; "
            "m = L.acceleration_model(); "
            "print(sp.srepr(m.point_acceleration + m.axis_acceleration))")
    env = {**os.environ, "PETAL_CACHE": str(tmp_path / "cache")}
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, check=True).stdout for _ in range(2)]
    derived = lagrangian.wheel_axis_model()
    assert runs[0] == runs[1] == sp.srepr(derived.point_acceleration
                                          + derived.axis_acceleration) + "\n"
    assert len(list((tmp_path / "cache").iterdir())) == 1


@pytest.mark.parametrize("tree", [
    ["sym", "__import__"], ["call", ["sym", "x"]], ["pow", ["sym", "x"]], ["int", "1"],
    ["rat", 1, 0], "x", [], ["add"], ["sin", ["sym", "x"], ["sym", "x"]], ["int", True]])
def test_hostile_trees_are_refused(tree):
    with pytest.raises(TreeError):
        from_tree(tree, {"x": sp.Symbol("x")})


def test_deep_trees_are_refused():
    tree = ["sym", "x"]
    for _ in range(500):
        tree = ["sin", tree]
    with pytest.raises(TreeError):
        from_tree(tree, {"x": sp.Symbol("x")})


def test_other_nodes_are_not_written():
    with pytest.raises(TreeError):
        to_tree(sp.exp(sp.Symbol("x")))
