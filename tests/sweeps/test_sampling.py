"""What run i draws: reproducible alone, independent of N, in the documented order."""

import math

import numpy as np
import pytest

from petal.design.sweep import SweepSpec, parse_sweep
from petal.errors import DesignError
from petal.sweeps import run_inputs
from petal.sweeps.sampling import SENSING_SEED_KEY, draw_run_inputs

from .fakes import Box, Simulation, is_design_key, make_design

VARY = {"gains.delta": {"uniform": [0.5, 1.5]}, "gains.switching": {"choice": ["sign", "sat"]},
        "simulation.control_period": [0.001, 0.002, 0.005], "plant.mass": {"normal": [0, 0.1]},
        "plant.axle": [0.0, 0.2]}


def spec(runs=50, seed=11, vary=VARY):
    return parse_sweep({"runs": runs, "seed": seed, "vary": vary}, make_design().source,
                       is_design_key)


def same(a, b):
    return (a.seed == b.seed and a.values == b.values and a.plant_errors == b.plant_errors
            and np.array_equal(a.positions, b.positions)
            and np.array_equal(a.headings, b.headings) and a.sensing_seed == b.sensing_seed)


def test_run_i_alone_is_independent_of_n():
    design = make_design()
    a = run_inputs(design, spec(runs=50), 37)
    b = run_inputs(design, spec(runs=1_000_000), 37)
    assert same(a, b)
    assert same(a, run_inputs(design, spec(runs=50), 37))
    assert not same(a, run_inputs(design, spec(runs=50), 36))
    assert not same(a, run_inputs(design, spec(seed=12), 37))


def test_run_i_uses_child_i_of_one_seed_sequence():
    design = make_design()
    child = np.random.SeedSequence(11).spawn(50)[37]
    rng = np.random.default_rng(child)
    inputs = run_inputs(design, spec(), 37)
    assert inputs.seed == int(child.generate_state(1, np.uint64)[0]) >> 1
    # the documented order: design keys (sorted), plant errors, positions, headings, sensing
    delta = rng.uniform(0.5, 1.5)
    switching = ("sign", "sat")[int(rng.integers(0, 2))]
    mass = rng.normal(0, 0.1, 4)
    u = rng.random((4, 2))
    headings = rng.uniform(-math.pi, math.pi, 4)
    assert inputs.values == (("gains.delta", delta), ("gains.switching", switching),
                             ("simulation.control_period", (0.001, 0.002, 0.005)[37 % 3]))
    assert inputs.plant_errors == (("plant.axle", (0.2,) * 4), ("plant.mass", tuple(mass)))
    np.testing.assert_array_equal(inputs.positions, [5.0, -3.0] + (u - 0.5) * 40.0)
    np.testing.assert_array_equal(inputs.headings, headings)
    assert inputs.sensing_seed == int(rng.integers(0, 2**63, dtype=np.int64))


def test_key_order_in_the_file_does_not_change_the_draws():
    design = make_design()
    reordered = dict(reversed(list(VARY.items())))
    assert same(run_inputs(design, spec(vary=reordered), 5), run_inputs(design, spec(), 5))


def test_seeds_are_distinct_and_fit_in_int64():
    design = make_design()
    seeds = [draw_run_inputs(design, SweepSpec(), i).seed for i in range(3000)]
    assert len(set(seeds)) == len(seeds) and 0 <= min(seeds) and max(seeds) < 2**63


def test_default_initial_state_is_uniform_in_a_40_m_box_on_the_centroid():
    design = make_design(n=6, centre=(100.0, -50.0))
    positions = np.vstack([draw_run_inputs(design, SweepSpec(), i).positions for i in range(500)])
    headings = np.concatenate([draw_run_inputs(design, SweepSpec(), i).headings
                               for i in range(500)])
    assert np.all(np.abs(positions - [100.0, -50.0]) <= 20.0)
    assert np.allclose(positions.mean(axis=0), [100.0, -50.0], atol=0.5)
    assert positions.min(axis=0)[0] < 80.5 and positions.max(axis=0)[0] > 119.5
    assert headings.min() > -math.pi and headings.max() <= math.pi
    state = draw_run_inputs(design, SweepSpec(), 0).initial_state()
    assert np.all(state.speeds == 0) and np.all(state.turn_rates == 0)


def test_box_from_the_design():
    design = make_design(box=(2.0, 8.0))
    p = np.vstack([draw_run_inputs(design, SweepSpec(), i).positions for i in range(200)])
    assert np.abs(p[:, 0] - 5.0).max() <= 1.0 < np.abs(p[:, 1] + 3.0).max() <= 4.0
    import dataclasses
    boxed = dataclasses.replace(make_design(), simulation=Simulation(Box((4.0, 4.0))))
    p = np.vstack([draw_run_inputs(boxed, SweepSpec(), i).positions for i in range(200)])
    assert np.abs(p - [5.0, -3.0]).max() <= 2.0


def test_plant_errors_scale_the_plant_not_the_controller():
    design = make_design()
    inputs = run_inputs(design, spec(), 3)
    robots = inputs.plant_robots(design)
    mass = dict(inputs.plant_errors)["plant.mass"]
    for j, robot in enumerate(robots):
        assert robot.mass == pytest.approx(4.0 * (1 + mass[j]))
        assert robot.axle == pytest.approx(0.3 * 1.2)
        assert robot.inertia == 0.5
    assert all(r.mass == 4.0 for r in design.robots)
    columns = inputs.columns()
    assert columns["plant.mass[2]"] == mass[2] and "plant.axle[3]" in columns
    assert "gains.delta" in columns and columns["run"] == 3


def test_an_impossible_plant_error_names_the_run_and_robot():
    design = make_design()
    s = parse_sweep({"vary": {"plant.mass": {"normal": [0.0, 0.6]}}}, design.source,
                    is_design_key)
    for i in range(100):
        inputs = run_inputs(design, s, i)
        if min(dict(inputs.plant_errors)["plant.mass"]) <= -1:
            with pytest.raises(DesignError, match=rf"^sweep run {i}: plant.mass\[\d\] = "):
                inputs.plant_robots(design)
            break
    else:
        pytest.fail("no draw below -1")


def test_sensing_seed_only_when_the_design_senses():
    quiet = make_design()
    assert SENSING_SEED_KEY not in draw_run_inputs(quiet, SweepSpec(), 0).overrides(quiet)
    noisy = make_design(source_extra={"simulation": {"sensing": {"position_noise": 0.01}}})
    a, b = (draw_run_inputs(noisy, SweepSpec(), i) for i in (0, 1))
    assert a.overrides(noisy)[SENSING_SEED_KEY] != b.overrides(noisy)[SENSING_SEED_KEY]
    varied = parse_sweep({"vary": {"simulation.sensing.position_noise": [0.0, 0.1]}},
                         quiet.source, is_design_key)
    assert SENSING_SEED_KEY in draw_run_inputs(quiet, varied, 0).overrides(quiet)


def test_bad_run_numbers():
    with pytest.raises(DesignError, match="sweep run -1"):
        draw_run_inputs(make_design(), SweepSpec(), -1)


def _inside_and_apart(design, positions):
    from petal.law.filtered_law import barrier_spec_of

    spec = barrier_spec_of(design)
    x_min, x_max, y_min, y_max = design.safety.boundary
    for i, (x, y) in enumerate(positions):
        r = design.robots[i].radius
        assert x_min + r < x < x_max - r and y_min + r < y < y_max - r, (i, x, y)
        for j in range(i):
            assert np.linalg.norm(positions[i] - positions[j]) > spec.pair_distance(i, j)


def test_a_design_with_walls_starts_inside_them_with_every_pair_apart():
    """The sweep's box (40 m by default) is far larger than robotarium-9's 3.2 m × 2 m arena: its
    runs start inside the walls, pairs more than D apart, every run its own draw; so do verify's
    extra starts and a seeded [simulation.initial]."""
    from petal.design import load
    from petal.design.loader import load_with_overrides
    from petal.simulation.initial import start_states

    design = load("robotarium-9")
    spec = SweepSpec(runs=8, seed=3)
    starts = [draw_run_inputs(design, spec, i).positions for i in range(8)]
    for positions in starts:
        _inside_and_apart(design, np.asarray(positions))
    assert len({np.asarray(p).tobytes() for p in starts}) == 8
    seeded = load_with_overrides("robotarium-9", [
        "simulation.initial={seed = 5, box = [40.0, 40.0]}", "verify.initial_states=3"])
    for state in start_states(seeded, 3)[1]:
        _inside_and_apart(seeded, state.positions)


def test_a_team_that_does_not_fit_its_walls_is_one_line():
    from petal.design.loader import load_with_overrides

    with pytest.raises(DesignError, match="do not fit inside the safety boundary"):
        load_with_overrides("robotarium-9", ["safety.boundary=[-0.4, 0.4, -0.4, 0.4]",
                                             "simulation.initial={seed = 1, box = [2.0, 2.0]}"])
