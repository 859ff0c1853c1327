"""The compiled sweep kernel integrates what petal.simulate integrates, bit for bit, and
measures what petal.verify measures, to rounding."""

import numpy as np
import pytest

from petal.errors import DesignError
from petal.plant import build_plant
from petal.simulate import simulate
from petal.sweeps import kernel as kn
from petal.sweeps.measure import kernel_outcome, outcome_from_report, run_checks
from petal.sweeps.parameters import ParameterTracer
from petal.verify import verify

from .real import perturbed, random_start, rows_equal, small_design

LIMITS = np.ones((3, len(kn.LIMIT_FIELDS)))


@pytest.mark.parametrize("state", ["constraint-exact", "wheel-axis", "six-state"])
def test_trajectory_is_the_simulated_one_bit_for_bit(state):
    design = small_design(simulation={"state": state, "t_final": 1.0})
    robots, start = perturbed(design), random_start(design)
    run = simulate(design, plant_robots=robots, initial=start)
    x0 = build_plant(robots, state).initial_state(start.positions, start.headings,
                                                  start.speeds, start.turn_rates)
    raw = kn.kernel_for(design).run(robots, x0, design.simulation.dt, 500, 1, LIMITS)
    assert np.array_equal(raw["x"], run.x_final)
    assert raw["global"]["peak_torque"] == np.abs(run.U).max()


@pytest.mark.parametrize("sections", [
    {},
    {"potential": {"b": 6.0, "c": 3.0}},
    {"simulation": {"record_every": 3}},
    {"verify": {"min_distance": 0.5, "max_torque": 50.0, "checks": ["reaching-order"]}},
], ids=["plain", "potential", "record-every", "verify-keys"])
def test_figures_and_checks_are_verifys(sections):
    design = small_design(**sections)
    robots, start = perturbed(design), random_start(design)
    ours = kernel_outcome(design, robots, start)
    theirs = outcome_from_report(verify(design, plant_robots=robots, initial=start))
    assert ours.checks == theirs.checks
    assert rows_equal({**ours.figures, **{f"check:{k}": v for k, v in ours.checks.items()},
                       "passed": ours.passed}, theirs) == []
    assert ours.figures.keys() == theirs.figures.keys()


def test_one_kernel_serves_every_plant_and_non_code_key():
    design = small_design()
    other = small_design(simulation={"dt": 1e-3, "t_final": 2.0}, verify={"min_distance": 1.0})
    assert kn.code_identity(design) == kn.code_identity(other)
    assert kn.kernel_for(design) is kn.kernel_for(other)
    regained = small_design(gains={"epsilon": [0.3, 0.3], "lambda": 2.5, "delta": 1.0})
    assert kn.code_identity(regained) != kn.code_identity(design)
    text_a, _ = kn.kernel_source(design)
    text_b, _ = kn.kernel_source(other)
    assert text_a == text_b and "sha256" not in text_a     # no design hash in the text


def test_unmodelled_designs_are_verified_instead(monkeypatch):
    robust = small_design(potential={"b": 6.0, "c": 3.0, "mode": "robust", "margin": 0.1})
    with pytest.raises(DesignError, match="robust potential"):
        kn.check_supported(robust)
    robots, start = perturbed(robust), random_start(robust)
    expected = outcome_from_report(verify(robust, backend="c", plant_robots=robots,
                                          initial=start))
    assert run_checks(robust, robots, start) == expected
    assert "check:potential-rate-margin-intra" in {f"check:{k}" for k in expected.checks}


def test_parameters_round_as_python():
    tracer = ParameterTracer()
    (p,) = tracer.robots(1)
    import casadi as ca

    x = ca.SX.sym("x")
    expr = (1.0 / (p.mass * p.wheel_radius)) * x + p.offset * p.axle / (p.J * p.wheel_radius)
    f = ca.Function("f", [x, tracer.vector()], [expr])
    (robot,) = perturbed(small_design())[:1]
    a = 1.0 / (robot.mass * robot.wheel_radius)
    b = robot.offset * robot.axle / (robot.J * robot.wheel_radius)
    assert float(f(0.7, tracer.values([robot]))) == a * 0.7 + b
    assert len(tracer.used) == 2          # two derived coefficients, not five raw parameters


def test_c_backend_records_the_control_at_each_sample():
    """runtime/petal_stepper.c recorded stage 4's control; it records stage 1's (x_k, t_k)."""
    design = small_design(simulation={"t_final": 0.5})
    robots, start = perturbed(design), random_start(design)
    c = simulate(design, backend="c", plant_robots=robots, initial=start)
    py = simulate(design, plant_robots=robots, initial=start)
    assert np.array_equal(c.U, py.U) and np.array_equal(c.x_final, py.x_final)


def test_build_cache_key_is_the_generated_code(monkeypatch, tmp_path):
    from petal.build import build

    monkeypatch.setenv("PETAL_CACHE", str(tmp_path))
    first = build(small_design())
    same_code = build(small_design(simulation={"record_every": 10}, verify={"settle_tol": 0.1}))
    other_code = build(small_design(gains={"epsilon": [0.3, 0.3], "lambda": 3.0,
                                           "delta": 1.0}))
    assert same_code.path == first.path != other_code.path
