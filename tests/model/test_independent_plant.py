"""The plant verification simulates comes from petal.model.lagrangian, not from petal.model.robot's
A, B, C.

With nothing seeded the two agree (eq. (1) follows from the Lagrangian); with a sign flip in
the controller's drift matrix A, `petal verify` fails on both backends instead of the error
cancelling itself in a plant read from the same matrices.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import petal.model.robot
from petal.apps.cli import main
from petal.model.plant import build_plant

from ..conftest import plant_acceleration, random_state
from ..verification.test_world import two_and_five


@pytest.mark.parametrize("state", ["constraint-exact", "six-state"])
def test_plant_agrees_with_eq1(state):
    design = two_and_five(robot={"mass": 3.0, "inertia": 0.6, "offset": -0.15,
                                 "overrides": {"2": {"axle": 0.4}}})
    plant = build_plant(design.robots, state)
    rng = np.random.default_rng(5)
    n = design.n_robots
    for _ in range(5):
        X, Xdot, theta, thetadot = random_state(n, rng)
        if state == "constraint-exact":   # θ̇ follows from the rolling constraint
            d = np.array([p.offset for p in design.robots])
            thetadot = (-np.sin(theta) * Xdot[0::2] + np.cos(theta) * Xdot[1::2]) / d
            x = np.concatenate([X, Xdot, theta])
        else:
            x = np.concatenate([X, Xdot, theta, thetadot])
        U = rng.normal(size=2 * n) * 3
        xdot = np.array(ca.DM(plant.rhs(x, U))).ravel()
        expected = plant_acceleration(design, X, Xdot, theta, thetadot, U)
        assert np.allclose(xdot[2 * n:4 * n], expected, rtol=1e-12, atol=1e-9)


def test_plant_does_not_read_the_controllers_model(monkeypatch):
    design = two_and_five()
    plant = build_plant(design.robots)
    x = np.random.default_rng(1).normal(size=plant.n_states)
    before = np.array(ca.DM(plant.rhs(x, np.ones(2 * design.n_robots))))
    monkeypatch.setattr(petal.model.robot, "drift_matrix", lambda *a: -_A(*a))
    after = np.array(ca.DM(build_plant(design.robots).rhs(x, np.ones(2 * design.n_robots))))
    assert np.array_equal(before, after)


_A = petal.model.robot.drift_matrix


@pytest.mark.parametrize("backend", ["casadi", "c"])
def test_sign_flip_in_A_fails_verify(monkeypatch, tmp_path, capsys, backend):
    """Seeded fault: the controller's model of eq. (1) has −A; the plant is the Lagrangian's."""
    path = two_and_five().save(tmp_path / "d.toml")
    args = ["verify", str(path), "--quiet", "--backend", backend]
    assert main(args) == 0, capsys.readouterr().out        # the correct design passes
    capsys.readouterr()
    monkeypatch.setattr(petal.model.robot, "drift_matrix", lambda *a: -_A(*a))
    # the controller's wrong model drives the true (Lagrangian) plant away within 0.2 s: the
    # run ends early as a failed `diverged` check, on both backends
    assert main(args) == 1
    assert "[FAIL] diverged" in capsys.readouterr().out
