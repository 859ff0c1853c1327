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
from petal.model.plant import build_plant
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


def team(groups: list, switching: str = "sat", extra: dict | None = None, **sections):
    """A design of ``groups`` with a ``switching`` law (``extra`` gains) and ``sections``."""
    return make_design(groups, gains=gains(groups, switching, **(extra or {})), **sections)


TWO = [[2, 3], [4, 1, 2]]
CASES = {
    "flat": lambda: team([3, 5, 2]),
    "three-level uneven, tanh, torque limit": lambda: team(
        [[2, 3], [4, 1, 2], [3]], "tanh", robot={"max_torque": 3.0}),
    "potential all pairs": lambda: team(TWO, potential={"b": 4.0, "c": 2.0}),
    "potential cutoff, six-state": lambda: team(
        TWO, "fixed-time", {"fixed_time_a": 0.7, "fixed_time_b": 1.3},
        potential={"b": 1.0, "c": 0.5, "cutoff": 2.0}, simulation={"state": "six-state"}),
    "potential robust cutoff, one level, overrides": lambda: team(
        [[3, 2], [2, 4]], "sign",
        potential={"b": 4.0, "c": 2.0, "cutoff": 2.5, "mode": "robust", "levels": ["intra"]},
        robot={"overrides": {"2": {"mass": 5.5, "offset": 0.07}}}),
    "custom rows, wheel-axis, actuator lag": lambda: team(
        [[2, 3], [3, 1, 2]], "tanh",
        topology={"groups": [[2, 3], [3, 1, 2]], "transform": "custom",
                  "custom": {"root": [[0.5, -0.5]], "1": [[0.75, -0.75]]}},
        robot={"actuator_lag": 0.02, "max_torque": 3.0}, simulation={"state": "wheel-axis"}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_structured_probe_equals_the_one_graph_probe(case):
    assert worst_error(CASES[case]()) <= 1e-12


def test_a_wrong_probe_is_seen():
    """The comparison fails where it should: a structured library of another design."""
    a = CASES["flat"]()
    b = make_design([3, 5, 2], seed=1, gains=gains([3, 5, 2]))   # other slots
    lib, prefix, plant = measuring_library(b, form="structured")
    layout = probe_layout(a)
    x = random_x(plant, a.n_robots, np.random.default_rng(0), 1.5)
    got = probe_c(lib, prefix, a.n_robots, layout["size"], 0.5, x)[1]
    want = np.asarray(probe_function(a, plant)(0.5, x)[1], float).ravel()
    assert np.max(np.abs(got - want)) > 1e-3


def test_the_form_of_a_measuring_library(monkeypatch):
    """auto: straight below STRUCTURED_FROM robots and where the structured probe does not
    carry the design, structured from it; structured asked of what it does not carry: one
    line naming the key."""
    from petal.codegen.host import HOST_STRUCTURED_FROM

    assert measuring.STRUCTURED_FROM == HOST_STRUCTURED_FROM == 30
    big, small = team([[10] * 3]), team([[10, 10, 9]])
    assert (big.n_robots, small.n_robots) == (30, 29)
    plant = build_plant(big.robots, big.simulation.state, big.torque_limits)
    assert measuring_form(big, plant) == "structured"
    assert measuring_form(small, None) == "straight"
    monkeypatch.setattr(measuring, "STRUCTURED_FROM", 10)
    for key, design in (("requirements", team([[3, 4], [5]], requirements={
                            "r": "always(max_speed <= 1)"})),
                        ("robot.interface", team([[3, 4], [5]], robot={"interface": "twist"})),
                        ("safety.method", team([[3, 4], [5]], safety={"method": "cbf"}))):
        assert measuring_form(design, None) == "straight"
        with pytest.raises(DesignError) as refused:
            check_structured_probe(design)
        assert str(refused.value).startswith(key) and "\n" not in str(refused.value)


def measured(design, monkeypatch, structured: bool):
    """verify's report of ``design`` on the measured loop of the structured library (or the
    straight one), the form each library was built in checked."""
    from petal.verification import verify

    chosen, choose = [], measuring.measuring_form

    def spy(*args, **kwargs):
        chosen.append(choose(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(measuring, "measuring_form", spy)
    monkeypatch.setattr(measuring, "STRUCTURED_FROM", 10 if structured else 10 ** 9)
    measuring._BUILDS.clear()
    report = verify(design, backend="c", record=False, t_final=2.0)
    assert chosen and set(chosen) == {"structured" if structured else "straight"}
    return report


def test_a_measured_run_gives_the_same_verdicts(monkeypatch):
    """A 14-robot three-level team with a cut-off potential verified on the measured loop of
    each library: the same verdicts, the figures to rounding (small: the straight library's
    one-graph stage and probe with a potential take minutes to compile from 40 robots)."""
    groups = [[3, 4], [2, 5]]
    design = team(groups, potential={"b": 1.0, "c": 0.5, "cutoff": 2.0},
                  robot={"max_torque": 5.0})
    assert design.n_robots == 14
    straight, structured = (measured(design, monkeypatch, s) for s in (False, True))
    assert [c.name for c in straight.checks] == [c.name for c in structured.checks]
    assert [c.passed for c in straight.checks] == [c.passed for c in structured.checks]
    for a, b in zip(straight.checks, structured.checks, strict=True):
        if a.value is not None:
            assert b.value == pytest.approx(a.value, rel=1e-9, abs=1e-12), a.name
    assert structured.min_distance == pytest.approx(straight.min_distance, rel=1e-12)
    assert structured.peak_torque == pytest.approx(straight.peak_torque, rel=1e-12)
    assert structured.min_distance_pair == straight.min_distance_pair


SANITIZED = r"""
#include <math.h>
#include <stdio.h>
#include "petal_measure.h"
void PREFIX_probe(petal_real t, const petal_real x[], petal_real Y[], petal_real out[],
                  petal_real xdot[]);
int main(void) {
  static petal_real x[NS], Y[6 * NR], out[SIZE], xdot[NS];
  int i, k;
  for (k = 0; k < 3; ++k) {
    for (i = 0; i < NS; ++i) x[i] = 0.3 * (double)((i * 7 + k * 3) % 11) - 1.5;
    PREFIX_probe(0.25 * k, x, Y, out, xdot);
    for (i = 0; i < SIZE; ++i) if (!isfinite(out[i])) return 1;
    for (i = 0; i < NS; ++i) if (!isfinite(xdot[i])) return 2;
  }
  puts("ok");
  return 0;
}
"""


@pytest.mark.parametrize("case", ["potential cutoff, six-state", "potential all pairs",
                                  "custom rows, wheel-axis, actuator lag"])
def test_strict_flags_and_sanitizers(case, tmp_path):
    """The probe with the structured controller and plant under -std=c99 -Wall -Wextra
    -Werror -pedantic and ASan/UBSan: no finding, finite outputs."""
    import subprocess

    from petal.codegen import CodegenOptions, generate
    from petal.codegen.structured_probe import structured_probe_source
    from petal.native.runtime_files import runtime_dir

    from .conftest import CFLAGS, SANITIZE

    design = CASES[case]()
    plant = build_plant(design.robots, design.simulation.state,
                                                         design.torque_limits)
    code = generate(design, CodegenOptions(precision="double", form="structured"), plant=plant)
    code.write(tmp_path)
    p = code.prefix
    (tmp_path / f"{p}_probe.c").write_text(structured_probe_source(design, p, plant))
    harness = SANITIZED.replace("PREFIX", p)
    (tmp_path / "harness.c").write_text(harness)
    defines = [f"-DNS={plant.n_states}", f"-DNR={design.n_robots}",
               f"-DSIZE={probe_layout(design)['size']}"]
    rt = runtime_dir()
    built = subprocess.run([CC, *CFLAGS, *SANITIZE, *defines, f"-I{rt}", f"-I{tmp_path}",
                            *(str(tmp_path / f) for f in ("harness.c", f"{p}.c",
                                                          f"{p}_probe.c")),
                            "-lm", "-o", str(tmp_path / "harness")],
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-3000:]
    done = subprocess.run([str(tmp_path / "harness")], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


@pytest.mark.parametrize("mode", ["exact", "robust"])
def test_the_structured_measured_states_are_the_host_loop_s_bit_for_bit(mode, monkeypatch):
    """The measuring loop takes stage one's U from the structured probe and the other RK4
    stages from ``<prefix>_control``: a measured run's states are the structured host loop's
    bit for bit (the probe's U is the controller's operations; a robust potential's probe
    evaluates the rate the law leaves out, without changing U)."""
    from petal.codegen.host import build
    from petal.simulation.initial import initial_state
    from petal.simulation.measured import measure_run

    design = team([[5, 5], [5, 5], [5, 5]], potential={"b": 1.0, "c": 0.5, "cutoff": 2.0,
                                                        "mode": mode})
    assert design.n_robots == 30
    chosen, choose = [], measuring.measuring_form
    monkeypatch.setattr(measuring, "measuring_form",
                        lambda *a, **k: chosen.append(choose(*a, **k)) or chosen[-1])
    measured = measure_run(design, t_final=0.02, remembered=False)
    assert chosen == ["structured"]
    host = build(design)
    assert host.form == "structured"
    steps = int(round(0.02 / design.simulation.dt))
    _, x_end = host.run(initial_state(design), design.simulation.dt, steps, record_every=steps)
    assert np.abs(x_end).max() > 0
    assert np.array_equal(measured.x_final, x_end)


def test_the_potential_cost_warning_is_given_only_for_a_straight_build():
    """``petal check``/``verify``'s warning that the potential's pairs sit in straight-line C:
    given for a 40-robot potential design the structured form does not carry (the safety
    filter: its probe is straight), not for one it does (loops over the grid's neighbours)."""
    from petal.design import check_warnings

    carried = team([[10, 10], [10, 10]], potential={"b": 1.0, "c": 0.5, "cutoff": 2.0})
    straight = team([[10, 10], [10, 10]], potential={"b": 1.0, "c": 0.5, "cutoff": 2.0},
                    safety={"method": "cbf"})
    assert measuring_form(carried, None) == "structured"
    assert measuring_form(straight, None) == "straight"
    warned = [w for w in check_warnings(straight, False) if "straight-line C" in w]
    assert len(warned) == 1 and "780 pairs" in warned[0]
    assert not [w for w in check_warnings(carried, True) if "straight-line C" in w]
