"""The fused stage of host builds (petal.codegen.stage): the same bits as output, controller and rhs
one after the other; none with a safety filter; its guards in the compiled library."""

import numpy as np

import petal
from petal.codegen.host import build
from petal.codegen.stage import has_stage, stage_function, stage_source
from petal.model.plant import build_plant
from petal.simulation.continuous import rk4_step

from ..conftest import make_design


def test_stage_is_the_three_functions_bit_for_bit(paper):
    plant = build_plant(paper.robots, paper.simulation.state, paper.torque_limits)
    stage = stage_function(paper, plant)
    assert stage.n_instructions() < (paper.controller.n_instructions()
                                     + plant.output.n_instructions()
                                     + plant.rhs.n_instructions())
    rng = np.random.default_rng(3)
    for _ in range(50):
        t, x = rng.uniform(0, 20), rng.normal(0, 5, plant.n_states)
        Y = plant.output(x)
        U = paper.controller(t, *Y)
        got = stage(t, x)
        assert np.array_equal(np.concatenate([np.array(v).ravel() for v in Y]),
                              np.array(got[0]).ravel())
        assert np.array_equal(np.array(U).ravel(), np.array(got[1]).ravel())
        assert np.array_equal(np.array(plant.rhs(x, U)).ravel(), np.array(got[2]).ravel())


def test_no_stage_with_a_safety_filter():
    design = petal.load("head-on")
    assert not has_stage(design)
    plant = build_plant(design.robots, design.simulation.state, design.torque_limits)
    text = stage_source(design, plant, "head_on", "double")
    assert "_stage(" not in text and text.rstrip().endswith("0\n};")


def test_compiled_stage_guards_and_states():
    design = make_design([3], simulation={"t_final": 0.2, "dt": 1e-3})
    lib = build(design)
    x0 = np.linspace(-1, 1, lib.plant.n_states)
    _, x = lib.run(x0, 1e-3, 50)
    ref = np.asarray(x0, float)
    step = rk4_step(design.controller, lib.plant, 1e-3)   # the CasADi backend's step
    for k in range(50):
        ref = np.array(step(ref, k * 1e-3)[0]).ravel()
    assert np.array_equal(x, ref)
    bad = x0.copy()
    bad[0] = np.nan
    chunks, _ = lib.run(bad, 1e-3, 5, stop_on_nonfinite=True)
    assert sum(len(c["X"]) for c in chunks) == 0
