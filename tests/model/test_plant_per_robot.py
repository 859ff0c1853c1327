"""The plant's accelerations built once per distinct robot (petal.model.plant.per_robot): the
same plant, and the same generated C, as one built from the Lagrangian's trees robot by robot."""

from __future__ import annotations

import dataclasses
from functools import partial

import numpy as np
import pytest

from petal.codegen.c_printer import CPrinter
from petal.model import plant as plant_module
from petal.model.lagrangian import casadi_point_acceleration
from petal.model.plant import build_plant, robot_function
from petal.model.robot import RobotParams

# two robots shared (functions), one met once (trees), one only in the radius (shares, as
# the radius is not a parameter of the dynamics)
ROBOTS = (RobotParams(), RobotParams(), RobotParams(mass=5.0, inertia=0.7),
          RobotParams(radius=0.3), RobotParams(mass=5.0, inertia=0.7, offset=0.12))


def _fresh(monkeypatch, robots, state):
    """The plant with every robot's accelerations built from the trees (no memo)."""
    with monkeypatch.context() as m:
        m.setattr(plant_module, "per_robot", lambda robots, direct: [
            partial(direct, plant_module._parameters(p)) for p in robots])
        return build_plant(robots, state)


@pytest.mark.parametrize("state", ["constraint-exact", "six-state", "wheel-axis"])
def test_memoised_plant_is_the_fresh_plant(monkeypatch, state):
    fresh = _fresh(monkeypatch, ROBOTS, state)
    memo = build_plant(ROBOTS, state)
    printer = CPrinter("double")
    for name, ins, outs in (("rhs", ["x", "U"], ["xdot"]),
                            ("output", ["x"], ["X", "Xdot", "theta", "thetadot"])):
        assert (printer.body(getattr(memo, name), "double", ins, outs)
                == printer.body(getattr(fresh, name), "double", ins, outs)), name
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=(memo.n_states, 7)), rng.normal(size=(2 * len(ROBOTS), 7))
    assert np.array_equal(np.array(memo.rhs(x, u)), np.array(fresh.rhs(x, u)))


def test_one_function_per_distinct_robot():
    robot_function.cache_clear()
    team = (RobotParams(),) * 50 + tuple(
        dataclasses.replace(RobotParams(), mass=4.0 + k) for k in (1, 1, 2))
    build_plant(team)
    # the 50 robots and the two of mass 5 share one function each; the one of mass 6 is
    # built from the trees
    assert robot_function.cache_info().currsize == 2
    assert robot_function.cache_info().misses == 2


def test_a_replaced_acceleration_is_not_served_the_functions_of_the_one_before(monkeypatch):
    """A seeded fault in the plant's acceleration reaches a team of identical robots."""
    team = (RobotParams(),) * 3
    before = build_plant(team)
    monkeypatch.setattr(plant_module, "casadi_point_acceleration",
                        lambda *a: 2 * casadi_point_acceleration(*a))
    after = build_plant(team)
    x, u = np.ones(before.n_states), np.ones(6)
    assert not np.array_equal(np.array(before.rhs(x, u)), np.array(after.rhs(x, u)))
