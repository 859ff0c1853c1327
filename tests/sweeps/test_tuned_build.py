"""A large sweep's measuring library is compiled for this CPU (petal.native.compiler.native_flags)
and measures four runs at once (petal.codegen.lanes); its runs are the same bits as verify's -O2
build of the same code measuring each run alone."""

import dataclasses

import numpy as np
import pytest

import petal
from petal.codegen.measuring import measuring_library
from petal.native.compiler import native_flags
from petal.simulation import measured

from .real import random_start, small_design

DESIGNS = {"paper": lambda: petal.load("sarkar-kar-3x3"),
           "small-with-potential": lambda: small_design(potential={"b": 4.0, "c": 2.0})}


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_the_tuned_build_on_lanes_measures_the_same_bits(name, monkeypatch):
    flags, cpu = native_flags()
    if not flags:
        pytest.skip("this compiler has no -march=native")   # a plain -O2 build then
    design = DESIGNS[name]()
    plain = measuring_library(design, design.robots)
    tuned = measuring_library(design, design.robots, tuned=True, lanes=True)
    assert plain[0]._name != tuned[0]._name and cpu   # two libraries, the CPU in the key
    starts = [(None, random_start(design, seed)) for seed in range(4)]
    monkeypatch.setattr(measured, "library_for", lambda *args, **kw: plain)
    alone = [measured.measure_run(design, None, start, t_final=1.0) for _, start in starts]
    monkeypatch.setattr(measured, "library_for", lambda *args, **kw: tuned)
    lanes_ran = []
    real = measured._measure_lanes
    monkeypatch.setattr(measured, "_measure_lanes",
                        lambda loop, chunk: lanes_ran.append(1) or real(loop, chunk))
    together = dict(measured.measure_runs(design, starts, t_final=1.0, tuned=True,
                                         lanes=True))
    assert lanes_ran
    for k, a in enumerate(alone):
        b = together[k]
        for field in dataclasses.fields(a):
            va, vb = getattr(a, field.name), getattr(b, field.name)
            assert (np.array_equal(va, vb) if isinstance(va, np.ndarray) else va == vb), field
