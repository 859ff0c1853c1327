"""A sweep's measuring library is compiled for this CPU (petal.host.native_flags); its runs
are the same bits as verify's -O2 build of the same code."""

import numpy as np
import pytest

import petal
from petal.host import native_flags
from petal.simulation import streamed
from petal.simulation.measuring_library import measuring_library


@pytest.mark.parametrize("name", ["sarkar-kar-3x3", "sarkar-kar-3x3-avoid"])
def test_the_tuned_build_measures_the_same_bits(name, monkeypatch):
    flags, cpu = native_flags()
    if not flags:
        pytest.skip("this compiler has no -march=native")   # a plain -O2 build then
    design = petal.load(name)
    plain = measuring_library(design, design.robots)
    tuned = measuring_library(design, design.robots, tuned=True)
    assert plain[0]._name != tuned[0]._name and cpu   # two libraries, the CPU in the key
    runs = {}
    for which, lib in (("plain", plain), ("tuned", tuned)):
        monkeypatch.setattr(streamed, "library_for", lambda design, robots, tuned, lib=lib: lib)
        runs[which] = streamed.measure_run(design, t_final=1.0)
    for field in ("trace", "probe_first", "probe_last", "pair_min", "x_final"):
        assert np.array_equal(getattr(runs["plain"], field), getattr(runs["tuned"], field))
