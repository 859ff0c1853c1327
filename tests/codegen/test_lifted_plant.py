"""The lifted plant (petal.codegen.lifted_plant): constants as runtime inputs give the bits of the
plant compiled with them, so a model-mismatch sweep compiles one library."""

import dataclasses

import numpy as np
import pytest

import petal
from petal.codegen import measuring as measuring_library
from petal.codegen.lifted_plant import lifted_for, lifted_plant
from petal.model.plant import build_plant
from petal.simulation import measured


def perturbed(robots, seed, fields=("mass", "inertia", "offset", "axle", "wheel_radius")):
    rng = np.random.default_rng(seed)
    return tuple(dataclasses.replace(r, **{f: getattr(r, f) * (1 + rng.uniform(-0.2, 0.2))
                                           for f in fields}) for r in robots)


def bits(v) -> np.ndarray:
    return np.asarray(v, float).ravel().view(np.int64)


@pytest.mark.parametrize("state, limits", [("constraint-exact", ()),
                                           ("six-state", (1.5,) * 9),
                                           ("wheel-axis", ())])
def test_lifted_plant_is_the_compiled_plant_bit_for_bit(state, limits):
    model = petal.load("sarkar-kar-3x3").robots
    robots = perturbed(model, 3)
    folded = build_plant(robots, state, limits)
    lifted = lifted_for(model, state, limits, robots)
    assert lifted is not None and lifted.robots == robots
    assert lifted.n_states == folded.n_states + len(lifted.constants)
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, U = rng.normal(size=folded.n_states) * 3, rng.normal(size=18) * 2
        x_aug = np.concatenate([x, lifted.constants])
        xdot = np.array(lifted.rhs(x_aug, U)).ravel()
        assert np.array_equal(bits(xdot[:len(x)]), bits(folded.rhs(x, U)))
        assert not np.any(xdot[len(x):])          # the constants do not move
        for a, b in zip(lifted.output(x_aug), folded.output(x), strict=True):
            assert np.array_equal(bits(a), bits(b))
    # initial_state carries the constants; the offsets the probe reads are the robots'
    x0 = lifted.initial_state(np.ones((9, 2)), np.zeros(9), np.ones(9), np.zeros(9))
    assert np.array_equal(x0[folded.n_states:], lifted.constants)
    assert [x0[i] for i in lifted.offset_entries] == [r.offset for r in robots]


def test_a_plant_that_folds_to_another_structure_is_not_lifted():
    """I = 1 makes CasADi drop a multiplication by 1: that plant must be compiled itself."""
    model = petal.load("sarkar-kar-3x3").robots
    unit = tuple(dataclasses.replace(r, inertia=1.0) for r in model)
    other = tuple(dataclasses.replace(r, inertia=0.5) for r in model)
    assert lifted_for(unit, "constraint-exact", (), other) is None
    assert lifted_for(other, "constraint-exact", (), unit) is None
    assert lifted_for(other, "constraint-exact", (), other) is not None


def test_the_lifted_plant_of_itself_keeps_its_constants():
    plant = build_plant(petal.load("sarkar-kar-3x3").robots)
    lifted = lifted_plant(plant)
    assert len(lifted.constants) > 9 and lifted.constants[-9:] == (0.1,) * 9


def test_a_mismatch_run_measures_on_one_library_with_the_compiled_plants_bits(monkeypatch):
    """Three plants, one build; each run's measures equal those of its own compiled plant."""
    design = petal.load("sarkar-kar-3x3")
    built = []
    real = measuring_library.measuring_library
    monkeypatch.setattr(measuring_library, "measuring_library",
                        lambda *a, **k: built.append(k.get("lifted", False)) or real(*a, **k))
    monkeypatch.setattr(measuring_library, "_BUILDS", {})
    for seed in (1, 2):
        robots = perturbed(design.robots, seed, ("mass", "inertia", "offset"))
        lifted = measured.measure_run(design, robots, t_final=1.0)
        compiled = measured.measure_run(design, robots, t_final=1.0, remembered=False)
        assert lifted is not None and compiled is not None
        for field in ("trace", "probe_first", "probe_last", "outputs_last"):
            assert np.array_equal(getattr(lifted, field), getattr(compiled, field)), field
        for field in ("i", "j", "distance", "at"):
            assert np.array_equal(getattr(lifted.pairs, field), getattr(compiled.pairs, field))
        assert np.array_equal(lifted.x_final, compiled.x_final)
    assert sum(built) == 1    # the lifted library, once (besides the compiled replays)


@pytest.mark.parametrize("sets", [[], ["simulation.control_period=0.002"]])
def test_host_builds_of_other_plants_share_the_lifted_library(sets):
    """The compiled backend runs a mismatched plant (continuous and sampled-data) on the
    model's lifted plant: one library for every plant, the CasADi backend's states bit for
    bit (the CasADi backend folds each plant's constants, as its own compiled plant would)."""
    from petal.apps.cli import load_with_overrides
    from petal.codegen.host import build
    from petal.simulation import simulate

    design = load_with_overrides("sarkar-kar-3x3", ["simulation.dt=0.001", *sets])
    libs = set()
    for seed in (4, 5):
        robots = perturbed(design.robots, seed, ("mass", "inertia", "offset"))
        libs.add(str(build(design, plant_robots=robots).path))
        c = simulate(design, t_final=0.5, plant_robots=robots, backend="c")
        py = simulate(design, t_final=0.5, plant_robots=robots, backend="casadi")
        for field in ("X", "Xdot", "theta", "U", "x_final"):
            assert np.array_equal(getattr(c, field), getattr(py, field)), field
    assert len(libs) == 1


def test_the_lifted_graphs_constants_are_the_plants_constant_uses():
    from petal.codegen.lifted_plant import constant_uses

    plant = build_plant(perturbed(petal.load("sarkar-kar-3x3").robots, 8), "six-state",
                        (2.0,) * 9)
    lifted = lifted_plant(plant)
    uses = constant_uses(plant.output)[1] + constant_uses(plant.rhs)[1]
    scales = tuple(c for r in plant.robots for c in r.traction_scales)
    assert lifted.constants == (*uses, *scales, *(r.offset for r in plant.robots))
    x = np.concatenate([np.zeros(plant.n_states), lifted.constants])
    assert [tuple(s) for s in lifted.traction_scales(x)] == [r.traction_scales
                                                             for r in plant.robots]
