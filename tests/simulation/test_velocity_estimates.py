"""Velocities from positions in the sampled loop ([simulation.sensing] velocities;
docs/concepts.md): the keys refused in one line, "measured" unchanged, both backends the same
bits, differentiator-error shown failing on seeded faults, and the acceptance comparison of
the paper's case with 1 mm position noise (differentiator passes, difference quotient fails)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from petal.apps.cli import load_with_overrides, main
from petal.simulation import simulate
from petal.verification.differentiator import differentiator_check

BASE = ["simulation.control_period=0.001", 'gains.switching="implicit"',
        "simulation.sensing.position_noise=0.001"]
DIFFERENTIATOR = ['simulation.sensing.velocities="differentiator"',
                  "simulation.sensing.differentiator.lipschitz=300",
                  "simulation.sensing.differentiator.heading_lipschitz=5000"]
ACCEPTANCE = ["verify.reaching_band=50", "verify.reaching_slack=10"]


def paper(*sets):
    return load_with_overrides("sarkar-kar-3x3", [*BASE, *sets])


@pytest.mark.parametrize("sets, message", [
    (['simulation.sensing.velocities="differentiator"'],
     "simulation.sensing.differentiator.lipschitz: required"),
    ([*DIFFERENTIATOR, "simulation.sensing.differentiator.lambda0=0.9"],
     "simulation.sensing.differentiator.lambda0: 0.9 must exceed 1"),
    (["simulation.sensing.differentiator.lipschitz=3"], "only read with"),
    ([*DIFFERENTIATOR, "simulation.sensing.rate_noise=0.1"], "simulation.sensing.rate_noise"),
    (['simulation.sensing.velocities="guess"'], "simulation.sensing.velocities"),
    ([*DIFFERENTIATOR, "simulation.sensing.differentiator.lipschitz=-1"],
     "simulation.sensing.differentiator.lipschitz"),
    (['simulation.sensing.velocities="difference"', 'robot.interface="twist"'],
     "needs a torque robot"),
])
def test_bad_keys_are_one_line_exit_2(sets, message, capsys):
    args = ["simulate", "sarkar-kar-3x3", "--t-final", "0.01",
            *[a for s in [*BASE, *sets] for a in ("--set", s)]]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_measured_is_the_default_bit_for_bit():
    a = simulate(paper(), t_final=0.05, backend="c")
    b = simulate(paper('simulation.sensing.velocities="measured"'), t_final=0.05, backend="c")
    assert np.array_equal(a.U_samples, b.U_samples) and a.velocity_estimates is None


@pytest.mark.parametrize("sets", [
    DIFFERENTIATOR, ['simulation.sensing.velocities="difference"', "simulation.sensing.delay=2"],
    [*DIFFERENTIATOR, 'gains.switching="implicit-super-twisting"']])   # with the law's state
def test_both_backends_give_the_same_bits(sets):
    d = paper(*sets)
    a, c = (simulate(d, t_final=0.3, backend=b) for b in ("casadi", "c"))
    assert np.array_equal(a.U_samples, c.U_samples)
    assert np.array_equal(a.velocity_estimates, c.velocity_estimates)
    if d.gains.super_twisting:
        assert np.array_equal(a.integral_samples, c.integral_samples)
    assert np.abs(a.velocity_estimates).max() > 0.1


def test_the_difference_quotient_is_the_quotient_of_what_the_controller_saw():
    d = paper('simulation.sensing.velocities="difference"')
    r = simulate(d, t_final=0.05, backend="c")
    from petal.simulation.sampled import noise_table

    n = d.n_robots
    noise = noise_table(d.simulation.sensing, n, len(r.t_samples))
    idx = np.searchsorted(r.t, r.t_samples - 1e-12)
    X = r.X[idx] + noise[:, :2 * n]
    assert np.array_equal(r.velocity_estimates[1:, :2 * n], np.diff(X, axis=0) / 1e-3)


@pytest.fixture(scope="module")
def honest_run():
    return simulate(paper(*DIFFERENTIATOR, "simulation.sensing.differentiator.settle=0.5"),
                    t_final=1.5, backend="c")


def test_differentiator_error_passes_on_the_honest_run(honest_run):
    check = differentiator_check(honest_run)
    assert check.passed and 0.05 < check.value <= 1.0


def test_differentiator_error_is_informational_before_the_settle_time():
    run = simulate(paper(*DIFFERENTIATOR, "simulation.sensing.differentiator.settle=5"),
                   t_final=0.2, backend="c")
    check = differentiator_check(run)
    assert not check.required and check.value is None and "settle" in check.detail


def test_differentiator_error_fails_when_l_is_understated(honest_run):
    """Seeded fault: the design claims L = 30 m/s² (the run's robots accelerate at ~150)."""
    claimed = paper(*DIFFERENTIATOR[:1], "simulation.sensing.differentiator.lipschitz=30",
                    "simulation.sensing.differentiator.heading_lipschitz=5000")
    check = differentiator_check(dataclasses.replace(honest_run, design=claimed))
    assert not check.passed and check.value > 2


def test_differentiator_error_fails_when_the_loop_mis_steps_the_estimator():
    """Seeded fault: the loop ran the difference quotient where the design declares the
    differentiator (its velocities judged against the differentiator's bound)."""
    run = simulate(paper('simulation.sensing.velocities="difference"'), t_final=1.0,
                   backend="c")
    check = differentiator_check(dataclasses.replace(run, design=paper(*DIFFERENTIATOR)))
    assert not check.passed and check.value > 1


def test_sensing_replay_fails_when_the_loop_ran_halved_gains(honest_run):
    """Seeded fault: the loop's differentiator had half the design's L (k1, k2 halved and
    /√2). Its error stays inside the design's bound (measured: 0.97 of 3.5 m/s, the bound has
    its margin), so differentiator-error passes; sensing-replay, which steps the declared
    estimator, fails."""
    from petal.verification.sensing_replay import sensing_check

    weak = simulate(paper(*DIFFERENTIATOR[:1], "simulation.sensing.differentiator.lipschitz=150",
                          "simulation.sensing.differentiator.heading_lipschitz=2500"),
                    t_final=1.5, backend="c")
    judged = dataclasses.replace(weak, design=honest_run.design)
    assert differentiator_check(judged).passed
    replay = sensing_check(judged)
    assert not replay.passed and replay.value > 1e-3
    assert sensing_check(honest_run).passed


def test_acceptance_short(capsys):
    """The acceptance comparison cut to 3 s (the full 20 s run: docs/verification.md): with the
    same noise the differentiator's loop reaches intra and inter on time, the difference
    quotient's misses inter's closed form by more than verify.reaching_slack periods."""
    checks = "reaching-closed-form-intra,reaching-closed-form-inter"
    common = ["verify", "sarkar-kar-3x3", "--backend", "c", "--t-final", "3", "--quiet",
              "--only-checks", checks + ",differentiator-error"]
    sets = [a for s in [*BASE, *ACCEPTANCE] for a in ("--set", s)]
    assert main([*common, *sets, *[a for s in DIFFERENTIATOR for a in ("--set", s)]]) == 0
    common[-1] = checks
    assert main([*common, *sets, "--set", 'simulation.sensing.velocities="difference"']) == 1
    assert "FAILED: reaching-closed-form-inter" in capsys.readouterr().err


def _script(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_acceptance_full_run_is_the_documented_table():
    """scripts/velocity_estimates.py's 20 s runs: the differentiator's loop passes, the
    difference quotient's fails the reaching closed forms, the differentiator's error is within
    its bound, and docs/verification.md shows exactly this table."""
    from pathlib import Path

    script = _script("velocity_estimates")
    rows = {r["estimator"]: r for r in (script.row(name) for name in script.ESTIMATORS)}
    assert rows["measured"]["passed"] and rows["differentiator"]["passed"]
    assert {"reaching-closed-form-inter", "reaching-closed-form-centroid"} <= set(
        rows["difference"]["failed"])
    good, bad = rows["differentiator"], rows["difference"]
    assert good["velocity_error_max"] <= good["bound"] < bad["velocity_error_max"]
    assert good["formation_rms"] < bad["formation_rms"]
    doc = (Path(__file__).resolve().parents[2] / "docs" / "verification.md").read_text()
    assert script.markdown(list(rows.values())) in doc


@pytest.mark.slow
def test_the_bound_constants_are_what_the_calibration_measures():
    """scripts/differentiator_constants.py: the stated constants are the measured ones (as
    documented) times 1.5."""
    from petal.verification.differentiator import NOISE_CONSTANT, SAMPLING_CONSTANT

    mu_T, mu_eps = _script("differentiator_constants").measure()
    assert (round(mu_T, 3), round(mu_eps, 3)) == (0.5, 1.862)
    assert SAMPLING_CONSTANT >= 1.5 * mu_T - 1e-9 and NOISE_CONSTANT >= 1.5 * mu_eps - 0.01


def test_generated_folder_lists_the_differentiator(tmp_path):
    from petal.codegen import generate

    code = generate(paper(*DIFFERENTIATOR))
    folder = code.folder()
    readme = folder["README.md"].decode()
    assert f"{code.prefix}_differentiator_step" in readme
    assert f"{code.prefix}_differentiator.c" in folder["CMakeLists.txt"].decode()
    plain = generate(paper()).folder()
    assert "differentiator" not in plain["README.md"].decode()
