"""A measured run (petal.simulation.measured, runtime/petal_measure.c) against petal verify of
the same run: the same states bit for bit, every column of the row to rounding."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from petal.codegen.measuring import library_for
from petal.design import InitialState
from petal.simulation.loop import simulate
from petal.simulation.measured import measure_run, supported
from petal.sweeps.measure import run_checks
from petal.sweeps.measured_rows import outcome_of_measures, run_measured
from petal.verification import verifier

from ..conftest import make_design
from .real import FAST, perturbed, random_start, small_design


def differences(streamed, verified, rtol=1e-9, atol=1e-12) -> list[str]:
    """What differs between two RunOutcomes: figures to rounding, checks and verdict exactly."""
    bad = []
    if streamed.figures.keys() != verified.figures.keys():
        bad.append(f"columns {sorted(set(streamed.figures) ^ set(verified.figures))}")
    for name, value in verified.figures.items():
        got = streamed.figures.get(name)
        if (got is None) != (value is None):
            bad.append(f"{name}: {got} for {value}")
        elif value is not None and not np.isclose(got, value, rtol=rtol, atol=atol):
            bad.append(f"{name}: {got} != {value}")
    if streamed.checks != verified.checks:
        bad.append(f"checks {streamed.checks} != {verified.checks}")
    if streamed.passed != verified.passed:
        bad.append("passed")
    return bad


def _cases():
    gains = FAST["gains"]
    return {
        "sign": small_design(),
        "sat-potential-every-3": small_design(
            gains={**gains, "switching": "sat", "boundary_layer": 0.05},
            potential={"b": 4.0, "c": 2.0}, simulation={"record_every": 3}),
        "tanh-robust-limits": small_design(
            gains={**gains, "switching": "tanh", "boundary_layer": 0.05},
            potential={"b": 4.0, "c": 2.0, "mode": "robust", "levels": ["intra"]},
            robot={"max_torque": 0.6},
            verify={"max_torque": 0.5, "checks": ["collision", "reaching-order",
                                                  "saturation", "peak-torque"]}),
        "three-levels": make_design([[2, 2], [2, 2]], seed=3, simulation=FAST["simulation"],
                                    gains={"epsilon": [0.3, 0.3, 0.3], "lambda": 2.0,
                                           "delta": [2.0, 1.0, 1.0, 1.0]}),
    }


CASES = _cases()


@pytest.fixture(scope="module")
def outcomes():
    """Per case: (measured, streamed row, verify's row) from a random start; the first case's
    plant differs from the model (the others reuse the nominal plant's builds)."""
    out = {}
    for name, design in CASES.items():
        robots = perturbed(design) if name == "sign" else None
        start = random_start(design, seed=7)
        with pytest.MonkeyPatch.context() as mp:   # what both compute: a measured run keeps
            mp.setattr(verifier, "consistency_checks", lambda run: [])   # no records to replay
            recorded = run_checks(design, robots, start)
        out[name] = (measure_run(design, robots, start), run_measured(design, robots, start),
                     recorded)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_every_column_equals_verify(outcomes, name):
    _, streamed, verified = outcomes[name]
    assert differences(streamed, verified) == []


def test_the_cases_exercise_both_verdicts_of_the_checks(outcomes):
    results = [v for _, _, row in outcomes.values() for v in row.checks.values()]
    assert True in results and False in results
    saturation = outcomes["tanh-robust-limits"][2].checks
    assert {"saturation", "peak-torque", "potential-rate-margin-intra"} <= set(saturation)
    assert any(name.startswith("potential-") for name in outcomes["sat-potential-every-3"][2]
               .checks)


@pytest.mark.parametrize("name", ["sign", "sat-potential-every-3"])
def test_the_measured_states_are_the_stepper_s_bit_for_bit(outcomes, name):
    design = CASES[name]
    measured = outcomes[name][0]
    run = simulate(design, backend="c", plant_robots=perturbed(design) if name == "sign" else None,
                   initial=random_start(design, seed=7))
    assert np.array_equal(measured.x_final, run.x_final)
    assert np.array_equal(measured.t, run.t)
    assert np.array_equal(measured.outputs_last[:2 * design.n_robots], run.X[-1])


def test_a_band_exit_one_sample_late_is_caught(outcomes):
    """A seeded fault: each component's last sample above its band shifted by one."""
    design = CASES["sign"]
    measured, _, verified = outcomes["sign"]
    late = dataclasses.replace(measured, last_above=measured.last_above + 1)
    found = differences(outcome_of_measures(design, late), verified)
    assert any(line.startswith("intra.reaching_error_dt") for line in found)


def test_a_level_reaching_one_sample_late_is_caught(outcomes):
    """A seeded fault: the trace's max|s_k| delayed by one sample (the level's band exit)."""
    design = CASES["three-levels"]
    measured, _, verified = outcomes["three-levels"]
    trace = measured.trace.copy()
    trace[1:, :, 0] = trace[:-1, :, 0]
    late = dataclasses.replace(measured, trace=trace)
    found = differences(outcome_of_measures(design, late), verified)
    assert any(".reaching_time" in line for line in found)


def test_sampled_runs_are_verify_s_own():
    design = small_design(simulation={"control_period": 0.01})
    assert not supported(design) and supported(small_design())
    assert differences(run_measured(design, None, None), run_checks(design, None, None)) == []


def test_a_diverged_start_is_left_to_verify():
    design = small_design()
    n = design.n_robots
    far = InitialState(np.full((n, 2), 2e6), np.zeros(n), np.zeros(n), np.zeros(n))
    assert measure_run(design, None, far) is None


def test_varying_verify_keys_reuses_the_loaded_library():
    design = small_design()
    other = design.replace_source("verify", settle_tol=0.02)
    robots = tuple(design.robots)
    assert library_for(design, robots) is library_for(other, robots)
    assert library_for(design, robots) is not library_for(design, perturbed(design))


def test_a_safety_filtered_run_is_verify_s_own():
    """The barrier and deadlock figures need the whole run: a design with the filter is not
    measured while integrating (its rows come from verify)."""
    design = small_design()
    assert supported(design)
    filtered = make_design([2, 2], **FAST, safety={"method": "cbf"})
    assert not supported(filtered)


def test_runs_sharing_a_loop_keep_the_close_pairs_of_the_largest_min_distance():
    """Runs differing only in ``verify.min_distance`` share one measuring loop (the loop key
    leaves ``[verify]`` out); its radius R must cover the largest limit, or a run whose limit
    lies beyond the first run's R had pairs below its limit left unrecorded (ValueError from
    the closest-pairs listing). Each run is still judged against its own limit, as verify
    recording it."""
    from petal.sweeps.measured_rows import run_measured_many

    design = small_design()
    start = random_start(design, seed=7)
    far = design.replace_source("verify", min_distance=50.0)   # beyond every pair's distance
    rows = run_measured_many([(design, None, start), (far, None, start)])
    for run_design, row in zip((design, far), rows, strict=True):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(verifier, "consistency_checks", lambda run: [])
            recorded = run_checks(run_design, None, start)
        assert differences(row, recorded) == []
    assert rows[0].checks != rows[1].checks   # the far limit fails min-distance
