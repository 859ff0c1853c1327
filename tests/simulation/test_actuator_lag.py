"""``robot.actuator_lag``: the plant's first-order wheel-torque lag (petal.model.plant) — its
step response against the closed form, eq. (1) driven by the lagged torque, the two backends bit
for bit, the design rules, and what verify no longer claims on such a plant."""

import json

import numpy as np
import pytest

import petal
from petal.design import from_dict
from petal.errors import DesignError
from petal.model.plant import build_plant
from petal.simulation.sampled import held_rk4

LAG = 0.005


def lagged(**simulation) -> petal.Design:
    source = json.loads(json.dumps(petal.load("sarkar-kar-3x3").source))
    source["robot"]["actuator_lag"] = LAG
    source["simulation"].update({"control_period": 0.001, **simulation})
    return from_dict(source)


def test_step_response_is_the_first_order_closed_form():
    """From τ(0) = 0 under a held U, τ(t) = U (1 − e^(−t/τ_a)) (RK4 at dt = 1e-4: 1e-9)."""
    design = lagged()
    plant = build_plant(design.robots, design.simulation.state)
    n = design.n_robots
    assert plant.lag_states == 2 * n and plant.core_states == 5 * n + 2 * n
    x = plant.initial_state(design.basis, np.zeros(n), np.zeros(n), np.zeros(n))
    U = np.linspace(-2.0, 3.0, 2 * n)
    step = held_rk4(plant, 1e-4)
    for _ in range(100):   # 10 ms, two lags
        x = np.array(step(x, U)).ravel()
    expected = U * (1 - np.exp(-0.01 / LAG))
    assert np.abs(x[-2 * n:] - expected).max() <= 1e-9 * np.abs(U).max()


def test_eq1_is_driven_by_the_lagged_torque():
    """The lagged plant's physical rates at (x, τ) are the unlagged plant's at (x, U = τ), and
    τ̇ = (U − τ)/τ_a: two plants built apart."""
    design = lagged()
    n = design.n_robots
    robots = design.robots
    plain = build_plant(tuple(r.__class__(**{**r.__dict__, "actuator_lag": None})
                              for r in robots), design.simulation.state)
    plant = build_plant(robots, design.simulation.state)
    rng = np.random.default_rng(1)
    for _ in range(20):
        core = rng.normal(size=plain.n_states)
        tau, U = rng.normal(size=2 * n) * 5, rng.normal(size=2 * n) * 5
        rates = np.array(plant.rhs(np.concatenate([core, tau]), U)).ravel()
        want = np.array(plain.rhs(core, tau)).ravel()
        np.testing.assert_allclose(rates[:plain.n_states], want, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(rates[plain.n_states:], (U - tau) / LAG, rtol=1e-13)


def test_backends_agree_bit_for_bit():
    runs = [petal.simulate(lagged(), backend=b, t_final=0.5) for b in ("casadi", "c")]
    np.testing.assert_array_equal(runs[0].X, runs[1].X)
    np.testing.assert_array_equal(runs[0].U_samples, runs[1].U_samples)
    unlagged = petal.simulate(petal.load("sarkar-kar-3x3").replace_source(
        "simulation", control_period=0.001), backend="c", t_final=0.5)
    assert np.abs(unlagged.X - runs[1].X).max() > 1e-3   # the lag changes the run


@pytest.mark.parametrize("robot, message", [
    ({"overrides": {"2": {"actuator_lag": 0.01}}}, "holds for the whole team"),
    ({"interface": "twist"}, "robot.actuator_lag"),
    ({"actuator_lag": -1.0}, "robot.actuator_lag"),
])
def test_design_rules(robot, message):
    source = json.loads(json.dumps(lagged().source))
    source["robot"].update(robot)
    with pytest.raises(DesignError, match=message):
        from_dict(source)


def test_verify_says_what_it_no_longer_claims():
    """On a lagged plant the replays of eq. (1) at the recorded (commanded) torque and the band
    prediction (a held torque, no lag) become informational, with the reason; the law's own
    closed forms stay required and fail: the law does not know the lag."""
    from petal.verification import verify

    report = verify(lagged(t_final=6.0), backend="c", certificates=False)
    checks = {c.name: c for c in report.checks}
    for name in ("model-agreement", "plant-replay", "quasi-sliding-band-intra"):
        assert not checks[name].required and "lag" in checks[name].detail
    assert not checks["reaching-bound-intra"].passed and checks["reaching-bound-intra"].required
