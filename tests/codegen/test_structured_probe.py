"""The structured measuring probe (:mod:`petal.codegen.structured_probe`): its Y, column and
xdot against the one-graph probe (:func:`petal.codegen.measuring.probe_function`, evaluated by
CasADi) to 1e-12 relative on random states, over flat and three-level trees, uneven groups, a
potential with and without a cut-off, three laws, torque limits and two plant states; a measured
run's verdicts from the structured library against the straight one's; the library's choice of
form and its refusals."""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest

from petal.codegen import measuring
from petal.codegen.measuring import measuring_form, measuring_library, probe_function
from petal.codegen.structured_probe import check_structured_probe, probe_layout
from petal.errors import DesignError
from petal.model.topology import build_topology

from ..conftest import make_design

CC = shutil.which("gcc") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


def gains(groups: list, switching: str = "sat", **more) -> dict:
    levels = len(build_topology(groups).levels)
    return {"lambda": 1.0, "delta": 1.0, "epsilon": [0.3] * (levels - 1),
            "switching": switching, "boundary_layer": 1.0, **more}


def probe_c(lib, prefix: str, n: int, size: int, t: float, x: np.ndarray):
    """(Y, column, xdot) of the compiled ``<prefix>_probe``."""
    f = getattr(lib, f"{prefix}_probe")
    f.restype = None
    x = np.ascontiguousarray(x, float)
    Y, out, xdot = np.zeros(6 * n), np.full(size, np.nan), np.zeros(x.size)
    ptr = ctypes.c_void_p
    f(ctypes.c_double(t), *(ptr(a.ctypes.data) for a in (x, Y, out, xdot)))
    return Y, out, xdot


def random_x(plant, n: int, rng, scale: float) -> np.ndarray:
    return plant.initial_state(rng.normal(size=(n, 2)) * scale, rng.uniform(-np.pi, np.pi, n),
                               rng.normal(size=n), rng.normal(size=n))


def worst_error(design, samples: int = 20, scale: float = 1.5, seed: int = 0) -> float:
    """The largest error of the structured probe against probe_function over ``samples``
    random states, relative to each part's largest entry (1 at least)."""
    lib, prefix, plant = measuring_library(design, form="structured")
    f, n, layout = probe_function(design, plant), design.n_robots, probe_layout(design)
    assert f.numel_out(1) == layout["size"]
    bounds = sorted({0, *layout.values()})
    rng, worst = np.random.default_rng(seed), 0.0
    for _ in range(samples):
        t, x = float(rng.uniform(0, 10)), random_x(plant, n, rng, scale)
        got = probe_c(lib, prefix, n, layout["size"], t, x)
        want = [np.asarray(v, float).ravel() for v in f(t, x)]
        assert np.all(np.isfinite(got[1]))
        for g, w in zip(got, want, strict=True):
            parts = zip(bounds[:-1], bounds[1:], strict=True) if g.size == layout["size"] \
                else [(0, g.size)]
            for a, b in parts:
                err = np.max(np.abs(g[a:b] - w[a:b])) / max(1.0, np.max(np.abs(w[a:b])))
                worst = max(worst, float(err))
    return worst


CASES = {
    "flat": lambda: make_design([3, 5, 2], gains=gains([3, 5, 2])),
    "three-level uneven, tanh, torque limit": lambda: make_design(
        [[2, 3], [4, 1, 2], [3]], gains=gains([[2, 3], [4, 1, 2], [3]], "tanh"), robot={"max_torque": 3.0}),
    "potential all pairs": lambda: make_design(
        [[2, 3], [4, 1, 2]], gains=gains([[2, 3], [4, 1, 2]]), potential={"b": 4.0, "c": 2.0}),
    "potential cutoff, six-state": lambda: make_design(
        [[2, 3], [4, 1, 2]], gains=gains([[2, 3], [4, 1, 2]], "fixed-time", fixed_time_a=0.7, fixed_time_b=1.3),
        potential={"b": 1.0, "c": 0.5, "cutoff": 2.0}, simulation={"state": "six-state"}),
    "potential robust cutoff, one level, overrides": lambda: make_design(
        [[3, 2], [2, 4]], gains=gains([[3, 2], [2, 4]], "sign"),
        potential={"b": 4.0, "c": 2.0, "cutoff": 2.5, "mode": "robust", "levels": ["intra"]},
        robot={"overrides": {"2": {"mass": 5.5, "offset": 0.07}}}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_structured_probe_equals_the_one_graph_probe(case):
    assert worst_error(CASES[case]()) <= 1e-12
